"""`distpatrol train`: the training loop, then a final paired evaluation and a report."""

from __future__ import annotations

import copy
import dataclasses
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.config.schema import ExperimentConfig
from distpatrol.evaluation.runner import run_paired
from distpatrol.launch.envs import make_vec_env
from distpatrol.launch.evaluate import evaluate
from distpatrol.launch.local import TrainLog, train_local
from distpatrol.launch.roles import env_facts, initial_network
from distpatrol.viz.training import render_training

#: Planners every training report compares with.
REPORT_BASELINES = ("greedy", "nrpp")


def greedy_evaluation(cfg: ExperimentConfig, net) -> dict:
    """Mean final metrics of the epsilon-0 policy of `net` on the fixed evaluation seeds."""
    frozen = copy.deepcopy(net).eval()
    device = next(frozen.parameters()).device

    def make_env(batch: int):
        return make_vec_env(dataclasses.replace(cfg.env, batch=batch), cfg.benchmark, seed=cfg.run.seed)

    logs = run_paired(
        make_env, lambda _name, env: QPolicy(frozen, env.batch, device=device), ["dqn"],
        episodes=cfg.train.eval_episodes, seed=cfg.evaluate.seed, batch=cfg.env.batch,
    )
    final = logs["dqn"].final
    return {key: float(np.mean(final[key])) for key in ("score", "r2", "coverage", "mean_idleness")}


def train(cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr, resume: Path | None = None) -> Path:
    """Train (backend local or ray), evaluate the final policy against the planners, write report.md; returns its path."""
    if resume is None:
        initial_network(cfg, env_facts(cfg))  # a wrong agent.init_weights stops here, before any role starts
    if cfg.backend == "ray":
        from distpatrol.launch.distributed import train_distributed

        record = train_distributed(cfg, out, log=log, evaluate=greedy_evaluation, resume=resume)
    else:
        record = train_local(cfg, out, log=log, evaluate=greedy_evaluation, resume=resume)
    if record.stopped_by:  # a signal asked to stop: keep the checkpoint, skip the final evaluation
        print(f"[train] stopped by {record.stopped_by}; resume with: distpatrol train --resume {out}", file=log)
        summary, baselines = None, {}
    else:
        methods = [str(record.final_checkpoint), *REPORT_BASELINES]
        summary = evaluate(cfg, methods, out / "evaluation", episodes=cfg.train.eval_episodes, log=log)
        baselines = {m: s["score"]["mean"] for m, s in summary["methods"].items() if not m.startswith("drl")}
    curve = render_training(
        out / "training.png", record.episodes, record.evaluations, record.updates, baselines=baselines,
        title=f"{cfg.env.benchmark}{' (dynamic)' if cfg.env.dynamic else ''}, {cfg.env.estimator}, {cfg.env.n_agents} agents",
    )
    report = out / "report.md"
    report.write_text(_report_text(cfg, record, out, curve, summary))
    return report


def _report_text(cfg: ExperimentConfig, record: TrainLog, out: Path, curve: Path, summary: dict) -> str:
    last = record.evaluations[-1] if record.evaluations else None
    lines = [
        f"# Training report: {cfg.run.name}",
        "",
        f"- benchmark: {cfg.env.benchmark}{' (dynamic)' if cfg.env.dynamic else ''}; estimator: {cfg.env.estimator}; "
        f"map: {cfg.env.map}; agents: {cfg.env.n_agents}; lakes per worker: {cfg.env.batch}",
        f"- network: {cfg.agent.network}; episodes: {len(record.episodes)}; updates: {record.updates[-1]['updates'] if record.updates else 0}",
        f"- final checkpoint: `{record.final_checkpoint.relative_to(out)}`",
    ]
    if last:
        lines.append(f"- last in-training evaluation (episode {last['episode']}): score {last['score']:.4f}, R² {last['r2']:.4f}")
    lines += ["", f"![training curve]({curve.name})", ""]
    if summary is None:
        lines += [f"Stopped by {record.stopped_by} before the end: no final evaluation.", ""]
    else:
        lines += [
            f"## Final evaluation ({summary['episodes']} paired episodes; lower score is better)",
            "",
            (out / "evaluation" / "summary.md").read_text().split("\n", 1)[1].strip(),
            "",
        ]
    return "\n".join(lines) + "\n"

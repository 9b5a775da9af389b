"""`distpatrol evaluate`: paired episodes of several methods, written as Tables 8-9 and Figs. 10-14."""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.load import dump_config, with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.env.metrics import METRICS
from distpatrol.evaluation.policies import method_label, resolve_policy
from distpatrol.evaluation.runner import MethodLog, run_paired
from distpatrol.evaluation.stats import SUMMARY_METRICS, coverage_density, step_curve, summarise, wilcoxon_table
from distpatrol.launch.envs import make_vec_env
from distpatrol.errors import InputError
from distpatrol.maps import load_lake
from distpatrol.pretrained import PretrainedError, is_pretrained, pretrained_info
from distpatrol.viz.tables import write_rows

#: Columns of steps.csv: one row per method, episode and step (0 = at reset) while the episode runs.
STEP_COLUMNS = ("method", "episode", "seed", "step", *METRICS)
#: Columns of summary.csv: one row per method.
SUMMARY_COLUMNS = (
    "method", "spec", "episodes", *(f"{k}_{s}" for k in SUMMARY_METRICS for s in ("mean", "ci95")),
    "agent_steps", "wall_s", "agent_steps_per_s",
)
#: Columns of wilcoxon.csv: one row per metric and pair of methods.
WILCOXON_COLUMNS = ("metric", "method_a", "method_b", "episodes", "mean_difference", "statistic", "p_value")
#: Headers of summary.md for the summarised metrics (Tables 8-9 first).
TABLE_HEADERS = {"score": "w×(ω0+ω1)", "r2": "R²", "mean_idleness": "mean idleness", "coverage": "coverage"}


def evaluate(
    cfg: ExperimentConfig,
    methods: Sequence[str],
    out: Path,
    *,
    episodes: int | None = None,
    fleet_size: int | None = None,
    log: TextIO | None = None,
) -> dict:
    """Paired episodes of every method written to `out` as CSVs, tables, PNGs and config; returns summary.json.

    Progress goes to `log` (the standard error stream of the moment when None).
    """
    # fleet_size overrides env.n_agents: the shared egocentric network trained with 4 agents patrols with 2..8
    cfg = evaluation_config(cfg, episodes=episodes, fleet_size=fleet_size)
    run = paired_run(cfg, methods)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    return write_evaluation(cfg, {label: (spec, cfg.env.estimator) for label, spec in run.specs.items()}, run(log), out)


def evaluation_config(cfg: ExperimentConfig, *, episodes: int | None = None, fleet_size: int | None = None) -> ExperimentConfig:
    """`cfg` with evaluate.episodes and env.n_agents set where given."""
    overrides = [f"evaluate.episodes={episodes}"] * (episodes is not None)
    overrides += [f"env.n_agents={fleet_size}"] * (fleet_size is not None)
    return with_overrides(cfg, overrides)


@dataclass(frozen=True)
class PairedRun:
    """Methods checked and ready to patrol cfg.evaluate.episodes paired episodes with cfg.env's estimator."""

    cfg: ExperimentConfig
    specs: dict[str, str]
    """Label -> method spec."""

    def env(self, batch: int):
        """The env of `batch` lakes the methods patrol."""
        return make_vec_env(replace(self.cfg.env, batch=batch), self.cfg.benchmark, seed=self.cfg.run.seed)

    def policy(self, label: str, env):
        """The method `label` built for `env`."""
        ev = self.cfg.evaluate
        return resolve_policy(self.specs[label], env, seed=ev.seed, vrp_time_limit_s=ev.vrp_time_limit_s)

    def __call__(self, log: TextIO | None = None) -> dict[str, MethodLog]:
        """Run the episodes; progress goes to `log` (the standard error stream of the moment when None)."""
        ev = self.cfg.evaluate
        return run_paired(
            self.env, self.policy, list(self.specs), episodes=ev.episodes, seed=ev.seed, batch=self.cfg.env.batch,
            progress=lambda line: print(f"[evaluate] {line}", file=log or sys.stderr, flush=True),
        )


def paired_run(cfg: ExperimentConfig, methods: Sequence[str]) -> PairedRun:
    """Every method built once on a one-lake env first, so that a bad map, weights file or checkpoint fails before any episode."""
    specs = {method_label(m, cfg.env.estimator): m for m in methods}
    if len(specs) != len(methods):
        raise InputError(f"--policy: methods must have distinct labels, got {list(methods)}")
    run = PairedRun(cfg, specs)
    probe = run.env(1)
    for label in specs:
        run.policy(label, probe)
    return run


def write_evaluation(
    cfg: ExperimentConfig, methods: dict[str, tuple[str, str]], logs: dict[str, MethodLog], out: Path,
) -> dict:
    """steps.csv, summary.csv/.md/.json, wilcoxon.csv and the PNGs of `logs` in `out`; returns the summary.

    `methods` maps each label to its spec and the estimator it patrolled with.
    """
    specs = {label: spec for label, (spec, _) in methods.items()}
    from distpatrol.viz.evaluation import SCORE_LABEL, render_density, render_finals, render_mission

    ev = cfg.evaluate
    mask = load_lake(cfg.env.map, cell_size_m=cfg.env.cell_size_m).mask
    title = _title(cfg)
    files = {
        "steps": _write_steps(out / "steps.csv", logs),
        "mission": render_mission(
            out / "mission.png",
            {m: {k: step_curve(g.steps[k]) for k in ("score", "r2")} for m, g in logs.items()},
            title=title,
        ),
        "coverage_kde": render_density(
            out / "coverage_kde.png", mask, {m: coverage_density(mask, g.visited) for m, g in logs.items()},
            title=f"monitoring intensity (KDE, Scott's rule)\n{title}",
        ),
        "final_scores": render_finals(
            out / "final_scores.png", {m: g.final["score"] for m, g in logs.items()},
            ylabel=f"final {SCORE_LABEL}", title=title,
        ),
    }
    per_method = summarise(logs)
    tests = wilcoxon_table(logs)
    files["summary_csv"] = write_rows(out / "summary.csv", SUMMARY_COLUMNS, _summary_rows(per_method, specs))
    files["wilcoxon"] = write_rows(out / "wilcoxon.csv", WILCOXON_COLUMNS, tests)
    summary = {
        "map": cfg.env.map,
        "benchmark": cfg.env.benchmark,
        "dynamic": cfg.env.dynamic,
        "estimators": {label: estimator for label, (_, estimator) in methods.items()},
        "n_agents": cfg.env.n_agents,
        "episodes": ev.episodes,
        "seeds": [ev.seed, ev.seed + ev.episodes - 1],
        "ci": "95 % CI, Student t over episodes",
        "specs": specs,
        "methods": per_method,
        "wilcoxon": tests,
    }
    (out / "summary.md").write_text(_markdown(summary))
    files["summary_md"] = out / "summary.md"
    files["config"] = out / "config.yaml"
    summary["files"] = {k: str(v) for k, v in files.items()}
    summary = _finite(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def trained_estimator(methods: Sequence[str]) -> list[str]:
    """Overrides setting the estimator the shipped policies among `methods` trained with ([] when none is shipped).

    PretrainedError when they trained with different ones: then --estimator must choose.
    """
    found = {}
    for spec in methods:
        if is_pretrained(spec):
            info = pretrained_info(spec, "policy")
            found.setdefault((info["estimator"], info.get("estimator_weights", "")), []).append(spec)
    if len(found) > 1:
        said = "; ".join(f"{', '.join(specs)}: {est} {weights}".rstrip() for (est, weights), specs in found.items())
        raise PretrainedError(f"the shipped policies trained with different estimators ({said}): choose one with --estimator")
    if not found:
        return []
    ((estimator, weights),) = found
    return [f"env.estimator={estimator}"] + [f"env.estimator_weights={weights}"] * bool(weights)


def trained_coverage(methods: Sequence[str]) -> list[str]:
    """The override setting the coverage model the shipped policies among `methods` trained with ([] when none is).

    PretrainedError when they trained with different ones: then an env.coverage override must choose.
    """
    found = {}
    for spec in methods:
        if is_pretrained(spec):
            found.setdefault(pretrained_info(spec, "policy")["config"]["env"]["coverage"], []).append(spec)
    if len(found) > 1:
        said = "; ".join(f"{', '.join(specs)}: {coverage}" for coverage, specs in found.items())
        raise PretrainedError(f"the shipped policies trained with different coverage models ({said}): choose one with "
                              "env.coverage=...")
    return [f"env.coverage={coverage}" for coverage in found]


def _title(cfg: ExperimentConfig) -> str:
    """Plot title: lake, benchmark, fleet and episodes."""
    dynamic = " (dynamic)" if cfg.env.dynamic else ""
    return f"{cfg.env.map}, {cfg.env.benchmark}{dynamic}, {cfg.env.n_agents} agents, {cfg.evaluate.episodes} episodes"


def _write_steps(path: Path, logs: dict[str, MethodLog]) -> Path:
    """steps.csv: every metric at every step of every episode of every method (no padding rows)."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(STEP_COLUMNS)
        for method, g in logs.items():
            table = np.stack([g.steps[k] for k in METRICS], axis=-1)  # (E, T, M)
            for e, seed in enumerate(g.seeds):
                for t in np.flatnonzero(~np.isnan(g.steps["score"][e])):
                    writer.writerow([method, e, int(seed), int(t), *(repr(float(v)) for v in table[e, t])])
    return path


def _summary_rows(per_method: dict, specs: dict[str, str]) -> list[dict]:
    """Flatten summarise() into summary.csv rows."""
    rows = []
    for method, s in per_method.items():
        row = {"method": method, "spec": specs[method], "episodes": s["episodes"]}
        for k in SUMMARY_METRICS:
            row[f"{k}_mean"], row[f"{k}_ci95"] = s[k]["mean"], s[k]["ci95"]
        row.update({k: s[k] for k in ("agent_steps", "wall_s", "agent_steps_per_s")})
        rows.append(row)
    return rows


def _markdown(summary: dict) -> str:
    """summary.md: the Tables 8-9 layout (mean ± 95 % CI of final values) and the Wilcoxon p-values."""
    lo, hi = summary["seeds"]
    lines = [
        f"# Evaluation: {summary['map']}, {summary['benchmark']}, {summary['n_agents']} agents",
        "",
        f"{summary['episodes']} paired episodes (seeds {lo}..{hi}); "
        f"final values as mean ± half-width of the {summary['ci']}.",
        "",
        "| Method | " + " | ".join(TABLE_HEADERS[k] for k in SUMMARY_METRICS) + " |",
        "|---" * (len(SUMMARY_METRICS) + 1) + "|",
    ]
    for method, s in summary["methods"].items():
        cells = [f"{s[k]['mean']:.3f} ± {s[k]['ci95']:.4f}" for k in SUMMARY_METRICS]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Wilcoxon signed-rank tests (two-sided, paired episodes)",
        "",
        "| Metric | A | B | mean A − B | p |",
        "|---|---|---|---|---|",
    ]
    for r in summary["wilcoxon"]:
        pair = f"{TABLE_HEADERS[r['metric']]} | {r['method_a']} | {r['method_b']}"
        lines.append(f"| {pair} | {r['mean_difference']:+.4f} | {r['p_value']:.3g} |")
    return "\n".join(lines) + "\n"


def _finite(value):
    """A copy of nested dicts/lists with NaN and infinities replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value

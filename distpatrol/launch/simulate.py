"""`distpatrol simulate`: episodes with a random safe fleet, summarised in pictures and a table."""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.envs import make_vec_env

#: Per-episode columns of episodes.csv and of the summary.
EPISODE_FIELDS = ("episode", "lake", "seed", "steps", "score", "mean_idleness", "coverage", "rmse", "r2", "return", "stays")


def simulate(cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr) -> dict:
    """Run cfg.simulate.episodes episodes; write config, episodes.csv, summary.json and PNGs to `out`."""
    from distpatrol.viz.simulation import render_coverage, render_episode, render_fleet

    env = make_vec_env(cfg.env, cfg.benchmark, seed=cfg.run.seed)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    policy = RandomSafePolicy(env.batch, env.n_agents, epsilon=cfg.simulate.epsilon, seed=cfg.run.seed)
    target = cfg.simulate.episodes
    env.reset()
    started = min(env.batch, target)
    live = np.arange(env.batch) < started
    visits = np.zeros(env.mask.shape, dtype=np.int64)
    first_paths = [env.positions[0].copy()]
    recording = True  # the first episode of lake 0 is drawn
    drawing_s = 0.0
    rows: list[dict] = []
    t0 = time.perf_counter()
    agent_steps = 0
    while live.any():
        actions = policy.act(env)
        agent_steps += int(env.active[live].sum())
        result = env.step(np.where(live[:, None], actions, -1))
        visits += env.redundancy[live].sum(axis=0)
        if recording:
            first_paths.append(env.positions[0].copy())
        for b in np.flatnonzero(result.episode_done & live):
            rows.append(_episode_row(len(rows) + 1, int(b), env, result))
            if b == 0 and recording:
                d0 = time.perf_counter()
                picture = render_episode(
                    out / "episode.png", env.mask, np.array(first_paths), env.ground_truth.field[0],
                    env.estimator.predict()[0], env.idleness[0], w_max=env.cfg.w_max,
                    title=f"{env.lake.name}, {env.cfg.benchmark}, {env.n_agents} agents, "
                    f"score {rows[-1]['score']:.3f}, coverage {rows[-1]['coverage']:.0%}",
                )
                render_fleet(
                    out / "fleet.png", env.mask, np.array(first_paths), env.ground_truth.field[0],
                    title=f"{env.n_agents} ASVs on {env.lake.name} ({env.cfg.benchmark})",
                )
                recording = False
                drawing_s += time.perf_counter() - d0
            _progress(log, rows[-1], len(rows), target, time.perf_counter() - t0 - drawing_s, agent_steps)
            if started < target:
                env.reset(np.array([b]))
                policy.reset(np.array([b]))
                started += 1
            else:
                live[b] = False
    elapsed = time.perf_counter() - t0 - drawing_s
    coverage_png = render_coverage(out / "coverage.png", env.mask, visits, title=f"monitoring count over {target} episodes")
    _write_csv(out / "episodes.csv", rows)
    summary = _summary(rows, cfg, elapsed, agent_steps)
    summary["files"] = {"episode": str(picture), "fleet": str(out / "fleet.png"), "coverage": str(coverage_png), "episodes": str(out / "episodes.csv")}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _episode_row(number: int, lake: int, env, result) -> dict:
    m = result.metrics
    return {
        "episode": number,
        "lake": lake,
        "seed": int(env.episode_seeds[lake]),
        "steps": int(m["steps"][lake]),
        "score": float(m["score"][lake]),
        "mean_idleness": float(m["mean_idleness"][lake]),
        "coverage": float(m["coverage"][lake]),
        "rmse": float(m["rmse"][lake]),
        "r2": float(m["r2"][lake]),
        "return": float(env.returns[lake].mean()),
        "stays": int(m["stays"][lake]),
    }


def _progress(log: TextIO, row: dict, done: int, target: int, elapsed: float, agent_steps: int) -> None:
    rate = agent_steps / max(elapsed, 1e-9)
    print(
        f"[simulate] episode {done}/{target}  steps {row['steps']}  score {row['score']:.3f}  "
        f"coverage {row['coverage']:.1%}  R2 {row['r2']:.3f}  ({rate:,.0f} agent-steps/s)",
        file=log,
        flush=True,
    )


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def _summary(rows: list[dict], cfg: ExperimentConfig, elapsed: float, agent_steps: int) -> dict:
    def stat(key):
        v = np.array([r[key] for r in rows], dtype=float)
        half = 1.96 * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0
        return {"mean": float(v.mean()), "ci95": float(half)}

    return {
        "map": cfg.env.map,
        "benchmark": cfg.env.benchmark,
        "dynamic": cfg.env.dynamic,
        "n_agents": cfg.env.n_agents,
        "episodes": len(rows),
        "seconds": round(elapsed, 3),
        "agent_steps_per_s": round(agent_steps / max(elapsed, 1e-9), 1),
        **{k: stat(k) for k in ("score", "mean_idleness", "coverage", "rmse", "r2", "return", "steps")},
    }

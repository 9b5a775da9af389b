"""End to end on Ray: env workers, Zenoh, the replay service and the learner together, measured after a warm-up."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

from distpatrol.config.load import with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed

#: What the benchmark changes in the given config: free-running roles, no evaluation, no periodic checkpoints.
BENCH_OVERRIDES = (
    "backend=ray", "train.episodes=100000000", "train.eval_every=100000000", "train.checkpoint_every=100000000",
    "replay.samples_per_insert=null", "learner.steps=null",
)


def bench_e2e(cfg: ExperimentConfig, *, seconds: float = 120.0, warmup: float = 15.0) -> dict:
    """Run training for warm-up + `seconds` and report the rates between the first poll after warm-up and the last.

    Returns:
        env steps/s (lake steps), agent-transitions/s into replay, learner updates/s, samples per
        insert, policy lag, CPU use per role (cores), messages dropped and gaps.
    """
    cfg = with_overrides(cfg, BENCH_OVERRIDES)
    snapshots: list[tuple[float, dict]] = []

    def on_status(stats: dict, elapsed: float) -> None:
        if elapsed >= warmup:
            snapshots.append((elapsed, stats))

    with tempfile.TemporaryDirectory(prefix="distpatrol-e2e-") as tmp:
        train_distributed(cfg, Path(tmp), log=io.StringIO(), seconds=warmup + seconds, on_status=on_status)
    if len(snapshots) < 2:
        raise RuntimeError(f"the roles reported fewer than two times after the {warmup} s warm-up")
    (t0, a), (t1, b) = snapshots[0], snapshots[-1]
    span = t1 - t0
    inserted = b["replay"]["ingested"] - a["replay"]["ingested"]
    sampled = b["replay"]["sampled"] - a["replay"]["sampled"]
    env_steps = sum(w["env_steps"] for w in b["workers"]) - sum(w["env_steps"] for w in a["workers"])
    updates = b["learner"]["updates"] - a["learner"]["updates"]
    cpu = {
        "replay": (b["replay"]["cpu_s"] - a["replay"]["cpu_s"]) / span,
        "learner": (b["learner"]["cpu_s"] - a["learner"]["cpu_s"]) / span,
        **{f"worker_{i}": (wb["cpu_s"] - wa["cpu_s"]) / span for i, (wa, wb) in enumerate(zip(a["workers"], b["workers"]))},
    }
    per_worker = inserted / span / max(len(b["workers"]), 1)
    return {
        "bench": "e2e",
        "env_steps_per_s": round(env_steps * cfg.env.batch / span, 1),
        "transitions_per_s": round(inserted / span, 1),
        "transitions_per_s_per_worker": round(per_worker, 1),
        "updates_per_s": round(updates / span, 2),
        "samples_per_insert": round(sampled / inserted, 3) if inserted else None,
        "policy_lag_updates": b["driver"]["policy_lag"],
        "sample_age_updates": b["learner"]["sample_age"],
        "cpu_cores": {k: round(v, 2) for k, v in cpu.items()},
        "dropped": {"replay": b["replay"]["dropped"], "learner": b["learner"]["dropped"]},
        "gaps": b["replay"]["gaps"],
        "workers": len(b["workers"]),
        "lakes_per_worker": cfg.env.batch,
        "batch_size": cfg.learner.batch_size,
        "network": cfg.agent.network,
        "estimator": cfg.env.estimator,
        "seconds": round(span, 1),
    }

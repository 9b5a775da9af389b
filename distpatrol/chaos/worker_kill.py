"""Env workers killed with SIGKILL at a fixed period during a Ray run, against the same run without faults."""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import time
from pathlib import Path
from typing import TextIO

from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed

#: A killed worker must be back on current weights within this many seconds (no kill closer to the end).
RECOVERY_BUDGET_S = 30.0


@dataclasses.dataclass
class _Watch:
    """What one run's status polls showed: throughput, the learner's progress and each kill's recovery."""

    period_s: float | None
    """Seconds between kills (None: a fault-free run)."""
    first_s: float = 0.0
    """When the timed window starts (after warm-up), so both runs are compared from the same point."""
    kills: list[dict] = dataclasses.field(default_factory=list)
    start: dict | None = None
    last: dict | None = None
    last_update_s: float | None = None
    longest_update_gap_s: float = 0.0
    next_kill_s: float | None = None
    victim: int = 0
    last_kill_s: float = float("inf")
    """No kill after this time, so that every kill has its recovery budget left in the run."""
    env_steps: int = 0
    env_steps_seen: dict = dataclasses.field(default_factory=dict)

    def __call__(self, stats: dict, elapsed: float) -> None:
        learner, workers = stats["learner"], stats["workers"]
        for i, w in enumerate(workers):  # a restarted worker counts from 0 again: add up the increments
            seen = self.env_steps_seen.get(i, 0)
            self.env_steps += w["env_steps"] - seen if w["env_steps"] >= seen else w["env_steps"]
            self.env_steps_seen[i] = w["env_steps"]
        point = {"t": elapsed, "ingested": stats["replay"]["ingested"], "updates": learner["updates"],
                 "env_steps": self.env_steps}
        if elapsed >= self.first_s and self.start is None:
            self.start = point
            self.next_kill_s = elapsed + self.period_s if self.period_s else None
        if self.last is not None and point["updates"] > self.last["updates"]:
            self.last_update_s = elapsed
        if self.start is not None and self.last_update_s is not None:
            self.longest_update_gap_s = max(self.longest_update_gap_s, elapsed - self.last_update_s)
        self.last = point
        for kill in self.kills:  # recovery: a new process on the weights current at the kill
            if kill["recovered_s"] is None:
                w = workers[kill["worker"]]
                if w.get("pid") != kill["pid"] and w["policy_version"] >= kill["version"]:
                    kill["recovered_s"] = round(elapsed - kill["at_s"], 1)
        if self.next_kill_s is not None and self.next_kill_s <= elapsed <= self.last_kill_s:
            victim = workers[self.victim % len(workers)]
            if victim.get("pid"):
                os.kill(victim["pid"], signal.SIGKILL)
                self.kills.append({"worker": self.victim % len(workers), "pid": victim["pid"], "at_s": round(elapsed, 1),
                                   "version": learner["version"], "recovered_s": None})
                self.victim += 1
            self.next_kill_s += self.period_s

    def rates(self) -> dict:
        """Per-second rates over the timed window."""
        span = max(self.last["t"] - self.start["t"], 1e-9) if self.start and self.last else float("nan")
        return {key: (self.last[key] - self.start[key]) / span for key in ("ingested", "updates", "env_steps")}


def chaos_worker_kill(
    cfg: ExperimentConfig, out: Path, *, minutes: float = 10.0, period_s: float = 60.0, warm_up_s: float = 30.0,
    log: TextIO = sys.stderr,
) -> dict:
    """Run `cfg` for `minutes` without faults, then again killing an env worker every `period_s` (workers in turn).

    Each run is timed from `warm_up_s` on. Returns both runs' agent-transitions/s into replay,
    updates/s and env steps/s, their ratios, each kill's recovery time (until a new process acts
    with the weights current at the kill) and the learner's longest pause between updates.
    """
    cfg = dataclasses.replace(
        cfg, train=dataclasses.replace(cfg.train, episodes=10**9, eval_every=10**9, checkpoint_every=10**9),
    )
    seconds = warm_up_s + minutes * 60.0
    runs = {}
    for name, period in (("fault_free", None), ("with_kills", period_s)):
        watch = _Watch(period_s=period, first_s=warm_up_s, last_kill_s=seconds - RECOVERY_BUDGET_S)
        started = time.monotonic()
        train_distributed(cfg, out / name, log=log, seconds=seconds, on_status=watch)
        runs[name] = {"watch": watch, "wall_s": time.monotonic() - started}
    clean, faulty = runs["fault_free"]["watch"], runs["with_kills"]["watch"]
    base, hit = clean.rates(), faulty.rates()
    recovered = [k["recovered_s"] for k in faulty.kills]
    return {
        "bench": "chaos_worker_kill",
        "minutes": minutes,
        "period_s": period_s,
        "kills": len(faulty.kills),
        "recovery_s": recovered,
        "max_recovery_s": max((r for r in recovered if r is not None), default=None),
        "all_recovered": bool(recovered) and all(r is not None and r <= RECOVERY_BUDGET_S for r in recovered),
        "fault_free": {k: round(v, 1) for k, v in base.items()},
        "with_kills": {k: round(v, 1) for k, v in hit.items()},
        "throughput_ratio": round(hit["ingested"] / base["ingested"], 3) if base["ingested"] else None,
        "updates_ratio": round(hit["updates"] / base["updates"], 3) if base["updates"] else None,
        "learner_longest_pause_s": {"fault_free": round(clean.longest_update_gap_s, 1),
                                    "with_kills": round(faulty.longest_update_gap_s, 1)},
        "workers": cfg.train.workers,
    }

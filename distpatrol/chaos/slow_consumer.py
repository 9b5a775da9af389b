"""A replay service slowed down mid-run: the workers are held back by Zenoh's BLOCK, nothing is dropped, speed comes back."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import TextIO

from distpatrol.chaos.soak import process_facts
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed
from distpatrol.launch.hosted import HostedReplay

#: Ingest must be back at this fraction of its rate before the throttle...
RECOVERED = 0.9
#: ...within this many seconds of the throttle's end.
RECOVERY_BUDGET_S = 30.0
#: Seconds over which an ingest rate is measured.
WINDOW_S = 10.0


@dataclasses.dataclass
class _Throttle:
    """The status hook: phases by time, the replay's ingest counted, the processes' memory and what is in flight."""

    start_s: float
    end_s: float
    delay_s: float
    points: list[tuple[float, int]] = dataclasses.field(default_factory=list)
    rss: dict = dataclasses.field(default_factory=dict)
    in_flight_max: int = 0
    drops_at_start: dict | None = None
    drops_at_end: dict | None = None
    gaps: tuple[int, int] = (0, 0)
    phase: str = "before"

    def __call__(self, stats: dict, elapsed: float) -> list:
        replay, workers = stats["replay"], stats["workers"]
        self.points.append((elapsed, replay["ingested"]))
        in_flight = sum(w["messages_sent"] for w in workers) - replay["messages"] - sum(replay["dropped"].values())
        for name, pid in [("replay", replay["pid"]), *((f"worker{i}", w["pid"]) for i, w in enumerate(workers))]:
            self.rss.setdefault(name, []).append((elapsed, process_facts(pid)["rss"]))
        actions = []
        if self.phase == "before" and elapsed >= self.start_s:
            self.phase, self.drops_at_start = "throttled", dict(replay["dropped"])
            self.gaps = (replay["gaps"], replay["gaps"])
            actions.append(_ingest_delay(self.delay_s))
        elif self.phase == "throttled":
            self.in_flight_max = max(self.in_flight_max, in_flight)
            if elapsed >= self.end_s:
                self.phase = "after"
                actions.append(_ingest_delay(0.0))
        self.drops_at_end, self.gaps = dict(replay["dropped"]), (self.gaps[0], replay["gaps"])
        return actions

    def rate(self, until: float) -> float:
        """Agent-transitions/s ingested over the WINDOW_S seconds before `until`."""
        inside = [(t, n) for t, n in self.points if until - WINDOW_S <= t <= until]
        if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
            return float("nan")
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def _ingest_delay(seconds: float):
    """The driver's action that makes every replay ingest sleep `seconds` first (0: full speed again)."""
    return lambda roles: [replay.call(HostedReplay.set_ingest_delay, seconds) for replay in roles.replays]


def chaos_slow_consumer(
    cfg: ExperimentConfig, out: Path, *, warm_up_s: float = 60.0, throttle_s: float = 60.0, after_s: float = 60.0,
    delay_s: float = 0.1, log: TextIO = sys.stderr,
) -> dict:
    """Run `cfg`; after `warm_up_s` make each replay ingest sleep `delay_s` for `throttle_s`, then watch `after_s` more.

    The documented policy is back-pressure: transitions go RELIABLE + BLOCK, so a slow replay
    service holds the workers' puts and nothing is dropped; Zenoh's queues are bounded, so the
    workers' memory is too. Returns the ingest rates before, during and after, how long ingest
    took to get back to 90 % of its rate before, drops and gaps from the throttle on, the most
    messages in flight and each process's RSS growth from the throttle on.
    """
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, eval_every=10**9, checkpoint_every=10**9))
    hook = _Throttle(start_s=warm_up_s, end_s=warm_up_s + throttle_s, delay_s=delay_s)
    began = time.monotonic()
    train_distributed(cfg, out, log=log, seconds=warm_up_s + throttle_s + after_s, on_status=hook)
    release = hook.end_s
    recovery = next((t - release for t, _ in hook.points if t > release + 1.0
                     and hook.rate(t) >= RECOVERED * hook.rate(hook.start_s)), None)
    growth = {name: max(r for t, r in rows if t >= hook.start_s) - next(r for t, r in rows if t >= hook.start_s)
              for name, rows in hook.rss.items()}
    dropped = {k: v - (hook.drops_at_start or {}).get(k, 0) for k, v in (hook.drops_at_end or {}).items()}
    before = hook.rate(hook.start_s)
    return {
        "bench": "chaos_slow_consumer", "wall_s": round(time.monotonic() - began, 1),
        "policy": "back-pressure: RELIABLE + BLOCK puts wait for the replay service, nothing is dropped",
        "delay_s": delay_s, "throttle_s": throttle_s,
        "ingest_per_s": {"before": round(before, 1), "throttled": round(hook.rate(release), 1),
                         "after": round(hook.rate(release + after_s), 1)},
        "recovery_s": round(recovery, 1) if recovery is not None else None,
        "recovered": recovery is not None and recovery <= RECOVERY_BUDGET_S,
        "dropped_since_throttle": {k: v for k, v in dropped.items() if v},
        "gaps_since_throttle": hook.gaps[1] - hook.gaps[0],
        "in_flight_max_messages": hook.in_flight_max,
        "rss_growth_mib": {name: round(g / 2**20, 1) for name, g in growth.items()},
    }

"""Histogram: thread-safe cumulative buckets a role keeps in its stats, exported as a Prometheus histogram."""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Sequence

#: Upper bounds (seconds) for durations from a millisecond to ten seconds.
SECONDS_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class Histogram:
    """Counts observations into fixed buckets; `snapshot()` is plain JSON (it travels in a role's stats).

    Uses no Prometheus code, so any role may keep one; the exporter turns the snapshot into a
    classic histogram (`_bucket{le=...}`, `_sum`, `_count`).
    """

    def __init__(self, bounds: Sequence[float] = SECONDS_BUCKETS):
        bounds = [float(b) for b in bounds]
        if not bounds or any(not math.isfinite(b) for b in bounds) or bounds != sorted(set(bounds)):
            raise ValueError("histogram bounds must be finite, increasing and not empty")
        self.bounds = bounds
        self._counts = [0] * (len(bounds) + 1)  # per bucket, the last one above every bound
        self._sum = 0.0
        self._lock = threading.Lock()

    def observe(self, value: float) -> None:
        """Count one observation (a value equal to a bound falls in that bound's bucket)."""
        slot = bisect.bisect_left(self.bounds, value)
        with self._lock:
            self._counts[slot] += 1
            self._sum += value

    def snapshot(self) -> dict:
        """{"le": bounds, "buckets": cumulative counts per bound, "count": all, "sum": total}."""
        with self._lock:
            counts, total = list(self._counts), self._sum
        cumulative, running = [], 0
        for c in counts[:-1]:
            running += c
            cumulative.append(running)
        return {"le": list(self.bounds), "buckets": cumulative, "count": running + counts[-1], "sum": total}

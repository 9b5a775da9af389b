"""A progress line for long jobs: rewritten in place on a terminal, printed every few seconds otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Report `done / total` with extra fields; call `update` often, it throttles itself."""

    def __init__(self, label: str, total: int, *, log: TextIO = sys.stderr, every_s: float = 5.0):
        self.label = label
        self.total = total
        self.log = log
        self.tty = hasattr(log, "isatty") and log.isatty()
        self.every_s = 0.5 if self.tty else every_s
        self.start = time.perf_counter()
        self._last = -float("inf")

    def update(self, done: int, *, force: bool = False, **fields) -> None:
        """Show progress if enough time passed (or `force`)."""
        now = time.perf_counter()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        elapsed = now - self.start
        eta = elapsed / done * (self.total - done) if done else float("nan")
        parts = [f"[{self.label}] {done}/{self.total} ({done / max(self.total, 1):.0%})", f"{elapsed:,.0f}s", f"eta {eta:,.0f}s"]
        parts += [f"{k} {_fmt(v)}" for k, v in fields.items()]
        line = " | ".join(parts)
        if self.tty:
            print("\r" + line + "\x1b[K", end="", file=self.log, flush=True)
        else:
            print(line, file=self.log, flush=True)

    def close(self) -> None:
        """End the line on a terminal."""
        if self.tty:
            print(file=self.log, flush=True)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:,.4g}" if abs(value) < 1000 else f"{value:,.0f}"
    return str(value)

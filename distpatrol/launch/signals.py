"""StopRequest: SIGINT and SIGTERM become a flag that training loops check, so they stop cleanly."""

from __future__ import annotations

import signal
import threading


class StopRequest:
    """Turns SIGINT and SIGTERM into a flag the driver loop checks (restored on exit)."""

    def __init__(self):
        self.event = threading.Event()
        self.signal: str | None = None
        self._saved: dict = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.signal = signal.Signals(signum).name
        self.event.set()

    def __exit__(self, *exc) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)

"""CreditGate: holds a worker's steps while it has its share of the replay service's insert credits in flight."""

from __future__ import annotations

import threading
import time
from collections import deque

from distpatrol.transport.codec import Credits


class CreditGate:
    """Flow control of one worker by the credits the replay service publishes (replay.samples_per_insert set).

    The worker records each message it sends (`sent`). A credits message says, per worker, the
    next sequence number the replay service expects (so which messages it has ingested), and the
    share of the rate limiter's headroom each worker may have in flight. The worker may step while
    the valid transitions it sent and replay has not ingested yet are fewer than that share, so
    nothing ever waits inside the replay service's callbacks. Before the first credits arrive it
    may not step at all.

    An acknowledgement beyond anything this worker sent belongs to an earlier run under its id
    (a worker Ray restarted) and is ignored until replay sees the new run's first message.

    Examples:
        >>> import numpy as np
        >>> gate = CreditGate(worker_id=0)
        >>> gate.sent(seq=0, valid=8); gate.may_send()
        False
        >>> gate.on_credits(Credits(share=10, next_seq=np.array([0]))); gate.may_send()
        True
        >>> gate.sent(seq=1, valid=8); gate.may_send()
        False
        >>> gate.on_credits(Credits(share=10, next_seq=np.array([1]))); gate.may_send()
        True
    """

    def __init__(self, worker_id: int):
        self.worker_id = worker_id
        self._cond = threading.Condition()
        self._unacked: deque[tuple[int, int]] = deque()
        """(seq, valid transitions) of the messages sent and not known to be ingested, oldest first."""
        self._next_seq = 0
        self.in_flight = 0
        """Valid transitions sent and not known to be ingested."""
        self.share: int | None = None
        """This worker's share of the newest credits (None: none received yet)."""
        self._waited_s = 0.0
        self._waiting_since: float | None = None

    def sent(self, seq: int, valid: int) -> None:
        """Record a message put on the wire."""
        with self._cond:
            self._unacked.append((seq, valid))
            self._next_seq = seq + 1
            self.in_flight += valid

    def on_credits(self, credits: Credits) -> None:
        """Take in the newest credits: forget what replay ingested, adopt the new share, wake `wait`."""
        ingested = int(credits.next_seq[self.worker_id]) if self.worker_id < len(credits.next_seq) else 0
        with self._cond:
            if ingested <= self._next_seq:
                while self._unacked and self._unacked[0][0] < ingested:
                    self.in_flight -= self._unacked.popleft()[1]
            self.share = credits.share
            self._cond.notify_all()

    @property
    def waited_s(self) -> float:
        """Time spent waiting in `wait`, the wait going on included."""
        with self._cond:
            since = self._waiting_since
            return self._waited_s + (time.monotonic() - since if since is not None else 0.0)

    def may_send(self) -> bool:
        """Whether the next step's transitions fit in this worker's share now."""
        return self.share is not None and self.in_flight < self.share

    def wait(self, stop: threading.Event, poll_s: float = 0.05) -> bool:
        """Block until the next step may go out (True) or `stop` is set (False)."""
        with self._cond:
            if self.may_send():
                return True
            self._waiting_since = began = time.monotonic()
            while not self.may_send() and not stop.is_set():
                self._cond.wait(poll_s)
            self._waiting_since = None
            self._waited_s += time.monotonic() - began
            return self.may_send() and not stop.is_set()

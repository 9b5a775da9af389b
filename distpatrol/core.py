"""Protocols that join the layers: estimators of the importance map and fleet policies."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Estimator(Protocol):
    """Infers the importance map of B lakes from the samples taken so far.

    The environment drives it once per step::

        est.reset(index)                        # new episodes in lakes `index`
        est.update(rows, cols, values, valid)   # this step's samples, (B, K) each
        omega_hat = est.predict()               # (B, H, W) float32 in [0, 1], 0 on land
    """

    name: str

    def reset(self, index: np.ndarray) -> None:
        """Forget every sample of the lakes in `index`."""

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples; samples are ordered in time along the last axis."""

    def predict(self) -> np.ndarray:
        """Return the current estimate, shape (B, H, W)."""


@runtime_checkable
class Policy(Protocol):
    """Chooses one action per agent of every lake from the environment's current state.

    ``actions = policy.act(env)`` returns a (B, N) int array; inactive agents' entries are ignored.
    """

    name: str

    def reset(self, index: np.ndarray) -> None:
        """New episodes began in lakes `index`."""

    def act(self, env) -> np.ndarray:
        """Return actions for the env's current step."""


@runtime_checkable
class Publisher(Protocol):
    """Sends payloads on the one key it was declared for: reliable, blocking while the link is congested."""

    def put(self, payload: bytes) -> None:
        """Send `payload` to every matching subscriber."""


@runtime_checkable
class Transport(Protocol):
    """The data plane between roles: pub/sub and request/reply on key expressions (Zenoh or in-process).

    A worker publishes, the replay service subscribes and serves a queryable, the learner asks::

        pub = transport.publisher(keys.transitions(0)); pub.put(payload)
        transport.subscribe(keys.transitions_all, lambda key, payload: ...)
        transport.queryable(keys.sample, lambda request: reply)
        reply = transport.request(keys.sample, request, timeout=5.0)   # None: no replier or timeout
        transport.close()

    A callback or handler that raises is counted in `handler_errors` and never stops the receiver.
    """

    handler_errors: int

    def publisher(self, key: str) -> Publisher:
        """A reliable publisher with blocking congestion control on the concrete key `key`."""

    def subscribe(self, key: str, callback: Callable[[str, bytes], None], *, inline: bool = False) -> None:
        """Call `callback(key, payload)` for every put on a key in the expression `key` (`*`, `**` allowed).

        `inline`: run it on the thread that received the message, for quick callbacks that never wait on
        the transport (see ZenohTransport.subscribe).
        """

    def queryable(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        """Answer requests on keys in the expression `key` with `handler(request payload)`."""

    def request(self, key: str, payload: bytes, timeout: float) -> bytes | None:
        """The first reply to `payload` on `key`, or None on timeout or when nothing answers."""

    def close(self) -> None:
        """Undeclare everything this transport declared and release its resources (idempotent)."""

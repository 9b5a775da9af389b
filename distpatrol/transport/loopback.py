"""In-process transport with Zenoh's semantics for our use: synchronous, in order, deterministic."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from distpatrol.transport.base import GuardedCallbacks, reply_bytes


def check_key(key: str, *, wildcards: bool) -> str:
    """Return `key` if it is a key expression of non-empty `/` chunks, else ValueError.

    With `wildcards`, a chunk may be `*` (exactly one chunk) or `**` (any number of chunks); other
    uses of `*`, and `$`, `?`, `#`, are refused.
    """
    chunks = key.split("/") if isinstance(key, str) else [""]
    for chunk in chunks:
        if not chunk or any(c in chunk for c in "$?#") or ("*" in chunk and not (wildcards and chunk in ("*", "**"))):
            raise ValueError(f"key expression {key!r}: bad chunk {chunk!r}")
    return key


def key_matches(expression: str, key: str) -> bool:
    """Whether the concrete `key` belongs to the key expression `expression`.

    Examples:
        >>> key_matches("a/*/c", "a/b/c"), key_matches("a/*", "a/b/c"), key_matches("a/**", "a")
        (True, False, True)
    """
    return _match(expression.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    return bool(chunks) and head in ("*", chunks[0]) and _match(rest, chunks[1:])


@dataclass(frozen=True, eq=False)
class _Entry:
    """A subscription or queryable: its transport, key expression and function."""

    owner: LoopbackTransport
    expression: str
    fn: Callable[..., Any]


class LoopbackBus:
    """The in-process router that LoopbackTransports share; entries match in declaration order."""

    def __init__(self):
        self.subscriptions: list[_Entry] = []
        self.queryables: list[_Entry] = []
        self._routes: dict[str, tuple[_Entry, ...]] = {}
        """key -> matching subscriptions, rebuilt after any change."""

    def publish(self, key: str, payload: bytes) -> None:
        """Call every matching subscriber's callback with (key, payload), in declaration order."""
        route = self._routes.get(key)
        if route is None:
            check_key(key, wildcards=False)
            route = self._routes[key] = tuple(e for e in self.subscriptions if key_matches(e.expression, key))
        for entry in route:
            entry.owner.delivered += 1
            entry.owner._guarded(entry.fn, key, payload)

    def query(self, key: str, payload: bytes) -> bytes | None:
        """The first successful reply of the matching queryables, or None."""
        check_key(key, wildcards=False)
        for entry in [e for e in self.queryables if key_matches(e.expression, key)]:
            ok, reply = entry.owner._guarded(reply_bytes, entry.fn, payload)
            if ok:
                return reply
        return None

    def add(self, entry: _Entry, queryable: bool) -> None:
        """Declare a subscription or a queryable."""
        (self.queryables if queryable else self.subscriptions).append(entry)
        self._routes.clear()

    def remove(self, owner: LoopbackTransport) -> None:
        """Undeclare everything `owner` declared."""
        self.subscriptions = [e for e in self.subscriptions if e.owner is not owner]
        self.queryables = [e for e in self.queryables if e.owner is not owner]
        self._routes.clear()


class LoopbackPublisher:
    """Publishes on one key of a LoopbackTransport."""

    def __init__(self, transport: LoopbackTransport, key: str):
        self.transport, self.key = transport, key

    def put(self, payload: bytes) -> None:
        """Deliver `payload` to every matching subscriber before returning."""
        if self.transport.closed:
            raise RuntimeError("put on a closed LoopbackTransport")
        self.transport.bus.publish(self.key, bytes(payload))


class LoopbackTransport(GuardedCallbacks):
    """A Transport on a LoopbackBus: what Zenoh does for distpatrol, in the caller's thread.

    `put` runs the matching callbacks before it returns; `request` runs the first matching
    queryable's handler (a handler that raises or returns no bytes gives no reply, as with Zenoh,
    and the next matching one is asked). Payloads are passed as bytes.
    """

    def __init__(self, bus: LoopbackBus):
        super().__init__()
        self.bus = bus
        self.closed = False
        self.delivered = 0
        """Payloads handed to this transport's subscriber callbacks."""

    def publisher(self, key: str) -> LoopbackPublisher:
        """A publisher on the concrete key `key`."""
        self._check_open()
        return LoopbackPublisher(self, check_key(key, wildcards=False))

    def subscribe(self, key: str, callback: Callable[[str, bytes], None], *, inline: bool = False) -> None:
        """Call `callback(key, payload)` for every put on a key in the expression `key`.

        Every callback runs inline here: in the publisher's `put`, before it returns (`inline` is moot).
        """
        self._check_open()
        self.bus.add(_Entry(self, check_key(key, wildcards=True), callback), queryable=False)

    def queryable(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        """Answer requests on keys in the expression `key` with `handler(payload)`."""
        self._check_open()
        self.bus.add(_Entry(self, check_key(key, wildcards=True), handler), queryable=True)

    def request(self, key: str, payload: bytes, timeout: float) -> bytes | None:
        """The reply of a queryable on `key`, or None when none answers (`timeout` is moot: replies are immediate)."""
        self._check_open()
        return self.bus.query(key, bytes(payload))

    def close(self) -> None:
        """Undeclare this transport's subscriptions and queryables (idempotent)."""
        if not self.closed:
            self.closed = True
            self.bus.remove(self)

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("LoopbackTransport is closed")

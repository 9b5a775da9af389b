"""The Zenoh transport: one session per process over TCP or TLS on explicit endpoints (the only module that imports zenoh)."""

from __future__ import annotations

import atexit
import json
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from distpatrol.transport.base import GuardedCallbacks, reply_bytes
from distpatrol.transport.endpoints import TlsFiles, check_endpoint, split_endpoint

MODES = ("peer", "client", "router")

#: Transports not closed yet; closed before the interpreter joins threads (see `_register_exit_hook`).
_OPEN: set[ZenohTransport] = set()
_OPEN_LOCK = threading.Lock()
_hook_registered = False


def _close_open_transports() -> None:
    for transport in list(_OPEN):
        transport.close()


def _register_exit_hook() -> None:
    """Have every open session closed before `threading._shutdown` joins the non-daemon threads (once).

    Zenoh runs each callback on a non-daemon thread that ends only when its session closes, so a
    plain `atexit` hook (which runs after that join) would never run and the process would hang.
    """
    global _hook_registered
    if not _hook_registered:
        getattr(threading, "_register_atexit", atexit.register)(_close_open_transports)
        _hook_registered = True


class ZenohPublisher:
    """A declared publisher: reliable, with blocking congestion control (a slow receiver back-pressures)."""

    def __init__(self, transport: ZenohTransport, publisher: zenoh.Publisher):
        self._transport, self._publisher = transport, publisher

    def put(self, payload: bytes) -> None:
        """Send `payload` (blocks while the link is congested)."""
        if self._transport.closed:
            raise RuntimeError("put on a closed ZenohTransport")
        self._publisher.put(payload)

    def wait_matching(self, timeout: float) -> bool:
        """Wait until a subscriber matches this publisher's key; False after `timeout` seconds without one."""
        return _poll(lambda: self._publisher.matching_status.matching, timeout)


class ZenohTransport(GuardedCallbacks):
    """A Transport on a Zenoh session opened by the constructor, in the process that builds it.

    Multicast scouting is off and every endpoint is explicit (`tcp/<host>:<port>`, or
    `tls/<host>:<port>` with `tls`); with no `listen` endpoints the session listens nowhere.
    Shared memory between processes of one host is off unless asked for (benchmarks across hosts
    see TCP). Callbacks and handlers run on Zenoh's
    threads, one thread per subscriber or queryable (an `inline` subscriber's on the network
    threads), so each sees every publisher's messages in order. `close`
    (also run at interpreter exit) undeclares everything and closes the session; what its
    publishers had not sent yet is lost.

    A receiver whose callback stalls holds up its sender (BLOCK) only so long: past Zenoh's
    `wait_before_close` for a blocked put, or its link lease, Zenoh closes the link and drops what
    was queued (measured: 5 s and 10 s by default). Both are set to `stall_timeout_s` here.

    Args:
        mode: "peer" (connect to other peers' listeners), "client" (connect to a router) or "router".
        listen: endpoints this session accepts connections on.
        connect: endpoints this session connects to.
        shared_memory: let large messages between processes of one host go through shared memory.
        stall_timeout_s: how long a link may stay stalled before Zenoh closes it.
        tls: the PEM files for `tls/` endpoints (then every endpoint must be one): the CA trusted,
            this session's certificate and key, and mTLS. Peers' names are verified against
            their certificates, and links close when a certificate expires.
    """

    def __init__(
        self, *, mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
        shared_memory: bool = False, stall_timeout_s: float = 60.0, tls: TlsFiles | None = None,
    ):
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {MODES}")
        if not stall_timeout_s > 0:
            raise ValueError(f"stall_timeout_s {stall_timeout_s!r}: expected > 0")
        self.mode = mode
        self.listen = tuple(check_endpoint(e) for e in listen)
        self.connect = tuple(check_endpoint(e) for e in connect)
        self.tls = tls
        tls_settings = _tls_settings(self.listen + self.connect, tls, listening=bool(self.listen))
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(mode))
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        config.insert_json5("transport/shared_memory/enabled", json.dumps(bool(shared_memory)))
        config.insert_json5("transport/link/tx/lease", str(round(stall_timeout_s * 1e3)))
        config.insert_json5(
            "transport/link/tx/queue/congestion_control/block/wait_before_close", str(round(stall_timeout_s * 1e6))
        )
        for key, value in tls_settings.items():
            config.insert_json5(key, json.dumps(value))
        self.closed = False
        self._lock = threading.Lock()
        self._declared: list = []
        self._session = zenoh.open(config)
        with _OPEN_LOCK:
            _register_exit_hook()
            _OPEN.add(self)

    def publisher(self, key: str) -> ZenohPublisher:
        """A reliable, blocking publisher on `key`."""
        publisher = self._declare(
            self._session.declare_publisher,
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        return ZenohPublisher(self, publisher)

    def subscribe(self, key: str, callback: Callable[[str, bytes], None], *, inline: bool = False) -> None:
        """Call `callback(key, payload)` for every sample on a key in the expression `key`.

        By default the callback runs on the subscriber's own thread, which Zenoh's network thread hands
        each sample to. `inline` runs it on the network thread itself: no hand-off (a thread wake-up
        and switch per message), but that link reads nothing more until the callback returns, and
        callbacks for different links (other publishers' sessions) may run at once. For quick,
        thread-safe callbacks that never wait on this transport: the replay service's ingest.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            self._guarded(callback, str(sample.key_expr), sample.payload.to_bytes())

        handler = zenoh.handlers.Callback(on_sample, indirect=not inline)
        self._declare(self._session.declare_subscriber, key, handler)

    def queryable(self, key: str, handler: Callable[[bytes], bytes]) -> None:
        """Answer queries on keys in the expression `key` with `handler(payload)` (no reply if it raises)."""

        def answer(query: zenoh.Query) -> None:
            payload = query.payload
            query.reply(query.key_expr, reply_bytes(handler, b"" if payload is None else payload.to_bytes()))

        def on_query(query: zenoh.Query) -> None:
            with query:  # finalises the query even when the handler raises
                self._guarded(answer, query)

        self._declare(self._session.declare_queryable, key, on_query)

    def request(self, key: str, payload: bytes, timeout: float) -> bytes | None:
        """The first successful reply to a query on `key`, or None when no queryable answers within `timeout` s."""
        if self.closed:
            raise RuntimeError("request on a closed ZenohTransport")
        replies = self._session.get(
            key, payload=payload, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
        )
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def wait_for_peers(self, n: int, timeout: float) -> bool:
        """Wait until the session is connected to `n` peers (routers, in client mode); False after `timeout` s."""
        info = self._session.info
        connected = info.routers_zid if self.mode == "client" else info.peers_zid
        return _poll(lambda: len(connected()) >= n, timeout)

    def close(self) -> None:
        """Undeclare every publisher, subscriber and queryable and close the session (idempotent)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            declared, self._declared = self._declared, []
        for entity in reversed(declared):
            entity.undeclare()
        self._session.close()
        with _OPEN_LOCK:
            _OPEN.discard(self)

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _declare(self, declare: Callable, key: str, *args, **kwargs):
        with self._lock:
            if self.closed:
                raise RuntimeError("ZenohTransport is closed")
            entity = declare(key, *args, **kwargs)
            self._declared.append(entity)
        return entity


def _tls_settings(endpoints: Sequence[str], tls: TlsFiles | None, *, listening: bool) -> dict[str, object]:
    """Zenoh 1.x config entries for `tls` (empty for plain TCP); ValueError when endpoints and `tls` disagree."""
    protocols = {split_endpoint(e)[0] for e in endpoints}
    if tls is None:
        if "tls" in protocols:
            raise ValueError("tls/ endpoints need tls=TlsFiles(...) (the CA, and a certificate and key to listen)")
        return {}
    if "tcp" in protocols:
        raise ValueError(f"with tls every endpoint must be tls/<host>:<port>, got {sorted(endpoints)}")
    if listening and not tls.certificate:
        raise ValueError("listening over TLS needs this session's certificate and private key")
    tls.check_files()
    link = "transport/link/tls/"
    settings: dict[str, object] = {
        "transport/link/protocols": ["tls"],  # nothing in clear, not even by a stray tcp/ locator
        link + "root_ca_certificate": tls.root_ca,
        link + "enable_mtls": tls.mtls,  # both ends: a connecting session sends its certificate only with it
        link + "verify_name_on_connect": True,
        link + "close_link_on_expiration": True,
    }
    if tls.certificate:
        for side in ("listen", "connect"):
            settings[f"{link}{side}_certificate"] = tls.certificate
            settings[f"{link}{side}_private_key"] = tls.private_key
    return settings


def _poll(ready: Callable[[], bool], timeout: float, every: float = 0.01) -> bool:
    """Call `ready` every `every` s until it holds (True) or `timeout` s pass (False)."""
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() >= deadline:
            return False
        time.sleep(every)
    return True

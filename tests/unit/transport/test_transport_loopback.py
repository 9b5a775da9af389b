"""The loopback transport: Zenoh's key matching, synchronous ordered delivery, request/reply, close, errors."""

from __future__ import annotations

import doctest
import logging

import pytest

from distpatrol.core import Transport
from distpatrol.transport import loopback
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport, check_key, key_matches


@pytest.mark.parametrize(
    ("expression", "key", "expected"),
    [
        ("a/b", "a/b", True),
        ("a/b", "a/c", False),
        ("a/*", "a/b", True),
        ("a/*", "a", False),
        ("a/*", "a/b/c", False),
        ("a/*/c", "a/b/c", True),
        ("a/**", "a", True),
        ("a/**", "a/b/c", True),
        ("**", "x/y", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/b/c", True),
        ("a/**/c", "a/b/d", False),
        ("a/*/**", "a", False),
        ("ab", "a", False),
    ],
)
def test_key_matching(expression, key, expected):
    assert key_matches(expression, key) is expected


@pytest.mark.parametrize("key", ["", "a//b", "/a", "a/", "a/b*", "a/$*", "a?b", "a#"])
def test_bad_key_expressions_are_refused(key):
    with pytest.raises(ValueError, match="key expression"):
        check_key(key, wildcards=True)


def test_concrete_keys_have_no_wildcards():
    check_key("a/**", wildcards=True)
    with pytest.raises(ValueError):
        check_key("a/*", wildcards=False)


def test_put_delivers_in_order_to_every_matching_subscriber():
    bus = LoopbackBus()
    sender, receiver = LoopbackTransport(bus), LoopbackTransport(bus)
    assert isinstance(receiver, Transport)
    got: list[tuple[str, str, bytes]] = []
    receiver.subscribe("run/transitions/*", lambda k, p: got.append(("one", k, p)))
    receiver.subscribe("run/**", lambda k, p: got.append(("all", k, p)))
    receiver.subscribe("run/other", lambda k, p: got.append(("other", k, p)))
    pub0, pub1 = sender.publisher("run/transitions/0"), sender.publisher("run/transitions/1")
    pub0.put(b"a")
    pub1.put(bytearray(b"b"))
    assert got == [("one", "run/transitions/0", b"a"), ("all", "run/transitions/0", b"a"),
                   ("one", "run/transitions/1", b"b"), ("all", "run/transitions/1", b"b")]
    assert all(type(p) is bytes for *_, p in got)
    assert receiver.delivered == 4 and sender.delivered == 0


def test_request_reaches_the_first_matching_queryable():
    bus = LoopbackBus()
    server, client = LoopbackTransport(bus), LoopbackTransport(bus)
    server.queryable("run/replay/sample", lambda p: p.upper())
    server.queryable("run/replay/*", lambda p: b"second")
    assert client.request("run/replay/sample", b"abc", timeout=1.0) == b"ABC"
    assert client.request("run/replay/other", b"abc", timeout=1.0) == b"second"
    assert client.request("run/nothing", b"abc", timeout=1.0) is None


def test_close_isolates_the_transport():
    bus = LoopbackBus()
    a, b = LoopbackTransport(bus), LoopbackTransport(bus)
    got = []
    b.subscribe("k", lambda k, p: got.append(p))
    b.queryable("q", lambda p: b"r")
    pub = a.publisher("k")
    pub.put(b"1")
    b.close()
    b.close()
    pub.put(b"2")
    assert got == [b"1"] and a.request("q", b"", 1.0) is None
    with pytest.raises(RuntimeError):
        b.subscribe("k", lambda k, p: None)
    a.close()
    with pytest.raises(RuntimeError):
        pub.put(b"3")


def test_raising_callbacks_are_counted_and_logged_once(caplog):
    bus = LoopbackBus()
    a, b = LoopbackTransport(bus), LoopbackTransport(bus)
    got = []
    b.subscribe("k", lambda k, p: 1 / 0)
    b.subscribe("k", lambda k, p: got.append(p))
    b.queryable("q", lambda p: 1 / 0)
    b.queryable("q", lambda p: "not bytes")
    with caplog.at_level(logging.ERROR, logger="distpatrol.transport"):
        for i in range(3):
            a.publisher("k").put(bytes([i]))
        assert a.request("q", b"", 1.0) is None
    assert got == [b"\x00", b"\x01", b"\x02"]
    assert b.handler_errors == 5 and a.handler_errors == 0
    assert len(caplog.records) == 1 and "ZeroDivisionError" in caplog.text


def test_deterministic_reentrant_delivery():
    bus = LoopbackBus()
    t = LoopbackTransport(bus)
    log = []
    echo = t.publisher("echo")
    t.subscribe("ping", lambda k, p: (log.append(p), echo.put(p + b"!")))
    t.subscribe("echo", lambda k, p: log.append(p))
    t.publisher("ping").put(b"x")
    assert log == [b"x", b"x!"]


def test_docstrings():
    assert doctest.testmod(loopback).failed == 0

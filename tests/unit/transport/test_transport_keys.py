"""Key expressions of a run and TCP endpoints."""

from __future__ import annotations

import doctest
import socket

import pytest

from distpatrol.transport import endpoints, keys
from distpatrol.transport.endpoints import check_endpoint, free_tcp_endpoint
from distpatrol.transport.keys import Keys


def test_every_key_lives_under_the_run_prefix():
    k = Keys("run-1.a_b")
    assert k.prefix == "distpatrol/run-1.a_b"
    assert k.transitions(4) == "distpatrol/run-1.a_b/transitions/4"
    assert k.transitions_all == "distpatrol/run-1.a_b/transitions/*"
    assert k.sample == "distpatrol/run-1.a_b/replay/sample"
    assert k.priorities == "distpatrol/run-1.a_b/replay/priorities"
    assert (k.params("qnet"), k.params("vae")) == ("distpatrol/run-1.a_b/params/qnet", "distpatrol/run-1.a_b/params/vae")
    assert k.vae_examples(0) == "distpatrol/run-1.a_b/vae/examples/0"
    assert k.vae_examples_all == "distpatrol/run-1.a_b/vae/examples/*"
    assert k.alive("worker", 2) == "distpatrol/run-1.a_b/alive/worker/2"
    assert k.alive("learner", "main") == "distpatrol/run-1.a_b/alive/learner/main"


@pytest.mark.parametrize("run", ["", "a/b", "a*", "x y", "é", "a$", 3])
def test_bad_run_names_are_refused(run):
    with pytest.raises(ValueError, match="run"):
        Keys(run)


def test_bad_arguments_are_refused():
    k = Keys("r")
    for bad in (-1, True, "1", 1.0):
        with pytest.raises(ValueError, match="worker"):
            k.transitions(bad)
    with pytest.raises(ValueError, match="net"):
        k.params("policy")
    with pytest.raises(ValueError, match="role"):
        k.alive("a/b", 1)
    with pytest.raises(ValueError, match="ident"):
        k.alive("worker", "**")


def test_transitions_worker_parses_only_this_runs_transition_keys():
    k = Keys("r")
    assert k.transitions_worker(k.transitions(12)) == 12
    for other in ("distpatrol/s/transitions/1", "distpatrol/r/transitions/x", "distpatrol/r/transitions/-1",
                  "distpatrol/r/transitions/1/2", "distpatrol/r/transitions/", "distpatrol/r/transitions/١"):
        assert k.transitions_worker(other) is None


def test_endpoints():
    assert check_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    assert check_endpoint("tcp/[::1]:80") == "tcp/[::1]:80"
    for bad in ("udp/127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:70000", "tcp/127.0.0.1:1#iface=lo",
                "tcp/127.0.0.1:1?x", "127.0.0.1:7447", "", None):
        with pytest.raises(ValueError, match="endpoint"):
            check_endpoint(bad)


def test_free_tcp_endpoint_can_be_bound():
    endpoint = free_tcp_endpoint()
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    assert host == "127.0.0.1"
    with socket.socket() as sock:
        sock.bind((host, int(port)))


def test_docstrings():
    assert doctest.testmod(keys).failed == 0 and doctest.testmod(endpoints).failed == 0

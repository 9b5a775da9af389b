"""Endpoint planning: transport.host auto, explicit and wildcard hosts, metrics hosts, client mode and the TLS keys."""

from __future__ import annotations

import pytest

from distpatrol.config.errors import ConfigError
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import tls_files
from distpatrol.launch.wiring import Listeners, metrics_hosts, plan_connects, plan_listeners, reported_endpoints

NODE = "10.20.30.40"  # the node a role runs on (not this machine's: ports come from `find_port`)


def cfg(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["backend=ray", *overrides])


def port_of(ports: dict[str, int]):
    """A find_port that records the host it was asked about and hands out 5000, 5001, ..."""
    def find(host: str) -> int:
        ports[host] = 5000 + len(ports)
        return ports[host]
    return find


def wire(c: ExperimentConfig, nodes: dict[str, str]) -> dict[str, list[str]]:
    """Every role's connect endpoints when the replay service and the learner run on `nodes[role]`."""
    reported: dict[str, list[str]] = {}
    for role in ("replay", "learner"):
        reported[role] = list(plan_listeners(c, role, nodes[role], find_port=lambda host: 7000).reported)
    return {role: plan_connects(c, role, reported) for role in ("replay", "learner", "worker", "driver")}


def test_the_defaults_bind_loopback_only():
    c = cfg()
    ports: dict[str, int] = {}
    planned = plan_listeners(c, "replay", NODE, find_port=port_of(ports))
    assert planned.bind == planned.reported == ("tcp/127.0.0.1:5000",) and ports == {"127.0.0.1": 5000}
    assert metrics_hosts(c, NODE) == ("127.0.0.1", "127.0.0.1")


def test_auto_binds_each_role_on_its_own_node_and_the_others_dial_what_it_reported():
    c = cfg("transport.host=auto", "transport.learner_port=7447")
    ports: dict[str, int] = {}
    replay = plan_listeners(c, "replay", "10.0.0.1", find_port=port_of(ports))
    learner = plan_listeners(c, "learner", "10.0.0.2", find_port=port_of(ports))
    assert replay.bind == replay.reported == ("tcp/10.0.0.1:5000",)
    assert learner.bind == learner.reported == ("tcp/10.0.0.2:7447",)  # a configured port is kept
    assert ports == {"10.0.0.1": 5000}  # a free port is looked for on the role's own node only
    for role in ("worker", "driver"):
        assert plan_listeners(c, role, NODE) == Listeners()  # they only dial
    assert wire(c, {"replay": "10.0.0.1", "learner": "10.0.0.2"}) == {
        "replay": [], "learner": ["tcp/10.0.0.1:7000"],
        "worker": ["tcp/10.0.0.1:7000", "tcp/10.0.0.2:7447"], "driver": ["tcp/10.0.0.2:7447"],
    }


def test_an_explicit_host_is_bound_and_reported_as_given_on_any_node():
    c = cfg("transport.host=10.9.9.9", "transport.replay_port=6000")
    planned = plan_listeners(c, "replay", NODE)
    assert planned.bind == planned.reported == ("tcp/10.9.9.9:6000",)
    assert wire(c, {"replay": NODE, "learner": "10.0.0.2"})["worker"] == ["tcp/10.9.9.9:6000", "tcp/10.9.9.9:7000"]


@pytest.mark.parametrize("section", ["transport", "metrics"])
@pytest.mark.parametrize("host", ["0.0.0.0", "'::'", "'[::]'"])
def test_a_wildcard_host_without_the_opt_in_is_a_config_error_naming_it(section, host):
    with pytest.raises(ConfigError, match=rf"{section}\.allow_wildcard: true") as error:
        cfg(f"{section}.host={host}")
    assert error.value.key == f"{section}.host"
    cfg(f"{section}.host={host}", f"{section}.allow_wildcard=true")  # with it, accepted


def test_a_wildcard_with_the_opt_in_listens_everywhere_and_reports_the_node_address():
    c = cfg("transport.host=0.0.0.0", "transport.allow_wildcard=true", "metrics.host='[::]'", "metrics.allow_wildcard=true")
    planned = plan_listeners(c, "learner", NODE, find_port=lambda host: 5555)
    assert planned.bind == ("tcp/0.0.0.0:5555",) and planned.reported == (f"tcp/{NODE}:5555",)
    assert metrics_hosts(c, NODE) == ("::", NODE)
    assert reported_endpoints(["tcp/[::]:1", "tls/10.1.1.1:2"], NODE) == (f"tcp/{NODE}:1", "tls/10.1.1.1:2")


def test_metrics_host_auto_is_the_node_address():
    assert metrics_hosts(cfg("metrics.host=auto"), NODE) == (NODE, NODE)
    assert metrics_hosts(cfg("metrics.host=10.1.1.1"), NODE) == ("10.1.1.1", "10.1.1.1")


def test_a_host_that_is_no_address_is_refused():
    with pytest.raises(ConfigError, match="transport.host: expected auto, an IP address or a host name"):
        cfg("transport.host='tcp/1.2.3.4:5'")


def test_client_mode_listens_nowhere_and_every_role_dials_the_router():
    c = cfg("transport.mode=client", "transport.router=tcp/10.0.0.9:7447", "transport.host=auto")
    assert all(plan_listeners(c, role, NODE).bind == () for role in ("replay", "learner", "worker", "driver"))
    assert set(map(tuple, wire(c, {"replay": NODE, "learner": NODE}).values())) == {("tcp/10.0.0.9:7447",)}


def test_a_role_whose_peer_has_not_reported_yet_is_refused():
    with pytest.raises(ValueError, match="worker connects to learner, which reported no endpoint"):
        plan_connects(cfg(), "worker", {"replay": ["tcp/127.0.0.1:1"]})
    with pytest.raises(ValueError, match="unknown role"):
        plan_connects(cfg(), "evaluator", {})


TLS = ("transport.protocol=tls", "transport.tls_root_ca=/pki/ca.pem", "transport.tls_certificate=/pki/{role}.pem",
       "transport.tls_private_key=/pki/{role}-key.pem")


def test_tls_endpoints_and_each_roles_own_certificate():
    c = cfg(*TLS, "transport.mtls=true", "transport.host=auto")
    assert plan_listeners(c, "replay", NODE, find_port=lambda host: 7447).reported == (f"tls/{NODE}:7447",)
    files = tls_files(c, "worker")
    assert (files.root_ca, files.certificate, files.private_key, files.mtls) == (
        "/pki/ca.pem", "/pki/worker.pem", "/pki/worker-key.pem", True)
    assert tls_files(cfg(), "worker") is None


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["transport.mtls=true"], "transport.mtls"),
        (["transport.tls_root_ca=/ca.pem"], "transport.tls_root_ca"),
        (["transport.protocol=tls"], "transport.tls_root_ca"),
        (["transport.protocol=tls", "transport.tls_root_ca=/ca.pem"], "transport.tls_certificate"),  # peers listen
        ([*TLS[:3]], "transport.tls_private_key"),
        ([*TLS, "transport.mode=client", "transport.router=tcp/10.0.0.9:7447"], "transport.router"),
        (["transport.mode=client", "transport.router=tls/10.0.0.9:7447"], "transport.router"),
    ],
)
def test_inconsistent_tls_keys_are_config_errors(overrides, key):
    with pytest.raises(ConfigError) as error:
        cfg(*overrides)
    assert error.value.key == key


def test_a_tls_client_without_mtls_needs_only_the_ca():
    c = cfg("transport.protocol=tls", "transport.tls_root_ca=/ca.pem", "transport.mode=client",
            "transport.router=tls/10.0.0.9:7447")
    assert tls_files(c, "driver").certificate == ""


@pytest.mark.zenoh
def test_a_hosted_replay_service_with_host_auto_reports_an_endpoint_one_can_dial():
    from distpatrol.launch.hosted import HostedReplay
    from distpatrol.transport.zenoh import ZenohTransport

    c = cfg("transport.host=auto", "metrics.host=auto")
    role = HostedReplay(c, 0, connect=[], node_ip="127.0.0.1")
    try:
        facts = role.describe()
        assert facts["node"] == "127.0.0.1" and facts["endpoints"] == list(role.transport.listen)
        assert facts["endpoints"][0].startswith("tcp/127.0.0.1:")
        assert facts["metrics"]["targets"] == [f"127.0.0.1:{role.metrics.port}"]
        with ZenohTransport(connect=facts["endpoints"]) as dialer:
            assert dialer.wait_for_peers(1, 10.0)
    finally:
        role.close()

"""deploy/ray/: both cluster-launcher YAMLs pass Ray's own schema, install torch CPU first, and the entrypoint composes a valid `distpatrol train`."""

from __future__ import annotations

import copy
import importlib.util
import json
import re
from pathlib import Path

import pytest
import yaml

from distpatrol.cli import build_parser
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig

ray = pytest.importorskip("ray")
jsonschema = pytest.importorskip("jsonschema")
from ray.autoscaler._private.commands import _bootstrap_config
from ray.autoscaler._private.util import prepare_config, validate_config

ROOT = Path(__file__).resolve().parents[3]
RAY = ROOT / "deploy" / "ray"
CLUSTERS = ["onprem.yaml", "aws.yaml"]
SCHEMA = json.loads((Path(ray.autoscaler.__file__).parent / "ray-schema.json").read_text())  # what validate_config uses


def cluster(name: str) -> dict:
    return yaml.safe_load((RAY / name).read_text())


def ray_validates(config: dict) -> dict:
    """What `ray up` checks before it touches a node: the JSON schema on the file, then on the filled-in config."""
    jsonschema.validate(config, SCHEMA)
    prepared = prepare_config(copy.deepcopy(config))
    validate_config(prepared)
    return prepared


@pytest.mark.parametrize("name", CLUSTERS)
def test_rays_schema_accepts_the_cluster_yaml(name):
    prepared = ray_validates(cluster(name))
    assert prepared["auth_mode"] == "token"
    assert prepared["head_node_type"] in prepared["available_node_types"]


def test_the_onprem_yaml_bootstraps_like_ray_up_would_without_ssh():
    config = _bootstrap_config(cluster("onprem.yaml"), no_config_cache=True)
    nodes = config["available_node_types"]["local.cluster.node"]
    workers = cluster("onprem.yaml")["provider"]["worker_ips"]
    assert nodes["min_workers"] == nodes["max_workers"] == len(workers)
    assert config["provider"]["head_ip"] == "HEAD_IP"  # the documented placeholders
    assert all(ip.startswith("WORKER_IP_") for ip in workers)


@pytest.mark.parametrize(
    "name, breakage",
    [
        ("onprem.yaml", lambda c: c.update(min_workers=2)),  # top-level min_workers: not in the schema
        ("onprem.yaml", lambda c: c.update(auth_mode="tokens")),
        ("onprem.yaml", lambda c: c["provider"].pop("type")),
        ("aws.yaml", lambda c: c["available_node_types"]["cpu_worker"].pop("node_config")),
        ("aws.yaml", lambda c: c["available_node_types"]["head"].update(instance_type="m6i.large")),
        ("aws.yaml", lambda c: c.update(setup_commands="pip install -e ~/distpatrol")),
    ],
)
def test_rays_schema_rejects_a_broken_copy(name, breakage):
    config = cluster(name)
    breakage(config)
    with pytest.raises(jsonschema.ValidationError):
        ray_validates(config)


def _pip_lines(commands: list[str]) -> list[str]:
    return [c for c in commands if re.search(r"\bpip install\b", c)]


@pytest.mark.parametrize("name", CLUSTERS)
def test_torch_cpu_is_installed_first_and_pinned_for_the_project(name):
    config = cluster(name)
    pips = _pip_lines(config["setup_commands"])
    torch = [i for i, c in enumerate(pips) if "torch==" in c]
    project = [i for i, c in enumerate(pips) if "~/distpatrol" in c and "-e" in c]
    assert torch and project and torch[0] < project[0]
    assert "--index-url https://download.pytorch.org/whl/cpu torch==2.13.0" in pips[torch[0]]
    for line in pips[torch[0] + 1:]:  # nothing after it may replace the CPU build
        assert "-c ~/distpatrol/deploy/ray/constraints-cpu.txt" in line, line
    assert any("torch.version.cuda is None" in c for c in config["setup_commands"])
    assert (RAY / "constraints-cpu.txt").read_text().split("\n")[-2] == "torch==2.13.0+cpu"
    assert f"'ray[default]=={ray.__version__}'" in " ".join(pips), "pin the Ray of this venv on the nodes"


def test_the_aws_gpu_node_installs_the_cuda_build_instead():
    gpu = cluster("aws.yaml")["available_node_types"]["gpu_worker"]
    pips = _pip_lines(gpu["worker_setup_commands"])
    torch = next(i for i, c in enumerate(pips) if "torch==" in c)
    project = next(i for i, c in enumerate(pips) if "-e ~/distpatrol" in c)
    assert torch < project
    assert "--index-url https://download.pytorch.org/whl/cu" in pips[torch] and "torch==2.13.0" in pips[torch]
    assert not any("constraints-cpu" in c for c in pips)


@pytest.mark.parametrize("name", CLUSTERS)
def test_ray_keeps_its_dashboard_on_the_heads_loopback_and_ships_the_checkout(name):
    config = cluster(name)
    text = (RAY / name).read_text()
    assert "0.0.0.0" not in text and "[::]" not in text
    head = " ".join(config["head_start_ray_commands"])
    assert "--head" in head and "--dashboard-host=127.0.0.1" in head
    assert all("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0" not in c for c in config["worker_start_ray_commands"])
    assert config["file_mounts"] == {"~/distpatrol": "."}
    assert ".gitignore" in config["rsync_filter"]


def test_aws_down_terminates_instead_of_stopping():
    assert cluster("aws.yaml")["provider"]["cache_stopped_nodes"] is False


# --- configs/cluster.yaml and the entrypoint ----------------------------------------------------


def entrypoint():
    spec = importlib.util.spec_from_file_location("distpatrol_ray_entrypoint", RAY / "entrypoint.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_cluster_config_joins_the_cluster_and_writes_to_shared_storage():
    cfg = load_config(ExperimentConfig, ROOT / "configs" / "cluster.yaml")
    assert cfg.backend == "ray" and cfg.ray.address == "auto"
    assert Path(cfg.run.out_dir).is_absolute()
    assert cfg.transport.host == "127.0.0.1" and cfg.metrics.host == "127.0.0.1"  # never a wildcard by default


@pytest.mark.parametrize(
    "router, expect",
    [
        ("auto", {"mode": "client", "router": "tcp/10.1.2.3:7447"}),
        ("tcp/zenoh-router.internal:7447", {"mode": "client", "router": "tcp/zenoh-router.internal:7447"}),
        ("none", {"mode": "peer", "host": "auto"}),
    ],
)
def test_the_entrypoint_builds_a_train_command_distpatrol_accepts(router, expect):
    ep = entrypoint()
    given = ["--config", "configs/cluster.yaml", "train.workers=4", "-o", "/mnt/distpatrol/runs/x", "--router", router]
    router_value, rest = ep.split_router(given)
    assert router_value == router and "--router" not in rest
    transport, endpoint = ep.transport_overrides(router_value, "10.1.2.3")
    assert (endpoint is not None) == (router == "auto")
    args = build_parser().parse_args(ep.train_args(ep.resolve_config(rest, [ROOT]), transport))
    assert args.out == Path("/mnt/distpatrol/runs/x")
    cfg = load_config(ExperimentConfig, args.config, args.overrides)
    assert cfg.backend == "ray" and cfg.ray.address == "auto" and cfg.train.workers == 4
    assert {k: getattr(cfg.transport, k) for k in expect} == expect


def test_the_entrypoint_lets_given_overrides_win_and_finds_the_config_in_the_checkout(tmp_path, monkeypatch):
    ep = entrypoint()
    monkeypatch.chdir(tmp_path)  # as under `ray submit`: run from the home folder, the checkout elsewhere
    args = ep.resolve_config(["--config", "configs/cluster.yaml", "ray.address=ray://head:10001"], [tmp_path / "none", ROOT])
    assert args[1] == str(ROOT / "configs" / "cluster.yaml")
    command = ep.train_args(args, ["transport.mode=peer", "transport.host=10.0.0.1"])
    cfg = load_config(ExperimentConfig, args[1], build_parser().parse_args(command).overrides)
    assert cfg.ray.address == "ray://head:10001"
    with pytest.raises(SystemExit):
        ep.transport_overrides("udp/1.2.3.4:1", "10.0.0.1")


def test_the_entrypoint_takes_the_node_address_from_the_environment(monkeypatch):
    monkeypatch.setenv("DISTPATROL_NODE_IP", "10.9.8.7")
    assert entrypoint().node_ip() == "10.9.8.7"

"""deploy/kuberay/: the RayCluster and the RayJob have the shape KubeRay (ray.io/v1) expects and run the Ray entrypoint.

No Kubernetes here: the manifests are read with yaml.safe_load and their structure is checked.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[3]
KUBERAY = ROOT / "deploy" / "kuberay"
ENTRYPOINT = "python /home/ray/distpatrol/deploy/ray/entrypoint.py --config configs/cluster.yaml"


def manifest(name: str) -> dict:
    docs = list(yaml.safe_load_all((KUBERAY / name).read_text()))
    assert len(docs) == 1
    return docs[0]


def cluster_specs() -> list[tuple[str, dict]]:
    return [("raycluster.yaml", manifest("raycluster.yaml")["spec"]), ("rayjob.yaml", manifest("rayjob.yaml")["spec"]["rayClusterSpec"])]


def containers(template: dict) -> list[dict]:
    return template["spec"]["containers"]


def test_the_manifests_are_ray_io_v1_objects():
    for name, kind in (("raycluster.yaml", "RayCluster"), ("rayjob.yaml", "RayJob")):
        doc = manifest(name)
        assert doc["apiVersion"] == "ray.io/v1" and doc["kind"] == kind
        assert re.fullmatch(r"[a-z0-9]([-a-z0-9]*[a-z0-9])?", doc["metadata"]["name"])  # a DNS-1123 label


def test_the_rayjob_runs_the_entrypoint_and_removes_its_cluster():
    spec = manifest("rayjob.yaml")["spec"]
    assert spec["entrypoint"] == ENTRYPOINT
    assert (ROOT / "deploy" / "ray" / "entrypoint.py").is_file() and (ROOT / "configs" / "cluster.yaml").is_file()
    assert spec["shutdownAfterJobFinishes"] is True and spec["ttlSecondsAfterFinished"] >= 0
    assert spec.get("submissionMode", "K8sJobMode") == "K8sJobMode"
    submitter = containers(spec["submitterPodTemplate"])[0]
    assert _token_env(submitter), "the submitter runs `ray job submit` and needs the token too"


def _token_env(container: dict) -> bool:
    env = {e["name"]: e for e in container.get("env", [])}
    return (
        env.get("RAY_AUTH_MODE", {}).get("value") == "token"
        and "secretKeyRef" in env.get("RAY_AUTH_TOKEN", {}).get("valueFrom", {})
        and "value" not in env["RAY_AUTH_TOKEN"]  # never the token itself in the manifest
    )


@pytest.mark.parametrize("name, spec", cluster_specs(), ids=lambda v: v if isinstance(v, str) else "")
def test_head_and_worker_groups_are_complete(name, spec):
    ray_version = spec["rayVersion"]
    import ray

    assert ray_version == ray.__version__, f"{name}: rayVersion differs from the Ray the project tests with"
    head = spec["headGroupSpec"]
    assert isinstance(head["rayStartParams"], dict)
    groups = [("head", head["template"])] + [(g["groupName"], g["template"]) for g in spec["workerGroupSpecs"]]
    for group in spec["workerGroupSpecs"]:
        assert {"groupName", "replicas", "minReplicas", "maxReplicas", "rayStartParams", "template"} <= set(group)
        assert 0 <= group["minReplicas"] <= group["replicas"] <= group["maxReplicas"]
        worker = containers(group["template"])[0]
        assert worker["lifecycle"]["preStop"]["exec"]["command"][-1] == "ray stop"
    ports = {p["name"]: p["containerPort"] for p in containers(head["template"])[0]["ports"]}
    assert ports == {"gcs-server": 6379, "dashboard": 8265, "client": 10001}
    images = set()
    for group_name, template in groups:
        container = containers(template)[0]
        images.add(container["image"])
        for limit in ("requests", "limits"):
            assert {"cpu", "memory"} <= set(container["resources"][limit]), f"{name} {group_name}: {limit}"
        assert _token_env(container), f"{name} {group_name}: token auth"
        mounts = {m["name"]: m["mountPath"] for m in container["volumeMounts"]}
        volumes = {v["name"]: v for v in template["spec"]["volumes"]}
        assert mounts["runs"] == "/mnt/distpatrol" and "persistentVolumeClaim" in volumes["runs"]
    assert len(images) == 1 and re.fullmatch(r"[\w.-]+(/[\w.-]+)+:[\w.-]+", images.pop())  # one pinned image


def test_the_shared_volume_is_where_the_cluster_config_writes_runs():
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig

    cfg = load_config(ExperimentConfig, ROOT / "configs" / "cluster.yaml")
    assert Path(cfg.run.out_dir).is_relative_to("/mnt/distpatrol")


def test_the_image_is_built_from_the_ray_base_of_the_same_version():
    import ray

    dockerfile = (ROOT / "deploy" / "docker" / "Dockerfile").read_text()
    assert f"FROM rayproject/ray:{ray.__version__}-py311-cpu" in dockerfile
    torch = dockerfile.index("download.pytorch.org/whl/cpu torch==2.13.0")
    assert torch < dockerfile.index("constraints-cpu.txt -e .")

"""Every role method the driver calls exists on the role's hosted class (what its Ray actor serves), checked before any run."""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path

from distpatrol.launch import hosted

ROOT = Path(__file__).resolve().parents[3]

#: The code that calls the roles through their actor handles.
CALLERS = [
    ROOT / "distpatrol/launch/distributed.py", ROOT / "distpatrol/launch/ray_backend.py",
    *sorted((ROOT / "distpatrol/chaos").glob("*.py")), ROOT / "tests/integration/test_ray_backend.py",
]

CLASSES = {name: cls for name, cls in vars(hosted).items() if inspect.isclass(cls) and issubclass(cls, hosted.HostedRole)}


def _methods(cls: type) -> set[str]:
    return {name for name, value in inspect.getmembers(cls, inspect.isfunction) if not name.startswith("_")}


def _calls(path: Path):
    """(class name or None, method, line) of every `HostedX.method` and `<role>.handle.method.remote` in `path`."""
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Attribute):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in CLASSES:
            yield node.value.id, node.attr, node.lineno
        elif node.attr == "remote" and isinstance(node.value, ast.Attribute) and isinstance(node.value.value, ast.Attribute) \
                and node.value.value.attr == "handle":
            yield None, node.value.attr, node.lineno


def test_every_role_method_the_driver_calls_is_a_method_of_its_hosted_class():
    served = set().union(*(_methods(cls) for cls in CLASSES.values()))
    found = []
    for path in CALLERS:
        for owner, method, line in _calls(path):
            known = _methods(CLASSES[owner]) if owner else served
            assert method in known, f"{path.relative_to(ROOT)}:{line}: {owner or 'a role'} has no method {method!r}"
            found.append(method)
    assert {"stats", "describe", "save", "snapshot", "restore", "drain_episodes", "set_ingest_delay"} <= set(found)


def test_each_role_has_one_hosted_class_with_its_own_methods():
    assert set(hosted.HOSTED) == {"replay", "learner", "worker"}
    assert {"snapshot", "restore", "set_ingest_delay"} <= _methods(hosted.HostedReplay)
    assert {"save", "restore", "continue_versions", "set_episodes", "take_loss"} <= _methods(hosted.HostedLearner)
    assert {"drain_episodes", "counters", "restore", "stop"} <= _methods(hosted.HostedWorker)
    assert not {"snapshot", "save", "drain_episodes"} & _methods(hosted.HostedRole)


def test_the_hosted_roles_answer_the_drivers_calls_in_process(tmp_path):
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig

    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["metrics.enabled=false", "transport.kind=loopback"])
    roles = [cls(cfg, 0, connect=[]) for cls in (hosted.HostedReplay, hosted.HostedLearner, hosted.HostedWorker)]
    replay, learner, worker = roles
    try:
        assert [r.describe()["role"] for r in roles] == ["replay", "learner", "worker"]
        assert all({"pid", "cpu_s"} <= set(r.stats()) for r in roles)
        worker.start()
        worker.step()
        counters = worker.counters()
        worker.restore(counters)
        assert worker.drain_episodes() == [] and worker.counters() == counters
        learner.set_episodes(3)
        assert learner.update() is None and math.isnan(learner.take_loss())  # no batch to train on yet
        saved = learner.save(str(tmp_path / "checkpoints" / "final"), {"episodes": 3})
        learner.continue_versions(4, 0)
        assert learner.restore(saved, 5, 0) == {"episodes": 3} and learner.stats()["version"] == 5
        assert isinstance(learner.weights_digest(), str)
        written = replay.snapshot(str(tmp_path / "replay" / "final"), 1)
        assert written["bytes"] > 0 and replay.restore(str(tmp_path / "replay" / "final"))["size"] == 0
        replay.set_ingest_delay(0.0)
    finally:
        for role in roles:
            role.close()

"""backend ray's placement-group bundles, checked without Ray: CPUs per role and the custom resources that place them."""

from __future__ import annotations

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.wiring import PLACEMENT_UNIT, role_bundles


def cfg(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["backend=ray", "train.workers=2", *overrides])


def test_without_resource_names_the_bundles_ask_for_cpus_only():
    assert role_bundles(cfg("ray.learner_gpus=1")) == [
        {"CPU": 0.25}, {"CPU": 0.75, "GPU": 1.0}, {"CPU": 0.5}, {"CPU": 0.5},  # replay, learner, two workers
    ]


def test_the_learner_and_replay_shards_ask_for_the_learner_resource_and_the_workers_for_the_worker_resource():
    c = cfg("replay.shards=2", "ray.learner_resource=head", "ray.worker_resource=actors")
    assert role_bundles(c) == [
        {"CPU": 0.25, "head": PLACEMENT_UNIT}, {"CPU": 0.25, "head": PLACEMENT_UNIT},  # the shards
        {"CPU": 0.75, "head": PLACEMENT_UNIT},
        {"CPU": 0.5, "actors": PLACEMENT_UNIT}, {"CPU": 0.5, "actors": PLACEMENT_UNIT},
    ]
    assert 0 < PLACEMENT_UNIT * 1000 <= 1.0  # a node started with {"NAME": 1} holds a thousand such bundles


def test_one_resource_alone_places_only_its_roles():
    bundles = role_bundles(cfg("ray.worker_resource=actors"))
    assert [sorted(b) for b in bundles] == [["CPU"], ["CPU"], ["CPU", "actors"], ["CPU", "actors"]]

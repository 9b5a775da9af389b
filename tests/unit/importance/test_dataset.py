"""The VAE dataset: manifest and chunks, disjoint split seeds, growing snapshots, inputs as at inference, resume."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from distpatrol.agents.heuristics.nrpp import NRPPlanner
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.importance import dataset as dataset_module
from distpatrol.importance.dataset import SPLITS, DatasetError, DatasetSpec, build_dataset, read_manifest
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.importance.files import sha256
from distpatrol.importance.missions import mission_env, quantise, snapshot_steps
from distpatrol.maps import load_lake
from distpatrol.models.vae_unet import VAEUNet, VAEUNetEstimator

TINY = ["env.map=random:3:24x32", "vae.snapshots=3", "vae.mission_steps=12", "vae.dataset_agents=3"]
COUNTS = {"train": 4, "val": 2, "test": 2}


def chunk_files(manifest: dict) -> dict:
    return {s: [c["files"] for c in manifest["splits"][s]["chunks"]] for s in SPLITS}


def tiny_spec(*overrides: str, benchmark: str = "algae_bloom") -> DatasetSpec:
    cfg = load_config(ExperimentConfig, None, [*TINY, *overrides])
    return DatasetSpec.from_config(cfg, benchmark, COUNTS, chunk=2)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    build_dataset(tiny_spec(), root, workers=1)
    return root


def test_manifest_lists_every_chunk_with_its_hash_and_the_settings(tiny):
    manifest = read_manifest(tiny)
    assert manifest["benchmark"] == "algae_bloom" and manifest["map"]["shape"] == [24, 32]
    assert manifest["snapshot_steps"] == [4, 8, 12] and manifest["complete"]
    assert manifest["settings"] == json.loads(json.dumps(tiny_spec().settings()))
    for split in SPLITS:
        chunks = manifest["splits"][split]["chunks"]
        assert sum(c["count"] for c in chunks) == COUNTS[split] == manifest["splits"][split]["count"]
        for chunk in chunks:
            for name, entry in chunk["files"].items():
                assert sha256(tiny / entry["path"]) == entry["sha256"]
                array = np.load(tiny / entry["path"], allow_pickle=False)
                assert array.dtype == np.uint8 and array.shape[0] == chunk["count"] and array.shape[2:] == (24, 32)
                if name == "visited":
                    assert set(np.unique(array)) <= {0, 1}
    assert not list(tiny.rglob("*.tmp"))


def test_split_seeds_are_disjoint_ranges(tiny):
    manifest = read_manifest(tiny)
    seeds = {s: set(range(*manifest["splits"][s]["seeds"])) for s in SPLITS}
    assert all(len(seeds[s]) == COUNTS[s] for s in SPLITS)
    assert not (seeds["train"] & seeds["val"] or seeds["train"] & seeds["test"] or seeds["val"] & seeds["test"])
    used = {s: {c["first_seed"] + i for c in manifest["splits"][s]["chunks"] for i in range(c["count"])} for s in SPLITS}
    assert used == seeds


def test_snapshots_grow_along_the_mission(tiny):
    split = DatasetSplit(tiny, "train")
    assert split.visited.shape == (4, 3, 24, 32) and split.truth.shape == (4, 1, 24, 32)
    counts = split.visited.reshape(4, 3, -1).sum(axis=-1)
    assert (np.diff(counts, axis=1) >= 0).all() and (counts[:, 0] > 0).all()
    assert (split.visited[:, 1:] >= split.visited[:, :-1]).all()  # a visited cell stays visited
    assert not split.visited[:, :, ~split.mask].any()
    assert (split.samples[split.visited == 0] == 0).all()
    np.testing.assert_allclose(split.fractions, [4 / 12, 8 / 12, 1.0])


def test_observation_equals_the_estimators_for_the_same_episode(tiny):
    torch.set_num_threads(1)
    spec = tiny_spec()
    lake = load_lake(spec.env.map)
    env_cfg = dataclasses.replace(spec.env, batch=2)
    reference = mission_env(env_cfg, spec.bench, lake)  # only for its ground truth object
    estimator = VAEUNetEstimator(VAEUNet(width=4), lake.mask, 2)
    env = VecPatrolEnv(env_cfg, lake, reference.ground_truth, estimator)
    manifest = read_manifest(tiny)
    chunk = manifest["splits"]["val"]["chunks"][0]
    env.reset(np.arange(2), seeds=np.arange(chunk["first_seed"], chunk["first_seed"] + 2, dtype=np.uint64))
    planner = NRPPlanner(env, seed=dataset_module.PLANNER_SEED)
    stored = DatasetSplit(tiny, "val")
    steps = snapshot_steps(spec.mission_steps, spec.snapshots)
    for t in range(1, steps[-1] + 1):
        env.step(planner.act(env))
        if t in steps:
            k = int(np.flatnonzero(steps == t)[0])
            obs = estimator.observation()
            np.testing.assert_array_equal(stored.visited[:, k], obs[:, 0].astype(np.uint8))
            np.testing.assert_array_equal(stored.samples[:, k], quantise(obs[:, 1]))
            batch_obs, truth = stored.batch(np.arange(2) * 3 + k)
            np.testing.assert_allclose(batch_obs, obs, atol=0.5 / 255)
            np.testing.assert_allclose(truth, env.ground_truth.field, atol=0.5 / 255)


class CutOff(Exception):
    """Stands for a run killed between two chunks."""


def test_resume_makes_only_the_missing_chunks(tiny, tmp_path, monkeypatch):
    root = tmp_path / "data"
    made, cut = [], [3]
    real = dataset_module.make_chunk

    def counting(task):
        made.append((task[2], task[3]))
        if len(made) in cut:
            raise CutOff  # the first run is cut off after two chunks
        return real(task)

    monkeypatch.setattr(dataset_module, "make_chunk", counting)
    with pytest.raises(CutOff):
        build_dataset(tiny_spec(), root, workers=1)
    partial = json.loads((root / "manifest.json").read_text())
    assert not partial["complete"] and len(partial["splits"]["train"]["chunks"]) == 2
    with pytest.raises(DatasetError, match="unfinished"):
        read_manifest(root)
    (root / partial["splits"]["train"]["chunks"][1]["files"]["truth"]["path"]).write_bytes(b"damaged")
    made.clear()
    cut.clear()
    build_dataset(tiny_spec(), root, workers=1)
    assert made == [("train", 1), ("val", 0), ("test", 0)]  # the damaged chunk and the two never made
    made.clear()
    final = build_dataset(tiny_spec(), root, workers=1)
    assert made == []  # nothing left to do
    assert chunk_files(final) == chunk_files(read_manifest(tiny))  # the same bytes as one straight run


def test_a_folder_of_other_settings_or_contents_is_refused(tiny, tmp_path):
    with pytest.raises(DatasetError, match=r"snapshots: 3 -> 2"):
        build_dataset(tiny_spec("vae.snapshots=2"), tiny, workers=1)
    with pytest.raises(DatasetError, match="counts.train: 4 -> 5"):
        build_dataset(dataclasses.replace(tiny_spec(), counts={**COUNTS, "train": 5}), tiny, workers=1)
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        build_dataset(tiny_spec(), tmp_path, workers=1)
    with pytest.raises(DatasetError, match="snapshots <= mission_steps"):
        tiny_spec("vae.snapshots=13")
    with pytest.raises(DatasetError, match="algae_bloom_dynamic needs paper"):
        tiny_spec("benchmark.algae_model=reference", benchmark="algae_bloom_dynamic")


def test_dynamic_algae_bloom_stores_the_truth_of_every_snapshot(tmp_path):
    spec = dataclasses.replace(tiny_spec(benchmark="algae_bloom_dynamic"), counts={"train": 2, "val": 1, "test": 0})
    build_dataset(spec, tmp_path, workers=1)
    split = DatasetSplit(tmp_path, "train")
    assert split.manifest["dynamic"] and split.truth.shape == (2, 3, 24, 32)
    assert DatasetSplit(tmp_path, "test").visited.shape == (0, 3, 24, 32)
    _, truth = split.batch(np.array([0, 2]))
    np.testing.assert_array_equal(truth[1], split.truth[0, 2] / np.float32(255.0))

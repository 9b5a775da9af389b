"""backend: local with replay.shards = 2: both shards fill, serve and take priorities; snapshots and resume per shard."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.local import train_local
from distpatrol.replay.snapshot import read_snapshot

ROOT = Path(__file__).resolve().parents[2]
SHARDED = ("train.workers=2", "replay.shards=2", "train.episodes=100000", "train.eval_every=100000",
           "train.checkpoint_every=100000")


def smoke(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, ROOT / "configs" / "smoke.yaml", [*SHARDED, *overrides])


def test_two_shards_fill_serve_and_take_priorities_and_snapshot_each_in_its_folder(tmp_path):
    record = train_local(smoke("learner.steps=30"), tmp_path, log=io.StringIO())
    replay = json.loads((tmp_path / "train_log.json").read_text())["replay"]
    shards = replay["shards"]
    assert len(shards) == 2 and replay["inserted"] == sum(s["inserted"] for s in shards)
    for stats in shards:
        assert stats["inserted"] > 0 and stats["samples_served"] > 0 and stats["priority_updates"] > 0, stats
        assert stats["dropped"] == {}
    assert json.loads((record.final_checkpoint / "state.json").read_text())["updates"] == 30
    for k in range(2):
        assert read_snapshot(tmp_path / "replay" / f"shard_{k}" / "final").meta["counters"]["inserted"] == shards[k]["inserted"]


def test_a_sharded_run_stopped_and_resumed_is_bitwise_the_run_never_stopped(tmp_path):
    whole = train_local(smoke("learner.steps=60"), tmp_path / "whole", log=io.StringIO()).final_checkpoint
    cut = train_local(smoke("learner.steps=30"), tmp_path / "cut", log=io.StringIO()).final_checkpoint
    log = io.StringIO()
    again = train_local(smoke("learner.steps=60"), tmp_path / "cut", resume=cut, log=log).final_checkpoint
    for k in range(2):
        assert f"replay restored from {tmp_path / 'cut' / 'replay' / f'shard_{k}' / 'final'}" in log.getvalue()
    for name in ("policy.safetensors", "target.safetensors", "optimizer.safetensors"):
        a, b = load_file(str(whole / name)), load_file(str(again / name))
        assert a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a), name
    state_a, state_b = (json.loads((c / "state.json").read_text()) for c in (whole, again))
    assert state_a == state_b and "shard_rng" in state_a["counters"]
    for k in range(2):
        ra, rb = (read_snapshot(tmp_path / run / "replay" / f"shard_{k}" / "final") for run in ("whole", "cut"))
        assert ra.meta == rb.meta and ra.arrays.keys() == rb.arrays.keys()
        assert all(np.array_equal(ra.arrays[key], rb.arrays[key]) for key in ra.arrays)

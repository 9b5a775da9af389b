"""Replay snapshots: a restored buffer holds, samples and grows exactly as the one it was taken from."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from distpatrol.config.schema import ReplayConfig
from distpatrol.launch.roles import newest_replay_snapshots
from distpatrol.replay import ReplayBuffer
from distpatrol.replay.snapshot import META_FILE, SnapshotError, capture, read_snapshot, restore, write_snapshot
from distpatrol.testing.replay_batches import StateShape, buffer_contents, random_step_batch

SHAPE = StateShape(n_agents=3, height=5, width=4, trail_length=2)


def _buffer(**replay) -> ReplayBuffer:
    config = ReplayConfig(**{"capacity": 300, "min_size": 8, "n_step": 3, **replay})
    return ReplayBuffer(config, n_agents=3, height=5, width=4, trail_length=2, gamma=0.9, seed=5)


def _feed(rb: ReplayBuffer, rng: np.random.Generator, steps: int, seqs: list[int]) -> list:
    """Add random batches from two workers, sample and write priorities back; returns the samples' indices."""
    drawn = []
    for _ in range(steps):
        worker = int(rng.integers(0, 2))
        rb.add(random_step_batch(rng, SHAPE, worker, seqs[worker], rng.permutation(3)[: rng.integers(1, 4)]))
        seqs[worker] += 1
        sample = rb.sample(16, 0.4)
        if sample is not None:
            drawn.append(sample.info.index.tolist())
            rb.update_priorities(sample.info.index, sample.info.generation, rng.random(16) * 3)
    return drawn


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), key
        else:
            assert a[key] == b[key], key


@pytest.mark.parametrize("prioritized", [True, False])
@pytest.mark.parametrize("steps", [0, 5, 400])  # empty, partly filled, wrapped around several times
def test_a_restored_buffer_goes_on_exactly_as_the_original(tmp_path, prioritized, steps):
    original, seqs = _buffer(prioritized=prioritized), [0, 0]
    _feed(original, np.random.default_rng(1), steps, seqs)
    write_snapshot(capture(original), tmp_path / "snap")
    restored = _buffer(prioritized=prioritized)
    restore(restored, read_snapshot(tmp_path / "snap"))
    _same(buffer_contents(restored), buffer_contents(original))
    assert restored.rng.bit_generator.state == original.rng.bit_generator.state
    # the same traffic afterwards: the same samples and the same contents
    assert _feed(restored, np.random.default_rng(2), 200, list(seqs)) == _feed(original, np.random.default_rng(2), 200, list(seqs))
    _same(buffer_contents(restored), buffer_contents(original))


def test_a_snapshot_holds_only_plain_arrays_and_json(tmp_path):
    rb = _buffer()
    _feed(rb, np.random.default_rng(0), 50, [0, 0])
    folder = write_snapshot(capture(rb), tmp_path / "snap")
    for path in folder.glob("*.npy"):
        assert np.load(path, allow_pickle=False).dtype.hasobject is False
    assert json.loads((folder / META_FILE).read_text())["format"] == "distpatrol-replay/1"
    # only the written part of the state ring is kept
    assert np.load(folder / "storage.state_records.npy").shape[0] == rb.storage.state_writer.filled < rb.storage.states


def test_a_buffer_of_another_shape_is_refused_and_left_as_it_was(tmp_path):
    rb = _buffer()
    _feed(rb, np.random.default_rng(0), 50, [0, 0])
    snapshot = capture(rb)
    other = _buffer(capacity=600)
    before = buffer_contents(other)
    with pytest.raises(SnapshotError, match="capacity = 300, this buffer has 600"):
        restore(other, snapshot)
    _same(buffer_contents(other), before)
    del snapshot.arrays["writer.generation"]
    with pytest.raises(SnapshotError, match=r"writer.generation.npy is missing"):
        restore(_buffer(), snapshot)


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / "storage.transitions.npy").write_bytes(b"cut"), "storage.transitions.npy: its size or sha256"),
    (lambda f: (f / "manifest.json").unlink(), "no manifest.json"),
    (lambda f: (f / META_FILE).unlink(), "replay.json is missing"),
])
def test_damaged_snapshots_are_refused_naming_the_file(tmp_path, damage, message):
    rb = _buffer()
    _feed(rb, np.random.default_rng(0), 20, [0, 0])
    folder = write_snapshot(capture(rb), tmp_path / "snap")
    damage(folder)
    with pytest.raises(SnapshotError, match=message):
        read_snapshot(folder)


#: The child of the kill test: a replay service that snapshots a filled buffer over and over, as a run does.
_SNAPSHOTTING = """
import sys
from pathlib import Path
import numpy as np
from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import ReplayBuffer
from distpatrol.replay.service import ReplayService
from distpatrol.testing.replay_batches import StateShape, random_step_batch
from distpatrol.transport.codec import Codec, Limits
from distpatrol.transport.keys import Keys
shape, rng = StateShape(n_agents=3, height=40, width=40, trail_length=2), np.random.default_rng(0)
rb = ReplayBuffer(ReplayConfig(capacity=20000, min_size=8), n_agents=3, height=40, width=40, trail_length=2, gamma=0.9)
for seq in range(800):
    rb.add(random_step_batch(rng, shape, 0, seq, np.arange(8)))
service = ReplayService(rb, Codec(Limits(n_agents=3, height=40, width=40, trail_length=2)), Keys("kill"))
replay = Path(sys.argv[1])
for n in range(1, 100000):
    service.snapshot(str(replay / f"episode_{n:06d}"), keep=2)
    service.snapshot(str(replay / "periodic"), keep=2)  # replaced in place
    print(n, flush=True)
"""


def test_kill_9_while_snapshotting_leaves_only_complete_snapshots_and_the_newest_restores(tmp_path):
    rng = np.random.default_rng(0)
    for _ in range(5):
        child = subprocess.Popen([sys.executable, "-c", _SNAPSHOTTING, str(tmp_path / "replay")], stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline()  # a snapshot of each kind written
        time.sleep(float(rng.uniform(0.0, 0.4)))
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        found = newest_replay_snapshots(tmp_path)
        assert found
        for folder in found:  # every folder in sight is whole: none half written, none half deleted
            read_snapshot(folder)
        fresh = ReplayBuffer(ReplayConfig(capacity=20000, min_size=8), n_agents=3, height=40, width=40, trail_length=2, gamma=0.9)
        restore(fresh, read_snapshot(found[0]))
        assert len(fresh) > 0

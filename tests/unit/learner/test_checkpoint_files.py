"""Atomic checkpoints: a manifest of sha256s written last, refusals that name the file, and kill -9 mid-write."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from distpatrol.config.schema import LearnerConfig
from distpatrol.learner.checkpoint import (
    MANIFEST_FILE,
    OPTIMIZER_FILE,
    STATE_FILE,
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
    verify_checkpoint,
)
from distpatrol.learner.learner import Learner

#: Builds the learner of these tests (also in the subprocess of the kill test).
LEARNER = """
import dataclasses, numpy as np
from distpatrol.config.schema import LearnerConfig
from distpatrol.learner.learner import Learner
def learner():
    cfg = dataclasses.replace(LearnerConfig(), device="cpu", threads=1)
    return Learner(config=cfg, preset="fast", input_shape=(5, 28, 30), navigation=np.full((28, 30), 255, np.uint8),
                   layout="paper", seed=3)
"""


def learner() -> Learner:
    cfg = dataclasses.replace(LearnerConfig(), device="cpu", threads=1)
    nav = np.full((28, 30), 255, dtype=np.uint8)
    return Learner(config=cfg, preset="fast", input_shape=(5, 28, 30), navigation=nav, layout="paper", seed=3)


def test_a_restored_optimizer_steps_bitwise_as_the_original(tmp_path):
    """The moments come back laid out like their (channels_last) parameters, which the fused Adam step needs."""
    import torch

    original, restored = learner(), learner()
    torch.manual_seed(0)
    for _ in range(2):
        for p in original.online.parameters():
            p.grad = torch.randn_like(p)
        original.optimizer.step()
    load_checkpoint(save_checkpoint(tmp_path / "ck", original, {}), restored)
    grads = [torch.randn_like(p) for p in original.online.parameters()]
    for net in (original, restored):
        for p, g in zip(net.online.parameters(), grads, strict=True):
            p.grad = g.clone()
        net.optimizer.step()
    assert all(torch.equal(a, b) for a, b in zip(original.online.parameters(), restored.online.parameters(), strict=True))
    moments = [(original.optimizer.state[a], restored.optimizer.state[b])
               for a, b in zip(original.online.parameters(), restored.online.parameters(), strict=True)]
    assert all(torch.equal(x[k], y[k]) and x[k].stride() == y[k].stride() for x, y in moments for k in x)


def test_a_checkpoint_lists_every_file_and_leaves_no_partial_folder(tmp_path):
    folder = save_checkpoint(tmp_path / "checkpoints" / "final", learner(), {"episodes": 1})
    files = json.loads((folder / MANIFEST_FILE).read_text())["files"]
    assert set(files) == {p.name for p in folder.iterdir()} - {MANIFEST_FILE}
    verify_checkpoint(folder)
    save_checkpoint(folder, learner(), {"episodes": 2})  # replacing it
    assert load_checkpoint(folder, learner()) == {"episodes": 2}
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["final"]


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / OPTIMIZER_FILE).write_bytes((f / OPTIMIZER_FILE).read_bytes()[:-10]), "optimizer.safetensors: its size"),
    (lambda f: (f / STATE_FILE).write_text((f / STATE_FILE).read_text().replace('"updates": 0', '"updates": 7')), "state.json: its size or sha256"),
    (lambda f: (f / OPTIMIZER_FILE).unlink(), "optimizer.safetensors is missing"),
    (lambda f: (f / MANIFEST_FILE).unlink(), "no manifest.json"),
    (lambda f: (f / MANIFEST_FILE).write_text("{"), "unreadable manifest"),
])
def test_damaged_checkpoints_are_refused_naming_the_file(tmp_path, damage, message):
    folder = save_checkpoint(tmp_path / "ck", learner(), {})
    damage(folder)
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(folder, learner())


def test_the_newest_complete_checkpoint_is_the_latest(tmp_path):
    for episode in (10, 20, 30):
        save_checkpoint(tmp_path / "checkpoints" / f"episode_{episode:06d}", learner(), {"episodes": episode})
    newest = tmp_path / "checkpoints" / "episode_000030"
    (newest / OPTIMIZER_FILE).write_bytes(b"cut")
    (tmp_path / "checkpoints" / ".partial-episode_000040-1").mkdir()
    assert latest_checkpoint(tmp_path).name == "episode_000020"
    for name in ("episode_000010", "episode_000020"):
        (tmp_path / "checkpoints" / name / MANIFEST_FILE).unlink()
    with pytest.raises(FileNotFoundError, match="no complete checkpoint"):
        latest_checkpoint(tmp_path)


def test_kill_9_while_writing_never_leaves_a_checkpoint_that_loads_partially(tmp_path):
    script = LEARNER + f"""
from pathlib import Path
from distpatrol.learner.checkpoint import save_checkpoint
run, lrn = Path({str(tmp_path)!r}), learner()
for episode in range(1, 100000):
    save_checkpoint(run / "checkpoints" / f"episode_{{episode:06d}}", lrn, {{"episodes": episode}})
    save_checkpoint(run / "checkpoints" / "final", lrn, {{"episodes": episode}})
    print(episode, flush=True)
"""
    rng = np.random.default_rng(0)
    for _ in range(4):
        child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline()  # at least one checkpoint written
        time.sleep(float(rng.uniform(0.0, 0.3)))
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        found = latest_checkpoint(tmp_path)
        counters = load_checkpoint(found, learner())
        assert counters["episodes"] >= 1
    save_checkpoint(tmp_path / "checkpoints" / "final", learner(), {})  # and the next writer clears what was cut short
    assert not list((tmp_path / "checkpoints").glob(".partial-final-*"))

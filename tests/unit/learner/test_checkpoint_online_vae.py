"""The online VAE in a checkpoint: weights, Adam, RNG, counters and its example ring back to the bit; old and bad files."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest
import torch

from distpatrol.config.schema import LearnerConfig, VAEConfig
from distpatrol.learner.checkpoint import (
    MANIFEST_FILE,
    STATE_FILE,
    VAE_EXAMPLES_FILE,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from distpatrol.learner.learner import Learner
from distpatrol.learner.online_vae import OnlineVAE
from distpatrol.models.vae_step import VAEUpdate
from distpatrol.models.vae_unet import VAEUNet

SIDE = 16


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def learner() -> Learner:
    cfg = dataclasses.replace(LearnerConfig(), device="cpu", threads=1)
    nav = np.full((28, 30), 255, dtype=np.uint8)
    return Learner(config=cfg, preset="fast", input_shape=(5, 28, 30), navigation=nav, layout="paper", seed=3)


def online_vae(buffer: int = 4) -> OnlineVAE:
    """A width-2 VAE on 16 x 16 maps that updates on every Q update and never publishes."""
    torch.manual_seed(0)
    update = VAEUpdate(VAEUNet(width=2), np.ones((SIDE, SIDE), bool), lr=1e-3, weights=(1.0, 0.1, 0.0),
                       perceptual="none", device=torch.device("cpu"))
    cfg = dataclasses.replace(VAEConfig(), online_every=1, online_batch=2, online_buffer=buffer, weights_every=1000)
    return OnlineVAE(update, cfg, height=SIDE, width=SIDE, seed=5)


def trained(examples: int = 6) -> OnlineVAE:
    """An online VAE after `examples` examples (its ring wrapped) and two updates."""
    vae = online_vae()
    rng = np.random.default_rng(0)
    shape = (examples, SIDE, SIDE)
    vae.buffer.add(rng.random(shape) < 0.3, rng.random(shape, dtype=np.float32), rng.random(shape, dtype=np.float32))
    assert vae.after_q_update(1) and vae.after_q_update(2)
    return vae


def reseal(folder) -> None:
    """Rewrite the manifest for the files now in `folder` (as a checkpoint written so would have it)."""
    files = {p.name: {"bytes": p.stat().st_size, "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
             for p in sorted(folder.iterdir()) if p.name != MANIFEST_FILE}
    (folder / MANIFEST_FILE).write_text(json.dumps({"files": files}))


def test_the_ring_its_counters_and_the_rng_come_back_and_the_next_update_is_bitwise_the_same(tmp_path):
    original = trained()
    folder = save_checkpoint(tmp_path / "ck", learner(), {}, vae=original)
    restored = online_vae()
    load_checkpoint(folder, learner(), restored)
    assert (restored.buffer.received, restored.buffer.dropped, len(restored.buffer)) == (6, 2, 4)
    assert np.array_equal(restored.buffer.obs, original.buffer.obs) and np.array_equal(restored.buffer.truth, original.buffer.truth)
    assert restored.stats() == original.stats()
    torch.manual_seed(9)
    original.after_q_update(3)
    torch.manual_seed(9)
    restored.after_q_update(3)
    assert original.loss == restored.loss
    a, b = original.update.model.state_dict(), restored.update.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_checkpoint_from_before_the_ring_was_kept_restores_the_rest_and_starts_the_ring_empty(tmp_path):
    original = trained()
    folder = save_checkpoint(tmp_path / "ck", learner(), {"episodes": 3}, vae=original)
    state = json.loads((folder / STATE_FILE).read_text())
    del state["vae"]["examples_received"]
    (folder / STATE_FILE).write_text(json.dumps(state))
    (folder / VAE_EXAMPLES_FILE).unlink()
    reseal(folder)
    restored = online_vae()
    assert load_checkpoint(folder, learner(), restored) == {"episodes": 3}
    assert len(restored.buffer) == restored.buffer.received == 0
    assert (restored.updates, restored.rng.bit_generator.state) == (original.updates, original.rng.bit_generator.state)
    assert not restored.after_q_update(3)  # waits for online_batch new examples


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / VAE_EXAMPLES_FILE).write_bytes((f / VAE_EXAMPLES_FILE).read_bytes()[:-10]),
     "vae_examples.safetensors: its size or sha256 differs"),
    (lambda f: (f / VAE_EXAMPLES_FILE).unlink(), "vae_examples.safetensors is missing"),
    (lambda f: ((f / VAE_EXAMPLES_FILE).write_bytes(b"\x08" + bytes(20)), reseal(f)),  # sealed, but not safetensors
     "vae_examples.safetensors: the VAE example ring cannot be restored"),
])
def test_a_damaged_ring_file_is_refused_naming_it(tmp_path, damage, message):
    folder = save_checkpoint(tmp_path / "ck", learner(), {}, vae=trained())
    damage(folder)
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(folder, learner(), online_vae())


def test_a_ring_of_another_size_is_refused_naming_the_file_and_the_shapes(tmp_path):
    folder = save_checkpoint(tmp_path / "ck", learner(), {}, vae=trained())
    with pytest.raises(CheckpointError, match=r"vae_examples.safetensors: .*obs: \(4, 2, 16, 16\) float32, this ring of 8"):
        load_checkpoint(folder, learner(), online_vae(buffer=8))

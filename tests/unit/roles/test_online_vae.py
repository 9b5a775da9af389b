"""Online VAE training (vae.online): examples flow to the learner, it trains and broadcasts, workers load; checkpoints keep it."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.errors import ConfigError
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.local import train_local
from distpatrol.launch.roles import (
    env_facts,
    make_env_actor,
    make_learner_actor,
    make_replay_service,
)
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport

@pytest.fixture
def cfg(tiny_vae):
    lake, weights = tiny_vae
    return load_config(ExperimentConfig, "configs/smoke.yaml", [
        f"env.map={lake}", "env.estimator=vae_unet", f"env.estimator_weights={weights}", "replay.min_size=16",
        "learner.batch_size=8", "vae.online=true", "vae.examples_every=2", "vae.online_every=2", "vae.online_batch=4",
        "vae.online_buffer=8", "vae.weights_every=2", "vae.perceptual=none", "vae.threads=1",
    ])


def _model_bytes(actor) -> bytes:
    return weights_to_bytes(actor.worker.env.estimator.model)


def test_workers_send_examples_learner_trains_and_workers_load_the_newest_version(cfg):
    bus = LoopbackBus()
    facts = env_facts(cfg)
    make_replay_service(cfg, LoopbackTransport(bus), facts=facts)
    learner = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=facts)
    actor = make_env_actor(cfg, 0, LoopbackTransport(bus), facts=facts)
    initial = _model_bytes(actor)
    assert weights_to_bytes(learner.vae.update.model) == initial  # both start from env.estimator_weights
    actor.start()
    for _ in range(40):
        actor.step()
        learner.update()
    stats, worker = learner.stats(), actor.stats()
    assert stats["vae_examples_received"] == worker["vae_examples_sent"] > 0
    assert stats["vae_examples_dropped"] == stats["vae_examples_received"] - cfg.vae.online_buffer > 0
    assert stats["vae_updates"] >= 4 and np.isfinite(stats["vae_loss"])
    assert stats["vae_weights_published"] == stats["vae_version"] == stats["vae_updates"] // cfg.vae.weights_every
    assert stats["dropped"] == {}
    actor.step()  # loads the weights published during the last update
    assert worker["vae_version"] <= actor.vae.version == stats["vae_version"]
    assert actor.stats()["vae_weights_applied"] >= 2
    published = weights_to_bytes(learner.vae.update.model)
    assert _model_bytes(actor) == published != initial
    assert actor.worker.env.estimator.model.training is False  # loading weights keeps the estimator in eval mode


def test_checkpoint_and_restore_keep_the_vae_weights_optimizer_and_version(cfg, tmp_path):
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", [*_overrides(cfg), "learner.steps=40", "train.episodes=1000"])
    train_local(cfg, tmp_path / "run", log=io.StringIO())
    final = tmp_path / "run" / "checkpoints" / "final"
    assert (final / "vae.safetensors").is_file() and (final / "vae_optimizer.safetensors").is_file()
    bus = LoopbackBus()
    facts = env_facts(cfg)
    fresh = make_learner_actor(cfg, LoopbackTransport(bus), prefetch=0, facts=facts)
    before = weights_to_bytes(fresh.vae.update.model)
    fresh.restore(str(final))
    vae = fresh.vae
    assert vae.updates > 0 and vae.version == vae.updates // cfg.vae.weights_every
    assert weights_to_bytes(vae.update.model) != before
    moments = vae.update.optimizer.state_dict()["state"]
    assert moments and all(int(slot["step"]) == vae.updates for slot in moments.values())
    # a saved-and-restored VAE is the same to the bit, weights and Adam moments
    again = make_learner_actor(cfg, LoopbackTransport(LoopbackBus()), prefetch=0, facts=facts)
    fresh.save(str(tmp_path / "again"), {"episodes": 0})
    again.restore(str(tmp_path / "again"))
    assert weights_to_bytes(again.vae.update.model) == weights_to_bytes(vae.update.model)
    for a, b in zip(again.vae.update.optimizer.state_dict()["state"].values(), moments.values(), strict=True):
        assert all(torch.equal(a[k], b[k]) for k in ("exp_avg", "exp_avg_sq"))
    # workers restored whole, all on the learner's last version, get nothing again; one on another version gets a newer one
    version = again.vae.version
    again.workers_restored([version, version])
    again.publish_weights()
    assert (again.vae.version, again.vae.weights_published) == (version, vae.weights_published)
    again.restore(str(tmp_path / "again"))
    again.workers_restored([version, 0])
    again.publish_weights()
    assert again.vae.version == version + 1
    # the restored weights go out with the next Q-network weights, under a newer version
    worker = make_env_actor(cfg, 0, LoopbackTransport(bus), facts=facts)
    fresh.publish_weights()
    worker.start()
    assert worker.vae.version == vae.version and _model_bytes(worker) == weights_to_bytes(vae.update.model)


def _overrides(cfg) -> list[str]:
    v, e = cfg.vae, cfg.env
    return [f"env.map={e.map}", "env.estimator=vae_unet", f"env.estimator_weights={e.estimator_weights}",
            "replay.min_size=16", "learner.batch_size=8", "vae.online=true", f"vae.examples_every={v.examples_every}",
            f"vae.online_every={v.online_every}", f"vae.online_batch={v.online_batch}", f"vae.online_buffer={v.online_buffer}",
            f"vae.weights_every={v.weights_every}", "vae.perceptual=none"]


def test_online_needs_the_vae_estimator():
    with pytest.raises(ConfigError, match="vae.online: online VAE training needs env.estimator vae_unet"):
        load_config(ExperimentConfig, "configs/smoke.yaml", ["vae.online=true"])

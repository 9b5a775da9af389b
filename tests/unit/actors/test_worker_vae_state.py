"""An online-VAE worker's state: its VAE weights, version, step count and estimator noise restored, it steps on identically."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.actors.worker_state import capture_actor, restore_actor
from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import env_facts, make_codec, make_env_actor, make_keys
from distpatrol.models.vae_unet import VAEUNet
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport
from distpatrol.types import WeightsMsg

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def cfg(tiny_vae):
    lake, weights = tiny_vae
    return load_config(ExperimentConfig, "configs/smoke.yaml", [
        f"env.map={lake}", "env.estimator=vae_unet", f"env.estimator_weights={weights}", "vae.online=true",
        "vae.examples_every=3", "simulate.epsilon=0.5",
    ])


class Station:
    """An actor on its own bus, with a hand on the VAE weights key and an ear on the examples it sends."""

    def __init__(self, cfg):
        bus = LoopbackBus()
        self.actor = make_env_actor(cfg, 0, LoopbackTransport(bus))
        self.codec, keys = make_codec(cfg, env_facts(cfg)), make_keys(cfg)
        other = LoopbackTransport(bus)
        self.vae_weights = other.publisher(keys.params("vae"))
        self.examples: list[bytes] = []
        other.subscribe(keys.vae_examples_all, lambda key, payload: self.examples.append(payload))

    def publish_vae(self, version: int, scale: float) -> None:
        """Broadcast the estimator's VAE weights scaled by `scale` as `version`."""
        model = VAEUNet(width=2)
        model.load_state_dict({k: v * scale if v.is_floating_point() else v
                               for k, v in self.actor.vae.estimator.model.state_dict().items()})
        self.vae_weights.put(self.codec.encode_weights(WeightsMsg(version=version, blob=weights_to_bytes(model)), "vae"))

    def steps(self, n: int) -> list[tuple]:
        out = []
        for _ in range(n):
            self.actor.step()
            out.append((self.actor.worker.env.estimator.predict().tobytes(), self.actor.worker.env.state().idleness.tobytes()))
        return out


def _vae_bytes(actor) -> bytes:
    return weights_to_bytes(actor.vae.estimator.model)


def _midway(cfg) -> Station:
    """A station 8 steps in, on VAE version 3 and with version 4 received but not loaded yet."""
    station = Station(cfg)
    station.actor.worker.policy.epsilon[:] = 0.5
    station.actor.start()
    station.steps(4)
    station.publish_vae(3, 0.9)
    station.steps(4)
    station.publish_vae(4, 1.1)
    return station


def test_a_restored_actor_holds_the_vae_weights_and_version_and_steps_on_identically(cfg):
    original = _midway(cfg)
    arrays, values = capture_actor(original.actor)
    assert original.actor.vae.version == values["vae.version"] == 4  # the weights received are loaded first
    fresh = Station(cfg)
    assert _vae_bytes(fresh.actor) != _vae_bytes(original.actor)
    restore_actor(fresh.actor, arrays, values)
    assert _vae_bytes(fresh.actor) == _vae_bytes(original.actor)
    assert fresh.actor.vae.stats() == original.actor.vae.stats() and fresh.actor.env_steps == original.actor.env_steps == 8
    assert fresh.steps(10) == original.steps(10)  # the estimator's noise and the example schedule go on alike
    assert fresh.examples == original.examples[-len(fresh.examples):] and fresh.examples


def test_a_state_saved_without_the_vae_leaves_the_estimators_starting_weights(cfg):
    arrays, values = capture_actor(_midway(cfg).actor)
    fresh = Station(cfg)
    starting = _vae_bytes(fresh.actor)
    restore_actor(fresh.actor, {k: v for k, v in arrays.items() if not k.startswith("vae.")},
                  {k: v for k, v in values.items() if not k.startswith("vae.")})
    assert _vae_bytes(fresh.actor) == starting and fresh.actor.vae.version == 0
    assert fresh.actor.worker.seq == values["worker.seq"]


def test_vae_weights_that_do_not_fit_are_refused(cfg):
    arrays, values = capture_actor(_midway(cfg).actor)
    name = next(k for k in arrays if k.startswith("vae.") and k.endswith(".weight"))
    arrays[name] = np.zeros((1, 1), np.float32)
    with pytest.raises(ValueError, match="worker state: the VAE-UNet estimator does not fit"):
        restore_actor(Station(cfg).actor, arrays, values)

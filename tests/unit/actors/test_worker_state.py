"""A worker's whole state: captured mid-episode and restored into a fresh worker, it steps on identically."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.actors.worker_state import capture_worker, restore_worker
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import make_env_actor
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport


def _worker(*overrides: str):
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["simulate.epsilon=0.5", *overrides])
    return make_env_actor(cfg, 0, LoopbackTransport(LoopbackBus())).worker


def _steps(worker, n: int) -> list[tuple]:
    out = []
    for _ in range(n):
        batches, finished = worker.step()
        out.append((batches[0].actions.tobytes(), batches[0].state.idleness.tobytes(), batches[0].rewards.tobytes(),
                    [f["score"] for f in finished]))
    return out


@pytest.mark.parametrize("overrides", [(), ("env.benchmark=algae_bloom", "env.dynamic=true")])
def test_a_restored_worker_steps_exactly_as_the_original(overrides):
    original = _worker(*overrides)
    original.policy.epsilon[:] = 0.5  # random moves draw from the policy's RNG
    original.start()
    _steps(original, 7)  # mid-episode
    arrays, values = capture_worker(original)
    fresh = _worker(*overrides)
    restore_worker(fresh, arrays, values)
    assert _steps(fresh, 60) == _steps(original, 60)  # through the end of the episode and into the next
    assert fresh.seq == original.seq and fresh.episodes_started == original.episodes_started


def test_a_state_saved_by_another_config_is_refused():
    original = _worker()
    original.start()
    arrays, values = capture_worker(original)
    with pytest.raises(ValueError, match="saved with env.n_agents = 2, this worker has 3"):
        restore_worker(_worker("env.n_agents=3"), arrays, values)
    arrays = {**arrays, "env.no_such.thing": np.zeros(1)}
    with pytest.raises(ValueError, match="env.no_such.thing has no place"):
        restore_worker(_worker(), arrays, values)

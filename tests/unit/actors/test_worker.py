"""EnvWorker: StepBatches, sequence numbers, epsilon per episode, versioned weights."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import torch

from distpatrol.actors.worker import EnvWorker
from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.agents.dqn.schedules import epsilon_at
from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.schema import AgentConfig
from distpatrol.testing.envs import make_env
from distpatrol.types import WeightsMsg


def make_worker(batch=3, max_distance=12.0, total=20):
    mask = np.zeros((28, 30), dtype=bool)
    mask[1:-1, 1:-1] = True
    env = make_env(mask, batch=batch, n_agents=2, max_distance=max_distance, d_safe=1.0)
    net = DuelingQNetwork(5, 28, 30, "fast")
    policy = QPolicy(net, batch, device=torch.device("cpu"), seed=1)
    agent = AgentConfig(epsilon_start=1.0, epsilon_end=0.0, epsilon_fraction=0.5)
    return EnvWorker(worker_id=7, env=env, policy=policy, agent=agent, total_episodes=total), net


def test_batches_carry_transitions_and_new_episodes():
    worker, _ = make_worker()
    first = worker.start()
    assert first.first.all() and first.seq == 0 and first.worker == 7 and not first.valid.any()
    seqs = [first.seq]
    finished_total = 0
    for _ in range(12):
        was_active = worker.env.active.copy()
        batches, finished = worker.step()
        seqs += [b.seq for b in batches]
        step = batches[0]
        assert not step.first.any()
        np.testing.assert_array_equal(step.valid, was_active & (step.actions >= 0))
        if finished:
            finished_total += len(finished)
            assert len(batches) == 2 and batches[1].first.all()
            assert len(batches[1].lakes) == len(finished)
            assert all(0 <= f["score"] and 0 <= f["coverage"] <= 1 for f in finished)
    assert finished_total > 0
    assert seqs == list(range(len(seqs)))


def test_epsilon_follows_the_schedule_per_episode():
    worker, _ = make_worker(batch=2, total=20)
    worker.start()
    assert list(worker.lake_epsilon) == [epsilon_at(worker.agent, 0, 20), epsilon_at(worker.agent, 1, 20)]
    while worker.episodes_started < 6:
        worker.step()
    assert worker.lake_epsilon.min() < 1.0
    np.testing.assert_array_equal(worker.policy.epsilon, worker.lake_epsilon)


def test_weights_apply_only_when_newer():
    worker, net = make_worker()
    other = copy.deepcopy(net)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(1.0)
    assert worker.set_weights(WeightsMsg(version=2, blob=weights_to_bytes(other)))
    assert worker.version == 2
    torch.testing.assert_close(worker.policy.net.value[2].weight, other.value[2].weight)
    assert not worker.set_weights(WeightsMsg(version=2, blob=weights_to_bytes(net)))
    torch.testing.assert_close(worker.policy.net.value[2].weight, other.value[2].weight)


def test_same_seed_same_transitions():
    a, net = make_worker()
    b, _ = make_worker()
    b.policy.net.load_state_dict(net.state_dict())
    a.start(), b.start()
    for _ in range(6):
        ba, _ = a.step()
        bb, _ = b.step()
        for x, y in zip(ba, bb):
            for f in dataclasses.fields(x):
                va, vb = getattr(x, f.name), getattr(y, f.name)
                if f.name == "state":
                    for g in ("idleness", "estimate", "positions", "active", "trail"):
                        np.testing.assert_array_equal(getattr(va, g), getattr(vb, g))
                else:
                    np.testing.assert_array_equal(va, vb)

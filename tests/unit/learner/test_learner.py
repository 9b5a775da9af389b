"""Learner updates, target networks, versioned weights, checkpoints and the Q policy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.bench.learner import synthetic_sample
from distpatrol.config.schema import LearnerConfig
from distpatrol.learner.checkpoint import load_checkpoint, save_checkpoint
from distpatrol.learner.learner import Learner
from distpatrol.testing.envs import make_env
from distpatrol.types import Sample


def learner(**overrides) -> Learner:
    cfg = dataclasses.replace(LearnerConfig(), device="cpu", threads=1, **overrides)
    nav = np.full((28, 30), 255, dtype=np.uint8)
    return Learner(config=cfg, preset="fast", input_shape=(5, 28, 30), navigation=nav, layout="paper", seed=3)


def sample(batch=8, seed=0) -> Sample:
    return synthetic_sample(batch, 28, 30, 3, 10, np.random.default_rng(seed))


def test_double_dqn_target_and_priorities():
    lrn = learner(lr=1e-9)
    s = sample()
    obs, nxt = lrn.planes(s.state, s.agent), lrn.planes(s.next_state, s.agent)
    with torch.no_grad():
        q = lrn.online(obs)[torch.arange(8), torch.from_numpy(s.action)]
        best = lrn.online(nxt).argmax(1)
        target = torch.from_numpy(s.reward) + torch.from_numpy(s.discount) * lrn.target(nxt)[torch.arange(8), best]
    expected = (target - q).abs().numpy()
    metrics, priorities = lrn.step(s)
    np.testing.assert_allclose(priorities, expected, rtol=1e-4, atol=1e-6)
    assert metrics["loss"] == pytest.approx(float(((target - q) ** 2).mean()), rel=1e-4)
    _, squared = learner(lr=1e-9, priority="squared").step(s)
    np.testing.assert_allclose(squared, expected**2, rtol=1e-3, atol=1e-6)


def test_updates_fit_a_terminal_reward():
    lrn = learner(lr=3e-3)
    s = dataclasses.replace(sample(), discount=np.zeros(8, np.float32), reward=np.full(8, 2.0, np.float32))
    for _ in range(150):
        metrics, _ = lrn.step(s)
    assert metrics["td_abs"] < 0.1


def test_hard_target_copy_every_period_of_episodes():
    lrn = learner(target_period=10)
    lrn.step(sample())
    assert not torch.equal(lrn.online.value[2].weight, lrn.target.value[2].weight)
    lrn.on_episodes(9)
    assert lrn.target_copies == 0
    lrn.on_episodes(25)
    assert lrn.target_copies == 2
    assert torch.equal(lrn.online.value[2].weight, lrn.target.value[2].weight)


def test_soft_target_moves_towards_online():
    lrn = learner(target_update="soft", target_tau=0.5)
    before = lrn.target.value[2].weight.clone()
    lrn.step(sample())
    after = lrn.target.value[2].weight
    online = lrn.online.value[2].weight
    torch.testing.assert_close(after, 0.5 * before + 0.5 * online)


def test_gradient_clipping_reports_the_norm():
    metrics, _ = learner(grad_clip=0.5).step(sample())
    assert np.isfinite(metrics["grad_norm"])


def test_checkpoint_round_trip(tmp_path):
    a = learner()
    for i in range(3):
        a.step(sample(seed=i))
    a.on_episodes(600)
    save_checkpoint(tmp_path / "ck", a, {"episodes": 600})
    b = learner()
    counters = load_checkpoint(tmp_path / "ck", b)
    assert counters == {"episodes": 600} and b.updates == 3 and b.target_copies == a.target_copies
    for x, y in zip(a.online.state_dict().values(), b.online.state_dict().values()):
        torch.testing.assert_close(x, y)
    ma, _ = a.step(sample(seed=9))
    mb, _ = b.step(sample(seed=9))
    assert ma["loss"] == pytest.approx(mb["loss"], rel=1e-6)  # optimizer state restored too


def test_policy_from_checkpoint_acts_safely(tmp_path, open_lake_28x30):
    lrn = learner()
    save_checkpoint(tmp_path / "ck", lrn, {})
    env = make_env(open_lake_28x30, batch=2, n_agents=3, d_safe=2.0)
    env.reset()
    policy = QPolicy.from_checkpoint(tmp_path, env, device="cpu")
    for _ in range(5):
        actions = policy.act(env)
        assert env.action_mask()[np.arange(2)[:, None], np.arange(3), np.maximum(actions, 0)][actions >= 0].all()
        env.step(actions)
    values = policy.q_values(env.observations, env.active)
    expected = env.consensus(values.astype(np.float64)).actions
    np.testing.assert_array_equal(policy.act(env), expected)


def test_policy_rejects_a_network_of_another_shape(tmp_path, open_lake_28x30):
    save_checkpoint(tmp_path / "ck", learner(), {})
    bigger = np.zeros((30, 32), dtype=bool)
    bigger[1:-1, 1:-1] = True
    env = make_env(bigger, batch=1, n_agents=2)
    with pytest.raises(ValueError, match="planes"):
        QPolicy.from_checkpoint(tmp_path / "ck", env, device="cpu")


@pytest.fixture
def open_lake_28x30() -> np.ndarray:
    mask = np.zeros((28, 30), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask

"""The dueling Q-network presets and the epsilon/beta schedules."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.schedules import beta_at, epsilon_at
from distpatrol.config.schema import AgentConfig, ReplayConfig


def test_fast_preset_is_under_a_million_parameters_at_the_default_map():
    net = DuelingQNetwork(5, 57, 60, "fast")
    assert net.n_params < 1_000_000
    assert net(torch.zeros(3, 5, 57, 60, dtype=torch.uint8)).shape == (3, 8)


def test_paper_preset_follows_the_published_layers():
    net = DuelingQNetwork(4, 20, 22, "paper")
    convs = [m for m in net.encoder if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [16, 32, 64] and all(c.stride == (1, 1) for c in convs)
    first = net.trunk[0]
    assert isinstance(first, torch.nn.Linear) and first.in_features == 64 * 14 * 16 and first.out_features == 1024
    assert isinstance(net.trunk[1], torch.nn.Linear)  # no activation after the 1024-unit layer


def test_paper_preset_has_the_authors_180_million_parameters():
    assert 180.5e6 < DuelingQNetwork(5, 57, 60, "paper").n_params < 181.5e6


def test_dueling_head_centres_the_advantages():
    net = DuelingQNetwork(5, 30, 30, "fast")
    x = torch.rand(4, 5, 30, 30)
    h = net.trunk(net.encoder(x))
    q = net(x)
    torch.testing.assert_close(q.mean(dim=1), net.value(h).squeeze(1))


def test_unknown_preset_is_rejected():
    with pytest.raises(ValueError, match="unknown network preset"):
        DuelingQNetwork(5, 16, 16, "huge")


def test_epsilon_schedules():
    cfg = AgentConfig(epsilon_start=1.0, epsilon_end=0.05, epsilon_fraction=0.5)
    assert epsilon_at(cfg, 0, 1000) == 1.0
    assert epsilon_at(cfg, 250, 1000) == pytest.approx(0.525)
    assert epsilon_at(cfg, 500, 1000) == pytest.approx(0.05) and epsilon_at(cfg, 900, 1000) == pytest.approx(0.05)
    exp = dataclasses.replace(cfg, epsilon_schedule="exponential")
    assert epsilon_at(exp, 250, 1000) == pytest.approx((1.0 * 0.05) ** 0.5)


def test_beta_anneals_to_final():
    cfg = ReplayConfig(beta0=0.4, beta_final=1.0, beta_fraction=0.9)
    assert beta_at(cfg, 0, 100) == 0.4
    assert beta_at(cfg, 45, 100) == pytest.approx(0.7)
    assert beta_at(cfg, 95, 100) == 1.0


def test_too_small_map_is_a_clear_error():
    with pytest.raises(ValueError, match="at least 28x28"):
        DuelingQNetwork(5, 20, 40, "fast")

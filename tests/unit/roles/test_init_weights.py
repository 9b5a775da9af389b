"""agent.init_weights: the learner starts from trained weights, checked against the network the run trains."""

from __future__ import annotations

import pytest
import torch

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.errors import InputError, MissingFileError
from distpatrol.launch.roles import env_facts, make_learner_actor
from distpatrol.launch.train import train
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport


def _cfg(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", list(overrides))


def _trained(tmp_path, cfg: ExperimentConfig, preset: str | None = None) -> DuelingQNetwork:
    torch.manual_seed(123)
    net = DuelingQNetwork(*env_facts(cfg).planes, preset or cfg.agent.network)
    (tmp_path / "run").mkdir()
    save_network(net, tmp_path / "run" / POLICY_FILE, layout=cfg.env.observation)
    return net


def test_the_learner_starts_from_the_named_weights_in_both_networks(tmp_path):
    net = _trained(tmp_path, _cfg())
    cfg = _cfg(f"agent.init_weights={tmp_path / 'run'}")
    learner = make_learner_actor(cfg, LoopbackTransport(LoopbackBus()), prefetch=0).learner
    for name, tensor in net.state_dict().items():
        assert torch.equal(learner.online.state_dict()[name].cpu(), tensor), name
        assert torch.equal(learner.target.state_dict()[name].cpu(), tensor), name
    fresh = make_learner_actor(_cfg(), LoopbackTransport(LoopbackBus()), prefetch=0).learner
    assert not all(torch.equal(fresh.online.state_dict()[k].cpu(), v) for k, v in net.state_dict().items())


def test_weights_of_another_network_stop_training_before_any_role_starts(tmp_path):
    cfg = _cfg()
    other = "paper" if cfg.agent.network == "fast" else "fast"
    _trained(tmp_path, cfg, preset=other)
    bad = _cfg(f"agent.init_weights={tmp_path / 'run'}")
    with pytest.raises(InputError, match=rf"agent.init_weights: .* holds a {other} network"):
        train(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(MissingFileError, match="agent.init_weights: .*nowhere"):
        make_learner_actor(_cfg(f"agent.init_weights={tmp_path / 'nowhere'}"), LoopbackTransport(LoopbackBus()), prefetch=0)

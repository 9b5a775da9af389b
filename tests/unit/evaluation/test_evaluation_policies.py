"""resolve_policy and method_label: random, planners, checkpoints, and the error for anything else."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.core import Policy
from distpatrol.evaluation.policies import PLANNERS, RANDOM_EPSILON, method_label, resolve_policy
from distpatrol.launch.envs import make_vec_env

SMOKE = Path(__file__).resolve().parents[3] / "configs" / "smoke.yaml"


@pytest.fixture(scope="module")
def env():
    """The smoke config's env."""
    cfg = load_config(ExperimentConfig, SMOKE)
    return make_vec_env(cfg.env, cfg.benchmark, seed=0)


def resolve(spec, env):
    """resolve_policy with the evaluation defaults."""
    return resolve_policy(spec, env, seed=3, vrp_time_limit_s=0.5)


def test_random_is_a_random_safe_fleet(env):
    policy = resolve("random", env)
    assert isinstance(policy, RandomSafePolicy) and policy.epsilon == RANDOM_EPSILON
    env.reset()
    actions = policy.act(env)
    assert actions.shape == (env.batch, env.n_agents)


@pytest.mark.parametrize("spec", ["dqn", "greedy2", "no/such/run", ""])
def test_unknown_specs_list_what_is_accepted(env, spec):
    with pytest.raises(ValueError, match="expected 'random', a planner .*greedy.*checkpoint"):
        resolve(spec, env)
    with pytest.raises(ValueError, match="unknown method"):
        method_label(spec, "myopic")


@pytest.mark.parametrize("name", PLANNERS)
def test_planner_names_build_planners(env, name):
    policy = resolve(name, env)
    assert isinstance(policy, Policy)
    env.reset()
    policy.reset(np.arange(env.batch))
    assert np.asarray(policy.act(env)).shape == (env.batch, env.n_agents)


def save_checkpoint(env, folder: Path) -> Path:
    """An untrained policy for `env` saved as a checkpoint folder."""
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network

    folder.mkdir(parents=True, exist_ok=True)
    net = DuelingQNetwork(*env.observation_shape, "fast")
    return save_network(net, folder / POLICY_FILE, layout=env.cfg.observation)


@pytest.mark.parametrize("fleet", [2, 3, 6])
def test_a_checkpoint_path_builds_a_greedy_q_policy_for_any_fleet(env, tmp_path, fleet):
    from distpatrol.agents.dqn.policy import QPolicy

    file = save_checkpoint(env, tmp_path / "run" / "checkpoints" / "ep-10")  # saved with the smoke fleet of 2
    other = make_vec_env(replace(env.cfg, n_agents=fleet, start_separation=2.0), seed=0)
    for spec in (str(file), str(tmp_path / "run")):
        policy = resolve(spec, other)
        assert isinstance(policy, QPolicy) and (policy.epsilon == 0).all()
        other.reset()
        actions = policy.act(other)
        assert actions.shape == (other.batch, fleet)
        assert other.action_mask()[np.arange(other.batch)[:, None], np.arange(fleet), np.maximum(actions, 0)][actions >= 0].all()


def test_labels_carry_the_estimator(tmp_path):
    run = tmp_path / "run-7"
    run.mkdir()
    (run / "final.safetensors").write_bytes(b"")
    assert method_label("greedy", "myopic") == "greedy+myopic"
    assert method_label("random", "vae") == "random+vae"
    assert method_label(str(run), "myopic") == "drl:run-7+myopic"
    assert method_label(str(run / "final.safetensors"), "myopic") == "drl:final+myopic"


@pytest.mark.parametrize("module, spec", [("distpatrol.agents.heuristics", "vrp"), ("distpatrol.agents.dqn.policy", ".")])
def test_a_missing_module_is_named(env, monkeypatch, module, spec):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(ImportError, match=module.replace(".", r"\.")):
        resolve(spec, env)

"""run_paired: every method patrols the same episodes; per-step logs are NaN after an episode ends."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.env.metrics import METRICS
from distpatrol.evaluation.runner import run_paired
from distpatrol.launch.envs import make_vec_env

SMOKE = Path(__file__).resolve().parents[3] / "configs" / "smoke.yaml"


@pytest.fixture(scope="module")
def cfg() -> ExperimentConfig:
    """The smoke config."""
    return load_config(ExperimentConfig, SMOKE)


def env_factory(cfg, built=None):
    """make_env(B) over the smoke config, remembering the batch sizes it was asked for."""

    def make_env(batch):
        if built is not None:
            built.append(batch)
        return make_vec_env(replace(cfg.env, batch=batch), cfg.benchmark, seed=cfg.run.seed)

    return make_env


class Recording:
    """A random safe fleet that records what every episode started from."""

    name = "recording"

    def __init__(self, env, seed, starts):
        self.env = env
        self.inner = RandomSafePolicy(env.batch, env.n_agents, epsilon=0.3, seed=seed)
        self.starts = starts

    def reset(self, index):
        """Record the seeds, start positions and ground truth of the new episodes."""
        self.inner.reset(index)
        env = self.env
        for b in index:
            self.starts.append((int(env.episode_seeds[b]), env.positions[b].copy(), env.ground_truth.field[b].copy()))

    def act(self, env):
        """Random safe actions."""
        return self.inner.act(env)


def run_recorded(cfg, methods, *, episodes, batch, built=None):
    """run_paired with a Recording policy per method (policy seed from the method name's last char)."""
    starts = {m: [] for m in methods}
    logs = run_paired(
        env_factory(cfg, built),
        lambda m, env: Recording(env, int(m[-1]), starts[m]),
        methods, episodes=episodes, seed=500, batch=batch,
    )
    return logs, starts


def test_every_method_sees_the_same_episodes(cfg):
    built = []
    logs, starts = run_recorded(cfg, ["a1", "b2", "c3"], episodes=5, batch=2, built=built)
    assert sorted(set(built)) == [1, 2]  # batches of 2, 2, 1: one env per distinct batch size
    expected = list(range(500, 505))
    for m, log in logs.items():
        assert log.seeds.tolist() == expected
        assert [s for s, _, _ in starts[m]] == expected
    ref = starts["a1"]
    for m in ("b2", "c3"):
        for (_, pos_a, truth_a), (_, pos_b, truth_b) in zip(ref, starts[m]):
            np.testing.assert_array_equal(pos_a, pos_b)
            np.testing.assert_array_equal(truth_a, truth_b)
    assert not np.array_equal(logs["a1"].final["score"], logs["b2"].final["score"])  # policies differ


def test_same_policy_gives_the_same_log_whatever_runs_before(cfg):
    logs, _ = run_recorded(cfg, ["x7", "y7"], episodes=3, batch=3)
    for k in METRICS:
        np.testing.assert_array_equal(logs["x7"].steps[k], logs["y7"].steps[k])
    np.testing.assert_array_equal(logs["x7"].visited, logs["y7"].visited)
    np.testing.assert_array_equal(logs["x7"].monitored, logs["y7"].monitored)


def test_steps_are_nan_after_the_episode_ends(cfg):
    logs, _ = run_recorded(cfg, ["r1"], episodes=4, batch=3)
    log = logs["r1"]
    env = env_factory(cfg)(1)
    lengths = log.final["steps"].astype(int)
    assert log.steps["score"].shape == (4, env.max_steps + 1)
    assert lengths.max() < env.max_steps  # every row has padding
    for e, n in enumerate(lengths):
        for k in METRICS:
            row = log.steps[k][e]
            assert np.isfinite(row[: n + 1]).all()
            assert np.isnan(row[n + 1 :]).all()
            assert row[n] == log.final[k][e]
        np.testing.assert_array_equal(log.steps["steps"][e, : n + 1], np.arange(n + 1))
    assert log.steps["score"][:, 0].tolist() == [0.0] * 4  # idleness starts at 0


def test_counts_agent_steps_and_visits(cfg):
    logs, _ = run_recorded(cfg, ["r1"], episodes=3, batch=2)
    log = logs["r1"]
    n_agents = cfg.env.n_agents
    assert log.agent_steps == len(log.visited) - 3 * n_agents  # starts + one position per move
    assert log.monitored.shape == env_factory(cfg)(1).mask.shape
    assert log.monitored.sum() > 0 and log.wall_s > 0
    mask = env_factory(cfg)(1).mask
    assert mask[log.visited[:, 0], log.visited[:, 1]].all()
    assert (log.monitored[~mask] == 0).all()


def test_progress_lines_and_argument_errors(cfg):
    lines = []
    run_paired(
        env_factory(cfg), lambda m, env: RandomSafePolicy(env.batch, env.n_agents), ["rnd"],
        episodes=3, seed=0, batch=2, progress=lines.append,
    )
    assert [line.split()[:3] for line in lines] == [["rnd", "2/3", "episodes"], ["rnd", "3/3", "episodes"]]
    with pytest.raises(ValueError, match="distinct"):
        run_paired(env_factory(cfg), None, ["a", "a"], episodes=1, seed=0)
    with pytest.raises(ValueError, match=">= 1"):
        run_paired(env_factory(cfg), None, ["a"], episodes=0, seed=0)
    with pytest.raises(ValueError, match="batch"):
        run_paired(lambda b: env_factory(cfg)(b + 1), None, ["a"], episodes=1, seed=0)

"""Every planner returns only safe actions and keeps d_safe along every move of whole episodes on random lakes; reruns repeat."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.agents.heuristics import PLANNERS, make_planner
from distpatrol.env.fleet import FleetPlacementError
from distpatrol.maps import load_lake, random_lake
from distpatrol.testing.envs import make_env
from distpatrol.testing.oracles import sampled_min_separation

SETTINGS = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])

cases = st.fixed_dictionaries(
    {
        "lake_seed": st.integers(0, 10_000),
        "shape": st.sampled_from([(16, 16), (20, 28), (28, 28)]),
        "seed": st.integers(0, 2**31),
        "n_agents": st.integers(1, 8),
        "d_safe": st.sampled_from([0.0, 1.5, 2.0, 3.0]),
        "movement_length": st.integers(1, 3),
    }
)


def _env(p, **extra):
    """An env on a random lake with islands and channels, or None when the fleet does not fit."""
    lake = random_lake(p["lake_seed"], p["shape"], n_islands=2)
    try:
        env = make_env(
            lake.mask, seed=p["seed"], batch=3, n_agents=p["n_agents"], d_safe=p["d_safe"],
            start_separation=p["d_safe"], movement_length=p["movement_length"], max_distance=40.0, **extra,
        )
        env.reset()
    except FleetPlacementError:
        return None
    return env


def _run(env, policy) -> list[np.ndarray]:
    """Play the episode to its end, checking every action; returns the actions taken."""
    taken = []
    while env.active.any():
        actions = np.asarray(policy.act(env))
        assert actions.shape == (env.batch, env.n_agents)
        actions = np.where(env.active, actions, -1)
        moving = actions >= 0
        b, i = np.nonzero(moving)
        pos = env.positions[b, i].astype(np.int64)
        assert env.moves.complete[pos[:, 0], pos[:, 1], actions[b, i]].all(), "a move leaves the water"
        before = env.positions.copy()
        env.step(actions)
        closest = sampled_min_separation(before, env.positions)  # the landings (t = 1) included
        assert (closest >= env.cfg.d_safe - 1e-9).all(), "two agents closer than d_safe during a move"
        taken.append(actions)
    return taken


@pytest.mark.parametrize("name", PLANNERS)
@SETTINGS
@given(p=cases)
def test_planner_is_safe_over_episodes(name, p):
    """Whole paths in water and pairwise distance >= d_safe after every step, until every agent stops."""
    env = _env(p)
    if env is None:
        return
    policy = make_planner(name, env, seed=p["seed"] % 100, vrp_time_limit_s=0.05)
    _run(env, policy)


@SETTINGS
@given(p=cases.filter(lambda p: min(p["shape"]) >= 28))  # the fast preset's smallest map
def test_q_policy_is_safe_over_episodes(p):
    """A Q-network's greedy values through safe consensus keep the same guarantees as the planners."""
    env = _env(p)
    if env is None:
        return
    torch.manual_seed(p["seed"] % 1000)
    net = DuelingQNetwork(*env.observation_shape, "fast")
    _run(env, QPolicy(net, env.batch, device=torch.device("cpu")))


@SETTINGS
@given(
    p=st.fixed_dictionaries({
        "seed": st.integers(0, 2**31), "n_agents": st.integers(1, 8), "d_safe": st.sampled_from([0.0, 1.5, 2.0, 3.0]),
        "movement_length": st.integers(1, 3),
    })
)
def test_the_shipped_trained_policy_is_safe_over_episodes(p):
    """pretrained:algae-myopic, trained on the default map, at any fleet size, d_safe and move length."""
    mask = load_lake("ypacarai_south").mask
    try:
        env = make_env(mask, seed=p["seed"], batch=2, n_agents=p["n_agents"], d_safe=p["d_safe"], start_separation=p["d_safe"],
                       movement_length=p["movement_length"], max_distance=40.0, benchmark="algae_bloom")
        env.reset()
    except FleetPlacementError:
        return
    _run(env, QPolicy.from_checkpoint("pretrained:algae-myopic", env, device="cpu"))


@pytest.mark.parametrize("name", ["greedy", "lawnmower", "nrpp"])
def test_planner_repeats_under_seed(name):
    """The same env seed and planner seed give the same actions, episode after episode."""
    p = {"lake_seed": 7, "shape": (20, 28), "seed": 3, "n_agents": 3, "d_safe": 2.0, "movement_length": 2}
    runs = []
    for _ in range(2):
        env = _env(p)
        policy = make_planner(name, env, seed=5)
        first = _run(env, policy)
        env.reset()
        policy.reset(np.arange(env.batch))
        runs.append(first + _run(env, policy))
    assert len(runs[0]) == len(runs[1])
    assert all((a == b).all() for a, b in zip(*runs))


def test_unknown_planner_lists_the_names():
    """make_planner rejects an unknown name and says which exist."""
    env = make_env(np.pad(np.ones((6, 6), bool), 1), batch=1, n_agents=1)
    with pytest.raises(ValueError, match="greedy, vrp, lawnmower, nrpp"):
        make_planner("astar", env)


def _channel_lake() -> np.ndarray:
    """Two basins joined along row 14 by a channel one cell wide, narrower than a move of 2 cells.

    The lattice class with the most water (odd rows, even columns) cannot cross it, so it falls in
    two parts; a class of even rows crosses along the channel.
    """
    mask = np.zeros((31, 40), dtype=bool)
    mask[1:30, 1:16] = True
    mask[1:30, 24:39] = True
    mask[14, 16:24] = True
    return mask


@pytest.mark.parametrize("name", [*PLANNERS, "random"])
@pytest.mark.parametrize("lake", ["channel", "islands"])
def test_every_policy_runs_where_the_lattice_splits(name, lake):
    """Random starts share one part of the move lattice, so every method plays whole episodes there."""
    from distpatrol.evaluation.policies import resolve_policy

    mask = _channel_lake() if lake == "channel" else random_lake(5, (40, 40), n_islands=3).mask
    for seed in range(3):
        env = make_env(mask, seed=seed, batch=4, n_agents=4, movement_length=2, max_distance=30.0)
        env.reset()
        _run(env, resolve_policy(name, env, seed=seed, vrp_time_limit_s=0.05))

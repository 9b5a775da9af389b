"""Property tests of VecPatrolEnv over random lakes (islands and channels), seeds and fleet sizes."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.env.fleet import FleetPlacementError
from distpatrol.maps import random_lake

from distpatrol.testing.envs import make_env
from distpatrol.testing.oracles import naive_move, naive_neighbourhood, sampled_min_separation

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

episodes = st.fixed_dictionaries(
    {
        "lake_seed": st.integers(0, 10_000),
        "shape": st.sampled_from([(16, 16), (20, 28), (32, 32)]),
        "seed": st.integers(0, 2**31),
        "n_agents": st.integers(1, 8),
        "d_safe": st.sampled_from([0.0, 1.0, 2.0, 3.0]),
        "coverage": st.sampled_from(["graph", "euclidean"]),
        "kappa": st.sampled_from([1.0, 1.5, 2.0, 3.0]),
        "movement_length": st.integers(1, 3),
        "epsilon": st.sampled_from([0.0, 0.5, 1.0]),
    }
)


def _env(p, **extra):
    lake = random_lake(p["lake_seed"], p["shape"])
    try:
        env = make_env(
            lake.mask, seed=p["seed"], batch=3, n_agents=p["n_agents"], d_safe=p["d_safe"],
            start_separation=p["d_safe"], coverage=p["coverage"], kappa=p["kappa"],
            movement_length=p["movement_length"], max_distance=30.0, **extra,
        )
        env.reset()
    except FleetPlacementError:
        return None
    return env


@SETTINGS
@given(episodes)
def test_safe_fleet_invariants(p):
    """Water only, no land crossed, d_safe kept along every move, idleness bounded, rewards >= 0, rho counts overlaps."""
    env = _env(p)
    if env is None:
        return
    mask = env.mask
    policy = RandomSafePolicy(env.batch, env.n_agents, epsilon=p["epsilon"], seed=p["seed"] % 1000)
    for _ in range(40):
        before = env.positions.copy()
        was_active = env.active.copy()
        actions = policy.act(env)
        out = env.step(actions)
        assert (sampled_min_separation(before, env.positions) >= p["d_safe"] - 1e-9).all(), "closer than d_safe mid-move"
        for b in range(env.batch):
            for i in range(env.n_agents):
                if was_active[b, i] and actions[b, i] >= 0:
                    landing, entered = naive_move(mask, before[b, i], actions[b, i], env.cfg.movement_length)
                    assert tuple(env.positions[b, i]) == landing
                    assert all(mask[cell] for cell in entered)
                    assert len(entered) == env.cfg.movement_length  # consensus picks complete moves only
                else:
                    assert tuple(env.positions[b, i]) == tuple(before[b, i])
            pos = env.positions[b].astype(float)
            d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
            assert (d[~np.eye(env.n_agents, dtype=bool)] >= p["d_safe"] - 1e-9).all()
            expected = np.zeros(mask.shape, dtype=int)
            for i in np.flatnonzero(was_active[b]):
                for cell in naive_neighbourhood(mask, env.positions[b, i], p["kappa"], p["coverage"]):
                    expected[cell] += 1
            np.testing.assert_array_equal(env.redundancy[b], expected)
        assert mask[env.positions[..., 0], env.positions[..., 1]].all()
        assert (env.idleness >= 0).all() and (env.idleness <= env.cfg.w_max + 1e-6).all()
        assert (env.idleness[:, ~mask] == 0).all()
        assert (out.rewards >= 0).all()
        assert (out.rewards[~was_active] == 0).all()
        if out.episode_done.all():
            break


@SETTINGS
@given(episodes)
def test_blocked_raw_moves_stop_at_last_water_cell(p):
    """Raw random actions (no consensus) never leave water and match a naive unit-step walk."""
    env = _env(p)
    if env is None:
        return
    rng = np.random.default_rng(p["seed"])
    for _ in range(25):
        before = env.positions.copy()
        was_active = env.active.copy()
        actions = rng.integers(0, 8, size=(env.batch, env.n_agents))
        env.step(actions)
        for b, i in zip(*np.nonzero(was_active)):
            landing, _ = naive_move(env.mask, before[b, i], actions[b, i], env.cfg.movement_length)
            assert tuple(env.positions[b, i]) == landing
        assert env.mask[env.positions[..., 0], env.positions[..., 1]].all()


@SETTINGS
@given(episodes)
def test_same_seed_same_episode(p):
    """Two environments with the same seed produce identical observations, rewards and metrics."""
    a, b = _env(p), _env(p)
    if a is None:
        return
    pa = RandomSafePolicy(a.batch, a.n_agents, epsilon=p["epsilon"], seed=5)
    pb = RandomSafePolicy(b.batch, b.n_agents, epsilon=p["epsilon"], seed=5)
    np.testing.assert_array_equal(a.observe(), b.observe())
    for _ in range(15):
        oa, ob = a.step(pa.act(a)), b.step(pb.act(b))
        np.testing.assert_array_equal(oa.observations, ob.observations)
        np.testing.assert_array_equal(oa.rewards, ob.rewards)
        for key in oa.metrics:
            np.testing.assert_array_equal(oa.metrics[key], ob.metrics[key])

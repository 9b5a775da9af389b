"""Exact checks of moves, coverage, idleness (Eq. 1), rewards (Eq. 8), budgets and metrics."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.env.fleet import FleetPlacementError
from distpatrol.env.observations import quantise
from distpatrol.testing.envs import make_env
from distpatrol.testing.oracles import naive_neighbourhood

EAST, SOUTH_EAST, SOUTH = 2, 1, 0


def test_diagonal_move_cannot_squeeze_between_two_land_cells():
    mask = np.zeros((7, 7), dtype=bool)
    mask[[1, 2, 3, 4], [1, 2, 3, 4]] = True  # a diagonal string of water cells
    mask[5, 5] = True
    env = make_env(mask, batch=1, n_agents=1, start_positions=((2, 2),), d_safe=0.0)
    env.reset()
    assert not env.action_mask()[0, 0, SOUTH_EAST]
    env.step(np.array([[SOUTH_EAST]]))
    assert tuple(env.positions[0, 0]) == (2, 2)
    assert env.distance[0, 0] == 0.0


def test_diagonal_move_passes_when_one_side_is_water():
    mask = np.zeros((7, 7), dtype=bool)
    mask[[1, 2, 3, 4], [1, 2, 3, 4]] = True
    mask[2, 3] = mask[3, 4] = True
    env = make_env(mask, batch=1, n_agents=1, start_positions=((2, 2),), d_safe=0.0)
    env.reset()
    env.step(np.array([[SOUTH_EAST]]))
    assert tuple(env.positions[0, 0]) == (4, 4)
    assert env.distance[0, 0] == pytest.approx(2 * np.sqrt(2))


def test_blocked_move_ends_on_last_water_cell(open_lake):
    env = make_env(open_lake, batch=1, n_agents=1, start_positions=((5, 21),), d_safe=0.0)
    env.reset()
    assert not env.action_mask()[0, 0, EAST]
    out = env.step(np.array([[EAST]]))
    assert tuple(env.positions[0, 0]) == (5, 22)
    assert env.distance[0, 0] == pytest.approx(1.0)
    assert out.rewards[0, 0] >= 0


def test_idleness_follows_eq1(open_lake):
    env = make_env(open_lake, batch=1, n_agents=1, start_positions=((5, 5),), tau=0.3, idleness_start=0.5)
    env.reset()
    before = env.idleness[0].copy()
    env.step(np.array([[EAST]]))
    covered = np.zeros_like(open_lake)
    for cell in naive_neighbourhood(open_lake, env.positions[0, 0], 2.0, "graph"):
        covered[cell] = True
    np.testing.assert_allclose(env.idleness[0][covered], 0.0)
    np.testing.assert_allclose(env.idleness[0][open_lake & ~covered], np.minimum(before[open_lake & ~covered] + 0.3, 1.0))
    assert (env.idleness[0][~open_lake] == 0).all()


def test_reward_splits_shared_cells_by_redundancy(open_lake):
    """Eq. 8: the fleet's rewards add up to the union's sum of w * (omega0 + omega_hat) over covered cells."""
    env = make_env(open_lake, batch=1, n_agents=2, start_positions=((6, 6), (6, 8)), d_safe=0.0, idleness_start=0.7)
    env.reset()
    w_before = env.idleness[0].copy()
    out = env.step(np.array([[SOUTH, SOUTH]]))
    omega = env.cfg.omega0 + env.estimator.predict()[0]
    rho = env.redundancy[0]
    assert rho.max() == 2  # the two neighbourhoods overlap
    union = (w_before * omega)[rho > 0].sum()
    assert out.rewards[0].sum() == pytest.approx(union, rel=1e-5)
    alone = [
        sum(w_before[c] * omega[c] for c in naive_neighbourhood(open_lake, env.positions[0, i], 2.0, "graph"))
        for i in range(2)
    ]
    assert all(out.rewards[0, i] < alone[i] for i in range(2))


def test_reference_reward_uses_fleet_wide_disc_total(open_lake):
    env = make_env(
        open_lake, batch=1, n_agents=2, start_positions=((6, 6), (12, 12)), reward="reference",
        coverage="euclidean", omega0=0.1, idleness_start=1.0, d_safe=1.0,
    )
    env.reset()
    w_before = env.idleness[0].copy()
    out = env.step(np.array([[SOUTH, SOUTH]]))
    est = env.estimator.predict()[0]
    discs = [naive_neighbourhood(open_lake, env.positions[0, i], 2.0, "euclidean") for i in range(2)]
    s = sum(len(d) for d in discs)
    for i, disc in enumerate(discs):
        w_sum = sum(w_before[c] for c in disc)
        g_sum = sum(est[c] for c in disc)
        assert out.rewards[0, i] == pytest.approx(100 * (w_sum / s) * (g_sum / s + 0.1), rel=1e-5)


def test_budget_ends_agents_then_episode(open_lake):
    env = make_env(open_lake, batch=1, n_agents=2, start_positions=((3, 3), (10, 3)), max_distance=4.0, d_safe=0.0)
    env.reset()
    first = env.step(np.array([[EAST, EAST]]))
    assert not first.terminated.any() and not first.episode_done.any()
    second = env.step(np.array([[EAST, EAST]]))
    assert second.terminated.all() and second.episode_done.all()
    assert not env.active.any()
    frozen = env.idleness.copy()
    third = env.step(np.array([[EAST, EAST]]))
    assert (third.rewards == 0).all() and not third.episode_done.any()
    np.testing.assert_array_equal(env.idleness, frozen)


def test_agent_without_safe_action_stays_and_is_counted():
    mask = np.zeros((5, 5), dtype=bool)
    mask[2, 2] = True
    env = make_env(mask, batch=1, n_agents=1, start_positions=((2, 2),))
    env.reset()
    decision = env.consensus(np.ones((1, 1, 8)))
    assert decision.stuck.all() and (decision.actions == -1).all()
    out = env.step(decision.actions)
    assert tuple(env.positions[0, 0]) == (2, 2)
    assert out.metrics["stays"][0] == 1


def test_metrics_match_naive_formulas(open_lake):
    env = make_env(open_lake, batch=2, n_agents=2, d_safe=1.0, score_omega0=1.0)
    env.reset()
    for _ in range(5):
        out = env.step(env.consensus(np.random.default_rng(1).random((2, 2, 8))).actions)
    truth = env.ground_truth.field
    est = env.estimator.predict()
    for b in range(2):
        w, t, e = env.idleness[b][open_lake], truth[b][open_lake], est[b][open_lake]
        assert out.metrics["score"][b] == pytest.approx(np.mean(w * (1.0 + t)), rel=1e-5)
        assert out.metrics["mean_idleness"][b] == pytest.approx(w.mean(), rel=1e-5)
        assert out.metrics["rmse"][b] == pytest.approx(np.sqrt(np.mean((e - t) ** 2)), rel=1e-4)
        weights = np.clip(t, 0.1, 1.0)
        wrmse = np.sqrt(np.sum(weights * (e - t) ** 2) / weights.sum())
        assert out.metrics["weighted_rmse"][b] == pytest.approx(wrmse, rel=1e-4)
        r2 = 1 - np.sum((e - t) ** 2) / np.sum((t - t.mean()) ** 2)
        assert out.metrics["r2"][b] == pytest.approx(r2, rel=1e-4, abs=1e-6)
        assert out.metrics["coverage"][b] == pytest.approx(env.covered[b][open_lake].mean())


def test_episode_seed_decides_the_episode_whatever_the_lake(open_lake):
    env = make_env(open_lake, batch=3, n_agents=3, benchmark="algae_bloom")
    env.reset(seeds=np.array([11, 22, 11], dtype=np.uint64))
    np.testing.assert_array_equal(env.positions[0], env.positions[2])
    np.testing.assert_array_equal(env.ground_truth.field[0], env.ground_truth.field[2])
    assert not np.array_equal(env.positions[0], env.positions[1])


def test_partial_reset_leaves_other_lakes_alone(open_lake):
    env = make_env(open_lake, batch=2, n_agents=2)
    env.reset()
    env.step(np.array([[EAST, EAST], [EAST, EAST]]))
    kept = (env.positions[1].copy(), env.idleness[1].copy(), env.estimator.predict()[1].copy())
    env.reset(np.array([0]))
    assert env.steps[0] == 0 and env.steps[1] == 1
    for before, after in zip(kept, (env.positions[1], env.idleness[1], env.estimator.predict()[1])):
        np.testing.assert_array_equal(before, after)


@pytest.mark.parametrize(
    ("starts", "message"),
    [(((0, 0), (5, 5)), "on land"), (((5, 5), (40, 5)), "outside"), (((5, 5), (5, 6)), "closer than d_safe")],
)
def test_bad_fixed_starts_are_rejected(open_lake, starts, message):
    with pytest.raises(FleetPlacementError, match=message):
        make_env(open_lake, batch=1, n_agents=2, start_positions=starts, d_safe=2.0)


def test_fleet_too_large_for_the_lake_is_rejected():
    mask = np.zeros((6, 6), dtype=bool)
    mask[2:4, 2:4] = True
    env = make_env(mask, batch=1, n_agents=3, d_safe=2.0)
    with pytest.raises(FleetPlacementError, match="cannot place 3 agents"):
        env.reset()


def test_observations_paper_layout(open_lake):
    env = make_env(open_lake, batch=2, n_agents=3)
    obs = env.reset()
    assert obs.shape == (2, 3, 5, *open_lake.shape) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs[:, :, 0], np.broadcast_to(open_lake * 255, obs[:, :, 0].shape))
    for b in range(2):
        for i in range(3):
            own = np.argwhere(obs[b, i, 3] == 255)
            np.testing.assert_array_equal(own, env.positions[b, i][None])
            others = {tuple(c) for c in np.argwhere(obs[b, i, 4] == 255)}
            assert others == {tuple(env.positions[b, j]) for j in range(3) if j != i}
        np.testing.assert_array_equal(obs[b, 0, 2], quantise(env.idleness[b]))
        np.testing.assert_array_equal(obs[b, 0, 1], quantise(env.estimator.predict()[b]))


def test_finished_agents_vanish_from_other_agents_planes(open_lake):
    env = make_env(open_lake, batch=1, n_agents=2, start_positions=((3, 3), (10, 3)), max_distance=2.0, d_safe=0.0)
    env.reset()
    out = env.step(np.array([[EAST, EAST]]))
    assert not env.active.any()
    assert (out.observations[0, :, 4] == 0).all()


def test_reference_observation_has_a_fading_trail(open_lake):
    env = make_env(open_lake, batch=1, n_agents=1, start_positions=((5, 3),), observation="reference", trail_length=4)
    env.reset()
    out = env.step(np.array([[EAST]]))
    trail = out.observations[0, 0, 0]
    assert out.observations.shape[2] == 4
    assert trail[5, 5] == 255  # newest waypoint
    assert 0 < trail[5, 4] < trail[5, 5]
    assert trail[5, 3] < trail[5, 4]


def test_observations_rebuilt_from_state_match(open_lake):
    from distpatrol.env.observations import build_observations

    env = make_env(open_lake, batch=2, n_agents=3, observation="reference")
    env.reset()
    out = env.step(env.consensus(np.random.default_rng(0).random((2, 3, 8))).actions)
    state = env.state()
    np.testing.assert_array_equal(build_observations(state, env.navigation, "reference"), out.observations)
    part = state.select(np.array([1]))
    np.testing.assert_array_equal(build_observations(part, env.navigation, "reference"), out.observations[1:])
    assert state.nbytes < 2.2 * open_lake.size * 2 + 400


def test_agent_observations_match_the_full_render(open_lake):
    from distpatrol.env.observations import build_agent_observations

    for layout in ("paper", "reference", "window"):
        env = make_env(open_lake, batch=3, n_agents=4, observation=layout)
        env.reset()
        full = env.step(env.consensus(np.random.default_rng(2).random((3, 4, 8))).actions).observations
        lakes, agents = np.array([2, 0, 2, 1]), np.array([3, 0, 1, 2])
        picked = build_agent_observations(env.state().select(lakes), agents, env.navigation, layout)
        np.testing.assert_array_equal(picked, full[lakes, agents])

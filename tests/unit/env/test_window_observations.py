"""The "window" observation layout: the same plane shape on every lake, near planes centred on the viewer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.env.observations import CHANNELS, WINDOW, build_observations
from distpatrol.maps import random_lake
from distpatrol.testing.envs import make_env

NEAR = {name: i for i, name in enumerate(CHANNELS["window"])}
CENTRE = WINDOW // 2


def _rectangle(height: int, width: int) -> np.ndarray:
    mask = np.zeros((height, width), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask


@pytest.mark.parametrize("shape", [(16, 16), (57, 60), (200, 256)])
def test_planes_have_one_shape_on_lakes_of_every_size(shape):
    env = make_env(_rectangle(*shape), batch=2, n_agents=3, observation="window")
    obs = env.reset()
    assert env.observation_shape == (9, WINDOW, WINDOW)
    assert obs.shape == (2, 3, 9, WINDOW, WINDOW)
    out = env.step(env.consensus(np.random.default_rng(0).random((2, 3, 8))).actions)
    np.testing.assert_array_equal(build_observations(env.state(), env.navigation, "window"), out.observations)


def test_near_planes_are_the_cells_around_the_viewer_with_land_beyond_the_map():
    env = make_env(_rectangle(20, 24), batch=1, n_agents=2, start_positions=((3, 4), (9, 12)), observation="window")
    env.reset()
    state = env.state()
    obs = build_observations(state, env.navigation, "window")[0, 0]
    assert obs[NEAR["near_navigation"], CENTRE, CENTRE] == 255  # the viewer's own cell, water
    assert obs[NEAR["near_navigation"], CENTRE - 3, CENTRE] == 0  # row 0: the land border
    assert (obs[NEAR["near_navigation"], : CENTRE - 3] == 0).all()  # above the map: land
    assert obs[NEAR["near_navigation"], CENTRE - 2, CENTRE - 3] == 255  # cell (1, 1)
    np.testing.assert_array_equal(obs[NEAR["near_importance"], CENTRE - 3: CENTRE - 3 + 20, CENTRE - 4: CENTRE - 4 + 24],
                                  state.estimate[0])
    np.testing.assert_array_equal(np.argwhere(obs[NEAR["near_agents"]]), [[CENTRE + 6, CENTRE + 8]])


def test_lake_planes_resample_the_whole_lake():
    mask = _rectangle(WINDOW, WINDOW)
    env = make_env(mask, batch=1, n_agents=2, start_positions=((5, 7), (30, 40)), observation="window")
    env.reset()
    state = env.state()
    obs = build_observations(state, env.navigation, "window")[0, 1]
    np.testing.assert_array_equal(obs[NEAR["lake_navigation"]], env.navigation)  # the same size: itself
    np.testing.assert_array_equal(obs[NEAR["lake_idleness"]], state.idleness[0])
    np.testing.assert_array_equal(np.argwhere(obs[NEAR["lake_position"]]), [[30, 40]])
    np.testing.assert_array_equal(np.argwhere(obs[NEAR["lake_agents"]]), [[5, 7]])

    big = make_env(np.ones((2 * WINDOW, 3 * WINDOW), dtype=bool), batch=1, n_agents=1, start_positions=((95, 0),),
                   observation="window")
    big.reset()
    planes = build_observations(big.state(), big.navigation, "window")[0, 0]
    assert (planes[NEAR["lake_navigation"]] == 255).all()
    np.testing.assert_array_equal(np.argwhere(planes[NEAR["lake_position"]]), [[WINDOW - 1, 0]])
    small = make_env(_rectangle(16, 16), batch=1, n_agents=1, start_positions=((1, 1),), observation="window")
    small.reset()
    lake = build_observations(small.state(), small.navigation, "window")[0, 0, NEAR["lake_navigation"]]
    assert lake[0, 0] == 0 and lake[WINDOW // 2, WINDOW // 2] == 255  # upsampled: each cell spans 3 x 3 planes cells
    np.testing.assert_array_equal(lake[::3, ::3], small.navigation)


def test_one_network_acts_on_different_lakes():
    net = DuelingQNetwork(9, WINDOW, WINDOW, "fast")
    for mask in (_rectangle(16, 16), random_lake(3, (90, 70), n_islands=2).mask):
        env = make_env(mask, batch=2, n_agents=2, observation="window")
        obs = env.reset()
        with torch.no_grad():
            q = net(torch.from_numpy(obs.reshape(-1, *env.observation_shape)))
        assert q.shape == (4, 8) and torch.isfinite(q).all()

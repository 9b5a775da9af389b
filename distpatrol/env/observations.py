"""Egocentric observation planes, rebuilt from a compact step state shared by a lake's agents."""

from __future__ import annotations

import numpy as np

from distpatrol.types import StepState

#: Channel names of each observation layout, in order.
CHANNELS = {
    "paper": ("navigation", "importance", "idleness", "own_position", "other_agents"),
    "reference": ("own_trail", "other_agents", "idleness", "importance"),
}


def quantise(x: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Map values in [0, scale] to uint8 0..255, rounding half up."""
    return (x * np.float32(255.0 / scale) + np.float32(0.5)).astype(np.uint8)


def build_observations(state: StepState, navigation: np.ndarray, layout: str = "paper") -> np.ndarray:
    """Render every agent's observation planes: (B, N, C, H, W) uint8.

    `navigation` is the (H, W) uint8 water map (255 = water). Inactive agents get their planes too
    (their own position is drawn) but are never drawn in other agents' planes.
    """
    b, n = state.active.shape
    lake, agent = np.meshgrid(np.arange(b), np.arange(n), indexing="ij")
    planes = _render(state, navigation, layout, lake.ravel(), agent.ravel())
    return planes.reshape(b, n, *planes.shape[1:])


def build_agent_observations(
    state: StepState, agents: np.ndarray, navigation: np.ndarray, layout: str = "paper"
) -> np.ndarray:
    """Render one agent's planes per lake state: (S, C, H, W) uint8 for agents[s] of state s (replay samples)."""
    return _render(state, navigation, layout, np.arange(len(agents)), np.asarray(agents, dtype=np.int64))


def _render(state: StepState, navigation: np.ndarray, layout: str, lake: np.ndarray, agent: np.ndarray) -> np.ndarray:
    """Planes of V viewers, viewer v being agent[v] of lake[v]: (V, C, H, W)."""
    names = CHANNELS[layout]
    ch = {name: i for i, name in enumerate(names)}
    v = len(lake)
    out = np.empty((v, len(names), *navigation.shape), dtype=np.uint8)
    for name in ("own_position", "own_trail", "other_agents"):
        if name in ch:
            out[:, ch[name]] = 0
    if "navigation" in ch:
        out[:, ch["navigation"]] = navigation
    out[:, ch["importance"]] = state.estimate[lake]
    out[:, ch["idleness"]] = state.idleness[lake]
    viewers = np.arange(v)
    if "own_position" in ch:
        own = state.positions[lake, agent]
        out[viewers, ch["own_position"], own[:, 0], own[:, 1]] = 255
    if "own_trail" in ch:
        _draw_trail(out, ch["own_trail"], state.trail[lake, agent])
    _draw_others(out, ch["other_agents"], state.positions[lake], state.active[lake], agent)
    return out


def _draw_others(out: np.ndarray, channel: int, positions: np.ndarray, active: np.ndarray, agent: np.ndarray) -> None:
    """Mark, in viewer v's plane, the cells of the active agents of its lake other than agent[v]."""
    viewer, other = np.nonzero(active & (np.arange(active.shape[1]) != agent[:, None]))
    out[viewer, channel, positions[viewer, other, 0], positions[viewer, other, 1]] = 255


def _draw_trail(out: np.ndarray, channel: int, trail: np.ndarray) -> None:
    """Paint each viewer's last T waypoints (V, T, 2) evenly shaded, oldest 0 and newest 255."""
    t = trail.shape[1]
    shade = np.rint(np.linspace(0.0, 255.0, t)).astype(np.uint8) if t > 1 else np.array([255], np.uint8)
    for k in range(t):  # oldest first, so the newest value wins on repeated cells
        viewer = np.flatnonzero(trail[:, k, 0] >= 0)
        out[viewer, channel, trail[viewer, k, 0], trail[viewer, k, 1]] = shade[k]

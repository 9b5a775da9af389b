"""Egocentric observation planes, rebuilt from a compact step state shared by a lake's agents."""

from __future__ import annotations

import numpy as np

from distpatrol.types import StepState

#: Channel names of each observation layout, in order.
CHANNELS = {
    "paper": ("navigation", "importance", "idleness", "own_position", "other_agents"),
    "reference": ("own_trail", "other_agents", "idleness", "importance"),
    "window": (
        "near_navigation", "near_importance", "near_idleness", "near_agents",
        "lake_navigation", "lake_importance", "lake_idleness", "lake_position", "lake_agents",
    ),
}
#: Cells on a side of every "window" plane, whatever the lake's size: the near planes are the WINDOW x WINDOW cells
#: around the viewer (land beyond the map), the lake planes the whole lake resampled to WINDOW x WINDOW.
WINDOW = 48


def plane_shape(layout: str, map_shape: tuple[int, int]) -> tuple[int, int]:
    """(height, width) of the planes of `layout` on a lake of `map_shape`: the map's, or WINDOW x WINDOW."""
    return (WINDOW, WINDOW) if layout == "window" else (int(map_shape[0]), int(map_shape[1]))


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
    if layout == "window":
        return _render_window(state, navigation, lake, agent)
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


def _render_window(state: StepState, navigation: np.ndarray, lake: np.ndarray, agent: np.ndarray) -> np.ndarray:
    """The "window" planes of V viewers: (V, 9, WINDOW, WINDOW), near planes centred on each viewer's cell."""
    size, half = WINDOW, WINDOW // 2
    own = state.positions[lake, agent].astype(np.int64)
    maps = np.stack([np.broadcast_to(navigation, state.estimate.shape), state.estimate, state.idleness], axis=1)
    out = np.zeros((len(lake), len(CHANNELS["window"]), size, size), dtype=np.uint8)
    height, width = navigation.shape
    padded = np.zeros((*maps.shape[:2], height + size, width + size), dtype=np.uint8)  # land around the map
    padded[..., half: half + height, half: half + width] = maps
    windows = np.lib.stride_tricks.sliding_window_view(padded, (size, size), axis=(2, 3))
    out[:, :3] = windows[lake, :, own[:, 0], own[:, 1]]  # a window's corner in padded cells is its centre on the map
    viewer, other = np.nonzero(state.active[lake] & (np.arange(state.active.shape[1]) != agent[:, None]))
    offset = state.positions[lake[viewer], other] - own[viewer] + half
    near = ((offset >= 0) & (offset < size)).all(axis=1)
    out[viewer[near], 3, offset[near, 0], offset[near, 1]] = 255
    out[:, 4] = _resample(navigation, size)
    out[:, 5:7] = _resample(maps[:, 1:], size)[lake]
    rows, cols = _bins(own, height, width, size).T
    out[np.arange(len(lake)), 7, rows, cols] = 255
    rows, cols = _bins(state.positions[lake[viewer], other], height, width, size).T
    out[viewer, 8, rows, cols] = 255
    return out


def _resample(maps: np.ndarray, size: int) -> np.ndarray:
    """Area means of uint8 maps (..., H, W) over a size x size grid of equal boxes (at least one cell each): uint8."""
    rows, cols = _box_means(maps.shape[-2], size), _box_means(maps.shape[-1], size)
    return (rows @ maps.astype(np.float32) @ cols.T + np.float32(0.5)).astype(np.uint8)


def _box_means(cells: int, size: int) -> np.ndarray:
    """(size, cells) float32: row i averages box i, [i * cells // size, max((i + 1) * cells // size, that + 1))."""
    start = np.arange(size) * cells // size
    stop = np.maximum((np.arange(size) + 1) * cells // size, start + 1)
    inside = (np.arange(cells) >= start[:, None]) & (np.arange(cells) < stop[:, None])
    return (inside / (stop - start)[:, None]).astype(np.float32)


def _bins(cells: np.ndarray, height: int, width: int, size: int) -> np.ndarray:
    """The resampled grid's box holding each cell's centre: (K, 2) from (K, 2) map cells."""
    scale = np.array([size / height, size / width])
    return np.minimum(((cells + 0.5) * scale).astype(np.int64), size - 1)

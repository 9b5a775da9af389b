"""Egocentric observation planes, rebuilt from a compact step state shared by a lake's agents."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Channel names of each observation layout, in order.
CHANNELS = {
    "paper": ("navigation", "importance", "idleness", "own_position", "other_agents"),
    "reference": ("own_trail", "other_agents", "idleness", "importance"),
}


@dataclass(frozen=True, eq=False)
class StepState:
    """What a replay item needs to rebuild every agent's observation of B lakes at one step.

    Idleness and the importance estimate are quantised to uint8 (x 255) and shared by all the
    agents of a lake; positions and trails are small. About 2 * H * W bytes per lake and step.
    """

    idleness: np.ndarray
    """(B, H, W) uint8: idleness / w_max x 255."""
    estimate: np.ndarray
    """(B, H, W) uint8: estimated importance omega-hat x 255."""
    positions: np.ndarray
    """(B, N, 2) int16: agent cells (row, col)."""
    active: np.ndarray
    """(B, N) bool: the agent still has budget."""
    trail: np.ndarray
    """(B, N, T, 2) int16: the last T waypoints of each agent, newest last; -1 where none yet."""

    def select(self, index: np.ndarray) -> StepState:
        """The state of the lakes in `index` only."""
        return StepState(*(getattr(self, f)[index] for f in ("idleness", "estimate", "positions", "active", "trail")))

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays."""
        return sum(a.nbytes for a in (self.idleness, self.estimate, self.positions, self.active, self.trail))


def quantise(x: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Map values in [0, scale] to uint8 0..255, rounding half up."""
    return (x * np.float32(255.0 / scale) + np.float32(0.5)).astype(np.uint8)


def build_observations(state: StepState, navigation: np.ndarray, layout: str = "paper") -> np.ndarray:
    """Render every agent's observation planes: (B, N, C, H, W) uint8.

    `navigation` is the (H, W) uint8 water map (255 = water). Inactive agents get their planes too
    (their own position is drawn) but are never drawn in other agents' planes.
    """
    b, n = state.active.shape
    h, w = navigation.shape
    names = CHANNELS[layout]
    out = np.empty((b, n, len(names), h, w), dtype=np.uint8)
    ch = {name: i for i, name in enumerate(names)}
    for name in ("own_position", "own_trail", "other_agents"):
        if name in ch:
            out[:, :, ch[name]] = 0
    if "navigation" in ch:
        out[:, :, ch["navigation"]] = navigation
    out[:, :, ch["importance"]] = state.estimate[:, None]
    out[:, :, ch["idleness"]] = state.idleness[:, None]
    bi, ni = np.meshgrid(np.arange(b), np.arange(n), indexing="ij")
    if "own_position" in ch:
        out[bi, ni, ch["own_position"], state.positions[..., 0], state.positions[..., 1]] = 255
    if "own_trail" in ch:
        _draw_trail(out, ch["own_trail"], state.trail)
    _draw_others(out, ch["other_agents"], state.positions, state.active)
    return out


def _draw_others(out: np.ndarray, channel: int, positions: np.ndarray, active: np.ndarray) -> None:
    """Mark, in each agent's plane, the cells of the other active agents."""
    b, n = active.shape
    if n < 2:
        return
    viewer, other = np.nonzero(~np.eye(n, dtype=bool))  # all ordered pairs viewer != other
    lake = np.repeat(np.arange(b), len(viewer))
    viewer = np.tile(viewer, b)
    other = np.tile(other, b)
    keep = active[lake, other]
    lake, viewer, other = lake[keep], viewer[keep], other[keep]
    out[lake, viewer, channel, positions[lake, other, 0], positions[lake, other, 1]] = 255


def _draw_trail(out: np.ndarray, channel: int, trail: np.ndarray) -> None:
    """Paint the last T waypoints with evenly spaced values, oldest 0 and newest 255."""
    t = trail.shape[2]
    shade = np.rint(np.linspace(0.0, 255.0, t)).astype(np.uint8) if t > 1 else np.array([255], np.uint8)
    for k in range(t):  # oldest first, so the newest value wins on repeated cells
        cells = trail[:, :, k]
        lake, agent = np.nonzero(cells[..., 0] >= 0)
        out[lake, agent, channel, cells[lake, agent, 0], cells[lake, agent, 1]] = shade[k]

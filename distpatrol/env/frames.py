"""One lake as an RGB picture: the true and the estimated importance side by side, the fleet on both."""

from __future__ import annotations

import numpy as np

#: Pixels per cell side.
SCALE = 4
#: Importance 0 .. 1 along these colours (dark blue, teal, green, yellow), linearly between them.
RAMP = np.array([[40, 30, 90], [30, 120, 140], [90, 190, 90], [250, 230, 40]], dtype=np.float64)
LAND = np.array([70, 62, 52], dtype=np.float64)
GAP = np.array([255, 255, 255], dtype=np.uint8)
#: One colour per agent, in turn.
AGENTS = np.array(
    [[230, 25, 75], [255, 255, 255], [245, 130, 48], [240, 50, 230], [70, 240, 240], [255, 160, 200], [170, 110, 40], [0, 0, 0]],
    dtype=np.float64,
)


def lake_frame(
    mask: np.ndarray, truth: np.ndarray, estimate: np.ndarray, idleness: np.ndarray, trails: np.ndarray,
    active: np.ndarray, w_max: float, scale: int = SCALE,
) -> np.ndarray:
    """(H * scale, (2 W + 1) * scale, 3) uint8: truth on the left, estimate on the right.

    Water is coloured by importance and darkened where idleness is low (recently monitored), so the
    fleet's wake fades in as cells are left alone. Each agent is a square in its colour, and its
    trail (T, 2 cells, oldest first, -1 where empty) a line of smaller dots; finished agents are dimmed.
    """
    fresh = np.clip(idleness / w_max, 0.0, 1.0) if w_max > 0 else np.ones_like(idleness)
    shade = (0.45 + 0.55 * fresh)[..., None]
    halves = []
    for field in (truth, estimate):
        colour = _ramp(np.clip(field, 0.0, 1.0)) * shade
        colour[~mask] = LAND
        halves.append(_draw_fleet(colour, trails, active))
    gap = np.broadcast_to(GAP, (mask.shape[0], 1, 3))
    picture = np.concatenate([halves[0], gap, halves[1]], axis=1)
    big = np.repeat(np.repeat(picture, scale, axis=0), scale, axis=1)
    _mark_agents(big, trails, active, scale, offsets=(0, (mask.shape[1] + 1) * scale))
    return big


def _ramp(values: np.ndarray) -> np.ndarray:
    """(..., 3) float colours of values in [0, 1] along RAMP."""
    x = values * (len(RAMP) - 1)
    low = np.minimum(x.astype(np.int64), len(RAMP) - 2)
    t = (x - low)[..., None]
    return RAMP[low] * (1 - t) + RAMP[low + 1] * t


def _draw_fleet(colour: np.ndarray, trails: np.ndarray, active: np.ndarray) -> np.ndarray:
    """uint8 cells with each agent's trail blended into the water in its colour."""
    out = colour.copy()
    for i, trail in enumerate(trails):
        cells = trail[(trail >= 0).all(axis=1)]
        tint = AGENTS[i % len(AGENTS)] * (1.0 if active[i] else 0.5)
        out[cells[:, 0], cells[:, 1]] = 0.4 * out[cells[:, 0], cells[:, 1]] + 0.6 * tint
    return out.astype(np.uint8)


def _mark_agents(picture: np.ndarray, trails: np.ndarray, active: np.ndarray, scale: int, offsets) -> None:
    """Paint each agent's current cell (its trail's last) as a bordered square on every panel."""
    for i, trail in enumerate(trails):
        r, c = trail[-1]
        if r < 0:
            continue
        tint = (AGENTS[i % len(AGENTS)] * (1.0 if active[i] else 0.5)).astype(np.uint8)
        for dc in offsets:  # a square of two cells' side around the cell, black-rimmed
            top, left = max(r * scale - scale // 2, 0), max(c * scale + dc - scale // 2, dc)
            picture[top : top + 2 * scale, left : left + 2 * scale] = 0
            picture[top + 1 : top + 2 * scale - 1, left + 1 : left + 2 * scale - 1] = tint

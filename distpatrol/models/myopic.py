"""The paper's Myopic estimator: every sample paints the water around it with its value."""

from __future__ import annotations

import numpy as np


class MyopicEstimator:
    """Myopic model of B lakes (paper §5.2; authors' code §4.1 of the spec).

    Each new sample, in time order, gives its value to every water cell whose distance to it,
    truncated to an integer, is at most `radius`; then every sampled cell takes back its own last
    measured value. Land stays 0 and nothing decays.
    """

    name = "myopic"

    def __init__(self, mask: np.ndarray, batch: int, radius: float = 2.0):
        self.mask = np.asarray(mask, dtype=bool)
        self.batch = batch
        h, w = self.mask.shape
        reach = int(np.floor(radius))
        span = np.arange(-reach, reach + 1)
        off = np.stack(np.meshgrid(span, span, indexing="ij"), axis=-1).reshape(-1, 2)
        self.offsets = off[np.floor(np.hypot(off[:, 0], off[:, 1])) <= radius]
        self._h, self._w, self._hw, self._reach = h, w, h * w, reach
        self._padded = np.pad(self.mask, reach)
        self._estimate = np.zeros((batch, h, w), dtype=np.float32)
        self._measured = np.zeros((batch, h, w), dtype=np.float32)
        self._sampled = np.zeros((batch, h, w), dtype=bool)

    def reset(self, index: np.ndarray) -> None:
        """Forget the samples of the lakes in `index`."""
        self._estimate[index] = 0.0
        self._measured[index] = 0.0
        self._sampled[index] = False

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Stamp this step's samples, (B, K) arrays in time order along K."""
        b, k = rows.shape
        lake = np.arange(b)[:, None, None]
        order = np.arange(k)[None, :, None]
        dr = rows[:, :, None] + self.offsets[:, 0]
        dc = cols[:, :, None] + self.offsets[:, 1]
        keep = valid[:, :, None] & self._padded[dr + self._reach, dc + self._reach]
        flat = ((lake * self._h + dr) * self._w + dc)[keep]
        when = np.broadcast_to(order, keep.shape)[keep]
        cells, latest = _latest(flat, when, k)
        self._estimate.reshape(-1)[cells] = values.reshape(-1)[cells // self._hw * k + latest]
        sample_flat = ((np.arange(b)[:, None] * self._h + rows) * self._w + cols)[valid]
        cells, latest = _latest(sample_flat, np.broadcast_to(np.arange(k), valid.shape)[valid], k)
        self._measured.reshape(-1)[cells] = values.reshape(-1)[cells // self._hw * k + latest]
        self._sampled.reshape(-1)[cells] = True
        np.copyto(self._estimate, self._measured, where=self._sampled)

    def predict(self) -> np.ndarray:
        """The current estimate (B, H, W), a view: copy it to keep it."""
        return self._estimate


def _latest(cells: np.ndarray, when: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique flat cells and, for each, the latest time index that wrote it."""
    key = np.sort(cells * k + when)
    cells, when = key // k, key % k
    last = np.ones(len(key), dtype=bool)
    last[:-1] = cells[1:] != cells[:-1]
    return cells[last], when[last]

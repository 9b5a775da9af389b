"""The paper's radial kNN (rKNN) estimator: inverse-distance mean of the samples within a radius."""

from __future__ import annotations

import numpy as np


class RadialKNNEstimator:
    """Radius-neighbours regression with inverse-distance weights, for B lakes (paper §5.2, rKNN).

    As the authors' `knn` model (spec §4.2, scikit-learn's RadiusNeighborsRegressor with
    ``weights="distance"``): every water cell takes the mean of the samples whose Euclidean
    distance to it is at most `radius`, each weighted by 1/distance; a cell that was itself sampled
    takes the plain mean of its own samples (distance 0 wins, as in scikit-learn). Every sample is
    kept, repeats included, so a cell sampled twice counts twice. Cells with no sample within the
    radius, and land, are 0. The authors refit on all samples each step; here each sample adds its
    weights once to running sums over a fixed stencil, which gives the same map.

    Examples:
        >>> est = RadialKNNEstimator(np.ones((5, 5), bool), batch=1, radius=3.0)
        >>> est.update(np.array([[0, 0]]), np.array([[0, 2]]), np.array([[1.0, 0.0]]), np.ones((1, 2), bool))
        >>> float(est.predict()[0, 0, 1])  # both samples at distance 1
        0.5
    """

    name = "rknn"

    def __init__(self, mask: np.ndarray, batch: int, radius: float = 3.0):
        self.mask = np.asarray(mask, dtype=bool)
        self.batch = batch
        self.radius = radius
        reach = int(np.floor(radius))
        span = np.arange(-reach, reach + 1)
        off = np.stack(np.meshgrid(span, span, indexing="ij"), axis=-1).reshape(-1, 2)
        dist = np.hypot(off[:, 0], off[:, 1])
        ring = (dist <= radius) & (dist > 0)
        self.offsets = off[ring]
        self.weights = 1.0 / dist[ring]
        self._h, self._w = self.mask.shape
        shape = (batch, self._h, self._w)
        self._weighted = np.zeros(shape)  # sum of w * value over samples at distance in (0, radius]
        self._weight = np.zeros(shape)  # sum of w over the same samples
        self._hits = np.zeros(shape)  # number of samples at distance 0
        self._hit_sum = np.zeros(shape)  # sum of their values

    def reset(self, index: np.ndarray) -> None:
        """Forget the samples of the lakes in `index`."""
        for acc in (self._weighted, self._weight, self._hits, self._hit_sum):
            acc[index] = 0.0

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples, (B, K) arrays; their order does not matter."""
        b, _ = rows.shape
        shape, size = (b, self._h, self._w), b * self._h * self._w
        lake = np.broadcast_to(np.arange(b)[:, None], rows.shape)
        centre = ((lake * self._h + rows) * self._w + cols)[valid]
        self._hits += np.bincount(centre, minlength=size).reshape(shape)
        self._hit_sum += np.bincount(centre, weights=values[valid], minlength=size).reshape(shape)
        rr = rows[:, :, None] + self.offsets[:, 0]
        cc = cols[:, :, None] + self.offsets[:, 1]
        keep = valid[:, :, None] & (rr >= 0) & (rr < self._h) & (cc >= 0) & (cc < self._w)
        flat = ((lake[:, :, None] * self._h + rr) * self._w + cc)[keep]
        w = np.broadcast_to(self.weights, keep.shape)[keep]
        v = np.broadcast_to(values[:, :, None], keep.shape)[keep]
        self._weight += np.bincount(flat, weights=w, minlength=size).reshape(shape)
        self._weighted += np.bincount(flat, weights=w * v, minlength=size).reshape(shape)

    def predict(self) -> np.ndarray:
        """The current estimate (B, H, W) float32, a new array."""
        near = np.divide(self._weighted, self._weight, out=np.zeros_like(self._weight), where=self._weight > 0)
        hit = np.divide(self._hit_sum, self._hits, out=np.zeros_like(self._hits), where=self._hits > 0)
        return (np.where(self._hits > 0, hit, near) * self.mask).astype(np.float32)

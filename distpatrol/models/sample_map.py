"""The VAE-UNet's input of B lakes: the visit mask and the map of the last value measured at each cell."""

from __future__ import annotations

import numpy as np

from distpatrol.models.myopic import MyopicEstimator


class SampleMap:
    """Visit mask M^t and sample map Y^t of B lakes (paper §4.7; spec §4.4), one definition for data and inference.

    A water cell is visited once a valid sample lands on it; Y^t holds its latest measured value
    (the Myopic model of radius 0) and 0 wherever nothing was measured. Samples on land are ignored.
    It follows the `core.Estimator` protocol, with `predict` = Y^t, so an environment can drive it
    directly; `observation` stacks (M^t, Y^t) in the order of `vae_unet.CHANNELS`.

    Examples:
        >>> maps = SampleMap(np.ones((4, 5), bool), batch=1)
        >>> maps.update(np.array([[1, 1]]), np.array([[2, 2]]), np.array([[0.3, 0.7]]), np.ones((1, 2), bool))
        >>> maps.observation()[0, :, 1, 2].tolist()
        [1.0, 0.699999988079071]
    """

    name = "sample_map"

    def __init__(self, mask: np.ndarray, batch: int):
        self.mask = np.asarray(mask, dtype=bool)
        self.batch = batch
        self.visited = np.zeros((batch, *self.mask.shape), dtype=bool)
        """(B, H, W) bool: the water cells sampled since the lake's last reset."""
        self._values = MyopicEstimator(self.mask, batch, radius=0.0)

    def reset(self, index: np.ndarray) -> None:
        """Forget the samples of the lakes in `index`."""
        self._values.reset(index)
        self.visited[index] = False

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples, (B, K) arrays in time order along K."""
        ok = valid & self.mask[rows, cols]
        self._values.update(rows, cols, values, ok)
        self.visited[np.nonzero(ok)[0], rows[ok], cols[ok]] = True

    def predict(self) -> np.ndarray:
        """The sample map Y^t (B, H, W) float32, a view: copy it to keep it."""
        return self._values.predict()

    def observation(self) -> np.ndarray:
        """The network input (B, 2, H, W) float32: visit mask and sample map."""
        return np.stack([self.visited.astype(np.float32), self.predict()], axis=1)

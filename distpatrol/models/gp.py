"""The paper's Gaussian-process estimator: the posterior mean of a GP refitted on every sample."""

from __future__ import annotations

import warnings

import numpy as np

try:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "the 'gp' estimator needs scikit-learn; install the baselines extra: pip install 'distpatrol[baselines]'"
    ) from err


class GPEstimator:
    """Gaussian-process regression of B lakes (paper §5.2 after Peralta et al. 2021; spec §4.3).

    Kernel ``ConstantKernel(1.0, (1e-3, 1e3)) * RBF(length_scale, length_scale_bounds)`` on raw
    (row, col) cell coordinates, zero prior mean (no ``normalize_y``). The hyper-parameters are
    refitted by maximum marginal likelihood (L-BFGS-B from the initial values, no restarts) on
    every sample of the lake so far, repeats included, whenever the lake got new samples. Noise is
    a fixed ``alpha`` added to the kernel diagonal rather than a fitted WhiteKernel: the readings are
    exact by default, so the term is only a jitter that keeps repeated samples from making the
    kernel matrix singular, and a fitted noise level could explain sparse samples away as noise
    (a flat map). With measurement noise, set ``alpha`` to its variance. The output is the
    posterior mean at water cells, clipped to [0, 1] as the Estimator protocol requires; land is 0.
    The authors' model-comparison runs used an upper length-scale bound of 1e23 (spec §4.3).

    The fit is lazy: `predict` refits only the lakes that got samples since the last call, looping
    over lakes (the GP is a baseline), and caches the map. Convergence warnings are silenced.
    ``kernels[b]`` holds lake b's last fitted kernel (None before its first sample).

    Examples:
        >>> est = GPEstimator(np.ones((6, 6), bool), batch=1)
        >>> est.update(np.array([[1, 4]]), np.array([[1, 4]]), np.array([[0.2, 0.8]]), np.ones((1, 2), bool))
        >>> est.predict().shape
        (1, 6, 6)
    """

    name = "gp"

    def __init__(
        self,
        mask: np.ndarray,
        batch: int,
        *,
        length_scale: float = 1.0,
        length_scale_bounds: tuple[float, float] = (0.1, 100.0),
        alpha: float = 1e-3,
    ):
        self.mask = np.asarray(mask, dtype=bool)
        self.batch = batch
        self.alpha = alpha
        self.kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(length_scale, length_scale_bounds)
        self.kernels: list = [None] * batch
        self._water = np.argwhere(self.mask).astype(np.float64)
        self._x: list[list[np.ndarray]] = [[] for _ in range(batch)]
        self._y: list[list[np.ndarray]] = [[] for _ in range(batch)]
        self._stale = np.zeros(batch, dtype=bool)
        self._estimate = np.zeros((batch, *self.mask.shape), dtype=np.float32)

    def reset(self, index: np.ndarray) -> None:
        """Forget the samples of the lakes in `index`."""
        for b in np.arange(self.batch)[index]:
            self._x[b], self._y[b], self.kernels[b] = [], [], None
        self._estimate[index] = 0.0
        self._stale[index] = False

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples, (B, K) arrays."""
        for b in np.flatnonzero(valid.any(axis=1)):
            ok = valid[b]
            self._x[b].append(np.stack([rows[b, ok], cols[b, ok]], axis=1).astype(np.float64))
            self._y[b].append(values[b, ok].astype(np.float64))
            self._stale[b] = True

    def predict(self) -> np.ndarray:
        """The current estimate (B, H, W), a view: copy it to keep it."""
        for b in np.flatnonzero(self._stale):
            gp = GaussianProcessRegressor(self.kernel, alpha=self.alpha, n_restarts_optimizer=0, normalize_y=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gp.fit(np.concatenate(self._x[b]), np.concatenate(self._y[b]))
            self.kernels[b] = gp.kernel_
            mean = np.nan_to_num(gp.predict(self._water), nan=0.0)
            self._estimate[b][self.mask] = np.clip(mean, 0.0, 1.0)
        self._stale[:] = False
        return self._estimate

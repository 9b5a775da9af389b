"""Build an importance estimator by name."""

from __future__ import annotations

import numpy as np

from distpatrol.config.schema import EnvConfig
from distpatrol.models.knn import RadialKNNEstimator
from distpatrol.models.myopic import MyopicEstimator

ESTIMATORS = ("myopic", "rknn", "gp", "vae_unet")


def make_estimator(
    name: str,
    mask: np.ndarray,
    batch: int,
    *,
    radius: float = 2.0,
    knn_radius: float = 3.0,
    gp_alpha: float = 1e-3,
    model=None,
    vae_samples: int = 16,
    vae_keep_measured: bool = False,
    seed: int = 0,
):
    """The estimator `name` for B lakes sharing the water `mask`.

    Args:
        name: one of `ESTIMATORS`.
        mask: (H, W) navigable water.
        batch: number of lakes B.
        radius: Myopic influence radius in cells.
        knn_radius: rKNN radius in cells; the authors' is 3 whatever the Myopic radius (spec §4.2).
        gp_alpha: GP noise added to the kernel diagonal.
        model: the trained `VAEUNet` that "vae_unet" runs (required for it).
        vae_samples: prior samples averaged per VAE prediction (the authors': 1; configs/reference.yaml).
        vae_keep_measured: the VAE's estimate takes the measured value at measured cells (the authors': no).
        seed: seed of the VAE's noise.

    The GP (scikit-learn, the `baselines` extra) and the VAE (torch) are imported only when asked for.
    """
    if name == "myopic":
        return MyopicEstimator(mask, batch, radius=radius)
    if name == "rknn":
        return RadialKNNEstimator(mask, batch, radius=knn_radius)
    if name == "gp":
        from distpatrol.models.gp import GPEstimator

        return GPEstimator(mask, batch, alpha=gp_alpha)
    if name == "vae_unet":
        if model is None:
            raise ValueError("estimator 'vae_unet' needs a trained VAEUNet: pass model=")
        from distpatrol.models.vae_unet import VAEUNetEstimator

        return VAEUNetEstimator(model, mask, batch, samples=vae_samples, keep_measured=vae_keep_measured, seed=seed)
    raise ValueError(f"unknown estimator {name!r}; known: {', '.join(ESTIMATORS)}")


def estimator_options(env: EnvConfig) -> dict:
    """The `make_estimator` keywords that `env` sets: measured values are kept only where they are exact and stay so."""
    return dict(
        radius=env.estimator_radius, knn_radius=env.knn_radius, vae_samples=env.vae_samples,
        vae_keep_measured=env.vae_keep_measured and not env.dynamic and env.measurement_noise == 0,
    )

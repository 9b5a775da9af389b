"""Numpy separable Gaussian blur and the grid helpers shared by the ground truths."""

from __future__ import annotations

import math

import numpy as np


def water_mask(lake: object) -> np.ndarray:
    """Return the (H, W) bool water mask of a mask array or of any object with a ``mask`` attribute."""
    mask = np.asarray(getattr(lake, "mask", lake))
    if mask.ndim != 2:
        raise ValueError(f"the water mask must be 2-D (H, W), got shape {mask.shape}")
    mask = mask.astype(bool)
    if not mask.any():
        raise ValueError("the water mask has no water cell")
    return mask


def gaussian_kernel(sigma: float, truncate: float = 3.0) -> np.ndarray:
    """Return the normalised 1-D Gaussian kernel of standard deviation ``sigma``, radius ceil(truncate*sigma)."""
    if sigma <= 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    radius = max(1, math.ceil(truncate * sigma))
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    return kernel / kernel.sum()


def _blur_flat(flat: np.ndarray, kernel: np.ndarray, stride: int) -> np.ndarray:
    """Convolve a flat array with a symmetric ``kernel`` whose taps are ``stride`` elements apart (ends left unfinished)."""
    radius = len(kernel) // 2
    out = kernel[radius] * flat
    for d in range(1, radius + 1):
        s = d * stride
        out[s:-s] += kernel[radius + d] * (flat[: -2 * s] + flat[2 * s :])
    return out


def gaussian_blur(images: np.ndarray, sigma: float, truncate: float = 3.0) -> np.ndarray:
    """Blur the last two axes of ``images`` with an isotropic Gaussian of ``sigma`` cells (zero outside the grid).

    The images are copied into a zero border as wide as the kernel's radius and blurred as one flat array with
    contiguous shifted adds; taps that wrap across rows or images only read border zeros of the cells kept.
    """
    images = np.asarray(images)
    dtype = images.dtype if images.dtype.kind == "f" else np.float64
    kernel = gaussian_kernel(sigma, truncate).astype(dtype)
    radius = len(kernel) // 2
    height, width = images.shape[-2:]
    padded = np.zeros((*images.shape[:-2], height + 2 * radius, width + 2 * radius), dtype=dtype)
    padded[..., radius:-radius, radius:-radius] = images
    flat = _blur_flat(_blur_flat(padded.reshape(-1), kernel, 1), kernel, width + 2 * radius)
    return np.ascontiguousarray(flat.reshape(padded.shape)[..., radius:-radius, radius:-radius])


def normalise_over_water(fields: np.ndarray, water: np.ndarray) -> np.ndarray:
    """Min-max normalise each (H, W) field of a (B, H, W) stack over ``water`` to float32 [0, 1]; land and constant fields give 0."""
    low = np.where(water, fields, np.inf).min(axis=(1, 2), keepdims=True)
    span = np.where(water, fields, -np.inf).max(axis=(1, 2), keepdims=True) - low
    scaled = (fields - low) / np.where(span > 0, span, 1)
    return np.where(water, scaled, 0).astype(np.float32, copy=False)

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


class GaussianBlur:
    """Isotropic Gaussian blur of (..., H, W) stacks of one shape, zero outside the grid, reusing its buffers.

    The stack is copied into a zero border as wide as the kernel's radius and blurred as one flat array with
    contiguous shifted adds (taps that wrap across rows or images read only border zeros of the kept cells).
    Keeping the buffers between calls avoids re-faulting fresh pages on every call, which dominated the time.
    """

    def __init__(
        self, shape: tuple[int, ...], sigma: float, *, truncate: float = 3.0, dtype: type = np.float32
    ) -> None:
        """Prepare the kernel and work buffers for stacks of ``shape`` blurred by ``sigma`` cells."""
        self.kernel = gaussian_kernel(sigma, truncate).astype(dtype)
        self.radius = len(self.kernel) // 2
        *lead, height, width = shape
        self._padded = np.zeros((*lead, height + 2 * self.radius, width + 2 * self.radius), dtype=dtype)
        self._work = np.empty(self._padded.size, dtype=dtype)
        self._sum = np.empty(self._padded.size, dtype=dtype)
        self._result = np.empty(self._padded.size, dtype=dtype)

    def __call__(self, images: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Return the blurred ``images`` (written into ``out`` when given)."""
        r = self.radius
        inner = (Ellipsis, slice(r, -r), slice(r, -r))
        self._padded[inner] = images
        self._convolve(self._padded.reshape(-1), self._work, 1)
        self._convolve(self._work, self._result, self._padded.shape[-1])
        blurred = self._result.reshape(self._padded.shape)[inner]
        if out is None:
            return blurred.copy()
        np.copyto(out, blurred)
        return out

    def _convolve(self, src: np.ndarray, dst: np.ndarray, stride: int) -> None:
        """Write into ``dst`` the flat ``src`` convolved with the kernel, taps ``stride`` apart (ends unfinished)."""
        r, n = self.radius, len(src)
        np.multiply(src, self.kernel[r], out=dst)
        for d in range(1, r + 1):
            s = d * stride
            pair = self._sum[: n - 2 * s]
            np.add(src[: -2 * s], src[2 * s :], out=pair)
            pair *= self.kernel[r + d]
            dst[s:-s] += pair


def gaussian_blur(images: np.ndarray, sigma: float, truncate: float = 3.0) -> np.ndarray:
    """Blur the last two axes of ``images`` with an isotropic Gaussian of ``sigma`` cells (zero outside the grid)."""
    images = np.asarray(images)
    dtype = images.dtype if images.dtype.kind == "f" else np.float64
    return GaussianBlur(images.shape, sigma, truncate=truncate, dtype=dtype)(images)


def normalise_over_water(fields: np.ndarray, water: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Min-max normalise each (H, W) field of a stack over ``water`` into float32 [0, 1]; land, constant fields: 0."""
    values = np.take(fields.reshape(len(fields), -1), np.flatnonzero(water), axis=1)
    low = values.min(axis=1)[:, None, None]
    span = (values.max(axis=1)[:, None, None] - low).astype(np.float32)
    out = np.empty(fields.shape, dtype=np.float32) if out is None else out
    np.subtract(fields, low, out=out)
    np.divide(out, np.where(span > 0, span, np.float32(1)), out=out)
    np.multiply(out, water.astype(np.float32), out=out)
    np.add(out, np.float32(0), out=out)  # turns the -0.0 of land cells below the water minimum into 0.0
    return out

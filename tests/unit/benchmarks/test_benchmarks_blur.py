"""Tests of the numpy Gaussian blur and the water normalisation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from distpatrol.benchmarks.blur import GaussianBlur, gaussian_blur, gaussian_kernel, normalise_over_water, water_mask


def direct_blur(images: np.ndarray, sigma: float) -> np.ndarray:
    """The 2-D zero-padded convolution with the outer product of the kernel, written out tap by tap."""
    kernel = gaussian_kernel(sigma)
    r = len(kernel) // 2
    h, w = images.shape[-2:]
    padded = np.pad(images, [(0, 0)] * (images.ndim - 2) + [(r, r), (r, r)])
    out = np.zeros_like(images, dtype=float)
    for i in range(-r, r + 1):
        for j in range(-r, r + 1):
            out += kernel[i + r] * kernel[j + r] * padded[..., r + i : r + i + h, r + j : r + j + w]
    return out


def test_kernel_is_normalised_and_symmetric():
    kernel = gaussian_kernel(0.8)
    assert len(kernel) == 7
    assert kernel.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(kernel, kernel[::-1])
    with pytest.raises(ValueError):
        gaussian_kernel(0.0)


@pytest.mark.parametrize("shape", [(9, 11), (3, 9, 11), (2, 2, 5, 4)])
@pytest.mark.parametrize("sigma", [0.5, 0.8, 1.7])
def test_blur_matches_direct_convolution(shape, sigma):
    images = np.random.default_rng(0).random(shape)
    np.testing.assert_allclose(gaussian_blur(images, sigma), direct_blur(images, sigma), atol=1e-12)


def test_blur_keeps_mass_away_from_edges_and_stacks_do_not_leak():
    images = np.zeros((3, 15, 15), dtype=np.float32)
    images[1, 7, 7] = 1.0
    out = GaussianBlur(images.shape, 0.8)(images)
    assert out.dtype == np.float32
    assert out[1].sum() == pytest.approx(1.0, rel=1e-5)
    assert not out[0].any() and not out[2].any()


def test_blur_object_reuses_buffers_and_writes_into_out():
    blur = GaussianBlur((2, 6, 7), 1.0)
    rng = np.random.default_rng(1)
    first, second = rng.random((2, 2, 6, 7), dtype=np.float32)
    out = np.empty((2, 6, 7), dtype=np.float32)
    assert blur(first, out=out) is out
    np.testing.assert_allclose(blur(second), direct_blur(second, 1.0), atol=1e-6)
    np.testing.assert_allclose(blur(first), out)


def test_normalise_over_water():
    water = np.zeros((4, 5), dtype=bool)
    water[1:3, 1:4] = True
    fields = np.random.default_rng(2).random((3, 4, 5)) + 5.0
    fields[2] = 7.0
    out = normalise_over_water(fields, water)
    assert out.dtype == np.float32
    assert (out[:, ~water] == 0).all() and not np.signbit(out).any()
    assert (out[:2, water].min(axis=1) == 0).all() and (out[:2, water].max(axis=1) == 1).all()
    assert (out[2] == 0).all()


def test_water_mask_accepts_lake_like_objects_and_rejects_bad_masks():
    mask = np.ones((3, 4), dtype=int)
    assert water_mask(SimpleNamespace(mask=mask, shape=(3, 4))).dtype == bool
    with pytest.raises(ValueError, match="2-D"):
        water_mask(np.ones(5, bool))
    with pytest.raises(ValueError, match="no water"):
        water_mask(np.zeros((3, 3), bool))

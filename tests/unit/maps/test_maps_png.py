"""Tests of the PNG loader: grey, RGB, alpha and threshold handling."""

import re

import numpy as np
import pytest
from PIL import Image

from distpatrol.maps import MapError, load_png


def test_grey_png(tmp_path):
    """Bright pixels are water, dark ones land."""
    pixels = np.array([[0, 255, 200], [127, 128, 10]], dtype=np.uint8)
    path = tmp_path / "grey.png"
    Image.fromarray(pixels, mode="L").save(path)
    lake = load_png(path, cell_size_m=25.0)
    np.testing.assert_array_equal(lake.mask, [[0, 1, 1], [0, 1, 0]])
    assert lake.name == "grey" and lake.cell_size_m == 25.0


def test_rgb_png_and_threshold(tmp_path):
    """RGB converts to grey; the threshold moves the shoreline."""
    pixels = np.zeros((2, 2, 3), dtype=np.uint8)
    pixels[0, 0] = (255, 255, 255)
    pixels[0, 1] = (0, 0, 255)
    pixels[1, 1] = (0, 200, 0)
    path = tmp_path / "rgb.png"
    Image.fromarray(pixels, mode="RGB").save(path)
    np.testing.assert_array_equal(load_png(path).mask, [[1, 0], [0, 0]])
    np.testing.assert_array_equal(load_png(path, threshold=20).mask, [[1, 1], [0, 1]])


def test_transparent_pixels_are_land(tmp_path):
    """Alpha 0 is land even when the pixel is white."""
    pixels = np.full((2, 2, 4), 255, dtype=np.uint8)
    pixels[0, 1, 3] = 0
    pixels[1, 0, 3] = 100
    path = tmp_path / "alpha.png"
    Image.fromarray(pixels, mode="RGBA").save(path)
    np.testing.assert_array_equal(load_png(path).mask, [[1, 0], [1, 1]])


def test_dark_png_has_no_water(tmp_path):
    """An image with no bright pixel names the file."""
    path = tmp_path / "dark.png"
    Image.fromarray(np.zeros((3, 3), dtype=np.uint8)).save(path)
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}: no water cells"):
        load_png(path)


def test_unreadable_png(tmp_path):
    """A file that is not an image names the file."""
    path = tmp_path / "broken.png"
    path.write_bytes(b"not a png")
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}: cannot read image"):
        load_png(path)


def test_missing_png(tmp_path):
    """A missing image names the path."""
    with pytest.raises(MapError, match="no such map file"):
        load_png(tmp_path / "absent.png")


def test_palette_transparency_is_land(tmp_path):
    """A palette image's transparent index is land."""
    image = Image.fromarray(np.array([[0, 1], [1, 0]], dtype=np.uint8)).convert("P")
    image.putpalette([255, 255, 255, 255, 255, 255])
    path = tmp_path / "palette.png"
    image.save(path, transparency=1)
    np.testing.assert_array_equal(load_png(path).mask, [[1, 0], [0, 1]])


def test_sixteen_bit_grey_is_scaled(tmp_path):
    """16-bit grey levels are compared after scaling to 0..255."""
    pixels = np.array([[0, 65535], [40000, 200]], dtype=np.uint16)
    path = tmp_path / "deep.png"
    Image.fromarray(pixels).save(path)
    np.testing.assert_array_equal(load_png(path).mask, [[0, 1], [1, 0]])

"""Tests of the benchmark PNG renderings."""

from __future__ import annotations

import numpy as np
import pytest

from distpatrol.viz.benchmark import benchmark_frames, render_benchmark

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_width(data: bytes) -> int:
    """The image width stored in a PNG's IHDR chunk."""
    return int.from_bytes(data[16:20], "big")


@pytest.mark.parametrize("name", ["shekel", "algae_bloom"])
def test_frames_static_and_dynamic(name, island_lake):
    static = benchmark_frames(name, island_lake, 3, dynamic=False)
    dynamic = benchmark_frames(name, island_lake, 3, dynamic=True, n_frames=4, every=10)
    assert static.shape == (1, *island_lake.shape)
    assert dynamic.shape == (4, *island_lake.shape)
    np.testing.assert_array_equal(dynamic[0], static[0])
    assert not np.array_equal(dynamic[0], dynamic[-1])


def test_render_one_frame_and_a_strip(island_lake, tmp_path):
    frames = benchmark_frames("algae_bloom", island_lake, 3, dynamic=True, n_frames=3, every=5)
    one = render_benchmark(frames[:1], island_lake, tmp_path / "one.png", title="algae bloom, seed 3")
    strip = render_benchmark(frames, island_lake, tmp_path / "sub" / "strip.png", title="dynamic", steps=[0, 5, 10])
    for path in (one, strip):
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 2_000
    assert png_width(strip.read_bytes()) > 2 * png_width(one.read_bytes())


def test_render_rejects_mismatched_inputs(island_lake, tmp_path):
    with pytest.raises(ValueError, match="mask"):
        render_benchmark(np.zeros((1, 5, 5)), island_lake, tmp_path / "x.png", title="x")
    with pytest.raises(ValueError, match="labels"):
        render_benchmark(np.zeros((2, *island_lake.shape)), island_lake, tmp_path / "x.png", title="x", steps=[0])

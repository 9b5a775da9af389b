"""Tests of the 0/1 text-grid loader and writer, including every malformed-file error."""

import re

import numpy as np
import pytest

from distpatrol.maps import Lake, MapError, load_text_grid, save_text_grid


def write(tmp_path, text, name="grid.txt"):
    """Write ``text`` to a file in ``tmp_path`` and return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def test_round_trip(tmp_path):
    """save_text_grid then load_text_grid gives back the same mask."""
    rng = np.random.default_rng(3)
    mask = rng.random((7, 9)) < 0.5
    mask[3, 4] = True
    path = tmp_path / "round.txt"
    save_text_grid(Lake(mask, name="round"), path, comment="first line\nsecond line")
    loaded = load_text_grid(path, cell_size_m=50.0)
    np.testing.assert_array_equal(loaded.mask, mask)
    assert loaded.name == "round" and loaded.cell_size_m == 50.0
    assert path.read_text().startswith("# first line\n# second line\n")


def test_authors_style_grid_with_comments_and_blank_lines(tmp_path):
    """Comment lines, blank lines and 0.0/1.0 tokens are accepted."""
    path = write(tmp_path, "# header\n0 0 0\n\n0 1 0\n  # indented comment\n0 1.0 0.0\n")
    lake = load_text_grid(path, name="given")
    np.testing.assert_array_equal(lake.mask, [[0, 0, 0], [0, 1, 0], [0, 1, 0]])
    assert lake.name == "given"


def test_ragged_row_names_file_and_line(tmp_path):
    """A row of the wrong length reports the file, line and counts."""
    path = write(tmp_path, "# c\n0 0 0\n0 1 0\n0 1\n")
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}, line 4: expected 3 values, got 2"):
        load_text_grid(path)


def test_bad_token_names_file_line_and_column(tmp_path):
    """A value other than 0/1 reports the file, line and column."""
    path = write(tmp_path, "0 0 0\n0 1 0\n0 0 2\n")
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}, line 3: value '2' at column 3 is not 0 or 1"):
        load_text_grid(path)


def test_non_numeric_token(tmp_path):
    """A non-numeric token is refused the same way."""
    path = write(tmp_path, "0 x 0\n")
    with pytest.raises(MapError, match=r"line 1: value 'x' at column 2"):
        load_text_grid(path)


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_file(tmp_path, text):
    """A file without grid rows names the file."""
    path = write(tmp_path, text)
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}: empty map"):
        load_text_grid(path)


def test_no_water(tmp_path):
    """An all-land grid names the file."""
    path = write(tmp_path, "0 0\n0 0\n", name="x.txt")
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}: no water cells"):
        load_text_grid(path)


def test_missing_file(tmp_path):
    """A missing file names the path."""
    path = tmp_path / "absent.txt"
    with pytest.raises(MapError, match=rf"{re.escape(str(path))}: no such map file"):
        load_text_grid(path)

"""Unowned views: the same elements as the array, refused for a strided one."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from distpatrol.unowned import unowned


@numba.njit
def _sum_through_view(array):
    view = unowned(array)
    view[0] += 1  # the view writes through to the array
    return view.sum(), view.shape


def test_a_view_holds_the_arrays_elements_and_writes_through():
    array = np.arange(12, dtype=np.int64).reshape(3, 4)
    total, shape = _sum_through_view(array)
    assert total == 66 + 4 and shape == (3, 4) and array[0].tolist() == [1, 2, 3, 4]


def test_a_strided_array_is_refused():
    with pytest.raises(ValueError, match="not C-contiguous"):
        _sum_through_view(np.arange(12, dtype=np.int64).reshape(3, 4)[:, ::2])

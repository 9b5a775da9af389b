"""Unowned array views for compiled code: helpers handed them pay no reference counting."""

from __future__ import annotations

import numba
from numba.core import cgutils, types
from numba.extending import intrinsic


@intrinsic
def _address(typingctx, address):  # pragma: no cover - compiled
    """The integer `address` as a void pointer."""

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@numba.njit(cache=True, nogil=True)
def unowned(array):  # pragma: no cover - compiled
    """A view of C-contiguous `array` without its reference count, for the compiled helpers it is passed to.

    Compiled code counts every array it is handed with two atomic operations per call, most of what a
    small helper costs. The caller keeps `array` alive while the view is in use: an argument, or an
    array it uses after the view's last use (a view of it that it returns, for one).
    """
    if not array.flags.c_contiguous:
        raise ValueError("unowned: the array is not C-contiguous")
    return numba.carray(_address(array.ctypes.data), array.shape, array.dtype)

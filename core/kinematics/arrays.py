"""Array copies for the compiled kernels. numba compiles a slice assignment between arrays
(``a[:] = b``) with its broadcasting and the formatting of its shape error: 4-5 s of a
machine's first run for each kernel that has one. These loops copy the same values and
compile in a fraction of that."""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def copy_vec(dst, src):  # pragma: no cover - numba
    """dst[:] = src for 1-D arrays of the same length."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def copy_mat(dst, src):  # pragma: no cover - numba
    """dst[:, :] = src for 2-D arrays of the same shape."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]

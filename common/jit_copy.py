"""Row copies for compiled code, written as loops.

numba compiles an array-to-array assignment (``a[:n] = b[:n]``, ``a[i] = b``) with a shape
check whose error message it formats in compiled code: ~5 s of compile time per function that
contains one, cold, for a copy that takes nanoseconds. These loops have no such check: the
caller guarantees the shapes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)


@njit(cache=True)
def copy_rows(dst: np.ndarray, src: np.ndarray, n: int) -> None:
    """dst[:n] = src[:n] for 2-D arrays of the same width."""
    for i in range(n):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True)
def copy_row(dst: np.ndarray, i: int, src: np.ndarray) -> None:
    """dst[i] = src for a 2-D dst and a 1-D src of its width."""
    for j in range(src.shape[0]):
        dst[i, j] = src[j]

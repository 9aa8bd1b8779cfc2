"""Compiled single-pass scan of the static-log checks (:mod:`imucal.noise.analysis`).

:func:`extremes` finds every column's minimum and maximum and how often each occurs in
one pass over the rows of an (N, C) array; numpy needs four strided passes per column
(min, max and two comparisons), about 0.25 s for three axes of a 24-h 100 Hz log
against 0.03 s here. Imported lazily (numba), compiled code cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@numba.njit(cache=True, nogil=True)
def extremes(
    values: FloatArray,
) -> tuple[FloatArray, FloatArray, IntArray, IntArray, BoolArray]:
    """Per column: min, max, how many samples equal each, and whether a NaN occurs.

    Parameters
    ----------
    values
        Shape (N, C), any strides.

    Returns
    -------
    low, high
        Minimum and maximum over the non-NaN samples, shape (C,) (+inf and −inf when
        there are none).
    n_low, n_high
        Samples equal to ``low`` and to ``high``, shape (C,).
    has_nan
        Shape (C,).
    """
    n, n_cols = values.shape
    low = np.full(n_cols, np.inf)
    high = np.full(n_cols, -np.inf)
    n_low = np.zeros(n_cols, dtype=np.int64)
    n_high = np.zeros(n_cols, dtype=np.int64)
    has_nan = np.zeros(n_cols, dtype=np.bool_)
    for k in range(n):
        for c in range(n_cols):
            x = values[k, c]
            if x != x:
                has_nan[c] = True
                continue
            if x > high[c]:
                high[c] = x
                n_high[c] = 1
            elif x == high[c]:
                n_high[c] += 1
            if x < low[c]:
                low[c] = x
                n_low[c] = 1
            elif x == low[c]:
                n_low[c] += 1
    return low, high, n_low, n_high, has_nan

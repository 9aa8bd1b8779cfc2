"""Compiled robust scatter of first differences for the motion check
(:func:`imucal.noise.analysis.find_motion`).

:func:`diff_median_mad` gives, per column of an (N, C) array, the median of the first
differences and the median of their absolute departures from it, exactly as
``np.median(d, axis=0)`` and ``np.median(np.abs(d - med), axis=0)`` with
``d = np.diff(values, axis=0)`` (the same floating-point values: each median is an
element of the data, or the mean ``(a + b) / 2`` of the two middle ones, found by
selection, not by arithmetic). numpy needs the (N−1, C) difference and absolute
arrays and two partitions along the strided axis, about 4 s of CPU and 400 MB for
the six axes of a 24-h 100 Hz log; here one (N−1,) buffer is reused per column and each
median is one branch-free pass that counts the values below a bracket taken from a regular sample
and keeps those inside it (a small fraction), then selects among only those. When the bracket
misses (possible for adversarial data such as a period that aliases the sample), the column
is sorted in full: slower, the same result. Imported lazily (numba), cached on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_SAMPLE = 16384
"""Values in the regular sample that brackets a median."""

_MARGIN = 6.0
"""Half-width of the bracket in binomial standard deviations of the sample rank."""


@numba.njit(cache=True, nogil=True)
def _select(values: FloatArray, j: int) -> None:
    """Reorder ``values`` (no NaN) in place so that ``values[j]`` is its j-th smallest,
    none before it larger and none after it smaller (Hoare's selection, median of three
    pivots; a loop that numba compiles in a fraction of a second, against about 5 s for
    its ``np.partition``)."""
    lo = 0
    hi = values.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        a, b, c = values[lo], values[mid], values[hi]
        pivot = max(min(a, b), min(max(a, b), c))
        i, k = lo, hi
        while i <= k:
            while values[i] < pivot:
                i += 1
            while values[k] > pivot:
                k -= 1
            if i <= k:
                values[i], values[k] = values[k], values[i]
                i += 1
                k -= 1
        if j <= k:
            hi = k
        elif j >= i:
            lo = i
        else:
            return


@numba.njit(cache=True, nogil=True)
def _kth_pair(data: FloatArray, m: int, k: int) -> tuple[float, float]:
    """The k-th and (k+1)-th smallest (0-based) of ``data[:m]`` (no NaN), by a bracket
    from a regular sample, with a full sort as the fallback."""
    if m <= 4 * _SAMPLE:
        s = np.sort(data[:m])
        return s[k], s[min(k + 1, m - 1)]
    step = m // _SAMPLE
    sample = np.empty(_SAMPLE)
    for i in range(_SAMPLE):
        sample[i] = data[i * step]
    sample.sort()
    p = k / m
    spread = _MARGIN * math.sqrt(_SAMPLE * p * (1.0 - p)) + 2.0
    lo_i = int(p * _SAMPLE - spread)
    hi_i = int(p * _SAMPLE + spread) + 1
    lo = -np.inf if lo_i < 0 else sample[lo_i]
    hi = np.inf if hi_i >= _SAMPLE else sample[hi_i]
    capacity = m // 8 + 16
    inside = np.empty(capacity + 1)
    below = 0
    kept = 0
    overflow = False
    for i in range(m):
        # branch-free: about half of the values fall below the bracket, at random
        x = data[i]
        below += x < lo
        inside[kept] = x
        kept += (x >= lo) & (x <= hi)
        if kept == capacity:
            overflow = True
            break
    if not overflow and below <= k and k + 1 < below + kept:
        j = k - below
        part = inside[:kept]
        _select(part, j)
        return part[j], part[j + 1 :].min()
    s = np.sort(data[:m])
    return s[k], s[min(k + 1, m - 1)]


@numba.njit(cache=True, nogil=True)
def _median(data: FloatArray, m: int) -> float:
    """numpy's median of ``data[:m]`` (m ≥ 1, no NaN)."""
    k = (m - 1) // 2
    a, b = _kth_pair(data, m, k)
    if m % 2 == 1:
        return a
    return (a + b) / 2.0


@numba.njit(cache=True, nogil=True)
def diff_median_mad(values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per column: the median of the first differences and the median absolute
    deviation of the differences from that median (not scaled).

    Parameters
    ----------
    values
        Shape (N, C), N ≥ 2, any strides.

    Returns
    -------
    med, mad
        Shape (C,), in the unit of ``values``; NaN for a column holding a NaN (as numpy).
    """
    n, n_cols = values.shape
    m = n - 1
    med = np.empty(n_cols)
    mad = np.empty(n_cols)
    buffer = np.empty(m)
    for c in range(n_cols):
        has_nan = False
        for i in range(m):
            d = values[i + 1, c] - values[i, c]
            if d != d:
                has_nan = True
            buffer[i] = d
        if has_nan:
            med[c] = np.nan
            mad[c] = np.nan
            continue
        centre = _median(buffer, m)
        for i in range(m):
            buffer[i] = abs(buffer[i] - centre)
        med[c] = centre
        mad[c] = _median(buffer, m)
    return med, mad


@numba.njit(cache=True, nogil=True)
def abs_median(values: FloatArray) -> float:
    """``np.median(np.abs(values))`` over all elements (the same floating-point value),
    with one buffer and one selection pass instead of numpy's absolute copy and full
    partition.

    Parameters
    ----------
    values
        Shape (N, C), any strides, N·C ≥ 1.

    Returns
    -------
    float
        The median absolute value, in the unit of ``values``; NaN when one is NaN.
    """
    n, n_cols = values.shape
    m = n * n_cols
    buffer = np.empty(m)
    j = 0
    for i in range(n):
        for c in range(n_cols):
            x = values[i, c]
            if x != x:
                return np.nan
            buffer[j] = abs(x)
            j += 1
    return _median(buffer, m)

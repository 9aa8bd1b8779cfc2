"""Compiled single-pass scans of the static-log and unit checks (:mod:`imucal.noise.analysis`,
:mod:`imucal.io.validation`).

:func:`window_moments` gives the mean and variance of every column over consecutive
windows and which windows touch a clipping level, in one pass (the unit check's
quiet-window search). :func:`extremes` finds every column's minimum and maximum and how
often each occurs in one pass over the rows of an (N, C) array; numpy needs four
strided passes per column (min, max and two comparisons), about 0.25 s for three axes
of a 24-h 100 Hz log against 0.03 s here. Imported lazily (numba), compiled code cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


_EXTREMES_BLOCK = 8192
"""Rows per block of :func:`extremes` (three columns: 192 kB)."""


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
    # per block of rows (in cache) and column: the block's extremes (min/max skip NaN,
    # keep the first of equal values), then how many of its samples equal them; two
    # branch-free loops, about twice as fast as one loop that resets its counts
    for start in range(0, n, _EXTREMES_BLOCK):
        stop = min(n, start + _EXTREMES_BLOCK)
        for c in range(n_cols):
            lo = low[c]
            hi = high[c]
            nan = False
            for k in range(start, stop):
                x = values[k, c]
                nan |= x != x
                lo = min(lo, x)
                hi = max(hi, x)
            has_nan[c] |= nan
            at_lo = 0
            at_hi = 0
            for k in range(start, stop):
                x = values[k, c]
                at_lo += x == lo
                at_hi += x == hi
            if lo < low[c]:
                low[c] = lo
                n_low[c] = 0
            if hi > high[c]:
                high[c] = hi
                n_high[c] = 0
            if lo == low[c]:
                n_low[c] += at_lo
            if hi == high[c]:
                n_high[c] += at_hi
    return low, high, n_low, n_high, has_nan


@numba.njit(cache=True, nogil=True)
def window_moments(values: FloatArray, window: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Mean and variance of every column over consecutive windows, and which windows
    touch a column's clipping level, in one pass over the rows.

    The mean and variance are those of ``a.mean(axis=1)`` and ``a.var(axis=1)`` for
    ``a = values[:W * window].reshape(W, window, C)`` (the same floating-point values:
    numpy sums along that axis left to right, as here), without its (N, C) temporaries.
    A column's levels are its maximum and its minimum over those W·window rows, each
    watched when at least three samples equal it and the column holds no NaN; a window
    touches when one of its samples equals a watched level of its column. (A window
    holds the column's maximum exactly when its own maximum is it, so the levels come
    from per-window extremes, without a second pass over the rows.)

    Parameters
    ----------
    values
        Shape (N, C), any strides.
    window
        Rows per window (≥ 1); W = N // window windows, the remaining rows ignored.

    Returns
    -------
    mean, var
        Shape (W, C), in the unit of ``values`` (squared for ``var``).
    touches
        Shape (W,).
    """
    n, n_cols = values.shape
    n_windows = n // window
    mean = np.empty((n_windows, n_cols))
    var = np.empty((n_windows, n_cols))
    w_high = np.empty((n_windows, n_cols))
    w_low = np.empty((n_windows, n_cols))
    n_high = np.zeros((n_windows, n_cols), dtype=np.int64)
    n_low = np.zeros((n_windows, n_cols), dtype=np.int64)
    nan = np.zeros(n_cols, dtype=np.bool_)
    for w in range(n_windows):
        start = w * window
        for c in range(n_cols):
            # branch-free: the sum and the extremes, then the squares and how many
            # samples equal the extremes (min/max skip NaN; a NaN makes the mean NaN)
            acc = 0.0
            high = -np.inf
            low = np.inf
            for k in range(start, start + window):
                x = values[k, c]
                acc += x
                high = max(high, x)
                low = min(low, x)
            centre = acc / window
            nan[c] |= centre != centre
            acc = 0.0
            at_high = 0
            at_low = 0
            for k in range(start, start + window):
                x = values[k, c]
                d = x - centre
                acc += d * d
                at_high += x == high
                at_low += x == low
            mean[w, c] = centre
            var[w, c] = acc / window
            w_high[w, c] = high
            w_low[w, c] = low
            n_high[w, c] = at_high
            n_low[w, c] = at_low
    touches = np.zeros(n_windows, dtype=np.bool_)
    for c in range(n_cols):
        if nan[c] or n_windows == 0:
            continue
        for side in range(2):  # the maximum, then the minimum
            ext = w_high if side == 0 else w_low
            counts = n_high if side == 0 else n_low
            level = ext[0, c]
            for w in range(n_windows):
                x = ext[w, c]
                if (side == 0 and x > level) or (side == 1 and x < level):
                    level = x
            total = 0
            for w in range(n_windows):
                if ext[w, c] == level:
                    total += counts[w, c]
            if total >= 3:
                for w in range(n_windows):
                    touches[w] |= ext[w, c] == level
    return mean, var, touches


@numba.njit(cache=True, nogil=True)
def _pairwise(values: FloatArray, c: int, start: int, n: int) -> float:
    """numpy's pairwise sum of ``values[start:start + n, c]`` (its ``add`` reduction
    loop: serial below 8 terms, 8 accumulators up to 128, halves beyond), the same
    floating-point value."""
    if n < 8:
        res = -0.0
        for i in range(start, start + n):
            res += values[i, c]
        return res
    if n <= 128:
        r0 = values[start, c]
        r1 = values[start + 1, c]
        r2 = values[start + 2, c]
        r3 = values[start + 3, c]
        r4 = values[start + 4, c]
        r5 = values[start + 5, c]
        r6 = values[start + 6, c]
        r7 = values[start + 7, c]
        i = 8
        while i < n - (n % 8):
            k = start + i
            r0 += values[k, c]
            r1 += values[k + 1, c]
            r2 += values[k + 2, c]
            r3 += values[k + 3, c]
            r4 += values[k + 4, c]
            r5 += values[k + 5, c]
            r6 += values[k + 6, c]
            r7 += values[k + 7, c]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += values[start + i, c]
            i += 1
        return res
    half = n // 2
    half -= half % 8
    return _pairwise(values, c, start, half) + _pairwise(values, c, start + half, n - half)


@numba.njit(cache=True, nogil=True)
def window_sums(values: FloatArray, window: int) -> FloatArray:
    """Sums of consecutive windows of ``window`` rows of every column, shape (W, C) with
    W = N // window (the remaining rows ignored), as ``np.add.reduceat`` gives them for
    a C-contiguous (N, 3) array: each window's first row plus numpy's pairwise sum of
    the others (:func:`_pairwise`), the same floating-point values
    (``tests/test_noise_scan_kernel.py`` compares them), without numpy's per-window
    loop set-up.

    Parameters
    ----------
    values
        Shape (N, C), unit.
    window
        Rows per window, ≥ 1.
    """
    n, n_cols = values.shape
    n_windows = n // window
    out = np.empty((n_windows, n_cols))
    for w in range(n_windows):
        start = w * window
        for c in range(n_cols):
            out[w, c] = values[start, c] + _pairwise(values, c, start + 1, window - 1)
    return out


#: Widest range of sampling intervals (ns) :func:`interval_median` counts in bins of
#: 1 ns (8 MB of counters); wider ranges are left to numpy.
INTERVAL_BINS = 1 << 20


@numba.njit(cache=True, nogil=True)
def interval_median(t_ns: IntArray) -> tuple[float, bool]:
    """``float(np.median(np.diff(t_ns)))`` (the same value) without the N − 1 intervals:
    two passes over the timestamps, the intervals counted in bins of 1 ns between their
    minimum and maximum.

    Parameters
    ----------
    t_ns
        Shape (N,), N ≥ 2, int64 ns.

    Returns
    -------
    median, done
        The median interval, ns; ``done`` is false (and the median NaN) when the
        intervals span more than ``INTERVAL_BINS`` ns, which this does not count.
    """
    m = t_ns.shape[0] - 1
    low = t_ns[1] - t_ns[0]
    high = low
    for i in range(1, m):
        d = t_ns[i + 1] - t_ns[i]
        low = min(low, d)
        high = max(high, d)
    span = high - low
    if span < 0 or span >= INTERVAL_BINS:  # (negative: the span overflowed int64)
        return np.nan, False
    counts = np.zeros(span + 1, dtype=np.int64)
    for i in range(m):
        counts[t_ns[i + 1] - t_ns[i] - low] += 1
    k = (m - 1) // 2  # the k-th and (k+1)-th smallest (0-based)
    seen = 0
    a = -1
    b = -1
    for j in range(counts.shape[0]):
        seen += counts[j]
        if a < 0 and seen > k:
            a = j
        if seen > k + 1:
            b = j
            break
    if b < 0:
        b = a
    if m % 2 == 1:
        return float(a + low), True
    return (float(a + low) + float(b + low)) / 2.0, True

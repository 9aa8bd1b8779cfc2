"""Compiled order statistics of the static and unit checks
(:func:`imucal.noise.analysis.find_motion`, :func:`imucal.io.validation.check_units`).

:func:`diff_median_mad` gives, per column of an (N, C) array, the median of the first
differences and the median of their absolute departures from it, exactly as
``np.median(d, axis=0)`` and ``np.median(np.abs(d - med), axis=0)`` with
``d = np.diff(values, axis=0)`` (the same floating-point values: each median is an
element of the data, or the mean ``(a + b) / 2`` of the two middle ones, found by
selection, not by arithmetic); :func:`abs_median` is ``np.median(np.abs(values))`` and
:func:`norm_order_pair` two neighbouring order statistics of the row norms (a percentile).
numpy needs the full-size difference, absolute or norm arrays and partitions of them;
here each quantity is computed on the fly (no full-size buffer) and each order statistic
is one branch-free pass over the rows (all columns at once) that counts the values below
a bracket taken from a regular sample and keeps those inside it (a small fraction),
then selects among only those. When the bracket misses (possible for adversarial data
such as a period that aliases the sample), the group is materialised and sorted in
full: slower, the same result. Imported lazily (numba), cached on disk.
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

_BLOCK = 4096
"""Rows per block of the counting pass (3 columns: 96 kB, in a core's L2 cache)."""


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
def _smallest(values: FloatArray) -> float:
    """The smallest of ``values`` (non-empty, no NaN)."""
    out = values[0]
    for x in values:
        out = min(out, x)
    return out


#: What :func:`_value` reads: the first difference of a column, its absolute departure
#: from a centre (the two kinds over N − 1 rows, numbered first), the absolute value of
#: an element, the Euclidean norm of a row.
_DIFF, _ABS_DEV, _ABS, _NORM = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True)
def _value(src: FloatArray, kind: int, i: int, c: int, centre: FloatArray) -> float:
    """Value ``i`` of group ``c`` of the quantity ``kind`` of ``src`` (N, C), computed in
    the order numpy computes it (``np.diff``; ``np.abs(d - med)``; ``np.abs``;
    ``np.linalg.norm(axis=1)``, whose three squares are summed left to right)."""
    if kind == _DIFF:
        return src[i + 1, c] - src[i, c]
    if kind == _ABS_DEV:
        return abs((src[i + 1, c] - src[i, c]) - centre[c])
    if kind == _ABS:
        return abs(src[i, c])
    x = src[i, 0]
    y = src[i, 1]
    z = src[i, 2]
    return math.sqrt(x * x + y * y + z * z)


@numba.njit(cache=True, nogil=True)
def _count_block(
    src: FloatArray,
    kind: int,
    c: int,
    start: int,
    stop: int,
    centre: FloatArray,
    a: float,
    b: float,
    store: FloatArray,
    n_kept: int,
) -> tuple[int, int, int]:
    """Over rows ``start:stop`` of column ``c``: how many values of the quantity ``kind``
    fall below ``a`` and how many are NaN; those in [a, b] are appended to ``store`` from
    ``n_kept`` on (``store`` must hold ``n_kept + stop - start + 1`` values: the caller
    checks). Returns (below, kept, NaN). One loop per kind, each branch-free (about half
    of the values fall below the bracket, at random); the write index is unsigned (no
    negative-index wrap-around) and nothing but the count is carried from one value to
    the next, which halves the time of a loop that also bounded it."""
    n_below = 0
    n_nan = 0
    kept = np.uint64(n_kept)
    if kind == _DIFF:
        for i in range(start, stop):
            x = src[i + 1, c] - src[i, c]
            n_nan += x != x
            n_below += x < a
            store[kept] = x
            kept += np.uint64((x >= a) & (x <= b))
    elif kind == _ABS_DEV:
        m = centre[c]
        for i in range(start, stop):
            x = abs((src[i + 1, c] - src[i, c]) - m)
            n_nan += x != x
            n_below += x < a
            store[kept] = x
            kept += np.uint64((x >= a) & (x <= b))
    elif kind == _ABS:
        for i in range(start, stop):
            x = abs(src[i, c])
            n_nan += x != x
            n_below += x < a
            store[kept] = x
            kept += np.uint64((x >= a) & (x <= b))
    else:
        for i in range(start, stop):
            x = _value(src, _NORM, i, 0, centre)
            n_nan += x != x
            n_below += x < a
            store[kept] = x
            kept += np.uint64((x >= a) & (x <= b))
    return n_below, int(np.int64(kept)), n_nan


@numba.njit(cache=True, nogil=True)
def _kth_pairs(
    src: FloatArray, kind: int, centre: FloatArray, k: int, pooled: bool
) -> tuple[FloatArray, FloatArray]:
    """The k-th and (k+1)-th smallest (0-based) values of every group of a quantity of
    ``src`` (shape (N, C), any strides), computed on the fly: no full-size buffer.

    Groups: one per column (``pooled`` false: ``kind`` _DIFF or _ABS_DEV over the N − 1
    rows, or _ABS over N), or one for all (``pooled``: _ABS over all N·C elements, _NORM
    over the N rows). Each group's values are counted against a bracket from a regular
    sample in one branch-free pass over the rows (all groups at once), those inside it
    kept (a small fraction); when a bracket misses, that group is materialised and
    selected among all: slower, the same result. NaN in a group gives NaN (as numpy's
    median).

    Returns
    -------
    low, high
        Shape (G,): the k-th and the (k+1)-th smallest (the k-th again when k is last).
    """
    n, n_cols = src.shape
    rows = n - 1 if kind <= _ABS_DEV else n  # the differences: one fewer
    per_row = 1 if kind == _NORM else n_cols
    n_groups = 1 if pooled else per_row
    m = rows * per_row if pooled else rows
    low = np.empty(n_groups)
    high = np.empty(n_groups)
    lo = np.full(n_groups, -np.inf)
    hi = np.full(n_groups, np.inf)
    small = m <= 4 * _SAMPLE
    if not small:
        step = rows // _SAMPLE
        sample = np.empty(_SAMPLE)
        p = k / m
        spread = _MARGIN * math.sqrt(_SAMPLE * p * (1.0 - p)) + 2.0
        lo_i = int(p * _SAMPLE - spread)
        hi_i = int(p * _SAMPLE + spread) + 1
        for g in range(n_groups):
            for s in range(_SAMPLE):
                # pooled: rows at the regular step, columns in turn
                c = s % per_row if pooled else g
                sample[s] = _value(src, kind, s * step, c, centre)
            # the two order statistics of the sample by selection (no sort: numba's
            # sort takes seconds to compile); a NaN spoils the bracket, not the result
            if lo_i >= 0:
                _select(sample, lo_i)
                lo[g] = sample[lo_i]
            if hi_i < _SAMPLE:
                top = sample[max(lo_i, 0) :]
                _select(top, hi_i - max(lo_i, 0))
                hi[g] = top[hi_i - max(lo_i, 0)]
    capacity = m // 8 + 16
    inside = np.empty((n_groups, capacity + 1))
    below = np.zeros(n_groups, dtype=np.int64)
    kept = np.zeros(n_groups, dtype=np.int64)
    has_nan = np.zeros(n_groups, dtype=np.bool_)
    # a group whose next block might not fit its store: the bracket is too wide, the
    # group takes the full path below (the same result)
    overflow = np.zeros(n_groups, dtype=np.bool_)
    if not small:
        # blocks of rows (in cache), each group's counters in registers within a block
        for start in range(0, rows, _BLOCK):
            stop = min(rows, start + _BLOCK)
            for c in range(per_row):
                g = 0 if pooled else c
                if overflow[g]:
                    continue
                if kept[g] + (stop - start) > capacity:
                    overflow[g] = True
                    continue
                n_below, n_kept, n_nan = _count_block(
                    src, kind, c, start, stop, centre, lo[g], hi[g], inside[g], kept[g]
                )
                below[g] += n_below
                kept[g] = n_kept
                has_nan[g] |= n_nan > 0
    for g in range(n_groups):
        if has_nan[g]:
            low[g] = np.nan
            high[g] = np.nan
            continue
        if not small and not overflow[g] and below[g] <= k and k + 1 < below[g] + kept[g]:
            j = k - below[g]
            part = inside[g, : kept[g]]
            _select(part, j)
            low[g] = part[j]
            high[g] = _smallest(part[j + 1 :])
            continue
        # small, or the bracket missed: every value of the group, selected among all
        values = np.empty(m)
        t = 0
        nan = False
        for i in range(rows):
            for c in range(per_row):
                if pooled or c == g:
                    x = _value(src, kind, i, c, centre)
                    nan |= x != x
                    values[t] = x
                    t += 1
        if nan:
            low[g] = np.nan
            high[g] = np.nan
            continue
        _select(values, k)
        low[g] = values[k]
        high[g] = _smallest(values[k + 1 :]) if k + 1 < m else values[k]
    return low, high


def _medians(src: FloatArray, kind: int, centre: FloatArray, pooled: bool) -> FloatArray:
    """numpy's median of every group of :func:`_kth_pairs` (NaN where one is NaN)."""
    n, n_cols = src.shape
    rows = n - 1 if kind <= _ABS_DEV else n  # the differences: one fewer
    m = rows * (1 if kind == _NORM else n_cols) if pooled else rows
    k = (m - 1) // 2
    a, b = _kth_pairs(src, kind, centre, k, pooled)
    if m % 2 == 1:
        return a
    out: FloatArray = (a + b) / 2.0
    return out


def diff_median_mad(values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per column: the median of the first differences and the median absolute
    deviation of the differences from that median (not scaled).

    Two passes over the rows (all columns at once), each difference formed on the fly.

    Parameters
    ----------
    values
        Shape (N, C), N ≥ 2, any strides.

    Returns
    -------
    med, mad
        Shape (C,), in the unit of ``values``; NaN for a column holding a NaN (as numpy).
    """
    med = _medians(values, _DIFF, np.zeros(values.shape[1]), False)
    mad = _medians(values, _ABS_DEV, med, False)
    mad[np.isnan(med)] = np.nan
    return med, mad


def abs_median(values: FloatArray) -> float:
    """``np.median(np.abs(values))`` over all elements (the same floating-point value),
    in one selection pass over the rows, without numpy's absolute copy.

    Parameters
    ----------
    values
        Shape (N, C), any strides, N·C ≥ 1.

    Returns
    -------
    float
        The median absolute value, in the unit of ``values``; NaN when one is NaN.
    """
    return float(_medians(values, _ABS, np.zeros(1), True)[0])


def norm_order_pair(values: FloatArray, k: int) -> tuple[float, float]:
    """The k-th and (k+1)-th smallest (0-based) Euclidean row norms of ``values``
    (shape (N, 3), any strides), each norm as ``np.linalg.norm(values, axis=1)`` computes
    it, without forming the N norms (NaN, NaN when a row holds a NaN)."""
    a, b = _kth_pairs(values, _NORM, np.zeros(1), k, True)
    return float(a[0]), float(b[0])


@numba.njit(cache=True, nogil=True)
def running_median(values: FloatArray, size: int) -> FloatArray:
    """Running median of each column over ``size`` (odd) neighbouring rows, the edges
    extended with their nearest row: ``scipy.ndimage.median_filter(values, size=(size,
    1), mode="nearest")`` (the same values: each is an element of the data).

    The window is kept sorted: each step removes the row that leaves it and inserts the
    one that enters (a shift of at most ``size`` values), so the median is its middle.

    Parameters
    ----------
    values
        Shape (W, C), any strides.
    size
        Rows per median, odd, ≥ 1.

    Returns
    -------
    FloatArray
        Shape (W, C); a column holding a NaN or infinity is NaN.
    """
    n, n_cols = values.shape
    half = size // 2
    out = np.empty((n, n_cols))
    window = np.empty(size)
    for c in range(n_cols):
        if n == 0:
            break
        finite = True
        for i in range(n):
            finite &= math.isfinite(values[i, c])
        if not finite:  # no order to keep (scipy's result is unspecified there)
            out[:, c] = np.nan
            continue
        for j in range(size):  # the first window, sorted by insertion
            x = values[min(max(j - half, 0), n - 1), c]
            k = j
            while k > 0 and window[k - 1] > x:
                window[k] = window[k - 1]
                k -= 1
            window[k] = x
        out[0, c] = window[half]
        for i in range(1, n):
            leaving = values[min(max(i - 1 - half, 0), n - 1), c]
            entering = values[min(i + half, n - 1), c]
            # remove one copy of the leaving value, then insert the entering one
            k = 0
            while window[k] != leaving:
                k += 1
            while k + 1 < size and window[k + 1] < entering:
                window[k] = window[k + 1]
                k += 1
            while k > 0 and window[k - 1] > entering:
                window[k] = window[k - 1]
                k -= 1
            window[k] = entering
            out[i, c] = window[half]
    return out


_FLOOR_MARGIN = 4.0
"""Half-width of the brackets of :func:`diff_mad_floor` in binomial standard deviations
of the sample rank (a miss costs a pass, not a wrong result)."""

_FLOOR_MIN_ROWS = 4 * _SAMPLE
"""Fewest first differences for which :func:`diff_mad_floor` tries a bound."""


@numba.njit(cache=True, nogil=True)
def _floor_brackets(
    src: FloatArray, n_sample: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """The brackets of :func:`_diff_mad_floor` per column of ``src`` (N, C), from a
    regular sample of ``n_sample`` first differences: m_lo, m_hi (around the median),
    the outward-widened interval (L, U), the candidate bound t, and whether the column
    is usable (no NaN in the sample, normal finite numbers)."""
    n_cols = src.shape[1]
    rows = src.shape[0] - 1
    m_lo = np.zeros(n_cols)
    m_hi = np.zeros(n_cols)
    low = np.zeros(n_cols)
    high = np.zeros(n_cols)
    floor = np.zeros(n_cols)
    usable = np.zeros(n_cols, dtype=np.bool_)
    step = rows // n_sample
    sample = np.empty(n_sample)
    spread = _FLOOR_MARGIN * math.sqrt(n_sample * 0.25) + 2.0
    lo_i = int(0.5 * n_sample - spread)
    hi_i = int(0.5 * n_sample + spread) + 1
    for c in range(n_cols):
        nan = False
        for s in range(n_sample):
            x = src[s * step + 1, c] - src[s * step, c]
            nan |= x != x
            sample[s] = x
        if nan:
            continue
        _select(sample, lo_i)
        a = sample[lo_i]
        top = sample[lo_i:]
        _select(top, hi_i - lo_i)
        b = top[hi_i - lo_i]
        for s in range(n_sample):  # distance to [a, b]
            x = sample[s]
            sample[s] = a - x if x < a else (x - b if x > b else 0.0)
        _select(sample, lo_i)
        t2 = sample[lo_i]
        if not (t2 > 2.0**-1000 and abs(a) < 1e300 and abs(b) < 1e300 and t2 < 1e300):
            continue
        m_lo[c] = a
        m_hi[c] = b
        low[c] = np.nextafter(a - t2, -np.inf)
        high[c] = np.nextafter(b + t2, np.inf)
        floor[c] = t2 * (1.0 - 2.0**-40)
        usable[c] = True
    return m_lo, m_hi, low, high, floor, usable


@numba.njit(cache=True, nogil=True)
def _diff_mad_floor(src: FloatArray, n_sample: int) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Per column of ``src`` (N, C): a number ``t`` proven not to exceed the MAD of the
    first differences (:func:`diff_median_mad`'s ``mad``), from one counting pass.

    The proof, with d the M = N − 1 differences (``src[i + 1] - src[i]``, as there),
    k = (M − 1) // 2, and the MAD the median of e_i = |d_i − m| (floating point), m the
    median of d:

    1. Fewer than k + 1 differences below ``m_lo`` and at least k + 2 at most ``m_hi``:
       the k-th and (k+1)-th smallest d lie in [m_lo, m_hi], so does m (one of them, or
       the mean of both, which rounding keeps between them).
    2. e_i < t implies |d_i − m| < t (1 + 2^-52) < t2 (rounding is relative; ``t`` is
       ``t2 (1 − 2^-40)`` and normal), so, m being in [m_lo, m_hi], d_i lies in
       (m_lo − t2, m_hi + t2), widened outward by one ulp at each end (L, U).
    3. At most k differences in (L, U): at most k of the e_i are below t, so the k-th
       and (k+1)-th smallest e are at least t, and so is their median.

    ``m_lo``, ``m_hi`` and ``t2`` are order statistics of a regular sample of
    ``n_sample`` differences a few standard deviations of the rank inside the median
    (for the MAD: of the sample's distances to [m_lo, m_hi]); their choice only decides
    how tight ``t`` is and how often a condition fails, never whether ``t`` is a bound.

    Returns
    -------
    floor, proven
        Shape (C,): ``t`` (0 where not proven) and whether 1–3 held (no NaN, normal
        numbers, the counts as stated).
    """
    n_cols = src.shape[1]
    rows = src.shape[0] - 1
    k = (rows - 1) // 2
    m_lo, m_hi, low, high, floor, usable = _floor_brackets(src, n_sample)
    n_below = np.zeros(n_cols, dtype=np.int64)
    n_upto = np.zeros(n_cols, dtype=np.int64)
    n_near = np.zeros(n_cols, dtype=np.int64)
    n_nan = np.zeros(n_cols, dtype=np.int64)
    for start in range(0, rows, _BLOCK):
        stop = min(rows, start + _BLOCK)
        for c in range(n_cols):
            if not usable[c]:
                continue
            a = m_lo[c]
            b = m_hi[c]
            lo = low[c]
            hi = high[c]
            below = 0
            upto = 0
            near = 0
            nan_here = 0
            for i in range(start, stop):  # branch-free counts
                x = src[i + 1, c] - src[i, c]
                nan_here += x != x
                below += x < a
                upto += x <= b
                near += (x > lo) & (x < hi)
            n_below[c] += below
            n_upto[c] += upto
            n_near[c] += near
            n_nan[c] += nan_here
    proven = np.zeros(n_cols, dtype=np.bool_)
    for c in range(n_cols):
        proven[c] = (
            usable[c]
            and n_nan[c] == 0
            and n_below[c] <= k
            and n_upto[c] >= k + 2
            and n_near[c] <= k
        )
        if not proven[c]:
            floor[c] = 0.0
    return floor, proven


def diff_mad_floor(values: FloatArray) -> FloatArray | None:
    """A lower bound of every column's MAD of the first differences (the ``mad`` of
    :func:`diff_median_mad`, never above it), from one counting pass over the rows
    instead of the two selections; ``None`` when it is not proven for some column (a
    NaN, a MAD of zero or near it, data the regular sample does not represent) or the
    log is too short to try (fewer than ``4 * 16384`` differences).

    Parameters
    ----------
    values
        Shape (N, C), any strides.

    Returns
    -------
    FloatArray or None
        Shape (C,), in the unit of ``values``, each > 0.
    """
    rows = values.shape[0] - 1
    if rows < _FLOOR_MIN_ROWS:
        return None
    n_sample = min(4 * _SAMPLE, rows // 4)
    floor, proven = _diff_mad_floor(values, n_sample)
    if not bool(np.all(proven)):
        return None
    out: FloatArray = floor
    return out

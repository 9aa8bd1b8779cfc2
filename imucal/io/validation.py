"""Checks of IMU samples: gaps, sampling rate and jitter, saturation (SPEC §1).

These functions work on arrays and know nothing of files; :func:`imucal.io.readers.read_log`
turns what they find into errors that name the file and line.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Gap:
    """An interval between two consecutive samples that is longer than expected.

    Attributes
    ----------
    index
        The gap lies between sample ``index`` and sample ``index + 1`` (0-based).
    start_ns, end_ns
        ``t_ns[index]`` and ``t_ns[index + 1]``, int64 nanoseconds.
    """

    index: int
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        """Length of the interval, s."""
        return (self.end_ns - self.start_ns) * 1e-9


def _intervals(t_ns: IntArray) -> IntArray:
    t = np.asarray(t_ns)
    if t.ndim != 1:
        raise ValueError("t_ns must be one-dimensional")
    t64: IntArray = t.astype(np.int64, copy=False)
    steps: IntArray = t64[1:] - t64[:-1]
    return steps


def median_interval_ns(t_ns: IntArray) -> float:
    """Median sampling interval of ``t_ns`` (shape (N,), int64 ns), ns; NaN for N < 2."""
    steps = _intervals(t_ns)
    if steps.size == 0:
        return float("nan")
    return float(np.median(steps, overwrite_input=True))


_CHUNK = 1 << 20  # samples per chunk when scanning long logs


def find_gaps(t_ns: IntArray, *, max_interval_factor: float = 1.5) -> list[Gap]:
    """Intervals longer than ``max_interval_factor`` times the median interval.

    Parameters
    ----------
    t_ns
        Sample times, shape (N,), int64 ns, increasing.
    max_interval_factor
        An interval ``t[i+1] - t[i] > max_interval_factor * median`` is a gap; must be > 1.

    Returns
    -------
    list of Gap
        In time order; empty when N < 3 (no meaningful median).
    """
    if not max_interval_factor > 1.0:
        raise ValueError(f"max_interval_factor must be > 1, got {max_interval_factor}")
    t = np.asarray(t_ns, dtype=np.int64)
    if t.ndim != 1:
        raise ValueError("t_ns must be one-dimensional")
    if t.shape[0] < 3:
        return []
    limit = max_interval_factor * median_interval_ns(t)
    gaps: list[Gap] = []
    for start in range(0, t.shape[0] - 1, _CHUNK):  # chunks: no N-long temporaries
        stop = min(start + _CHUNK, t.shape[0] - 1)
        steps = t[start + 1 : stop + 1] - t[start:stop]
        for i in np.flatnonzero(steps > limit) + start:
            gaps.append(Gap(int(i), int(t[i]), int(t[i + 1])))
    return gaps


def split_at_gaps(t_ns: IntArray, gaps: list[Gap]) -> list[slice]:
    """Contiguous segments of ``t_ns`` (shape (N,)) between ``gaps``.

    Returns
    -------
    list of slice
        ``slice(start, stop)`` into the sample arrays, covering all N samples in order;
        one slice when there is no gap, none when N = 0.
    """
    n = int(np.asarray(t_ns).shape[0])
    if n == 0:
        return []
    cuts = sorted({g.index + 1 for g in gaps})
    for c in cuts:
        if not 0 < c < n:
            raise ValueError(f"gap index {c - 1} outside the {n} samples")
    bounds = [0, *cuts, n]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


@dataclass(frozen=True)
class Sampling:
    """Sampling rate and timing jitter of a log.

    Attributes
    ----------
    rate_hz
        1 / median interval, Hz.
    median_interval_s
        Median interval, s.
    min_interval_s, max_interval_s
        Shortest and longest interval, s.
    jitter_rms_s
        Root mean square of (interval - median) over the intervals that are not gaps, s.
    jitter_max_s
        Largest |interval - median| over those intervals, s.
    n_gaps
        Number of gaps (see :func:`find_gaps`).
    """

    rate_hz: float
    median_interval_s: float
    min_interval_s: float
    max_interval_s: float
    jitter_rms_s: float
    jitter_max_s: float
    n_gaps: int


def sampling(t_ns: IntArray, *, max_interval_factor: float = 1.5) -> Sampling:
    """Rate and jitter of ``t_ns`` (shape (N,), int64 ns, N >= 2).

    Raises
    ------
    ValueError
        With fewer than two samples.
    """
    steps = _intervals(np.asarray(t_ns, dtype=np.int64))
    if steps.size == 0:
        raise ValueError("fewer than two samples: no sampling interval")
    median = float(np.median(steps))
    regular = steps[steps <= max_interval_factor * median]
    dev = regular.astype(np.float64) - median
    return Sampling(
        rate_hz=1e9 / median if median > 0 else float("inf"),
        median_interval_s=median * 1e-9,
        min_interval_s=float(steps.min()) * 1e-9,
        max_interval_s=float(steps.max()) * 1e-9,
        jitter_rms_s=float(np.sqrt(np.mean(dev * dev))) * 1e-9 if dev.size else 0.0,
        jitter_max_s=float(np.max(np.abs(dev))) * 1e-9 if dev.size else 0.0,
        n_gaps=int(steps.size - regular.size),
    )


@dataclass(frozen=True)
class Saturation:
    """Where one three-axis sensor sits at its clipping level.

    Attributes
    ----------
    fraction
        Shape (3,), fraction of the samples per axis that are at the clipping level.
    first_index
        Index of the first saturated sample on any axis, or ``None``.
    count
        Shape (3,), number of saturated samples per axis.
    low, high
        Shape (3,), the clipping levels checked per axis (the per-axis minimum and
        maximum, or ``-full_scale`` and ``+full_scale``), in the sensor's units.
    """

    fraction: FloatArray
    first_index: int | None
    count: IntArray
    low: FloatArray
    high: FloatArray

    @property
    def any(self) -> bool:
        """Whether any axis saturates."""
        return bool(np.any(self.count > 0))


def _long_runs(mask: npt.NDArray[np.bool_], min_run: int) -> npt.NDArray[np.bool_]:
    """Samples of ``mask`` that belong to runs of at least ``min_run`` true values."""
    if min_run <= 1 or not mask.any():
        return mask.copy()
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    keep = (stops - starts) >= min_run
    out = np.zeros(mask.shape[0] + 1, dtype=np.int32)
    np.add.at(out, starts[keep], 1)
    np.add.at(out, stops[keep], -1)
    return np.cumsum(out[:-1]) > 0


def _piles_up(
    col: FloatArray, at_level: npt.NDArray[np.bool_], inner: npt.NDArray[np.bool_]
) -> bool:
    """Whether more samples sit at an extreme than at the nearest value inside it.

    Clipping piles samples up at the limit; the tail of an unclipped (even coarsely
    quantised) signal thins out towards its extreme, so its extreme level is rarer than
    the next level in.
    """
    if not inner.any():
        return True
    values = col[inner]
    nearest = values[np.argmin(np.abs(values - col[at_level][0]))]
    return int(at_level.sum()) > int(np.count_nonzero(col == nearest))


def find_saturation(
    values: FloatArray, *, full_scale: float | None = None, min_run: int = 3
) -> Saturation:
    """Samples of a three-axis sensor that sit at its clipping level.

    Without ``full_scale`` a sample is saturated when it equals its axis' minimum or
    maximum, belongs to a flat run of at least ``min_run`` such samples, and more
    samples sit at that extreme than at the nearest value inside it (a clipped signal
    piles up at the limit; an unclipped one, quantised or not, thins out towards its
    extreme). With ``full_scale`` every sample at or beyond ``±full_scale`` counts, runs
    or not.

    Parameters
    ----------
    values
        Shape (N, 3), in the sensor's units (m/s², rad/s or counts).
    full_scale
        The sensor's range in the same units, if known (> 0).
    min_run
        Shortest flat run at the extreme that counts as clipping (>= 1).

    Returns
    -------
    Saturation
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"values must have shape (N, 3), got {v.shape}")
    if min_run < 1:
        raise ValueError("min_run must be >= 1")
    n = v.shape[0]
    if n == 0:
        zeros = np.zeros(3)
        return Saturation(zeros, None, np.zeros(3, dtype=np.int64), zeros.copy(), zeros.copy())
    if full_scale is not None:
        if not full_scale > 0:
            raise ValueError("full_scale must be positive")
        low = np.full(3, -float(full_scale))
        high = np.full(3, float(full_scale))
    else:
        low = np.nanmin(v, axis=0)
        high = np.nanmax(v, axis=0)
    count = np.zeros(3, dtype=np.int64)
    first: int | None = None
    for axis in range(3):
        col = v[:, axis]
        if full_scale is not None:
            flagged = (col <= low[axis]) | (col >= high[axis])
        else:
            flagged = np.zeros(n, dtype=bool)
            if low[axis] != high[axis]:  # a constant axis is not clipped by itself
                for level, inner in ((low[axis], col > low[axis]), (high[axis], col < high[axis])):
                    at_level = col == level
                    if _piles_up(col, at_level, inner):
                        flagged |= _long_runs(at_level, min_run)
        count[axis] = int(flagged.sum())
        if count[axis]:
            idx = int(np.argmax(flagged))
            first = idx if first is None else min(first, idx)
    return Saturation(count / n, first, count, low, high)

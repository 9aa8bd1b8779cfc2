"""Checks of IMU samples: gaps, sampling rate and jitter, saturation, units (SPEC §1).

These functions work on arrays and know nothing of files; :func:`imucal.io.readers.read_log`
turns what they find into errors that name the file and line.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from imucal.errors import LogError

if TYPE_CHECKING:
    from imucal.io.logs import ImuLog

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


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
    """Median sampling interval of ``t_ns`` (shape (N,), int64 ns), ns; NaN for N < 2.

    Long logs (over 65 536 samples) are counted by a compiled loop
    (:func:`imucal.noise.scan_kernel.interval_median`, the same value as numpy's median
    without the N − 1 intervals, 69 MB at 24 h and 100 Hz)."""
    t = np.asarray(t_ns)
    if t.ndim == 1 and t.dtype == np.int64 and t.shape[0] > 65_536:
        from imucal.noise.scan_kernel import interval_median

        median, done = interval_median(t)
        if done:
            return float(median)
    steps = _intervals(t_ns)
    if steps.size == 0:
        return float("nan")
    return float(np.median(steps, overwrite_input=True))


_CHUNK = 1 << 20  # samples per chunk when scanning long logs


def find_gaps(
    t_ns: IntArray, *, max_interval_factor: float = 1.5, median_ns: float | None = None
) -> list[Gap]:
    """Intervals longer than ``max_interval_factor`` times the median interval.

    Parameters
    ----------
    t_ns
        Sample times, shape (N,), int64 ns, increasing.
    max_interval_factor
        An interval ``t[i+1] - t[i] > max_interval_factor * median`` is a gap; must be > 1.
    median_ns
        :func:`median_interval_ns` of ``t_ns`` when the caller has it (e.g.
        ``ImuLog.median_interval_ns``), ns; ``None``: computed here.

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
    limit = max_interval_factor * (median_interval_ns(t) if median_ns is None else median_ns)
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


# ------------------------------------------------------------------ unit plausibility

#: Standard gravity, m/s² (the "g" of the accelerometer unit option).
GRAVITY_M_S2 = 9.80665
#: The specific force at rest may differ from g by this fraction (an uncalibrated MEMS
#: accelerometer's scale error, local gravity) before the unit is doubted.
GRAVITY_TOLERANCE = 0.25
#: The largest rate a MEMS gyroscope measures (4000 °/s full scale), rad/s.
GYRO_LIMIT_RAD_S = math.radians(4000.0)
#: The largest bias a gyroscope shows at rest, rad/s (60 °/s: far beyond any MEMS
#: part's zero-rate offset, which is a few °/s at most).
GYRO_REST_LIMIT_RAD_S = math.radians(60.0)
#: The largest rate a consumer gyroscope measures (2000 °/s full scale), rad/s: the limit a
#: log that never rests is judged by (its quietest window says nothing about the unit).
GYRO_FULL_SCALE_RAD_S = math.radians(2000.0)
#: A quietest window turning faster than this (10 °/s, beyond any MEMS bias) is not at
#: rest: the specific force is then judged over every window, not only the quietest.
GYRO_MOVING_RAD_S = math.radians(10.0)
#: Windows of the rest search: this long, at least ``UNIT_WINDOW_MIN_SAMPLES``; the
#: quietest ``UNIT_QUIET_FRACTION`` of them stand for "at rest".
UNIT_WINDOW_S = 0.5
UNIT_WINDOW_MIN_SAMPLES = 10
UNIT_QUIET_FRACTION = 0.1
#: Logs of at most this many rows are checked with numpy (the same values as the
#: compiled loops, a few ms at this size): a short run then neither loads nor, on a first
#: run, compiles them (about 4 s of CPU).
UNIT_NUMPY_ROWS = 65_536


@dataclass(frozen=True)
class UnitCheck:
    """What a log's values say about their units (:func:`check_units`).

    Attributes
    ----------
    specific_force_at_rest
        Norm of the accelerometer's mean over the quietest windows, the one nearest g,
        in the units the values are held in (m/s² after conversion, or counts); ``nan``
        when the log is empty.
    rate_at_rest
        The lowest norm of the gyroscope's mean rate over those windows (rad/s or
        counts); ``None`` without a gyroscope.
    rate_p999
        99.9th percentile of the gyroscope rate norm over the whole log; ``None``
        without a gyroscope.
    problems
        One sentence per implausible sensor: the value found, the likely unit and the
        option that declares it. Empty when both sensors are plausible.
    never_rests
        Whether even the quietest window turns faster than ``GYRO_REST_LIMIT_RAD_S`` (a
        unit that moves from its first sample): the gyroscope's unit was then judged by
        ``GYRO_FULL_SCALE_RAD_S`` alone.
    """

    specific_force_at_rest: float
    rate_at_rest: float | None
    rate_p999: float | None
    problems: tuple[str, ...]
    never_rests: bool = False

    @property
    def plausible(self) -> bool:
        """Whether no problem was found."""
        return not self.problems


@dataclass(frozen=True)
class AxisRanges:
    """Per axis of one sensor's samples (N, C): the extremes and how often each occurs
    (:func:`imucal.noise.scan_kernel.extremes`, one compiled pass). Computed once per
    sensor and shared by the unit check (:func:`units_plausible_by_range`) and the
    saturation pre-test of ``imucal allan`` (:func:`imucal.noise.analysis.check_log`).

    Attributes
    ----------
    low, high
        Shape (C,): minimum and maximum over the non-NaN samples (+inf and −inf when
        there are none), in the sensor's units.
    n_low, n_high
        Shape (C,): samples equal to ``low`` and to ``high``.
    has_nan
        Shape (C,): whether a NaN occurs.
    """

    low: FloatArray
    high: FloatArray
    n_low: IntArray
    n_high: IntArray
    has_nan: BoolArray

    @classmethod
    def of(cls, values: FloatArray) -> AxisRanges:
        """The ranges of ``values`` (shape (N, C), any strides)."""
        from imucal.noise.scan_kernel import extremes

        return cls(*extremes(values))


#: Relative slack of the bounds of :func:`units_plausible_by_range` for the rounding of
#: a norm and of a percentile's interpolation (a few ulps; this is a million times more).
_RANGE_SLACK = 1e-9


def units_plausible_by_range(
    accel: FloatArray,
    gyro: FloatArray | None,
    *,
    rate_hz: float,
    accel_unit: str = "m/s^2",
    gyro_unit: str | None = "rad/s",
    accel_range: AxisRanges | None = None,
    gyro_range: AxisRanges | None = None,
) -> bool:
    """Whether the ranges of the values alone prove that :func:`check_units` finds no
    problem (``True``); ``False`` says only that they do not (then it must be run).

    The argument, per sensor judged (rad/s and m/s²; counts are not judged):

    - gyroscope: a problem needs the 99.9th percentile of the rate norm above
      ``GYRO_FULL_SCALE_RAD_S`` (below it the log either rests, or never rests within a
      gyroscope's range, and ``GYRO_LIMIT_RAD_S`` is higher still). No row's norm
      exceeds that of the per-axis largest magnitudes, so neither does a percentile;
    - accelerometer: the specific force judged is the norm of some window's mean. Each
      axis of a mean lies within the axis' range, widened by the rounding of a sum of
      ``window`` samples ((window + 2) 2^-52 of the largest magnitude), so its norm lies
      between the nearest and the farthest point of that box from the origin: when both
      are within ``GRAVITY_TOLERANCE`` of g, every window is, whichever is chosen.

    A NaN anywhere gives ``False``.

    Parameters
    ----------
    accel, gyro
        Shapes (N, 3), as for :func:`check_units`.
    rate_hz
        Sampling rate, Hz (the window of the rest search).
    accel_unit, gyro_unit
        Units the values are held in.
    accel_range, gyro_range
        Their :class:`AxisRanges` if already computed (else computed here).
    """
    window = max(UNIT_WINDOW_MIN_SAMPLES, round(UNIT_WINDOW_S * rate_hz))
    if accel.shape[0] < window:
        window = max(1, accel.shape[0])
    if gyro is not None and gyro_unit == "rad/s":
        ranges = gyro_range if gyro_range is not None else AxisRanges.of(gyro)
        if bool(np.any(ranges.has_nan)):
            return False
        top = np.maximum(np.abs(ranges.low), np.abs(ranges.high))
        farthest = math.sqrt(float(np.sum(top * top)))
        if not farthest * (1.0 + _RANGE_SLACK) <= GYRO_FULL_SCALE_RAD_S:
            return False
    if accel_unit == "m/s^2":
        ranges = accel_range if accel_range is not None else AxisRanges.of(accel)
        if bool(np.any(ranges.has_nan)):
            return False
        top = np.maximum(np.abs(ranges.low), np.abs(ranges.high))
        slack = (window + 2) * 2.0**-52 * top
        low, high = ranges.low - slack, ranges.high + slack
        far = np.maximum(np.abs(low), np.abs(high))
        near = np.where(low > 0, low, np.where(high < 0, -high, 0.0))
        farthest = math.sqrt(float(np.sum(far * far)))
        nearest = math.sqrt(float(np.sum(near * near)))
        if not (
            nearest * (1.0 - _RANGE_SLACK) >= GRAVITY_M_S2 * (1.0 - GRAVITY_TOLERANCE)
            and farthest * (1.0 + _RANGE_SLACK) <= GRAVITY_M_S2 * (1.0 + GRAVITY_TOLERANCE)
        ):
            return False
    return True


def _window_stats(values: FloatArray, window: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Per window of ``window`` rows of ``values`` (N, 3): the mean and variance of each
    axis, shapes (W, 3), and whether the window touches an axis' clipping level (its
    minimum or maximum over the windows, where at least three samples sit), shape (W,).

    One compiled pass (:func:`imucal.noise.scan_kernel.window_moments`; numpy's
    reductions for logs of at most ``UNIT_NUMPY_ROWS`` rows), with the same
    values as numpy's ``a.mean(axis=1)``, ``a.var(axis=1)`` and ``np.any(a[:, :, axis] ==
    level, axis=1)`` of the (W, window, 3) reshape ``a``, without its temporaries (about
    2.5 s of CPU and 250 MB less for a 24-h 100 Hz log). An axis holding a NaN has no
    level (numpy's maximum would be NaN, which no sample equals).
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] <= UNIT_NUMPY_ROWS:
        return _window_stats_numpy(values, window)
    from imucal.noise.scan_kernel import window_moments

    return window_moments(values, window)


def _window_stats_numpy(
    values: FloatArray, window: int
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """:func:`_window_stats` with numpy's reductions of the (W, window, C) reshape (the
    reference the compiled scan equals; full-size temporaries, so for short logs)."""
    n = (values.shape[0] // window) * window
    a = values[:n].reshape(-1, window, values.shape[1])
    flat = a.reshape(-1, values.shape[1])
    touches = np.zeros(a.shape[0], dtype=np.bool_)
    for axis in range(values.shape[1]):
        if flat.shape[0] == 0:
            break
        for level in (flat[:, axis].max(), flat[:, axis].min()):
            at = a[:, :, axis] == level
            if int(np.count_nonzero(at)) >= 3:
                touches |= np.any(at, axis=1)
    mean: FloatArray = a.mean(axis=1)
    var: FloatArray = a.var(axis=1)
    return mean, var, touches


def _quiet_means(
    accel: FloatArray, gyro: FloatArray | None, window: int
) -> tuple[FloatArray, FloatArray | None, FloatArray]:
    """Window means of the quietest windows (lowest accelerometer + gyro variance), shapes
    (Q, 3); windows held flat at an axis' extreme (clipping) are not taken for rest. Also
    the accelerometer's means over every window, shape (W, 3)."""
    from imucal.threads import concurrently

    n = (accel.shape[0] // window) * window
    if accel.shape[0] <= UNIT_NUMPY_ROWS:

        def abs_median(values: FloatArray) -> float:
            return float(np.median(np.abs(values)))

    else:
        # numpy's np.median(np.abs(a)) of the windowed rows, from a compiled selection
        from imucal.noise.robust_kernel import abs_median
    g_stats, a_stats, typical = concurrently(
        lambda: None if gyro is None else _window_stats(gyro, window),
        lambda: _window_stats(accel, window),
        lambda: abs_median(np.asarray(accel[:n], dtype=np.float64)),
    )
    a_mean, a_var, a_touch = a_stats
    score = np.linalg.norm(a_var, axis=1) / max(typical, 1e-300)
    g_mean = None
    touched = [a_touch]
    if g_stats is not None:
        g_mean, g_var, g_touch = g_stats
        g_score = np.linalg.norm(g_var, axis=1)
        score = score + g_score / max(float(np.median(g_score)), 1e-300) * float(np.median(score))
        touched.append(g_touch)
    # a window touching an axis' clipping level (an extreme value that repeats) is not
    # at rest, however flat it is (unless every window does)
    for touches in touched:
        if not np.all(touches):
            score = np.where(touches, np.inf, score)
    count = max(1, round(UNIT_QUIET_FRACTION * int(np.count_nonzero(np.isfinite(score)))))
    quiet = np.argsort(score, kind="stable")[:count]
    return a_mean[quiet], None if g_mean is None else g_mean[quiet], a_mean


def _norm_percentile(values: FloatArray, percent: float) -> float:
    """``np.percentile(np.linalg.norm(values, axis=1), percent)`` (numpy's default linear
    method, the same floating-point value) from two compiled order statistics of the
    row norms, without the N norms or numpy's partition of them (numpy itself for at
    most ``UNIT_NUMPY_ROWS`` rows).

    Parameters
    ----------
    values
        Shape (N, 3), N ≥ 1, any strides.
    percent
        0 to 100.
    """
    n = values.shape[0]
    if n <= UNIT_NUMPY_ROWS:
        norms = np.linalg.norm(np.asarray(values, dtype=np.float64), axis=1)
        return float(np.percentile(norms, percent))
    from imucal.noise.robust_kernel import norm_order_pair

    virtual = (n - 1) * (percent / 100.0)
    below = math.floor(virtual)
    a, b = norm_order_pair(np.asarray(values, dtype=np.float64), min(max(below, 0), n - 1))
    if below >= n - 1:
        b = a
    gamma = virtual - below
    # numpy's _lerp: a + (b - a) t, from the upper end when t >= 0.5
    diff = b - a
    return float(b - diff * (1 - gamma)) if gamma >= 0.5 else float(a + diff * gamma)


def check_units(
    accel: FloatArray,
    gyro: FloatArray | None,
    *,
    rate_hz: float,
    accel_unit: str = "m/s^2",
    gyro_unit: str | None = "rad/s",
    declared_accel_unit: str | None = None,
    declared_gyro_unit: str | None = None,
) -> UnitCheck:
    """Compare a log's specific force at rest with gravity and its rates with physical limits.

    Units are judged from the values as held (after the reader's conversions):

    - accelerometer in m/s²: the norm of the mean specific force over the quietest
      tenth of half-second windows (at least ``UNIT_WINDOW_MIN_SAMPLES`` samples; the
      window nearest g) must lie within ``GRAVITY_TOLERANCE`` of g. This holds at rest and, for
      a unit on a moving mechanism, in its quietest moments too (the accelerations of a
      linkage are well below g most of the time). About 1 means g given as m/s²; tens
      to thousands means raw counts (or mg);
    - gyroscope in rad/s: the rate at rest (the same quiet windows) must stay below
      ``GYRO_REST_LIMIT_RAD_S`` and the 99.9th percentile of the rate below
      ``GYRO_LIMIT_RAD_S`` (4000 °/s); beyond them the values are counts or deg/s.
      A log whose quietest window turns faster than ``GYRO_REST_LIMIT_RAD_S`` may be a
      unit that never rests (a pendulum cut mid-swing): it is refused only when its
      rate also exceeds what a consumer gyroscope measures, ``GYRO_FULL_SCALE_RAD_S``
      (2000 °/s) at the 99.9th percentile (a deg/s log of a moving unit reads tens to
      thousands of "rad/s"; counts with an offset read thousands). A slowly moving deg/s
      log that never rests looks like a plausible rad/s one and is not caught. When the
      quietest windows turn faster than ``GYRO_MOVING_RAD_S`` the specific force is
      taken from the window nearest g of all windows (a unit mistake is wrong in every
      window; a swing is near g only now and then).

    Logs declared in counts are not judged (the scale is unknown until calibrated).

    Parameters
    ----------
    accel
        Shape (N, 3), the accelerometer as held (m/s² or counts).
    gyro
        Shape (N, 3), the gyroscope as held (rad/s or counts), or ``None``.
    rate_hz
        Sampling rate, Hz.
    accel_unit, gyro_unit
        Units the values are held in (``ImuLog.accel_unit``/``gyro_unit``).
    declared_accel_unit, declared_gyro_unit
        The unit the user declared for the columns (``m/s^2``/``g``/``counts``,
        ``rad/s``/``deg/s``/``counts``); default: the held unit.

    Returns
    -------
    UnitCheck
    """
    declared_accel = declared_accel_unit or accel_unit
    declared_gyro = declared_gyro_unit or gyro_unit
    window = max(UNIT_WINDOW_MIN_SAMPLES, round(UNIT_WINDOW_S * rate_hz))
    if accel.shape[0] < window:
        window = max(1, accel.shape[0])
    if accel.shape[0] == 0:
        return UnitCheck(float("nan"), None, None, ())
    from imucal.threads import concurrently

    percentile, (a_means, g_means, a_all) = concurrently(
        lambda: None if gyro is None else _norm_percentile(gyro, 99.9),
        lambda: _quiet_means(accel, gyro, window),
    )
    # of the quiet windows, the one whose specific force is nearest g (and the lowest
    # rate): a unit that moves all the time still passes near rest now and then, while
    # a wrong unit is wrong in every window
    problems: list[str] = []
    gyro_counts_too = False
    rate_rest: float | None = None
    p999: float | None = None
    if gyro is not None and g_means is not None:
        rate_rest = float(np.min(np.linalg.norm(g_means, axis=1)))
        p999 = percentile
    if gyro_unit == "rad/s" and rate_rest is not None and rate_rest > GYRO_MOVING_RAD_S:
        # even the quietest windows turn (a log cut mid-swing): the moment nearest rest
        # may be any window, so the one nearest g of them all stands for it
        a_means = a_all
    norms = np.linalg.norm(a_means, axis=1)
    f_rest = float(norms[np.argmin(np.abs(norms - GRAVITY_M_S2))])
    never_rests = False
    if gyro is not None and gyro_unit == "rad/s" and rate_rest is not None and p999 is not None:
        as_declared = "rad/s" if declared_gyro != "deg/s" else "rad/s (converted from deg/s)"
        never_rests = rate_rest > GYRO_REST_LIMIT_RAD_S and p999 <= GYRO_FULL_SCALE_RAD_S
        # a unit moving from its first sample to its last, within a gyroscope's range,
        # is not refused for its quietest window
        if rate_rest > GYRO_REST_LIMIT_RAD_S and not never_rests:
            gyro_counts_too = True
            # as deg/s the values would be 180/pi times smaller: plausible at rest below
            # 60 deg/s, or (a unit that never rests) within a gyroscope's full scale
            as_deg = math.pi / 180.0
            deg_plausible = (
                rate_rest * as_deg <= GYRO_REST_LIMIT_RAD_S
                or p999 * as_deg <= GYRO_FULL_SCALE_RAD_S
            )
            if declared_gyro == "deg/s" or not deg_plausible:
                hint = "raw counts: give --gyro-unit counts"
            else:
                hint = "deg/s or raw counts: give --gyro-unit deg/s (or --gyro-unit counts)"
            problems.append(
                f"the gyroscope reads {rate_rest:.4g} {as_declared} at rest (no gyroscope's "
                f"bias exceeds {GYRO_REST_LIMIT_RAD_S:.3g} rad/s = 60 deg/s) and "
                f"{p999:.4g} {as_declared} at its 99.9th percentile (no consumer gyroscope "
                f"measures beyond {GYRO_FULL_SCALE_RAD_S:.3g} rad/s = 2000 deg/s): the values "
                f"are likely {hint}"
            )
        elif p999 > GYRO_LIMIT_RAD_S:
            hint = (
                "raw counts: give --gyro-unit counts"
                if declared_gyro == "deg/s"
                else "deg/s or raw counts: give --gyro-unit deg/s (or --gyro-unit counts)"
            )
            problems.append(
                f"the gyroscope's rate reaches {p999:.4g} {as_declared} (99.9th percentile; "
                f"no MEMS gyroscope measures beyond {GYRO_LIMIT_RAD_S:.3g} rad/s = 4000 "
                f"deg/s): the values are likely {hint}"
            )
    if accel_unit == "m/s^2" and math.isfinite(f_rest):
        ratio = f_rest / GRAVITY_M_S2
        if abs(ratio - 1.0) > GRAVITY_TOLERANCE:
            raw = f_rest / GRAVITY_M_S2 if declared_accel == "g" else f_rest
            shown = (
                f"{raw:.4g} g (= {f_rest:.4g} m/s^2)"
                if declared_accel == "g"
                else f"{f_rest:.4g} m/s^2"
            )
            if declared_accel == "g" and abs(raw / GRAVITY_M_S2 - 1.0) <= GRAVITY_TOLERANCE:
                hint = "already in m/s^2: give --accel-unit m/s^2 (not g)"
            elif declared_accel != "g" and abs(raw - 1.0) <= GRAVITY_TOLERANCE:
                hint = "in g: give --accel-unit g"
            elif ratio > 1.0 + GRAVITY_TOLERANCE:
                hint = "raw counts (or mg): give --accel-unit counts"
                if gyro_counts_too:
                    hint = "raw counts: give --accel-unit counts --gyro-unit counts"
            else:
                hint = (
                    "in an unknown scaled unit (or not a specific force): convert the "
                    "column to m/s^2, or give --accel-unit counts"
                )
            problems.append(
                f"the specific force at rest is {shown}, not gravity ({GRAVITY_M_S2} m/s^2 "
                f"within {100 * GRAVITY_TOLERANCE:.0f} %): the values are likely {hint}"
            )
    return UnitCheck(f_rest, rate_rest, p999, tuple(problems), never_rests)


def require_plausible_units(
    log: ImuLog,
    *,
    declared_accel_unit: str | None = None,
    declared_gyro_unit: str | None = None,
    assume_units: bool = False,
    ranges: dict[str, AxisRanges] | None = None,
) -> list[str]:
    """Refuse a log whose values contradict their units (:func:`check_units`).

    Every command that reads logs calls this before using them. A log of more than
    ``UNIT_NUMPY_ROWS`` rows whose ranges prove it plausible
    (:func:`units_plausible_by_range`: one compiled pass per sensor, shared with the
    saturation check through ``ranges``) is passed without the rest search, the same
    decision (``tests/test_unit_check_kernel.py``).

    Parameters
    ----------
    log
        The log as read.
    declared_accel_unit, declared_gyro_unit
        The units given by the user's options (``None``: the defaults).
    assume_units
        Do not refuse (``--assume-units``): the problems come back as warnings.
    ranges
        ``"gyroscope"`` and/or ``"accelerometer"`` -> their :class:`AxisRanges`, if
        already computed.

    Returns
    -------
    list of str
        Warnings (the problems found, when ``assume_units``), else empty.

    Raises
    ------
    LogError
        The values are implausible for their units; the message names the log, the
        value found, the likely unit and the option to give.
    """
    rate_hz = log.rate_hz if log.n_samples > 1 else 1.0
    gyro_unit = log.gyro_unit if log.gyro is not None else None
    if log.n_samples > UNIT_NUMPY_ROWS and units_plausible_by_range(
        log.accel,
        log.gyro,
        rate_hz=rate_hz,
        accel_unit=log.accel_unit,
        gyro_unit=gyro_unit,
        accel_range=None if ranges is None else ranges.get("accelerometer"),
        gyro_range=None if ranges is None else ranges.get("gyroscope"),
    ):
        return []
    check = check_units(
        log.accel,
        log.gyro,
        rate_hz=rate_hz,
        accel_unit=log.accel_unit,
        gyro_unit=gyro_unit,
        declared_accel_unit=declared_accel_unit,
        declared_gyro_unit=declared_gyro_unit,
    )
    if check.plausible:
        return []
    if assume_units:
        where = f"{log.source}: " if log.source is not None else f"{log.unit}: "
        return [f"{where}units not checked (--assume-units), although {p}" for p in check.problems]
    raise LogError(
        f"{'; '.join(check.problems)} (--assume-units skips this check, e.g. for a series "
        f"that is not an IMU channel)",
        path=log.source,
    )

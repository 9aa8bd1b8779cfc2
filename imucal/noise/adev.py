"""Overlapping Allan deviation of rate-type IMU data, with EDF confidence intervals.

The IMU's output (angular rate or specific force) is treated as "frequency" data y
sampled at ``rate_hz``; its running sum S (the "phase", in unit·samples) gives the
overlapping Allan variance at τ = m·τ0 (NIST SP 1065, eq. 11, written with S)::

    AVAR(τ) = Σ_{i=0}^{n-1} (S[i+2m] − 2 S[i+m] + S[i])² / (2 n m²),   n = N + 1 − 2m

with S[0] = 0 and S[k] = Σ_{j<k} (y[j] − ȳ) (mean removed for precision only: the
second difference cancels a constant). This is the estimator of ``allantools.oadev``
with ``data_type="freq"``.

Speed: the running sum and the sums of squares are compiled loops
(:mod:`imucal.noise.adev_kernel`, numba, imported on first use). The sums of squares of
all taus are formed in one pass over cache-sized blocks of S, each second difference
computed and squared in registers (SIMD) without temporaries; one reused S buffer per
thread, channels spread over threads (the loops release the GIL). allantools allocates
four full-length temporaries per tau instead.

Confidence intervals use Greenhall's equivalent degrees of freedom (Greenhall & Riley
2004; :func:`greenhall_edf`, as ``allantools.edf_greenhall``) for the power-law noise type
identified from the local slope of the curve, and the χ² interval of NIST SP 1065
eq. 45 (as ``allantools.confidence_interval``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.special import gammaincinv

from imucal.errors import NoiseError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TauSpec = Literal["octave", "decade", "dense"] | Sequence[float]

#: Confidence level of a 1-σ interval, erf(1/√2) ≈ 0.6827.
ONE_SIGMA_CI = math.erf(1.0 / math.sqrt(2.0))
#: Default number of averaging windows the longest tau must fit in the record
#: (τ_max ≤ T/4, the Stable32 stop ratio of the overlapping ADEV).
MIN_AVERAGES = 4
#: Points per decade of ``taus="dense"``.
DENSE_PER_DECADE = 50
#: Terms per block of the sums of squares: the three slices of a short tau (3 x 320 kB)
#: stay in a core's L2 cache. Not a power of two, which avoids cache-set aliasing of
#: the power-of-two offsets of octave taus.
BLOCK_ROWS = 40_000


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation of C channels at T averaging times.

    Attributes
    ----------
    tau_s
        Averaging times τ = m/rate, shape (T,), s.
    m
        Averaging factors, shape (T,), samples.
    avar
        Allan variance, shape (T, C), unit².
    adev
        Allan deviation √avar, shape (T, C), unit.
    n_terms
        Number of overlapping second differences in each sum, shape (T,).
    alpha
        Power-law noise exponent used for the EDF (S_y ∝ f^alpha: 2 white phase /
        quantization, 0 white rate noise, −1 flicker, −2 random walk), shape (T, C).
    edf
        Equivalent degrees of freedom, shape (T, C).
    ci_low, ci_high
        Bounds of the ``ci`` confidence interval of the deviation, shape (T, C), unit.
    ci
        Confidence level of the interval (default one sigma, 0.683).
    rate_hz
        Sampling rate, Hz.
    n_samples
        Samples used (sum over segments), N.
    n_segments
        Number of contiguous segments pooled (1 without gaps).
    """

    tau_s: FloatArray
    m: IntArray
    avar: FloatArray
    adev: FloatArray
    n_terms: IntArray
    alpha: IntArray
    edf: FloatArray
    ci_low: FloatArray
    ci_high: FloatArray
    ci: float
    rate_hz: float
    n_samples: int
    n_segments: int = 1


@dataclass(frozen=True)
class KnownSums:
    """Sums of squares of some channels of a record computed ahead of
    :func:`allan_deviation` (e.g. by :mod:`imucal.noise.stream` while the log is read),
    each by :func:`channel_sums` on the same column it will be given, so that the curve
    is the one computed in one go, bit for bit.

    Attributes
    ----------
    ms
        The averaging factors they were summed for, shape (T,), samples.
    n_rows
        Samples of the record (one piece, no gaps), N.
    sums
        Channel index -> Σ_i (S[i+2m] − 2S[i+m] + S[i])² per m, shape (T,), unit²·samples².
    """

    ms: IntArray
    n_rows: int
    sums: dict[int, FloatArray]

    def matches(self, ms: IntArray, pieces: Sequence[slice], n_rows: int) -> bool:
        """Whether these sums are those of the factors ``ms`` on the one piece of
        ``n_rows`` samples (otherwise :func:`allan_deviation` computes them itself)."""
        whole = len(pieces) == 1 and pieces[0].indices(n_rows) == (0, n_rows, 1)
        return (
            whole
            and n_rows == self.n_rows
            and ms.shape == self.ms.shape
            and bool(np.array_equal(ms, self.ms))
        )


# ------------------------------------------------------------------------------- taus


def max_factor(n_samples: int, *, min_averages: int = MIN_AVERAGES) -> int:
    """Largest averaging factor m allowed for a record of ``n_samples`` samples."""
    return max(0, n_samples // min_averages)


def averaging_factors(
    n_samples: int,
    rate_hz: float,
    taus: TauSpec = "octave",
    *,
    min_averages: int = MIN_AVERAGES,
    per_decade: int = DENSE_PER_DECADE,
) -> IntArray:
    """The averaging factors m (ascending, unique) for a tau specification.

    Parameters
    ----------
    n_samples
        Record length N (of the longest contiguous segment), samples.
    rate_hz
        Sampling rate, Hz.
    taus
        ``"octave"`` (m = 1, 2, 4, ...), ``"decade"`` (1, 2, 4, 10, 20, 40, ...),
        ``"dense"`` (``per_decade`` log-spaced points per decade, rounded to integers) or
        a list of taus in seconds.
    min_averages
        The largest m satisfies m·min_averages ≤ N.
    per_decade
        Points per decade for ``"dense"``.

    Raises
    ------
    NoiseError
        The record is too short for the taus asked (the message says how long is needed).
    """
    m_max = max_factor(n_samples, min_averages=min_averages)
    duration_s = n_samples / rate_hz
    if isinstance(taus, str):
        if m_max < 2:
            need = 2 * min_averages / rate_hz
            raise NoiseError(
                f"record of {n_samples} samples ({duration_s:.3g} s) is too short for an "
                f"Allan curve: need at least {2 * min_averages} samples ({need:.3g} s)"
            )
        top = math.log10(m_max)
        if taus == "octave":
            ms = 2 ** np.arange(0, m_max.bit_length())
        elif taus == "decade":
            decades = 10.0 ** np.arange(0, math.floor(top) + 1)
            ms = np.concatenate([decades, 2 * decades, 4 * decades])
        elif taus == "dense":
            ms = np.round(10.0 ** np.linspace(0.0, top, max(2, int(per_decade * top) + 1)))
        else:
            raise NoiseError(f"unknown tau spacing {taus!r}: expected octave, decade, dense")
        out = np.unique(ms.astype(np.int64))
        return out[(out >= 1) & (out <= m_max)]
    values = np.asarray(list(taus), dtype=np.float64)
    if values.size == 0 or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise NoiseError(f"taus must be positive numbers of seconds, got {list(taus)!r}")
    ms = np.round(values * rate_hz).astype(np.int64)
    short = values[ms < 1]
    if short.size:
        raise NoiseError(
            f"tau {short[0]:g} s is shorter than one sample interval ({1 / rate_hz:g} s)"
        )
    long = values[ms > m_max]
    if long.size:
        tau = float(long.max())
        need_s = tau * min_averages
        raise NoiseError(
            f"tau {tau:g} s needs a record of at least {need_s:g} s ({min_averages} "
            f"averaging windows); this one lasts {duration_s:g} s"
        )
    return np.unique(ms)


# ------------------------------------------------------------------------ the estimator


def _channel_means(data: FloatArray, pieces: Sequence[slice]) -> FloatArray:
    """Mean of every column of ``data`` (N, C) over each piece, shape (P, C).

    The means only serve precision (any constant gives the same second differences);
    one pass over the rows of each piece.

    Raises
    ------
    NoiseError
        A NaN or infinite sample (the first of the first channel that has one, by row
        and channel).
    """
    from imucal.noise import adev_kernel

    n_rows, n_channels = data.shape
    means = np.zeros((len(pieces), n_channels))
    for p, piece in enumerate(pieces):
        values = data[piece]
        if values.shape[0]:
            means[p] = adev_kernel.column_sums(values) / values.shape[0]
    bad = ~np.isfinite(means)
    if bad.any():
        c = int(np.flatnonzero(bad.any(axis=0))[0])
        p = int(np.flatnonzero(bad[:, c])[0])
        rows = np.flatnonzero(~np.isfinite(data[pieces[p], c]))
        if rows.size == 0:
            raise NoiseError(f"the samples of channel {c} are too large to sum")
        row = pieces[p].indices(n_rows)[0] + int(rows[0])
        raise NoiseError(f"sample {row} of channel {c} is not a finite number")
    return means


def _running_sum(values: FloatArray, mean: float, out: FloatArray) -> FloatArray:
    """S[0] = 0, S[k] = Σ_{j<k}(y[j] − mean) into ``out`` (length ≥ N+1, reused buffer).

    ``values`` has shape (N,) and may be a strided column; returns the view ``out[:N+1]``.
    """
    from imucal.noise import adev_kernel

    s = out[: values.shape[0] + 1]
    adev_kernel.running_sum_into(values, mean, s)
    return s


def load_kernels() -> None:
    """Import numba and load the compiled loops (from the disk cache, or compile them).

    Their first call in a process costs about a second (numba's import and LLVM
    start-up); a caller may pay it early, e.g. on a second thread while a log is read.
    Called on (3 x 4)-sample arrays of the layouts :func:`allan_deviation` and
    :func:`channel_sums` pass (strided float64 columns, contiguous running sums), so no
    later call compiles.
    """
    from imucal.noise import adev_kernel

    data = np.zeros((4, 3))
    adev_kernel.column_sums(data)
    adev_kernel.column_sums(data[:, :1])  # one channel's column (channel_sums)
    phase = np.empty(5)
    adev_kernel.running_sum_into(data[:, 0], 0.0, phase)
    adev_kernel.sum_squares_into(phase, np.ones(1, dtype=np.int64), BLOCK_ROWS, np.zeros(1))


def _sum_squares(phase: FloatArray, ms: IntArray, block: int) -> FloatArray:
    """Σ_i (S[i+2m] − 2S[i+m] + S[i])² for every m (shape (T,)); one blocked pass.

    ``phase`` is S, shape (N + 1,), contiguous; ``ms`` ascending with 2m < N + 1.
    """
    from imucal.noise import adev_kernel

    totals = np.zeros(ms.shape[0])
    if ms.size:
        adev_kernel.sum_squares_into(phase, np.ascontiguousarray(ms, dtype=np.int64), block, totals)
    return totals


def identify_alpha(tau_s: FloatArray, avar: FloatArray, *, half_window: int = 2) -> IntArray:
    """Power-law noise exponent alpha from the local log-log slope μ of AVAR ∝ τ^μ.

    μ ≈ −2 → alpha 2 (white phase, e.g. quantization), −1 → 0 (white rate noise),
    0 → −1 (flicker, bias instability), +1 → −2 (random walk). The slope is a
    least-squares fit over ``half_window`` points either side (the curve is noisy at
    long taus). White phase noise is only accepted in the short-tau half of the curve:
    at long taus a steep drop is estimation noise, and taking it for white phase noise
    would give a point an enormous EDF. Shapes: (T,), (T, C) -> (T, C).
    """
    n_tau = tau_s.shape[0]
    if n_tau < 2:
        return np.zeros(avar.shape, dtype=np.int64)
    log_tau = np.log(tau_s)
    log_var = np.log(np.maximum(avar, np.finfo(float).tiny))
    slope = np.empty(avar.shape)
    for j in range(n_tau):
        lo, hi = max(0, j - half_window), min(n_tau, j + half_window + 1)
        x = log_tau[lo:hi] - log_tau[lo:hi].mean()
        y = log_var[lo:hi] - log_var[lo:hi].mean(axis=0)
        slope[j] = (x @ y) / (x @ x)
    alpha = np.select([slope <= -1.5, slope <= -0.5, slope <= 0.5], [2, 0, -1], default=-2)
    late = (np.arange(n_tau) >= n_tau // 2)[:, None]
    alpha[late & (alpha == 2)] = 0
    return alpha.astype(np.int64)


# Greenhall & Riley (2004) for the overlapping Allan variance (d = 2, unmodified F = m,
# stride S = m), as ``allantools.edf_greenhall(alpha, 2, m, N, overlapping=True)``, in
# the same order of operations; written out here because importing allantools (and the
# scipy.stats it loads) would cost ``imucal allan`` about two seconds.

#: Largest sum of eq. (10) evaluated directly (the paper's J_max).
_J_MAX = 100
#: Table 2, d = 2 column: (a0, a1) of 1/EDF ≈ (a0 − a1/r)/r, by alpha.
_TABLE2 = {2: (35.0 / 18.0, 1.0), 1: (790.0, 410.0), 0: (2.0 / 3.0, 1.0 / 3.0),
           -1: (0.852, 0.375), -2: (1.079, 0.368)}  # fmt: skip
#: Table 3, d = 2: (b0, b1) of the alpha = 1 correction (b0 + b1 ln m).
_TABLE3 = (15.23, 12.0)


def _gh_sw(t: float, alpha: int) -> float:
    """Eq. (7), alpha −2 to 2."""
    if alpha == 2:
        return -abs(t)
    if alpha == 1:
        return 0.0 if t == 0 else pow(t, 2) * math.log(abs(t))
    if alpha == 0:
        return abs(pow(t, 3))
    if alpha == -1:
        return 0.0 if t == 0 else pow(t, 4) * math.log(abs(t))
    return abs(pow(t, 5))  # alpha = -2 (greenhall_edf admits −2 to 2)


def _gh_sx(t: float, f: float, alpha: int) -> float:
    """Eq. (8)."""
    if f == math.inf:
        return _gh_sw(t, alpha + 2)
    a = 2 * _gh_sw(t, alpha)
    b = _gh_sw(t - 1.0 / f, alpha)
    c = _gh_sw(t + 1.0 / f, alpha)
    return pow(f, 2) * (a - b - c)


def _gh_sz(t: float, f: float, alpha: int) -> float:
    """Eq. (9), d = 2."""
    a = 6 * _gh_sx(t, f, alpha)
    b = 4 * _gh_sx(t - 1.0, f, alpha)
    c = 4 * _gh_sx(t + 1.0, f, alpha)
    dd = _gh_sx(t - 2.0, f, alpha)
    e = _gh_sx(t + 2.0, f, alpha)
    return a - b - c + dd + e


def _gh_basic_sum(j_top: float, big_m: float, stride: float, f: float, alpha: int) -> float:
    """Eq. (10)."""
    first = pow(_gh_sz(0, f, alpha), 2)
    second = (1 - j_top / big_m) * pow(_gh_sz(j_top / stride, f, alpha), 2)
    third = 0.0
    for j in range(1, int(j_top)):
        third += 2 * (1.0 - j / big_m) * pow(_gh_sz(j / stride, f, alpha), 2)
    return first + second + third


def greenhall_edf(alpha: int, m: int, n_phase: int) -> float:
    """Greenhall's equivalent degrees of freedom of the overlapping Allan variance.

    Parameters
    ----------
    alpha
        Power-law noise exponent, −2 to 2.
    m
        Averaging factor, samples.
    n_phase
        Phase points of the record (samples + 1), with n_phase − 2m ≥ 1.

    Returns
    -------
    float
        The EDF. For alpha = 2 with fewer than three averages (no formula in the paper)
        that of alpha = 0, white rate noise.

    Raises
    ------
    NoiseError
        alpha outside −2..2.
    """
    if alpha not in _TABLE2:
        raise NoiseError(f"no Greenhall EDF for noise exponent alpha = {alpha}")
    d = 2
    big_m = float(n_phase - 2 * m)  # M = 1 + floor(S (N − L)/m), L = 1 + 2m
    j_top = min(big_m, float((d + 1) * m))
    r = big_m / m
    if alpha <= 0:
        if j_top <= _J_MAX:
            f = float(m) if m * (d + 1) <= _J_MAX else math.inf
            inv = (1.0 / (pow(_gh_sz(0, f, alpha), 2) * big_m)) * _gh_basic_sum(
                j_top, big_m, m, f, alpha
            )
        elif r > d + 1:
            a0, a1 = _TABLE2[alpha]
            inv = (1.0 / r) * (a0 - a1 / r)
        else:
            m_prime = _J_MAX / r
            inv = (1.0 / (pow(_gh_sz(0, math.inf, alpha), 2) * _J_MAX)) * _gh_basic_sum(
                _J_MAX, _J_MAX, m_prime, math.inf, alpha
            )
        return 1.0 / inv
    if alpha == 1:
        b0, b1 = _TABLE3
        if j_top <= _J_MAX:
            inv = (1.0 / (pow(_gh_sz(0, m, 1), 2) * big_m)) * _gh_basic_sum(j_top, big_m, m, m, 1)
        elif r > d + 1:
            a0, a1 = _TABLE2[1]
            inv = (1.0 / (pow(b0 + b1 * math.log(m), 2) * r)) * (a0 - a1 / r)
        else:
            m_prime = _J_MAX / r
            inv = (1.0 / (pow(b0 + b1 * math.log(m), 2) * _J_MAX)) * _gh_basic_sum(
                _J_MAX, _J_MAX, m_prime, m_prime, 1
            )
        return 1.0 / inv
    if math.ceil(r) <= d:
        return greenhall_edf(0, m, n_phase)
    a0 = 70.0 / 36.0  # binom(4d, 2d) / binom(2d, d)²
    a1 = d / 2.0
    return 1.0 / ((1.0 / big_m) * (a0 - a1 / r))


def equivalent_dof(m: IntArray, alpha: IntArray, segment_lengths: Sequence[int]) -> FloatArray:
    """Greenhall EDF of the overlapping ADEV, summed over the segments that hold each m.

    Parameters
    ----------
    m
        Averaging factors, shape (T,).
    alpha
        Noise exponents, shape (T, C).
    segment_lengths
        Samples of each contiguous segment.

    Returns
    -------
    FloatArray
        Shape (T, C).
    """
    cache: dict[tuple[int, int, int], float] = {}
    edf = np.zeros(alpha.shape)
    for j, mj in enumerate(m.tolist()):
        for c in range(alpha.shape[1]):
            a = int(alpha[j, c])
            total = 0.0
            for length in segment_lengths:
                if length + 1 - 2 * mj < 1:
                    continue
                key = (a, mj, length)
                if key not in cache:
                    cache[key] = greenhall_edf(a, mj, length + 1)
                total += cache[key]
            edf[j, c] = total
    return edf


def confidence_interval(
    adev: FloatArray, edf: FloatArray, ci: float = ONE_SIGMA_CI
) -> tuple[FloatArray, FloatArray]:
    """χ² confidence interval of a deviation (NIST SP 1065 eq. 45), elementwise.

    Returns
    -------
    low, high
        Same shape as ``adev``.
    """
    tail = min(abs(ci), abs(ci - 1.0)) / 2.0
    # the χ² quantiles as scipy.stats.chi2.ppf computes them (without importing
    # scipy.stats); non-positive EDF gives NaN as there
    dof = np.where(edf > 0, edf, np.nan)
    chi_low = 2.0 * gammaincinv(dof / 2.0, tail)
    chi_high = 2.0 * gammaincinv(dof / 2.0, 1.0 - tail)
    variance = adev * adev
    return np.sqrt(edf * variance / chi_high), np.sqrt(edf * variance / chi_low)


def _checked_samples(samples: FloatArray, rate_hz: float) -> FloatArray:
    """``samples`` as float64 of shape (N, C) (a 1-D series as one column), or
    :class:`NoiseError` for another shape or a rate that is not a positive number."""
    data = np.asarray(samples, dtype=np.float64)
    if data.ndim == 1:
        data = data[:, None]
    if data.ndim != 2:
        raise NoiseError(f"samples must have shape (N,) or (N, C), got {data.shape}")
    if not math.isfinite(rate_hz) or rate_hz <= 0:
        raise NoiseError(f"rate must be a positive number of Hz, got {rate_hz!r}")
    return data


def _pieces(n_rows: int, segments: Sequence[slice] | None) -> tuple[list[slice], list[int]]:
    """The record's contiguous pieces (default: all N rows) and their lengths, samples;
    :class:`NoiseError` when no piece holds a sample."""
    pieces = [slice(0, n_rows)] if segments is None else list(segments)
    lengths = [len(range(*p.indices(n_rows))) for p in pieces]
    if not pieces or max(lengths) < 1:
        raise NoiseError("no samples to analyse")
    return pieces, lengths


def _channel_sum(
    column: FloatArray,
    pieces: Sequence[slice],
    lengths: Sequence[int],
    means: FloatArray,
    ms: IntArray,
    phase_buf: FloatArray,
) -> FloatArray:
    """Σ of squared second differences of one channel's running sum, per averaging
    factor (shape (T,)), pooled over the pieces long enough for it. ``column`` is the
    channel (shape (N,)), ``means`` its mean per piece (shape (P,)), ``phase_buf`` a
    running-sum buffer of at least N + 1."""
    totals = np.zeros(ms.shape[0])
    for p, (piece, length) in enumerate(zip(pieces, lengths, strict=True)):
        usable = ms[length + 1 - 2 * ms >= 1]
        if usable.size == 0:
            continue
        phase = _running_sum(column[piece], float(means[p]), phase_buf)
        totals[: usable.size] += _sum_squares(phase, usable, BLOCK_ROWS)
    return totals


def channel_sums(column: FloatArray, ms: IntArray, phase_buf: FloatArray) -> FloatArray | None:
    """The sums of squares of one channel of a gap-free record, as :func:`allan_deviation`
    forms them for it (the same mean, running sum and blocks: the same bits).

    Parameters
    ----------
    column
        The channel, shape (N, 1) (a column of the sensor's (N, 3) array, any strides),
        unit.
    ms
        Averaging factors (:func:`averaging_factors` of N), ascending, shape (T,).
    phase_buf
        Running-sum buffer, float64, contiguous, at least N + 1 long; overwritten.

    Returns
    -------
    numpy.ndarray or None
        Shape (T,), unit²·samples²; ``None`` when the channel's mean is not finite (a NaN
        or an overflowing sum: :func:`allan_deviation` then raises its error).
    """
    from imucal.noise import adev_kernel

    n_rows = column.shape[0]
    if n_rows == 0:
        return None
    mean = adev_kernel.column_sums(column) / n_rows  # as _channel_means, per column
    if not np.isfinite(mean).all():
        return None
    pieces = [slice(0, n_rows)]
    return _channel_sum(column[:, 0], pieces, [n_rows], mean, ms, phase_buf)


def _work_buffers(work: list[FloatArray] | None, n_workers: int, longest: int) -> list[FloatArray]:
    """One running-sum buffer of at least ``longest`` + 1 per worker: those of ``work``
    (replaced when too short), the missing ones allocated and appended to it."""
    buffers = [] if work is None else work
    for k in range(n_workers):
        if k == len(buffers):
            buffers.append(np.empty(longest + 1))
        elif buffers[k].shape[0] < longest + 1:
            buffers[k] = np.empty(longest + 1)
    return buffers


def _sums_of_squares(
    data: FloatArray,
    pieces: Sequence[slice],
    lengths: Sequence[int],
    ms: IntArray,
    *,
    workers: int | None,
    progress: Callable[[float], None] | None,
    work: list[FloatArray] | None,
    known: KnownSums | None = None,
) -> FloatArray:
    """:func:`_channel_sum` of every channel of ``data`` (shape (N, C)), shape (T, C),
    the channels shared among up to ``workers`` threads (default 2); those of ``known``
    (when it :meth:`~KnownSums.matches`) are taken from it."""
    n_channels = data.shape[1]
    sums = np.zeros((ms.shape[0], n_channels))
    given: dict[int, FloatArray] = {}
    if known is not None and known.matches(ms, pieces, data.shape[0]):
        given = {c: v for c, v in known.sums.items() if 0 <= c < n_channels}
    for c, totals in given.items():
        sums[:, c] = totals
    remaining = [c for c in range(n_channels) if c not in given]
    if not remaining:
        if progress is not None:
            progress(1.0)
        return sums
    n_workers = max(1, min(workers or min(2, os.cpu_count() or 1), len(remaining)))
    means = _channel_means(data, pieces)
    buffers = _work_buffers(work, n_workers, max(lengths))
    done = [len(given)]

    def worker(k: int) -> list[tuple[int, FloatArray]]:
        channels = groups[k]
        phase_buf = buffers[k]
        out = []
        for c in channels:
            out.append((c, _channel_sum(data[:, c], pieces, lengths, means[:, c], ms, phase_buf)))
            done[0] += 1
            if progress is not None:
                progress(done[0] / n_channels)
        return out

    groups = [remaining[k::n_workers] for k in range(n_workers)]
    if n_workers == 1:
        results = worker(0)
    else:
        with ThreadPoolExecutor(max_workers=n_workers) as pool:
            results = [item for chunk in pool.map(worker, range(n_workers)) for item in chunk]
    for c, totals in results:
        sums[:, c] = totals
    return sums


def allan_deviation(
    samples: FloatArray,
    rate_hz: float,
    taus: TauSpec = "octave",
    *,
    segments: Sequence[slice] | None = None,
    min_averages: int = MIN_AVERAGES,
    per_decade: int = DENSE_PER_DECADE,
    ci: float = ONE_SIGMA_CI,
    workers: int | None = None,
    progress: Callable[[float], None] | None = None,
    work: list[FloatArray] | None = None,
    known: KnownSums | None = None,
) -> AllanResult:
    """Overlapping Allan deviation of each column of ``samples``.

    Parameters
    ----------
    samples
        Rate-type data (angular rate, specific force), shape (N,) or (N, C), unit.
        Must be finite.
    rate_hz
        Sampling rate, Hz.
    taus
        Tau specification (see :func:`averaging_factors`).
    segments
        Contiguous pieces of the record (e.g. between gaps), as slices of the N rows.
        Their sums of squares and counts are pooled per tau; each segment contributes to
        the taus it is long enough for. Default: the whole record.
    min_averages
        The longest tau fits ``min_averages`` times in the longest segment.
    per_decade
        Points per decade of ``taus="dense"``.
    ci
        Confidence level of ``ci_low``/``ci_high`` (default 1 σ).
    workers
        Threads (default: up to 2, one channel each at a time).
    progress
        Called with the fraction done after each channel.
    work
        Running-sum buffers to reuse (float64, contiguous, at least N + 1 long), one per
        thread; those missing are allocated and appended (so that a caller analysing
        several sensors of one log allocates them once: 69 MB each at 24 h, 100 Hz).
    known
        Sums of squares of some channels computed ahead by :func:`channel_sums` on these
        very columns; used when they were summed for the factors and the one piece this
        call finds (:meth:`KnownSums.matches`), ignored otherwise. The result is the same
        bit for bit with or without them.

    Returns
    -------
    AllanResult

    Raises
    ------
    NoiseError
        Non-finite samples, or a record too short for the taus asked.
    """
    data = _checked_samples(samples, rate_hz)
    pieces, lengths = _pieces(data.shape[0], segments)
    ms = averaging_factors(
        max(lengths), rate_hz, taus, min_averages=min_averages, per_decade=per_decade
    )
    n_terms = np.zeros(ms.shape[0], dtype=np.int64)
    for length in lengths:
        n_terms += np.maximum(length + 1 - 2 * ms, 0)
    sums = _sums_of_squares(
        data, pieces, lengths, ms, workers=workers, progress=progress, work=work, known=known
    )
    msf = ms.astype(np.float64)
    avar = sums / (2.0 * n_terms.astype(np.float64) * msf * msf)[:, None]
    adev = np.sqrt(avar)
    tau_s = msf / rate_hz
    alpha = identify_alpha(tau_s, avar)
    edf = equivalent_dof(ms, alpha, lengths)
    low, high = confidence_interval(adev, edf, ci)
    return AllanResult(
        tau_s=tau_s,
        m=ms,
        avar=avar,
        adev=adev,
        n_terms=n_terms,
        alpha=alpha,
        edf=edf,
        ci_low=low,
        ci_high=high,
        ci=ci,
        rate_hz=float(rate_hz),
        n_samples=int(sum(lengths)),
        n_segments=len(pieces),
    )

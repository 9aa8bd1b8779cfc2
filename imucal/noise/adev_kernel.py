"""Compiled loops of the overlapping Allan deviation (:mod:`imucal.noise.adev`).

:func:`column_sums` gives the means of all channels in one pass over the rows;
:func:`running_sum_into` the running sum S of one channel in one pass (copy, mean removal
and cumulative sum fused); :func:`sum_squares_into` the sums
Σ_i (S[i+2m] − 2 S[i+m] + S[i])² of all averaging factors m in one pass over blocks of
S: per block, every m reads its three shifted slices while the block is still in cache.

They release the GIL (``nogil=True``), so channels computed on two threads run in
parallel. Compiled code is cached on disk (``cache=True``): the first call on a machine
compiles (a second or two), later runs load the cache. :mod:`adev` imports this module
lazily, so that ``import imucal`` does not load numba.

Summation order: within a block the squares are summed with ``fastmath={"reassoc"}``,
which lets LLVM keep several SIMD partial sums; the per-block sums are then added in
block order. The order depends only on the block length and the compiled code, not on
the thread a channel runs on, so a result is bit-identical from run to run on one
machine (it may differ in the last bits on a CPU with other vector widths).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def column_sums(values: FloatArray) -> FloatArray:
    """Σ over rows of every column, in one pass over the rows (shape (N, C) -> (C,)).

    Summed in blocks of 4096 rows (serial within a block, then the block sums in order):
    the rounding error stays near (4096 + N/4096)·eps relative, against N·eps of one
    serial sum. A NaN or infinity makes its column's sum non-finite.

    Parameters
    ----------
    values
        Shape (N, C), any strides, unit.
    """
    n, n_cols = values.shape
    total = np.zeros(n_cols)
    if n_cols == 3:  # a sensor: the block sums in registers (the same additions in order)
        for start in range(0, n, 4096):
            p0 = 0.0
            p1 = 0.0
            p2 = 0.0
            for k in range(start, min(n, start + 4096)):
                p0 += values[k, 0]
                p1 += values[k, 1]
                p2 += values[k, 2]
            total[0] += p0
            total[1] += p1
            total[2] += p2
        return total
    part = np.zeros(n_cols)
    for start in range(0, n, 4096):
        part[:] = 0.0
        for k in range(start, min(n, start + 4096)):
            for c in range(n_cols):
                part[c] += values[k, c]
        total += part
    return total


@numba.njit(cache=True, nogil=True)
def running_sum_into(values: FloatArray, mean: float, out: FloatArray) -> None:
    """out[0] = 0, out[k] = Σ_{j<k} (values[j] − mean): the cumulative sum of numpy's
    ``cumsum`` (same serial order, hence the same numbers), in one pass.

    Parameters
    ----------
    values
        One channel, shape (N,), may be strided (a column of an (N, C) array), unit.
    mean
        The constant removed (for precision only), unit.
    out
        Shape (N + 1,), unit·samples; written.
    """
    acc = 0.0
    out[0] = 0.0
    for k in range(values.shape[0]):
        acc += values[k] - mean
        out[k + 1] = acc


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"}, boundscheck=False)
def _block_squares(late: FloatArray, mid: FloatArray, early: FloatArray) -> float:
    """Σ_i ((late[i] − mid[i]) − (mid[i] − early[i]))² over three equal-length slices.

    The second difference is formed as the difference of two first differences (as
    S[i+2m] − S[i+m] and S[i+m] − S[i] are of similar size, this loses no more than
    forming it in any other order).
    """
    acc = 0.0
    for i in range(late.shape[0]):
        d = (late[i] - mid[i]) - (mid[i] - early[i])
        acc += d * d
    return acc


@numba.njit(cache=True, nogil=True)
def sum_squares_into(phase: FloatArray, ms: IntArray, block: int, totals: FloatArray) -> None:
    """totals[j] += Σ_{i=0}^{n_j−1} (S[i+2m] − 2S[i+m] + S[i])², m = ms[j], n_j = len(S) − 2m.

    Parameters
    ----------
    phase
        The running sum S, shape (N + 1,), contiguous, unit·samples.
    ms
        Averaging factors, ascending, each with 2m < len(S), shape (T,).
    block
        Terms i per block (the outer loop).
    totals
        Shape (T,), unit²·samples²; added to.
    """
    n_phase = phase.shape[0]
    n_first = n_phase - 2 * ms[0]
    for start in range(0, n_first, block):
        for j in range(ms.shape[0]):
            m = ms[j]
            stop = min(n_phase - 2 * m, start + block)
            if stop <= start:
                break  # the number of terms decreases with m
            totals[j] += _block_squares(
                phase[start + 2 * m : stop + 2 * m],
                phase[start + m : stop + m],
                phase[start:stop],
            )


__all__ = ["column_sums", "running_sum_into", "sum_squares_into"]

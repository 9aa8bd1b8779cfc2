"""The units of one body on a common timeline: samples matched by timestamp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import CalibrationError
from imucal.io.logs import ImuLog

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class MatchedBody:
    """The units of one body on a common timeline.

    Attributes
    ----------
    units
        Unit names, the reference (first) unit first.
    t_ns
        Shape (K,), the reference unit's timestamps that every unit matched, ns.
    accel, gyro
        Unit -> shape (K, 3) raw samples (gyro ``None`` for accelerometer-only units).
    unmatched
        Unit -> number of reference samples in the common time without a match.
    """

    units: tuple[str, ...]
    t_ns: IntArray
    accel: dict[str, FloatArray]
    gyro: dict[str, FloatArray | None]
    unmatched: dict[str, int]


def _check_finite(log: ImuLog) -> None:
    for name, values in (("accelerometer", log.accel), ("gyroscope", log.gyro)):
        if values is None:
            continue
        bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
        if bad.size:
            where = f" ({log.source})" if log.source is not None else ""
            raise CalibrationError(
                f"{log.unit}{where}: {name} sample {int(bad[0])} (t = {int(log.t_ns[bad[0]])} "
                f"ns) is not a finite number ({bad.size} such samples)"
            )


def match_units(logs: list[ImuLog], *, tolerance_s: float | None = None) -> MatchedBody:
    """Put the units of one body onto the first unit's timeline.

    Parameters
    ----------
    logs
        The body's logs, reference unit first.
    tolerance_s
        Maximum timestamp difference of matched samples, s (default: a quarter of the
        reference unit's median sampling interval).

    Raises
    ------
    CalibrationError
        Units that do not overlap in time, or whose timestamps mostly do not match.
    """
    for log in logs:
        _check_finite(log)
        if log.n_samples < 2:
            raise CalibrationError(f"{log.unit}: fewer than two samples")
    ref = logs[0]
    tol_ns = round((0.25 * ref.dt_s if tolerance_s is None else tolerance_s) * 1e9)
    start = max(int(log.t_ns[0]) for log in logs)
    stop = min(int(log.t_ns[-1]) for log in logs)
    if stop <= start:
        spans = ", ".join(
            f"{log.unit}: {log.t_ns[0] * 1e-9:.3f}..{log.t_ns[-1] * 1e-9:.3f} s" for log in logs
        )
        raise CalibrationError(f"the units of one body do not overlap in time ({spans})")
    keep = (ref.t_ns >= start - tol_ns) & (ref.t_ns <= stop + tol_ns)
    t_ref = ref.t_ns[keep]
    ok = np.ones(t_ref.shape[0], dtype=bool)
    indices: dict[str, IntArray] = {ref.unit: np.flatnonzero(keep)}
    unmatched: dict[str, int] = {ref.unit: 0}
    for log in logs[1:]:
        j = np.clip(np.searchsorted(log.t_ns, t_ref), 1, log.n_samples - 1)
        left = log.t_ns[j - 1]
        right = log.t_ns[j]
        nearest = np.where(np.abs(t_ref - left) <= np.abs(right - t_ref), j - 1, j)
        matched = np.abs(log.t_ns[nearest] - t_ref) <= tol_ns
        unmatched[log.unit] = int(np.count_nonzero(~matched))
        if np.count_nonzero(matched) < 0.5 * t_ref.shape[0]:
            raise CalibrationError(
                f"{log.unit}: only {np.count_nonzero(matched)} of {t_ref.shape[0]} samples "
                f"match {ref.unit}'s timestamps within {tol_ns * 1e-6:g} ms; the units of a "
                "body must be recorded on a common clock (or raise --match-tolerance-ms)"
            )
        ok &= matched
        indices[log.unit] = nearest.astype(np.int64)
    units = tuple(log.unit for log in logs)
    accel = {}
    gyro: dict[str, FloatArray | None] = {}
    for log in logs:
        idx = indices[log.unit][ok]
        accel[log.unit] = log.accel[idx]
        gyro[log.unit] = None if log.gyro is None else log.gyro[idx]
    return MatchedBody(units=units, t_ns=t_ref[ok], accel=accel, gyro=gyro, unmatched=unmatched)

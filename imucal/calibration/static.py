"""Static intervals of a multi-position log (Tedaldi, Pretto, Menegatti 2014, ICRA).

A sample is static when the norm of the per-axis variance of the accelerometer in a
centred window, ``‖(var_x, var_y, var_z)‖``, is below ``k · ς²_init``, where ``ς²_init``
is the same norm over the whole initial rest (Tinit). Runs of static samples that last at
least ``min_rest_s`` are the poses. The threshold multiplier k is swept by the caller,
which keeps the one with the lowest calibration cost (imu_tk's procedure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import CalibrationError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

MIN_POSES = 12  # the 9-parameter model is degenerate at 9; imu_tk recommends more
RECOMMENDED_POSES = 18


@dataclass(frozen=True)
class StaticInterval:
    """A static pose: samples ``start`` to ``stop - 1`` of the (common) timeline.

    Attributes
    ----------
    start, stop
        Sample indices, ``stop`` exclusive.
    start_ns, end_ns
        Times of the first and last sample, ns.
    """

    start: int
    stop: int
    start_ns: int
    end_ns: int

    @property
    def n_samples(self) -> int:
        """Number of samples in the interval."""
        return self.stop - self.start

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def slice(self) -> slice:
        """The interval as a slice of the timeline."""
        return slice(self.start, self.stop)


def rolling_variance_norm(values: FloatArray, half_window: int) -> FloatArray:
    """Norm of the per-axis variance in a centred window, per sample.

    Parameters
    ----------
    values
        Shape (N, 3), any unit u.
    half_window
        The window spans samples ``i - half_window .. i + half_window`` (clipped at the
        ends), so it holds up to ``2·half_window + 1`` samples.

    Returns
    -------
    numpy.ndarray
        Shape (N,), u², ``‖(var_x, var_y, var_z)‖`` (population variance).
    """
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[0]
    x = x - x.mean(axis=0)
    c1 = np.zeros((n + 1, 3))
    c2 = np.zeros((n + 1, 3))
    np.cumsum(x, axis=0, out=c1[1:])
    np.cumsum(x * x, axis=0, out=c2[1:])
    idx = np.arange(n)
    lo = np.clip(idx - half_window, 0, n)
    hi = np.clip(idx + half_window + 1, 0, n)
    count = (hi - lo)[:, None].astype(np.float64)
    mean = (c1[hi] - c1[lo]) / count
    var = np.maximum((c2[hi] - c2[lo]) / count - mean * mean, 0.0)
    out: FloatArray = np.linalg.norm(var, axis=1)
    return out


def variance_norm(values: FloatArray) -> float:
    """Norm of the per-axis variance of ``values`` (N, 3), u²."""
    return float(np.linalg.norm(np.var(np.asarray(values, dtype=np.float64), axis=0)))


def static_runs(static: BoolArray, t_ns: IntArray, min_samples: int) -> list[StaticInterval]:
    """Runs of ``True`` in ``static`` (N,) at least ``min_samples`` long, in time order."""
    flag = np.concatenate([[False], np.asarray(static, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(flag.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    keep = (stops - starts) >= min_samples
    return [
        StaticInterval(int(a), int(b), int(t_ns[a]), int(t_ns[b - 1]))
        for a, b in zip(starts[keep], stops[keep], strict=True)
    ]


@dataclass(frozen=True)
class InitialRest:
    """The initial rest Tinit: samples ``0 .. n_samples - 1``.

    Attributes
    ----------
    n_samples
        Samples in the rest.
    variance_norm
        ς²_init: norm of the accelerometer's per-axis variance over the rest, raw unit².
    accel_noise
        Shape (3,), accelerometer standard deviation per axis over the rest, raw units.
    quantum
        Smallest step between accelerometer values in the rest (the ADC step for
        quantised data), raw units; 0 when the rest is constant.
    """

    n_samples: int
    variance_norm: float
    accel_noise: FloatArray
    quantum: float = 0.0

    @property
    def reference_variance_norm(self) -> float:
        """ς²_init for the detector, floored for quantised data at ‖(q²/8)·(1, 1, 1)‖.

        A value flickering between two ADC steps q has a window variance up to q²/4
        per axis; with the floor, k ≥ 2 keeps such a rest static.
        """
        return max(self.variance_norm, math.sqrt(3.0) * self.quantum**2 / 8.0, 1e-30)


def check_initial_rest(
    t_ns: IntArray,
    accel: FloatArray,
    gyro: FloatArray | None,
    initial_rest_s: float,
    *,
    unit: str,
    sub_window_s: float = 1.0,
    max_ratio: float = 20.0,
) -> InitialRest:
    """Validate that the log starts with a rest of ``initial_rest_s`` and describe it.

    The rest is split into sub-windows of ``sub_window_s``; a move inside it shows as a
    sub-window whose variance norm (accelerometer, and gyroscope if present) exceeds the
    median sub-window's by more than ``max_ratio`` (noise alone varies by a factor of
    about 2 between windows of 100 samples), or as a drift of the sub-window means larger
    than 5× the noise (a slow turn).

    Raises
    ------
    CalibrationError
        The log is shorter than the rest, or the unit moved during it.
    """
    t_rel = (np.asarray(t_ns) - t_ns[0]) * 1e-9
    n = int(np.searchsorted(t_rel, initial_rest_s, side="right"))
    duration = float(t_rel[-1]) if t_rel.size else 0.0
    if duration < initial_rest_s or n < 20:
        raise CalibrationError(
            f"{unit}: no initial rest: the log lasts {duration:.1f} s, the initial rest "
            f"(--initial-rest-s) is {initial_rest_s:g} s"
        )
    rate = (n - 1) / max(float(t_rel[n - 1]), 1e-9)
    sub = max(10, round(sub_window_s * rate))
    k = n // sub
    if k < 2:
        raise CalibrationError(
            f"{unit}: the initial rest ({initial_rest_s:g} s) is too short to check; "
            f"use at least {2 * sub_window_s:g} s"
        )
    for name, values in (("accelerometer", accel), ("gyroscope", gyro)):
        if values is None:
            continue
        blocks = np.asarray(values[: k * sub], dtype=np.float64).reshape(k, sub, 3)
        steps = np.abs(np.diff(np.asarray(values[:n], dtype=np.float64), axis=0))
        quantum = float(steps[steps > 0].min()) if np.any(steps > 0) else 0.0
        var = np.linalg.norm(blocks.var(axis=1), axis=1)
        floor = max(float(np.median(var)), quantum**2 / 4.0, 1e-30)
        means = blocks.mean(axis=1)
        drift = np.linalg.norm(means - means[0], axis=1)
        noise = max(math.sqrt(float(np.median(blocks.var(axis=1).sum(axis=1)))), quantum)
        worst = int(np.argmax(var))
        if var[worst] > max_ratio * floor or np.max(drift) > 5.0 * noise + 1e-12:
            t_bad = t_rel[min(worst * sub, n - 1)]
            raise CalibrationError(
                f"{unit}: no initial rest: the {name} moves within the first "
                f"{initial_rest_s:g} s (near t = {t_bad:.1f} s); record a rest of at least "
                f"that long before the first move, or lower --initial-rest-s"
            )
    rest = np.asarray(accel[:n], dtype=np.float64)
    steps = np.abs(np.diff(rest, axis=0))
    quantum = float(steps[steps > 0].min()) if np.any(steps > 0) else 0.0
    return InitialRest(
        n_samples=n,
        variance_norm=variance_norm(rest),
        accel_noise=rest.std(axis=0),
        quantum=quantum,
    )


def detect_static(
    variance_norms: list[FloatArray],
    references: list[float],
    k: float,
    t_ns: IntArray,
    min_samples: int,
) -> list[StaticInterval]:
    """Static intervals common to several units on one body.

    Parameters
    ----------
    variance_norms
        Per unit, shape (N,): :func:`rolling_variance_norm` on the common timeline.
    references
        Per unit, ς²_init (same unit² as its variance norm).
    k
        Threshold multiplier: static where every unit's norm is below ``k · ς²_init``.
    t_ns
        Shape (N,), common timestamps, ns.
    min_samples
        Minimum length of an interval, samples.

    Returns
    -------
    list of StaticInterval
        In time order.
    """
    static = np.ones(t_ns.shape[0], dtype=bool)
    for norm, ref in zip(variance_norms, references, strict=True):
        static &= norm < k * ref
    return static_runs(static, t_ns, min_samples)


@dataclass(frozen=True)
class PoseSpread:
    """How well the gravity directions of the poses cover the sphere.

    Attributes
    ----------
    n_poses
        Number of poses.
    eigenvalues
        Shape (3,), ascending, of the mean of ``d dᵀ`` over the unit gravity directions d
        (1/3 each for a uniform spread, 0 for a direction never seen).
    axis_range
        Shape (3,), ``max − min`` of each component of d over the poses (2 when an axis
        has pointed both up and down).
    """

    n_poses: int
    eigenvalues: FloatArray
    axis_range: FloatArray


def pose_spread(directions: FloatArray) -> PoseSpread:
    """Spread of unit gravity directions, shape (P, 3) (see :class:`PoseSpread`)."""
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    scatter = d.T @ d / d.shape[0]
    return PoseSpread(
        n_poses=d.shape[0],
        eigenvalues=np.linalg.eigvalsh(scatter),
        axis_range=d.max(axis=0) - d.min(axis=0),
    )


def check_pose_spread(
    directions: FloatArray,
    *,
    unit: str,
    min_poses: int = MIN_POSES,
    recommended_poses: int = RECOMMENDED_POSES,
    min_eigenvalue: float = 0.05,
    min_axis_range: float = 1.0,
) -> list[str]:
    """Refuse too few or poorly spread poses; warn below the recommended count.

    Parameters
    ----------
    directions
        Shape (P, 3), gravity direction (or specific force) of each pose, any scale.
    unit
        Unit name for the messages.
    min_poses, recommended_poses
        Refuse below ``min_poses``; warn below ``recommended_poses``.
    min_eigenvalue
        Refuse when the smallest eigenvalue of the direction scatter is below this (the
        poses lie near a plane or a cone).
    min_axis_range
        Refuse when some axis never swept this range of its gravity component (it never
        pointed both fairly up and fairly down: its bias and scale cannot be separated).

    Returns
    -------
    list of str
        Warnings.

    Raises
    ------
    CalibrationError
        Too few or degenerate poses.
    """
    count = int(np.asarray(directions).shape[0])
    if count < min_poses:
        raise CalibrationError(
            f"{unit}: found {count} static poses, need at least {min_poses} "
            f"(9 are degenerate for the 9-parameter model; {recommended_poses}-24 are good)"
        )
    spread = pose_spread(directions)
    if spread.eigenvalues[0] < min_eigenvalue:
        raise CalibrationError(
            f"{unit}: the {count} poses' gravity directions are poorly spread (they lie near "
            f"a plane or cone: smallest scatter eigenvalue {spread.eigenvalues[0]:.3f}, "
            f"need >= {min_eigenvalue}, 0.33 for a uniform spread); add poses with every "
            f"axis up and down"
        )
    for axis, name in enumerate("xyz"):
        if spread.axis_range[axis] < min_axis_range:
            raise CalibrationError(
                f"{unit}: axis {name} saw gravity components only over a range of "
                f"{spread.axis_range[axis]:.2f} g (need >= {min_axis_range:g} g: point it "
                f"up and down in some poses)"
            )
    warnings = []
    if count < recommended_poses:
        warnings.append(
            f"{unit}: only {count} static poses; {recommended_poses} or more are recommended"
        )
    return warnings


#: A sample belongs to the initial rest while the variance norm of its window stays
#: below this many times the session's static level (the 25th percentile of the
#: window variance norms: a multi-position session rests most of the time).
REST_FACTOR = 10.0
#: Percentile of the window variance norms taken as the session's static level.
REST_PERCENTILE = 25.0


def find_initial_rest(
    t_ns: IntArray,
    accel: FloatArray,
    gyro: FloatArray | None,
    *,
    window_s: float = 1.0,
    unit: str,
) -> float:
    """Length of the initial rest Tinit, found from the data, s.

    The rolling variance norm of a centred window (:func:`rolling_variance_norm`) of
    the accelerometer, and of the gyroscope when there is one, is compared with the
    session's static level (its ``REST_PERCENTILE`` percentile, floored at the ADC step
    q as q²/8 per axis); the rest lasts from the first sample to the last sample before
    the first window that exceeds ``REST_FACTOR`` times that level. A window centred
    half a window before a move already sees it, so the rest found ends about half a
    window before the move (conservative).

    Parameters
    ----------
    t_ns
        Shape (N,), timestamps, ns.
    accel, gyro
        Shape (N, 3), raw samples (any unit), gyro ``None`` for accelerometer-only units.
    window_s
        Length of the variance window, s.
    unit
        Unit name for the messages.

    Returns
    -------
    float
        Duration of the initial rest, s.

    Raises
    ------
    CalibrationError
        The log does not start with a rest of at least two seconds.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    if t.shape[0] < 20:
        raise CalibrationError(f"{unit}: too few samples to find an initial rest")
    dt = float(np.median(np.diff(t))) * 1e-9
    half = max(2, round(0.5 * window_s / dt))
    quiet = np.ones(t.shape[0], dtype=bool)
    for values in (accel, gyro):
        if values is None:
            continue
        v = np.asarray(values, dtype=np.float64)
        norm = rolling_variance_norm(v, half)
        steps = np.abs(np.diff(v[: min(v.shape[0], 20 * half)], axis=0))
        quantum = float(steps[steps > 0].min()) if np.any(steps > 0) else 0.0
        level = max(
            float(np.percentile(norm, REST_PERCENTILE)),
            math.sqrt(3.0) * quantum**2 / 8.0,
            1e-30,
        )
        quiet &= norm < REST_FACTOR * level
    moving = np.flatnonzero(~quiet)
    end = int(moving[0]) if moving.size else t.shape[0]
    rest_s = (int(t[max(end - 1, 0)]) - int(t[0])) * 1e-9
    if rest_s < 2.0:
        raise CalibrationError(
            f"{unit}: no initial rest found: the unit moves {rest_s:.2f} s after the first "
            "sample (the variance of a window rises above "
            f"{REST_FACTOR:g} x the session's static level); a multi-position log must "
            "start at rest (give its length with --initial-rest-s if the detector is wrong)"
        )
    return rest_s

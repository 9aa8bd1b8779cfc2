"""The joint-constrained EKF of Žumer, Slavič & Boltežar (2014): inputs, settings, results.

:func:`run_filter` takes calibrated unit data on a common time base, runs the filter of
the paper's §3 (KF1: the joint vectors u in the state; KF2: held fixed) and returns an
:class:`EstimateResult`. See ``docs/estimate.md`` for the model and its numbers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal import chi2
from imucal.errors import EstimationError
from imucal.estimation.ekf import group_nis, single_threaded_blas, update
from imucal.estimation.observations import (
    GROUND,
    JointDescription,
    ObservationModel,
    build_observations,
)
from imucal.estimation.process import (
    NoiseIndex,
    ProcessModel,
    build_process,
    noise_index,
    propagate_covariance,
    step,
)
from imucal.estimation.state import (
    NominalState,
    StateLayout,
    build_layout,
    perpendicular_basis,
)
from imucal.kinematics.mechanism import Mechanism
from imucal.kinematics.rotations import (
    matrix_to_quat,
    quat_to_matrix,
    rotvec_to_matrix,
    skew,
)
from imucal.sensors import SensorErrorModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class SensorNoiseParams:
    """Continuous-time noise of one three-axis sensor, per axis.

    Attributes
    ----------
    white_noise_density
        Shape (3,), unit/√Hz (m/s²/√Hz or rad/s/√Hz). The discrete standard deviation
        of one sample at rate f is ``white_noise_density * sqrt(f)``.
    gm_sigma
        Shape (3,), unit: stationary standard deviation of the Gauss-Markov bias.
    gm_beta
        Shape (3,), 1/s: its inverse correlation time (0: no Gauss-Markov term, the
        bias is a constant plus the random walk).
    random_walk
        Shape (3,), unit/s/√Hz: density of the bias random walk.
    """

    white_noise_density: FloatArray
    gm_sigma: FloatArray
    gm_beta: FloatArray
    random_walk: FloatArray


@dataclass(frozen=True)
class UnitInput:
    """Calibrated data of one inertial unit, on the common time base of the run.

    Attributes
    ----------
    accel_m_s2
        Shape (K, 3), calibrated specific force, m/s², unit frame.
    gyro_rad_s
        Shape (K, 3), calibrated angular rate, rad/s, unit frame; ``None`` for an
        accelerometer-only unit.
    accel_noise
        Accelerometer noise (m/s² based).
    gyro_noise
        Gyroscope noise (rad/s based), ``None`` without a gyroscope.
    alignment
        Shape (3, 3), A_1n: maps vectors in this unit's frame to the frame of its
        body's first unit (the identity for the first unit).
    """

    accel_m_s2: FloatArray
    gyro_rad_s: FloatArray | None
    accel_noise: SensorNoiseParams
    gyro_noise: SensorNoiseParams | None
    alignment: FloatArray = field(default_factory=lambda: np.eye(3))


@dataclass(frozen=True)
class FilterSettings:
    """Options of the filter (deviations are 1σ).

    Attributes
    ----------
    estimate_vectors
        True: KF1, the joint vectors u are states. False: KF2, u held at the
        mechanism's values.
    adaptive
        Adapt the process noise of u per body (paper §3.3, Choukroun 2006).
    sigma_joint_position_m
        Joint position constraint deviation, m (paper: 0.1 mm).
    sigma_placement_m
        Placement between units (eq. 28) and u consistency (eq. 30) deviation, m
        (paper: 0.4 mm).
    sigma_orientation_rad
        Orientation constraint deviation, rad (paper: 0.1°).
    sigma_velocity_floor_m_s
        Velocity constraint deviation added to the part derived from the gyroscope
        white noise, m/s.
    sigma_vector_initial_m
        Initial 1σ of each component of u, m (paper: 2.5 cm).
    initial_rest_s
        Length of the initial rest used to initialise attitude and biases, s; 0 (the
        default): the longest leading quasi-static window found in the data (down to a
        single sample, or none; see :func:`detect_initial_window`).
    sigma_initial_tilt_rad
        Prior 1σ of the initial attitude about each axis around the mechanism's
        initial orientation, rad (paper: the reference frame is known to 0.5°).
    sigma_accel_bias_initial_m_s2
        Prior 1σ of the accelerometer biases, m/s², when the noise gives no
        Gauss-Markov σ.
    sigma_velocity_initial_m_s
        Initial velocity 1σ at the rest, m/s (a moving start adds what follows from the
        rate and lever-arm uncertainty).
    sigma_gyro_bias_initial_rad_s
        Prior 1σ of the gyroscope biases before the initial window, rad/s (consumer MEMS
        turn-on bias, 0.5 °/s); the window's mean rate is fused with it.
    sigma_tilt_no_window_rad
        Prior 1σ of the initial attitude when no quasi-static window exists (the
        accelerometers cannot give the tilt), rad.
    sigma_position_initial_m
        Initial position 1σ besides what follows from u and attitude, m.
    divergence_window_s
        Window of the divergence check, s.
    divergence_nis_ratio
        The filter has diverged when the NIS summed over the window exceeds this many
        times its chi-square bound (the 1 − 10⁻⁶ quantile for rows × steps degrees of
        freedom, about rows × steps for long windows).
    adapt_measurement_noise
        Scale the constraints' R per constraint group online by covariance matching of
        the innovations (:func:`ekf.match_measurement_noise`): a real rig's joints and
        mountings hold to millimetres, not to the nominal deviations.
    noise_adapt_time_s
        Time constant of the slow average of the innovations and of the decay of the
        variance held after a burst, s.
    noise_burst_time_s
        Time constant of the fast average that detects bursts, s (0: none).
    noise_false_alarm
        Probability at which each average's χ² test rejects a right R (the significance
        of the test; see :func:`noise_threshold`).
    vector_range_sigmas
        KF1: each u stays within this many ``sigma_vector_initial_m`` of the mechanism's
        value in its estimated directions (the physically plausible range; see
        :func:`state.project_vectors`); 0: unbounded.
    sigma_adapted_max_m, sigma_adapted_max_m_s, sigma_adapted_max_rad
        The largest deviation the matching may add to a position-type row (joint position,
        placement, u consistency; m), a velocity row (m/s) and an orientation row (rad):
        what a joint of a real rig can be off by. A unit that comes loose exceeds it, and
        the divergence check stops the run instead of the filter absorbing the fault.
    """

    estimate_vectors: bool = True
    adaptive: bool = True
    sigma_joint_position_m: float = 1e-4
    sigma_placement_m: float = 4e-4
    sigma_orientation_rad: float = math.radians(0.1)
    sigma_velocity_floor_m_s: float = 1e-4
    sigma_vector_initial_m: float = 0.025
    initial_rest_s: float = 0.0
    sigma_initial_tilt_rad: float = math.radians(0.5)
    sigma_accel_bias_initial_m_s2: float = 0.05
    sigma_velocity_initial_m_s: float = 1e-3
    sigma_gyro_bias_initial_rad_s: float = math.radians(0.5)
    sigma_tilt_no_window_rad: float = math.radians(5.0)
    sigma_position_initial_m: float = 1e-4
    divergence_window_s: float = 2.0
    divergence_nis_ratio: float = 1e4
    adapt_measurement_noise: bool = True
    noise_adapt_time_s: float = 3.0
    noise_burst_time_s: float = 0.1
    noise_false_alarm: float = 1e-3
    vector_range_sigmas: float = 3.0
    sigma_adapted_max_m: float = 0.05
    sigma_adapted_max_m_s: float = 0.5
    sigma_adapted_max_rad: float = math.radians(10.0)


@dataclass(frozen=True)
class EstimateResult:
    """Filter output, one row per time step (posterior after the constraint update).

    Attributes
    ----------
    t_ns
        Shape (K,), int64 ns.
    positions_m
        Unit -> (K, 3), position in the reference frame, m.
    velocities_m_s
        Unit -> (K, 3), velocity in the reference frame, m/s.
    orientations
        Body -> (K, 4), body (first unit) to reference quaternion, w first.
    joint_angles_rad
        Revolute joint -> (K,), rotation of the child relative to the parent about the
        axis (SPEC §2), zero at the mechanism's initial pose, unwrapped, rad.
    vectors_m
        Joint -> unit -> (K, 3), u in the unit frame, m.
    vector_sigma_m
        Joint -> unit -> (3,), final 1σ of u per unit-frame axis, m (held components
        keep their prior σ; the estimated ones are the filter's times
        ``vector_sigma_factor``).
    accel_bias_m_s2
        Unit -> (K, 3), accelerometer bias, unit frame, m/s².
    gyro_bias_rad_s
        Body -> (K, 3), bias of the body's rate gyroscope, in that unit's frame, rad/s.
    nis
        Shape (K,), normalised innovation squared of each step's update.
    nis_dof
        Shape (K,), its degrees of freedom (number of constraint rows).
    unobservable
        Human-readable notes: held components, what the motion did not excite.
    runtime_s
        Wall-clock time of the filter loop, s.
    noise_added_sigma
        Constraint group -> (K,), the deviation added (in quadrature) to each of its rows
        at each step, in the rows' unit (m, m/s or rad; 0: the nominal R; see
        ``FilterSettings.adapt_measurement_noise``).
    start
        How the run was started (window, what each part of the initial state came from,
        initial σ); the ``start`` section of ``summary.yaml``.
    vectors_clipped
        Joint -> unit -> number of steps at which u was held at the edge of its
        plausible range (``FilterSettings.vector_range_sigmas``).
    vector_sigma_factor
        The factor (≥ 1, :func:`correlation_factor`) applied to the filter's σ of the
        estimated u directions in ``vector_sigma_m`` (at most up to the σ of the
        plausible range): the constraint errors' correlation in time.
    """

    t_ns: IntArray
    positions_m: dict[str, FloatArray]
    velocities_m_s: dict[str, FloatArray]
    orientations: dict[str, FloatArray]
    joint_angles_rad: dict[str, FloatArray]
    vectors_m: dict[str, dict[str, FloatArray]]
    vector_sigma_m: dict[str, dict[str, FloatArray]]
    accel_bias_m_s2: dict[str, FloatArray]
    gyro_bias_rad_s: dict[str, FloatArray]
    nis: FloatArray
    nis_dof: IntArray
    unobservable: list[str]
    runtime_s: float
    noise_added_sigma: dict[str, FloatArray] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    vectors_clipped: dict[str, dict[str, int]] = field(default_factory=dict)
    vector_sigma_factor: float = 1.0


class FilterDivergedError(EstimationError):
    """The filter diverged; ``partial`` holds the result up to the last good step.

    Attributes
    ----------
    time_s
        Time of the failing step since the first sample, s.
    constraint
        Name of the constraint group with the largest NIS at that step.
    partial
        The :class:`EstimateResult` of the steps before the failure (``None`` when it
        failed at the first step).
    """

    def __init__(
        self, message: str, *, time_s: float, constraint: str, partial: EstimateResult | None
    ):
        super().__init__(message)
        self.time_s = time_s
        self.constraint = constraint
        self.partial = partial


#: Half-width (samples) of the centred window, without its centre sample, whose mean rate
#: enters the velocity rows' u-Jacobian (see :func:`jacobian_rates`).
JACOBIAN_RATE_HALF_WINDOW = 5


def jacobian_rates(gyro: FloatArray, half_window: int = JACOBIAN_RATE_HALF_WINDOW) -> FloatArray:
    """Rates for the velocity rows' u-Jacobian: centred mean without the centre sample.

    The residual of a velocity row uses the measured rate at its own sample; a Jacobian
    built from the same sample correlates with the residual's noise and biases u, and
    any noisy rate there invents information about u at rest (where the true Jacobian
    is zero). The mean of the 2·w neighbours (w = ``half_window``, fewer at the ends)
    has independent noise, √(2w) times smaller, and no lag.

    Parameters
    ----------
    gyro
        Shape (K, nb, 3), rad/s.
    half_window
        w, samples.

    Returns
    -------
    Shape (K, nb, 3).
    """
    k = gyro.shape[0]
    csum = np.concatenate((np.zeros((1, *gyro.shape[1:])), np.cumsum(gyro, axis=0)))
    idx = np.arange(k)
    lo = np.clip(idx - half_window, 0, k)
    hi = np.clip(idx + half_window + 1, 0, k)
    count = (hi - lo - 1).astype(np.float64)
    total = csum[hi] - csum[lo] - gyro
    safe = np.maximum(count, 1.0)[:, None, None]
    out: FloatArray = np.where(count[:, None, None] > 0, total / safe, gyro)
    return out


#: A rest whose measured gravity direction differs more than this from the mechanism's
#: initial orientation is an error (the orientation or the rest is wrong).
MAX_INITIAL_TILT_DEG = 10.0
#: Rest checks: per-axis standard deviations above these mean the unit moved.
MAX_REST_GYRO_STD_RAD_S = 0.05
MAX_REST_ACCEL_STD_M_S2 = 0.5
#: Quasi-static window: every sample of every unit stays within these (per axis) of the
#: window's running mean (or within 5σ of its white noise per sample, when larger). A
#: constant rate below the gyro bound cannot be told from a bias: it is carried in the
#: window's σ of the gyro bias (see :func:`detect_initial_window`).
QUASI_STATIC_GYRO_RAD_S = 0.02
QUASI_STATIC_ACCEL_M_S2 = 0.2
#: ... and the first sample's specific force within this of |g| (else no window).
QUASI_STATIC_GRAVITY_M_S2 = 0.5


@dataclass(frozen=True)
class InitialWindow:
    """The leading stretch of the log the initial state is taken from.

    Attributes
    ----------
    samples
        Samples in the window (0: none).
    duration_s
        ``samples / rate``, s.
    how
        ``"detected"`` or ``"given"`` (``initial_rest_s``).
    gyro_bound_rad_s, accel_bound_m_s2
        Per-axis bounds the window's samples kept (for its σ), rad/s and m/s².
    """

    samples: int
    duration_s: float
    how: str
    gyro_bound_rad_s: float
    accel_bound_m_s2: float


def detect_initial_window(
    units: list[UnitInput], gravity_m_s2: float, rate_hz: float
) -> InitialWindow:
    """The longest leading quasi-static window, down to one sample, or none.

    A sample k is in the window when, for every unit and axis, it lies within the bound
    of the running mean of samples 0…k (gyro: :data:`QUASI_STATIC_GYRO_RAD_S`, accel:
    :data:`QUASI_STATIC_ACCEL_M_S2`, or 5σ of the unit's white noise per sample when
    larger), and so did every sample before it; no window when the first sample's
    specific force differs from |g| by more than :data:`QUASI_STATIC_GRAVITY_M_S2`.

    Parameters
    ----------
    units
        The units' data (accel (K, 3) m/s², gyro (K, 3) rad/s or ``None``, noise).
    gravity_m_s2
        |g|, m/s².
    rate_hz
        Sample rate, Hz.
    """
    k_total = units[0].accel_m_s2.shape[0]
    ok = np.ones(k_total, dtype=bool)
    g_bound = QUASI_STATIC_GYRO_RAD_S
    a_bound = QUASI_STATIC_ACCEL_M_S2
    count = np.arange(1, k_total + 1, dtype=np.float64)[:, None]
    for unit in units:
        a_sigma = float(np.max(unit.accel_noise.white_noise_density)) * math.sqrt(rate_hz)
        bound_a = max(a_bound, 5.0 * a_sigma)
        a = unit.accel_m_s2
        if abs(float(np.linalg.norm(a[0])) - gravity_m_s2) > QUASI_STATIC_GRAVITY_M_S2:
            ok[:] = False
        ok &= np.all(np.abs(a - np.cumsum(a, axis=0) / count) <= bound_a, axis=1)
        a_bound = max(a_bound, bound_a)
        if unit.gyro_rad_s is not None and unit.gyro_noise is not None:
            w = unit.gyro_rad_s
            w_sigma = float(np.max(unit.gyro_noise.white_noise_density)) * math.sqrt(rate_hz)
            bound_w = max(QUASI_STATIC_GYRO_RAD_S, 5.0 * w_sigma)
            ok &= np.all(np.abs(w - np.cumsum(w, axis=0) / count) <= bound_w, axis=1)
            g_bound = max(g_bound, bound_w)
    bad = np.nonzero(~ok)[0]
    samples = int(bad[0]) if bad.size else k_total
    return InitialWindow(samples, samples / rate_hz, "detected", g_bound, a_bound)


@dataclass(frozen=True)
class FilterModel:
    """Everything :func:`run_filter` precomputes before the loop.

    Attributes
    ----------
    layout, process, noise, observations
        State layout, process model, process-noise indices, observation structure.
    initial_state
        Nominal state at the first sample.
    initial_covariance
        Shape (n, n).
    accel_body
        Shape (K, nu, 3): A_1n ã_n per step.
    gyro
        Shape (K, nb, 3): each body's rate-gyro samples, own frame.
    dt_s
        Shape (K−1,), steps, s.
    joints
        Joint descriptions.
    initial_rel
        Joint name -> initial A_pᵀ A_c (zero of the joint angle).
    notes
        Notes gathered while building (held components, initialisation).
    """

    layout: StateLayout
    process: ProcessModel
    noise: NoiseIndex
    observations: ObservationModel
    initial_state: NominalState
    initial_covariance: FloatArray
    accel_body: FloatArray
    gyro: FloatArray
    dt_s: FloatArray
    joints: tuple[JointDescription, ...]
    joint_names: tuple[str, ...]
    initial_rel: dict[str, FloatArray]
    vector_prior_sigma_m: float
    notes: tuple[str, ...]
    start: dict[str, Any] = field(default_factory=dict)
    vector_range_m: float = 0.0


def _noise_arrays(params: list[SensorNoiseParams]) -> dict[str, FloatArray]:
    def stack(name: str) -> FloatArray:
        return np.asarray([np.asarray(getattr(p, name), dtype=np.float64) for p in params])

    return {
        "white_var": stack("white_noise_density") ** 2,
        "beta": stack("gm_beta"),
        "gm_var": stack("gm_sigma") ** 2,
        "rw_var": stack("random_walk") ** 2,
    }


def _check_inputs(
    mechanism: Mechanism, inputs: dict[str, UnitInput], t_ns: IntArray, settings: FilterSettings
) -> FloatArray:
    t = np.asarray(t_ns)
    if t.ndim != 1 or t.size < 2:
        raise EstimationError("the time base needs at least two samples")
    dt = np.diff(t).astype(np.float64) * 1e-9
    if np.any(dt <= 0):
        k = int(np.nonzero(dt <= 0)[0][0])
        raise EstimationError(f"timestamps do not increase at sample {k + 1} (t = {t[k + 1]} ns)")
    for unit in mechanism.units():
        if unit not in inputs:
            raise EstimationError(f"no input data for unit {unit}")
        data = inputs[unit]
        if np.shape(data.accel_m_s2) != (t.size, 3):
            raise EstimationError(
                f"unit {unit}: accelerometer data has shape {np.shape(data.accel_m_s2)}, "
                f"expected ({t.size}, 3)"
            )
        if data.gyro_rad_s is not None and np.shape(data.gyro_rad_s) != (t.size, 3):
            raise EstimationError(
                f"unit {unit}: gyroscope data has shape {np.shape(data.gyro_rad_s)}, "
                f"expected ({t.size}, 3)"
            )
        if not np.all(np.isfinite(data.accel_m_s2)) or (
            data.gyro_rad_s is not None and not np.all(np.isfinite(data.gyro_rad_s))
        ):
            raise EstimationError(f"unit {unit}: non-finite samples in the input")
        for sensor, noise in (("accelerometer", data.accel_noise), ("gyroscope", data.gyro_noise)):
            if noise is None:
                continue
            density = np.asarray(noise.white_noise_density, dtype=np.float64)
            if not np.all(np.isfinite(density) & (density > 0)):
                # zero process noise: the filter would take this channel as exact and
                # its covariance would be singular from the first step
                raise EstimationError(
                    f"unit {unit}: {sensor} white_noise_density must be positive on every "
                    f"axis (got {density.tolist()}); check the unit's noise file"
                )
    rest = settings.initial_rest_s
    if not math.isfinite(rest) or rest < 0:
        raise EstimationError(
            f"initial_rest_s (--initial-rest) must be a finite number of seconds ≥ 0 "
            f"(0: detect the window), got {rest!r}"
        )
    duration = float(t[-1] - t[0]) * 1e-9
    if rest > duration:
        raise EstimationError(
            f"initial_rest_s (--initial-rest) = {rest:g} s is longer than the log "
            f"({duration:.3f} s)"
        )
    return dt


def _rest_attitude(
    body_units: list[str],
    inputs: dict[str, UnitInput],
    nominal: FloatArray,
    gravity: FloatArray,
    window: InitialWindow,
    rate_hz: float,
    settings: FilterSettings,
    body: str,
    notes: list[str],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Attitude and accel biases of one body from the initial window (Gaussian LS).

    Model per unit n: mean specific force f̄_n = A_1nᵀ Aᵀ(−g) + b_n, A = A_nom exp([δθ]×);
    priors δθ ~ N(0, σ_tilt² I) and b_n ~ N(0, σ_b²); noise of the mean per axis
    (N_a² f + B²/3) / n over the window's n samples (white noise plus motion within the
    window's bound B, uniform). Without a window: the mechanism's orientation with
    σ = ``sigma_tilt_no_window_rad`` and the bias priors.

    Returns
    -------
    att, biases, cov
        (3, 3) attitude, (k, 3) biases, ((3 + 3k), (3 + 3k)) covariance of [δθ, b].
    """
    k = len(body_units)
    n_rest = window.samples
    sig_b = []
    for u in body_units:
        gm = np.asarray(inputs[u].accel_noise.gm_sigma, dtype=np.float64)
        sig_b.append(np.where(gm > 0, gm, settings.sigma_accel_bias_initial_m_s2))
    sig_b_arr = np.asarray(sig_b)
    if n_rest == 0:
        prior0 = np.concatenate(
            (np.full(3, settings.sigma_tilt_no_window_rad**2), (sig_b_arr**2).ravel())
        )
        return nominal.copy(), np.zeros((k, 3)), np.diag(prior0)
    means = np.array([inputs[u].accel_m_s2[:n_rest].mean(axis=0) for u in body_units])
    first = inputs[body_units[0]]
    f_body = first.alignment @ means[0]
    expected = nominal.T @ (-gravity)
    cosang = float(np.dot(f_body, expected) / (np.linalg.norm(f_body) * np.linalg.norm(expected)))
    tilt_deg = math.degrees(math.acos(min(1.0, max(-1.0, cosang))))
    if tilt_deg > MAX_INITIAL_TILT_DEG:
        raise EstimationError(
            f"body {body}: the initial rest's gravity direction is {tilt_deg:.1f}° from the "
            f"mechanism's initial orientation (more than {MAX_INITIAL_TILT_DEG:.0f}°); give "
            "the body an initial_orientation or start the log at rest"
        )
    expected_dev = math.degrees(
        math.hypot(
            settings.sigma_initial_tilt_rad, float(np.max(sig_b_arr)) / np.linalg.norm(gravity)
        )
    )
    att = nominal.copy()
    if tilt_deg > 3.0 * expected_dev:
        # the nominal orientation is off: centre the prior on the gravity-aligned attitude
        axis = np.cross(expected, f_body)
        norm = np.linalg.norm(axis)
        if norm > 0:
            angle = math.atan2(norm, float(np.dot(expected, f_body)))
            att = nominal @ rotvec_to_matrix(-axis / norm * angle)
        notes.append(
            f"body {body}: the initial rest's gravity is {tilt_deg:.2f}° from the mechanism's "
            "initial orientation; the initial attitude was aligned with the measured gravity"
        )
    noise_var = np.array(
        [np.asarray(inputs[u].accel_noise.white_noise_density) ** 2 for u in body_units]
    )
    # one Gauss-Newton step around the prior centre (tilts within a few σ: linear enough)
    dim = 3 + 3 * k
    gamma = att.T @ (-gravity)
    jac = np.zeros((3 * k, dim))
    res = np.zeros(3 * k)
    rvar = np.zeros(3 * k)
    for i, u in enumerate(body_units):
        a1n = inputs[u].alignment
        jac[3 * i : 3 * i + 3, :3] = a1n.T @ skew(gamma)
        jac[3 * i : 3 * i + 3, 3 + 3 * i : 6 + 3 * i] = np.eye(3)
        res[3 * i : 3 * i + 3] = means[i] - a1n.T @ gamma
        # variance of the window mean: white noise N² f / n plus motion within the bound
        rvar[3 * i : 3 * i + 3] = (
            noise_var[i] * rate_hz + window.accel_bound_m_s2**2 / 3.0
        ) / n_rest
    prior = np.concatenate((np.full(3, settings.sigma_initial_tilt_rad**2), (sig_b_arr**2).ravel()))
    info = np.diag(1.0 / prior) + jac.T @ (jac / rvar[:, None])
    cov = np.linalg.solve(info, np.eye(dim))
    x = cov @ (jac.T @ (res / rvar))
    att = att @ rotvec_to_matrix(x[:3])
    biases = x[3:].reshape(k, 3)
    return att, biases, (cov + cov.T) / 2.0


def _place(
    mechanism: Mechanism,
    layout: StateLayout,
    att: FloatArray,
    u: FloatArray,
    alignment: FloatArray,
    offsets: FloatArray,
    vec_of: dict[tuple[str, str], int],
) -> FloatArray:
    """Unit positions (nu, 3) from attitudes and joint vectors, ground joints at the origin.

    Each body's joint point comes from its parent (the mean joint point of the parent's
    units); the body's first unit is placed at the mean over its units of
    ``J − A_b (A_1n u_n + ū_1n)``, further units at ``r_1 + A_b ū_1n``.
    """
    r = np.zeros((len(layout.units), 3))
    unit_index = {name: i for i, name in enumerate(layout.units)}
    for b, body in enumerate(mechanism.bodies.values()):
        joint = mechanism.parent_joint(body.name)
        if joint.parent == "ground":
            point = np.zeros(3)
        else:
            pb = layout.bodies.index(joint.parent)
            parent_units = mechanism.bodies[joint.parent].units
            point = np.mean(
                [
                    r[unit_index[m]]
                    + att[pb] @ (alignment[unit_index[m]] @ u[vec_of[(joint.name, m)]])
                    for m in parent_units
                ],
                axis=0,
            )
        first = np.mean(
            [
                point
                - att[b]
                @ (alignment[unit_index[n]] @ u[vec_of[(joint.name, n)]] + offsets[unit_index[n]])
                for n in body.units
            ],
            axis=0,
        )
        for n in body.units:
            r[unit_index[n]] = first + att[b] @ offsets[unit_index[n]]
    return r


def build_model(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
) -> FilterModel:
    """Lay out the state, precompute the models and initialise from the initial rest.

    Parameters
    ----------
    mechanism
        The mechanism (bodies, units, joints, gravity).
    inputs
        Unit -> calibrated data on the common time base ``t_ns``.
    t_ns
        Shape (K,), int64 ns.
    settings
        Filter options.
    """
    dt = _check_inputs(mechanism, inputs, t_ns, settings)
    t = np.asarray(t_ns, dtype=np.int64)
    rate_hz = 1.0 / float(np.median(dt))
    gravity = np.asarray(mechanism.gravity_m_s2, dtype=np.float64)
    units_in_order = [inputs[u] for u in mechanism.units()]
    window = detect_initial_window(units_in_order, float(np.linalg.norm(gravity)), rate_hz)
    notes: list[str] = []
    if settings.initial_rest_s > 0:
        n_given = int(np.count_nonzero(t - t[0] < settings.initial_rest_s * 1e9))
        window = replace(window, samples=n_given, duration_s=n_given / rate_hz, how="given")
        for unit in mechanism.units():
            data = inputs[unit]
            a_std = np.std(data.accel_m_s2[:n_given], axis=0)
            if np.any(a_std > MAX_REST_ACCEL_STD_M_S2) or (
                data.gyro_rad_s is not None
                and np.any(np.std(data.gyro_rad_s[:n_given], axis=0) > MAX_REST_GYRO_STD_RAD_S)
            ):
                raise EstimationError(
                    f"unit {unit} moves during the initial rest (the first "
                    f"{settings.initial_rest_s} s, --initial-rest): the filter would take "
                    "its attitude and biases from a moving window; leave initial_rest_s "
                    "at 0 to detect the quasi-static window from the data"
                )
    n_rest = window.samples
    bodies = list(mechanism.bodies.values())
    gyro_units: list[str] = []
    for body in bodies:
        with_gyro = [u for u in body.units if inputs[u].gyro_rad_s is not None]
        if not with_gyro:
            raise EstimationError(f"body {body.name} has no unit with a gyroscope")
        gyro_units.append(with_gyro[0])
        if len(with_gyro) > 1:
            notes.append(
                f"body {body.name}: the rate comes from {with_gyro[0]}; the gyroscopes of "
                f"{', '.join(with_gyro[1:])} are not used"
            )
    # ---- attitude and biases from the rest
    atts: list[FloatArray] = []
    rest_cov: list[FloatArray] = []
    bias0: dict[str, FloatArray] = {}
    for body in bodies:
        nominal = (
            np.eye(3)
            if body.initial_orientation is None
            else quat_to_matrix(np.asarray(body.initial_orientation))
        )
        att, biases, cov = _rest_attitude(
            list(body.units),
            inputs,
            nominal,
            gravity,
            window,
            rate_hz,
            settings,
            body.name,
            notes,
        )
        atts.append(att)
        rest_cov.append(cov)
        for i, u in enumerate(body.units):
            bias0[u] = biases[i]
    att0 = np.asarray(atts)
    # ---- joint vectors
    vec_list: list[tuple[str, str, FloatArray | None, str]] = []
    u0: list[FloatArray] = []
    for joint in mechanism.joints.values():
        for side in (joint.parent, joint.child):
            if side == "ground":
                continue
            b = list(mechanism.bodies).index(side)
            for unit in mechanism.bodies[side].units:
                axis_unit = None
                if joint.type == "revolute":
                    assert joint.axis is not None
                    axis_body = att0[b].T @ np.asarray(joint.axis, dtype=np.float64)
                    axis_unit = inputs[unit].alignment.T @ axis_body
                    axis_unit /= np.linalg.norm(axis_unit)
                if unit not in joint.vectors_m:
                    raise EstimationError(f"joint {joint.name} has no vector for unit {unit}")
                vec_list.append((joint.name, unit, axis_unit, joint.type))
                u0.append(np.asarray(joint.vectors_m[unit], dtype=np.float64))
    layout = build_layout(
        [(body.name, list(body.units)) for body in bodies],
        gyro_units,
        vec_list,
        estimate_vectors=settings.estimate_vectors,
    )
    vec_of = {(spec.joint, spec.unit): i for i, spec in enumerate(layout.vectors)}
    alignment = np.asarray([inputs[u].alignment for u in layout.units], dtype=np.float64)
    gyro_align = np.asarray([inputs[g].alignment for g in gyro_units], dtype=np.float64)
    accel_params = [inputs[u].accel_noise for u in layout.units]
    gyro_params: list[SensorNoiseParams] = []
    for g in gyro_units:
        params = inputs[g].gyro_noise
        if params is None:
            raise EstimationError(f"unit {g} has gyroscope data but no gyroscope noise")
        gyro_params.append(params)
    process = build_process(
        layout,
        gravity,
        alignment,
        gyro_align,
        _noise_arrays(accel_params),
        _noise_arrays(gyro_params),
    )
    offsets = np.zeros((len(layout.units), 3))
    for body in bodies:
        for u in body.units:
            offsets[layout.units.index(u)] = np.asarray(body.offsets_m.get(u, np.zeros(3)))
    vec_alignment = np.asarray([alignment[spec.unit_index] for spec in layout.vectors])
    # ---- joints
    body_idx = {name: i for i, name in enumerate(layout.bodies)}
    joints: list[JointDescription] = []
    initial_rel: dict[str, FloatArray] = {}
    ground_joints = 0
    for joint in mechanism.joints.values():
        parent = GROUND if joint.parent == "ground" else body_idx[joint.parent]
        child = body_idx[joint.child]
        a_p = np.eye(3) if parent == GROUND else att0[parent]
        a_c = att0[child]
        axis_ref = (
            np.asarray(joint.axis, dtype=np.float64) if joint.axis is not None else np.zeros(3)
        )
        axis_parent = a_p.T @ axis_ref
        perp = (
            perpendicular_basis(a_c.T @ axis_ref) if joint.type == "revolute" else np.zeros((3, 2))
        )
        parent_vecs = (
            ()
            if parent == GROUND
            else tuple(vec_of[(joint.name, u)] for u in mechanism.bodies[joint.parent].units)
        )
        child_vecs = tuple(vec_of[(joint.name, u)] for u in mechanism.bodies[joint.child].units)
        ground_joints += parent == GROUND
        joints.append(
            JointDescription(
                name=joint.name,
                type=joint.type,
                parent=parent,
                child=child,
                parent_vectors=parent_vecs,
                child_vectors=child_vecs,
                anchor_m=np.zeros(3),
                axis_parent=axis_parent,
                child_perp=perp,
                relative_rotation=a_p.T @ a_c,
            )
        )
        initial_rel[joint.name] = a_p.T @ a_c
    if ground_joints > 1:
        notes.append(
            "several joints attach to the ground: each one's anchor is the origin of the "
            "reference frame, so positions are relative to each subtree's own anchor"
        )
    observations = build_observations(
        layout,
        joints,
        offsets,
        vec_alignment,
        gyro_align,
        _noise_arrays(gyro_params)["white_var"],
        rate_hz,
        sigma_joint_m=settings.sigma_joint_position_m,
        sigma_placement_m=settings.sigma_placement_m,
        sigma_orientation_rad=settings.sigma_orientation_rad,
        sigma_velocity_floor_m_s=settings.sigma_velocity_floor_m_s,
    )
    # ---- initial nominal state
    u_arr = np.asarray(u0).reshape(-1, 3)
    r0 = _place(mechanism, layout, att0, u_arr, alignment, offsets, vec_of)
    gyro = np.stack(
        [np.asarray(inputs[g].gyro_rad_s, dtype=np.float64) for g in gyro_units], axis=1
    )
    gyro_white = _noise_arrays(gyro_params)["white_var"]
    # gyro biases: the prior (turn-on bias) fused with the window's mean rate, whose
    # variance is white noise plus any rate within the window's bound (uniform)
    prior_bg = settings.sigma_gyro_bias_initial_rad_s**2
    if n_rest > 0 and prior_bg > 0:
        w_var = (gyro_white * rate_hz + window.gyro_bound_rad_s**2 / 3.0) / n_rest
        bg_var = 1.0 / (1.0 / prior_bg + 1.0 / w_var)
        bg0 = bg_var * (gyro[:n_rest].mean(axis=0) / w_var)
    else:
        # no window, or a bias declared known (prior σ 0): the prior
        bg_var = np.full((len(bodies), 3), prior_bg)
        bg0 = np.zeros((len(bodies), 3))
    # velocities from the joint constraints at the first sample: each body turns at its
    # measured rate (bias removed) about its parent joint point
    omega_b = np.einsum("bjk,bk->bj", gyro_align, gyro[0] - bg0)

    def velocities(att: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        omega_n = np.einsum("bij,bj->bi", att, omega_b)
        return _initial_velocities(mechanism, layout, att, u, alignment, offsets, vec_of, omega_n)

    v0, lever = velocities(att0, u_arr)
    rate_sigma = np.sqrt(np.max(bg_var, axis=1) + np.max(gyro_white, axis=1) * rate_hz)
    state = NominalState(
        r=r0,
        v=v0,
        ba=np.asarray([bias0[u] for u in layout.units]),
        att=att0.copy(),
        bg=bg0,
        u=u_arr,
    )
    # ---- initial covariance: z = [δθ (3nb), δb_a (3nu), δξ] mapped through the placement
    n = layout.size
    nb, nu = len(layout.bodies), len(layout.units)
    xi_cols = np.unique(layout.u_index[layout.u_index < n])
    nz = 3 * nb + 3 * nu + xi_cols.size
    pz = np.zeros((nz, nz))
    unit_pos = {u: i for i, u in enumerate(layout.units)}
    for b, body in enumerate(bodies):
        cov = rest_cov[b]
        idx = np.concatenate(
            [3 * b + np.arange(3)] + [3 * nb + 3 * unit_pos[u] + np.arange(3) for u in body.units]
        )
        pz[np.ix_(idx, idx)] = cov
    pz[3 * nb + 3 * nu :, 3 * nb + 3 * nu :] = (
        np.eye(xi_cols.size) * settings.sigma_vector_initial_m**2
    )
    tmap = np.zeros((n, nz))
    eps = 1e-6
    for b in range(nb):
        for i in range(3):
            d = np.zeros(3)
            d[i] = eps
            plus, minus = att0.copy(), att0.copy()
            plus[b] = att0[b] @ rotvec_to_matrix(d)
            minus[b] = att0[b] @ rotvec_to_matrix(-d)
            col = (
                _place(mechanism, layout, plus, u_arr, alignment, offsets, vec_of)
                - _place(mechanism, layout, minus, u_arr, alignment, offsets, vec_of)
            ) / (2 * eps)
            tmap[layout.r.ravel(), 3 * b + i] = col.ravel()
            # the initial velocities turn with the attitudes (rates and arms)
            col = (velocities(plus, u_arr)[0] - velocities(minus, u_arr)[0]) / (2 * eps)
            tmap[layout.v.ravel(), 3 * b + i] = col.ravel()
            tmap[layout.theta[b, i], 3 * b + i] = 1.0
    tmap[layout.ba.ravel(), 3 * nb + np.arange(3 * nu)] = 1.0
    for j, col_index in enumerate(xi_cols):
        vec, slot = np.argwhere(layout.u_index == col_index)[0]
        du = np.zeros_like(u_arr)
        du[vec] = layout.u_basis[vec][:, slot] * 1e-3
        col = (_place(mechanism, layout, att0, u_arr + du, alignment, offsets, vec_of) - r0) / 1e-3
        tmap[layout.r.ravel(), 3 * nb + 3 * nu + j] = col.ravel()
        # ... and with u, the lever arms of the joint constraints
        col = (velocities(att0, u_arr + du)[0] - v0) / 1e-3
        tmap[layout.v.ravel(), 3 * nb + 3 * nu + j] = col.ravel()
        tmap[col_index, 3 * nb + 3 * nu + j] = 1.0
    p0 = tmap @ pz @ tmap.T
    p0[layout.r.ravel(), layout.r.ravel()] += settings.sigma_position_initial_m**2
    # velocity σ besides the part from attitude and u (mapped above, so velocities start
    # correlated with them): the rest value plus the rate uncertainty (bias and noise)
    # over the lever arms up the chain, bounded by the largest rate σ
    v_sigma = np.hypot(settings.sigma_velocity_initial_m_s, float(np.max(rate_sigma)) * lever)
    p0[layout.v.ravel(), layout.v.ravel()] += np.repeat(v_sigma**2, 3)
    p0[layout.bg.ravel(), layout.bg.ravel()] += np.asarray(bg_var).ravel()
    p0 = 0.5 * (p0 + p0.T)
    start = _start_section(window, bodies, layout, p0, v0, settings)
    # ---- notes on held components
    for joint in mechanism.joints.values():
        if not settings.estimate_vectors:
            continue
        if joint.type == "revolute":
            notes.append(
                f"joint {joint.name}: the component of u along the axis is not observable "
                "from the joint's constraints; held at the mechanism's values "
                f"(±{settings.sigma_vector_initial_m:g} m) for "
                + ", ".join(
                    u
                    for u in (
                        list(mechanism.bodies.get(joint.parent, _NO_BODY).units)
                        + list(mechanism.bodies[joint.child].units)
                    )
                )
                + "; positions along the axis are relative to these values"
            )
        elif joint.type == "fixed":
            notes.append(
                f"joint {joint.name} (fixed): any point of a rigid connection is a valid joint "
                "point, so its vectors are held at the mechanism's values"
            )
    if not settings.estimate_vectors:
        notes.append("the joint vectors u are held at the mechanism's values (KF2)")
    accel_body = np.stack(
        [inputs[u].accel_m_s2 @ inputs[u].alignment.T for u in layout.units], axis=1
    ).astype(np.float64)
    return FilterModel(
        layout=layout,
        process=process,
        noise=noise_index(layout),
        observations=observations,
        initial_state=state,
        initial_covariance=p0,
        accel_body=accel_body,
        gyro=gyro,
        dt_s=dt,
        joints=tuple(joints),
        joint_names=tuple(mechanism.joints),
        initial_rel=initial_rel,
        vector_prior_sigma_m=settings.sigma_vector_initial_m,
        notes=tuple(notes),
        start=start,
        vector_range_m=settings.vector_range_sigmas * settings.sigma_vector_initial_m
        if settings.estimate_vectors
        else 0.0,
    )


def _initial_velocities(
    mechanism: Mechanism,
    layout: StateLayout,
    att: FloatArray,
    u: FloatArray,
    alignment: FloatArray,
    offsets: FloatArray,
    vec_of: dict[tuple[str, str], int],
    omega_n: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Unit velocities (nu, 3), m/s, that satisfy the joint constraints at one sample.

    Ground joints are at rest; a body turning at ``omega_n[b]`` (rad/s, reference frame)
    moves its units at ``v_J + ω × (r − J)`` with J its parent joint point (the mean over
    the parent's units, as in :func:`_place`). Also returns, per unit, the summed lever
    arms |r − J| up the chain, m (for the velocity σ).
    """
    r = _place(mechanism, layout, att, u, alignment, offsets, vec_of)
    unit_index = {name: i for i, name in enumerate(layout.units)}
    v = np.zeros_like(r)
    lever = np.zeros(len(layout.units))
    point_v: dict[str, FloatArray] = {}
    for b, body in enumerate(mechanism.bodies.values()):
        joint = mechanism.parent_joint(body.name)
        if joint.parent == "ground":
            jv, jl = np.zeros(3), 0.0
        else:
            pb = layout.bodies.index(joint.parent)
            parent_units = mechanism.bodies[joint.parent].units
            arms = [
                att[pb] @ (alignment[unit_index[m]] @ u[vec_of[(joint.name, m)]])
                for m in parent_units
            ]
            jv = np.mean(
                [
                    v[unit_index[m]] + np.cross(omega_n[pb], arm)
                    for m, arm in zip(parent_units, arms, strict=True)
                ],
                axis=0,
            )
            jl = float(
                np.mean(
                    [
                        lever[unit_index[m]] + np.linalg.norm(arm)
                        for m, arm in zip(parent_units, arms, strict=True)
                    ]
                )
            )
        point_v[body.name] = jv
        for n in body.units:
            i = unit_index[n]
            arm = -att[b] @ (alignment[i] @ u[vec_of[(joint.name, n)]])
            v[i] = jv + np.cross(omega_n[b], arm)
            lever[i] = jl + float(np.linalg.norm(arm))
    return v, lever


def _start_section(
    window: InitialWindow,
    bodies: list[Any],
    layout: StateLayout,
    p0: FloatArray,
    v0: FloatArray,
    settings: FilterSettings,
) -> dict[str, Any]:
    """The ``start`` section of ``summary.yaml``: how the initial state was obtained."""
    n = window.samples
    sd = np.sqrt(np.diag(p0))
    if n == 0:
        attitude = "the mechanism's frames (initial_orientation or aligned); no window"
        gyro_bias = "prior (no window)"
        accel_bias = "prior (no window)"
    else:
        attitude = f"gravity over the window ({n} samples), around the mechanism's frames"
        gyro_bias = f"window mean rate ({n} samples) fused with the prior"
        accel_bias = f"gravity fit over the window ({n} samples) with the prior"
    return {
        "window": window.how if n > 0 else "none",
        "window_samples": n,
        "window_s": float(window.duration_s) if n > 0 else 0.0,
        "window_bounds": {
            "gyro_rad_s": float(window.gyro_bound_rad_s),
            "accel_m_s2": float(window.accel_bound_m_s2),
        },
        "attitude": attitude,
        "gyro_bias": gyro_bias,
        "accel_bias": accel_bias,
        "velocity": "joint constraints at the first sample (measured rates, bias removed)",
        "moving_start": bool(
            float(np.max(np.linalg.norm(v0, axis=1))) > 10 * settings.sigma_velocity_initial_m_s
        ),
        "initial_velocity_m_s": {u: v0[i].tolist() for i, u in enumerate(layout.units)},
        "sigma": {
            "attitude_deg": {
                b.name: np.degrees(sd[layout.theta[i]]).tolist() for i, b in enumerate(bodies)
            },
            "gyro_bias_rad_s": {b.name: sd[layout.bg[i]].tolist() for i, b in enumerate(bodies)},
            "accel_bias_m_s2": {u: sd[layout.ba[i]].tolist() for i, u in enumerate(layout.units)},
            "velocity_m_s": {u: sd[layout.v[i]].tolist() for i, u in enumerate(layout.units)},
            "position_m": {u: sd[layout.r[i]].tolist() for i, u in enumerate(layout.units)},
            "vector_m": settings.sigma_vector_initial_m,
        },
    }


@dataclass(frozen=True)
class _NoBody:
    units: tuple[str, ...] = ()


_NO_BODY = _NoBody()


@dataclass
class _Record:
    r: FloatArray
    v: FloatArray
    ba: FloatArray
    att: FloatArray
    bg: FloatArray
    u: FloatArray
    nis: FloatArray
    dof: int
    scale: FloatArray
    clipped: IntArray


def _joint_angles(model: FilterModel, att: FloatArray) -> dict[str, FloatArray]:
    """Revolute joint angles (K,) from recorded attitudes (K, nb, 3, 3)."""
    out: dict[str, FloatArray] = {}
    k = att.shape[0]
    for desc in model.joints:
        if desc.type != "revolute":
            continue
        a_c = att[:, desc.child]
        a_p = (
            np.broadcast_to(np.eye(3), (k, 3, 3)) if desc.parent == GROUND else att[:, desc.parent]
        )
        rel = np.swapaxes(a_p, 1, 2) @ a_c @ model.initial_rel[desc.name].T
        q = matrix_to_quat(rel)
        axis = desc.axis_parent / np.linalg.norm(desc.axis_parent)
        twist = 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])
        out[desc.name] = np.unwrap(twist)
    return out


def _result(
    model: FilterModel,
    rec: _Record,
    t_ns: IntArray,
    count: int,
    covariance: FloatArray,
    runtime_s: float,
    extra_notes: list[str],
) -> EstimateResult:
    layout = model.layout
    att = rec.att[:count]
    quats = matrix_to_quat(att.reshape(-1, 3, 3)).reshape(count, -1, 4)
    # keep quaternion sign continuous
    flips = np.where(np.sum(quats[1:] * quats[:-1], axis=-1) < 0, -1.0, 1.0)
    sign = np.concatenate((np.ones((1, quats.shape[1])), np.cumprod(flips, axis=0)))
    quats = np.asarray(quats * sign[..., None], dtype=np.float64)
    vectors: dict[str, dict[str, FloatArray]] = {}
    sigmas: dict[str, dict[str, FloatArray]] = {}
    n = layout.size
    prior_var = model.vector_prior_sigma_m**2
    factor = correlation_factor(rec.nis[:count])
    for i, spec in enumerate(layout.vectors):
        vectors.setdefault(spec.joint, {})[spec.unit] = rec.u[:count, i].copy()
        dims = spec.estimated_dims
        basis = layout.u_basis[i][:, :dims]
        idx = layout.u_index[i][:dims]
        cov = basis @ covariance[np.ix_(idx, idx)] @ basis.T if dims else np.zeros((3, 3))
        if dims:
            # correlated constraint errors: the information of n steps is that of
            # n / τ independent ones; at most the σ of the plausible range
            scaled = cov * factor**2
            if model.vector_range_m > 0:
                top = np.maximum(np.diag(cov), model.vector_range_m**2 / 3.0)
                ratio = np.sqrt(
                    np.minimum(np.diag(scaled), top) / np.maximum(np.diag(scaled), 1e-300)
                )
                scaled = scaled * np.outer(ratio, ratio)
            cov = scaled
        if dims == 2 and spec.axis_unit is not None:
            cov = cov + prior_var * np.outer(spec.axis_unit, spec.axis_unit)
        elif dims == 0:
            cov = cov + prior_var * np.eye(3)
        sigmas.setdefault(spec.joint, {})[spec.unit] = np.sqrt(np.diag(cov))
    del n
    clipped: dict[str, dict[str, int]] = {}
    for i, spec in enumerate(layout.vectors):
        clipped.setdefault(spec.joint, {})[spec.unit] = int(rec.clipped[i])
    return EstimateResult(
        t_ns=np.asarray(t_ns[:count], dtype=np.int64),
        positions_m={u: rec.r[:count, i].copy() for i, u in enumerate(layout.units)},
        velocities_m_s={u: rec.v[:count, i].copy() for i, u in enumerate(layout.units)},
        orientations={b: quats[:, i].copy() for i, b in enumerate(layout.bodies)},
        joint_angles_rad=_joint_angles(model, att),
        vectors_m=vectors,
        vector_sigma_m=sigmas,
        accel_bias_m_s2={u: rec.ba[:count, i].copy() for i, u in enumerate(layout.units)},
        gyro_bias_rad_s={b: rec.bg[:count, i].copy() for i, b in enumerate(layout.bodies)},
        nis=rec.nis[:count].copy(),
        nis_dof=np.full(count, rec.dof, dtype=np.int64),
        unobservable=list(model.notes) + extra_notes,
        runtime_s=runtime_s,
        noise_added_sigma={
            name: np.sqrt(rec.scale[:count, g])
            for g, name in enumerate(model.observations.group_names)
        },
        start=dict(model.start),
        vectors_clipped=clipped,
        vector_sigma_factor=factor,
    )


#: Fewer steps than this: no correlation factor (the estimate would be noise).
_MIN_STEPS_FOR_CORRELATION = 100


def correlation_factor(nis: FloatArray) -> float:
    """√τ, τ the integrated autocorrelation time of the NIS sequence (steps), at least 1.

    The filter counts every update as independent information; when the constraint
    errors are correlated over τ steps, n updates carry the information of about n / τ
    independent ones (the effective sample size), so the σ of a quantity estimated from
    them is √τ times the filter's. τ = 1 + 2 Σ ρ_k over the autocorrelations ρ_k of the
    NIS sequence up to the first that is not positive (Geyer's initial positive sequence,
    simplified); 1 with fewer than 100 steps or a constant sequence.
    """
    x = np.asarray(nis, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size < _MIN_STEPS_FOR_CORRELATION:
        return 1.0
    x = x - x.mean()
    n = x.size
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    if not acf[0] > 0:
        return 1.0
    acf = acf / acf[0]
    negative = np.nonzero(acf[1:] <= 0.0)[0]
    stop = int(negative[0]) + 1 if negative.size else n
    tau = 1.0 + 2.0 * float(np.sum(acf[1:stop]))
    return math.sqrt(max(1.0, tau))


def _excitation_notes(model: FilterModel, covariance: FloatArray) -> list[str]:
    """What the motion did not excite: states whose σ barely dropped from the prior."""
    layout = model.layout
    p0 = model.initial_covariance
    notes: list[str] = []
    for i, spec in enumerate(layout.vectors):
        dims = spec.estimated_dims
        if dims == 0:
            continue
        idx = layout.u_index[i][:dims]
        basis = layout.u_basis[i][:, :dims]
        c1 = covariance[np.ix_(idx, idx)]
        c0 = p0[np.ix_(idx, idx)]
        # generalised eigenproblem: directions where the variance kept > 25 % of the prior
        w0, v0 = np.linalg.eigh(c0)
        white = v0 / np.sqrt(w0)
        ratio, vecs = np.linalg.eigh(white.T @ c1 @ white)
        for j in np.nonzero(ratio > 0.25)[0]:
            direction = basis @ (v0 @ (np.sqrt(w0) * vecs[:, j]))
            direction /= np.linalg.norm(direction)
            notes.append(
                f"joint {spec.joint}, unit {spec.unit}: u along "
                f"[{direction[0]:+.2f}, {direction[1]:+.2f}, {direction[2]:+.2f}] (unit frame) "
                f"kept {100 * math.sqrt(ratio[j]):.0f}% of its prior σ: the motion did not "
                "excite it"
            )
    # biases and attitudes: axes whose σ kept over 90 % of the prior (the gyro biases
    # start from the rest mean, already near their floor, and are not listed)
    for kind, idx_all, names in (
        ("accelerometer bias", layout.ba, layout.units),
        ("attitude", layout.theta, layout.bodies),
    ):
        for i, name in enumerate(names):
            ratio = np.sqrt(np.diag(covariance)[idx_all[i]] / np.diag(p0)[idx_all[i]])
            axes = [a for a, r in zip("xyz", ratio, strict=True) if r > 0.9]
            if axes:
                notes.append(
                    f"{kind} of {name}: axis {', '.join(axes)} kept over 90% of its prior σ "
                    "(not excited)"
                )
    return notes


def run_filter(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    *,
    progress: Callable[[float], None] | None = None,
    covariance_observer: Callable[[int, FloatArray], None] | None = None,
) -> EstimateResult:
    """Run the joint-constrained EKF over a whole run.

    At every sample the constraints are applied (update with the gyroscope samples of
    that step), the posterior is recorded, and the state is propagated with that
    step's accelerometer and gyroscope samples to the next stamp.

    Parameters
    ----------
    mechanism
        Bodies, units, joints, gravity.
    inputs
        Unit -> calibrated data on ``t_ns``.
    t_ns
        Shape (K,), common time stamps, int64 ns.
    settings
        Filter options (KF1/KF2, adaptive, deviations).
    progress
        Called with the completed fraction (0–1) about a hundred times.
    covariance_observer
        Called after each update with the step index and the posterior covariance
        (shape (n, n), in the layout of :func:`build_model`; do not modify it), e.g.
        for NEES in simulation.

    Returns
    -------
    The estimates per step and the run's diagnostics.

    Raises
    ------
    EstimationError
        Unusable input (no rest, a body without gyroscope, ...).
    FilterDivergedError
        NaN, a non-positive-definite innovation covariance, or a windowed NIS far out
        of its bounds; carries the partial result.
    """
    with single_threaded_blas():
        return _run(mechanism, inputs, t_ns, settings, progress, covariance_observer)


def compiled_loop_cached() -> bool:
    """Whether numba's disk cache next to :mod:`kernel` holds the compiled filter loop.

    The first run on a machine compiles it (about a minute); later runs load it in about
    a second. For telling the user before a run; best effort: ``False`` when the cache
    sits elsewhere (numba's user-wide cache for a read-only install) or is older than
    the kernel's source.
    """
    source = Path(__file__).with_name("kernel.py")
    try:
        built = source.stat().st_mtime
        return any(
            index.stat().st_mtime >= built
            for index in source.with_name("__pycache__").glob("kernel.run_steps-*.nbi")
        )
    except OSError:
        return False


#: Told before a run when :func:`compiled_loop_cached` is false.
COMPILING_NOTICE = (
    "compiling the filter's loop for this machine (first run only, about a minute) ..."
)


def run_filter_reference(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    *,
    progress: Callable[[float], None] | None = None,
    covariance_observer: Callable[[int, FloatArray], None] | None = None,
) -> EstimateResult:
    """:func:`run_filter` through the numpy reference implementation, step by step.

    The same filter (same arguments, results and errors) with one call of
    :func:`ekf.update`, :func:`process.step` and :func:`process.propagate_covariance`
    per step instead of the compiled loop of :mod:`kernel`. About ten times slower;
    kept as the reference the compiled loop is tested against (the two agree to
    round-off) and as a baseline for the benchmarks.
    """
    with single_threaded_blas():
        return _run(mechanism, inputs, t_ns, settings, progress, covariance_observer, False)


@dataclass(frozen=True)
class _Loop:
    """What the filter loop needs besides the model (see :func:`_run`)."""

    t: IntArray
    settings: FilterSettings
    rec: _Record
    window: int
    limit: float
    adaptive: bool
    accel_mid: FloatArray
    gyro_mid: FloatArray
    gyro_jac: FloatArray
    report_every: int
    noise_settings: FloatArray
    noise_match: FloatArray
    noise_cap: FloatArray
    vector_reference: FloatArray
    vector_bound: float


def _run(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
    compiled: bool = True,
) -> EstimateResult:
    model = build_model(mechanism, inputs, t_ns, settings)
    t = np.asarray(t_ns, dtype=np.int64)
    k_total = t.size
    layout = model.layout
    nu, nb, nv = len(layout.units), len(layout.bodies), len(layout.vectors)
    dof = model.observations.rows
    rec = _Record(
        r=np.empty((k_total, nu, 3)),
        v=np.empty((k_total, nu, 3)),
        ba=np.empty((k_total, nu, 3)),
        att=np.empty((k_total, nb, 3, 3)),
        bg=np.empty((k_total, nb, 3)),
        u=np.empty((k_total, nv, 3)),
        nis=np.empty(k_total),
        dof=dof,
        scale=np.zeros((k_total, len(model.observations.group_names))),
        clipped=np.zeros(nv, dtype=np.int64),
    )
    gyro = model.gyro
    accel = model.accel_body
    dt = model.dt_s
    window = max(1, round(settings.divergence_window_s / float(np.median(dt))))
    # the windowed NIS sum is chi-square with dof·window degrees of freedom for a consistent
    # filter; "far out" = more than divergence_nis_ratio times its 1 − 1e-6 quantile
    loop = _Loop(
        t=t,
        settings=settings,
        rec=rec,
        window=window,
        limit=settings.divergence_nis_ratio * float(chi2.ppf(1.0 - 1e-6, dof * window)),
        adaptive=settings.adaptive and settings.estimate_vectors,
        # inputs of each step: the mean of the samples at its two ends
        accel_mid=0.5 * (accel[:-1] + accel[1:]),
        gyro_mid=0.5 * (gyro[:-1] + gyro[1:]),
        gyro_jac=jacobian_rates(gyro),
        report_every=max(1, k_total // 100),
        noise_settings=_noise_settings(model.observations, settings, float(np.median(dt))),
        noise_match=_initial_matching(model),
        noise_cap=_noise_cap(model.observations, settings),
        vector_reference=np.ascontiguousarray(model.initial_state.u, dtype=np.float64).copy(),
        vector_bound=settings.vector_range_sigmas * settings.sigma_vector_initial_m
        if settings.estimate_vectors
        else 0.0,
    )
    if compiled:
        return _loop_compiled(model, loop, progress, observer)
    return _loop_numpy(model, loop, progress, observer)


def noise_threshold(alpha: float, false_alarm: float) -> float:
    """Level of an exponential average of χ²₁ samples that a right R exceeds rarely.

    The average ``q̄ ← (1 − α) q̄ + α q`` of independent ``q ~ χ²₁`` (the normalised
    squared innovations of a consistent filter are white) has mean 1 and variance
    ``2 α / (2 − α)``: that of ``χ²_ν / ν`` with ``ν = (2 − α) / α`` degrees of freedom
    (Satterthwaite), whose ``1 − false_alarm`` quantile is returned. A group's rows are
    averaged too, but they are correlated through S, so no more freedom is counted
    (the test errs towards keeping the nominal R).

    Parameters
    ----------
    alpha
        Forgetting factor per step, in (0, 1].
    false_alarm
        Probability of exceeding the level when R is right, in (0, 1).

    Returns
    -------
    The level (dimensionless, > 1).
    """
    dof = (2.0 - alpha) / alpha
    return float(chi2.ppf(1.0 - false_alarm, dof) / dof)


def _noise_settings(obs: ObservationModel, settings: FilterSettings, dt_s: float) -> FloatArray:
    """``[α, α_fast, thresholds slow (groups), thresholds fast (groups)]`` of the matching."""
    groups = len(obs.group_names)
    on = settings.adapt_measurement_noise and settings.noise_adapt_time_s > 0
    if on and not 0.0 < settings.noise_false_alarm < 1.0:
        raise EstimationError(
            f"noise_false_alarm must be a probability in (0, 1), got {settings.noise_false_alarm!r}"
        )
    alpha = min(1.0, dt_s / settings.noise_adapt_time_s) if on else 0.0
    alpha_fast = (
        min(1.0, dt_s / settings.noise_burst_time_s)
        if on and settings.noise_burst_time_s > 0
        else 0.0
    )
    out = np.zeros(2 + 2 * groups)
    out[0], out[1] = alpha, alpha_fast
    if alpha > 0:
        out[2 : 2 + groups] = noise_threshold(alpha, settings.noise_false_alarm)
    if alpha_fast > 0:
        out[2 + groups :] = noise_threshold(alpha_fast, settings.noise_false_alarm)
    return out


def _initial_matching(model: FilterModel) -> FloatArray:
    """The matching's starting state (5, m): averages at the nominal R, nothing held."""
    r_diag = _nominal_noise(model)
    return np.ascontiguousarray(
        np.stack([r_diag, r_diag, np.ones_like(r_diag), np.ones_like(r_diag), 0.0 * r_diag])
    )


def _noise_cap(obs: ObservationModel, settings: FilterSettings) -> FloatArray:
    """The largest adapted variance of each constraint row, shape (m,)."""
    per_group = []
    for name in obs.group_names:
        if name.endswith("velocity"):
            per_group.append(settings.sigma_adapted_max_m_s**2)
        elif name.endswith("orientation"):
            per_group.append(settings.sigma_adapted_max_rad**2)
        else:
            per_group.append(settings.sigma_adapted_max_m**2)
    out: FloatArray = np.asarray(per_group, dtype=np.float64)[obs.row_group]
    return out


def _nominal_noise(model: FilterModel) -> FloatArray:
    """Diagonal of R at the initial state, shape (m,): the matching's starting value."""
    # local imports: the module's import block is left to other changes
    from imucal.estimation.ekf import measurement_noise
    from imucal.estimation.observations import evaluate as evaluate_constraints

    _, hmat = evaluate_constraints(
        model.observations, model.initial_state, model.gyro[0], jacobian_rates(model.gyro[:2])[0]
    )
    out: FloatArray = np.diag(measurement_noise(model.observations, hmat)).copy()
    return out


def _failure_text(
    settings: FilterSettings, kind: str, window_sum: float, dof: int, window: int
) -> str:
    if kind == "not finite":
        return "the innovation covariance is not positive definite or the state is not finite"
    mean_ratio = window_sum / (dof * window)
    return (
        "the mean NIS per constraint row over the last "
        f"{settings.divergence_window_s} s is {mean_ratio:.3g}, more than "
        f"{settings.divergence_nis_ratio:g} times its chi-square bound"
    )


def _diverged(
    model: FilterModel,
    loop: _Loop,
    k: int,
    covariance: FloatArray,
    failure: str,
    innovation: FloatArray,
    innovation_cov: FloatArray,
    runtime_s: float,
) -> FilterDivergedError:
    """The error for a failure at step k (prior covariance ``covariance``, ν and S)."""
    obs = model.observations
    t = loop.t
    per_group = group_nis(obs, innovation, innovation_cov)
    finite = [g if math.isfinite(g) else math.inf for g in per_group]
    worst = obs.group_names[int(np.argmax(finite))] if finite else "none"
    time_s = (t[k] - t[0]) * 1e-9
    # no step completed (k == 0): there is nothing to record
    partial = (
        None
        if k == 0
        else _result(
            model,
            loop.rec,
            t,
            k,
            covariance,
            runtime_s,
            [f"stopped at t = {time_s:.3f} s: {failure}"],
        )
    )
    return FilterDivergedError(
        f"the filter diverged at t = {time_s:.3f} s (sample {k}): {failure}; "
        f"largest innovation in constraint '{worst}'",
        time_s=time_s,
        constraint=worst,
        partial=partial,
    )


def _loop_numpy(
    model: FilterModel,
    loop: _Loop,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
) -> EstimateResult:
    """The filter loop through the numpy reference functions, one step per iteration."""
    from imucal.estimation.ekf import NoiseMatching
    from imucal.estimation.state import project_vectors

    t, rec, window = loop.t, loop.rec, loop.window
    k_total = t.size
    state = model.initial_state.copy()
    p = model.initial_covariance.copy()
    obs = model.observations
    process = model.process
    noise = model.noise
    gyro = model.gyro
    dt = model.dt_s
    window_sum = 0.0
    groups = len(obs.group_names)
    matching = NoiseMatching(
        extra=np.zeros(obs.rows),
        match=loop.noise_match.copy(),
        alpha=float(loop.noise_settings[0]),
        cap=loop.noise_cap,
        alpha_fast=float(loop.noise_settings[1]),
        threshold=loop.noise_settings[2:].reshape(2, groups),
    )
    start = time.perf_counter()
    for k in range(k_total):
        res = update(
            obs,
            state,
            p,
            gyro[k],
            adaptive=loop.adaptive,
            gyro_jacobian=loop.gyro_jac[k],
            matching=matching,
        )
        nis = res.nis
        failure = None
        if not math.isfinite(nis) or not np.all(np.isfinite(state.r)):
            failure = "not finite"
        else:
            window_sum += nis - (rec.nis[k - window] if k >= window else 0.0)
            if k >= window and window_sum > loop.limit:
                failure = "windowed NIS"
        if failure is not None:
            text = _failure_text(loop.settings, failure, window_sum, rec.dof, window)
            raise _diverged(
                model,
                loop,
                k,
                p,
                text,
                res.innovation,
                res.innovation_cov,
                time.perf_counter() - start,
            )
        p = res.covariance
        project_vectors(
            state, model.layout, p, loop.vector_reference, loop.vector_bound, rec.clipped
        )
        rec.r[k] = state.r
        rec.v[k] = state.v
        rec.ba[k] = state.ba
        rec.att[k] = state.att
        rec.bg[k] = state.bg
        rec.u[k] = state.u
        rec.nis[k] = nis
        rec.scale[k, obs.row_group] = matching.extra
        if observer is not None:
            observer(k, p)
        if k + 1 < k_total:
            state, terms = step(process, state, loop.accel_mid[k], loop.gyro_mid[k], float(dt[k]))
            p = propagate_covariance(process, noise, p, terms)
            if k % 1000 == 999:
                # keep the attitude matrices orthonormal
                state.att[...] = quat_to_matrix(matrix_to_quat(state.att))
        if progress is not None and k % loop.report_every == 0:
            progress(k / k_total)
    runtime = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    return _result(model, rec, t, k_total, p, runtime, _excitation_notes(model, p))


#: With a covariance observer, the compiled loop stores each step's posterior covariance
#: and runs at most this many steps per call (memory: this many n × n matrices).
_OBSERVED_CHUNK = 128


def _loop_compiled(
    model: FilterModel,
    loop: _Loop,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
) -> EstimateResult:
    """The filter loop in compiled chunks (:func:`kernel.run_steps`), ~1 % of the run each.

    Same steps, checks, records, progress calls and errors as :func:`_loop_numpy`.
    """
    # numba is imported here, not with imucal: loading it (and the compiled kernel from
    # its cache) takes about a second
    from imucal.estimation import kernel

    t, rec, window = loop.t, loop.rec, loop.window
    k_total = t.size
    n = model.layout.size
    m = model.observations.rows
    km = kernel.pack_model(model.process, model.noise, model.observations)
    init = model.initial_state

    def own(a: FloatArray) -> FloatArray:
        return np.array(a, dtype=np.float64, order="C", copy=True)

    r, v, ba, att, bg, u = (own(x) for x in (init.r, init.v, init.ba, init.att, init.bg, init.u))
    p = own(model.initial_covariance)
    gyro = np.ascontiguousarray(model.gyro, dtype=np.float64)
    gyro_jac = np.ascontiguousarray(loop.gyro_jac, dtype=np.float64)
    accel_mid = np.ascontiguousarray(loop.accel_mid, dtype=np.float64)
    gyro_mid = np.ascontiguousarray(loop.gyro_mid, dtype=np.float64)
    dt = np.ascontiguousarray(model.dt_s, dtype=np.float64)
    status = np.zeros(2)
    innovation = np.zeros(m)
    s = np.zeros((m, m))
    posteriors = np.zeros((_OBSERVED_CHUNK if observer is not None else 1, n, n))
    adaptive = int(loop.adaptive)
    noise_match = own(loop.noise_match)
    noise_scale = np.zeros(m)
    noise_settings = own(loop.noise_settings)
    noise_cap = own(loop.noise_cap)

    def run(k0: int, k1: int) -> int:
        failed: int = kernel.run_steps(
            km,
            r,
            v,
            ba,
            att,
            bg,
            u,
            p,
            gyro,
            gyro_jac,
            accel_mid,
            gyro_mid,
            dt,
            rec.r,
            rec.v,
            rec.ba,
            rec.att,
            rec.bg,
            rec.u,
            rec.nis,
            k0,
            k1,
            window,
            loop.limit,
            adaptive,
            status,
            innovation,
            s,
            posteriors,
            int(observer is not None),
            noise_match,
            noise_scale,
            noise_settings,
            noise_cap,
            rec.scale,
            loop.vector_reference,
            loop.vector_bound,
            rec.clipped,
        )
        return failed

    # an empty chunk loads (or compiles) the kernel outside the timed loop
    run(0, 0)
    start = time.perf_counter()
    every = loop.report_every
    k = 0
    while k < k_total:
        # progress after the steps k with k % every == 0, as the per-step loop does
        end = min(k_total, (-(-k // every)) * every + 1)
        if observer is not None:
            end = min(end, k + _OBSERVED_CHUNK)
        failed = run(k, end)
        done = end if failed < 0 else failed
        if observer is not None:
            for j in range(k, done):
                observer(j, posteriors[j - k].copy())
        if failed >= 0:
            kind = "not finite" if status[1] == kernel.FAILED_NOT_FINITE else "windowed NIS"
            text = _failure_text(loop.settings, kind, float(status[0]), rec.dof, window)
            raise _diverged(
                model, loop, failed, p, text, innovation, s, time.perf_counter() - start
            )
        if progress is not None and (end - 1) % every == 0:
            progress((end - 1) / k_total)
        k = end
    runtime = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    return _result(model, rec, t, k_total, p, runtime, _excitation_notes(model, p))


def noise_adaptation_summary(result: EstimateResult, settings: FilterSettings) -> dict[str, Any]:
    """The ``noise_adaptation`` section of ``summary.yaml``: when and how much R grew.

    Per constraint group (deviations in the rows' unit: m, m/s or rad): the largest and
    the final deviation added in quadrature to its rows, the fraction of steps at which
    one was added and the first time, s; and how often each u was held at the edge of
    its plausible range.
    """
    t = np.asarray(result.t_ns)
    groups: dict[str, Any] = {}
    for name, added in result.noise_added_sigma.items():
        if added.size == 0:
            continue
        on = np.nonzero(added > 0.0)[0]
        groups[name] = {
            "max_added_sigma": float(np.max(added)),
            "final_added_sigma": float(added[-1]),
            "fraction_adapted": float(on.size / added.size),
            "first_adapted_s": None if on.size == 0 else float((t[on[0]] - t[0]) * 1e-9),
        }
    return {
        "method": "covariance matching of the innovations per constraint group, "
        "where a chi-square test rejects the nominal R"
        if settings.adapt_measurement_noise
        else "off (nominal deviations)",
        "time_constant_s": settings.noise_adapt_time_s,
        "burst_time_constant_s": settings.noise_burst_time_s,
        "false_alarm": settings.noise_false_alarm,
        "sigma_max": {
            "position_m": settings.sigma_adapted_max_m,
            "velocity_m_s": settings.sigma_adapted_max_m_s,
            "orientation_deg": math.degrees(settings.sigma_adapted_max_rad),
        },
        "groups": groups,
        "vector_range": {
            "bound_m": settings.vector_range_sigmas * settings.sigma_vector_initial_m
            if settings.estimate_vectors
            else None,
            "steps_at_bound": {j: dict(units) for j, units in result.vectors_clipped.items()},
        },
        "vector_sigma_correlation_factor": float(result.vector_sigma_factor),
    }


def noise_from_error_model(model: SensorErrorModel) -> SensorNoiseParams:
    """The continuous noise parameters of a simulated sensor (its known truth).

    Parameters
    ----------
    model
        A :class:`~imucal.simulate.sensors.SensorErrorModel` (physical output units).

    Returns
    -------
    White noise density, Gauss-Markov σ and β = 1/τc (0 where τc is infinite or σ is 0)
    and random-walk density, per axis.
    """
    tau = np.asarray(model.gm_tau_c, dtype=np.float64)
    sigma = np.asarray(model.gm_sigma, dtype=np.float64)
    beta = np.where(np.isfinite(tau) & (sigma > 0), 1.0 / tau, 0.0)
    return SensorNoiseParams(
        white_noise_density=np.asarray(model.white_noise_density, dtype=np.float64),
        gm_sigma=np.where(beta > 0, sigma, 0.0),
        gm_beta=beta,
        random_walk=np.asarray(model.random_walk, dtype=np.float64),
    )

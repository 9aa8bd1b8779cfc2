"""Inputs and options of the joint-constrained EKF: unit data, sensor noise, filter settings.

:class:`UnitInput` (one unit's calibrated data with its :class:`SensorNoiseParams`) and
:class:`FilterSettings` are what :func:`imucal.estimation.run.run_filter` takes besides the
mechanism; :func:`noise_from_error_model` gives the noise of a simulated sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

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
        Initial 1σ of each component of u, m (paper: 2.5 cm); every u's when the
        mechanism carries no per-vector σ (see ``vector_sigmas_from_identify``), and the
        σ of the components the filter holds (along a revolute axis, fixed joints).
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
    pose_search_below_s
        A detected initial window shorter than this, s, does not give the pose: the
        start searches the joint angles that explain the first samples instead
        (:func:`imucal.estimation.start_pose.search_initial_pose`); 0: never (the
        mechanism's frames with ``sigma_tilt_no_window_rad``).
    pose_search_s
        Length of the stretch at the start the pose search fits, s.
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
        KF1: each u stays within this many initial σ of u (the largest, when they differ
        per vector) of the mechanism's value in its estimated directions (the physically
        plausible range; see :func:`state.project_vectors`); 0: unbounded.
    sigma_adapted_max_m, sigma_adapted_max_m_s, sigma_adapted_max_rad
        The largest deviation the matching may add to a position-type row (joint position,
        placement, u consistency; m), a velocity row (m/s) and an orientation row (rad):
        what a joint of a real rig can be off by. A unit that comes loose exceeds it, and
        the divergence check stops the run instead of the filter absorbing the fault.
    vector_sigmas_from_identify
        KF1: when the mechanism file carries ``imucal identify``'s per-vector 1σ
        (``identify.joints.<joint>.vector_sigmas_m``), start each identified u with its
        own σ instead of ``sigma_vector_initial_m`` for all; see
        :func:`imucal.estimation.model.vector_prior_sigmas`.
    hold_vectors_at_guesses
        With a mechanism file written by ``imucal identify``: hold the u of a joint that
        identify marks ``vectors_at_guesses: true`` (the motion could not locate them and
        they are the sketch's guesses) at those guesses, with identify's σ, instead of
        estimating them: the filter has no information on them either, and estimating
        them only lets the constraints' model errors move them (on the KUKA trial 44-153
        mm from its guesses, against 28-68 mm held; see ``docs/identify.md``).
    hold_unlocated_vectors
        KF1: hold the u of a joint that the recording's motion cannot locate at the
        mechanism's values, with their prior σ, instead of estimating them (see
        :mod:`imucal.estimation.vector_location`): a body that turns slowly carries
        almost no information on u, and estimating it then lets only the constraints'
        model errors move it.
    vector_locate_max_sigma_m
        A joint's u are held when the motion alone locates one of them to worse than this
        1σ in its least-informed direction, m (0.05: ``imucal identify``'s "not
        identifiable from this motion", twice the paper's 25 mm initial error).
    vector_locate_misfit_m_s2
        The misfit of a real rig's joint model in specific force that the locating
        assumes, m/s² (identify's model-check level).
    vector_locate_correlation_s
        The time over which that misfit stays correlated, s: the locating counts one
        independent sample per this time.
    burn_in_s
        A moving start (a detected window shorter than ``pose_search_below_s`` and an
        initial velocity above 10 × ``sigma_velocity_initial_m_s``, with the matching of
        R on): the filter first runs over the first ``burn_in_s`` seconds, s,
        only to let the matching learn the constraints' R, then restarts from the same
        initial state and P0 with the matching's state at the end of that stretch (see
        :func:`imucal.estimation.start.burn_in_samples`); 0: no burn-in. A rest start
        has the rest for it and is not affected.
    constraint_update_every
        The constraints update the state at every this many samples (K; the prediction
        runs at every sample, the covariance between updates in the product form of
        :mod:`imucal.estimation.kernel_decimated`): 1 (the default) is the exact filter;
        K > 1 an approximate one, K times fewer updates, for large mechanisms (the
        8-body chain's loop 3.6 times faster at K = 4, its joint angles within 7 % of the
        exact filter's on simulated chains, but 10–28 % worse on the real trials; see
        ``docs/estimate.md``). The steps between updates record the prediction, with no
        NIS; the matching of R and the divergence check count updates.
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
    pose_search_below_s: float = 0.1
    pose_search_s: float = 0.3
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
    vector_sigmas_from_identify: bool = True
    hold_vectors_at_guesses: bool = True
    hold_unlocated_vectors: bool = True
    vector_locate_max_sigma_m: float = 0.05
    vector_locate_misfit_m_s2: float = 0.1
    vector_locate_correlation_s: float = 1.0
    burn_in_s: float = 1.0
    constraint_update_every: int = 1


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

"""The joint-constrained EKF of Žumer, Slavič & Boltežar (2014): inputs, settings, results.

:func:`run_filter` takes calibrated unit data on a common time base, runs the filter of
the paper's §3 (KF1: the joint vectors u in the state; KF2: held fixed) and returns an
:class:`EstimateResult`. See ``docs/estimate.md`` for the model and its numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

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
        Length of the initial rest used to initialise attitude and biases, s.
    sigma_initial_tilt_rad
        Prior 1σ of the initial attitude about each axis around the mechanism's
        initial orientation, rad (paper: the reference frame is known to 0.5°).
    sigma_accel_bias_initial_m_s2
        Prior 1σ of the accelerometer biases, m/s², when the noise gives no
        Gauss-Markov σ.
    sigma_velocity_initial_m_s
        Initial velocity 1σ at the rest, m/s.
    sigma_position_initial_m
        Initial position 1σ besides what follows from u and attitude, m.
    joint_rows
        ``"summed"``: one position and one velocity equation per joint from the mean
        joint point of each side (the paper's eq. 54–55); ``"per_unit"``: one per unit.
    divergence_window_s
        Window over which the mean NIS per degree of freedom must stay below
        ``divergence_nis_ratio``, s.
    divergence_nis_ratio
        Divergence threshold on the windowed mean NIS per degree of freedom.
    """

    estimate_vectors: bool = True
    adaptive: bool = True
    sigma_joint_position_m: float = 1e-4
    sigma_placement_m: float = 4e-4
    sigma_orientation_rad: float = math.radians(0.1)
    sigma_velocity_floor_m_s: float = 1e-4
    sigma_vector_initial_m: float = 0.025
    initial_rest_s: float = 2.0
    sigma_initial_tilt_rad: float = math.radians(0.5)
    sigma_accel_bias_initial_m_s2: float = 0.05
    sigma_velocity_initial_m_s: float = 1e-3
    sigma_position_initial_m: float = 1e-4
    joint_rows: str = "summed"
    divergence_window_s: float = 2.0
    divergence_nis_ratio: float = 1e4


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
        keep their prior σ).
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

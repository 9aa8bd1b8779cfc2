"""The paper's 2-DoF pendulum (Žumer et al. 2014, §4): four IMUs, encoders, truth.

Geometry (eq. 47): two rods of 0.8 m swing in the x-y plane of the reference frame n
(y up, gravity [0, −9.80665, 0] m/s²) about revolute joints parallel to z — body ``rod1``
about the base joint at the origin, body ``rod2`` about the elbow at rod 1's far end.
Units ``imu0``/``imu1`` sit 0.15 m / 0.65 m below the base joint on rod 1, ``imu2``/
``imu3`` 0.15 m / 0.65 m below the elbow on rod 2; every unit frame is aligned with n at
the initial hanging rest, unless a second unit is mounted rotated (see below).

The run: a hanging rest of ``rest_s``, then a base torque that pumps energy towards a
schedule of target amplitudes (accelerating and braking the swing, as a hand would),
then a free swing with light viscous joint friction. The equations of motion
(:mod:`imucal.simulate.dynamics`) are integrated with DOP853 at tight tolerances and
evaluated at the sample times; angular accelerations come from the equations of motion
at those states, so positions, velocities and accelerations are mutually consistent.

The default run (360 s at 100 Hz): 10 s rest; a 140 s drive that swings up to 35°, holds,
brakes to 15°, holds, swings up to 45° and holds; then 210 s of free swing decaying to
about 12°. Rod 1 reaches 44.5°, rod 2 51.7° (absolute), the elbow 25.6°; the largest
specific force (imu3) is 24.8 m/s² and the largest rate 266°/s, inside the ±3 g and
±400°/s ranges of the default sensors. Two uniform 0.86 kg rods (40 × 10 mm aluminium),
viscous friction 0.015 (base) and 0.03 (elbow) N·m·s/rad; the lower modes are 0.477 Hz
and 1.279 Hz.

Encoder angles are ``round(angle / step) · step`` with step = 2π / 2^bits, continuous
(not wrapped to one turn).

Sensor truth per unit: gyro = absolute rate about z in the unit frame; specific force
f = Rᵀ(a − g) in the unit frame (at rest the accelerometer reads +9.80665 m/s² on y).
The true signals are corrupted with :func:`imucal.simulate.sensors.corrupt`, one random
stream per unit spawned from the seed, so a seed fixes every output.

Per-unit sensors and mountings. Each unit may have its own error models
(``PendulumConfig.accel_models`` / ``gyro_models``: raw = S @ (true + noise) + offset)
and the second unit of a body may be mounted rotated: ``mountings[n]`` is A_1n, unit n's
frame -> its body's first unit's frame (v_1 = A_1n v_n; the first unit's frame is the
body frame, aligned with n at the hanging rest). A rotated unit's true specific force,
rate and joint vectors u are expressed in ITS frame (u_n = A_1nᵀ u_1, f_n = A_1nᵀ f_1);
the placement offsets of ``mechanism.yaml`` stay in the first unit's frame (SPEC §5).
:func:`config_with_sensors_from` takes S = inv(matrix), offset = bias and A_mn from
``imucal.calibration/1`` truth files written by ``imucal simulate multipos``, so the
pendulum run can use the same simulated sensors as a multi-position calibration;
:func:`true_calibration` is the merged calibration truth of a run
(``calibration.truth.yaml``).
"""

from __future__ import annotations

import gzip
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    read_calibration,
    write_calibration,
)
from imucal.errors import InputError, SimulationError
from imucal.io.atomic import atomic_path, check_writable
from imucal.io.logs import ImuLog, write_log
from imucal.io.reference import JointAngles, write_reference
from imucal.io.yamlfile import write_yaml
from imucal.noise.files import AxisNoise, GaussMarkov, UnitNoise, write_noise
from imucal.simulate.dynamics import STANDARD_GRAVITY, DoublePendulum, Rod
from imucal.simulate.sensors import (
    SensorErrorModel,
    corrupt,
    initial_state,
    preset,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TRUTH_SCHEMA = "imucal.pendulum-truth/1"
MECHANISM_SCHEMA = "imucal.mechanism/1"
BODIES = ("rod1", "rod2")
UNITS = ("imu0", "imu1", "imu2", "imu3")
UNITS_OF_BODY = {"rod1": ("imu0", "imu1"), "rod2": ("imu2", "imu3")}
JOINTS = ("base", "elbow")
GRAVITY_N = np.array([0.0, -STANDARD_GRAVITY, 0.0])
#: File name of the merged calibration truth written when the sensors are not ideal.
CALIBRATION_TRUTH = "calibration.truth.yaml"
#: Noise models of the sensor classes named by ``imucal simulate multipos --preset``.
SENSOR_CLASSES: dict[str, tuple[str, str]] = {
    "adxl335": ("adxl335", "ly510"),
    "tactical": ("tactical-accel", "tactical-gyro"),
}


def _smoothstep(x: float) -> float:
    """C² ramp from 0 (x ≤ 0) to 1 (x ≥ 1): 6x⁵ − 15x⁴ + 10x³."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass(frozen=True)
class DriveProfile:
    """A base torque that pumps (or brakes) the swing towards a target energy.

    During the drive the torque is::

        τ = τ_max · w(t) · tanh((E*(t) − E) / E_s) · tanh(θ̇₁ / ω_s) + kick(t)

    a smooth energy controller: it pushes with the swing while the energy E is below
    the target E*(t) and against it when above. E*(t) is the energy of the pendulum held
    still with both rods at the target amplitude A(t); A(t) follows ``waypoints``
    (C² smooth between them). ``kick`` is a sin⁴ torque pulse at the start (the
    controller cannot start a pendulum at rest), ``w`` ramps the drive in and out (C²),
    so the torque is twice continuously differentiable in time.

    Attributes
    ----------
    waypoints
        ``(time_s, amplitude_deg)`` pairs, times in s from the start of the drive
        (increasing, the first at 0), amplitudes in degrees. The drive ends at the last
        waypoint.
    max_torque_n_m
        τ_max, N·m.
    energy_scale_j
        E_s, J.
    rate_scale_rad_s
        ω_s, rad/s.
    kick_torque_n_m
        Peak of the starting pulse, N·m.
    kick_s
        Length of the starting pulse, s.
    ramp_s
        Length of the ramps of w in and out, s.
    """

    waypoints: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (25.0, 35.0),
        (50.0, 35.0),
        (62.0, 15.0),
        (80.0, 15.0),
        (105.0, 45.0),
        (140.0, 45.0),
    )
    max_torque_n_m: float = 1.0
    energy_scale_j: float = 0.3
    rate_scale_rad_s: float = 2.0
    kick_torque_n_m: float = 1.0
    kick_s: float = 1.0
    ramp_s: float = 2.0

    def __post_init__(self) -> None:
        times = [t for t, _ in self.waypoints]
        if len(times) < 2 or times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
            raise SimulationError(
                "drive waypoints need at least two (time_s, amplitude_deg) pairs, the first "
                f"at 0 s and times increasing; got {self.waypoints!r}"
            )
        if any(not 0.0 <= a < 180.0 for _, a in self.waypoints):
            raise SimulationError("drive amplitudes must be in [0, 180) deg")
        for name in ("max_torque_n_m", "energy_scale_j", "rate_scale_rad_s", "kick_s", "ramp_s"):
            if not getattr(self, name) > 0:
                raise SimulationError(f"drive {name} must be positive")
        if self.kick_torque_n_m < 0:
            raise SimulationError("drive kick_torque_n_m must be non-negative")

    @property
    def duration_s(self) -> float:
        """Length of the driven phase, s."""
        return float(self.waypoints[-1][0])

    def stretched(self, duration_s: float) -> DriveProfile:
        """The same schedule with its times scaled to last ``duration_s`` seconds."""
        if not duration_s > 0:
            raise SimulationError(f"drive duration must be positive, got {duration_s}")
        factor = duration_s / self.duration_s
        return replace(self, waypoints=tuple((t * factor, a) for t, a in self.waypoints))

    def scaled(self, peak_deg: float) -> DriveProfile:
        """The same schedule with its amplitudes scaled so the largest is ``peak_deg``."""
        peak = max(a for _, a in self.waypoints)
        if not 0.0 < peak_deg < 180.0 or peak == 0.0:
            raise SimulationError(f"drive peak amplitude must be in (0, 180) deg, got {peak_deg}")
        return replace(self, waypoints=tuple((t, a * peak_deg / peak) for t, a in self.waypoints))

    def amplitude_rad(self, t_drive_s: float) -> float:
        """Target amplitude A at ``t_drive_s`` seconds into the drive, rad."""
        points = self.waypoints
        if t_drive_s <= points[0][0]:
            return math.radians(points[0][1])
        for (t0, a0), (t1, a1) in itertools.pairwise(points):
            if t_drive_s <= t1:
                return math.radians(a0 + (a1 - a0) * _smoothstep((t_drive_s - t0) / (t1 - t0)))
        return math.radians(points[-1][1])


@dataclass(frozen=True)
class PendulumConfig:
    """Everything that defines a simulated pendulum run.

    Attributes
    ----------
    duration_s
        Length of the run, s (samples at k / rate_hz for k < duration_s·rate_hz).
    rate_hz
        Sampling rate of all units and encoders, Hz.
    rest_s
        Initial hanging rest before the drive starts, s.
    rod_length_m
        Length of each rod (base to elbow, elbow to tip), m.
    unit_distances_m
        Distances of a body's first and second unit below its proximal joint, m.
    u_error_sigma_m
        1σ error per component added to the true joint vectors u in ``mechanism.yaml``, m
        (the paper's 2.5 cm).
    encoder_bits
        Resolution of the absolute joint encoders: steps of 2π / 2^bits rad.
    seed
        Seed of every random draw (sensor noise, initial vector errors).
    accel_model, gyro_model
        Error models of every unit's accelerometer and gyroscope (output m/s², rad/s),
        unless ``accel_models`` / ``gyro_models`` name the unit.
    accelerometer_only
        Units that have no gyroscope (each body keeps at least one gyroscope).
    rod_mass_kg
        Mass of each uniform rod, kg (0.86 kg: a 40 × 10 mm aluminium bar of 0.8 m).
    damping_base_n_m_s, damping_elbow_n_m_s
        Viscous friction of the base and elbow joints, N·m·s/rad.
    drive
        The base torque schedule after the rest, or ``None`` for no drive.
    initial_angles_rad, initial_rates_rad_s
        Absolute angles θ₁, θ₂ (rad) and rates (rad/s) of the rods at t = 0; the default
        hanging rest is what ``rest_s`` assumes.
    start_ns
        Timestamp of the first sample, int ns.
    accel_models, gyro_models
        Unit -> its own accelerometer / gyroscope error model (output m/s², rad/s),
        overriding ``accel_model`` / ``gyro_model`` for that unit.
    mountings
        Unit -> A_1n, shape (3, 3): rotation from the unit's frame to its body's first
        unit's frame (``v_1 = A_1n v_n``). Only the second unit of a body may be rotated
        (the first unit's frame is the body frame); default identity.
    sensor_sources
        Where per-unit sensors came from (e.g. truth files), recorded in ``truth.yaml``.
    """

    duration_s: float = 360.0
    rate_hz: float = 100.0
    rest_s: float = 10.0
    rod_length_m: float = 0.8
    unit_distances_m: tuple[float, float] = (0.15, 0.65)
    u_error_sigma_m: float = 0.025
    encoder_bits: int = 12
    seed: int = 0
    accel_model: SensorErrorModel = field(default_factory=lambda: preset("adxl335"))
    gyro_model: SensorErrorModel = field(default_factory=lambda: preset("ly510"))
    accelerometer_only: tuple[str, ...] = ()
    rod_mass_kg: float = 0.86
    damping_base_n_m_s: float = 0.015
    damping_elbow_n_m_s: float = 0.03
    drive: DriveProfile | None = field(default_factory=DriveProfile)
    initial_angles_rad: tuple[float, float] = (0.0, 0.0)
    initial_rates_rad_s: tuple[float, float] = (0.0, 0.0)
    start_ns: int = 1_700_000_000_000_000_000
    accel_models: dict[str, SensorErrorModel] = field(default_factory=dict)
    gyro_models: dict[str, SensorErrorModel] = field(default_factory=dict)
    mountings: dict[str, FloatArray] = field(default_factory=dict)
    sensor_sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise SimulationError(f"duration must be a positive number of s, got {self.duration_s}")
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise SimulationError(f"rate must be a positive number of Hz, got {self.rate_hz}")
        if self.n_samples < 2:
            raise SimulationError("duration x rate gives fewer than two samples")
        if not 0 <= self.rest_s <= self.duration_s:
            raise SimulationError(
                f"rest must be between 0 and the duration ({self.duration_s} s), "
                f"got {self.rest_s} s"
            )
        d1, d2 = self.unit_distances_m
        if not 0 <= d1 < d2 <= self.rod_length_m:
            raise SimulationError(
                "unit distances must satisfy 0 <= first < second <= rod length, got "
                f"{self.unit_distances_m} m for a {self.rod_length_m} m rod"
            )
        if self.u_error_sigma_m < 0:
            raise SimulationError("u_error_sigma_m must be non-negative")
        if not 1 <= self.encoder_bits <= 32:
            raise SimulationError(f"encoder bits must be in 1..32, got {self.encoder_bits}")
        if self.seed < 0:
            raise SimulationError(f"seed must be non-negative, got {self.seed}")
        unknown = sorted(set(self.accelerometer_only) - set(UNITS))
        if unknown:
            raise SimulationError(f"accelerometer_only names unknown units {unknown}")
        for body, units in UNITS_OF_BODY.items():
            if all(u in self.accelerometer_only for u in units):
                raise SimulationError(f"body {body} needs at least one unit with a gyroscope")
        for name in ("accel_models", "gyro_models", "mountings"):
            unknown = sorted(set(getattr(self, name)) - set(UNITS))
            if unknown:
                raise SimulationError(f"{name} names unknown units {unknown}")
        no_gyro = sorted(set(self.gyro_models) & set(self.accelerometer_only))
        if no_gyro:
            raise SimulationError(f"gyro_models names units without a gyroscope {no_gyro}")
        mountings: dict[str, FloatArray] = {}
        for unit, matrix in self.mountings.items():
            a = np.array(matrix, dtype=np.float64)
            if a.shape != (3, 3) or not np.all(np.isfinite(a)):
                raise SimulationError(f"mounting of {unit} must be a finite 3x3 matrix")
            if not np.allclose(a.T @ a, np.eye(3), atol=1e-9) or np.linalg.det(a) <= 0:
                raise SimulationError(
                    f"mounting of {unit} must be a rotation matrix (orthonormal, det +1)"
                )
            first = UNITS_OF_BODY[_body_of(unit)][0]
            if unit == first and not np.allclose(a, np.eye(3), atol=1e-12):
                raise SimulationError(
                    f"{unit} is the first unit of body {_body_of(unit)}: its frame is the body "
                    "frame, so its mounting must be the identity"
                )
            a.setflags(write=False)
            mountings[unit] = a
        object.__setattr__(self, "mountings", mountings)

    @property
    def n_samples(self) -> int:
        """Number of samples K."""
        return math.floor(self.duration_s * self.rate_hz + 1e-9)

    @property
    def encoder_step_rad(self) -> float:
        """Encoder resolution 2π / 2^bits, rad."""
        return 2.0 * math.pi / 2**self.encoder_bits

    def pendulum(self) -> DoublePendulum:
        """The mechanical model: two uniform rods with viscous joint friction."""
        rod = Rod.uniform(self.rod_length_m, self.rod_mass_kg)
        return DoublePendulum(
            rod1=rod,
            rod2=rod,
            gravity_m_s2=STANDARD_GRAVITY,
            damping_base_n_m_s=self.damping_base_n_m_s,
            damping_elbow_n_m_s=self.damping_elbow_n_m_s,
        )

    def has_gyro(self, unit: str) -> bool:
        """Whether ``unit`` carries a gyroscope."""
        return unit not in self.accelerometer_only

    def accel_model_of(self, unit: str) -> SensorErrorModel:
        """The accelerometer error model of ``unit`` (its own, else ``accel_model``)."""
        return self.accel_models.get(unit, self.accel_model)

    def gyro_model_of(self, unit: str) -> SensorErrorModel:
        """The gyroscope error model of ``unit`` (its own, else ``gyro_model``)."""
        return self.gyro_models.get(unit, self.gyro_model)

    def mounting_of(self, unit: str) -> FloatArray:
        """A_1n of ``unit``: its frame -> its body's first unit's frame, shape (3, 3)."""
        if unit in self.mountings:
            return self.mountings[unit]
        return np.eye(3)

    @property
    def ideal_calibration(self) -> bool:
        """Whether every unit has S = I, zero offset and the identity mounting.

        Otherwise the run's logs need a calibration (:func:`true_calibration`), and
        :func:`write_pendulum` writes it as ``calibration.truth.yaml``.
        """
        models = [self.accel_model_of(u) for u in UNITS]
        models += [self.gyro_model_of(u) for u in UNITS if self.has_gyro(u)]
        return all(
            np.array_equal(m.matrix, np.eye(3)) and not np.any(m.offset) for m in models
        ) and all(np.array_equal(self.mounting_of(u), np.eye(3)) for u in UNITS)

    def unit_offsets_m(self) -> dict[str, FloatArray]:
        """Position of each unit relative to its body's proximal joint, body frame, (3,)."""
        d1, d2 = self.unit_distances_m
        return {
            "imu0": np.array([0.0, -d1, 0.0]),
            "imu1": np.array([0.0, -d2, 0.0]),
            "imu2": np.array([0.0, -d1, 0.0]),
            "imu3": np.array([0.0, -d2, 0.0]),
        }

    def true_vectors_m(self) -> dict[str, dict[str, FloatArray]]:
        """The true u of eq. 47: from each unit to each of its joints, unit frame, (3,).

        For a unit mounted rotated (A_1n), u is expressed in its own frame: A_1nᵀ u_1.
        """
        offsets = self.unit_offsets_m()
        elbow_in_rod1 = np.array([0.0, -self.rod_length_m, 0.0])
        body_frame = {
            "base": {u: -offsets[u] for u in UNITS_OF_BODY["rod1"]},
            "elbow": {
                **{u: elbow_in_rod1 - offsets[u] for u in UNITS_OF_BODY["rod1"]},
                **{u: -offsets[u] for u in UNITS_OF_BODY["rod2"]},
            },
        }
        # Rounded to 1e-12 m so that 0.8 − 0.65 is written as 0.15, not 0.15000000000000002.
        return {
            joint: {
                u: self.mounting_of(u).T @ (np.round(v, 12) + 0.0)
                if u in self.mountings
                else np.round(v, 12) + 0.0
                for u, v in per_unit.items()
            }
            for joint, per_unit in body_frame.items()
        }

    def placement_offsets_m(self) -> dict[str, dict[str, FloatArray]]:
        """SPEC §5 ``offsets``: body -> further unit -> position rel. to the first unit."""
        offsets = self.unit_offsets_m()
        return {
            body: {units[1]: offsets[units[1]] - offsets[units[0]]}
            for body, units in UNITS_OF_BODY.items()
        }


@dataclass(frozen=True)
class PendulumTruth:
    """Exact motion of the simulated pendulum at the sample times.

    Attributes
    ----------
    t_ns
        Sample times, (K,), int64 ns (the logs' stamps).
    joint_angles_rad
        ``base`` (rod 1 w.r.t. ground) and ``elbow`` (rod 2 w.r.t. rod 1), right-handed
        about z, (K,) rad — SPEC §2 meaning, unquantised.
    positions_m, velocities_m_s
        Unit -> position (m) and velocity (m/s) in the reference frame n, (K, 3).
    orientations
        Body -> body-to-reference quaternion (w, x, y, z), (K, 4).
    vectors_m
        Joint -> unit -> true u from the unit to the joint, unit frame, (3,) m.
    absolute_angles_rad, rates_rad_s, angular_accelerations_rad_s2
        Body -> absolute angle (rad), rate (rad/s) and angular acceleration (rad/s²)
        about z, (K,).
    accelerations_m_s2
        Unit -> acceleration in n, (K, 3) m/s².
    specific_force_m_s2
        Unit -> true specific force Rᵀ(a − g) in the unit frame, (K, 3) m/s².
    angular_rate_rad_s
        Unit -> true angular rate in the unit frame, (K, 3) rad/s.
    joint_positions_m
        Joint -> position of the joint centre in n, (K, 3) m.
    offsets_m
        Body -> further unit -> placement relative to the body's first unit, (3,) m.
    energy_j
        Mechanical energy (zero at hanging rest), (K,) J.
    torque_base_n_m
        Drive torque on rod 1, (K,) N·m.
    """

    t_ns: IntArray
    joint_angles_rad: dict[str, FloatArray]
    positions_m: dict[str, FloatArray]
    velocities_m_s: dict[str, FloatArray]
    orientations: dict[str, FloatArray]
    vectors_m: dict[str, dict[str, FloatArray]]
    absolute_angles_rad: dict[str, FloatArray] = field(default_factory=dict)
    rates_rad_s: dict[str, FloatArray] = field(default_factory=dict)
    angular_accelerations_rad_s2: dict[str, FloatArray] = field(default_factory=dict)
    accelerations_m_s2: dict[str, FloatArray] = field(default_factory=dict)
    specific_force_m_s2: dict[str, FloatArray] = field(default_factory=dict)
    angular_rate_rad_s: dict[str, FloatArray] = field(default_factory=dict)
    joint_positions_m: dict[str, FloatArray] = field(default_factory=dict)
    offsets_m: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    energy_j: FloatArray = field(default_factory=lambda: np.zeros(0))
    torque_base_n_m: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class PendulumRun:
    """A simulated run: logs, encoder reference, truth and the mechanism file's mapping.

    Attributes
    ----------
    config
        What was simulated.
    logs
        ``imu0`` .. ``imu3`` -> corrupted sensor output (m/s², rad/s).
    reference
        Encoder angles quantised to 2π / 2^bits (SPEC §2).
    truth
        The exact motion.
    mechanism
        The ``imucal.mechanism/1`` mapping (SPEC §5) with vectors = truth + N(0, σ²).
    initial_vector_errors_m
        Joint -> unit -> mechanism vector minus true vector, (3,) m.
    notes
        Human-readable remarks (e.g. sensor saturation).
    """

    config: PendulumConfig
    logs: dict[str, ImuLog]
    reference: JointAngles
    truth: PendulumTruth
    mechanism: dict[str, Any]
    initial_vector_errors_m: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def initial_vector_error_sum_m(self) -> float:
        """Sum over joints and units of |u_initial − u_true| (Euclidean), m (paper Fig. 11)."""
        return float(
            sum(
                np.linalg.norm(e)
                for per_unit in self.initial_vector_errors_m.values()
                for e in per_unit.values()
            )
        )


def drive_torque(
    config: PendulumConfig, model: DoublePendulum
) -> Callable[[float, float, float, float, float], float]:
    """The base torque τ(t, θ₁, θ₂, θ̇₁, θ̇₂) (N·m) of ``config``'s drive (t in s)."""
    drive = config.drive
    if drive is None:
        return lambda t, th1, th2, w1, w2: 0.0
    start = config.rest_s
    end = start + drive.duration_s

    def torque(t: float, th1: float, th2: float, w1: float, w2: float) -> float:
        if t <= start or t >= end + drive.ramp_s:
            return 0.0
        s = t - start
        kick = 0.0
        if s < drive.kick_s:
            kick = drive.kick_torque_n_m * math.sin(math.pi * s / drive.kick_s) ** 4
        envelope = _smoothstep(s / drive.ramp_s) * (1.0 - _smoothstep((t - end) / drive.ramp_s))
        target = model.static_energy_j(drive.amplitude_rad(s))
        error = target - model.energy_scalar_j(th1, th2, w1, w2)
        push = math.tanh(error / drive.energy_scale_j) * math.tanh(w1 / drive.rate_scale_rad_s)
        return kick + drive.max_torque_n_m * envelope * push

    return torque


@dataclass(frozen=True)
class JointMotion:
    """The integrated motion of both rods at the sample times.

    Attributes
    ----------
    theta
        (K, 2) absolute angles θ₁, θ₂ of rod 1 and rod 2 about z from hanging, rad.
    rate
        (K, 2) their rates, rad/s.
    accel
        (K, 2) their angular accelerations from the equations of motion, rad/s².
    torque
        (K,) drive torque on rod 1, N·m.
    """

    theta: FloatArray
    rate: FloatArray
    accel: FloatArray
    torque: FloatArray


def integrate_motion(config: PendulumConfig, t_s: FloatArray) -> JointMotion:
    """Integrate the equations of motion and evaluate them at ``t_s`` (s), shape (K,)."""
    model = config.pendulum()
    torque = drive_torque(config, model)

    def rhs(t: float, y: FloatArray) -> list[float]:
        th1, th2, w1, w2 = float(y[0]), float(y[1]), float(y[2]), float(y[3])
        tau = torque(t, th1, th2, w1, w2)
        acc1, acc2 = model.angular_accelerations_scalar(th1, th2, w1, w2, tau)
        return [w1, w2, acc1, acc2]

    y0 = np.array([*config.initial_angles_rad, *config.initial_rates_rad_s], dtype=np.float64)
    solution = solve_ivp(
        rhs,
        (float(t_s[0]), float(t_s[-1])),
        y0,
        method="DOP853",
        t_eval=t_s,
        rtol=1e-10,
        atol=1e-12,
        max_step=0.05,
    )
    if not solution.success:
        raise SimulationError(f"integration of the pendulum failed: {solution.message}")
    y = solution.y.T
    theta, rate = y[:, :2].copy(), y[:, 2:].copy()
    tau = np.array(
        [torque(float(t), *map(float, row)) for t, row in zip(t_s, y, strict=True)],
        dtype=np.float64,
    )
    acc1, acc2 = model.angular_accelerations(theta[:, 0], theta[:, 1], rate[:, 0], rate[:, 1], tau)
    return JointMotion(theta=theta, rate=rate, accel=np.column_stack([acc1, acc2]), torque=tau)


def _rotate(theta: FloatArray, v: FloatArray) -> FloatArray:
    """R_z(θ) @ v for θ (K,) and v (3,) or (K, 3): (K, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.broadcast_to(v, (theta.shape[0], 3))
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _rotate_back(theta: FloatArray, v: FloatArray) -> FloatArray:
    """R_z(θ)ᵀ @ v for θ (K,) and v (K, 3): (K, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _z_cross(v: FloatArray) -> FloatArray:
    """ẑ × v for v (K, 3)."""
    return np.column_stack([-v[:, 1], v[:, 0], np.zeros(v.shape[0])])


def kinematics(config: PendulumConfig, t_ns: IntArray, motion: JointMotion) -> PendulumTruth:
    """Unit positions, velocities, accelerations and sensor truth from the joint motion."""
    k = t_ns.shape[0]
    offsets = config.unit_offsets_m()
    body_index = {"rod1": 0, "rod2": 1}
    theta = {b: motion.theta[:, i] for b, i in body_index.items()}
    rate = {b: motion.rate[:, i] for b, i in body_index.items()}
    accel = {b: motion.accel[:, i] for b, i in body_index.items()}
    elbow_body = np.array([0.0, -config.rod_length_m, 0.0])
    # Proximal joint of each body: position, velocity, acceleration in n.
    rho_elbow = _rotate(theta["rod1"], elbow_body)
    joint_pos = {"rod1": np.zeros((k, 3)), "rod2": rho_elbow}
    joint_vel = {"rod1": np.zeros((k, 3)), "rod2": rate["rod1"][:, None] * _z_cross(rho_elbow)}
    joint_acc = {
        "rod1": np.zeros((k, 3)),
        "rod2": accel["rod1"][:, None] * _z_cross(rho_elbow)
        + rate["rod1"][:, None] ** 2 * _z_cross(_z_cross(rho_elbow)),
    }
    positions: dict[str, FloatArray] = {}
    velocities: dict[str, FloatArray] = {}
    accelerations: dict[str, FloatArray] = {}
    specific_force: dict[str, FloatArray] = {}
    angular_rate: dict[str, FloatArray] = {}
    for body, units in UNITS_OF_BODY.items():
        th, w, dw = theta[body], rate[body][:, None], accel[body][:, None]
        for unit in units:
            rho = _rotate(th, offsets[unit])
            positions[unit] = joint_pos[body] + rho
            velocities[unit] = joint_vel[body] + w * _z_cross(rho)
            accelerations[unit] = (
                joint_acc[body] + dw * _z_cross(rho) + w**2 * _z_cross(_z_cross(rho))
            )
            # In the body (first unit's) frame, then in the unit's own: f_n = A_1nᵀ f_1.
            f_body = _rotate_back(th, accelerations[unit] - GRAVITY_N)
            w_body = np.column_stack([np.zeros(k), np.zeros(k), rate[body]])
            if unit in config.mountings:
                mounting = config.mountings[unit]
                f_body, w_body = f_body @ mounting, w_body @ mounting
            specific_force[unit] = f_body
            angular_rate[unit] = w_body
    orientations = {
        b: np.column_stack([np.cos(theta[b] / 2), np.zeros(k), np.zeros(k), np.sin(theta[b] / 2)])
        for b in BODIES
    }
    model = config.pendulum()
    energy = model.energy_j(theta["rod1"], theta["rod2"], rate["rod1"], rate["rod2"])
    return PendulumTruth(
        t_ns=t_ns,
        joint_angles_rad={"base": theta["rod1"].copy(), "elbow": theta["rod2"] - theta["rod1"]},
        positions_m=positions,
        velocities_m_s=velocities,
        orientations=orientations,
        vectors_m=config.true_vectors_m(),
        absolute_angles_rad={b: theta[b].copy() for b in BODIES},
        rates_rad_s={b: rate[b].copy() for b in BODIES},
        angular_accelerations_rad_s2={b: accel[b].copy() for b in BODIES},
        accelerations_m_s2=accelerations,
        specific_force_m_s2=specific_force,
        angular_rate_rad_s=angular_rate,
        joint_positions_m={"base": joint_pos["rod1"], "elbow": joint_pos["rod2"]},
        offsets_m=config.placement_offsets_m(),
        energy_j=energy,
        torque_base_n_m=motion.torque,
    )


def _body_of(unit: str) -> str:
    return next(b for b, units in UNITS_OF_BODY.items() if unit in units)


def _saturation_notes(config: PendulumConfig, truth: PendulumTruth) -> list[str]:
    notes = []
    for unit in UNITS:
        checks = [
            ("accelerometer", config.accel_model_of(unit), truth.specific_force_m_s2[unit], "m/s^2")
        ]
        if config.has_gyro(unit):
            checks.append(
                ("gyroscope", config.gyro_model_of(unit), truth.angular_rate_rad_s[unit], "rad/s")
            )
        for sensor, model, values, unit_name in checks:
            if model.full_scale is None:
                continue
            # The noise-free output S @ true + offset against the output range.
            output = values @ model.matrix.T + model.offset
            over = np.abs(output) > model.full_scale
            if np.any(over):
                notes.append(
                    f"{unit} {sensor}: noise-free output reaches {np.max(np.abs(output)):.3f} "
                    f"{unit_name}, beyond full scale {model.full_scale:.3f}, on "
                    f"{np.mean(np.any(over, axis=1)):.2%} of the samples (clipped)"
                )
    return notes


def _mechanism(
    config: PendulumConfig, rng: np.random.Generator
) -> tuple[dict[str, Any], dict[str, dict[str, FloatArray]]]:
    true_vectors = config.true_vectors_m()
    vectors: dict[str, dict[str, list[float]]] = {}
    errors: dict[str, dict[str, FloatArray]] = {}
    for joint in JOINTS:
        vectors[joint], errors[joint] = {}, {}
        for unit, truth in true_vectors[joint].items():
            noisy = np.round(truth + config.u_error_sigma_m * rng.standard_normal(3), 6)
            vectors[joint][unit] = [float(x) for x in noisy]
            errors[joint][unit] = np.round(noisy - truth, 12)
    offsets = config.placement_offsets_m()
    mechanism: dict[str, Any] = {
        "schema": MECHANISM_SCHEMA,
        "gravity": GRAVITY_N.tolist(),
        "bodies": {
            body: {
                "units": list(units),
                "offsets": {u: offsets[body][u].tolist() for u in units[1:]},
            }
            for body, units in UNITS_OF_BODY.items()
        },
        "joints": {
            "base": {
                "type": "revolute",
                "parent": "ground",
                "child": "rod1",
                "axis": [0.0, 0.0, 1.0],
                "vectors": vectors["base"],
            },
            "elbow": {
                "type": "revolute",
                "parent": "rod1",
                "child": "rod2",
                "axis": [0.0, 0.0, 1.0],
                "vectors": vectors["elbow"],
            },
        },
        "logs": {u: f"run/{u}.csv" for u in UNITS},
        "reference": "run/encoders.csv",
        "noise": "noise/",
    }
    if not config.ideal_calibration:
        mechanism["calibration"] = CALIBRATION_TRUTH
    return mechanism, errors


def true_calibration(config: PendulumConfig) -> CalibrationFile:
    """The run's calibration truth in ``imucal.calibration/1`` form (SPEC §4).

    Per unit and sensor ``bias = offset`` and ``matrix = inv(S)`` of its error model
    (so ``matrix @ (raw - bias)`` is the true value plus noise and bias drift, in the
    unit's frame); per body one alignment, A_1n of the second unit to the first.
    """
    units: dict[str, UnitCalibration] = {}
    for unit in UNITS:
        accel = config.accel_model_of(unit)
        gyro = config.gyro_model_of(unit) if config.has_gyro(unit) else None
        units[unit] = UnitCalibration(
            accelerometer=SensorCorrection(
                bias=accel.calibration_bias, matrix=accel.calibration_matrix, raw_unit="m/s^2"
            ),
            gyroscope=None
            if gyro is None
            else SensorCorrection(
                bias=gyro.calibration_bias, matrix=gyro.calibration_matrix, raw_unit="rad/s"
            ),
        )
    alignments = [
        Alignment(body=body, reference=first, unit=second, matrix=config.mounting_of(second))
        for body, (first, second) in UNITS_OF_BODY.items()
    ]
    return CalibrationFile(
        units=units,
        alignments=alignments,
        extra={
            "truth": True,
            "gravity_m_s2": STANDARD_GRAVITY,
            "simulation": {
                "kind": "pendulum",
                "seed": config.seed,
                "sensors_from": list(config.sensor_sources),
                "note": "truth bias = offset, matrix = inv(S) of raw = S @ (true + noise) "
                "+ offset; the Gauss-Markov and random-walk bias drift comes on top",
            },
        },
    )


def sensors_from_calibration(
    config: PendulumConfig, calibration: CalibrationFile, *, source: Path | None = None
) -> PendulumConfig:
    """``config`` with the sensors and mountings of a calibration truth file.

    Each unit the file names gets an accelerometer (and, if the file has one and the
    unit carries a gyroscope, a gyroscope) error model with S = inv(matrix) and
    offset = bias; its noise is that of the file's sensor class
    (``simulation.preset`` of a ``imucal simulate multipos`` truth: ``adxl335`` or
    ``tactical``), else of ``config.accel_model`` / ``gyro_model``. Each alignment
    between the two units of a pendulum body becomes the second unit's mounting A_1n
    (inverted when the file gives it the other way round). Units the file does not name
    keep their models.

    Parameters
    ----------
    config
        The configuration to extend.
    calibration
        An ``imucal.calibration/1`` truth (raw units m/s² and rad/s).
    source
        The file it came from (for messages and ``sensor_sources``).

    Raises
    ------
    InputError
        A unit that is not a pendulum unit, raw ADC counts, an alignment between units
        of different bodies, or a unit given twice.
    """
    accel_base, gyro_base = config.accel_model, config.gyro_model
    simulation = calibration.extra.get("simulation")
    sensor_class = simulation.get("preset") if isinstance(simulation, dict) else None
    if sensor_class is not None:
        if sensor_class not in SENSOR_CLASSES:
            raise InputError(
                f"unknown sensor class {sensor_class!r}; expected one of {sorted(SENSOR_CLASSES)}",
                key="simulation.preset",
                path=source,
            )
        accel_name, gyro_name = SENSOR_CLASSES[sensor_class]
        accel_base, gyro_base = preset(accel_name), preset(gyro_name)  # type: ignore[arg-type]
    accel_models = dict(config.accel_models)
    gyro_models = dict(config.gyro_models)
    mountings = dict(config.mountings)
    for unit, entry in calibration.units.items():
        if unit not in UNITS:
            raise InputError(
                f"unit {unit!r} is not a pendulum unit (expected some of {list(UNITS)})",
                key=f"units.{unit}",
                path=source,
            )
        if unit in accel_models or unit in gyro_models:
            raise InputError(f"unit {unit!r} has sensors already", key=f"units.{unit}", path=source)
        for kind, correction, base, si, models in (
            ("accelerometer", entry.accelerometer, accel_base, "m/s^2", accel_models),
            ("gyroscope", entry.gyroscope, gyro_base, "rad/s", gyro_models),
        ):
            if correction is None or (kind == "gyroscope" and not config.has_gyro(unit)):
                continue
            if correction.raw_unit not in (None, si):
                raise InputError(
                    f"raw unit {correction.raw_unit!r}: the pendulum simulates {si} outputs "
                    "only (simulate the calibration run without --adc-bits)",
                    key=f"units.{unit}.{kind}.raw_unit",
                    path=source,
                )
            models[unit] = base.with_(
                matrix=np.linalg.inv(correction.matrix), offset=correction.bias.copy()
            )
    for i, alignment in enumerate(calibration.alignments):
        pair = (alignment.reference, alignment.unit)
        body = next((b for b, units in UNITS_OF_BODY.items() if set(pair) == set(units)), None)
        if body is None:
            raise InputError(
                f"alignment of {alignment.unit!r} to {alignment.reference!r}: the two units of "
                f"a pendulum body are expected ({UNITS_OF_BODY})",
                key=f"alignments[{i}]",
                path=source,
            )
        first, second = UNITS_OF_BODY[body]
        matrix = np.asarray(alignment.matrix, dtype=np.float64)
        mountings[second] = matrix if alignment.reference == first else matrix.T
    sources = config.sensor_sources + ((str(source),) if source is not None else ())
    return replace(
        config,
        accel_models=accel_models,
        gyro_models=gyro_models,
        mountings=mountings,
        sensor_sources=sources,
    )


def config_with_sensors_from(config: PendulumConfig, paths: Sequence[Path]) -> PendulumConfig:
    """``config`` with the sensors of each ``imucal.calibration/1`` truth file in ``paths``.

    See :func:`sensors_from_calibration`; a unit named in two files is an error.
    """
    for path in paths:
        config = sensors_from_calibration(config, read_calibration(Path(path)), source=Path(path))
    return config


def simulate_pendulum(config: PendulumConfig) -> PendulumRun:
    """Simulate the pendulum run described by ``config`` (deterministic for its seed).

    Returns
    -------
    PendulumRun
        Logs of ``imu0`` .. ``imu3``, 12-bit (``encoder_bits``) encoder reference, exact
        truth, and the mechanism mapping whose vectors carry N(0, u_error_sigma_m²) errors.

    Raises
    ------
    SimulationError
        If the integration fails.
    """
    k = np.arange(config.n_samples, dtype=np.int64)
    t_s = k / config.rate_hz
    t_ns = config.start_ns + np.round(k * (1e9 / config.rate_hz)).astype(np.int64)
    motion = integrate_motion(config, t_s)
    truth = kinematics(config, t_ns, motion)

    streams = np.random.SeedSequence(config.seed).spawn(1 + len(UNITS))
    mechanism, errors = _mechanism(config, np.random.default_rng(streams[0]))
    logs: dict[str, ImuLog] = {}
    for unit, stream in zip(UNITS, streams[1:], strict=True):
        rng = np.random.default_rng(stream)
        accel_model = config.accel_model_of(unit)
        accel_state = initial_state(accel_model, rng)
        accel, _ = corrupt(
            accel_model, truth.specific_force_m_s2[unit], config.rate_hz, rng, accel_state
        )
        gyro = None
        if config.has_gyro(unit):
            gyro_model = config.gyro_model_of(unit)
            gyro_state = initial_state(gyro_model, rng)
            gyro, _ = corrupt(
                gyro_model, truth.angular_rate_rad_s[unit], config.rate_hz, rng, gyro_state
            )
        logs[unit] = ImuLog(unit=unit, t_ns=t_ns, accel=accel, gyro=gyro)

    step = config.encoder_step_rad
    reference = JointAngles(
        t_ns=t_ns,
        angles_rad={j: np.round(a / step) * step for j, a in truth.joint_angles_rad.items()},
    )
    return PendulumRun(
        config=config,
        logs=logs,
        reference=reference,
        truth=truth,
        mechanism=mechanism,
        initial_vector_errors_m=errors,
        notes=tuple(_saturation_notes(config, truth)),
    )


# --------------------------------------------------------------------------- files


def truth_columns(truth: PendulumTruth) -> tuple[list[str], FloatArray]:
    """Column names and values (K, C) of ``truth.csv`` after the timestamp column.

    The names are those of SPEC §6 ``states.csv``: ``<joint>.angle [rad]``, per unit
    ``<unit>.r_x [m]`` .. ``<unit>.v_z [m s^-1]``, per body ``<body>.q_w`` .. ``q_z``, per
    joint and unit ``<joint>.<unit>.u_x [m]`` .. ``u_z`` (the true, constant vectors).
    """
    names: list[str] = []
    blocks: list[FloatArray] = []
    for joint, angle in truth.joint_angles_rad.items():
        names.append(f"{joint}.angle [rad]")
        blocks.append(angle[:, None])
    for unit in truth.positions_m:
        names += [f"{unit}.r_{a} [m]" for a in "xyz"]
        names += [f"{unit}.v_{a} [m s^-1]" for a in "xyz"]
        blocks += [truth.positions_m[unit], truth.velocities_m_s[unit]]
    for body, quat in truth.orientations.items():
        names += [f"{body}.q_{a}" for a in "wxyz"]
        blocks.append(quat)
    k = truth.t_ns.shape[0]
    for joint, per_unit in truth.vectors_m.items():
        for unit, u in per_unit.items():
            names += [f"{joint}.{unit}.u_{a} [m]" for a in "xyz"]
            blocks.append(np.broadcast_to(u, (k, 3)))
    return names, np.hstack(blocks)


def _write_truth_csv(path: Path, truth: PendulumTruth, *, force: bool) -> None:
    names, values = truth_columns(truth)
    fmt = ",".join(["%.10g"] * values.shape[1])
    with (
        atomic_path(path, force=force) as tmp,
        (
            gzip.open(tmp, "wt", encoding="utf-8", newline="\n")
            if path.name.endswith(".gz")
            else tmp.open("w", encoding="utf-8", newline="\n")
        ) as handle,
    ):
        handle.write(",".join(["#timestamp [ns]", *names]) + "\n")
        chunk = 20_000
        for start in range(0, values.shape[0], chunk):
            stamps = truth.t_ns[start : start + chunk].tolist()
            rows = values[start : start + chunk]
            handle.write(
                "".join(
                    f"{t}," + fmt % tuple(row) + "\n"
                    for t, row in zip(stamps, rows.tolist(), strict=True)
                )
            )


def _model_yaml(model: SensorErrorModel) -> dict[str, Any]:
    return {
        "white_noise_density": model.white_noise_density,
        "random_walk": model.random_walk,
        "gauss_markov": {
            "sigma": model.gm_sigma,
            "tau_c": [float(x) if math.isfinite(x) else None for x in model.gm_tau_c],
        },
        "turn_on_bias": model.turn_on_bias,
        "matrix": model.matrix,
        "offset": model.offset,
        "lsb": model.lsb,
        "full_scale": model.full_scale,
        "calibration": {"bias": model.calibration_bias, "matrix": model.calibration_matrix},
    }


def truth_yaml(run: PendulumRun) -> dict[str, Any]:
    """The ``imucal.pendulum-truth/1`` mapping of ``truth.yaml``."""
    config, truth = run.config, run.truth
    model = config.pendulum()
    drive = config.drive
    sensors: dict[str, Any] = {}
    for unit in UNITS:
        entry: dict[str, Any] = {
            "body": _body_of(unit),
            "mounting": config.mounting_of(unit),
            "accelerometer": _model_yaml(config.accel_model_of(unit)),
        }
        entry["gyroscope"] = (
            _model_yaml(config.gyro_model_of(unit)) if config.has_gyro(unit) else None
        )
        sensors[unit] = entry
    motion = {
        "max_abs_joint_angle_deg": {
            j: float(np.degrees(np.max(np.abs(a)))) for j, a in truth.joint_angles_rad.items()
        },
        "max_abs_body_angle_deg": {
            b: float(np.degrees(np.max(np.abs(a)))) for b, a in truth.absolute_angles_rad.items()
        },
        "max_abs_rate_deg_s": {
            b: float(np.degrees(np.max(np.abs(w)))) for b, w in truth.rates_rad_s.items()
        },
        "max_specific_force_m_s2": {
            u: float(np.max(np.linalg.norm(f, axis=1)))
            for u, f in truth.specific_force_m_s2.items()
        },
        "max_energy_j": float(np.max(truth.energy_j)),
        "final_energy_j": float(truth.energy_j[-1]),
    }
    errors = run.initial_vector_errors_m
    return {
        "schema": TRUTH_SCHEMA,
        "seed": config.seed,
        "samples": config.n_samples,
        "rate_hz": config.rate_hz,
        "duration_s": config.duration_s,
        "rest_s": config.rest_s,
        "start_ns": config.start_ns,
        "gravity": GRAVITY_N,
        "vectors": truth.vectors_m,
        "offsets": truth.offsets_m,
        "alignments": {
            body: {units[1]: config.mounting_of(units[1])} for body, units in UNITS_OF_BODY.items()
        },
        "initial_vector_errors": errors,
        "initial_vector_error": {
            "sigma_m": config.u_error_sigma_m,
            "norm_sum_m": run.initial_vector_error_sum_m,
            "abs_sum_m": float(sum(np.sum(np.abs(e)) for d in errors.values() for e in d.values())),
        },
        "geometry": {
            "rod_length_m": config.rod_length_m,
            "unit_distances_m": list(config.unit_distances_m),
            "rods": {
                name: {
                    "length_m": rod.length_m,
                    "mass_kg": rod.mass_kg,
                    "com_m": rod.com_m,
                    "inertia_kg_m2": rod.inertia_kg_m2,
                }
                for name, rod in (("rod1", model.rod1), ("rod2", model.rod2))
            },
            "damping_n_m_s": {
                "base": model.damping_base_n_m_s,
                "elbow": model.damping_elbow_n_m_s,
            },
            "small_angle_frequencies_hz": model.small_angle_frequencies_hz(),
        },
        "drive": None
        if drive is None
        else {
            "start_s": config.rest_s,
            "end_s": config.rest_s + drive.duration_s,
            "waypoints_s_deg": [list(p) for p in drive.waypoints],
            "max_torque_n_m": drive.max_torque_n_m,
            "energy_scale_j": drive.energy_scale_j,
            "rate_scale_rad_s": drive.rate_scale_rad_s,
            "kick_torque_n_m": drive.kick_torque_n_m,
            "kick_s": drive.kick_s,
            "ramp_s": drive.ramp_s,
        },
        "encoders": {"bits": config.encoder_bits, "step_rad": config.encoder_step_rad},
        "sensors": sensors,
        "sensors_from": list(config.sensor_sources),
        "calibration": None if config.ideal_calibration else CALIBRATION_TRUTH,
        "motion": motion,
        "notes": list(run.notes),
    }


def _axis_noise(model: SensorErrorModel, axis: int) -> AxisNoise:
    sigma, tau_c = float(model.gm_sigma[axis]), float(model.gm_tau_c[axis])
    has_gm = sigma > 0 and math.isfinite(tau_c)
    absent = {"bias_instability": "the simulated bias is a Gauss-Markov process"}
    if not has_gm:
        absent["gauss_markov"] = "no Gauss-Markov bias simulated"
    return AxisNoise(
        white_noise_density=float(model.white_noise_density[axis]),
        bias_instability=None,
        random_walk=float(model.random_walk[axis]),
        gauss_markov=GaussMarkov.from_tau(sigma, tau_c) if has_gm else None,
        absent=absent,
    )


def noise_truth(config: PendulumConfig, unit: str) -> UnitNoise:
    """The simulated noise of ``unit`` in ``imucal.noise/1`` terms (continuous-time)."""
    gyro = None
    if config.has_gyro(unit):
        gyro = {a: _axis_noise(config.gyro_model_of(unit), i) for i, a in enumerate("xyz")}
    accel = config.accel_model_of(unit)
    return UnitNoise(
        unit=unit,
        gyroscope=gyro,
        accelerometer={a: _axis_noise(accel, i) for i, a in enumerate("xyz")},
        source={
            "simulated": "imucal simulate pendulum (true parameters)",
            "rate_hz": config.rate_hz,
            "seed": config.seed,
        },
    )


def pendulum_outputs(
    out_dir: Path, *, compress: bool = False, calibration: bool = False
) -> list[Path]:
    """The files :func:`write_pendulum` writes under ``out_dir``.

    ``calibration``: include ``calibration.truth.yaml`` (written when the run's
    sensors are not ideal, see :attr:`PendulumConfig.ideal_calibration`).
    """
    out_dir = Path(out_dir)
    csv = ".csv.gz" if compress else ".csv"
    return [
        *(out_dir / "run" / f"{u}{csv}" for u in UNITS),
        out_dir / "run" / f"encoders{csv}",
        *(out_dir / "noise" / f"{u}.yaml" for u in UNITS),
        out_dir / f"truth{csv}",
        out_dir / "truth.yaml",
        *((out_dir / CALIBRATION_TRUTH,) if calibration else ()),
        out_dir / "mechanism.yaml",
    ]


def write_pendulum(
    run: PendulumRun, out_dir: Path, *, force: bool = False, compress: bool = False
) -> None:
    """Write a run: ``mechanism.yaml``, ``run/imu0..3.csv``, ``run/encoders.csv``,
    ``noise/imu0..3.yaml`` (the true noise, ``imucal.noise/1``), ``truth.yaml`` and
    ``truth.csv`` under ``out_dir``, and ``calibration.truth.yaml`` (the true
    calibration, :func:`true_calibration`, named by ``mechanism.yaml``) when the sensors
    are not ideal.

    Every file is written atomically; ``mechanism.yaml`` comes last, so a directory that
    has one is complete.

    Parameters
    ----------
    run
        The simulated run.
    out_dir
        Output directory (created if needed).
    force
        Overwrite existing outputs.
    compress
        Write the CSV files gzip-compressed (``.csv.gz``); ``mechanism.yaml`` then names
        those.

    Raises
    ------
    OutputExistsError
        If any of the outputs exists and ``force`` is false (nothing is written then).
    """
    out_dir = Path(out_dir)
    with_calibration = not run.config.ideal_calibration
    for path in pendulum_outputs(out_dir, compress=compress, calibration=with_calibration):
        check_writable(path, force=force)
    csv = ".csv.gz" if compress else ".csv"
    mechanism = dict(run.mechanism)
    mechanism["logs"] = {u: f"run/{u}{csv}" for u in run.logs}
    mechanism["reference"] = f"run/encoders{csv}"
    for unit, log in run.logs.items():
        write_log(out_dir / "run" / f"{unit}{csv}", log, force=force)
    write_reference(out_dir / "run" / f"encoders{csv}", run.reference, force=force)
    for unit in UNITS:
        write_noise(
            out_dir / "noise" / f"{unit}.yaml",
            noise_truth(run.config, unit),
            header="True noise parameters of a simulated unit (imucal simulate pendulum).",
            force=force,
        )
    _write_truth_csv(out_dir / f"truth{csv}", run.truth, force=force)
    write_yaml(
        out_dir / "truth.yaml",
        truth_yaml(run),
        force=force,
        header="Truth of a simulated 2-DoF pendulum run (imucal simulate pendulum).\n"
        "Units: m, s, rad, kg; vectors u from unit to joint in the unit frame.",
    )
    if with_calibration:
        write_calibration(
            out_dir / CALIBRATION_TRUTH,
            true_calibration(run.config),
            force=force,
            header="True calibration of a simulated pendulum run (imucal simulate pendulum).\n"
            "calibrated = matrix @ (raw - bias) with bias = offset, matrix = inv(S);\n"
            "alignments: A_1n maps unit n's frame to its body's first unit's frame.",
        )
    write_yaml(
        out_dir / "mechanism.yaml",
        mechanism,
        force=force,
        header=f"Simulated 2-DoF pendulum (seed {run.config.seed}); joint vectors carry an "
        f"initial error of {run.config.u_error_sigma_m} m (1 sigma per component).\n"
        "The true vectors are in truth.yaml.",
    )

"""The simulated 2-DoF pendulum's description and results: constants, the drive profile,
:class:`PendulumConfig` (what is simulated), :class:`PendulumTruth` (the exact motion)
and :class:`PendulumRun` (what a simulation returns). See :mod:`imucal.simulate.pendulum`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.constants import STANDARD_GRAVITY
from imucal.errors import SimulationError
from imucal.io.logs import ImuLog
from imucal.io.reference import JointAngles
from imucal.sensors import (
    SensorErrorModel,
    preset,
)
from imucal.simulate.dynamics import DoublePendulum, Rod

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
            first = UNITS_OF_BODY[body_of_unit(unit)][0]
            if unit == first and not np.allclose(a, np.eye(3), atol=1e-12):
                raise SimulationError(
                    f"{unit} is the first unit of body {body_of_unit(unit)}: its frame is the body "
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


def body_of_unit(unit: str) -> str:
    """The rod (``rod1``, ``rod2``) that carries ``unit``."""
    return next(b for b, units in UNITS_OF_BODY.items() if unit in units)

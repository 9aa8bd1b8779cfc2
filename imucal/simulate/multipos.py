"""Multi-position calibration runs with known truth (``imucal simulate multipos``).

Two or more units sit rigidly on one body and share one clock. The body rests for
``initial_rest_s`` in its first pose (the initial rest Tinit of Tedaldi et al. 2014),
then turns through ``poses - 1`` further static poses, each held ``pose_s`` seconds.
Gravity directions of the poses are a Fibonacci lattice on the sphere (well spread), the
yaw about gravity is random, the order of the poses is random (so the moves are large
and every gyro axis turns). Moves are minimum-jerk rotations about a fixed body axis:
``R(t) = R_i exp(s(τ) φ_i)``, ``s = 10τ³ − 15τ⁴ + 6τ⁵``, so the body rate is
``ω_b = φ_i ṡ`` and the gyros see the moves.

Frames: navigation frame z up, gravity ``[0, 0, −g]``; the body frame is the first
unit's frame; unit n's frame is rotated by ``A_mn`` (``v_m = A_mn v_n``) and placed at a
lever arm from the body origin, about which the body turns (so further units feel
centripetal and tangential acceleration during moves).

Sensor errors follow :mod:`imucal.simulate.sensors` (raw = S @ (true + noise) + offset).
The accelerometer's S is chosen so that inv(S) has the canonical form the calibration
estimates (``T K`` with T unit upper-triangular: the calibrated frame is the unit's
frame); the gyroscope's S has scale and all six misalignments relative to that frame.
Calibration truth: bias = offset, matrix = inv(S). With ``adc_bits`` the outputs are
unsigned ADC counts (zero at mid-scale plus an offset, gain ``2^bits / (2·range)``,
clipped to ``[0, 2^bits − 1]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    write_calibration,
)
from imucal.constants import DEG, STANDARD_GRAVITY
from imucal.errors import SimulationError
from imucal.io.atomic import check_writable
from imucal.io.logs import ImuLog, write_log
from imucal.sensors import SensorErrorModel, preset
from imucal.simulate.sensors import corrupt, initial_state, scale_misalignment

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

Preset = Literal["adxl335", "tactical"]
PRESETS: dict[str, tuple[Any, Any]] = {
    "adxl335": ("adxl335", "ly510"),
    "tactical": ("tactical-accel", "tactical-gyro"),
}


@dataclass(frozen=True)
class MultiposConfig:
    """Parameters of a simulated multi-position run.

    Attributes
    ----------
    poses
        Number of static poses N, including the initial rest (≥ 2).
    units
        Unit names; the first is the body's reference unit (its frame is the body frame).
    body
        Body name written into the truth's alignments.
    rate_hz
        Sampling rate, Hz (common clock).
    initial_rest_s, pose_s, move_s
        Durations of the initial rest, of each further static pose and of each move, s.
    preset
        Sensor class: ``"adxl335"`` (ADXL335 accelerometer + LY510 gyro, the paper's
        hardware) or ``"tactical"``.
    adc_bits
        Output raw ADC counts of this resolution instead of SI units, or ``None``.
    full_errors
        Non-orthogonality (accelerometer) and misalignment (gyro) besides scale errors;
        ``False``: scale errors only.
    bias_drift
        Keep the preset's Gauss-Markov and random-walk biases (then the constant truth
        bias is only the mean bias); ``False``: white noise only besides the constant bias.
    scale_sigma
        1σ of the scale-factor errors (relative).
    misalignment_sigma_deg
        1σ of each non-orthogonality / misalignment angle, degrees.
    accel_offset_sigma_g, gyro_offset_sigma_deg_s
        1σ of the constant biases, g and °/s.
    lever_arm_m
        Distance of each further unit from the body origin, m.
    gravity_m_s2
        Magnitude of gravity, m/s².
    seed
        Random seed (same seed, same output).
    start_ns
        Timestamp of the first sample, ns.
    pose_up
        Optional gravity-opposite ("up") directions of the poses in the body frame,
        shape (poses, 3), instead of the shuffled Fibonacci lattice (for degenerate or
        hand-made pose sets).
    """

    poses: int = 24
    units: tuple[str, ...] = ("imu0", "imu1")
    body: str = "body"
    rate_hz: float = 100.0
    initial_rest_s: float = 30.0
    pose_s: float = 5.0
    move_s: float = 3.0
    preset: Preset = "adxl335"
    adc_bits: int | None = None
    full_errors: bool = True
    bias_drift: bool = False
    scale_sigma: float = 0.02
    misalignment_sigma_deg: float = 0.5
    accel_offset_sigma_g: float = 0.05
    gyro_offset_sigma_deg_s: float = 1.0
    lever_arm_m: float = 0.05
    gravity_m_s2: float = STANDARD_GRAVITY
    seed: int = 0
    start_ns: int = 1_700_000_000_000_000_000
    pose_up: FloatArray | None = None

    def validate(self) -> None:
        """Raise :class:`SimulationError` for parameters that cannot be simulated."""
        if self.poses < 2:
            raise SimulationError(f"poses must be at least 2, got {self.poses}")
        if len(self.units) < 1 or len(set(self.units)) != len(self.units):
            raise SimulationError(f"units must be distinct names, got {list(self.units)}")
        for name, value in (
            ("rate_hz", self.rate_hz),
            ("initial_rest_s", self.initial_rest_s),
            ("pose_s", self.pose_s),
            ("move_s", self.move_s),
            ("gravity_m_s2", self.gravity_m_s2),
        ):
            if not (math.isfinite(value) and value > 0):
                raise SimulationError(f"{name} must be positive, got {value}")
        if self.preset not in PRESETS:
            raise SimulationError(
                f"unknown preset {self.preset!r}; expected one of {list(PRESETS)}"
            )
        if self.pose_up is not None:
            up = np.asarray(self.pose_up, dtype=np.float64)
            if up.shape != (self.poses, 3) or np.any(np.linalg.norm(up, axis=1) == 0):
                raise SimulationError(
                    f"pose_up must be {self.poses} non-zero 3-vectors, got shape {up.shape}"
                )
        if self.adc_bits is not None and not 6 <= self.adc_bits <= 24:
            raise SimulationError(f"adc_bits must be within 6..24, got {self.adc_bits}")


@dataclass(frozen=True)
class PoseTruth:
    """One static pose of the simulation.

    Attributes
    ----------
    start_ns, end_ns
        First and last sample time of the rest, ns.
    orientation
        Shape (4,), body-to-navigation quaternion, scalar first (w, x, y, z).
    up_body
        Shape (3,), unit vector of the specific force at rest (−gravity direction) in the
        body (first unit's) frame.
    """

    start_ns: int
    end_ns: int
    orientation: FloatArray
    up_body: FloatArray


@dataclass(frozen=True)
class MultiposRun:
    """A simulated multi-position run: logs and truth."""

    config: MultiposConfig
    logs: dict[str, ImuLog]
    truth: CalibrationFile
    poses: list[PoseTruth]
    accel_models: dict[str, SensorErrorModel]
    gyro_models: dict[str, SensorErrorModel]
    lever_arms_m: dict[str, FloatArray] = field(default_factory=dict)


def fibonacci_sphere(n: int) -> FloatArray:
    """``n`` nearly uniformly spread unit vectors (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _minimum_jerk(tau: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """s(τ), ds/dτ, d²s/dτ² of the minimum-jerk profile on τ ∈ [0, 1]."""
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def _pose_orientations(
    n: int, rng: np.random.Generator, pose_up: FloatArray | None = None
) -> Rotation:
    """Body-to-navigation rotations of ``n`` poses with well-spread gravity directions."""
    spin = Rotation.random(random_state=rng)
    up = spin.apply(fibonacci_sphere(n))[rng.permutation(n)]
    if pose_up is not None:
        given = np.asarray(pose_up, dtype=np.float64)
        up = given / np.linalg.norm(given, axis=1, keepdims=True)
    z_nav = np.array([0.0, 0.0, 1.0])
    rotations = []
    for k in range(n):
        # R maps the body's up vector to navigation z; then a random yaw about z.
        align, _ = Rotation.align_vectors(z_nav[None, :], up[k][None, :])
        yaw = Rotation.from_rotvec(z_nav * rng.uniform(-math.pi, math.pi))
        rotations.append(yaw * align)
    return Rotation.concatenate(rotations)


def _accel_matrix(
    rng: np.random.Generator, scale_sigma: float, mis_sigma_rad: float, gain: float, full: bool
) -> FloatArray:
    """S of the accelerometer such that inv(S) = T K, T unit upper-triangular (canonical)."""
    k = np.diag(1.0 / (gain * (1.0 + scale_sigma * rng.standard_normal(3))))
    t = np.eye(3)
    if full:
        t[0, 1], t[0, 2], t[1, 2] = mis_sigma_rad * rng.standard_normal(3)
    matrix: FloatArray = np.asarray(np.linalg.inv(t @ k), dtype=np.float64)
    return matrix


_Z_NAV = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class _BodyMotion:
    """The body's motion over the whole run (T samples).

    Attributes
    ----------
    t_ns
        Sample times, shape (T,), ns.
    up_in_body
        −gravity in the body frame, shape (T, 3), m/s².
    omega_b
        Angular rate in the body frame, shape (T, 3), rad/s.
    alpha_b
        Angular acceleration in the body frame, shape (T, 3), rad/s².
    poses
        The static poses.
    """

    t_ns: IntArray
    up_in_body: FloatArray
    omega_b: FloatArray
    alpha_b: FloatArray
    poses: list[PoseTruth]


def _timeline(config: MultiposConfig) -> tuple[list[int], int, IntArray]:
    """Samples of each rest (pose 0's initial rest, then each further pose), of each
    move between poses, and the sample times (shape (T,), ns)."""
    rest_n = [round(config.initial_rest_s * config.rate_hz)] + [
        round(config.pose_s * config.rate_hz)
    ] * (config.poses - 1)
    move_n = round(config.move_s * config.rate_hz)
    total = sum(rest_n) + move_n * (config.poses - 1)
    k_all = np.arange(total)
    t_ns = config.start_ns + np.round(k_all * (1.0 / config.rate_hz) * 1e9).astype(np.int64)
    return rest_n, move_n, t_ns


def _body_motion(config: MultiposConfig, rng: np.random.Generator) -> _BodyMotion:
    """Rest at each pose, joined by minimum-jerk turns about a fixed axis: orientation,
    rate and angular acceleration of the body at every sample, and the poses."""
    dt = 1.0 / config.rate_hz
    n_poses = config.poses
    rest_n, move_n, t_ns = _timeline(config)
    total = t_ns.size
    orientations = _pose_orientations(n_poses, rng, config.pose_up)
    quat = np.zeros((total, 4))  # scipy order x, y, z, w
    omega_b = np.zeros((total, 3))
    alpha_b = np.zeros((total, 3))
    poses: list[PoseTruth] = []
    start = 0
    for i in range(n_poses):
        stop = start + rest_n[i]
        quat[start:stop] = orientations[i].as_quat()
        up_body = orientations[i].inv().apply(_Z_NAV)
        poses.append(
            PoseTruth(
                start_ns=int(t_ns[start]),
                end_ns=int(t_ns[stop - 1]),
                orientation=np.roll(orientations[i].as_quat(), 1),
                up_body=up_body,
            )
        )
        start = stop
        if i == n_poses - 1:
            break
        phi = (orientations[i].inv() * orientations[i + 1]).as_rotvec()
        tau = np.asarray((np.arange(move_n) + 1.0) / (move_n + 1.0), dtype=np.float64)
        prof, ds, dds = _minimum_jerk(tau)
        duration = (move_n + 1.0) * dt
        seg = slice(start, start + move_n)
        quat[seg] = (orientations[i] * Rotation.from_rotvec(prof[:, None] * phi)).as_quat()
        omega_b[seg] = (ds / duration)[:, None] * phi
        alpha_b[seg] = (dds / duration**2)[:, None] * phi
        start += move_n
    body_to_nav = Rotation.from_quat(quat)
    up_in_body = body_to_nav.inv().apply(np.tile(_Z_NAV * config.gravity_m_s2, (total, 1)))
    return _BodyMotion(t_ns, up_in_body, omega_b, alpha_b, poses)


def _base_models(config: MultiposConfig) -> tuple[SensorErrorModel, SensorErrorModel]:
    """The preset's accelerometer and gyro error models, without bias drift (Gauss-Markov,
    random walk) unless ``config.bias_drift``."""
    accel_name, gyro_name = PRESETS[config.preset]
    accel_base = preset(accel_name)
    gyro_base = preset(gyro_name)
    if not config.bias_drift:
        zero = np.zeros(3)
        accel_base = accel_base.with_(gm_sigma=zero, random_walk=zero)
        gyro_base = gyro_base.with_(gm_sigma=zero, random_walk=zero)
    return accel_base, gyro_base


def _placement(
    config: MultiposConfig, index: int, rng: np.random.Generator
) -> tuple[Rotation, FloatArray]:
    """Unit-to-body rotation and lever arm (shape (3,), m, body frame) of the unit at
    ``index``: the first unit is the body frame itself; the others are turned at random
    and sit ``config.lever_arm_m`` away in a random direction."""
    unit_to_body = Rotation.identity() if index == 0 else Rotation.random(random_state=rng)
    lever = np.zeros(3)
    if index > 0:
        direction = rng.standard_normal(3)
        lever = config.lever_arm_m * direction / np.linalg.norm(direction)
    return unit_to_body, lever


def _unit_models(
    config: MultiposConfig,
    bases: tuple[SensorErrorModel, SensorErrorModel],
    rng: np.random.Generator,
) -> tuple[SensorErrorModel, SensorErrorModel]:
    """One unit's accelerometer and gyro: random scale, misalignment and offset on top of
    the ``bases`` (in ADC counts, zero at mid-scale, with ``config.adc_bits``)."""
    accel_base, gyro_base = bases
    mis = config.misalignment_sigma_deg * DEG
    models = []
    for base, true_range, offset_sigma in (
        (accel_base, accel_base.full_scale, config.accel_offset_sigma_g * STANDARD_GRAVITY),
        (gyro_base, gyro_base.full_scale, config.gyro_offset_sigma_deg_s * DEG),
    ):
        assert true_range is not None
        gain = 1.0 if config.adc_bits is None else 2.0**config.adc_bits / (2.0 * true_range)
        if base is accel_base:
            s = _accel_matrix(rng, config.scale_sigma, mis, gain, config.full_errors)
        else:
            s = scale_misalignment(
                rng, config.scale_sigma, mis if config.full_errors else 0.0, gain=gain
            )
        offset = gain * offset_sigma * rng.standard_normal(3)
        if config.adc_bits is None:
            model = base.with_(matrix=s, offset=offset)
        else:
            mid = 2.0 ** (config.adc_bits - 1)
            model = base.with_(matrix=s, offset=offset + mid, lsb=1.0, full_scale=None)
        models.append(model)
    return models[0], models[1]


def _unit_log(
    config: MultiposConfig,
    unit: str,
    motion: _BodyMotion,
    placement: tuple[Rotation, FloatArray],
    models: tuple[SensorErrorModel, SensorErrorModel],
    rng: np.random.Generator,
) -> ImuLog:
    """The raw log of one unit: the body's motion at its lever arm (m) in its frame,
    through its accelerometer and gyro ``models`` (clipped to the ADC's range)."""
    unit_to_body, lever = placement
    accel_model, gyro_model = models
    omega_b, alpha_b = motion.omega_b, motion.alpha_b
    # Specific force and rate in the body frame at the unit, then in the unit frame.
    f_body = np.cross(alpha_b, lever) + np.cross(omega_b, np.cross(omega_b, lever))
    f_body = f_body + motion.up_in_body
    f_unit = unit_to_body.inv().apply(f_body)
    w_unit = unit_to_body.inv().apply(omega_b)
    # each sensor's initial state draws from rng before its corruption does
    accel_state = initial_state(accel_model, rng)
    accel_raw, _ = corrupt(accel_model, f_unit, config.rate_hz, rng, accel_state)
    gyro_state = initial_state(gyro_model, rng)
    gyro_raw, _ = corrupt(gyro_model, w_unit, config.rate_hz, rng, gyro_state)
    if config.adc_bits is not None:
        top = 2.0**config.adc_bits - 1.0
        accel_raw = np.clip(accel_raw, 0.0, top)
        gyro_raw = np.clip(gyro_raw, 0.0, top)
    return ImuLog(
        unit=unit,
        t_ns=motion.t_ns.copy(),
        accel=accel_raw,
        gyro=gyro_raw,
        accel_unit=_raw_units(config)[0],  # type: ignore[arg-type]
        gyro_unit=_raw_units(config)[1],  # type: ignore[arg-type]
        notes=("simulated multi-position run",),
    )


def _raw_units(config: MultiposConfig) -> tuple[str, str]:
    """Units of the raw accelerometer and gyro outputs: SI, or ADC counts."""
    if config.adc_bits is None:
        return "m/s^2", "rad/s"
    return "counts", "counts"


def _unit_truth(
    config: MultiposConfig, models: tuple[SensorErrorModel, SensorErrorModel]
) -> UnitCalibration:
    """The calibration that undoes one unit's ``models`` (bias = offset, matrix = inv(S))."""
    accel_model, gyro_model = models
    raw_unit_a, raw_unit_g = _raw_units(config)
    return UnitCalibration(
        accelerometer=SensorCorrection(
            bias=accel_model.calibration_bias,
            matrix=accel_model.calibration_matrix,
            raw_unit=raw_unit_a,
        ),
        gyroscope=SensorCorrection(
            bias=gyro_model.calibration_bias,
            matrix=gyro_model.calibration_matrix,
            raw_unit=raw_unit_g,
        ),
    )


def _truth_file(
    config: MultiposConfig,
    units_truth: dict[str, UnitCalibration],
    alignments: list[Alignment],
    poses: list[PoseTruth],
) -> CalibrationFile:
    """The run's ``imucal.calibration/1`` truth, with the simulation and its poses."""
    return CalibrationFile(
        units=units_truth,
        alignments=alignments,
        extra={
            "truth": True,
            "gravity_m_s2": config.gravity_m_s2,
            "simulation": _config_dict(config),
            "poses": [
                {
                    "start_ns": p.start_ns,
                    "end_ns": p.end_ns,
                    "orientation_wxyz": p.orientation,
                    "up_body": p.up_body,
                }
                for p in poses
            ],
        },
    )


def simulate_multipos(config: MultiposConfig) -> MultiposRun:
    """Simulate a multi-position run (see the module docstring).

    Parameters
    ----------
    config
        The run's parameters.

    Returns
    -------
    MultiposRun
        Logs per unit (accel m/s² and gyro rad/s, or ADC counts), the calibration truth
        in ``imucal.calibration/1`` form, and the poses.
    """
    config.validate()
    rng = np.random.default_rng(config.seed)
    motion = _body_motion(config, rng)
    bases = _base_models(config)
    units_truth: dict[str, UnitCalibration] = {}
    alignments: list[Alignment] = []
    logs: dict[str, ImuLog] = {}
    accel_models: dict[str, SensorErrorModel] = {}
    gyro_models: dict[str, SensorErrorModel] = {}
    lever_arms: dict[str, FloatArray] = {}
    for index, unit in enumerate(config.units):
        unit_to_body, lever = _placement(config, index, rng)
        lever_arms[unit] = lever
        models = _unit_models(config, bases, rng)
        accel_models[unit], gyro_models[unit] = models
        logs[unit] = _unit_log(config, unit, motion, (unit_to_body, lever), models, rng)
        units_truth[unit] = _unit_truth(config, models)
        if index > 0:
            alignments.append(
                Alignment(
                    body=config.body,
                    reference=config.units[0],
                    unit=unit,
                    matrix=unit_to_body.as_matrix(),
                    extra={"lever_arm_m": lever},
                )
            )
    return MultiposRun(
        config=config,
        logs=logs,
        truth=_truth_file(config, units_truth, alignments, motion.poses),
        poses=motion.poses,
        accel_models=accel_models,
        gyro_models=gyro_models,
        lever_arms_m=lever_arms,
    )


def _config_dict(config: MultiposConfig) -> dict[str, Any]:
    return {
        "kind": "multipos",
        "poses": config.poses,
        "units": list(config.units),
        "body": config.body,
        "rate_hz": config.rate_hz,
        "initial_rest_s": config.initial_rest_s,
        "pose_s": config.pose_s,
        "move_s": config.move_s,
        "preset": config.preset,
        "adc_bits": config.adc_bits,
        "full_errors": config.full_errors,
        "bias_drift": config.bias_drift,
        "seed": config.seed,
        "note": (
            "truth bias = offset, matrix = inv(S) of raw = S @ (true + noise) + offset"
            + (
                "; bias drift on: the bias also wanders about this value"
                if config.bias_drift
                else ""
            )
        ),
    }


def write_multipos(run: MultiposRun, out_dir: Path, *, force: bool = False) -> list[Path]:
    """Write ``out_dir/<unit>.csv`` per unit and ``out_dir/truth.yaml``.

    Parameters
    ----------
    run
        The simulated run.
    out_dir
        Output folder (created if needed).
    force
        Overwrite existing files.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    OutputExistsError
        If any output exists and ``force`` is false (checked before anything is written).
    """
    out_dir = Path(out_dir)
    targets = [out_dir / f"{unit}.csv" for unit in run.logs] + [out_dir / "truth.yaml"]
    for target in targets:
        check_writable(target, force=force)
    out_dir.mkdir(parents=True, exist_ok=True)
    for unit, log in run.logs.items():
        write_log(out_dir / f"{unit}.csv", log, force=force)
    counts = run.config.adc_bits is not None
    header = (
        "Truth of a simulated multi-position run (imucal simulate multipos).\n"
        "calibrated = matrix @ (raw - bias); A_mn maps unit n's frame to unit m's.\n"
        + (
            "The logs hold raw ADC counts in the EuRoC columns (read them as counts).\n"
            if counts
            else ""
        )
    )
    write_calibration(out_dir / "truth.yaml", run.truth, force=force, header=header)
    return targets

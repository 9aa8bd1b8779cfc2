"""The paper's 2-DoF pendulum (Žumer et al. 2014, §4): four IMUs, encoders, truth.

This module runs a simulation (:func:`simulate_pendulum`) and re-exports the parts it is
made of, by responsibility: :mod:`~imucal.simulate.pendulum_config` (constants,
:class:`PendulumConfig`, the result types), :mod:`~imucal.simulate.pendulum_motion`
(drive, integration, kinematics), :mod:`~imucal.simulate.pendulum_sensors` (calibration
truth, sensors from calibration files) and :mod:`~imucal.simulate.pendulum_files` (the
files of a run).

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

from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.io.logs import ImuLog
from imucal.io.reference import JointAngles
from imucal.simulate.pendulum_config import (
    BODIES,
    CALIBRATION_TRUTH,
    GRAVITY_N,
    JOINTS,
    MECHANISM_SCHEMA,
    SENSOR_CLASSES,
    TRUTH_SCHEMA,
    UNITS,
    UNITS_OF_BODY,
    DriveProfile,
    PendulumConfig,
    PendulumRun,
    PendulumTruth,
)
from imucal.simulate.pendulum_files import (
    noise_truth,
    pendulum_outputs,
    truth_columns,
    truth_yaml,
    write_pendulum,
)
from imucal.simulate.pendulum_motion import (
    JointMotion,
    drive_torque,
    integrate_motion,
    kinematics,
)
from imucal.simulate.pendulum_sensors import (
    config_with_sensors_from,
    sensors_from_calibration,
    true_calibration,
)
from imucal.simulate.sensors import (
    corrupt,
    initial_state,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "BODIES",
    "CALIBRATION_TRUTH",
    "GRAVITY_N",
    "JOINTS",
    "MECHANISM_SCHEMA",
    "SENSOR_CLASSES",
    "TRUTH_SCHEMA",
    "UNITS",
    "UNITS_OF_BODY",
    "DriveProfile",
    "JointMotion",
    "PendulumConfig",
    "PendulumRun",
    "PendulumTruth",
    "config_with_sensors_from",
    "drive_torque",
    "integrate_motion",
    "kinematics",
    "noise_truth",
    "pendulum_outputs",
    "sensors_from_calibration",
    "simulate_pendulum",
    "true_calibration",
    "truth_columns",
    "truth_yaml",
    "write_pendulum",
]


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

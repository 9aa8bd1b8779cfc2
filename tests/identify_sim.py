"""Simulated cases for the identify tests: the paper's pendulum with random unit frames.

Every body's units are rotated by one random rotation Q_b (v_new = Q_b v_old), so the
unit frames are aligned with nothing; the within-body alignment stays the identity, as
``estimate`` assumes without a calibration. The sketch keeps bodies, units, joints and
logs and gives rough guesses: each axis turned by ``axis_error_deg`` in n, each u off by
``u_error_m`` in a random direction (in the rotated unit frame), no initial orientation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.io.logs import write_log
from imucal.io.yamlfile import write_yaml
from imucal.kinematics.rotations import matrix_to_quat, quat_exp, quat_to_matrix
from imucal.simulate.pendulum import (
    UNITS_OF_BODY,
    DriveProfile,
    PendulumConfig,
    simulate_pendulum,
    write_pendulum,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Case:
    """A simulated case on disk and its truth in the rotated unit frames.

    Attributes
    ----------
    sketch
        Path of the sketch mechanism file.
    axes
        Joint -> unit -> true axis (3,) in that unit's frame (sign as simulated: +z of n).
    vectors
        Joint -> unit -> true u (3,), m, unit frame.
    rotations
        Body -> Q_b (3, 3).
    """

    sketch: Path
    axes: dict[str, dict[str, FloatArray]]
    vectors: dict[str, dict[str, FloatArray]]
    rotations: dict[str, FloatArray]


def random_rotation(rng: np.random.Generator) -> FloatArray:
    """A uniformly random rotation matrix."""
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


def _unit(rng: np.random.Generator) -> FloatArray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _turned(v: FloatArray, angle_deg: float, rng: np.random.Generator) -> FloatArray:
    perp = np.cross(v, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    return quat_to_matrix(quat_exp(np.radians(angle_deg) * perp)) @ v


def make_case(
    out: Path,
    *,
    seed: int = 0,
    duration_s: float = 40.0,
    rest_s: float = 2.0,
    rate_hz: float = 100.0,
    drive_s: float = 30.0,
    amplitude_deg: float = 40.0,
    axis_error_deg: float = 10.0,
    u_error_m: float = 0.05,
    rotate: bool = True,
    keep_axes: bool = True,
    orientation_error_deg: float | None = None,
    edit_logs: Any = None,
) -> Case:
    """Simulate, rotate the unit frames, write logs and a sketch under ``out``.

    ``edit_logs(unit, t_s, gyro, accel) -> (gyro, accel)`` may corrupt the rotated logs
    (outliers, saturation). ``keep_axes=False`` leaves the axes out of the sketch.
    ``orientation_error_deg`` (not ``None``) gives the sketch every body's
    ``initial_orientation``, off by that angle; without it the sketch has none (and so
    claims aligned frames, which the random rotations make wrong).
    """
    rng = np.random.default_rng(1000 + seed)
    config = PendulumConfig(
        duration_s=duration_s,
        rate_hz=rate_hz,
        rest_s=rest_s,
        seed=seed,
        drive=DriveProfile().stretched(drive_s).scaled(amplitude_deg) if drive_s > 0 else None,
    )
    run = simulate_pendulum(config)
    write_pendulum(run, out, force=True)
    rotations = {b: (random_rotation(rng) if rotate else np.eye(3)) for b in UNITS_OF_BODY}
    body_of = {u: b for b, us in UNITS_OF_BODY.items() for u in us}
    for unit, log in run.logs.items():
        q = rotations[body_of[unit]]
        assert log.gyro is not None
        gyro, accel = log.gyro @ q.T, log.accel @ q.T
        if edit_logs is not None:
            t_s = (log.t_ns - log.t_ns[0]) * 1e-9
            gyro, accel = edit_logs(unit, t_s, gyro, accel)
        write_log(out / "run" / f"{unit}.csv", replace(log, gyro=gyro, accel=accel), force=True)
    truth_vectors = {
        j: {u: rotations[body_of[u]] @ v for u, v in per.items()}
        for j, per in run.truth.vectors_m.items()
    }
    z = np.array([0.0, 0.0, 1.0])
    axes = {
        j: {u: rotations[body_of[u]] @ z for u in per} for j, per in run.truth.vectors_m.items()
    }
    mech: dict[str, Any] = dict(run.mechanism)
    mech["logs"] = {u: f"run/{u}.csv" for u in run.logs}
    mech["reference"] = "run/encoders.csv"
    mech.pop("noise", None)
    bodies = {}
    for name, body in mech["bodies"].items():
        b = dict(body)
        b.pop("initial_orientation", None)
        q = rotations[name]
        if orientation_error_deg is not None:
            # body-to-reference at the hanging rest: v_n = Q^T v_unit, turned a little
            r = quat_to_matrix(quat_exp(np.radians(orientation_error_deg) * _unit(rng))) @ q.T
            b["initial_orientation"] = matrix_to_quat(r).tolist()
        if "offsets" in b:
            b["offsets"] = {
                u: (q @ np.asarray(v, dtype=float)).tolist() for u, v in b["offsets"].items()
            }
        bodies[name] = b
    mech["bodies"] = bodies
    joints = {}
    for name, joint in mech["joints"].items():
        j = dict(joint)
        if keep_axes:
            j["axis"] = _turned(z, axis_error_deg, rng).tolist()
        else:
            j.pop("axis", None)
        vec = {}
        for unit, v in truth_vectors[name].items():
            d = rng.normal(size=3)
            vec[unit] = (v + u_error_m * d / np.linalg.norm(d)).tolist()
        j["vectors"] = vec
        joints[name] = j
    mech["joints"] = joints
    (out / "mechanism.yaml").unlink()
    sketch = out / "sketch.yaml"
    write_yaml(sketch, mech, force=True)
    return Case(sketch=sketch, axes=axes, vectors=truth_vectors, rotations=rotations)


def perpendicular(u: FloatArray, axis: FloatArray) -> FloatArray:
    """The part of u perpendicular to axis."""
    a = axis / np.linalg.norm(axis)
    return u - (u @ a) * a


def angle_deg(a: FloatArray, b: FloatArray) -> float:
    """Angle between two directions, deg (signs count)."""
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

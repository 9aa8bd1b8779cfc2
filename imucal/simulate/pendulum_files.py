"""Files of a simulated pendulum run: ``truth.csv`` and ``truth.yaml``, the true noise
files, and :func:`write_pendulum` (every file of a run, ``mechanism.yaml`` last). See
:mod:`imucal.simulate.pendulum`.
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.calibration.files import (
    write_calibration,
)
from imucal.io.atomic import atomic_path, check_writable
from imucal.io.logs import write_log
from imucal.io.reference import write_reference
from imucal.io.yamlfile import write_yaml
from imucal.noise.files import AxisNoise, GaussMarkov, UnitNoise, write_noise
from imucal.sensors import (
    SensorErrorModel,
)
from imucal.simulate.pendulum_config import (
    CALIBRATION_TRUTH,
    GRAVITY_N,
    TRUTH_SCHEMA,
    UNITS,
    UNITS_OF_BODY,
    PendulumConfig,
    PendulumRun,
    PendulumTruth,
    body_of_unit,
)
from imucal.simulate.pendulum_sensors import (
    true_calibration,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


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
            "body": body_of_unit(unit),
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

"""The pendulum's sensors as calibration files: the true calibration of a run, and a
configuration taking its sensors and mountings from ``imucal simulate multipos`` truth
files. See :mod:`imucal.simulate.pendulum`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    read_calibration,
)
from imucal.errors import InputError
from imucal.simulate.dynamics import STANDARD_GRAVITY
from imucal.simulate.pendulum_config import (
    SENSOR_CLASSES,
    UNITS,
    UNITS_OF_BODY,
    PendulumConfig,
)
from imucal.simulate.sensors import (
    preset,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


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

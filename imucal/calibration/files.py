"""The ``imucal.calibration/1`` file (SPEC §4): dataclasses, reader and writer.

Correction equation, per unit and sensor (raw in the log's units, calibrated in SI)::

    calibrated = matrix @ (raw - bias)

- accelerometer: ``raw`` and ``bias`` in the log's accelerometer units (m/s² or raw ADC
  counts), ``calibrated`` specific force in m/s² in the unit's calibrated frame;
- gyroscope: ``raw`` and ``bias`` in the log's gyro units (rad/s or counts),
  ``calibrated`` angular rate in rad/s in the same calibrated frame as the accelerometer.

Alignments (unit ``n`` relative to its body's reference unit ``m``)::

    v_m = matrix @ v_n        matrix = A_mn = Rz(z) @ Ry(y) @ Rx(x),
    euler_zyx_deg = [z, y, x] (scipy's intrinsic 'ZYX', degrees)

Each sensor section repeats its equation and units (``equation``, ``raw_unit``,
``calibrated_unit``) so the file reads on its own; extra keys (1σ, per-pose residuals,
...) are kept in ``extra`` and round-trip unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.io.yamlfile import Section, read_yaml, write_yaml

FloatArray = npt.NDArray[np.float64]

SCHEMA = "imucal.calibration/1"
EQUATION = "calibrated = matrix @ (raw - bias)"
ALIGNMENT_EQUATION = "v_reference = matrix @ v_unit; matrix = Rz(z) @ Ry(y) @ Rx(x)"
CALIBRATED_UNITS = {"accelerometer": "m/s^2", "gyroscope": "rad/s"}

HEADER = f"""imucal.calibration/1 (SPEC §4), written by imucal align.
Per unit and sensor: {EQUATION}
  accelerometer: raw, bias in raw_unit (m/s^2 or counts) -> calibrated m/s^2
  gyroscope:     raw, bias in raw_unit (rad/s or counts) -> calibrated rad/s,
                 in the same calibrated frame as the unit's accelerometer
Alignments: {ALIGNMENT_EQUATION}
  (A_mn maps unit n's calibrated frame to reference unit m's; euler_zyx_deg = [z, y, x])"""

_SENSOR_KEYS = ("bias", "matrix", "residual_rms", "equation", "raw_unit", "calibrated_unit")
_ALIGNMENT_KEYS = ("body", "reference", "unit", "matrix", "euler_zyx_deg", "residual_deg")


@dataclass(frozen=True)
class SensorCorrection:
    """Correction of one three-axis sensor: ``calibrated = matrix @ (raw - bias)``.

    Attributes
    ----------
    bias
        Shape (3,), raw units (the log's units: m/s², rad/s or counts).
    matrix
        Shape (3, 3), M: calibrated (m/s² or rad/s) per raw unit.
    residual_rms
        RMS fit residual in calibrated units (accelerometer: m/s², ``| |cal| - g |`` over
        the static poses; gyroscope: rad, gravity-direction error after the moves), or
        ``None``.
    raw_unit
        Unit of ``raw`` and ``bias`` (``"m/s^2"``, ``"rad/s"`` or ``"counts"``), or
        ``None`` when unknown.
    extra
        Further keys of the file's sensor section (1σ, per-pose residuals, ...).
    """

    bias: FloatArray
    matrix: FloatArray
    residual_rms: float | None = None
    raw_unit: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        bias = np.asarray(self.bias, dtype=np.float64)
        matrix = np.asarray(self.matrix, dtype=np.float64)
        if bias.shape != (3,):
            raise ValueError(f"bias must have shape (3,), got {bias.shape}")
        if matrix.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {matrix.shape}")
        object.__setattr__(self, "bias", bias)
        object.__setattr__(self, "matrix", matrix)

    def apply(self, raw: FloatArray) -> FloatArray:
        """Calibrate samples.

        Parameters
        ----------
        raw
            Shape (N, 3) (or (3,)), raw units.

        Returns
        -------
        numpy.ndarray
            ``matrix @ (raw - bias)`` per sample, same shape, m/s² or rad/s.
        """
        out: FloatArray = (np.asarray(raw, dtype=np.float64) - self.bias) @ self.matrix.T
        return out


@dataclass(frozen=True)
class UnitCalibration:
    """The corrections of one unit (either may be absent)."""

    accelerometer: SensorCorrection | None
    gyroscope: SensorCorrection | None


@dataclass(frozen=True)
class Alignment:
    """Rotation A_mn of unit ``unit`` (n) relative to its body's ``reference`` unit (m).

    Attributes
    ----------
    body, reference, unit
        Body name, unit m, unit n.
    matrix
        Shape (3, 3), A_mn: ``v_m = matrix @ v_n`` (calibrated frames), a rotation.
    residual_deg
        RMS angle between ``A_mn d_n`` and ``d_m`` over the common poses, degrees, or None.
    sigma_deg
        Shape (3,), 1σ of the rotation error about unit m's x, y, z axes, degrees, or None.
    extra
        Further keys of the file's alignment entry.
    """

    body: str
    reference: str
    unit: str
    matrix: FloatArray
    residual_deg: float | None = None
    sigma_deg: FloatArray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        matrix = np.asarray(self.matrix, dtype=np.float64)
        if matrix.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {matrix.shape}")
        object.__setattr__(self, "matrix", matrix)
        if self.sigma_deg is not None:
            object.__setattr__(self, "sigma_deg", np.asarray(self.sigma_deg, dtype=np.float64))

    @property
    def euler_zyx_deg(self) -> FloatArray:
        """``[z, y, x]`` in degrees with ``matrix = Rz(z) @ Ry(y) @ Rx(x)``, shape (3,)."""
        from scipy.spatial.transform import Rotation  # not at import: 0.3 s of CPU

        angles: FloatArray = Rotation.from_matrix(self.matrix).as_euler("ZYX", degrees=True)
        return angles


@dataclass(frozen=True)
class CalibrationFile:
    """Contents of an ``imucal.calibration/1`` file.

    Attributes
    ----------
    units
        Unit name -> its corrections, file order.
    alignments
        A_mn per further unit of each body.
    extra
        Further top-level keys (e.g. ``gravity_m_s2``, ``source``).
    """

    units: dict[str, UnitCalibration]
    alignments: list[Alignment]
    extra: dict[str, Any] = field(default_factory=dict)


def _sensor_to_dict(kind: str, sensor: SensorCorrection) -> dict[str, Any]:
    out: dict[str, Any] = {"bias": sensor.bias, "matrix": sensor.matrix}
    if sensor.residual_rms is not None:
        out["residual_rms"] = float(sensor.residual_rms)
    out["equation"] = EQUATION
    if sensor.raw_unit is not None:
        out["raw_unit"] = sensor.raw_unit
    out["calibrated_unit"] = CALIBRATED_UNITS[kind]
    for key, value in sensor.extra.items():
        if key not in out:
            out[key] = value
    return out


def calibration_to_dict(calibration: CalibrationFile) -> dict[str, Any]:
    """The YAML mapping of ``calibration`` (``schema`` first)."""
    units: dict[str, Any] = {}
    for name, unit in calibration.units.items():
        entry: dict[str, Any] = {}
        if unit.accelerometer is not None:
            entry["accelerometer"] = _sensor_to_dict("accelerometer", unit.accelerometer)
        if unit.gyroscope is not None:
            entry["gyroscope"] = _sensor_to_dict("gyroscope", unit.gyroscope)
        units[name] = entry
    alignments = []
    for a in calibration.alignments:
        item: dict[str, Any] = {
            "body": a.body,
            "reference": a.reference,
            "unit": a.unit,
            "matrix": a.matrix,
            "euler_zyx_deg": a.euler_zyx_deg,
        }
        if a.residual_deg is not None:
            item["residual_deg"] = float(a.residual_deg)
        if a.sigma_deg is not None:
            item["sigma_deg"] = a.sigma_deg
        item["equation"] = ALIGNMENT_EQUATION
        for key, value in a.extra.items():
            if key not in item:
                item[key] = value
        alignments.append(item)
    data: dict[str, Any] = {"schema": SCHEMA, "units": units, "alignments": alignments}
    for key, value in calibration.extra.items():
        if key not in data:
            data[key] = value
    return data


def write_calibration(
    path: Path, calibration: CalibrationFile, *, force: bool = False, header: str | None = HEADER
) -> None:
    """Write ``calibration`` to ``path`` atomically (SPEC §4).

    Parameters
    ----------
    path
        Output YAML file.
    calibration
        What to write.
    force
        Overwrite an existing file.
    header
        Comment block at the top of the file (default: the equations and units).

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is false.
    """
    write_yaml(Path(path), calibration_to_dict(calibration), force=force, header=header)


def _keys(section: Section) -> list[str]:
    return [str(k) for k in section.data]


def _read_sensor(section: Section) -> SensorCorrection:
    bias = section.vector("bias")
    matrix = section.matrix("matrix")
    if not np.isfinite(np.linalg.cond(matrix)) or abs(np.linalg.det(matrix)) == 0:
        raise section.error("matrix", "expected an invertible 3x3 matrix")
    residual = section.number("residual_rms") if section.has("residual_rms") else None
    raw_unit = section.string("raw_unit") if section.has("raw_unit") else None
    extra = {k: section.data[k] for k in _keys(section) if k not in _SENSOR_KEYS}
    return SensorCorrection(
        bias=bias, matrix=matrix, residual_rms=residual, raw_unit=raw_unit, extra=extra
    )


def euler_zyx_matrix(euler_zyx_deg: npt.ArrayLike) -> FloatArray:
    """``Rz(z) @ Ry(y) @ Rx(x)`` (3, 3) of ``[z, y, x]`` in degrees (scipy's intrinsic
    'ZYX'), in closed form: reading a calibration file does not import scipy.spatial."""
    z, y, x = np.radians(np.asarray(euler_zyx_deg, dtype=np.float64))
    cz, sz, cy, sy, cx, sx = np.cos(z), np.sin(z), np.cos(y), np.sin(y), np.cos(x), np.sin(x)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    out: FloatArray = rz @ ry @ rx
    return out


def _read_alignment(section: Section) -> Alignment:
    body = section.name("body", "body")
    reference = section.name("reference", "unit")
    unit = section.name("unit", "unit")
    matrix = section.matrix("matrix")
    if not np.allclose(matrix.T @ matrix, np.eye(3), atol=1e-6) or np.linalg.det(matrix) <= 0:
        raise section.error("matrix", "expected a rotation matrix (orthonormal, det +1)")
    if section.has("euler_zyx_deg"):
        euler = section.vector("euler_zyx_deg")
        from_euler = euler_zyx_matrix(euler)
        if not np.allclose(from_euler, matrix, atol=1e-5):
            raise section.error(
                "euler_zyx_deg", "does not match matrix (expected matrix = Rz(z) Ry(y) Rx(x))"
            )
    residual = section.number("residual_deg") if section.has("residual_deg") else None
    sigma = section.vector("sigma_deg") if section.has("sigma_deg") else None
    extra = {
        k: section.data[k]
        for k in _keys(section)
        if k not in (*_ALIGNMENT_KEYS, "sigma_deg", "equation")
    }
    return Alignment(
        body=body,
        reference=reference,
        unit=unit,
        matrix=matrix,
        residual_deg=residual,
        sigma_deg=sigma,
        extra=extra,
    )


def read_calibration(path: Path) -> CalibrationFile:
    """Read an ``imucal.calibration/1`` file.

    Parameters
    ----------
    path
        The YAML file.

    Returns
    -------
    CalibrationFile
        Units in file order, alignments, and further top-level keys in ``extra``.

    Raises
    ------
    SchemaError
        Wrong or missing ``schema``, missing keys, wrong shapes, a matrix that cannot be
        inverted (sensors) or is not a rotation (alignments) — naming the key path.
    """
    path = Path(path)
    data = read_yaml(path, schema=SCHEMA)
    top = Section(data, path)
    units_section = top.section("units")
    assert units_section is not None
    units: dict[str, UnitCalibration] = {}
    for name in units_section.key_names("unit"):
        unit = units_section.section(name)
        assert unit is not None
        accel = unit.section("accelerometer", required=False)
        gyro = unit.section("gyroscope", required=False)
        if accel is None and gyro is None:
            raise unit.error(None, "expected an accelerometer and/or gyroscope section")
        units[name] = UnitCalibration(
            accelerometer=None if accel is None else _read_sensor(accel),
            gyroscope=None if gyro is None else _read_sensor(gyro),
        )
    raw_alignments = top.get("alignments", [])
    if raw_alignments is None:
        raw_alignments = []
    if not isinstance(raw_alignments, list):
        raise top.error("alignments", "expected a list")
    alignments = []
    for i, item in enumerate(raw_alignments):
        if not isinstance(item, Mapping):
            raise top.error(f"alignments[{i}]", "expected a mapping")
        alignments.append(_read_alignment(Section(item, path, f"alignments[{i}]")))
    extra = {k: data[k] for k in _keys(top) if k not in ("schema", "units", "alignments")}
    return CalibrationFile(units=units, alignments=alignments, extra=extra)

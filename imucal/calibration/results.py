"""What the calibration of ``imucal align`` found: per unit, per body, and in all
(:class:`AlignResult`, which gives the ``imucal.calibration/1`` file and its provenance)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit
from imucal.calibration.alignment import AlignmentFit
from imucal.calibration.files import Alignment, CalibrationFile, SensorCorrection, UnitCalibration
from imucal.calibration.gyroscope import GyroFit
from imucal.calibration.settings import AlignSettings
from imucal.calibration.static import InitialRest, StaticInterval
from imucal.constants import STANDARD_GRAVITY

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class UnitResult:
    """Calibration of one unit."""

    unit: str
    accel: AccelFit
    gyro: GyroFit | None
    gyro_correction: SensorCorrection | None
    initial_rest: InitialRest
    accel_raw_unit: str
    gyro_raw_unit: str | None


@dataclass(frozen=True)
class BodyResult:
    """Calibration of one body.

    Attributes
    ----------
    name
        Body name.
    units
        Unit names, reference first.
    t_ns
        Shape (K,), the common timeline, ns.
    intervals
        The static poses used, on the common timeline (the first is the initial rest's).
    threshold
        The chosen threshold multiplier k.
    sweep
        k -> (number of poses, total normalised residual) of every k tried (``nan`` cost
        when the poses were refused).
    alignments
        Further unit -> its A_mn relative to the reference unit.
    raw_accel
        Unit -> shape (K, 3) raw accelerometer samples on the common timeline (for plots).
    initial_rest_s
        The initial rest used, s (given, or found from the data).
    gyro_noise_rad_s
        Unit -> norm of the gyroscope's per-axis standard deviation over the initial
        rest, converted to rad/s with the gain the poses alone give (net gravity-direction
        change over the raw rotation path of the moves), so that it does not depend on
        the units declared nor on the gyro fit (units with a gyroscope).
    """

    name: str
    units: tuple[str, ...]
    t_ns: IntArray
    intervals: list[StaticInterval]
    threshold: float
    sweep: dict[float, tuple[int, float]]
    alignments: dict[str, AlignmentFit]
    raw_accel: dict[str, FloatArray]
    initial_rest_s: float = 0.0
    gyro_noise_rad_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class AlignResult:
    """Everything ``imucal align`` found."""

    bodies: list[BodyResult]
    units: dict[str, UnitResult]
    warnings: list[str] = field(default_factory=list)
    gravity_m_s2: float = STANDARD_GRAVITY

    def to_calibration_file(self) -> CalibrationFile:
        """The ``imucal.calibration/1`` contents (SPEC §4)."""
        units = {
            name: UnitCalibration(accelerometer=r.accel.correction, gyroscope=r.gyro_correction)
            for name, r in self.units.items()
        }
        alignments = []
        for body in self.bodies:
            for unit, fit in body.alignments.items():
                extra: dict[str, object] = {
                    "poses": int(fit.gravity.count),
                    "gravity_euler_zyx_deg": _euler(fit.gravity.matrix),
                    "gravity_sigma_deg": fit.gravity.sigma_deg,
                }
                if fit.rates is not None:
                    extra["rates_euler_zyx_deg"] = _euler(fit.rates.matrix)
                    extra["rates_samples"] = int(fit.rates.count)
                    extra["gravity_rates_difference_deg"] = fit.difference_deg
                extra["sigma_frame"] = "rotation about the reference unit's x, y, z axes"
                alignments.append(
                    Alignment(
                        body=body.name,
                        reference=body.units[0],
                        unit=unit,
                        matrix=fit.matrix,
                        residual_deg=fit.residual_deg,
                        sigma_deg=fit.sigma_deg,
                        extra=extra,
                    )
                )
        return CalibrationFile(
            units=units,
            alignments=alignments,
            extra={"gravity_m_s2": self.gravity_m_s2},
        )

    def provenance(
        self,
        logs: Mapping[str, Path],
        settings: AlignSettings,
        bodies: Mapping[str, Sequence[str]] | None = None,
    ) -> dict[str, object]:
        """The ``source`` and ``static_poses`` keys that ``imucal align`` adds to the file.

        Parameters
        ----------
        logs
            Unit -> the log it was read from.
        settings
            The settings the calibration ran with (gravity m/s², rests s).
        bodies
            Body -> its units, written under ``source.bodies`` when given.

        Returns
        -------
        ``{"source": {...}, "static_poses": {body: {count, threshold_k, sweep,
        intervals_ns}}}``, plain values.
        """
        source: dict[str, object] = {"logs": {unit: str(path) for unit, path in logs.items()}}
        if bodies is not None:
            source["bodies"] = {body: list(units) for body, units in bodies.items()}
        source.update(
            gravity_m_s2=settings.gravity_m_s2,
            initial_rest_s=settings.initial_rest_s
            if settings.initial_rest_s is not None
            else min((b.initial_rest_s for b in self.bodies), default=0.0),
            initial_rest_found=settings.initial_rest_s is None,
            min_rest_s=settings.min_rest_s,
        )
        static_poses = {
            body.name: {
                "initial_rest_s": body.initial_rest_s,
                "count": len(body.intervals),
                "threshold_k": body.threshold,
                "sweep": [
                    {"k": k, "poses": n, "cost": None if math.isnan(c) else c}
                    for k, (n, c) in body.sweep.items()
                ],
                "intervals_ns": [[iv.start_ns, iv.end_ns] for iv in body.intervals],
            }
            for body in self.bodies
        }
        return {"source": source, "static_poses": static_poses}

    def written_file(
        self,
        logs: Mapping[str, Path],
        settings: AlignSettings,
        *,
        bodies: Mapping[str, Sequence[str]] | None = None,
        warnings: Sequence[str] = (),
    ) -> CalibrationFile:
        """The file ``imucal align`` and ``imucal pipeline`` write: the calibration
        (:meth:`to_calibration_file`), its :meth:`provenance` and, when there are any,
        the ``warnings`` (texts) under ``warnings``."""
        calibration = self.to_calibration_file()
        calibration.extra.update(self.provenance(logs, settings, bodies))
        if warnings:
            calibration.extra["warnings"] = list(warnings)
        return calibration


def _euler(matrix: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    out: FloatArray = Rotation.from_matrix(matrix).as_euler("ZYX", degrees=True)
    return out

"""One series that is not an IMU channel (``imucal allan LOG --column NAME``).

A clock's fractional frequency, a temperature or a single rate is read into the three
accelerometer slots of an :class:`~imucal.io.logs.ImuLog` (the reader accepts one
column named three times) and analysed as one; :func:`single_series` keeps the first
copy, so the written file and the figure hold one curve and one fit, under ``series:``
instead of ``gyroscope:``/``accelerometer:``, in the series' own unit::

    schema: imucal.noise/1
    unit: clock
    source: {path: clock.csv, samples: 1000, rate_hz: 1.0, duration_s: 999.0}
    warnings: [...]
    series:
      column: y                  # the column analysed
      white_noise_density: ...   # unit/√Hz; the other keys as one axis of SPEC §3
      ...
      allan: {tau_s: [...], adev: [...], ...}

The IMU checks (at rest, values fit their SI units) do not apply to such a series and are
not made; the file says so under ``warnings:``.

:func:`analyse_series` analyses the one channel alone (one deviation, one fit; the
saturation check on it); :func:`single_series` cuts a three-slot analysis
(:func:`imucal.noise.analysis.analyse_log`) to its first channel, with the same result
at three times the work.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from imucal.errors import NoiseError
from imucal.io.logs import ImuLog
from imucal.io.yamlfile import write_yaml
from imucal.noise.adev import DENSE_PER_DECADE, AllanResult, TauSpec
from imucal.noise.analysis import (
    SensorAnalysis,
    UnitAnalysis,
    _CurveSpec,
    _may_clip,
    _sample_rate_hz,
    _segments,
    _sensor_analysis,
    _unit_noise,
    axis_extras,
    inadequate_axes,
    refuse_saturation,
)
from imucal.noise.files import SCHEMA, axis_to_dict, noise_file_header

SERIES = "series"
"""The key of the one-series section (and the sensor name of its analysis)."""

NOT_IMU_WARNING = (
    "a single series, not an IMU channel (--column): the checks that the unit was at rest "
    "and that the values fit SI units were not made"
)


def _first_channel(allan: AllanResult) -> AllanResult:
    """``allan`` cut to its first channel (arrays (T, 1))."""
    return replace(
        allan,
        avar=allan.avar[:, :1],
        adev=allan.adev[:, :1],
        alpha=allan.alpha[:, :1],
        edf=allan.edf[:, :1],
        ci_low=allan.ci_low[:, :1],
        ci_high=allan.ci_high[:, :1],
    )


def single_series(analysis: UnitAnalysis, column: str) -> UnitAnalysis:
    """The analysis of a log read with one column in the three accelerometer slots, cut
    to that one series.

    Parameters
    ----------
    analysis
        As :func:`imucal.noise.analysis.analyse_log` returns it for a log whose three
        accelerometer channels are the same column (and no gyroscope).
    column
        The column's name (for the file and the figure).

    Returns
    -------
    UnitAnalysis
        One sensor, ``"series"``, with the curve and the fit of channel x alone; warnings
        about the skipped IMU checks replaced by :data:`NOT_IMU_WARNING`, those about the
        fit kept once (for x).

    Raises
    ------
    ValueError
        ``analysis`` has a gyroscope, or its three channels differ (not one series).
    """
    if "gyroscope" in analysis.sensors or set(analysis.sensors) != {"accelerometer"}:
        raise ValueError("a single series is read into the accelerometer slots alone")
    sensor = analysis.sensors["accelerometer"]
    avar = sensor.allan.avar
    if not (avar[:, 0] == avar[:, 1]).all() or not (avar[:, 0] == avar[:, 2]).all():
        raise ValueError("the three channels differ: not one series read three times")
    one = SensorAnalysis(
        sensor=f"{SERIES} {column}",
        unit_label="series unit",
        allan=_first_channel(sensor.allan),
        fits={"x": sensor.fits["x"]},
    )
    warnings = [NOT_IMU_WARNING]
    for text in analysis.noise.warnings:
        if text.startswith("accelerometer x: "):
            warnings.append(f"{SERIES} {column}: " + text.removeprefix("accelerometer x: "))
        elif not text.startswith(("accelerometer y: ", "accelerometer z: ", "static check")) and (
            "--assume-units" not in text
        ):
            warnings.append(text)
    noise = replace(analysis.noise, gyroscope=None, warnings=tuple(warnings))
    return replace(analysis, noise=noise, sensors={SERIES: one})


def analyse_series(
    log: ImuLog,
    column: str,
    *,
    taus: TauSpec = "octave",
    per_decade: int = DENSE_PER_DECADE,
    allow_gaps: bool = False,
    max_interval_factor: float = 1.5,
    progress: Callable[[str], None] | None = None,
) -> UnitAnalysis:
    """Allan deviation and noise fit of one series that is not an IMU channel.

    The series is the first accelerometer slot of ``log`` (the reader fills the three
    from one column); only that channel is analysed: one deviation, one fit, the
    saturation check on it (the checks of a unit at rest and of SI units do not apply).
    The result is what :func:`single_series` makes of
    :func:`imucal.noise.analysis.analyse_log`'s analysis of the three slots (with
    ``assume_static``), the same numbers (each channel's arithmetic is independent of the
    others) at a third of the work.

    Parameters
    ----------
    log
        The log read with the series in its accelerometer slots (shape (N, 3), the
        series' own unit) and no gyroscope.
    column
        The column's name (for the warnings, the file and the figure).
    taus, per_decade, allow_gaps, max_interval_factor, progress
        As for :func:`imucal.noise.analysis.analyse_log`.

    Returns
    -------
    UnitAnalysis
        One sensor, ``"series"``: the curve of axis x (arrays (T, 1)) and its fit.

    Raises
    ------
    NoiseError
        Gaps (unless allowed), samples at a clipping level, or a record too short for
        the taus.
    ValueError
        ``log`` has a gyroscope.
    """
    if log.gyro is not None:
        raise ValueError("a single series is read into the accelerometer slots alone")
    where = f"{log.source}: " if log.source is not None else ""
    if log.n_samples < 2:
        raise NoiseError(f"{where}fewer than two samples")
    gaps, segments, notes = _segments(
        log, where, allow_gaps=allow_gaps, max_interval_factor=max_interval_factor
    )
    series = log.accel[:, :1]  # a view of the first slot: (N, 1)
    if _may_clip(series):
        refuse_saturation(log, "accelerometer", log.accel)  # the message of three slots
    rate_hz = _sample_rate_hz(log, gaps)
    spec = _CurveSpec(rate_hz, taus, per_decade, segments, where)
    if progress is not None:
        progress(f"{log.unit}: {SERIES} {column} Allan deviation ({log.n_samples} samples) ...")
    one = _sensor_analysis(log, "accelerometer", series, log.accel_unit, spec, [])
    warnings = [NOT_IMU_WARNING] + [
        f"{SERIES} {column}: " + text.removeprefix("accelerometer x: ")
        for text in inadequate_axes({"accelerometer": one})
    ]
    noise = _unit_noise(log, {"accelerometer": one}, spec, warnings)  # axis x alone
    sensor = SensorAnalysis(
        sensor=f"{SERIES} {column}", unit_label="series unit", allan=one.allan, fits=one.fits
    )
    return UnitAnalysis(
        unit=log.unit,
        noise=noise,
        sensors={SERIES: sensor},
        rate_hz=rate_hz,
        segments=segments,
        notes=notes,
    )


def series_to_dict(analysis: UnitAnalysis, column: str) -> dict[str, Any]:
    """The ``imucal.noise/1`` mapping of a :func:`single_series` analysis (see module)."""
    noise = analysis.noise
    data: dict[str, Any] = {"schema": SCHEMA, "unit": noise.unit}
    if noise.source is not None:
        data["source"] = dict(noise.source)
    if noise.warnings:
        data["warnings"] = list(noise.warnings)
    one = analysis.sensors[SERIES]
    extras = axis_extras(one.fits["x"], one.allan, 0)
    data[SERIES] = {"column": column, **axis_to_dict(noise.accelerometer["x"], extras)}
    return data


def write_series(
    path: Path, analysis: UnitAnalysis, column: str, *, writer: str, force: bool = False
) -> None:
    """Write a :func:`single_series` analysis as an ``imucal.noise/1`` file, atomically.

    Parameters
    ----------
    path
        Output file.
    analysis
        The cut analysis.
    column
        The column's name.
    writer
        Who writes it, for the header comment (e.g. ``"imucal allan"``).
    force
        Overwrite an existing file.
    """
    write_yaml(
        Path(path),
        series_to_dict(analysis, column),
        force=force,
        header=noise_file_header(writer),
    )


def series_summary(analysis: UnitAnalysis, column: str) -> str:
    """One line for stdout: the series' terms in its own unit."""
    axis = analysis.noise.accelerometer["x"]
    gm = axis.gauss_markov

    def fmt(value: float | None, unit: str = "") -> str:
        return "absent" if value is None else f"{value:.6g}{unit}"

    gm_text = "absent" if gm is None else f"sigma {gm.sigma:.6g}, tau_c {gm.tau_c:.6g} s"
    return (
        f"  {SERIES} {column}: N {fmt(axis.white_noise_density, ' /√Hz')}, "
        f"B {fmt(axis.bias_instability)}, K {fmt(axis.random_walk, ' /s/√Hz')}, GM {gm_text}"
    )

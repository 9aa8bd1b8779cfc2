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
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from imucal.io.yamlfile import write_yaml
from imucal.noise.adev import AllanResult
from imucal.noise.analysis import SensorAnalysis, UnitAnalysis, axis_extras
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

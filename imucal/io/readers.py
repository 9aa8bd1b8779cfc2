"""Read IMU logs from files into :class:`~imucal.io.logs.ImuLog` (SPEC §1).

``read_log`` is the one entry point every command uses (``inspect_log`` the same with
gaps returned instead of raised). They validate what they read and report problems with
file and line; nothing is silently dropped, reordered or interpolated.

Each format has its reader, returning the columns as read (:class:`~imucal.io.raw.RawLog`):
text logs in :mod:`imucal.io.text` (its exact cell-by-cell path in
:mod:`imucal.io.cells`), Parquet in :mod:`imucal.io.parquet`, ROS bags in
:mod:`imucal.io.bags`; the column layouts they share are resolved by
:mod:`imucal.io.columns`. This module dispatches on the file name and then, the same for
every format, converts units, finds gaps and builds the :class:`ImuLog`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from imucal.errors import LogError
from imucal.io.arrow import arrow_to_numpy as arrow_to_numpy  # re-exported (public before)
from imucal.io.layout import DEG_TO_RAD, STANDARD_GRAVITY, LogLayout
from imucal.io.logs import (
    ACCEL_COLUMNS,
    GYRO_COLUMNS,
    TEMPERATURE_COLUMN,
    TIMESTAMP_COLUMN,
    ImuLog,
    unit_name_from_path,
)
from imucal.io.parquet import ColumnListener, read_parquet
from imucal.io.raw import Locator, RawLog, RowLocator
from imucal.io.text import BLOCK_BYTES as BLOCK_BYTES  # the block size read_log uses
from imucal.io.text import read_text
from imucal.io.validation import Gap, find_gaps, median_interval_ns

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
"""File suffixes read as ROS bags (a folder is a ROS2 bag too)."""


def read_log(
    path: Path,
    *,
    unit: str | None = None,
    layout: LogLayout | None = None,
    topic: str | None = None,
    allow_gaps: bool = False,
    max_interval_factor: float = 1.5,
    listener: ColumnListener | None = None,
) -> ImuLog:
    """Read and validate one IMU log.

    Parameters
    ----------
    path
        A EuRoC-layout ``.csv``, ``.csv.gz`` or ``.parquet`` file (SPEC §1); another text
        layout described by ``layout``; or a ROS1 ``.bag`` / ROS2 bag (a folder, ``.mcap``
        or ``.db3``) of ``sensor_msgs/msg/Imu``.
    unit
        Unit name; default: the file stem.
    layout
        Columns, units, delimiter, header lines of a non-EuRoC file, or topic and time
        source of a bag. ``None``: the EuRoC layout (gyroscope and temperature columns
        optional).
    topic
        ROS bags: the Imu topic (overrides ``layout.topic``).
    allow_gaps
        Accept gaps (the log then notes how many); otherwise the first gap is an error.
    max_interval_factor
        An interval longer than this many median intervals is a gap (> 1).
    listener
        Parquet logs: told of each column as it is read (:class:`ColumnListener`, for
        work that overlaps the reading); ignored for other formats. The log is the same.

    Returns
    -------
    ImuLog
        Timestamps int64 ns strictly increasing; gyro (N, 3) rad/s (or counts) or
        ``None``; accel (N, 3) m/s² (or counts); temperature (N,) °C or ``None``.

    Raises
    ------
    LogError
        Missing file or columns, wrong column count, NaN/empty or non-numeric cells,
        timestamps that repeat, go backwards or jump (a gap) — each naming the file and
        line (Parquet: row; bags: message and time).
    """
    inspection = inspect_log(
        path,
        unit=unit,
        layout=layout,
        topic=topic,
        max_interval_factor=max_interval_factor,
        listener=listener,
    )
    if inspection.gap_error is not None and not allow_gaps:
        raise inspection.gap_error
    return inspection.log


@dataclass(frozen=True)
class LogInspection:
    """A log read with its gaps accepted, and where those gaps are.

    Attributes
    ----------
    log
        The log (its notes count the gaps).
    gaps
        Gaps by :func:`~imucal.io.validation.find_gaps`.
    gap_lines
        Per gap, the line (text logs) of the sample after it, else ``None``.
    gap_error
        The error :func:`read_log` raises for the first gap unless gaps are allowed;
        ``None`` without gaps.
    """

    log: ImuLog
    gaps: list[Gap]
    gap_lines: list[int | None]
    gap_error: LogError | None


def inspect_log(
    path: Path,
    *,
    unit: str | None = None,
    layout: LogLayout | None = None,
    topic: str | None = None,
    max_interval_factor: float = 1.5,
    listener: ColumnListener | None = None,
) -> LogInspection:
    """Read and validate a log like :func:`read_log`, but return gaps instead of raising.

    Every other validation error is raised as in :func:`read_log`.
    """
    path = Path(path)
    if not path.exists():
        raise LogError("no such file or folder", path=path)
    if not path.is_dir() and not path.is_file():
        raise LogError("not a regular file (a device, pipe or socket cannot be a log)", path=path)
    if topic is not None:
        layout = replace(layout or LogLayout.euroc(), topic=topic)
    name = path.name.lower()
    if path.is_dir() or name.endswith(BAG_SUFFIXES):
        from imucal.io.bags import read_bag

        raw = read_bag(path, layout=layout)
    elif name.endswith(".parquet"):
        raw = read_parquet(path, layout, listener)
    else:
        # this module's BLOCK_BYTES, looked up now (tests set it to force small blocks)
        raw = read_text(path, layout, block_bytes=BLOCK_BYTES)
    return _finish(raw, path, unit, max_interval_factor)


def _finish(raw: RawLog, path: Path, unit: str | None, max_interval_factor: float) -> LogInspection:
    """Units converted, gaps found: the :class:`LogInspection` of any reader's columns."""
    n = raw.t_ns.shape[0]
    if n == 0:
        raise LogError("no samples in the log", path=path)
    notes = list(raw.notes)
    gyro_unit, accel_unit = _convert_units(raw, notes)
    median_ns = median_interval_ns(raw.t_ns)  # once: gaps, the error, the log's rate
    gaps = find_gaps(raw.t_ns, max_interval_factor=max_interval_factor, median_ns=median_ns)
    gap_lines = [raw.where.line(g.index + 1) for g in gaps]
    gap_error: LogError | None = None
    if gaps:
        gap_error = _gap_error(raw, gaps, gap_lines[0], path, max_interval_factor, median_ns)
        total = sum(g.duration_s for g in gaps)
        notes.append(
            f"{len(gaps)} gap{'s' if len(gaps) > 1 else ''} in the timestamps, {total:.6g} s in all"
        )
    log = ImuLog(
        unit=unit or unit_name_from_path(path),
        t_ns=raw.t_ns,
        accel=raw.accel,
        gyro=raw.gyro,
        temperature=raw.temperature,
        source=path,
        accel_unit=accel_unit,  # type: ignore[arg-type]
        gyro_unit=gyro_unit,  # type: ignore[arg-type]
        notes=tuple(notes),
    )
    if n > 1:
        # the value ImuLog.median_interval_ns (a cached property) would compute again
        log.__dict__["median_interval_ns"] = median_ns
    return LogInspection(log, gaps, gap_lines, gap_error)


def _convert_units(raw: RawLog, notes: list[str]) -> tuple[str, str]:
    """deg/s to rad/s and g to m/s² in place (a note each); returns the gyroscope and
    accelerometer units of the log (``counts`` stay counts)."""
    gyro_unit = "rad/s"
    if raw.gyro is not None:
        if raw.gyro_unit == "deg/s":
            raw.gyro *= DEG_TO_RAD
            notes.append("gyroscope converted from deg/s to rad/s")
        elif raw.gyro_unit == "counts":
            gyro_unit = "counts"
    accel_unit = "m/s^2"
    if raw.accel_unit == "g":
        raw.accel *= STANDARD_GRAVITY
        notes.append("accelerometer converted from g to m/s^2 (9.80665 m/s^2 per g)")
    elif raw.accel_unit == "counts":
        accel_unit = "counts"
    return gyro_unit, accel_unit


def _gap_error(
    raw: RawLog,
    gaps: list[Gap],
    line: int | None,
    path: Path,
    max_interval_factor: float,
    median_ns: float,
) -> LogError:
    """The error for the first of ``gaps`` (at ``line`` of a text log; ``median_ns`` the
    median interval)."""
    gap = gaps[0]
    median_s = median_ns * 1e-9
    where = raw.where.describe(gap.index + 1)
    return LogError(
        f"{where + ': ' if where else ''}gap of {gap.duration_s:.6g} s before "
        f"t = {gap.end_ns} ns ({(gap.end_ns - raw.t_ns[0]) * 1e-9:.6g} s after the "
        f"start; the previous sample is t = {gap.start_ns} ns), more than "
        f"{max_interval_factor:g} x the median interval {median_s:.6g} s"
        f" ({len(gaps)} gap{'s' if len(gaps) > 1 else ''} in all); allow gaps to "
        "accept them (--allow-gaps)",
        path=path,
        line=line,
    )


__all__ = [
    "ACCEL_COLUMNS",
    "BAG_SUFFIXES",
    "BLOCK_BYTES",
    "GYRO_COLUMNS",
    "TEMPERATURE_COLUMN",
    "TIMESTAMP_COLUMN",
    "Locator",
    "LogInspection",
    "RawLog",
    "RowLocator",
    "arrow_to_numpy",
    "inspect_log",
    "read_log",
]

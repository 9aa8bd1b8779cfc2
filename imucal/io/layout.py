"""How a log file that is not in the EuRoC layout is laid out (SPEC §1: explicit options).

A :class:`LogLayout` names the columns (by header name or 0-based index), the units of
time, rate and acceleration, the delimiter and the lines before the data. Nothing in it
is guessed: :func:`imucal.io.readers.read_log` applies it as given and reports what does
not fit.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

from imucal.constants import STANDARD_GRAVITY as STANDARD_GRAVITY  # re-exported
from imucal.io.logs import ACCEL_COLUMNS, GYRO_COLUMNS, TEMPERATURE_COLUMN, TIMESTAMP_COLUMN

Column = str | int
"""A column by header name, or by 0-based position (an ``int``)."""

Triple = tuple[Column, Column, Column]

GyroInputUnit = Literal["rad/s", "deg/s", "counts"]
AccelInputUnit = Literal["m/s^2", "g", "counts"]
TimeSource = Literal["header", "record"]

DEG_TO_RAD = math.pi / 180.0

TIME_UNITS_NS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
_TIME_UNIT = re.compile(r"(\d*)\s*(s|ms|us|µs|ns)")


def time_unit_ns(unit: str) -> int:
    """Length of one tick of a time unit, in integer ns.

    ``unit`` is ``s``, ``ms``, ``us`` or ``ns``, optionally preceded by an integer
    count: ``100us`` is a tick of 100 µs (Xsens ``SampleTimeFine``).

    Raises
    ------
    ValueError
        For anything else.
    """
    match = _TIME_UNIT.fullmatch(unit.strip())
    if match is None:
        raise ValueError(f"time unit must be s, ms, us or ns (optionally like 100us), got {unit!r}")
    count = int(match.group(1)) if match.group(1) else 1
    if count < 1:
        raise ValueError(f"time unit count must be positive, got {unit!r}")
    return count * TIME_UNITS_NS[match.group(2).replace("µ", "u")]


@dataclass(frozen=True)
class LogLayout:
    """Layout of a text or Parquet log, or the topic and time of a ROS bag.

    Attributes
    ----------
    time_column
        Column of the timestamps (name or 0-based index).
    accel_columns
        The three accelerometer columns x, y, z.
    gyro_columns
        The three gyroscope columns, or ``None`` for an accelerometer-only unit.
    temperature_column
        Temperature column (°C), or ``None``.
    gyro_optional, temperature_optional
        Whether those columns may be missing from the file (then the log has no
        gyroscope / no temperature). When false, a missing column is an error.
    time_unit
        Unit of the time column: ``s``, ``ms``, ``us``, ``ns`` or a multiple like
        ``100us``. Decimal text is converted to int64 ns exactly (never through float).
    gyro_unit
        ``rad/s`` (kept), ``deg/s`` (converted to rad/s) or ``counts`` (kept, the log's
        ``gyro_unit`` is then ``"counts"``).
    accel_unit
        ``m/s^2`` (kept), ``g`` (converted with 9.80665 m/s² per g) or ``counts``.
    delimiter
        Single-character cell delimiter, or ``None`` for runs of spaces and tabs.
    comment
        Lines starting with this text (after leading blanks) are skipped, or ``None``.
    skip_rows
        Number of lines skipped unread at the top of the file, before the header.
    header
        Whether the first line after ``skip_rows`` and comments names the columns. Without
        a header every column must be given by index.
    topic
        ROS bags: the ``sensor_msgs/msg/Imu`` topic (needed when there are several).
    time_source
        ROS bags: ``header`` (``header.stamp`` of each message) or ``record`` (the time
        the bag recorded it).
    """

    time_column: Column = TIMESTAMP_COLUMN
    accel_columns: Triple = ACCEL_COLUMNS
    gyro_columns: Triple | None = GYRO_COLUMNS
    temperature_column: Column | None = None
    gyro_optional: bool = False
    temperature_optional: bool = False
    time_unit: str = "ns"
    gyro_unit: GyroInputUnit = "rad/s"
    accel_unit: AccelInputUnit = "m/s^2"
    delimiter: str | None = ","
    comment: str | None = None
    skip_rows: int = 0
    header: bool = True
    topic: str | None = None
    time_source: TimeSource = "header"

    def __post_init__(self) -> None:
        time_unit_ns(self.time_unit)
        if self.gyro_unit not in ("rad/s", "deg/s", "counts"):
            raise ValueError(f"gyro unit must be rad/s, deg/s or counts, got {self.gyro_unit!r}")
        if self.accel_unit not in ("m/s^2", "g", "counts"):
            raise ValueError(f"accel unit must be m/s^2, g or counts, got {self.accel_unit!r}")
        if self.delimiter is not None and (len(self.delimiter) != 1 or self.delimiter in "\r\n\"'"):
            raise ValueError(f"delimiter must be one character, got {self.delimiter!r}")
        if self.comment is not None and not self.comment.strip():
            raise ValueError("comment marker must not be empty")
        if self.skip_rows < 0:
            raise ValueError("skip_rows must be >= 0")
        if self.time_source not in ("header", "record"):
            raise ValueError(f"time source must be header or record, got {self.time_source!r}")
        if len(self.accel_columns) != 3 or (
            self.gyro_columns is not None and len(self.gyro_columns) != 3
        ):
            raise ValueError("accelerometer and gyroscope take three columns each (x, y, z)")
        if not self.header:
            named = [c for c in self.columns() if not isinstance(c, int)]
            if named:
                raise ValueError(f"without a header, columns must be indices; got {named[0]!r}")

    @classmethod
    def euroc(cls) -> LogLayout:
        """The EuRoC layout of SPEC §1: gyroscope and temperature columns optional."""
        return cls(
            temperature_column=TEMPERATURE_COLUMN, gyro_optional=True, temperature_optional=True
        )

    @property
    def tick_ns(self) -> int:
        """One unit of the time column, ns."""
        return time_unit_ns(self.time_unit)

    def columns(self) -> list[Column]:
        """All columns the layout reads, in the order time, gyro, accel, temperature."""
        out: list[Column] = [self.time_column]
        if self.gyro_columns is not None:
            out += list(self.gyro_columns)
        out += list(self.accel_columns)
        if self.temperature_column is not None:
            out.append(self.temperature_column)
        return out

    def is_euroc_columns(self) -> bool:
        """Whether the column names are the EuRoC ones (units may still differ)."""
        return (
            self.time_column == TIMESTAMP_COLUMN
            and tuple(self.accel_columns) == ACCEL_COLUMNS
            and (self.gyro_columns is None or tuple(self.gyro_columns) == GYRO_COLUMNS)
        )

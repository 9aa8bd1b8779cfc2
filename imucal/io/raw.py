"""Columns of a log as read, before unit conversion and gap checks, and where each sample
came from: what every reader (text in :mod:`imucal.io.text`, Parquet in
:mod:`imucal.io.parquet`, ROS bags in :mod:`imucal.io.bags`) returns to
:func:`imucal.io.readers.inspect_log`, so that the readers share it without importing
each other or the entry point.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imucal.errors import LogError
from imucal.io.logs import FloatArray, IntArray

__all__ = ["LineLocator", "Locator", "RawLog", "RowLocator", "check_increasing"]


@dataclass
class RawLog:
    """Columns as read, before unit conversion and gap checks (used by the readers).

    Attributes
    ----------
    t_ns
        Shape (N,), int64 ns, strictly increasing (checked by the reader).
    gyro, accel, temperature
        Shapes (N, 3), (N, 3), (N,) in the file's units; gyro/temperature may be None.
    where
        Maps a sample index to its location for messages (``line 12``, ``row 12``).
    notes
        Remarks that go into :attr:`ImuLog.notes`.
    gyro_unit, accel_unit
        Units of the stored values (``rad/s``/``deg/s``/``counts``, ``m/s^2``/``g``/``counts``).
    """

    t_ns: IntArray
    accel: FloatArray
    gyro: FloatArray | None
    temperature: FloatArray | None
    where: Locator
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s^2"
    notes: list[str] = field(default_factory=list)


class Locator:
    """Where sample ``i`` is in its file: a line number, a row or a message."""

    def line(self, index: int) -> int | None:
        """1-based line of sample ``index`` in the file, if the file has lines."""
        return None

    def describe(self, index: int) -> str:
        """Short text locating sample ``index`` for a message ("" when a line is known)."""
        return f"sample {index + 1}"


class RowLocator(Locator):
    """Samples are numbered rows (Parquet) or messages (bags)."""

    def __init__(self, what: str = "row") -> None:
        self.what = what

    def describe(self, index: int) -> str:
        return f"{self.what} {index + 1}"


class LineLocator(Locator):
    """Sample index -> line number, from runs of consecutive lines."""

    def __init__(self) -> None:
        self._row_starts: list[int] = []
        self._line_starts: list[int] = []
        self._explicit: list[IntArray | None] = []

    def add(self, row_start: int, first_line: int, lines: IntArray | None) -> None:
        """Rows from ``row_start`` on are lines ``first_line``, ``first_line + 1``, ...

        or, when ``lines`` is given, those lines (1-based) one per row.
        """
        self._row_starts.append(row_start)
        self._line_starts.append(first_line)
        self._explicit.append(lines)

    def line(self, index: int) -> int | None:
        k = bisect.bisect_right(self._row_starts, index) - 1
        if k < 0:
            return None
        lines = self._explicit[k]
        offset = index - self._row_starts[k]
        if lines is not None:
            return int(lines[offset])
        return self._line_starts[k] + offset

    def describe(self, index: int) -> str:
        return ""


def check_increasing(
    t_ns: IntArray, previous: int | None, row_start: int, where: Locator, path: Path
) -> None:
    """Raise on the first timestamp that repeats or goes backwards.

    Parameters
    ----------
    t_ns
        Shape (n,), int64 ns: a block of consecutive samples.
    previous
        The last timestamp before the block, if any.
    row_start
        Index of the block's first sample in the whole log.
    where
        Locates sample indices for the message.
    path
        The log file.

    Raises
    ------
    LogError
        Naming the line (or row/message) and both timestamps.
    """
    if t_ns.size == 0:
        return
    if (previous is None or t_ns[0] > previous) and bool(np.all(t_ns[1:] > t_ns[:-1])):
        return  # the usual case, without the concatenation and the steps below
    if previous is not None:
        t_ns = np.concatenate(([previous], t_ns))
        row_start -= 1
    steps = t_ns[1:] - t_ns[:-1]
    bad = np.flatnonzero(steps <= 0)
    if bad.size == 0:
        return
    k = int(bad[0])
    index = row_start + k + 1
    kind = "repeats the previous timestamp" if steps[k] == 0 else "goes backwards"
    prev_line = where.line(index - 1)
    where_text = where.describe(index)
    previous_where = f"line {prev_line}" if prev_line is not None else where.describe(index - 1)
    raise LogError(
        f"{where_text + ': ' if where_text else ''}timestamp {int(t_ns[k + 1])} ns {kind} "
        f"({int(t_ns[k])} ns on {previous_where}); timestamps must strictly increase",
        path=path,
        line=where.line(index),
    )

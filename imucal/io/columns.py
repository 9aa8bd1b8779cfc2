"""The columns a layout names in a log file, and the arrays they are read into.

:func:`resolve_columns` maps a :class:`~imucal.io.layout.LogLayout` onto the header of a
text or Parquet file (a :class:`ColumnPlan`: the file column of each quantity), with an
error naming the file and header line when a column is missing, repeated or out of
range. :class:`ColumnSink` collects the values of those columns, block by block, into
the preallocated arrays of a :class:`~imucal.io.raw.RawLog`. Both are shared by the text
reader (:mod:`imucal.io.text`) and the Parquet reader (:mod:`imucal.io.parquet`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from imucal.errors import LogError
from imucal.io.layout import Column, LogLayout
from imucal.io.logs import (
    ACCEL_COLUMNS,
    ACCEL_COUNTS_COLUMNS,
    GYRO_COLUMNS,
    GYRO_COUNTS_COLUMNS,
    TIMESTAMP_COLUMN,
    FloatArray,
    IntArray,
)
from imucal.io.raw import Locator, RawLog

__all__ = ["ColumnPlan", "ColumnSink", "resolve_columns", "shown_cell"]


@dataclass(frozen=True)
class ColumnPlan:
    """Resolved columns: file column index of each quantity, and names for messages.

    Attributes
    ----------
    n_columns
        Cells per line (or columns of the Parquet schema).
    names
        Header name of each column, ``"column k"`` where the header has none.
    time, gyro, accel, temperature
        0-based file column of the timestamp, gyroscope x, y, z (``None``: no
        gyroscope), accelerometer x, y, z and temperature (``None``: none).
    layout
        The layout the columns were resolved from (its units, delimiter, comment).
    """

    n_columns: int
    names: list[str]
    time: int
    gyro: list[int] | None
    accel: list[int]
    temperature: int | None
    layout: LogLayout

    @property
    def value_columns(self) -> list[int]:
        """File columns of the float values, in the order gyro, accel, temperature."""
        cols = list(self.gyro or []) + list(self.accel)
        if self.temperature is not None:
            cols.append(self.temperature)
        return cols


def shown_cell(cell: str, limit: int = 40) -> str:
    """A cell for a message: ASCII-escaped (no raw binary on a terminal), cut to ``limit``."""
    return ascii(cell[:limit]) + ("..." if len(cell) > limit else "")


def _binary(cell: str) -> bool:
    """Whether a header cell holds bytes no text log has (undecodable or control)."""
    return any(ch == "\ufffd" or (ord(ch) < 32 and ch not in "\t\r\n") for ch in cell)


def _layout_hint(found: Sequence[str]) -> str:
    shown = ", ".join(shown_cell(c) for c in found[:12]) + (" ..." if len(found) > 12 else "")
    hint = (
        f"columns found: {shown}. These are not the EuRoC columns of SPEC §1 "
        f"({TIMESTAMP_COLUMN!r}, 'w_RS_S_x [rad s^-1]'..., 'a_RS_S_x [m s^-2]'...); "
        "for another layout name the columns and units explicitly (command options "
        "--time-column, --accel-columns, --gyro-columns, --time-unit, --gyro-unit, "
        "--accel-unit, --delimiter, --comment, --skip-rows)"
    )
    if len(found) == 1 and re.search(r"[\t ;]", found[0]):
        hint += "; the header has one column only: is the delimiter a tab, ';' or whitespace?"
    return hint


def _counts_columns(
    lay: LogLayout, names: list[str], path: Path, header_line: int | None
) -> LogLayout:
    """The layout for EuRoC columns that the header declares in raw counts.

    ``LogWriter`` writes ADC counts under ``w_RS_S_x [counts]`` / ``a_RS_S_x [counts]``;
    where the layout asks for the EuRoC SI columns and the header has the counts ones
    instead, they are read as counts (the header says so: nothing is guessed). A
    conversion asked for explicitly (deg/s, g) contradicts the header and is an error.
    """
    changes: dict[str, Any] = {}
    for sensor, si, counts, unit, converted in (
        ("accel", ACCEL_COLUMNS, ACCEL_COUNTS_COLUMNS, lay.accel_unit, "g"),
        ("gyro", GYRO_COLUMNS, GYRO_COUNTS_COLUMNS, lay.gyro_unit, "deg/s"),
    ):
        columns = getattr(lay, f"{sensor}_columns")
        if columns is None or tuple(columns) != si:
            continue
        if counts[0] not in names or si[0] in names:
            continue
        if unit == converted:
            raise LogError(
                f"the header names {counts[0]!r}: raw counts, but the {sensor} unit "
                f"given is {converted}; drop the unit option or give 'counts'",
                path=path,
                line=header_line,
            )
        changes[f"{sensor}_columns"] = counts
        changes[f"{sensor}_unit"] = "counts"
    return replace(lay, **changes) if changes else lay


@dataclass(frozen=True)
class _Header:
    """A file's header cells (stripped) with what a message about them needs."""

    names: list[str]
    layout: LogLayout
    explicit: bool  # the caller gave a layout (not the EuRoC default)
    path: Path
    line: int | None

    def error(self, message: str) -> LogError:
        return LogError(message, path=self.path, line=self.line)

    def index(self, col: Column, what: str, required: bool = True) -> int | None:
        """File column of ``col`` (a name or an index); ``None`` if optional and absent."""
        n_columns = len(self.names)
        if isinstance(col, int):
            if not 0 <= col < n_columns:
                raise self.error(
                    f"{what} column index {col} is outside the {n_columns} columns "
                    "(indices count from 0)"
                )
            return col
        if col in self.names:
            return self.names.index(col)
        if not required:
            return None
        if not self.explicit or self.layout.is_euroc_columns():
            if any(_binary(c) for c in self.names[:12]):
                raise self.error(
                    "not a text log: the first line is binary data (a corrupt or mis-named file?)"
                )
            raise self.error(f"missing column {col!r}; {_layout_hint(self.names)}")
        shown = ", ".join(shown_cell(c) for c in self.names[:20])
        raise self.error(f"{what} column {col!r} not in the header; columns found: {shown}")

    def gyro(self) -> list[int] | None:
        """The three gyroscope columns, ``None`` without (all absent and optional)."""
        lay = self.layout
        if lay.gyro_columns is None:
            return None
        required = not lay.gyro_optional
        found = [self.index(c, "gyroscope", required=required) for c in lay.gyro_columns]
        present = [f for f in found if f is not None]
        if len(present) == 3:
            return present
        if present:
            missing = [c for c, f in zip(lay.gyro_columns, found, strict=True) if f is None]
            raise self.error(
                f"gyroscope columns incomplete: missing {', '.join(repr(m) for m in missing)}"
            )
        return None


def resolve_columns(
    names: list[str], layout: LogLayout | None, path: Path, header_line: int | None
) -> ColumnPlan:
    """Map the layout's columns onto the file's header ``names``.

    Parameters
    ----------
    names
        The header's cells (``""`` each for a file without header).
    layout
        The layout given, or ``None`` for the EuRoC columns (gyroscope and temperature
        optional; EuRoC columns in raw counts recognised by their header names).
    path, header_line
        For messages: the file and the 1-based line of its header (``None``: none).

    Raises
    ------
    LogError
        A missing, out-of-range or repeated column, or an incomplete gyroscope.
    """
    stripped = [n.strip() for n in names]
    lay = _counts_columns(
        layout if layout is not None else LogLayout.euroc(), stripped, path, header_line
    )
    header = _Header(stripped, lay, layout is not None, path, header_line)
    time = header.index(lay.time_column, "time")
    assert time is not None
    accel = [header.index(c, "accelerometer") for c in lay.accel_columns]
    gyro = header.gyro()
    temperature = None
    if lay.temperature_column is not None:
        temperature = header.index(
            lay.temperature_column, "temperature", required=not lay.temperature_optional
        )
    # one series read into the three slots (``--column``): the same column three times
    series = gyro is None and len(set(accel)) == 1
    used = [
        time,
        *(gyro or []),
        *(accel[:1] if series else accel),
        *([] if temperature is None else [temperature]),
    ]
    if len(set(used)) != len(used):
        raise header.error("the layout names the same column twice")
    display = [s if s else f"column {k}" for k, s in enumerate(stripped)]
    return ColumnPlan(
        len(stripped),
        display,
        time,
        gyro,
        [int(a) for a in accel if a is not None],
        temperature,
        lay,
    )


class ColumnSink:
    """Output arrays that grow by blocks (capacity from an estimate, grown if short).

    Parameters
    ----------
    plan
        Which quantities the log has (a gyroscope, a temperature).
    capacity
        Rows expected (at least 1024 are allocated).
    """

    def __init__(self, plan: ColumnPlan, capacity: int) -> None:
        self.rows = 0
        self.n_gyro = 3 if plan.gyro is not None else 0
        self.has_temperature = plan.temperature is not None
        self._allocate(max(capacity, 1024))

    def _allocate(self, capacity: int) -> None:
        self.capacity = capacity
        self.t_ns = np.empty(capacity, dtype=np.int64)
        self.gyro = np.empty((capacity, 3)) if self.n_gyro else None
        self.accel = np.empty((capacity, 3))
        self.temperature = np.empty(capacity) if self.has_temperature else None

    def _grow(self, needed: int) -> None:
        old = (self.t_ns, self.gyro, self.accel, self.temperature)
        rows = self.rows
        self._allocate(max(needed, self.capacity + self.capacity // 2))
        self.t_ns[:rows] = old[0][:rows]
        if self.gyro is not None and old[1] is not None:
            self.gyro[:rows] = old[1][:rows]
        self.accel[:rows] = old[2][:rows]
        if self.temperature is not None and old[3] is not None:
            self.temperature[:rows] = old[3][:rows]

    def append(self, t_ns: IntArray, columns: Sequence[FloatArray]) -> None:
        """Add ``n`` rows: times (n,) int64 ns and the value columns (n,) each in plan
        order (gyro x, y, z, accel x, y, z, temperature), in the file's units."""
        n = t_ns.shape[0]
        stop = self.rows + n
        if stop > self.capacity:
            self._grow(stop)
        sl = slice(self.rows, stop)
        self.t_ns[sl] = t_ns
        if self.gyro is not None:
            for j in range(3):
                self.gyro[sl, j] = columns[j]
        for j in range(3):
            self.accel[sl, j] = columns[self.n_gyro + j]
        if self.temperature is not None:
            self.temperature[sl] = columns[self.n_gyro + 3]
        self.rows = stop

    def slots(self) -> list[tuple[str, int, FloatArray]]:
        """The destination of each value column in plan order (gyro x, y, z, accel x, y,
        z, temperature): (sensor, axis, the column of its array, shape (capacity,)), for a
        reader that fills the arrays column by column (then sets ``rows``)."""
        out: list[tuple[str, int, FloatArray]] = []
        if self.gyro is not None:
            out += [("gyroscope", j, self.gyro[:, j]) for j in range(3)]
        out += [("accelerometer", j, self.accel[:, j]) for j in range(3)]
        if self.temperature is not None:
            out.append(("temperature", 0, self.temperature))
        return out

    def sensor(self, name: str) -> FloatArray:
        """The (capacity, 3) array of ``"gyroscope"`` or ``"accelerometer"``."""
        values = self.gyro if name == "gyroscope" else self.accel
        assert values is not None
        return values

    def finish(self, plan: ColumnPlan, locator: Locator) -> RawLog:
        """The arrays cut to the rows read (copied when much capacity is unused)."""
        rows = self.rows

        def cut(a: Any) -> Any:
            if a is None:
                return None
            return a[:rows].copy() if self.capacity > 1.25 * rows + 4096 else a[:rows]

        return RawLog(
            t_ns=cut(self.t_ns),
            accel=cut(self.accel),
            gyro=cut(self.gyro),
            temperature=cut(self.temperature),
            where=locator,
            gyro_unit=plan.layout.gyro_unit,
            accel_unit=plan.layout.accel_unit,
        )

"""Text log lines parsed one line and one cell at a time, exactly.

The exact path of the text reader (:mod:`imucal.io.text`): it reads what pyarrow
rejected, or names the first bad line and cell. Timestamps in ticks other than 1 ns are
converted with :mod:`decimal` (correctly rounded, never through float64).
"""

from __future__ import annotations

import csv
import decimal
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imucal.errors import LogError
from imucal.io.columns import ColumnPlan, shown_cell
from imucal.io.logs import FloatArray, IntArray

__all__ = ["Block", "is_comment", "parse_exact", "split_cells"]

_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INT = re.compile(r"[+-]?\d+")
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


@dataclass
class Block:
    """Rows parsed from a block of lines.

    Attributes
    ----------
    t_ns
        Shape (n,), int64 ns.
    columns
        Shape (n,) each, float64 in the file's units, in ``ColumnPlan.value_columns``
        order.
    """

    t_ns: IntArray
    columns: list[FloatArray]


def split_cells(text: str, delimiter: str | None) -> list[str]:
    """The cells of one line (``delimiter`` ``None``: runs of whitespace)."""
    if delimiter is None:
        return text.split()
    try:
        return next(csv.reader([text], delimiter=delimiter))
    except csv.Error:  # e.g. a cell beyond the csv module's field limit
        return text.split(delimiter)


def is_comment(text: str, comment: str | None) -> bool:
    """Whether a line is a comment (starts, after blanks, with the marker)."""
    return comment is not None and text.lstrip().startswith(comment)


def parse_exact(data: bytes, first_line: int, plan: ColumnPlan, path: Path) -> Block:
    """Line-by-line parse of a block: reads it or raises on the first bad line.

    Parameters
    ----------
    data
        Whole lines (``\\n``-terminated) of the file.
    first_line
        1-based line number of the first of them.
    plan, path
        The columns to read, and the file for messages.

    Raises
    ------
    LogError
        An empty line, a wrong cell count, or a cell that is not a (finite) number or
        a timestamp, naming the file and line.
    """
    lay = plan.layout
    tick = lay.tick_ns
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    t_list: list[int] = []
    v_list: list[list[float]] = []
    cols = plan.value_columns
    for k, raw_line in enumerate(lines):
        line = first_line + k
        text = raw_line.decode("utf-8", errors="replace").rstrip("\r")
        if is_comment(text, lay.comment):
            continue
        cells = _line_cells(text, plan, path, line)
        t_list.append(_time_cell(cells[plan.time].strip(), tick, plan.names[plan.time], path, line))
        v_list.append([_float_cell(cells[c].strip(), plan.names[c], path, line) for c in cols])
    values = np.array(v_list, dtype=np.float64).reshape(len(v_list), len(cols))
    return Block(np.array(t_list, dtype=np.int64), [values[:, j] for j in range(len(cols))])


def _line_cells(text: str, plan: ColumnPlan, path: Path, line: int) -> list[str]:
    """The cells of a data line, as many as the header's."""
    if not text.strip():
        raise LogError(f"empty line; expected {plan.n_columns} cells", path=path, line=line)
    try:
        cells = split_cells(text, plan.layout.delimiter)
    except csv.Error as exc:
        raise LogError(f"cannot split the line: {exc}", path=path, line=line) from exc
    if len(cells) != plan.n_columns:
        raise LogError(
            f"expected {plan.n_columns} cells (as the header), got {len(cells)}",
            path=path,
            line=line,
        )
    return cells


def _float_cell(cell: str, name: str, path: Path, line: int) -> float:
    if _FLOAT.fullmatch(cell):
        value = float(cell)
        if np.isfinite(value):
            return value
    if not cell:
        raise LogError(f"column {name!r}: empty cell, expected a number", path=path, line=line)
    if _NONFINITE.fullmatch(cell):
        raise LogError(
            f"column {name!r}: expected a finite number, got {shown_cell(cell)}",
            path=path,
            line=line,
        )
    raise LogError(
        f"column {name!r}: expected a number, got {shown_cell(cell)}", path=path, line=line
    )


def _time_cell(cell: str, tick: int, name: str, path: Path, line: int) -> int:
    if not cell:
        raise LogError(f"column {name!r}: empty timestamp", path=path, line=line)
    if tick == 1:
        if not _INT.fullmatch(cell):
            raise LogError(
                f"column {name!r}: expected integer nanoseconds, got {shown_cell(cell)} "
                "(for another time unit give it explicitly, e.g. --time-unit s)",
                path=path,
                line=line,
            )
        value = int(cell)
    else:
        if not _DECIMAL.fullmatch(cell):
            raise LogError(
                f"column {name!r}: expected a time in ticks of {tick} ns, got {shown_cell(cell)}",
                path=path,
                line=line,
            )
        exact = decimal.Decimal(cell) * tick
        value = int(exact.to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
    if not -(2**63) <= value < 2**63:
        raise LogError(
            f"column {name!r}: timestamp {cell!r} does not fit int64 nanoseconds",
            path=path,
            line=line,
        )
    return value

"""Read IMU logs from files into :class:`~imucal.io.logs.ImuLog` (SPEC §1).

``read_log`` is the one entry point every command uses. It validates what it reads and
reports problems with file and line; nothing is silently dropped, reordered or
interpolated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from imucal.errors import LogError
from imucal.io.logs import (
    ACCEL_COLUMNS,
    GYRO_COLUMNS,
    TEMPERATURE_COLUMN,
    TIMESTAMP_COLUMN,
    ImuLog,
    unit_name_from_path,
)


def read_log(path: Path, *, unit: str | None = None) -> ImuLog:
    """Read a EuRoC-layout log (``.csv``, ``.csv.gz`` or ``.parquet``).

    Parameters
    ----------
    path
        The log file.
    unit
        Unit name; default: the file stem.

    Returns
    -------
    ImuLog
        Timestamps int64 ns, gyro (N, 3) rad/s or ``None``, accel (N, 3) m/s².

    Raises
    ------
    LogError
        Missing file or columns, non-numeric or empty cells, timestamps that repeat or go
        backwards — each naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        raise LogError("no such file", path=path)
    name = path.name.lower()
    if name.endswith(".parquet"):
        frame = pd.read_parquet(path)
        line_offset = None
    elif name.endswith(".csv") or name.endswith(".csv.gz"):
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
        line_offset = 2  # header is line 1
    else:
        raise LogError("unknown log format: expected .csv, .csv.gz or .parquet", path=path)
    columns = [c.strip() for c in frame.columns]
    frame.columns = columns
    if TIMESTAMP_COLUMN not in columns:
        raise LogError(f"missing column {TIMESTAMP_COLUMN!r}", path=path, line=1)
    for col in ACCEL_COLUMNS:
        if col not in columns:
            raise LogError(f"missing column {col!r}", path=path, line=1)
    has_gyro = any(c in columns for c in GYRO_COLUMNS)
    if has_gyro:
        for col in GYRO_COLUMNS:
            if col not in columns:
                raise LogError(f"missing column {col!r}", path=path, line=1)

    def numeric(col: str) -> np.ndarray:
        values = pd.to_numeric(frame[col], errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            row = int(bad[0])
            line = None if line_offset is None else row + line_offset
            cell = frame[col].iloc[row]
            raise LogError(
                f"column {col!r}: expected a number, got {cell!r}"
                + (f" ({bad.size} such cells)" if bad.size > 1 else ""),
                path=path,
                line=line,
            )
        return values

    timestamps = pd.to_numeric(frame[TIMESTAMP_COLUMN], errors="coerce")
    bad_t = np.flatnonzero(timestamps.isna().to_numpy())
    if bad_t.size:
        row = int(bad_t[0])
        raise LogError(
            f"column {TIMESTAMP_COLUMN!r}: expected integer nanoseconds, "
            f"got {frame[TIMESTAMP_COLUMN].iloc[row]!r}",
            path=path,
            line=None if line_offset is None else row + line_offset,
        )
    t_ns = timestamps.to_numpy(dtype=np.int64)
    steps = np.diff(t_ns)
    bad_steps = np.flatnonzero(steps <= 0)
    if bad_steps.size:
        row = int(bad_steps[0]) + 1
        kind = "repeats" if steps[bad_steps[0]] == 0 else "goes backwards"
        raise LogError(
            f"timestamp {t_ns[row]} {kind} (previous {t_ns[row - 1]})",
            path=path,
            line=None if line_offset is None else row + line_offset,
        )
    accel = np.column_stack([numeric(c) for c in ACCEL_COLUMNS])
    gyro = np.column_stack([numeric(c) for c in GYRO_COLUMNS]) if has_gyro else None
    temperature = numeric(TEMPERATURE_COLUMN) if TEMPERATURE_COLUMN in columns else None
    return ImuLog(
        unit=unit or unit_name_from_path(path),
        t_ns=t_ns,
        accel=accel,
        gyro=gyro,
        temperature=temperature,
        source=path,
    )

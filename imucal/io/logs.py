"""IMU logs in memory (:class:`ImuLog`) and in the EuRoC CSV layout of SPEC §1.

Timestamps are int64 nanoseconds end to end. Gyroscope rates are rad/s and
accelerations m/s² unless the log says it holds raw counts (``*_unit == "counts"``),
which calibration accepts as they are.
"""

from __future__ import annotations

import functools
import gzip
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal

import numpy as np
import numpy.typing as npt

from imucal.errors import LogError
from imucal.io.atomic import atomic_path, check_writable

TIMESTAMP_COLUMN = "#timestamp [ns]"
GYRO_COLUMNS = ("w_RS_S_x [rad s^-1]", "w_RS_S_y [rad s^-1]", "w_RS_S_z [rad s^-1]")
ACCEL_COLUMNS = ("a_RS_S_x [m s^-2]", "a_RS_S_y [m s^-2]", "a_RS_S_z [m s^-2]")
TEMPERATURE_COLUMN = "temperature [degC]"
#: The EuRoC columns of a log in raw ADC counts: the unit in brackets says so.
GYRO_COUNTS_COLUMNS = ("w_RS_S_x [counts]", "w_RS_S_y [counts]", "w_RS_S_z [counts]")
ACCEL_COUNTS_COLUMNS = ("a_RS_S_x [counts]", "a_RS_S_y [counts]", "a_RS_S_z [counts]")

AccelUnit = Literal["m/s^2", "counts"]
GyroUnit = Literal["rad/s", "counts"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class ImuLog:
    """One inertial unit's samples.

    Attributes
    ----------
    unit
        Name of the unit (the log's file stem unless named otherwise).
    t_ns
        Sample times, shape (N,), int64 nanoseconds, strictly increasing.
    accel
        Specific force, shape (N, 3), m/s² in the sensor frame (or raw counts when
        ``accel_unit == "counts"``).
    gyro
        Angular rate, shape (N, 3), rad/s in the sensor frame (or counts), or ``None``
        for an accelerometer-only unit.
    temperature
        Shape (N,), °C, or ``None``.
    source
        The file the log was read from, if any.
    accel_unit, gyro_unit
        Units of ``accel`` and ``gyro``.
    """

    unit: str
    t_ns: IntArray
    accel: FloatArray
    gyro: FloatArray | None = None
    temperature: FloatArray | None = None
    source: Path | None = None
    accel_unit: AccelUnit = "m/s^2"
    gyro_unit: GyroUnit = "rad/s"
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        if self.t_ns.ndim != 1 or self.t_ns.dtype != np.int64:
            raise ValueError("t_ns must be a 1-D int64 array")
        if self.accel.shape != (n, 3):
            raise ValueError(f"accel must have shape ({n}, 3), got {self.accel.shape}")
        if self.gyro is not None and self.gyro.shape != (n, 3):
            raise ValueError(f"gyro must have shape ({n}, 3), got {self.gyro.shape}")
        if self.temperature is not None and self.temperature.shape != (n,):
            raise ValueError(f"temperature must have shape ({n},)")

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t_ns.shape[0])

    @property
    def has_gyro(self) -> bool:
        """Whether the unit has a gyroscope."""
        return self.gyro is not None

    @property
    def t_s(self) -> FloatArray:
        """Sample times in seconds relative to the first sample, shape (N,)."""
        return (self.t_ns - self.t_ns[0]).astype(np.float64) * 1e-9

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if self.n_samples > 1 else 0.0

    @functools.cached_property
    def median_interval_ns(self) -> float:
        """Median sampling interval, ns (computed once per log: a 24-h log has 8.64 M)."""
        if self.n_samples < 2:
            raise LogError("fewer than two samples: no sampling interval", path=self.source)
        from imucal.io.validation import median_interval_ns

        return median_interval_ns(self.t_ns)

    @property
    def dt_s(self) -> float:
        """Median sampling interval, s."""
        return self.median_interval_ns * 1e-9

    @property
    def rate_hz(self) -> float:
        """Sampling rate from the median interval, Hz."""
        return 1.0 / self.dt_s


def euroc_header(
    *,
    has_gyro: bool,
    has_temperature: bool,
    gyro_unit: GyroUnit = "rad/s",
    accel_unit: AccelUnit = "m/s^2",
) -> list[str]:
    """Column names of a EuRoC-layout log (SPEC §1) in file order.

    Raw counts are written under ``[counts]`` instead of the SI unit, so that the file
    says what it holds (``w_RS_S_x [counts]``, ``a_RS_S_x [counts]``).
    """
    columns = [TIMESTAMP_COLUMN]
    if has_gyro:
        columns += list(GYRO_COUNTS_COLUMNS if gyro_unit == "counts" else GYRO_COLUMNS)
    columns += list(ACCEL_COUNTS_COLUMNS if accel_unit == "counts" else ACCEL_COLUMNS)
    if has_temperature:
        columns.append(TEMPERATURE_COLUMN)
    return columns


def _log_suffix(path: Path) -> str:
    name = path.name.lower()
    for suffix in (".csv.gz", ".csv", ".parquet"):
        if name.endswith(suffix):
            return suffix
    raise LogError(
        "unknown log format: expected a name ending in .csv, .csv.gz or .parquet", path=path
    )


class LogWriter:
    """Write a log in chunks, in bounded memory, whole or not at all.

    Use as a context manager; the file appears under its name only when the block ends
    without an exception.

    Parameters
    ----------
    path
        Output file; the format follows its suffix (``.csv``, ``.csv.gz``, ``.parquet``).
        Gzip uses level 1: about 9 times faster than level 6 for files only ~10 % larger.
    has_gyro, has_temperature
        Which optional columns the log holds.
    force
        Overwrite an existing file.
    gyro_unit, accel_unit
        ``"counts"`` for raw ADC values: the header then names ``[counts]`` instead of
        rad/s and m/s².
    float_format
        Format of the float cells in CSV output: ``"%.<N>g"`` (values rounded to N
        significant digits, then written in their shortest form) or ``None`` (the
        shortest text that reads back to the identical float64). Parquet stores the
        float64 values exactly in either case.
    """

    def __init__(
        self,
        path: Path,
        *,
        has_gyro: bool = True,
        has_temperature: bool = False,
        force: bool = False,
        float_format: str | None = "%.10g",
        gyro_unit: GyroUnit = "rad/s",
        accel_unit: AccelUnit = "m/s^2",
    ) -> None:
        self.path = Path(path)
        self._digits = _significant_digits(float_format)
        self.has_gyro = has_gyro
        self.has_temperature = has_temperature
        self.force = force
        self.float_format = float_format
        self._suffix = _log_suffix(self.path)
        self._columns = euroc_header(
            has_gyro=has_gyro,
            has_temperature=has_temperature,
            gyro_unit=gyro_unit,
            accel_unit=accel_unit,
        )
        self._tmp_ctx: object | None = None
        self._tmp: Path | None = None
        self._text: IO[bytes] | None = None
        self._parquet: object | None = None
        self._last_t: int | None = None

    def __enter__(self) -> LogWriter:
        check_writable(self.path, force=self.force)
        ctx = atomic_path(self.path, force=self.force)
        self._tmp = ctx.__enter__()
        self._tmp_ctx = ctx
        if self._suffix == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            fields = [pa.field(TIMESTAMP_COLUMN, pa.int64())]
            fields += [pa.field(c, pa.float64()) for c in self._columns[1:]]
            self._schema = pa.schema(fields)
            self._parquet = pq.ParquetWriter(self._tmp, self._schema)
        else:
            # The temporary file keeps no .gz suffix, so open by the final name's format.
            text: IO[bytes] = (
                gzip.open(self._tmp, "wb", compresslevel=1)  # type: ignore[assignment]
                if self._suffix == ".csv.gz"
                else self._tmp.open("wb")
            )
            self._text = text
            text.write((",".join(self._columns) + "\n").encode("utf-8"))
        return self

    def append(
        self,
        t_ns: IntArray,
        accel: FloatArray,
        gyro: FloatArray | None = None,
        temperature: FloatArray | None = None,
    ) -> None:
        """Append a chunk of samples (shapes as in :class:`ImuLog`)."""
        if (gyro is None) == self.has_gyro:
            raise ValueError("gyro must be given exactly when the writer has a gyroscope")
        if (temperature is None) == self.has_temperature:
            raise ValueError("temperature must be given exactly when the writer has it")
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.ndim != 1:
            raise ValueError("t_ns must be one-dimensional")
        n = t_ns.size
        blocks = [] if gyro is None else [_as_triple(gyro, n, "gyro")]
        blocks.append(_as_triple(accel, n, "accel"))
        if temperature is not None:
            temp = np.asarray(temperature, dtype=np.float64)
            if temp.shape != (n,):
                raise ValueError(f"temperature must have shape ({n},), got {temp.shape}")
            blocks.append(temp[:, None])
        if n == 0:
            return
        if np.any(np.diff(t_ns) <= 0) or (self._last_t is not None and t_ns[0] <= self._last_t):
            raise ValueError("timestamps must strictly increase")
        self._last_t = int(t_ns[-1])
        values = np.hstack(blocks)
        import pyarrow as pa

        if self._parquet is not None:
            arrays = [_arrow(t_ns)] + [_arrow(values[:, j]) for j in range(values.shape[1])]
            self._parquet.write_table(  # type: ignore[attr-defined]
                pa.Table.from_arrays(arrays, schema=self._schema)
            )
            return
        assert self._text is not None
        import io

        import pyarrow.csv as pacsv

        if self._digits is not None:
            values = round_significant(values, self._digits)
        table = pa.Table.from_arrays(
            [_arrow(t_ns)] + [_arrow(values[:, j]) for j in range(values.shape[1])],
            names=[f"c{j}" for j in range(values.shape[1] + 1)],
        )
        buffer = io.BytesIO()
        pacsv.write_csv(
            table,
            buffer,
            pacsv.WriteOptions(include_header=False, quoting_style="none", batch_size=65536),
        )
        self._text.write(buffer.getbuffer())

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._text is not None:
            self._text.close()
        if self._parquet is not None:
            self._parquet.close()  # type: ignore[attr-defined]
        assert self._tmp_ctx is not None
        self._tmp_ctx.__exit__(exc_type, exc, tb)  # type: ignore[attr-defined]


def _arrow(values: npt.NDArray[np.int64] | FloatArray) -> Any:
    """A pyarrow array sharing a numpy column's data (``pa.array`` would import pandas)."""
    import pyarrow as pa

    column = np.ascontiguousarray(values)
    kind = pa.int64() if column.dtype == np.int64 else pa.float64()
    return pa.Array.from_buffers(kind, column.shape[0], [None, pa.py_buffer(column)])


def _significant_digits(float_format: str | None) -> int | None:
    if float_format is None:
        return None
    match = re.fullmatch(r"%\.(\d+)g", float_format)
    if match is None or not 1 <= int(match.group(1)) <= 17:
        raise ValueError(
            f"float_format must be '%.<N>g' with 1 <= N <= 17 or None, got {float_format!r}"
        )
    return int(match.group(1))


def _as_triple(values: FloatArray, n: int, name: str) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {array.shape}")
    return array


def round_significant(values: FloatArray, digits: int) -> FloatArray:
    """Round every element to ``digits`` significant decimal digits (like ``%.<digits>g``).

    The result is the float64 nearest to the rounded decimal, so its shortest text form
    has at most ``digits`` significant digits. Non-finite values pass through.

    Parameters
    ----------
    values
        Any shape, float64.
    digits
        Significant digits, 1..17.
    """
    x = np.asarray(values, dtype=np.float64)
    if digits >= 17:  # 17 significant digits identify every float64
        return x.copy()
    if digits == 16:  # the scaled integers below would pass 2**53: format each value
        flat = [float(f"{v:.16g}") for v in x.ravel()]
        return np.array(flat, dtype=np.float64).reshape(x.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        exponent = np.floor(np.log10(np.abs(x)))
    exponent[~np.isfinite(exponent)] = 0.0
    power = np.clip(digits - 1 - exponent, -300.0, 300.0)
    out = np.empty_like(x)
    up = power >= 0  # multiply and divide by an exact power of ten where possible
    scale = np.power(10.0, np.abs(power))
    with np.errstate(over="ignore", invalid="ignore"):
        out[up] = np.rint(x[up] * scale[up]) / scale[up]
        out[~up] = np.rint(x[~up] / scale[~up]) * scale[~up]
    # beyond 1e22 a power of ten is inexact in float64 (and subnormals, overflow): use text
    extreme = (np.abs(digits - 1 - exponent) > 22) | (~np.isfinite(out) & np.isfinite(x))
    for index in zip(*np.nonzero(extreme), strict=True):
        out[index] = float(f"{x[index]:.{digits}g}")
    keep = ~np.isfinite(x)
    out[keep] = x[keep]
    return out


def write_log(
    path: Path,
    log: ImuLog,
    *,
    force: bool = False,
    chunk_rows: int = 200_000,
    float_format: str | None = "%.10g",
) -> None:
    """Write ``log`` to ``path`` in the EuRoC layout (format by suffix), atomically.

    Parameters
    ----------
    path
        ``.csv``, ``.csv.gz`` or ``.parquet``.
    log
        The samples; values are written as they are (a log in counts keeps its counts,
        under ``[counts]`` column names).
    force
        Overwrite an existing file.
    chunk_rows
        Rows formatted per chunk (bounds the memory of the text formatting).
    float_format
        As in :class:`LogWriter`: ``"%.<N>g"`` or ``None`` for the exact shortest text.
    """
    with LogWriter(
        path,
        has_gyro=log.has_gyro,
        has_temperature=log.temperature is not None,
        force=force,
        float_format=float_format,
        gyro_unit=log.gyro_unit,
        accel_unit=log.accel_unit,
    ) as writer:
        for start in range(0, log.n_samples, chunk_rows):
            stop = start + chunk_rows
            writer.append(
                log.t_ns[start:stop],
                log.accel[start:stop],
                None if log.gyro is None else log.gyro[start:stop],
                None if log.temperature is None else log.temperature[start:stop],
            )


def unit_name_from_path(path: Path) -> str:
    """The unit name a log file stands for: its file stem without format suffixes."""
    name = Path(path).name
    for suffix in (".csv.gz", ".csv", ".parquet", ".bag", ".mcap", ".db3", ".txt"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return Path(path).stem

"""Joint-angle reference files (SPEC §2): what encoders in the joints measured.

CSV, header line included, one column per joint named after the joint in the mechanism
file, angles in radians::

    #timestamp [ns],base [rad],elbow [rad]
    1700000000000000000,0.0,0.0015339807878856412

Each value is the relative rotation of the joint's child body with respect to its parent
about the joint axis (right-handed). Timestamps are int64 nanoseconds and strictly
increase. ``.csv.gz`` is accepted and written by suffix. Reading validates every cell and
names the file and line (1-based, the header is line 1) of the first problem.
"""

from __future__ import annotations

import gzip
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from imucal.errors import InputError
from imucal.io.atomic import atomic_path
from imucal.io.gzipped import arrow_gzip_stream

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TIMESTAMP_COLUMN = "#timestamp [ns]"
ANGLE_SUFFIX = " [rad]"
_JOINT_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


@dataclass(frozen=True)
class JointAngles:
    """Joint angles against time, e.g. from absolute encoders.

    Attributes
    ----------
    t_ns
        Sample times, shape (K,), int64 nanoseconds, strictly increasing.
    angles_rad
        Joint name -> relative angle of the child body w.r.t. its parent about the joint
        axis (right-handed), shape (K,), rad. Insertion order is the file's column order.
    """

    t_ns: IntArray
    angles_rad: dict[str, FloatArray]

    def __post_init__(self) -> None:
        t_ns = np.asarray(self.t_ns)
        if t_ns.ndim != 1 or t_ns.dtype != np.int64:
            raise ValueError("t_ns must be a 1-D int64 array")
        for name, values in self.angles_rad.items():
            if np.shape(values) != t_ns.shape:
                raise ValueError(
                    f"angles of joint {name!r} have shape {np.shape(values)}, expected {t_ns.shape}"
                )

    @property
    def joints(self) -> list[str]:
        """Joint names in column order."""
        return list(self.angles_rad)

    @property
    def n_samples(self) -> int:
        """Number of samples K."""
        return int(self.t_ns.shape[0])


def _open_text(path: Path, mode: str) -> IO[str]:
    if path.name.lower().endswith(".gz"):
        return gzip.open(path, mode + "t", encoding="utf-8", newline="")  # type: ignore[return-value]
    return path.open(mode, encoding="utf-8", newline="")


def _parse_header(header: str, path: Path) -> list[str]:
    columns = [c.strip() for c in header.rstrip("\r\n").split(",")]
    if columns[0] != TIMESTAMP_COLUMN:
        raise InputError(
            f"first column must be {TIMESTAMP_COLUMN!r}, got {columns[0]!r}", path=path, line=1
        )
    if len(columns) < 2:
        raise InputError(
            "no joint columns: expected '#timestamp [ns],<joint> [rad],...'", path=path, line=1
        )
    joints: list[str] = []
    for column in columns[1:]:
        if not column.endswith(ANGLE_SUFFIX.strip()):
            raise InputError(
                f"column {column!r}: expected '<joint> [rad]' (angles in radians)",
                path=path,
                line=1,
            )
        name = column[: -len(ANGLE_SUFFIX.strip())].strip()
        if not _JOINT_NAME.fullmatch(name):
            raise InputError(f"column {column!r}: invalid joint name {name!r}", path=path, line=1)
        if name in joints:
            raise InputError(f"joint {name!r} appears twice", path=path, line=1)
        joints.append(name)
    return joints


def _parse_int(cell: str) -> int | None:
    text = cell.strip()
    if not text or not re.fullmatch(r"[+-]?\d+", text):
        return None
    value = int(text)
    if not -(2**63) <= value < 2**63:
        return None
    return value


def read_reference(path: Path) -> JointAngles:
    """Read a joint-angle reference CSV (SPEC §2).

    Parameters
    ----------
    path
        ``.csv`` or ``.csv.gz`` file.

    Returns
    -------
    JointAngles
        Timestamps int64 ns, shape (K,); angles rad, shape (K,) per joint.

    Raises
    ------
    InputError
        Missing file, bad header, wrong number of cells, empty, non-numeric or non-finite
        cells, timestamps that are not integers or do not strictly increase, no data rows —
        each naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path)
    if not path.is_file():
        raise InputError("not a regular file (a device or pipe cannot be a reference)", path=path)
    fast = _read_reference_arrow(path)
    if fast is not None:
        _check_increasing(fast[0], path)
        return JointAngles(t_ns=fast[0], angles_rad=fast[1])
    # a file pyarrow's strict parse does not take whole: every cell checked here, and the
    # first problem named by line
    try:
        with _open_text(path, "r") as handle:
            text = handle.read()
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from exc
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise InputError("empty file: expected a header line", path=path)
    joints = _parse_header(lines[0], path)
    n_cols = len(joints) + 1
    rows = lines[1:]
    if not rows:
        raise InputError("no data rows after the header", path=path, line=1)
    cells = [row.split(",") for row in rows]
    for i, row_cells in enumerate(cells):
        if len(row_cells) != n_cols:
            raise InputError(
                f"expected {n_cols} cells, got {len(row_cells)}", path=path, line=i + 2
            )
    table = np.array(cells, dtype=object)
    t_ns = _timestamps(table[:, 0], path)
    angles: dict[str, FloatArray] = {}
    for j, name in enumerate(joints):
        angles[name] = _angles(table[:, j + 1], name, path)
    _check_increasing(t_ns, path)
    return JointAngles(t_ns=t_ns, angles_rad=angles)


def _check_increasing(t_ns: IntArray, path: Path) -> None:
    steps = np.diff(t_ns)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        what = "repeats" if steps[bad[0]] == 0 else "goes backwards"
        raise InputError(
            f"timestamp {int(t_ns[k])} {what} (previous {int(t_ns[k - 1])}); "
            "timestamps must strictly increase",
            path=path,
            line=k + 2,
        )


def _read_reference_arrow(path: Path) -> tuple[IntArray, dict[str, FloatArray]] | None:
    """The timestamps and angles of a well-formed reference file, parsed by pyarrow's
    CSV reader (one thread; 5x less CPU than the cell-by-cell parse), or ``None`` when
    the file is not plainly well formed, for :func:`read_reference`'s own parse to name
    the problem.

    Strict: no quoting, no empty lines, no empty or null cells, decimal integer
    timestamps (converted by the same numpy code as the cell-by-cell parse) and finite
    decimal angles only; anything else (a cell with spaces, a missing cell, an
    unreadable header, ...) returns ``None``. Both parsers round a decimal to the
    nearest float64, so the values are the same.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        with _open_text(path, "r") as handle:
            header = handle.readline()
        joints = _parse_header(header, path)
    except (OSError, UnicodeDecodeError, EOFError, InputError):
        return None
    names = [TIMESTAMP_COLUMN, *(f"{j}{ANGLE_SUFFIX}" for j in joints)]
    # the timestamps as text, converted as the cell-by-cell parse does (pyarrow's own
    # integer parse would take hexadecimal)
    types = {name: pa.float64() for name in names[1:]} | {TIMESTAMP_COLUMN: pa.string()}
    try:
        with _arrow_input(path) as source:
            table = pacsv.read_csv(
                source,
                read_options=pacsv.ReadOptions(use_threads=False, skip_rows=1, column_names=names),
                parse_options=pacsv.ParseOptions(quote_char=False, ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(
                    column_types=types,
                    null_values=[],
                    strings_can_be_null=False,
                    quoted_strings_can_be_null=False,
                ),
            )
    except (OSError, ValueError, EOFError, UnicodeDecodeError, pa.ArrowException):
        return None
    if table.num_rows == 0 or any(column.null_count for column in table.columns):
        return None
    try:
        t_ns = _timestamps(np.array(table.column(0).to_pylist(), dtype=object), path)
    except InputError:
        return None
    angles: dict[str, FloatArray] = {}
    for j, name in enumerate(joints):
        values = _chunks_to_numpy(table.column(j + 1), np.float64)
        if not np.all(np.isfinite(values)):
            return None
        angles[name] = values
    return t_ns, angles


def _timestamps(column: npt.NDArray[np.object_], path: Path) -> IntArray:
    try:
        stripped = np.char.strip(column.astype(str))
        if not np.all(np.char.isdigit(np.char.lstrip(stripped, "+-"))):
            raise ValueError
        return stripped.astype(np.int64)
    except (ValueError, OverflowError):
        for i, cell in enumerate(column):
            if _parse_int(str(cell)) is None:
                shown = str(cell).strip()
                raise InputError(
                    f"timestamp {shown!r}: expected integer nanoseconds"
                    if shown
                    else "empty timestamp cell: expected integer nanoseconds",
                    path=path,
                    line=i + 2,
                ) from None
        raise InputError("timestamps: expected integer nanoseconds", path=path) from None


def _angles(column: npt.NDArray[np.object_], name: str, path: Path) -> FloatArray:
    try:
        values = np.char.strip(column.astype(str)).astype(np.float64)
    except ValueError:
        values = None
    if values is not None and np.all(np.isfinite(values)):
        return values
    for i, cell in enumerate(column):
        shown = str(cell).strip()
        try:
            value = float(shown)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            problem = "empty cell" if not shown else f"{shown!r} is not a finite number"
            raise InputError(
                f"joint {name!r}: {problem}; expected an angle in rad", path=path, line=i + 2
            )
    raise AssertionError("unreachable")  # pragma: no cover


def write_reference(path: Path, ref: JointAngles, *, force: bool = False) -> None:
    """Write ``ref`` as a SPEC §2 CSV, atomically (``.csv.gz`` by suffix).

    Angles are written with shortest round-trip precision, so reading the file back
    gives the same float64 values.

    Parameters
    ----------
    path
        Output file.
    ref
        Timestamps (K,) int64 ns, strictly increasing; angles (K,) rad per joint.
    force
        Overwrite an existing file.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is false.
    ValueError
        If ``ref`` has no joints, an invalid joint name, non-finite angles or timestamps
        that do not strictly increase.
    """
    path = Path(path)
    _check_writable_reference(ref)
    header = TIMESTAMP_COLUMN + "".join(f",{name}{ANGLE_SUFFIX}" for name in ref.angles_rad)
    columns = [list(map(str, ref.t_ns.tolist()))]
    columns += [list(map(repr, np.asarray(v, dtype=np.float64).tolist())) for v in _values(ref)]
    body = "\n".join(",".join(cells) for cells in zip(*columns, strict=True))
    with atomic_path(path, force=force) as tmp:
        if path.name.lower().endswith(".gz"):
            with gzip.open(tmp, "wt", encoding="utf-8", newline="\n") as handle:
                handle.write(header + "\n" + body + ("\n" if body else ""))
        else:
            with tmp.open("w", encoding="utf-8", newline="\n") as handle:
                handle.write(header + "\n" + body + ("\n" if body else ""))


def _values(ref: JointAngles) -> list[FloatArray]:
    return [np.asarray(v, dtype=np.float64) for v in ref.angles_rad.values()]


def _check_writable_reference(ref: JointAngles) -> None:
    if not ref.angles_rad:
        raise ValueError("a joint-angle reference needs at least one joint")
    if ref.n_samples == 0:
        raise ValueError("a joint-angle reference needs at least one sample")
    for name in ref.angles_rad:
        if not _JOINT_NAME.fullmatch(name):
            raise ValueError(f"invalid joint name {name!r}")
    for name, values in zip(ref.angles_rad, _values(ref), strict=True):
        if not np.all(np.isfinite(values)):
            raise ValueError(f"joint {name!r}: non-finite angles")
    if np.any(np.diff(ref.t_ns) <= 0):
        raise ValueError("timestamps must strictly increase")


def joint_angles(t_ns: IntArray, angles_rad: Mapping[str, FloatArray]) -> JointAngles:
    """Build :class:`JointAngles` from arrays, converting dtypes (int64 ns, float64 rad)."""
    return JointAngles(
        t_ns=np.asarray(t_ns, dtype=np.int64),
        angles_rad={k: np.asarray(v, dtype=np.float64) for k, v in angles_rad.items()},
    )


# ------------------------------------------------------------------------------ truth

#: File names of a simulation's exact kinematics beside its ``mechanism.yaml``.
TRUTH_CSV_NAMES = ("truth.csv", "truth.csv.gz")


@dataclass(frozen=True)
class TruthKinematics:
    """Exact kinematics of a simulated run (``truth.csv`` of ``imucal simulate pendulum``).

    The columns are those of ``states.csv`` (``docs/formats.md``): ``<joint>.angle
    [rad]``, ``<unit>.r_x [m]`` .. ``<unit>.v_z [m s^-1]``, ``<body>.q_w`` .. ``q_z``.

    Attributes
    ----------
    path
        The file read.
    t_ns
        Shape (K,), int64 ns, strictly increasing.
    joint_angles_rad
        Joint -> (K,) true relative angle (unquantised), rad.
    positions_m, velocities_m_s
        Unit -> (K, 3) position (m) and velocity (m/s) in the reference frame.
    orientations
        Body -> (K, 4) body-to-reference quaternion (w, x, y, z).
    """

    path: Path
    t_ns: IntArray
    joint_angles_rad: dict[str, FloatArray]
    positions_m: dict[str, FloatArray]
    velocities_m_s: dict[str, FloatArray]
    orientations: dict[str, FloatArray]


def read_truth_kinematics(path: Path) -> TruthKinematics:
    """Read a simulation's ``truth.csv`` (or ``.csv.gz``).

    Raises
    ------
    InputError
        Missing file, a header without a timestamp column, a non-numeric cell (naming the
        line) or timestamps that do not strictly increase.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path=path)
    try:  # pyarrow's parser, not pandas (whose import alone costs the command 0.4 s)
        # only the columns the kinematics hold are converted (the simulator's file also
        # has the vectors u and the biases: a third of its cells, never read from here)
        used = [name for name in _header(path) if _kinematic_column(name)]
        # one thread: the parse of a few MB is short, and pyarrow's threads cost the
        # process more CPU than they save in time (0.23 s against 0.14 s here)
        with _arrow_input(path) as source:
            table = pacsv.read_csv(
                source,
                read_options=pacsv.ReadOptions(use_threads=False),
                convert_options=pacsv.ConvertOptions(
                    column_types={TIMESTAMP_COLUMN: pa.int64()},
                    include_columns=used if TIMESTAMP_COLUMN in used else None,
                ),
            )
    except (OSError, ValueError, EOFError, UnicodeDecodeError, pa.ArrowException) as exc:
        raise InputError(f"cannot read the simulation's truth: {exc}", path=path) from exc
    if TIMESTAMP_COLUMN not in table.column_names or table.num_rows < 2:
        raise InputError(
            f"expected a {TIMESTAMP_COLUMN!r} column and at least two rows", path=path, line=1
        )
    t_column = table.column(TIMESTAMP_COLUMN)
    if t_column.null_count:
        raise InputError(f"a {TIMESTAMP_COLUMN!r} cell is empty", path=path)
    t_ns = _chunks_to_numpy(t_column, np.int64)
    if np.any(np.diff(t_ns) <= 0):
        k = int(np.flatnonzero(np.diff(t_ns) <= 0)[0]) + 1
        raise InputError("timestamps must strictly increase", path=path, line=k + 2)
    columns = [c for c in table.column_names if c != TIMESTAMP_COLUMN]
    numbers: dict[str, FloatArray] = {}
    for name in columns:
        chunked = table.column(name)
        if pa.types.is_integer(chunked.type) or pa.types.is_floating(chunked.type):
            values = _chunks_to_numpy(chunked, np.float64)  # nulls become NaN
        else:  # text in a number column: the cells that are not numbers become NaN
            values = np.array([_as_float(v) for v in chunked.to_pylist()], dtype=np.float64)
        numbers[name] = values
    # the first row holding a non-finite cell, and its first such column (one column
    # at a time: no (K, C) temporary)
    first_bad = [
        (int(np.argmin(finite)), j)
        for j, finite in enumerate(np.isfinite(numbers[c]) for c in columns)
        if not finite.all()
    ]
    if first_bad:
        row, j = min(first_bad)
        raise InputError(
            f"simulation truth: column {columns[j]!r} is not a finite number",
            path=path,
            line=row + 2,
        )

    def block(names: list[str]) -> FloatArray:
        out: FloatArray = np.column_stack([numbers[n] for n in names])
        return out

    angles = {
        c[: -len(".angle [rad]")]: numbers[c].copy() for c in columns if c.endswith(".angle [rad]")
    }
    positions, velocities, orientations = {}, {}, {}
    for column in columns:
        if column.endswith(".r_x [m]") and column.count(".") == 1:
            unit = column[: -len(".r_x [m]")]
            positions[unit] = block([f"{unit}.r_{a} [m]" for a in "xyz"])
            velocities[unit] = block([f"{unit}.v_{a} [m s^-1]" for a in "xyz"])
        elif column.endswith(".q_w"):
            body = column[: -len(".q_w")]
            orientations[body] = block([f"{body}.q_{a}" for a in "wxyz"])
    return TruthKinematics(path, t_ns, angles, positions, velocities, orientations)


def _kinematic_column(name: str) -> bool:
    """Whether a ``truth.csv`` column is one :class:`TruthKinematics` holds: the
    timestamp, a joint angle, a unit's position or velocity, a body's quaternion."""
    if name == TIMESTAMP_COLUMN or name.endswith(".angle [rad]"):
        return True
    if name.count(".") != 1:  # <joint>.<unit>.u_x [m] and the like
        return False
    kind = name.split(".", 1)[1]
    return kind.startswith(("r_", "v_")) or kind in ("q_w", "q_x", "q_y", "q_z")


def _header(path: Path) -> list[str]:
    """The column names of a ``truth.csv`` (``.gz`` inflated): its first line split at
    commas; none when the line has quotes (the caller then converts every column)."""
    from imucal.io.gzipped import open_gzip

    with open_gzip(path) if path.name.lower().endswith(".gz") else path.open("rb") as raw:
        first = raw.readline()
    if b'"' in first:  # quoted names: let pyarrow's parser read them all
        return []
    return first.decode("utf-8", errors="replace").rstrip("\r\n").split(",")


def _arrow_input(path: Path) -> Any:
    """What pyarrow's CSV reader reads for ``path``: the file, or for ``.gz`` its bytes
    inflated by ISA-L when installed (:mod:`imucal.io.gzipped`)."""
    import pyarrow as pa

    if path.name.lower().endswith(".gz"):
        return arrow_gzip_stream(path)
    return pa.OSFile(str(path))


def _chunks_to_numpy(column: Any, dtype: Any) -> npt.NDArray[Any]:
    """A pyarrow ChunkedArray of numbers as one numpy array of ``dtype`` from its data
    buffers (pyarrow's own ``to_numpy`` imports pandas, 0.4 s); a float column's nulls
    (empty cells) become NaN."""
    import pyarrow as pa

    wanted = pa.from_numpy_dtype(np.dtype(dtype))
    if (
        column.type != wanted
        and not column.null_count
        and pa.types.is_integer(column.type)
        and np.dtype(dtype).kind == "f"
    ):
        # a column of whole numbers (e.g. a planar motion's z, all 0): numpy's
        # conversion, without importing pyarrow.compute for a cast
        whole = _chunks_to_numpy(column, column.type.to_pandas_dtype())
        converted: npt.NDArray[Any] = whole.astype(dtype)
        return converted
    if column.type != wanted or column.null_count:
        import pyarrow.compute as pc  # only then (28 ms to import)

        if column.type != wanted:
            column = pc.cast(column, wanted)
        if column.null_count:
            column = pc.fill_null(column, math.nan)
    width = np.dtype(dtype).itemsize
    parts = [
        np.frombuffer(
            chunk.buffers()[1], dtype=dtype, count=len(chunk), offset=chunk.offset * width
        )
        for chunk in column.chunks
        if len(chunk)
    ]
    return np.concatenate(parts) if parts else np.empty(0, dtype=dtype)


def _as_float(value: object) -> float:
    """A cell's number, NaN when it is empty or not a number."""
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def find_truth_csv(folder: Path) -> Path | None:
    """``folder/truth.csv`` or ``folder/truth.csv.gz`` when one exists, else None."""
    for name in TRUTH_CSV_NAMES:
        if (Path(folder) / name).is_file():
            return Path(folder) / name
    return None

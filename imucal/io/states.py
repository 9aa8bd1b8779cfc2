"""Outputs of ``imucal estimate`` (SPEC §6): ``states.csv`` and ``summary.yaml``.

``states.csv`` holds one row per filter step, columns in this order:

- ``#timestamp [ns]`` (int64);
- per revolute joint: ``<joint>.angle [rad]`` (SPEC §2 sign and meaning);
- per unit: ``<unit>.r_x [m]``, ``r_y``, ``r_z``, then ``<unit>.v_x [m s^-1]``, ``v_y``,
  ``v_z`` (reference frame);
- per body: ``<body>.q_w``, ``q_x``, ``q_y``, ``q_z`` (body-to-reference, scalar first);
- per joint and unit: ``<joint>.<unit>.u_x [m]``, ``u_y``, ``u_z`` (unit frame);
- biases: per unit ``<unit>.ba_x [m s^-2]`` .. ``ba_z`` (accelerometer), then per body
  ``<body>.bg_x [rad s^-1]`` .. ``bg_z`` (gyroscope, in the body's rate unit's frame).

Floats are written in the shortest form that reads back to the same float64. The file
is written whole or not at all.

Options for long runs (SPEC §6): ``states.parquet`` (the same columns, int64 timestamp
and float64 values, uncompressed Parquet: about 2.5x smaller than the CSV and written
several times faster) and decimation (``every`` = N keeps the steps 0, N, 2N, ...).
CSV stays the default; :func:`read_states` reads both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from imucal import chi2
from imucal.errors import InputError
from imucal.io.atomic import atomic_path
from imucal.io.yamlfile import write_yaml

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TIMESTAMP_COLUMN = "#timestamp [ns]"
SUMMARY_SCHEMA = "imucal.estimate/1"
AXES = ("x", "y", "z")
QUAT = ("w", "x", "y", "z")


class JointLike(Protocol):
    """What the writers read of a joint: its units' vectors u (unit -> (3,) m)."""

    @property
    def vectors_m(self) -> Mapping[str, FloatArray]: ...


class MechanismLike(Protocol):
    """What the writers read of a mechanism (``imucal.kinematics.mechanism.Mechanism``
    provides it; this layer does not import the kinematics)."""

    @property
    def joints(self) -> Mapping[str, JointLike]: ...
    @property
    def bodies(self) -> Mapping[str, Any]: ...
    def units(self) -> list[str]: ...


#: The annotations below name the protocol as they named the class before.
Mechanism = MechanismLike


class StatesLike(Protocol):
    """What :func:`write_states` needs (``EstimateResult`` provides it)."""

    @property
    def t_ns(self) -> IntArray: ...
    @property
    def joint_angles_rad(self) -> dict[str, FloatArray]: ...
    @property
    def positions_m(self) -> dict[str, FloatArray]: ...
    @property
    def velocities_m_s(self) -> dict[str, FloatArray]: ...
    @property
    def orientations(self) -> dict[str, FloatArray]: ...
    @property
    def vectors_m(self) -> dict[str, dict[str, FloatArray]]: ...
    @property
    def accel_bias_m_s2(self) -> dict[str, FloatArray]: ...
    @property
    def gyro_bias_rad_s(self) -> dict[str, FloatArray]: ...


def angle_column(joint: str) -> str:
    """``<joint>.angle [rad]``."""
    return f"{joint}.angle [rad]"


def position_columns(unit: str) -> list[str]:
    """``<unit>.r_x [m]`` .. ``r_z``."""
    return [f"{unit}.r_{a} [m]" for a in AXES]


def velocity_columns(unit: str) -> list[str]:
    """``<unit>.v_x [m s^-1]`` .. ``v_z``."""
    return [f"{unit}.v_{a} [m s^-1]" for a in AXES]


def quaternion_columns(body: str) -> list[str]:
    """``<body>.q_w`` .. ``q_z``."""
    return [f"{body}.q_{a}" for a in QUAT]


def vector_columns(joint: str, unit: str) -> list[str]:
    """``<joint>.<unit>.u_x [m]`` .. ``u_z``."""
    return [f"{joint}.{unit}.u_{a} [m]" for a in AXES]


def accel_bias_columns(unit: str) -> list[str]:
    """``<unit>.ba_x [m s^-2]`` .. ``ba_z``."""
    return [f"{unit}.ba_{a} [m s^-2]" for a in AXES]


def gyro_bias_columns(body: str) -> list[str]:
    """``<body>.bg_x [rad s^-1]`` .. ``bg_z``."""
    return [f"{body}.bg_{a} [rad s^-1]" for a in AXES]


def state_blocks(mechanism: Mechanism, result: StatesLike) -> list[tuple[list[str], FloatArray]]:
    """The (column names, (K, n) values) blocks of ``states.csv`` in SPEC order."""
    k = result.t_ns.shape[0]
    blocks: list[tuple[list[str], FloatArray]] = []

    def add(names: list[str], values: Any) -> None:
        array = np.asarray(values, dtype=np.float64)
        # a (n,) value held constant (e.g. KF2's fixed vectors) repeats on every row
        array = np.broadcast_to(array.reshape(-1, len(names)), (k, len(names)))
        blocks.append((names, array))

    for joint_name in mechanism.joints:
        if joint_name in result.joint_angles_rad:
            add([angle_column(joint_name)], result.joint_angles_rad[joint_name])
    for unit in mechanism.units():
        add(position_columns(unit), result.positions_m[unit])
        add(velocity_columns(unit), result.velocities_m_s[unit])
    for body in mechanism.bodies:
        add(quaternion_columns(body), result.orientations[body])
    for name, joint in mechanism.joints.items():
        for unit in joint.vectors_m:
            if unit in result.vectors_m.get(name, {}):
                add(vector_columns(name, unit), result.vectors_m[name][unit])
    for unit in mechanism.units():
        if unit in result.accel_bias_m_s2:
            add(accel_bias_columns(unit), result.accel_bias_m_s2[unit])
    for body in mechanism.bodies:
        if body in result.gyro_bias_rad_s:
            add(gyro_bias_columns(body), result.gyro_bias_rad_s[body])
    return blocks


def states_columns(mechanism: Mechanism, result: StatesLike) -> list[str]:
    """All column names of ``states.csv`` for ``result``, timestamp first."""
    return [TIMESTAMP_COLUMN] + [n for names, _ in state_blocks(mechanism, result) for n in names]


def _arrow(values: IntArray | FloatArray) -> Any:
    """A pyarrow array of one int64 or float64 column, without copying a contiguous
    one (``pa.array`` on a numpy array imports pandas, 0.4 s)."""
    import pyarrow as pa

    column = np.ascontiguousarray(values)
    kind = pa.int64() if column.dtype == np.int64 else pa.float64()
    return pa.Array.from_buffers(kind, column.shape[0], [None, pa.py_buffer(column)])


#: File suffixes :func:`write_states` and :func:`read_states` know.
STATES_FORMATS = {".csv": "csv", ".parquet": "parquet"}


def states_format(path: Path) -> str:
    """``"csv"`` or ``"parquet"``, from the file's suffix.

    Raises
    ------
    InputError
        Any other suffix.
    """
    kind = STATES_FORMATS.get(Path(path).suffix.lower())
    if kind is None:
        raise InputError(
            f"a states file must end in .csv or .parquet, got {Path(path).suffix or 'no suffix'!r}",
            path=Path(path),
        )
    return kind


def write_states(
    path: Path,
    mechanism: Mechanism,
    result: StatesLike,
    *,
    force: bool = False,
    every: int = 1,
) -> list[str]:
    """Write the states file (see the module notes) atomically.

    Parameters
    ----------
    path
        Output file; ``.csv`` (SPEC §6 ``states.csv``) or ``.parquet`` (same columns).
    mechanism
        The mechanism (column order and names).
    result
        The filter's result (``EstimateResult``), arrays over K steps.
    force
        Overwrite an existing file.
    every
        Decimation, ≥ 1: write the steps 0, every, 2·every, ... (K/every rows, rounded
        up); 1 writes every step.

    Returns
    -------
    list of str
        The column names written.

    Raises
    ------
    InputError
        An unknown suffix or ``every`` < 1.
    """
    import pyarrow as pa

    kind = states_format(path)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise InputError(f"states decimation must be an integer >= 1, got {every!r}", path=path)
    blocks = state_blocks(mechanism, result)
    names = [TIMESTAMP_COLUMN] + [n for ns, _ in blocks for n in ns]
    rows = slice(None, None, every)
    arrays = [_arrow(np.asarray(result.t_ns, dtype=np.int64)[rows])]
    for _, values in blocks:
        # one transposed copy per block: its rows are the columns, contiguous
        picked = np.ascontiguousarray(np.asarray(values)[rows].T)
        arrays.extend(_arrow(picked[j]) for j in range(picked.shape[0]))
    with atomic_path(Path(path), force=force) as tmp:
        if kind == "parquet":
            import pyarrow.parquet as pq

            table = pa.Table.from_arrays(arrays, names=names)
            pq.write_table(table, tmp, compression="none")
        else:
            import pyarrow.csv as pacsv

            table = pa.Table.from_arrays(arrays, names=[f"c{i}" for i in range(len(names))])
            with tmp.open("wb") as handle:
                handle.write((",".join(names) + "\n").encode("utf-8"))
                pacsv.write_csv(table, handle, pacsv.WriteOptions(include_header=False))
    return names


@dataclass(frozen=True)
class StatesTable:
    """A ``states.csv`` read back.

    Attributes
    ----------
    t_ns
        Shape (K,), int64 ns.
    columns
        Column name -> shape (K,) float64, in file order (timestamp excluded).
    """

    t_ns: IntArray
    columns: dict[str, FloatArray]

    def _stack(self, names: list[str]) -> FloatArray:
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise KeyError(", ".join(missing))
        return np.column_stack([self.columns[n] for n in names])

    def joint_angle(self, joint: str) -> FloatArray:
        """(K,) rad."""
        return self.columns[angle_column(joint)]

    def position(self, unit: str) -> FloatArray:
        """(K, 3) m."""
        return self._stack(position_columns(unit))

    def velocity(self, unit: str) -> FloatArray:
        """(K, 3) m/s."""
        return self._stack(velocity_columns(unit))

    def orientation(self, body: str) -> FloatArray:
        """(K, 4) w, x, y, z."""
        return self._stack(quaternion_columns(body))

    def vector(self, joint: str, unit: str) -> FloatArray:
        """(K, 3) m, unit frame."""
        return self._stack(vector_columns(joint, unit))

    def accel_bias(self, unit: str) -> FloatArray:
        """(K, 3) m/s²."""
        return self._stack(accel_bias_columns(unit))

    def gyro_bias(self, body: str) -> FloatArray:
        """(K, 3) rad/s."""
        return self._stack(gyro_bias_columns(body))


def read_states(path: Path) -> StatesTable:
    """Read a ``states.csv`` (or ``states.parquet``) back.

    Raises
    ------
    InputError
        Missing file, an unknown suffix, a first column other than ``#timestamp [ns]``,
        a cell that is not a number (naming the line), or a Parquet file with columns
        of other types.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path)
    if states_format(path) == "parquet":
        return _read_states_parquet(path)
    import pandas as pd

    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    names = [c.strip() for c in frame.columns]
    if not names or names[0] != TIMESTAMP_COLUMN:
        raise InputError(f"first column must be {TIMESTAMP_COLUMN!r}", path=path, line=1)
    t = pd.to_numeric(frame.iloc[:, 0], errors="coerce")
    bad = np.flatnonzero(t.isna().to_numpy())
    if bad.size:
        raise InputError("timestamp is not an integer", path=path, line=int(bad[0]) + 2)
    columns: dict[str, FloatArray] = {}
    for i, name in enumerate(names[1:], start=1):
        values = pd.to_numeric(frame.iloc[:, i], errors="coerce").to_numpy(dtype=np.float64)
        raw = frame.iloc[:, i].to_numpy()
        bad = np.flatnonzero(np.isnan(values) & (raw != "nan") & (raw != "NaN"))
        if bad.size:
            raise InputError(
                f"column {name!r}: expected a number, got {raw[bad[0]]!r}",
                path=path,
                line=int(bad[0]) + 2,
            )
        columns[name] = values
    return StatesTable(t_ns=t.to_numpy(dtype=np.int64), columns=columns)


def _read_states_parquet(path: Path) -> StatesTable:
    """:func:`read_states` of a Parquet file (int64 timestamp, float64 columns)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"not a readable Parquet file: {exc}", path=path) from None
    names = table.column_names
    if not names or names[0] != TIMESTAMP_COLUMN:
        raise InputError(f"first column must be {TIMESTAMP_COLUMN!r}", path=path)
    if table.schema.field(0).type != pa.int64():
        raise InputError(f"column {TIMESTAMP_COLUMN!r} must be int64", path=path)
    columns: dict[str, FloatArray] = {}
    for name, column in zip(names[1:], table.columns[1:], strict=True):
        if column.type != pa.float64():
            raise InputError(f"column {name!r} must be float64, got {column.type}", path=path)
        columns[name] = column.to_numpy()
    return StatesTable(t_ns=table.column(0).to_numpy(), columns=columns)


def write_summary(path: Path, summary: Mapping[str, Any], *, force: bool = False) -> None:
    """Write ``summary.yaml`` (schema ``imucal.estimate/1``) atomically.

    ``summary`` is the mapping without the ``schema`` key (it is put first here).
    """
    data: dict[str, Any] = {"schema": SUMMARY_SCHEMA}
    data.update({k: v for k, v in summary.items() if k != "schema"})
    write_yaml(
        Path(path),
        data,
        force=force,
        header="imucal estimate: final joint vectors (unit frame, m), biases, NIS, errors",
    )


class SummaryLike(StatesLike, Protocol):
    """What :func:`build_summary` needs (``EstimateResult`` provides it)."""

    @property
    def vector_sigma_m(self) -> dict[str, dict[str, FloatArray]]: ...
    @property
    def nis(self) -> FloatArray: ...
    @property
    def nis_dof(self) -> IntArray: ...
    @property
    def unobservable(self) -> list[str]: ...
    @property
    def runtime_s(self) -> float: ...


def nis_statistics(nis: FloatArray, nis_dof: IntArray) -> dict[str, float | int]:
    """Consistency of the filter from its normalised innovation squared.

    For a consistent filter NIS_k follows χ² with ``nis_dof[k]`` degrees of freedom, so
    ``mean_per_dof`` is near 1 and about 95 % of the steps fall inside the two-sided 95 %
    interval. Steps without an update (dof 0) or with a non-finite NIS are left out.

    Returns
    -------
    dict
        ``steps`` (counted), ``mean_per_dof``, ``median_per_dof``, ``max_per_dof``,
        ``fraction_in_95``, ``fraction_above_99`` (upper 1 % tail).
    """
    nis = np.asarray(nis, dtype=np.float64)
    dof = np.asarray(nis_dof)
    valid = (dof > 0) & np.isfinite(nis)
    if not np.any(valid):
        return {"steps": 0}
    x, d = nis[valid], dof[valid].astype(np.float64)
    ratio = x / d
    # the quantiles of each distinct dof (a handful), spread to the steps: the same
    # values as per step, without 3 x K incomplete-gamma inversions
    dofs, which = np.unique(d, return_inverse=True)
    low, high, top = (chi2.ppf(q, dofs)[which] for q in (0.025, 0.975, 0.99))
    return {
        "steps": int(valid.sum()),
        "mean_dof": float(d.mean()),
        "mean_per_dof": float(ratio.mean()),
        "median_per_dof": float(np.median(ratio)),
        "max_per_dof": float(ratio.max()),
        "fraction_in_95": float(np.mean((x >= low) & (x <= high))),
        "fraction_above_99": float(np.mean(x > top)),
    }


def _rows(values: Mapping[str, Any]) -> dict[str, list[float]]:
    return {
        k: np.atleast_2d(np.asarray(v, dtype=np.float64))[-1].tolist() for k, v in values.items()
    }


def build_summary(
    mechanism: Mechanism,
    result: SummaryLike,
    *,
    kind: str,
    settings: Mapping[str, Any],
    status: str = "complete",
    message: str | None = None,
    reference_errors: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
    reference_notes: list[str] | None = None,
    vector_errors: Mapping[str, Any] | None = None,
    inputs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``summary.yaml`` mapping (without ``schema``, which :func:`write_summary` adds).

    Parameters
    ----------
    mechanism
        The mechanism.
    result
        The filter's result (possibly partial, after a divergence).
    kind
        ``"KF1"`` (vectors estimated) or ``"KF2"`` (held fixed).
    settings
        The filter settings used (plain values).
    status
        ``"complete"`` or ``"diverged"``.
    message
        The divergence message, if any.
    reference_errors
        ``{"joints": ..., "units": ..., "bodies": ...}`` from
        ``ReferenceComparison.summary()``, or ``None`` without a reference.
    reference_notes
        How the reference was matched.
    vector_errors
        ``VectorErrors.summary()`` when true vectors were given.
    inputs
        Which files were read, what was defaulted, notes.
    """
    t_ns = np.asarray(result.t_ns)
    steps = int(t_ns.shape[0])
    duration_s = float(t_ns[-1] - t_ns[0]) * 1e-9 if steps > 1 else 0.0
    runtime = float(result.runtime_s)
    summary: dict[str, Any] = {
        "filter": kind,
        "status": status,
    }
    if message:
        summary["message"] = message
    summary["joint_vectors"] = {
        name: _rows(result.vectors_m[name]) for name in mechanism.joints if name in result.vectors_m
    }
    summary["joint_vector_sigma_m"] = {
        name: {u: np.asarray(s, dtype=np.float64).tolist() for u, s in units.items()}
        for name, units in result.vector_sigma_m.items()
    }
    summary["joint_vectors_initial"] = {
        name: {u: v.tolist() for u, v in joint.vectors_m.items()}
        for name, joint in mechanism.joints.items()
    }
    summary["final_biases"] = {
        "accelerometer_m_s2": _rows(result.accel_bias_m_s2),
        "gyroscope_rad_s": _rows(result.gyro_bias_rad_s),
    }
    summary["nis"] = nis_statistics(result.nis, result.nis_dof)
    summary["run"] = {
        "steps": steps,
        "duration_s": duration_s,
        "runtime_s": runtime,
        "steps_per_s": steps / runtime if runtime > 0 else None,
        "realtime_factor": duration_s / runtime if runtime > 0 else None,
    }
    summary["unobservable"] = list(result.unobservable)
    if reference_errors is not None:
        summary["reference_errors"] = {k: dict(v) for k, v in reference_errors["joints"].items()}
        summary["reference_unit_errors"] = {
            k: dict(v) for k, v in reference_errors["units"].items()
        }
        summary["reference_body_errors"] = {
            k: dict(v) for k, v in reference_errors["bodies"].items()
        }
        summary["reference_notes"] = list(reference_notes or [])
    if vector_errors is not None:
        summary["joint_vector_errors"] = dict(vector_errors)
    summary["settings"] = dict(settings)
    if inputs is not None:
        summary["inputs"] = dict(inputs)
    return summary

"""``read_truth_kinematics`` on pyarrow's CSV parser: the same arrays as pandas reads
(the reference), whole-number columns as floats, bad cells named by line and column,
and neither pandas nor pyarrow.compute imported for the bundled truth."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from imucal.errors import InputError
from imucal.io.reference import read_truth_kinematics

HEADER = (
    "#timestamp [ns],base.angle [rad],imu0.r_x [m],imu0.r_y [m],imu0.r_z [m],"
    "imu0.v_x [m s^-1],imu0.v_y [m s^-1],imu0.v_z [m s^-1],rod1.q_w,rod1.q_x,rod1.q_y,rod1.q_z\n"
)


def _write(path: Path, rows: list[list[object]]) -> Path:
    path.write_text(HEADER + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return path


def test_same_arrays_as_pandas(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    values = rng.normal(size=(50, 11))
    rows = [[1000 * (k + 1), *(repr(float(v)) for v in values[k])] for k in range(50)]
    path = _write(tmp_path / "truth.csv", rows)
    truth = read_truth_kinematics(path)
    frame = pd.read_csv(path)
    assert np.array_equal(truth.t_ns, frame["#timestamp [ns]"].to_numpy(np.int64))
    assert np.array_equal(truth.joint_angles_rad["base"], frame["base.angle [rad]"].to_numpy())
    assert np.array_equal(truth.positions_m["imu0"], values[:, 1:4])
    assert np.array_equal(truth.velocities_m_s["imu0"], values[:, 4:7])
    assert np.array_equal(truth.orientations["rod1"], values[:, 7:11])


def test_whole_number_columns_as_pandas(tmp_path: Path) -> None:
    """Columns of whole numbers (a planar motion's z, all 0; large counts) parse as
    int64 and come out as float64, the values pandas gives."""
    rng = np.random.default_rng(7)
    values = rng.normal(size=(40, 11))
    rows: list[list[object]] = [
        [1000 * (k + 1), *(repr(float(v)) for v in values[k])] for k in range(40)
    ]
    for k in range(40):
        rows[k][4] = 0  # imu0.r_z
        rows[k][7] = -(2**40) + 3 * k  # imu0.v_z
    path = _write(tmp_path / "truth.csv", rows)
    truth = read_truth_kinematics(path)
    frame = pd.read_csv(path)
    for column, got in (
        ("imu0.r_z [m]", truth.positions_m["imu0"][:, 2]),
        ("imu0.v_z [m s^-1]", truth.velocities_m_s["imu0"][:, 2]),
        ("imu0.r_x [m]", truth.positions_m["imu0"][:, 0]),
    ):
        want = frame[column].to_numpy(np.float64)
        assert got.dtype == np.float64 and np.array_equal(got, want)
    assert not truth.positions_m["imu0"][:, 2].any()


@pytest.mark.parametrize("cell", ["oops", "", "nan", "inf"])
def test_a_bad_cell_names_line_and_column(tmp_path: Path, cell: str) -> None:
    rows: list[list[object]] = [[k + 1, *[0.5] * 11] for k in range(6)]
    rows[3][5] = cell
    path = _write(tmp_path / "truth.csv", rows)
    with pytest.raises(InputError, match=r"'imu0.v_x \[m s\^-1\]' is not a finite") as info:
        read_truth_kinematics(path)
    assert info.value.line == 5


def test_pandas_is_not_imported() -> None:
    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys\n"
        "from imucal.io.reference import read_truth_kinematics\n"
        f"read_truth_kinematics({str(root / 'sample_logs/mechanism/truth.csv.gz')!r})\n"
        "assert 'pandas' not in sys.modules, 'pandas imported'\n"
        "assert 'pyarrow.compute' not in sys.modules, 'pyarrow.compute imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)


def test_the_first_bad_row_and_its_first_bad_column_are_named(tmp_path: Path) -> None:
    """Of several non-finite cells, the error names the earliest row and, in it, the
    leftmost column (as a scan of the whole table would)."""
    rows: list[list[object]] = [[k + 1, *[0.5] * 11] for k in range(8)]
    rows[6][2] = "inf"  # imu0.r_x, a later row
    rows[4][9] = "nan"  # rod1.q_x
    rows[4][6] = "oops"  # imu0.v_y, the same row further left
    path = _write(tmp_path / "truth.csv", rows)
    with pytest.raises(InputError, match=r"'imu0.v_y \[m s\^-1\]' is not a finite") as info:
        read_truth_kinematics(path)
    assert info.value.line == 6


def test_only_the_kinematic_columns_are_converted(tmp_path: Path) -> None:
    """The simulator's vectors u and biases (not held by TruthKinematics) are not
    converted: a cell there that is not a number does not stop the read, and the arrays
    are those of the same file without those columns; a quoted header is read whole."""
    import gzip

    rng = np.random.default_rng(11)
    values = rng.normal(size=(30, 11))
    rows = [[1000 * (k + 1), *(repr(float(v)) for v in values[k])] for k in range(30)]
    plain = read_truth_kinematics(_write(tmp_path / "plain.csv", rows))
    extra = "base.imu0.u_x [m],imu0.ba_x [m s^-2],rod1.bg_x [rad s^-1]"
    text = HEADER.rstrip("\n") + "," + extra + "\n"
    text += "".join(",".join(map(str, r)) + ",oops,1.5,\n" for r in rows)
    path = tmp_path / "truth.csv.gz"
    path.write_bytes(gzip.compress(text.encode()))
    wide = read_truth_kinematics(path)
    assert np.array_equal(wide.t_ns, plain.t_ns)
    assert wide.joint_angles_rad.keys() == plain.joint_angles_rad.keys()
    assert np.array_equal(wide.joint_angles_rad["base"], plain.joint_angles_rad["base"])
    for name in ("positions_m", "velocities_m_s", "orientations"):
        got, want = getattr(wide, name), getattr(plain, name)
        assert got.keys() == want.keys()
        assert all(np.array_equal(got[k], want[k]) for k in want)
    quoted = tmp_path / "quoted.csv"
    header = '"' + HEADER.rstrip("\n").replace(",", '","') + '"\n'
    quoted.write_text(header + "".join(",".join(map(str, r)) + "\n" for r in rows))
    assert np.array_equal(read_truth_kinematics(quoted).positions_m["imu0"], values[:, 1:4])

"""states.parquet and decimated states files (SPEC §6 options), the χ² quantiles without
scipy.stats, and the Savitzky-Golay derivative without scipy.signal."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_estimate_cli as cli_tests
from scipy import stats
from scipy.signal import savgol_filter
from test_estimate_states import mechanism, result

from commands.main import cli
from imucal import chi2
from imucal.errors import InputError
from imucal.estimation import run as run_module
from imucal.io.states import read_states, write_states
from imucal.kinematics.forward import savgol_derivative
from imucal.simulate.pendulum import write_pendulum


def test_parquet_holds_the_same_columns_and_numbers_as_the_csv(tmp_path: Path) -> None:
    mech, res = mechanism(), result(k=120, seed=3)
    csv_names = write_states(tmp_path / "states.csv", mech, res)
    pq_names = write_states(tmp_path / "states.parquet", mech, res)
    assert pq_names == csv_names
    from_csv = read_states(tmp_path / "states.csv")
    from_pq = read_states(tmp_path / "states.parquet")
    np.testing.assert_array_equal(from_pq.t_ns, res.t_ns)
    assert from_pq.t_ns.dtype == np.int64
    assert list(from_pq.columns) == list(from_csv.columns) == csv_names[1:]
    for name, values in from_csv.columns.items():
        np.testing.assert_array_equal(from_pq.columns[name], values)
    np.testing.assert_array_equal(from_pq.vector("elbow", "imu3"), res.vectors_m["elbow"]["imu3"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["states.csv", "states.parquet"]


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_decimation_keeps_every_nth_step_from_the_first(tmp_path: Path, suffix: str) -> None:
    mech, res = mechanism(), result(k=103, seed=1)
    path = tmp_path / f"states{suffix}"
    write_states(path, mech, res, every=10)
    table = read_states(path)
    np.testing.assert_array_equal(table.t_ns, res.t_ns[::10])  # steps 0, 10, ..., 100
    assert table.t_ns.size == 11
    np.testing.assert_array_equal(table.position("imu2"), res.positions_m["imu2"][::10])
    np.testing.assert_array_equal(table.joint_angle("base"), res.joint_angles_rad["base"][::10])


def test_bad_suffix_and_decimation_are_refused(tmp_path: Path) -> None:
    mech, res = mechanism(), result(k=5)
    with pytest.raises(InputError, match=r"\.csv or \.parquet"):
        write_states(tmp_path / "states.txt", mech, res)
    with pytest.raises(InputError, match="decimation"):
        write_states(tmp_path / "states.csv", mech, res, every=0)
    assert list(tmp_path.iterdir()) == []


def test_parquet_with_wrong_types_is_refused(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "states.parquet"
    pq.write_table(pa.table({"#timestamp [ns]": [1, 2], "a.angle [rad]": ["x", "y"]}), path)
    with pytest.raises(InputError, match="must be float64"):
        read_states(path)
    path.write_bytes(b"not parquet")
    with pytest.raises(InputError, match="Parquet"):
        read_states(path)


def test_chi2_quantiles_equal_scipy_stats_and_the_closed_form() -> None:
    dof = np.array([1.0, 2.0, 6.0, 34.0, 340.0, 3400.0])
    for q in (1e-6, 0.025, 0.5, 0.975, 0.99, 1 - 1e-6):
        np.testing.assert_array_equal(chi2.ppf(q, dof), stats.chi2.ppf(q, dof))
        # df = 2 is an exponential with mean 2: ppf = -2 ln(1 - q)
        assert chi2.ppf(q, 2.0) == pytest.approx(-2.0 * np.log1p(-q), rel=1e-12)
    assert isinstance(chi2.ppf(0.5, 3.0), float)
    assert np.isnan(chi2.ppf(0.5, np.array([0.0, -1.0]))).all()


def test_savgol_derivative_equals_scipy_and_is_exact_on_a_cubic() -> None:
    rng = np.random.default_rng(5)
    for n, window, order, delta in ((400, 21, 3, 0.01), (21, 21, 3, 0.1), (300, 41, 2, 0.02)):
        y = np.cumsum(rng.normal(size=n)) + np.sin(0.05 * np.arange(n))
        ours = savgol_derivative(y, window, order, delta)
        theirs = savgol_filter(y, window, order, deriv=1, delta=delta, mode="interp")
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12 * np.abs(theirs).max())
    t = np.arange(200) * 0.01
    cubic = 2.0 - t + 0.5 * t**2 - 3.0 * t**3
    np.testing.assert_allclose(
        savgol_derivative(cubic, 21, 3, 0.01), -1.0 + t - 9.0 * t**2, rtol=0, atol=1e-9
    )


def test_estimate_imports_neither_scipy_stats_nor_pandas_nor_scipy_signal() -> None:
    """What ``imucal estimate`` loads at import (each costs 0.4-1.7 s of CPU)."""
    code = (
        "import sys, commands.estimate, imucal.estimation.run, imucal.estimation.evaluation, "
        "imucal.estimation.inputs, imucal.io.states, imucal.kinematics.forward; "
        "heavy = ('scipy.stats', 'pandas', 'scipy.signal', 'scipy.optimize', 'matplotlib'); "
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root
    )
    assert done.stdout.strip() == "[]"


@pytest.fixture
def pendulum_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "sim"
    write_pendulum(cli_tests.sim(), folder)
    return folder


@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch) -> cli_tests.StandIn:
    fake = cli_tests.StandIn()
    monkeypatch.setattr(run_module, "run_filter", fake, raising=False)
    return fake


def test_estimate_writes_parquet_and_decimated_states(
    cli_runner: Any, pendulum_dir: Path, tmp_path: Path, stand_in: Any
) -> None:
    """``--states-format parquet`` and ``--states-every`` through the command (the filter
    is the stand-in of test_estimate_cli: the simulated truth)."""
    mech = str(pendulum_dir / "mechanism.yaml")
    full = tmp_path / "full"
    assert cli_runner.invoke(cli, ["estimate", mech, "-o", str(full)]).exit_code == 0
    every = tmp_path / "every"
    args = ["estimate", mech, "-o", str(every), "--states-format", "parquet"]
    res = cli_runner.invoke(cli, [*args, "--states-every", "7"])
    assert res.exit_code == 0, res.output + res.stderr
    # the output folder's lock file (.imucal.lock) stays; it is hidden and empty
    written = sorted(p.name for p in every.iterdir() if not p.name.startswith("."))
    assert written == ["states.parquet", "summary.yaml"]
    reference = read_states(full / "states.csv")
    table = read_states(every / "states.parquet")
    np.testing.assert_array_equal(table.t_ns, reference.t_ns[::7])
    for name, values in reference.columns.items():
        np.testing.assert_array_equal(table.columns[name], values[::7])
    # the summary still comes from every step
    assert (every / "summary.yaml").read_text().count("steps:") >= 1
    args = ["estimate", mech, "-o", str(tmp_path / "x"), "--states-every", "0"]
    bad = cli_runner.invoke(cli, args)
    assert bad.exit_code == 2


def test_parquet_reader_names_the_first_non_finite_cell_by_row_then_column(
    tmp_path: Path,
) -> None:
    """The Parquet reader checks each column of a batch separately (no row-major copy);
    the cell it names is still the first by row, then by column (gyroscope x, y, z, then
    accelerometer x, y, z)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from imucal.errors import LogError
    from imucal.io.readers import read_log

    n = 200_000  # several 64 k-row batches
    rng = np.random.default_rng(2)
    names = [f"w_RS_S_{a} [rad s^-1]" for a in "xyz"] + [f"a_RS_S_{a} [m s^-2]" for a in "xyz"]
    columns = {"#timestamp [ns]": np.arange(n, dtype=np.int64) * 10_000_000}
    columns.update({name: rng.normal(size=n) for name in names})
    path = tmp_path / "imu0.parquet"
    pq.write_table(pa.table(columns), path)
    assert read_log(path).n_samples == n
    columns[names[4]][150_000] = np.nan  # accelerometer y, later row
    columns[names[3]][140_001] = np.inf  # accelerometer x, earlier row
    columns[names[5]][140_001] = np.nan  # same row, later column
    pq.write_table(pa.table(columns), path)
    with pytest.raises(LogError, match=r"row 140002: column 'a_RS_S_x \[m s\^-2\]': .* got inf"):
        read_log(path)

"""states.csv columns (SPEC §6) and round trip; summary.yaml content."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mechanism_data import pendulum_data

from imucal.errors import InputError, OutputExistsError
from imucal.estimation.run import EstimateResult
from imucal.io.states import (
    build_summary,
    nis_statistics,
    read_states,
    states_columns,
    write_states,
    write_summary,
)
from imucal.io.yamlfile import read_yaml
from imucal.kinematics.mechanism import Mechanism, parse_mechanism


def mechanism() -> Mechanism:
    data: dict[str, Any] = pendulum_data()
    return parse_mechanism(data)


def result(k: int = 50, seed: int = 0) -> EstimateResult:
    rng = np.random.default_rng(seed)
    mech = mechanism()
    units = mech.units()
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return EstimateResult(
        t_ns=1_700_000_000_000_000_000 + np.arange(k, dtype=np.int64) * 10_000_000,
        positions_m={u: rng.normal(size=(k, 3)) for u in units},
        velocities_m_s={u: rng.normal(size=(k, 3)) for u in units},
        orientations={"rod1": q, "rod2": q[::-1].copy()},
        joint_angles_rad={"base": rng.normal(size=k), "elbow": rng.normal(size=k) * 1e-7},
        vectors_m={
            j: {u: rng.normal(size=(k, 3)) * 0.3 for u in joint.vectors_m}
            for j, joint in mech.joints.items()
        },
        vector_sigma_m={
            j: {u: np.full(3, 1e-3) for u in joint.vectors_m} for j, joint in mech.joints.items()
        },
        accel_bias_m_s2={u: rng.normal(size=(k, 3)) * 1e-2 for u in units},
        gyro_bias_rad_s={b: rng.normal(size=(k, 3)) * 1e-4 for b in mech.bodies},
        nis=rng.chisquare(6, size=k),
        nis_dof=np.full(k, 6, dtype=np.int64),
        unobservable=["base.imu0.u_z: along the joint axis, held"],
        runtime_s=0.5,
    )


def test_columns_follow_spec_order() -> None:
    cols = states_columns(mechanism(), result())
    expected = ["#timestamp [ns]", "base.angle [rad]", "elbow.angle [rad]"]
    for u in ("imu0", "imu1", "imu2", "imu3"):
        expected += [f"{u}.r_x [m]", f"{u}.r_y [m]", f"{u}.r_z [m]"]
        expected += [f"{u}.v_x [m s^-1]", f"{u}.v_y [m s^-1]", f"{u}.v_z [m s^-1]"]
    for b in ("rod1", "rod2"):
        expected += [f"{b}.q_w", f"{b}.q_x", f"{b}.q_y", f"{b}.q_z"]
    for j, us in (("base", ("imu0", "imu1")), ("elbow", ("imu0", "imu1", "imu2", "imu3"))):
        for u in us:
            expected += [f"{j}.{u}.u_x [m]", f"{j}.{u}.u_y [m]", f"{j}.{u}.u_z [m]"]
    for u in ("imu0", "imu1", "imu2", "imu3"):
        expected += [f"{u}.ba_x [m s^-2]", f"{u}.ba_y [m s^-2]", f"{u}.ba_z [m s^-2]"]
    for b in ("rod1", "rod2"):
        expected += [f"{b}.bg_x [rad s^-1]", f"{b}.bg_y [rad s^-1]", f"{b}.bg_z [rad s^-1]"]
    assert cols == expected


def test_round_trip_is_exact(tmp_path: Path) -> None:
    mech, res = mechanism(), result()
    path = tmp_path / "out" / "states.csv"
    names = write_states(path, mech, res)
    header = path.read_text().splitlines()[0]
    assert header == ",".join(names)  # no quoting
    table = read_states(path)
    np.testing.assert_array_equal(table.t_ns, res.t_ns)
    assert table.t_ns.dtype == np.int64
    assert list(table.columns) == names[1:]
    np.testing.assert_array_equal(table.joint_angle("elbow"), res.joint_angles_rad["elbow"])
    for u in mech.units():
        np.testing.assert_array_equal(table.position(u), res.positions_m[u])
        np.testing.assert_array_equal(table.velocity(u), res.velocities_m_s[u])
        np.testing.assert_array_equal(table.accel_bias(u), res.accel_bias_m_s2[u])
    np.testing.assert_array_equal(table.orientation("rod2"), res.orientations["rod2"])
    np.testing.assert_array_equal(table.vector("elbow", "imu3"), res.vectors_m["elbow"]["imu3"])
    np.testing.assert_array_equal(table.gyro_bias("rod1"), res.gyro_bias_rad_s["rod1"])
    with pytest.raises(KeyError):
        table.vector("base", "imu3")
    assert [p.name for p in path.parent.iterdir()] == ["states.csv"]  # no temp file left


def test_existing_output_needs_force(tmp_path: Path) -> None:
    path = tmp_path / "states.csv"
    path.write_text("keep")
    with pytest.raises(OutputExistsError, match="use --force"):
        write_states(path, mechanism(), result())
    assert path.read_text() == "keep"
    write_states(path, mechanism(), result(), force=True)
    assert path.read_text().startswith("#timestamp [ns],base.angle [rad]")


def test_fixed_vectors_repeat_on_every_row(tmp_path: Path) -> None:
    mech = mechanism()
    res = result(k=7)
    fixed = {
        j: {u: v.tolist() for u, v in joint.vectors_m.items()} for j, joint in mech.joints.items()
    }
    res = EstimateResult(
        **{
            **vars(res),
            "vectors_m": {j: {u: np.array(v) for u, v in us.items()} for j, us in fixed.items()},
        }
    )
    write_states(tmp_path / "s.csv", mech, res)
    table = read_states(tmp_path / "s.csv")
    np.testing.assert_array_equal(table.vector("elbow", "imu0"), np.tile([0, -0.65, 0], (7, 1)))


def test_read_states_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_states(tmp_path / "none.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("#timestamp [ns],a.angle [rad]\n1,0.5\n2,x\n")
    with pytest.raises(InputError, match=r"bad\.csv, line 3: column 'a.angle \[rad\]'"):
        read_states(bad)
    bad.write_text("time,a\n1,2\n")
    with pytest.raises(InputError, match="first column must be"):
        read_states(bad)


def test_nis_statistics_of_a_consistent_filter() -> None:
    rng = np.random.default_rng(4)
    dof = rng.integers(3, 30, size=20_000)
    nis = rng.chisquare(dof).astype(np.float64)
    dof[:100] = 0  # steps without an update
    nis[100:110] = np.nan
    stats = nis_statistics(nis, dof)
    assert stats["steps"] == 20_000 - 110
    assert stats["mean_per_dof"] == pytest.approx(1.0, abs=0.02)
    assert stats["fraction_in_95"] == pytest.approx(0.95, abs=0.01)
    assert stats["fraction_above_99"] == pytest.approx(0.01, abs=0.004)
    inflated = nis_statistics(nis * 4, dof)
    assert inflated["fraction_in_95"] < 0.3
    assert nis_statistics(np.zeros(3), np.zeros(3, dtype=np.int64)) == {"steps": 0}


def test_nis_statistics_equal_per_step_quantiles() -> None:
    """The quantiles taken once per distinct dof give the fractions of the per-step
    quantiles exactly (the previous code, the reference)."""
    from imucal import chi2

    rng = np.random.default_rng(9)
    dof = rng.integers(1, 40, size=5000)
    nis = rng.chisquare(dof).astype(np.float64) * rng.uniform(0.5, 2.0, size=5000)
    stats = nis_statistics(nis, dof)
    d = dof.astype(np.float64)
    in_95 = (nis >= chi2.ppf(0.025, d)) & (nis <= chi2.ppf(0.975, d))
    assert stats["fraction_in_95"] == float(np.mean(in_95))
    assert stats["fraction_above_99"] == float(np.mean(nis > chi2.ppf(0.99, d)))
    assert 0.0 < stats["fraction_above_99"] < stats["fraction_in_95"] < 1.0


def test_summary_content(tmp_path: Path) -> None:
    mech, res = mechanism(), result()
    summary = build_summary(
        mech,
        res,
        kind="KF1",
        settings={"adaptive": True},
        reference_errors={
            "joints": {"base": {"angle_rms_deg": 0.1, "angle_max_deg": 0.4}},
            "units": {"imu0": {"position_rms_m": 0.001}},
            "bodies": {"rod1": {"orientation_rms_deg": 0.1}},
        },
        reference_notes=["n"],
        inputs={"defaulted": {"imu2": ["all terms (no noise file)"]}},
    )
    path = tmp_path / "summary.yaml"
    write_summary(path, summary)
    data = read_yaml(path, schema="imucal.estimate/1")
    assert next(iter(data)) == "schema"
    assert data["filter"] == "KF1" and data["status"] == "complete"
    np.testing.assert_allclose(
        data["joint_vectors"]["elbow"]["imu3"], res.vectors_m["elbow"]["imu3"][-1]
    )
    assert data["joint_vector_sigma_m"]["base"]["imu0"] == [1e-3] * 3
    assert data["reference_errors"] == {"base": {"angle_rms_deg": 0.1, "angle_max_deg": 0.4}}
    assert data["reference_unit_errors"]["imu0"]["position_rms_m"] == 0.001
    np.testing.assert_allclose(
        data["final_biases"]["gyroscope_rad_s"]["rod2"], res.gyro_bias_rad_s["rod2"][-1]
    )
    assert data["run"]["steps"] == 50
    assert data["run"]["realtime_factor"] == pytest.approx(0.49 / 0.5)
    assert data["unobservable"] == res.unobservable
    assert data["inputs"]["defaulted"]["imu2"] == ["all terms (no noise file)"]
    assert data["nis"]["steps"] == 50
    assert "reference_errors" not in build_summary(mech, res, kind="KF2", settings={})
    # plain YAML, no python tags
    assert "!!python" not in path.read_text()
    assert yaml.safe_load(path.read_text())["schema"] == "imucal.estimate/1"

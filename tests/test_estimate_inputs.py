"""Filter inputs from logs, calibration and noise: calibration applied, noise mapped,
time bases checked."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    write_calibration,
)
from imucal.errors import LogError, MechanismError
from imucal.estimation.inputs import (
    DEFAULT_ACCEL_NOISE,
    DEFAULT_GYRO_NOISE,
    build_inputs,
    load_inputs,
)
from imucal.io.logs import ImuLog
from imucal.kinematics.mechanism import Mechanism, load_mechanism, parse_mechanism
from imucal.kinematics.rotations import rotvec_to_matrix
from imucal.noise.files import AxisNoise, GaussMarkov, UnitNoise, write_noise
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum, write_pendulum


@lru_cache(maxsize=2)
def run(accelerometer_only: tuple[str, ...] = ()) -> PendulumRun:
    return simulate_pendulum(
        PendulumConfig(duration_s=8.0, rest_s=2.0, seed=5, accelerometer_only=accelerometer_only)
    )


def mechanism(sim: PendulumRun) -> Mechanism:
    return parse_mechanism(sim.mechanism, path=Path("mech.yaml"))


def _raw(log: ImuLog, s_a: np.ndarray, b_a: np.ndarray, s_g: np.ndarray, b_g: np.ndarray) -> ImuLog:
    assert log.gyro is not None
    return dataclasses.replace(
        log,
        accel=log.accel @ s_a.T + b_a,
        gyro=log.gyro @ s_g.T + b_g,
        accel_unit="counts",
        gyro_unit="counts",
    )


def test_calibration_is_applied_and_alignments_composed() -> None:
    sim = run()
    mech = mechanism(sim)
    rng = np.random.default_rng(1)
    logs, units = {}, {}
    for unit, log in sim.logs.items():
        s_a = np.diag([400.0, 410.0, 395.0]) + rng.normal(0, 3, (3, 3))  # counts per m/s^2
        s_g = np.diag([60.0, 58.0, 61.0]) + rng.normal(0, 0.5, (3, 3))  # counts per rad/s
        b_a, b_g = rng.normal(2000, 50, 3), rng.normal(1000, 20, 3)
        logs[unit] = _raw(log, s_a, b_a, s_g, b_g)
        units[unit] = UnitCalibration(
            accelerometer=SensorCorrection(bias=b_a, matrix=np.linalg.inv(s_a)),
            gyroscope=SensorCorrection(bias=b_g, matrix=np.linalg.inv(s_g)),
        )
    a01 = rotvec_to_matrix(np.radians([0.36, -0.4, 0.81]))
    a23 = rotvec_to_matrix(np.radians([0.54, 0.02, -0.45]))
    alignments = [
        Alignment(body="rod1", reference="imu0", unit="imu1", matrix=a01),
        # given the other way round: A_32, so A_23 = inv(A_32)
        Alignment(body="rod2", reference="imu3", unit="imu2", matrix=a23.T),
    ]
    built = build_inputs(
        mech, logs, calibration=CalibrationFile(units=units, alignments=alignments)
    )
    for unit, log in sim.logs.items():
        np.testing.assert_allclose(built.units[unit].accel_m_s2, log.accel, atol=1e-9)
        assert log.gyro is not None
        np.testing.assert_allclose(built.units[unit].gyro_rad_s, log.gyro, atol=1e-9)
    np.testing.assert_allclose(built.units["imu0"].alignment, np.eye(3))
    np.testing.assert_allclose(built.units["imu1"].alignment, a01, atol=1e-15)
    np.testing.assert_allclose(built.units["imu3"].alignment, a23, atol=1e-12)
    np.testing.assert_array_equal(built.t_ns, sim.logs["imu0"].t_ns)
    assert not any("not calibrated" in n for n in built.notes)
    assert not any("identity assumed" in n for n in built.notes)


def test_alignment_chain_on_three_units() -> None:
    data = {
        "gravity": [0, -9.81, 0],
        "bodies": {
            "b": {"units": ["a", "b", "c"], "offsets": {"b": [0, -0.1, 0], "c": [0, -0.2, 0]}}
        },
        "joints": {
            "j": {
                "type": "spherical",
                "parent": "ground",
                "child": "b",
                "vectors": {"a": [0, 0.1, 0], "b": [0, 0.2, 0], "c": [0, 0.3, 0]},
            }
        },
        "logs": {"a": "a.csv", "b": "b.csv", "c": "c.csv"},
    }
    mech = parse_mechanism(data)
    t = np.arange(10, dtype=np.int64)
    logs = {
        u: ImuLog(unit=u, t_ns=t, accel=np.zeros((10, 3)), gyro=np.zeros((10, 3))) for u in "abc"
    }
    a_ab = rotvec_to_matrix(np.array([0.01, 0.0, 0.0]))
    a_bc = rotvec_to_matrix(np.array([0.0, 0.02, 0.0]))
    cal = CalibrationFile(
        units={},
        alignments=[
            Alignment(body="b", reference="b", unit="c", matrix=a_bc),
            Alignment(body="b", reference="a", unit="b", matrix=a_ab),
        ],
    )
    built = build_inputs(mech, logs, calibration=cal)
    np.testing.assert_allclose(built.units["c"].alignment, a_ab @ a_bc, atol=1e-15)
    assert sum("not calibrated" in n for n in built.notes) == 6  # 3 units x 2 sensors
    built = build_inputs(mech, logs)
    np.testing.assert_array_equal(built.units["c"].alignment, np.eye(3))
    assert any("c: no alignment to 'a'" in n and "identity assumed" in n for n in built.notes)


def _axis(n: float | None, sigma: float | None, tau: float, k: float | None) -> AxisNoise:
    gm = None if sigma is None else GaussMarkov.from_tau(sigma, tau)
    return AxisNoise(white_noise_density=n, bias_instability=None, random_walk=k, gauss_markov=gm)


def test_noise_mapping_and_defaults() -> None:
    sim = run()
    mech = mechanism(sim)
    noise = {
        "imu0": UnitNoise(
            unit="imu0",
            accelerometer={
                a: _axis(1e-3 * (i + 1), 2e-3, 100.0 * (i + 1), 1e-5) for i, a in enumerate("xyz")
            },
            gyroscope={a: _axis(2e-4, 1e-4, 50.0, 3e-6) for a in "xyz"},
        ),
        "imu1": UnitNoise(
            unit="imu1",
            accelerometer={
                "x": _axis(1e-3, None, 1.0, None),
                "y": _axis(1e-3, 2e-3, 10.0, 0.0),
                "z": _axis(None, 2e-3, 10.0, 0.0),
            },
            gyroscope=None,
        ),
    }
    built = build_inputs(mech, sim.logs, noise=noise)
    acc = built.units["imu0"].accel_noise
    np.testing.assert_allclose(acc.white_noise_density, [1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(acc.gm_sigma, [2e-3] * 3)
    np.testing.assert_allclose(acc.gm_beta, [1 / 100, 1 / 200, 1 / 300])
    np.testing.assert_allclose(acc.random_walk, [1e-5] * 3)
    gyro = built.units["imu0"].gyro_noise
    assert gyro is not None
    np.testing.assert_allclose(gyro.white_noise_density, [2e-4] * 3)
    np.testing.assert_allclose(gyro.gm_beta, [1 / 50] * 3)
    assert "imu0" not in built.defaulted
    # imu1: x lacks GM and random walk, z lacks white noise; its gyro is not in the file
    acc1 = built.units["imu1"].accel_noise
    assert acc1.gm_sigma[0] == DEFAULT_ACCEL_NOISE.gm_sigma[0]
    assert acc1.gm_beta[0] == pytest.approx(1 / DEFAULT_ACCEL_NOISE.gm_tau_c_s[0])
    assert acc1.white_noise_density[2] == DEFAULT_ACCEL_NOISE.white_noise_density[2]
    assert acc1.gm_sigma[2] == 2e-3 and acc1.random_walk[1] == 0.0
    assert built.defaulted["imu1"] == [
        "accelerometer.gauss_markov.x",
        "accelerometer.random_walk.x",
        "accelerometer.white_noise_density.z",
        "gyroscope (noise file has none)",
    ]
    gyro1 = built.units["imu1"].gyro_noise
    assert gyro1 is not None
    np.testing.assert_allclose(gyro1.white_noise_density, DEFAULT_GYRO_NOISE.white_noise_density)
    # imu2, imu3: no file at all
    assert built.defaulted["imu2"] == ["all terms (no noise file)"]
    np.testing.assert_allclose(
        built.units["imu3"].accel_noise.white_noise_density,
        np.array([150e-6, 150e-6, 300e-6]) * 9.80665,
    )
    np.testing.assert_allclose(
        built.units["imu3"].gyro_noise.white_noise_density,  # type: ignore[union-attr]
        [math.radians(0.017)] * 3,
    )
    assert any("noise defaults" in n for n in built.notes)


def test_time_base_must_match() -> None:
    sim = run()
    mech = mechanism(sim)
    logs = dict(sim.logs)
    t = logs["imu2"].t_ns.copy()
    t[300:] += 2_000  # 2 us late from sample 300 on
    logs["imu2"] = dataclasses.replace(logs["imu2"], t_ns=t, source=Path("run/imu2.csv"))
    with pytest.raises(
        LogError,
        match=r"run/imu2\.csv, line 302: timestamps differ from "
        r"those of unit 'imu0' at sample 300",
    ):
        build_inputs(mech, logs)
    built = build_inputs(mech, logs, time_tolerance_ns=5_000)
    np.testing.assert_array_equal(built.t_ns, sim.logs["imu0"].t_ns)
    assert any("differ between units by up to 2000 ns" in n for n in built.notes)
    short = dataclasses.replace(
        logs["imu3"],
        t_ns=logs["imu3"].t_ns[:-5],
        accel=logs["imu3"].accel[:-5],
        gyro=None if logs["imu3"].gyro is None else logs["imu3"].gyro[:-5],
    )
    with pytest.raises(LogError, match=r"unit 'imu3' has 795 samples and unit 'imu0' 800"):
        build_inputs(mech, {**sim.logs, "imu3": short})


def test_accelerometer_only_units_and_bodies_without_gyro() -> None:
    sim = run(("imu1", "imu3"))
    mech = mechanism(sim)
    built = build_inputs(mech, sim.logs)
    assert built.units["imu1"].gyro_rad_s is None and built.units["imu1"].gyro_noise is None
    assert built.units["imu0"].gyro_rad_s is not None
    logs = dict(sim.logs)
    logs["imu2"] = dataclasses.replace(logs["imu2"], gyro=None)
    with pytest.raises(MechanismError, match=r"mech\.yaml: bodies\.rod2\.units: no unit on this"):
        build_inputs(mech, logs)
    with pytest.raises(MechanismError, match=r"logs\.imu2: no log"):
        build_inputs(mech, {u: v for u, v in sim.logs.items() if u != "imu2"})


def test_counts_without_calibration_are_refused() -> None:
    sim = run()
    logs = dict(sim.logs)
    logs["imu0"] = dataclasses.replace(logs["imu0"], accel_unit="counts")
    with pytest.raises(LogError, match=r"unit 'imu0': accelerometer in raw counts"):
        build_inputs(mechanism(sim), logs)


def test_load_inputs_from_files(tmp_path: Path) -> None:
    sim = run()
    write_pendulum(sim, tmp_path)
    mech_path = tmp_path / "mechanism.yaml"
    text = mech_path.read_text()
    # the simulator writes the true noise per unit; point the mechanism at it and add
    # an identity calibration for two units
    write_calibration(
        tmp_path / "calibration.yaml",
        CalibrationFile(
            units={
                "imu0": UnitCalibration(
                    accelerometer=SensorCorrection(bias=np.zeros(3), matrix=np.eye(3)),
                    gyroscope=SensorCorrection(bias=np.zeros(3), matrix=np.eye(3)),
                )
            },
            alignments=[Alignment(body="rod1", reference="imu0", unit="imu1", matrix=np.eye(3))],
        ),
    )
    if "noise:" not in text:
        text += "noise: noise/\n"
    text += "calibration: calibration.yaml\n"
    mech_path.write_text(text)
    mech = load_mechanism(mech_path)
    built = load_inputs(mech)
    assert list(built.units) == ["imu0", "imu1", "imu2", "imu3"]
    assert built.defaulted == {} or all(
        "random_walk" in term or "gauss_markov" in term
        for terms in built.defaulted.values()
        for term in terms
    )
    np.testing.assert_allclose(
        built.units["imu0"].accel_noise.white_noise_density,
        sim.config.accel_model.white_noise_density,
    )
    assert any("imu2: accelerometer not calibrated" in n for n in built.notes)
    # a single noise file stands for every unit
    write_noise(
        tmp_path / "one.yaml",
        UnitNoise(
            unit="imu0",
            accelerometer={a: _axis(1e-3, 1e-3, 5.0, 0.0) for a in "xyz"},
            gyroscope={a: _axis(1e-4, 1e-4, 5.0, 0.0) for a in "xyz"},
        ),
    )
    mech_path.write_text(text.replace("noise: noise/", "noise: one.yaml"))
    built = load_inputs(load_mechanism(mech_path))
    np.testing.assert_allclose(built.units["imu3"].accel_noise.white_noise_density, [1e-3] * 3)
    assert any("single file" in n for n in built.notes)


def test_filter_settings_from_section_and_overrides() -> None:
    from imucal.errors import SchemaError
    from imucal.estimation.inputs import filter_settings, settings_to_dict

    s = filter_settings(
        {"adaptive": False, "sigma_orientation_deg": 0.2, "sigma_placement_m": 1e-3},
        {"sigma_placement_m": 2e-3, "initial_rest_s": None},
    )
    assert s.adaptive is False
    assert s.sigma_orientation_rad == pytest.approx(math.radians(0.2))
    assert s.sigma_placement_m == 2e-3  # override wins
    assert s.initial_rest_s == 0.0  # None override skipped: default (detect) kept
    assert settings_to_dict(s)["sigma_orientation_deg"] == pytest.approx(0.2)
    for section, pattern in (
        ({"adaptiv": True}, r"filter\.adaptiv: unknown filter option"),
        ({"adaptive": "yes"}, r"filter\.adaptive: expected true or false"),
        ({"sigma_placement_m": "a"}, r"filter\.sigma_placement_m: expected a number"),
        ({"sigma_placement_m": -1}, r"filter\.sigma_placement_m: expected a non-negative"),
    ):
        with pytest.raises(SchemaError, match=pattern):
            filter_settings(section, path=Path("m.yaml"))


def test_read_true_vectors(tmp_path: Path) -> None:
    import yaml

    from imucal.errors import SchemaError
    from imucal.estimation.inputs import read_true_vectors

    sim = run()
    write_pendulum(sim, tmp_path / "sim")
    truth = read_true_vectors(tmp_path / "sim" / "truth.yaml")
    for joint, units in sim.truth.vectors_m.items():
        for unit, vector in units.items():
            np.testing.assert_allclose(truth[joint][unit], vector)
    from_mech = read_true_vectors(tmp_path / "sim" / "mechanism.yaml")
    np.testing.assert_allclose(
        from_mech["elbow"]["imu3"], sim.mechanism["joints"]["elbow"]["vectors"]["imu3"]
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"vectors": {"base": {"imu0": [0, 1]}}}))
    with pytest.raises(SchemaError, match=r"vectors\.base\.imu0: expected 3 numbers"):
        read_true_vectors(bad)
    bad.write_text(yaml.safe_dump({"other": 1}))
    with pytest.raises(SchemaError, match="expected a 'vectors:' mapping"):
        read_true_vectors(bad)


def test_terms_reported_absent_are_zero_not_defaulted() -> None:
    sim = run()
    mech = mechanism(sim)
    reason = {"gauss_markov": "no Gauss-Markov hump inside the curve"}
    absent_gm = AxisNoise(
        white_noise_density=2e-4,
        bias_instability=None,
        random_walk=3e-6,
        gauss_markov=None,
        absent=reason,
    )
    absent_walk = AxisNoise(
        white_noise_density=1e-3,
        bias_instability=None,
        random_walk=None,
        gauss_markov=GaussMarkov.from_tau(2e-3, 100.0),
        absent={"random_walk": "never more than 0.1 % of the Allan variance"},
    )
    noise = {
        "imu0": UnitNoise(
            unit="imu0",
            accelerometer={a: absent_walk for a in "xyz"},
            gyroscope={a: absent_gm for a in "xyz"},
        )
    }
    built = build_inputs(mech, sim.logs, noise=noise)
    acc = built.units["imu0"].accel_noise
    np.testing.assert_array_equal(acc.random_walk, [0.0] * 3)
    np.testing.assert_allclose(acc.gm_sigma, [2e-3] * 3)
    gyro = built.units["imu0"].gyro_noise
    assert gyro is not None
    np.testing.assert_array_equal(gyro.gm_sigma, [0.0] * 3)
    np.testing.assert_array_equal(gyro.gm_beta, [0.0] * 3)
    np.testing.assert_allclose(gyro.random_walk, [3e-6] * 3)
    assert "imu0" not in built.defaulted
    note = next(n for n in built.notes if "absent from the noise files' models" in n)
    assert "imu0 accelerometer.random_walk.x" in note and "gyroscope.gauss_markov.z" in note


def _allan_reason(name: str, *, adequate: bool) -> str:
    """The ``absent:`` reason ``imucal allan`` writes for a left-out term (its own
    wording, from ``imucal.noise.model``), for a model that does or does not describe
    the curve."""
    from imucal.noise.model import _why_absent
    from imucal.noise.results import Adequacy

    fit = Adequacy(
        chi2_per_dof=1.0 if adequate else 40.0,
        inside_1sigma=0.7,
        inside_3sigma=1.0 if adequate else 0.6,
        within_10_percent=0.9,
        failing_tau_s=() if adequate else (1000.0, 2000.0),
        adequate=adequate,
    )
    reason = _why_absent(name, "no improvement in the fit", fit, {name: 1e-5})
    if name == "gauss_markov":  # as imucal.noise.model.fit_noise_model prefixes it
        reason = f"no Gauss-Markov signature: {reason}"
    return reason


def test_not_identified_bias_terms_take_the_default_ruled_out_are_zero(tmp_path: Path) -> None:
    """A bias term the noise file marks "not identified" (its model does not describe
    the Allan curve) takes the datasheet default and is listed under ``defaulted`` with
    the reason; a "ruled out" one is zero (through the file format, as allan writes
    it)."""
    from imucal.estimation.inputs import NOT_IDENTIFIED_NOTE, not_identified
    from imucal.noise.files import read_noise

    assert not_identified(_allan_reason("random_walk", adequate=False))
    assert not_identified(_allan_reason("gauss_markov", adequate=False))
    assert not not_identified(_allan_reason("random_walk", adequate=True))
    assert not not_identified(_allan_reason("gauss_markov", adequate=True))
    assert not not_identified("the simulated bias is a Gauss-Markov process")

    sim = run()
    mech = mechanism(sim)

    def axis(adequate: bool, white: float) -> AxisNoise:
        return AxisNoise(
            white_noise_density=white,
            bias_instability=None,
            random_walk=None,
            gauss_markov=None,
            absent={
                "random_walk": _allan_reason("random_walk", adequate=adequate),
                "gauss_markov": _allan_reason("gauss_markov", adequate=adequate),
            },
        )

    noise = {}
    for unit, adequate in (("imu0", False), ("imu1", True)):
        path = tmp_path / f"{unit}.yaml"
        write_noise(
            path,
            UnitNoise(
                unit=unit,
                accelerometer={a: axis(adequate, 1e-3) for a in "xyz"},
                gyroscope={a: axis(adequate, 2e-4) for a in "xyz"},
            ),
        )
        noise[unit] = read_noise(path)
    built = build_inputs(mech, sim.logs, noise=noise)

    # not identified: the hardware class's defaults, listed with the reason
    acc0 = built.units["imu0"].accel_noise
    gyro0 = built.units["imu0"].gyro_noise
    assert gyro0 is not None
    np.testing.assert_array_equal(acc0.white_noise_density, [1e-3] * 3)  # from the file
    np.testing.assert_array_equal(acc0.gm_sigma, DEFAULT_ACCEL_NOISE.gm_sigma)
    np.testing.assert_allclose(acc0.gm_beta, 1 / np.array(DEFAULT_ACCEL_NOISE.gm_tau_c_s))
    np.testing.assert_array_equal(acc0.random_walk, DEFAULT_ACCEL_NOISE.random_walk)
    np.testing.assert_array_equal(gyro0.gm_sigma, DEFAULT_GYRO_NOISE.gm_sigma)
    np.testing.assert_allclose(gyro0.gm_beta, 1 / np.array(DEFAULT_GYRO_NOISE.gm_tau_c_s))
    np.testing.assert_array_equal(gyro0.random_walk, DEFAULT_GYRO_NOISE.random_walk)
    assert gyro0.random_walk[0] > 0 and gyro0.gm_sigma[0] > 0
    expected = [
        f"{sensor}.{term}.{a} ({NOT_IDENTIFIED_NOTE})"
        for sensor in ("accelerometer", "gyroscope")
        for a in "xyz"
        for term in ("gauss_markov", "random_walk")
    ]
    assert built.defaulted["imu0"] == expected
    assert any(n.startswith("noise defaults:") for n in built.notes)

    # ruled out: zero, not defaulted, in the note of zeroed terms
    acc1 = built.units["imu1"].accel_noise
    gyro1 = built.units["imu1"].gyro_noise
    assert gyro1 is not None
    for params in (acc1, gyro1):
        np.testing.assert_array_equal(params.gm_sigma, [0.0] * 3)
        np.testing.assert_array_equal(params.gm_beta, [0.0] * 3)
        np.testing.assert_array_equal(params.random_walk, [0.0] * 3)
    assert "imu1" not in built.defaulted
    note = next(n for n in built.notes if "absent from the noise files' models" in n)
    assert "imu1 accelerometer.gauss_markov.x" in note and "gyroscope.random_walk.z" in note
    assert "imu0" not in note

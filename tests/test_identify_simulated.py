"""``imucal identify`` against the simulated pendulum with random unit frames.

Truth: the simulator's joint vectors and axes (+z of n), rotated into each body's random
unit frame (tests/identify_sim.py). Short runs (20 s at 50 Hz) keep each identify call
at a few seconds.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from identify_sim import Case, angle_deg, make_case, perpendicular

from commands.main import cli
from imucal.errors import IdentifyError
from imucal.estimation.inputs import load_inputs
from imucal.identify import IdentifyResult, IdentifySettings, identify
from imucal.identify.run import AXIS_SIGMA_WARN_DEG, UNIT_FRAME_SIGMA_DEG, VECTOR_GUESS_SIGMA_M
from imucal.kinematics.mechanism import load_mechanism, load_sketch, missing_geometry

FAST = {"duration_s": 20.0, "rate_hz": 50.0, "rest_s": 1.0, "drive_s": 18.0}


def _run(sketch: Path, settings: IdentifySettings | None = None) -> IdentifyResult:
    mechanism = load_sketch(sketch)
    inputs = load_inputs(mechanism)
    return identify(mechanism, inputs.units, inputs.t_ns, settings)


def _errors(case: Case, result: IdentifyResult) -> tuple[float, float]:
    """Largest axis error (deg, sign counts) and perpendicular u error (m)."""
    axis_err, u_err = 0.0, 0.0
    for joint in result.joints.values():
        for unit, u in joint.vectors_m.items():
            truth_axis = case.axes[joint.name][unit]
            axis_err = max(axis_err, angle_deg(joint.axis_units[unit], truth_axis))
            du = perpendicular(u, truth_axis) - perpendicular(
                case.vectors[joint.name][unit], truth_axis
            )
            u_err = max(u_err, float(np.linalg.norm(du)))
    return axis_err, u_err


@pytest.fixture(scope="module")
def oriented(tmp_path_factory: pytest.TempPathFactory) -> tuple[Case, Path, dict[str, Any]]:
    """Random unit frames; the sketch's orientations 10 deg off, axes 10 deg, u 5 cm."""
    out = tmp_path_factory.mktemp("oriented")
    case = make_case(out, seed=3, orientation_error_deg=10.0, **FAST)
    # the simulator's unit frames are exact: no unit-frame floor on the axis σ
    result = CliRunner().invoke(
        cli,
        [
            "identify",
            str(case.sketch),
            "-o",
            str(out / "mechanism.yaml"),
            "--unit-frame-sigma-deg",
            "0",
        ],
    )
    assert result.exit_code == 0, result.output
    return case, out / "mechanism.yaml", yaml.safe_load((out / "mechanism.yaml").read_text())


def test_axes_and_vectors_within_targets(oriented: tuple[Case, Path, dict[str, Any]]) -> None:
    case, path, data = oriented
    mechanism = load_mechanism(path)
    for joint in mechanism.joints.values():
        section = data["identify"]["joints"][joint.name]
        for unit, u in joint.vectors_m.items():
            truth_axis = case.axes[joint.name][unit]
            # sign counts: with the sketch's orientations right to 10 deg, +z of n
            assert angle_deg(np.array(section["axis_units"][unit]), truth_axis) < 0.5
            du = perpendicular(u, truth_axis) - perpendicular(
                case.vectors[joint.name][unit], truth_axis
            )
            assert np.linalg.norm(du) < 0.005, (joint.name, unit, du)
        assert joint.axis is not None
        assert angle_deg(joint.axis, np.array([0.0, 0.0, 1.0])) < 11.0  # n: heading from sketch


def test_written_file_is_a_complete_mechanism(oriented: tuple[Case, Path, dict[str, Any]]) -> None:
    _, path, data = oriented
    mechanism = load_mechanism(path)  # what estimate reads
    assert missing_geometry(mechanism) == []
    assert all(b.initial_orientation is not None for b in mechanism.bodies.values())
    assert mechanism.filter["sigma_vector_initial_m"] >= 0.001
    for name in ("base", "elbow"):
        entry = data["identify"]["joints"][name]
        assert entry["identified"] is True
        assert 0.0 < entry["axis_sigma_deg"] < 0.5
        assert "along the axis" in entry["unobservable"][0]
        assert entry["excitation"]["residual_ratio"] < 0.5
    assert mechanism.identify["joints"]["base"]["angle_range_deg"] > 20.0


def test_sign_follows_the_sketch_and_fails_when_flipped(
    oriented: tuple[Case, Path, dict[str, Any]], tmp_path: Path
) -> None:
    case, _, _ = oriented
    data = yaml.safe_load(case.sketch.read_text())
    for joint in data["joints"].values():
        joint["axis"] = [-x for x in joint["axis"]]
    data["logs"] = {u: str(case.sketch.parent / p) for u, p in data["logs"].items()}
    data["reference"] = str(case.sketch.parent / data["reference"])
    flipped = tmp_path / "flipped.yaml"
    flipped.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _run(flipped)  # default settings: the unit-frame floor of real units
    floor = IdentifySettings().unit_frame_sigma_deg
    assert floor == UNIT_FRAME_SIGMA_DEG > 0.0
    for joint in result.joints.values():
        for unit, axis in joint.axis_units.items():
            assert angle_deg(axis, -case.axes[joint.name][unit]) < 0.5
        assert (
            joint.axis_n is not None
            and joint.axis_n @ np.array(data["joints"][joint.name]["axis"]) > 0
        )
        # the floor is added in quadrature to the data's σ, and is not a motion warning
        data_sigma = joint.excitation["axis_data_sigma_deg"]
        assert 0.0 < data_sigma < AXIS_SIGMA_WARN_DEG
        assert joint.axis_sigma_deg == pytest.approx(math.hypot(data_sigma, floor), rel=1e-9)
        assert not any("poorly determined" in w for w in joint.warnings)
    assert any("unit-frame accuracy" in n for n in result.notes)


def test_swapped_units_are_flagged(
    oriented: tuple[Case, Path, dict[str, Any]], tmp_path: Path
) -> None:
    case, _, _ = oriented
    data = yaml.safe_load(case.sketch.read_text())
    logs = {u: str(case.sketch.parent / p) for u, p in data["logs"].items()}
    logs["imu0"], logs["imu2"] = logs["imu2"], logs["imu0"]
    data["logs"] = logs
    data["reference"] = str(case.sketch.parent / data["reference"])
    swapped = tmp_path / "swapped.yaml"
    swapped.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _run(swapped)
    assert any("base" in w and "swapped" in w for w in result.warnings), result.warnings
    assert result.joints["base"].excitation["residual_ratio"] > 0.5


def test_sketch_alone_with_outliers_and_saturation(tmp_path: Path) -> None:
    """No axes, no vectors, no orientations; spikes on every unit and 2 s of clipping."""
    rng = np.random.default_rng(7)

    def corrupt(unit: str, t_s: Any, gyro: Any, accel: Any) -> tuple[Any, Any]:
        gyro, accel = gyro.copy(), accel.copy()
        k = rng.choice(np.arange(60, t_s.size), size=15, replace=False)
        accel[k, rng.integers(0, 3, k.size)] += rng.choice([-1.0, 1.0], k.size) * 40.0
        gyro[k[:5], 0] += 6.0
        if unit == "imu3":
            clip = (t_s > 8.0) & (t_s < 10.0)
            level = 0.6 * np.abs(accel[clip]).max()
            accel[clip] = np.clip(accel[clip], -level, level)
        return gyro, accel

    case = make_case(tmp_path, seed=4, keep_axes=False, edit_logs=corrupt, **FAST)
    data = yaml.safe_load(case.sketch.read_text())
    for joint in data["joints"].values():
        joint.pop("vectors")
    case.sketch.write_text(yaml.safe_dump(data, sort_keys=False))
    assert missing_geometry(load_sketch(case.sketch))
    result = _run(case.sketch)
    # no sketch axis: the sign is the stated convention, so compare directions only
    for joint in result.joints.values():
        for unit, u in joint.vectors_m.items():
            truth_axis = case.axes[joint.name][unit]
            err = angle_deg(joint.axis_units[unit], truth_axis)
            assert min(err, 180.0 - err) < 0.5
            du = perpendicular(u, truth_axis) - perpendicular(
                case.vectors[joint.name][unit], truth_axis
            )
            assert np.linalg.norm(du) < 0.005, (joint.name, unit, du)
    assert any("spike" in n for n in result.notes)
    # the parent's and child's axes are the same physical direction (consistent signs)
    elbow, base = result.joints["elbow"], result.joints["base"]
    assert angle_deg(elbow.axis_units["imu0"], base.axis_units["imu0"]) < 0.5


def test_joint_without_motion_is_reported_and_keeps_the_sketch(tmp_path: Path) -> None:
    case = make_case(tmp_path, seed=5, duration_s=8.0, rate_hz=50.0, rest_s=8.0, drive_s=0.0)
    result = _run(case.sketch)
    sketch = load_sketch(case.sketch)
    for name in ("base", "elbow"):
        joint = result.joints[name]
        assert not joint.identified
        assert any(w.startswith(f"joint {name} hardly moved") for w in result.warnings)
        for unit, u in joint.vectors_m.items():
            np.testing.assert_allclose(u, sketch.joints[name].vectors_m[unit])


def test_from_to_and_a_stretch_too_short(
    oriented: tuple[Case, Path, dict[str, Any]], tmp_path: Path
) -> None:
    case, _, _ = oriented
    result = _run(case.sketch, IdentifySettings(from_s=5.0, to_s=15.0))
    assert result.stretch_s[0] == pytest.approx(5.0, abs=0.03)
    assert result.stretch_s[1] == pytest.approx(15.0, abs=0.03)
    with pytest.raises(IdentifyError, match="shorter than 2 s"):
        _run(case.sketch, IdentifySettings(from_s=5.0, to_s=6.0))
    out = tmp_path / "m.yaml"
    cli_result = CliRunner().invoke(
        cli, ["identify", str(case.sketch), "-o", str(out), "--from", "5", "--to", "6"]
    )
    assert cli_result.exit_code == 1
    assert "shorter than 2 s" in cli_result.output
    assert "Traceback" not in cli_result.output
    assert not out.exists()


def test_bad_sketch_names_the_key(tmp_path: Path) -> None:
    sketch = tmp_path / "sketch.yaml"
    sketch.write_text(
        "schema: imucal.mechanism/1\ngravity: [0, -9.81, 0]\nbodies:\n  rod1: {units: [imu0]}\n"
        "joints:\n  base: {type: revolute, parent: ground, child: rod1}\nlogs: {}\n"
    )
    out = tmp_path / "m.yaml"
    result = CliRunner().invoke(cli, ["identify", str(sketch), "-o", str(out)])
    assert result.exit_code == 1
    assert "logs.imu0" in result.output
    assert not out.exists()


def test_spherical_joint_moved_about_one_axis_only(
    oriented: tuple[Case, Path, dict[str, Any]], tmp_path: Path
) -> None:
    """The base declared spherical: u across the (real) axis is found, along it the σ
    is wide and the warning asks for rotations about all three axes."""
    case, _, _ = oriented
    data = yaml.safe_load(case.sketch.read_text())
    data["joints"]["base"]["type"] = "spherical"
    data["joints"]["base"].pop("axis")
    data["logs"] = {u: str(case.sketch.parent / p) for u, p in data["logs"].items()}
    data["reference"] = str(case.sketch.parent / data["reference"])
    sketch = tmp_path / "spherical.yaml"
    sketch.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _run(sketch)
    base = result.joints["base"]
    assert base.axis_n is None and base.identified
    axis = case.axes["base"]["imu0"]
    du = perpendicular(base.vectors_m["imu0"], axis) - perpendicular(
        case.vectors["base"]["imu0"], axis
    )
    assert np.linalg.norm(du) < 0.005
    sigma = base.vector_sigmas_m["imu0"]
    assert float(np.abs(sigma @ axis)) > 0.01  # along the unexcited direction
    assert any("base" in w and "all three axes" in w for w in result.warnings)


def test_vectors_not_identifiable_from_too_little_motion(
    oriented: tuple[Case, Path, dict[str, Any]], tmp_path: Path
) -> None:
    """A slow swing buried in accelerometer noise (1 m/s², 10x a consumer unit's): the
    joints turn (10-20 deg) but their centripetal and tangential accelerations are far
    below the noise, so u is not determined. The output says so (vectors_identified
    false, a warning naming the joint), the data's σ is wide, the u written sit near the
    sketch's guesses with the guess's σ (tests/test_identify_guesses.py checks that in
    detail), and the filter's initial u σ written for estimate covers it."""
    noise = np.random.default_rng(7)

    def noisy(unit: str, t_s: Any, gyro: Any, accel: Any) -> tuple[Any, Any]:
        return gyro, accel + 1.0 * noise.normal(size=accel.shape)

    case = make_case(
        tmp_path,
        seed=6,
        duration_s=12.0,
        rate_hz=50.0,
        rest_s=1.0,
        drive_s=10.0,
        amplitude_deg=0.5,
        edit_logs=noisy,
    )
    out = tmp_path / "mechanism.yaml"
    cli_result = CliRunner().invoke(cli, ["identify", str(case.sketch), "-o", str(out)])
    assert cli_result.exit_code == 0, cli_result.output
    data = yaml.safe_load(out.read_text())
    sketch = load_sketch(case.sketch)
    sigma_initial = data["filter"]["sigma_vector_initial_m"]
    for name in ("base", "elbow"):
        entry = data["identify"]["joints"][name]
        assert entry["identified"] and not entry["vectors_identified"]
        assert any("NOT identifiable" in w for w in entry["warnings"])
        assert f"joint {name}: the vectors u are NOT identifiable" in cli_result.output
        worst = max(max(s) for s in entry["vector_sigmas_m"].values())
        assert entry["excitation"]["vectors_data_sigma_m"] > 0.05  # the data: blind
        assert worst == pytest.approx(VECTOR_GUESS_SIGMA_M, rel=0.01)  # the guess's σ
        assert sigma_initial >= worst
        assert data["identify"]["vector_guess_sigma_m"] == VECTOR_GUESS_SIGMA_M
        for unit, u in data["joints"][name]["vectors"].items():  # the guesses are kept
            np.testing.assert_allclose(u, sketch.joints[name].vectors_m[unit], atol=1e-6)
    # the well-excited case: identified, within the targets despite the prior
    # (the halves' axes agree, and the reported σ covers half their difference)
    for entry in oriented[2]["identify"]["joints"].values():
        assert entry["vectors_identified"]
        split = entry["excitation"]["axis_split_half_deg"]
        assert 0.0 < split < AXIS_SIGMA_WARN_DEG  # no warning on a well-excited joint
        assert max(entry["axis_sigmas_deg"].values()) >= 0.5 * split - 1e-4

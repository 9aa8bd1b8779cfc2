"""``imucal estimate`` on real recordings: a start without rest, consistency, refusals.

The data are the first 3 s of the two TCMA development trials (``tests/data/tcma/``, see
its README for the source, licence and changes): the KUKA arm moves from its first
sample, the pendulum rests about 0.27 s. The truth is independent of the filter: the
joint encoders (KUKA) and the optical-marker inverse kinematics (pendulum), compared
with their constant offset removed (the reference's zero is arbitrary).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.stats import chi2

from commands.main import cli
from imucal.errors import EstimationError
from imucal.estimation.evaluation import RunEvaluation, evaluate_run
from imucal.estimation.inputs import FilterInputs, filter_settings, load_inputs, read_true_vectors
from imucal.estimation.run import FilterSettings, run_filter
from imucal.io.reference import read_reference
from imucal.kinematics.mechanism import Mechanism, load_mechanism

DATA = Path(__file__).parent / "data" / "tcma"


@lru_cache(maxsize=2)
def trial(name: str) -> tuple[Mechanism, FilterInputs]:
    mechanism = load_mechanism(DATA / name / "mechanism.yaml")
    return mechanism, load_inputs(mechanism)


def run(name: str, **changes: Any) -> RunEvaluation:
    mechanism, inputs = trial(name)
    return evaluated(mechanism, inputs, **changes)


def evaluated(
    mechanism: Mechanism,
    inputs: FilterInputs,
    true_vectors: Path | None = None,
    **changes: Any,
) -> RunEvaluation:
    """The default filter with ``changes`` on a trial, evaluated against its reference
    (and ``true_vectors``' u when given)."""
    settings = replace(filter_settings(mechanism.filter, {}), **changes)
    result = run_filter(mechanism, inputs.units, inputs.t_ns, settings)
    assert mechanism.reference is not None
    return evaluate_run(
        mechanism,
        result,
        inputs,
        label="KF1" if settings.estimate_vectors else "KF2",
        settings=settings,
        reference=read_reference(mechanism.reference),
        true_vectors_m=None if true_vectors is None else read_true_vectors(true_vectors),
    )


def worst_joint_deg(outcome: RunEvaluation) -> float:
    assert outcome.comparison is not None
    return max(e.angle_rms_offset_removed_deg for e in outcome.comparison.joints.values())


def fraction_above_99(outcome: RunEvaluation) -> float:
    nis, dof = outcome.result.nis, outcome.result.nis_dof
    return float(np.mean(nis > chi2.ppf(0.99, dof)))


def test_kuka_starts_while_moving() -> None:
    """No rest at all: the default start takes the few quasi-static samples the
    recording offers and tracks the encoders."""
    outcome = run("kuka1")
    start = outcome.summary["start"]
    assert start["window"] == "detected"
    assert 1 <= start["window_samples"] <= 10
    assert start["gyro_bias"].startswith("window mean rate")
    # the initial state follows from the first sample; velocities from the joints
    assert set(start["initial_velocity_m_s"]) == set(trial("kuka1")[0].units())
    assert worst_joint_deg(outcome) <= 1.5
    assert fraction_above_99(outcome) <= 0.05
    # u stays in its plausible range: 3 prior sigma of the mechanism's value ⊥ the axis
    mechanism = trial("kuka1")[0]
    for joint, units in outcome.result.vectors_m.items():
        for unit, series in units.items():
            step = series[-1] - np.asarray(mechanism.joints[joint].vectors_m[unit])
            assert np.linalg.norm(step) <= 3 * 0.025 + 0.025 + 1e-9


def test_kuka_given_rest_is_refused() -> None:
    """The old default (a 2 s rest) on a log that moves at once: refused, with a reason."""
    mechanism, inputs = trial("kuka1")
    with pytest.raises(EstimationError, match="moves during the initial rest"):
        run_filter(mechanism, inputs.units, inputs.t_ns, FilterSettings(initial_rest_s=2.0))


def test_pendulum_window_and_consistency() -> None:
    """The pendulum's short rest is found from the data; the adapted constraint noise
    keeps NIS within its bounds where the nominal deviations do not."""
    outcome = run("pend4")
    start = outcome.summary["start"]
    # the recording rests about 0.27 s (27-35 samples at 128 Hz) before it swings
    assert 20 <= start["window_samples"] <= 45
    assert start["attitude"].startswith("gravity over the window")
    assert worst_joint_deg(outcome) <= 1.5
    assert fraction_above_99(outcome) <= 0.05
    mean = float(np.mean(outcome.result.nis / outcome.result.nis_dof))
    assert 0.1 < mean < 2.0
    adapted = outcome.summary["noise_adaptation"]["groups"]
    assert any(g["first_adapted_s"] is not None for g in adapted.values())
    nominal = run("pend4", adapt_measurement_noise=False)
    assert fraction_above_99(nominal) > 0.3
    assert not any(
        g["first_adapted_s"] is not None
        for g in nominal.summary["noise_adaptation"]["groups"].values()
    )


@pytest.fixture
def kuka_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "kuka1"
    shutil.copytree(DATA / "kuka1", folder)
    return folder


def _summary(folder: Path) -> dict[str, Any] | None:
    path = folder / "summary.yaml"
    return yaml.safe_load(path.read_text()) if path.exists() else None


@pytest.mark.parametrize(
    ("rest", "reason"),
    [
        ("2", "moves during the initial rest"),
        ("1e9", "longer than the log"),
        ("nan", "finite number of seconds"),
    ],
)
def test_refused_runs_write_no_result(
    cli_runner: Any, kuka_dir: Path, tmp_path: Path, rest: str, reason: str
) -> None:
    out = tmp_path / f"out_{rest}"
    res = cli_runner.invoke(
        cli, ["estimate", str(kuka_dir / "mechanism.yaml"), "-o", str(out), "--initial-rest", rest]
    )
    assert res.exit_code in (1, 2), res.output
    summary = _summary(out)
    if res.exit_code == 1:
        assert reason in res.stderr
        assert "refused at t = 0.000 s" in res.stderr
        assert summary is not None and summary["status"] == "refused"
        assert reason in summary["reason"]
    for claim in ("joint_vectors", "nis", "reference_errors", "run"):
        assert summary is None or claim not in summary
    assert not (out / "states.csv").exists()


def test_one_row_logs_write_no_result(cli_runner: Any, kuka_dir: Path, tmp_path: Path) -> None:
    import gzip

    for log in (kuka_dir / "run").glob("imu*.csv.gz"):
        with gzip.open(log, "rt") as handle:
            lines = handle.readlines()[:2]
        with gzip.open(log, "wt") as handle:
            handle.writelines(lines)
    out = tmp_path / "one"
    res = cli_runner.invoke(cli, ["estimate", str(kuka_dir / "mechanism.yaml"), "-o", str(out)])
    assert res.exit_code == 1
    summary = _summary(out)
    assert summary is None or (summary["status"] == "refused" and "joint_vectors" not in summary)
    assert not (out / "states.csv").exists()


def test_default_command_on_the_pendulum(cli_runner: Any, tmp_path: Path) -> None:
    out = tmp_path / "pend"
    res = cli_runner.invoke(
        cli, ["estimate", str(DATA / "pend4" / "mechanism.yaml"), "-o", str(out)]
    )
    assert res.exit_code == 0, res.stderr
    summary = _summary(out)
    assert summary is not None and summary["status"] == "complete"
    assert summary["start"]["window"] == "detected"
    assert "start: detected window" in res.output
    for joint, errors in summary["reference_errors"].items():
        assert errors["angle_rms_offset_removed_deg"] <= 1.5, joint
        assert math.isfinite(errors["angle_offset_deg"])
    assert summary["nis"]["fraction_above_99"] <= 0.05


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9])
def test_correlation_factor_against_ar1(phi: float) -> None:
    """τ of an AR(1) sequence is (1 + φ) / (1 − φ) (closed form)."""
    from imucal.estimation.run import correlation_factor

    rng = np.random.default_rng(3)
    x = np.empty(200_000)
    x[0] = 0.0
    noise = rng.standard_normal(x.size)
    for k in range(1, x.size):
        x[k] = phi * x[k - 1] + noise[k]
    want = math.sqrt((1 + phi) / (1 - phi))
    assert correlation_factor(x) == pytest.approx(want, rel=0.1)
    assert correlation_factor(x[:50]) == 1.0  # too short to say


def _cut_trial(source: Path, folder: Path, start_s: float) -> Path:
    """Copy a slice trial, every log (IMU and reference) cut to begin ``start_s`` after
    the first sample: a recording that starts mid-swing. Returns the mechanism file."""
    import gzip

    shutil.copytree(source, folder)
    for log in (folder / "run").glob("*.csv.gz"):
        with gzip.open(log, "rt") as handle:
            header, *rows = handle.readlines()
        t0 = int(rows[0].split(",")[0])
        keep = [r for r in rows if int(r.split(",")[0]) >= t0 + round(start_s * 1e9)]
        with gzip.open(log, "wt") as handle:
            handle.writelines([header, *keep])
    return folder / "mechanism.yaml"


def test_units_of_a_log_that_never_rests(tmp_path: Path) -> None:
    """Cut 1 s into the swing the pendulum's lower units never turn slower than 60 deg/s:
    rad/s is judged by a gyroscope's full scale (2000 deg/s) and accepted; the same
    values as deg/s (57 x larger) exceed it and are refused, naming the option."""
    from imucal.io.readers import read_log
    from imucal.io.validation import GYRO_REST_LIMIT_RAD_S, check_units, require_plausible_units

    _cut_trial(DATA / "pend4", tmp_path / "cut", 1.0)
    never = 0
    for path in sorted((tmp_path / "cut" / "run").glob("*imu.csv.gz")):
        log = read_log(path)
        assert log.gyro is not None
        check = check_units(log.accel, log.gyro, rate_hz=log.rate_hz)
        assert check.plausible, check.problems
        if check.rate_at_rest is not None and check.rate_at_rest > GYRO_REST_LIMIT_RAD_S:
            never += 1
            assert check.never_rests
        assert require_plausible_units(log) == []
        as_deg = check_units(log.accel, np.degrees(log.gyro), rate_hz=log.rate_hz)
        assert not as_deg.plausible and "--gyro-unit deg/s" in " ".join(as_deg.problems)
    assert never >= 1  # the check would have refused this slice before


def test_estimate_assume_units(cli_runner: Any, tmp_path: Path) -> None:
    """A log in the wrong unit is refused with the option to give; ``--assume-units``
    runs it, the problem kept as a note in the summary."""
    import gzip

    folder = tmp_path / "pend"
    shutil.copytree(DATA / "pend4", folder)
    log = folder / "run" / "upper_imu.csv.gz"
    with gzip.open(log, "rt") as handle:
        header, *rows = handle.readlines()
    scaled = []
    for row in rows:
        cells = row.strip().split(",")
        cells[4:7] = [f"{float(c) / 9.80665:.6f}" for c in cells[4:7]]  # g, not m/s^2
        scaled.append(",".join(cells) + "\n")
    with gzip.open(log, "wt") as handle:
        handle.writelines([header, *scaled])
    args = ["estimate", str(folder / "mechanism.yaml"), "-o", str(tmp_path / "out")]
    refused = cli_runner.invoke(cli, args)
    assert refused.exit_code == 1 and "--accel-unit g" in refused.stderr
    assert "--assume-units" in refused.stderr
    assumed = cli_runner.invoke(cli, [*args, "--assume-units", "--no-adapt"])
    summary = _summary(tmp_path / "out")
    assert summary is not None, assumed.stderr
    notes = " ".join(summary["inputs"]["notes"])
    assert "units not checked (--assume-units)" in notes and "--accel-unit g" in notes


def test_mid_swing_start_with_its_pose(cli_runner: Any, tmp_path: Path) -> None:
    """The pendulum slice cut 1 s into its swing (no rest, the lower units never slower
    than 60 deg/s) runs with the default command once the mechanism gives the pose at the
    cut (each body's initial_orientation from the marker IK's joint angles there, an
    independent truth): it was refused by the unit check before. The aligned prior of the
    uncut file is 20-110 deg off at the cut and is not tracked (docs/estimate.md)."""
    import gzip

    mechanism_file = _cut_trial(DATA / "pend4", tmp_path / "cut", 1.0)
    with gzip.open(DATA / "pend4" / "run" / "markers_ik.csv.gz", "rt") as handle:
        ref = np.loadtxt(handle, delimiter=",", comments="#")
    at_cut = int(np.searchsorted(ref[:, 0], ref[0, 0] + 1e9))
    turned = ref[at_cut, 1:] - ref[0, 1:]  # joint angles since the aligned first pose, rad
    data = yaml.safe_load(mechanism_file.read_text())
    from scipy.spatial.transform import Rotation

    pose = Rotation.identity()
    for joint, angle in zip(data["joints"].values(), turned, strict=True):
        axis = np.asarray(joint["axis"], dtype=np.float64)
        pose = pose * Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle)
        x, y, z, w = pose.as_quat()
        data["bodies"][joint["child"]]["initial_orientation"] = [
            float(w),
            float(x),
            float(y),
            float(z),
        ]
    assert math.degrees(float(np.sum(turned))) > 90.0  # the lower body has swung far
    mechanism_file.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    res = cli_runner.invoke(cli, ["estimate", str(mechanism_file), "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    summary = _summary(out)
    assert summary is not None and summary["status"] == "complete"
    assert summary["start"]["window_samples"] == 0  # swinging from the first sample
    for joint, errors in summary["reference_errors"].items():
        assert errors["angle_rms_offset_removed_deg"] <= 2.0, joint
    assert summary["nis"]["fraction_above_99"] <= 0.05


def _realigned_cuts_module() -> Any:
    """``benchmarks/realigned_cuts.py`` (the benchmarks are not a package)."""
    import importlib.util
    import sys

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "realigned_cuts.py"
    spec = importlib.util.spec_from_file_location("imucal_bench_realigned_cuts", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _realigned_cut_function() -> Any:
    return _realigned_cuts_module().realigned_cut


def test_realigned_cut_turns_the_frames_by_the_reference(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The realignment's kinematics against the data: the rates of the bodies' rotations
    from the encoders and the file's axes (product of exponentials) agree with the gyros
    turned into n (0.008-0.018 rad/s RMS on the whole trial), where a flipped sign or no
    motion at all do not; and a cut trial's first samples read, in its new frames, what
    the old frames read turned by the body's rotation."""
    from imucal.io.readers import read_log

    module = _realigned_cuts_module()
    folder = DATA / "kuka1_20s"
    mechanism = load_mechanism(folder / "mechanism.yaml")
    right = module.rate_agreement(mechanism)
    assert max(right.values()) < 0.03, right
    original = module._reference_deltas
    monkeypatch.setattr(
        module, "_reference_deltas", lambda *a: {k: -v for k, v in original(*a).items()}
    )
    flipped = module.rate_agreement(mechanism)
    monkeypatch.setattr(module, "_reference_deltas", original)
    assert min(flipped[b] / right[b] for b in right) > 10.0, (flipped, right)
    made = module.realigned_cut(folder, 10.0, tmp_path / "cut")
    cut = load_mechanism(made.folder / "mechanism.yaml")
    for unit, path in cut.logs.items():
        body = next(b for b, spec in cut.bodies.items() if unit in spec.units)
        old = read_log(mechanism.logs[unit])
        new = read_log(path)
        k = int(np.searchsorted(old.t_ns, new.t_ns[0]))
        np.testing.assert_allclose(
            new.gyro[:5], old.gyro[k : k + 5] @ made.body_rotation[body].T, atol=1e-8
        )
    # the base joint's axis (parent: ground) is not turned; q2's is turned by link_1
    assert np.allclose(cut.joints["q1"].axis, mechanism.joints["q1"].axis)
    turned = made.body_rotation["link_1"] @ np.asarray(mechanism.joints["q2"].axis)
    assert np.allclose(cut.joints["q2"].axis, turned)


@pytest.mark.parametrize("gate", [True, False])
def test_kuka_cut_while_turning_and_aligned_there(
    tmp_path: Path, gate: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another KUKA recording as the converter makes them: the 20-s slice cut at 10 s,
    its unit frames aligned again at the cut (benchmarks/realigned_cuts.py, from the
    encoders and the file's axes). The arm turns there at a constant rate, so its first
    sample stays at its own running mean and its specific force at |g|: only the rate's
    size says it is no rest. The default start takes no window and tracks the encoders;
    taking that sample as a one-sample rest (its rate fused as a gyro bias, the
    velocities from the rest of the rate: the filter before the gate) does not."""
    import imucal.estimation.start as start_module

    if not gate:
        monkeypatch.setattr(start_module, "GYRO_BIAS_GATE_SIGMA", math.inf)
    made = _realigned_cut_function()(DATA / "kuka1_20s", 10.0, tmp_path / "cut")
    mechanism = load_mechanism(made.folder / "mechanism.yaml")
    outcome = evaluated(mechanism, load_inputs(mechanism))
    start = outcome.summary["start"]
    if gate:
        assert start["window"] == "none" and start["window_samples"] == 0
        # said: the still first sample, its rate, and what to give if it was a rest
        assert start["window_still_samples"] == 1
        assert start["window_gate_rate_rad_s"] > start["window_bounds"]["gyro_bias_gate_rad_s"]
        assert any(
            "as still as a rest" in note and "sigma_gyro_bias_initial_rad_s" in note
            for note in outcome.summary["unobservable"]
        )
        assert worst_joint_deg(outcome) <= 2.0
        assert fraction_above_99(outcome) <= 0.05
    else:
        assert start["window_samples"] == 1
        assert worst_joint_deg(outcome) > 2.0


def test_the_command_says_the_gate_took_a_still_start_as_motion(tmp_path: Path) -> None:
    """The start line of ``imucal estimate`` names the still samples the gate took as
    motion and their rate (the KUKA slice cut at 10 s and aligned there)."""
    from click.testing import CliRunner

    from commands.main import cli

    made = _realigned_cut_function()(DATA / "kuka1_20s", 10.0, tmp_path / "cut")
    res = CliRunner().invoke(
        cli, ["estimate", str(made.folder / "mechanism.yaml"), "-o", str(tmp_path / "out")]
    )
    assert res.exit_code == 0, res.output
    line = next(x for x in res.output.splitlines() if x.strip().startswith("start:"))
    assert "1 still sample turns at up to" in line and "taken as motion" in line

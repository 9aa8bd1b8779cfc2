"""A simulated run is judged against the simulator's truth, and says so.

After ``imucal simulate pendulum`` and ``imucal estimate`` without ``--true-vectors``, the
errors must be measured against the exact kinematics in ``truth.csv`` (not the
quantised encoders, not the perturbed initial vectors), the u errors against the true
vectors of ``truth.yaml``, and the summary, the report and the simulator's own record of
the initial vector errors must agree.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from commands.main import cli
from imucal.io.reference import read_truth_kinematics
from imucal.report import build_report
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum, write_pendulum


@pytest.fixture(scope="module")
def run() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=14.0, rest_s=2.0, seed=11))


@pytest.fixture(scope="module")
def sim_dir(run: PendulumRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sim") / "sim"
    write_pendulum(run, folder)
    return folder


def _summary(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(path.read_text(encoding="utf-8"))
    return data


def test_truth_csv_reads_back_the_simulated_motion(run: PendulumRun, sim_dir: Path) -> None:
    exact = read_truth_kinematics(sim_dir / "truth.csv")
    assert np.array_equal(exact.t_ns, run.truth.t_ns)
    for unit, r in run.truth.positions_m.items():
        np.testing.assert_allclose(exact.positions_m[unit], r, rtol=1e-9, atol=1e-12)
        v = run.truth.velocities_m_s[unit]
        np.testing.assert_allclose(exact.velocities_m_s[unit], v, rtol=1e-9, atol=1e-12)
    for body, q in run.truth.orientations.items():
        np.testing.assert_allclose(exact.orientations[body], q, rtol=1e-9, atol=1e-12)
    for joint, angle in run.truth.joint_angles_rad.items():
        np.testing.assert_allclose(exact.joint_angles_rad[joint], angle, rtol=1e-9, atol=1e-12)


def test_estimate_without_true_vectors_uses_the_truth(
    cli_runner: Any, run: PendulumRun, sim_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "est"
    res = cli_runner.invoke(cli, ["estimate", str(sim_dir / "mechanism.yaml"), "-o", str(out)])
    assert res.exit_code == 0, res.output + res.stderr
    summary = _summary(out / "summary.yaml")
    assert "simulation's truth" in summary["errors_measured_against"]
    assert "errors against the simulation's truth (truth.csv" in res.output  # printed too
    assert "sum |u error| against the true vectors of the simulation" in res.output
    assert "truth.yaml" in summary["vector_errors_measured_against"]
    # the initial u errors are the simulator's own record of how it perturbed them
    recorded = sum(
        float(np.sum(np.abs(e)))
        for units in run.initial_vector_errors_m.values()
        for e in units.values()
    )
    assert summary["joint_vector_errors"]["initial_sum_m"] == pytest.approx(recorded, rel=1e-9)

    # the same run with the truth files taken away: measured against the encoders
    bare = tmp_path / "bare"
    shutil.copytree(sim_dir, bare)
    (bare / "truth.csv").unlink()
    out2 = tmp_path / "est2"
    res = cli_runner.invoke(cli, ["estimate", str(bare / "mechanism.yaml"), "-o", str(out2)])
    assert res.exit_code == 0, res.output + res.stderr
    encoders = _summary(out2 / "summary.yaml")
    assert encoders["errors_measured_against"].startswith(
        "the joint-angle reference (encoders.csv)"
    )
    assert "joint_vector_errors" not in encoders  # no truth, no --true-vectors: no u errors
    # identical filter runs (the same states), different references: the exact velocities
    # leave only the filter's error, the differentiated 12-bit encoders add their own
    assert summary["joint_vectors"] == encoders["joint_vectors"]
    for unit, errors in summary["reference_unit_errors"].items():
        assert (
            errors["velocity_rms_m_s"] < encoders["reference_unit_errors"][unit]["velocity_rms_m_s"]
        )
    # and the angle errors against the truth are not limited by the encoder step
    for joint, errors in summary["reference_errors"].items():
        assert math.isfinite(errors["angle_rms_deg"])
        assert joint in encoders["reference_errors"]

    # the report states what the errors are measured against, from the summary
    report_dir = tmp_path / "report"
    (report_dir / "estimate").mkdir(parents=True)
    shutil.copy(out / "summary.yaml", report_dir / "estimate" / "summary.yaml")
    text = build_report(report_dir)
    assert "Errors against the simulation&#39;s truth (truth.csv" in text
    assert "measured against the simulation&#39;s truth" in text


def test_truth_is_used_only_when_both_files_are_the_simulator_s(
    sim_dir: Path, tmp_path: Path
) -> None:
    from imucal.errors import InputError
    from imucal.estimation.evaluation import find_simulation_truth
    from imucal.kinematics.mechanism import load_mechanism

    folder = tmp_path / "copy"
    shutil.copytree(sim_dir, folder)
    mechanism = load_mechanism(folder / "mechanism.yaml")
    assert find_simulation_truth(mechanism) is not None
    truth = yaml.safe_load((folder / "truth.yaml").read_text(encoding="utf-8"))
    (folder / "truth.yaml").write_text(yaml.safe_dump({**truth, "schema": "other/1"}))
    assert find_simulation_truth(mechanism) is None  # not the simulator's truth.yaml
    (folder / "truth.yaml").write_text(yaml.safe_dump(truth))
    lines = (folder / "truth.csv").read_text(encoding="utf-8").splitlines()
    cells = lines[5].split(",")
    cells[3] = "oops"
    lines[5] = ",".join(cells)
    (folder / "truth.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError, match="truth") as info:
        find_simulation_truth(mechanism)
    assert info.value.line == 6 and "is not a finite number" in str(info.value)

"""``imucal estimate`` end to end with the real filter on a short simulated pendulum."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from commands.main import cli
from imucal.io.states import read_states
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum, write_pendulum


def test_kf1_on_simulated_pendulum(cli_runner: Any, tmp_path: Path) -> None:
    sim = simulate_pendulum(PendulumConfig(duration_s=20.0, rest_s=3.0, seed=21))
    write_pendulum(sim, tmp_path / "sim")
    out = tmp_path / "out"
    res = cli_runner.invoke(
        cli,
        [
            "estimate",
            str(tmp_path / "sim" / "mechanism.yaml"),
            "-o",
            str(out),
            "--true-vectors",
            str(tmp_path / "sim" / "truth.yaml"),
        ],
    )
    assert res.exit_code == 0, res.stderr
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert summary["status"] == "complete" and summary["filter"] == "KF1"
    table = read_states(out / "states.csv")
    assert table.t_ns.size == sim.config.n_samples
    # KF1 learns the observable part of u
    errors = summary["joint_vector_errors"]
    assert errors["final_sum_observable_m"] < 0.5 * errors["initial_sum_observable_m"]
    for joint in ("base", "elbow"):
        assert summary["reference_errors"][joint]["angle_rms_deg"] < 1.0
    assert summary["unobservable"]  # the along-axis components are reported
    assert summary["nis"]["steps"] > 0
    assert "imu3: position error RMS" in res.stdout


def test_compare_on_simulated_pendulum(cli_runner: Any, tmp_path: Path) -> None:
    sim = simulate_pendulum(PendulumConfig(duration_s=20.0, rest_s=3.0, seed=22))
    write_pendulum(sim, tmp_path / "sim")
    out = tmp_path / "out"
    res = cli_runner.invoke(
        cli,
        [
            "estimate",
            str(tmp_path / "sim" / "mechanism.yaml"),
            "-o",
            str(out),
            "--compare",
            "--true-vectors",
            str(tmp_path / "sim" / "truth.yaml"),
        ],
    )
    assert res.exit_code == 0, res.stderr
    kf1 = yaml.safe_load((out / "kf1" / "summary.yaml").read_text())
    kf2 = yaml.safe_load((out / "kf2" / "summary.yaml").read_text())
    assert (kf1["filter"], kf2["filter"]) == ("KF1", "KF2")
    assert kf1["status"] == kf2["status"] == "complete"
    # KF2 holds u: its vector errors stay at their initial value; KF1 reduces them
    e1, e2 = kf1["joint_vector_errors"], kf2["joint_vector_errors"]
    assert e2["final_sum_m"] == e2["initial_sum_m"] == e1["initial_sum_m"]
    assert e1["final_sum_observable_m"] < e2["final_sum_observable_m"]
    table = yaml.safe_load((out / "comparison.yaml").read_text())["table"]
    assert set(table["imu3 position RMS across axis [m]"]) == {"KF1", "KF2"}
    assert "KF2" in res.stdout

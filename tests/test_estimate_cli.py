"""``imucal estimate`` plumbing: options, outputs, --compare, divergence, --force.

The filter itself is E2b's; here a stand-in filter returns the simulated truth (with
known errors), so every number the command writes can be checked against the truth.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from commands.main import cli
from imucal.errors import EstimationError
from imucal.estimation import run as run_module
from imucal.estimation.run import EstimateResult, FilterSettings
from imucal.io.states import read_states
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum, write_pendulum

SHIFT_M = np.array([0.002, 0.0, 0.0])  # the stand-in's constant position error of imu3


@lru_cache(maxsize=1)
def sim() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=12.0, rest_s=2.0, seed=11))


@pytest.fixture
def sim_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "sim"
    write_pendulum(sim(), folder)
    return folder


class StandIn:
    """A fake run_filter: the truth, u moving linearly from the mechanism's to the truth
    (KF1) or held (KF2)."""

    def __init__(self, fail_at: int | None = None, partial: bool = True) -> None:
        self.calls: list[FilterSettings] = []
        self.fail_at = fail_at
        self.partial = partial

    def __call__(
        self,
        mechanism: Any,
        inputs: Any,
        t_ns: Any,
        settings: FilterSettings,
        *,
        progress: Any = None,
    ) -> EstimateResult:
        self.calls.append(settings)
        truth = sim().truth
        k = t_ns.size
        assert set(inputs) == {"imu0", "imu1", "imu2", "imu3"}
        np.testing.assert_array_equal(t_ns, truth.t_ns)
        ramp = np.clip(np.arange(k) / 200.0, 0.0, 1.0)[:, None]
        vectors = {}
        for j, joint in mechanism.joints.items():
            vectors[j] = {}
            for u, v0 in joint.vectors_m.items():
                if settings.estimate_vectors:
                    vectors[j][u] = v0 + ramp * (truth.vectors_m[j][u] - v0)
                else:
                    vectors[j][u] = np.tile(v0, (k, 1))
        rng = np.random.default_rng(0)
        result = EstimateResult(
            t_ns=t_ns,
            positions_m={**truth.positions_m, "imu3": truth.positions_m["imu3"] + SHIFT_M},
            velocities_m_s=truth.velocities_m_s,
            orientations=truth.orientations,
            joint_angles_rad=truth.joint_angles_rad,
            vectors_m=vectors,
            vector_sigma_m={
                j: {u: np.full(3, 1e-3) for u in units} for j, units in vectors.items()
            },
            accel_bias_m_s2={u: np.zeros((k, 3)) for u in inputs},
            gyro_bias_rad_s={b: np.zeros((k, 3)) for b in mechanism.bodies},
            nis=rng.chisquare(12, size=k),
            nis_dof=np.full(k, 12, dtype=np.int64),
            unobservable=["base.imu0: component along the axis held"],
            runtime_s=0.25,
        )
        if progress is not None:
            for f in np.linspace(0, 1, 21):
                progress(float(f))
        if self.fail_at is not None:
            n = self.fail_at
            cut = EstimateResult(
                **{
                    **vars(result),
                    "t_ns": t_ns[:n],
                    "positions_m": {u: v[:n] for u, v in result.positions_m.items()},
                    "velocities_m_s": {u: v[:n] for u, v in result.velocities_m_s.items()},
                    "orientations": {b: v[:n] for b, v in result.orientations.items()},
                    "joint_angles_rad": {j: v[:n] for j, v in result.joint_angles_rad.items()},
                    "vectors_m": {
                        j: {u: v[:n] for u, v in us.items()} for j, us in vectors.items()
                    },
                    "accel_bias_m_s2": {u: v[:n] for u, v in result.accel_bias_m_s2.items()},
                    "gyro_bias_rad_s": {b: v[:n] for b, v in result.gyro_bias_rad_s.items()},
                    "nis": result.nis[:n],
                    "nis_dof": result.nis_dof[:n],
                }
            )
            error = EstimationError(
                f"diverged at t = {n * 0.01:.2f} s: joint position constraint of 'elbow'"
            )
            error.partial = cut if self.partial else None  # type: ignore[attr-defined]
            raise error
        return result


@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch) -> StandIn:
    fake = StandIn()
    monkeypatch.setattr(run_module, "run_filter", fake, raising=False)
    return fake


def test_estimate_writes_states_summary_and_plots(
    cli_runner: Any, sim_dir: Path, tmp_path: Path, stand_in: StandIn
) -> None:
    out = tmp_path / "out"
    args = ["estimate", str(sim_dir / "mechanism.yaml"), "-o", str(out), "--plot"]
    res = cli_runner.invoke(cli, [*args, "--true-vectors", str(sim_dir / "truth.yaml")])
    assert res.exit_code == 0, res.output + res.stderr
    assert "KF1: 50 %" in res.stderr and "KF1: 100 %" in res.stderr
    assert "u elbow.imu3 = [" in res.stdout
    table = read_states(out / "states.csv")
    assert table.t_ns.size == sim().truth.t_ns.size
    np.testing.assert_allclose(table.position("imu3"), sim().truth.positions_m["imu3"] + SHIFT_M)
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert summary["schema"] == "imucal.estimate/1"
    assert summary["filter"] == "KF1" and summary["status"] == "complete"
    # the stand-in returns the true angles: errors are the encoder quantisation only
    step_deg = math.degrees(2 * math.pi / 4096)
    for joint in ("base", "elbow"):
        assert summary["reference_errors"][joint]["angle_max_deg"] <= step_deg / 2 * 1.001
    # through the true vectors, imu3's error is the stand-in's 2 mm (+ quantisation)
    assert summary["reference_unit_errors"]["imu3"]["position_rms_m"] == pytest.approx(
        0.002, abs=7e-4
    )
    assert summary["reference_unit_errors"]["imu0"]["position_rms_m"] < 2e-4
    # KF1 stand-in converges to the true vectors
    vector_errors = summary["joint_vector_errors"]
    assert vector_errors["final_sum_m"] == pytest.approx(0.0, abs=1e-9)
    assert vector_errors["initial_sum_m"] == pytest.approx(
        sum(
            np.abs(np.array(v) - sim().truth.vectors_m[j][u]).sum()
            for j, us in sim().mechanism["joints"].items()
            for u, v in us["vectors"].items()
        ),
        rel=1e-9,
    )
    np.testing.assert_allclose(
        summary["joint_vectors"]["elbow"]["imu3"], sim().truth.vectors_m["elbow"]["imu3"]
    )
    assert summary["settings"]["adaptive"] is True
    assert summary["inputs"]["noise"].endswith("noise")
    assert summary["nis"]["steps"] == table.t_ns.size
    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == sorted(
        [
            "joint_angles.png",
            "position_errors.png",
            "velocity_errors.png",
            "angle_errors.png",
            "vector_errors.png",
            "nis.png",
            "vectors.png",
            "biases.png",
        ]
    )
    assert all((out / "plots" / p).read_bytes()[:4] == b"\x89PNG" for p in plots)
    # a second run does not overwrite without --force
    args = args[:-1]  # the re-runs without figures
    again = cli_runner.invoke(cli, args)
    assert again.exit_code == 1
    assert "exists already (use --force" in again.stderr
    assert len(stand_in.calls) == 1  # refused before running the filter
    forced = cli_runner.invoke(cli, [*args, "--force"])
    assert forced.exit_code == 0, forced.stderr


def test_options_override_the_filter_section(
    cli_runner: Any, sim_dir: Path, tmp_path: Path, stand_in: StandIn
) -> None:
    mech = sim_dir / "mechanism.yaml"
    data = yaml.safe_load(mech.read_text())
    data["filter"] = {"sigma_placement_m": 0.001, "sigma_orientation_deg": 0.5, "adaptive": True}
    mech.write_text(yaml.safe_dump(data, sort_keys=False))
    res = cli_runner.invoke(
        cli,
        [
            "estimate",
            str(mech),
            "-o",
            str(tmp_path / "o"),
            "--sigma-orientation",
            "0.2",
            "--no-adapt",
            "--fixed-vectors",
            "--sigma-joint-position",
            "2e-4",
        ],
    )
    assert res.exit_code == 0, res.stderr
    settings = stand_in.calls[0]
    assert settings.sigma_placement_m == 0.001  # from the file
    assert settings.sigma_orientation_rad == pytest.approx(math.radians(0.2))  # option wins
    assert settings.sigma_joint_position_m == 2e-4
    assert settings.adaptive is False and settings.estimate_vectors is False
    summary = yaml.safe_load((tmp_path / "o" / "summary.yaml").read_text())
    assert summary["filter"] == "KF2"
    # without --true-vectors, beside a simulation's truth.yaml and truth.csv: the errors
    # are measured against that truth (not the mechanism's perturbed vectors)
    assert "simulation's truth" in summary["errors_measured_against"]
    assert "joint_vector_errors" in summary
    data["filter"] = {"sigma_placment_m": 0.001}
    mech.write_text(yaml.safe_dump(data, sort_keys=False))
    bad = cli_runner.invoke(cli, ["estimate", str(mech), "-o", str(tmp_path / "p")])
    assert bad.exit_code == 1
    assert "filter.sigma_placment_m: unknown filter option" in bad.stderr
    assert not (tmp_path / "p").exists()


def test_compare_runs_both(
    cli_runner: Any, sim_dir: Path, tmp_path: Path, stand_in: StandIn
) -> None:
    out = tmp_path / "cmp"
    res = cli_runner.invoke(
        cli,
        [
            "estimate",
            str(sim_dir / "mechanism.yaml"),
            "-o",
            str(out),
            "--compare",
            "--plot",
            "--true-vectors",
            str(sim_dir / "mechanism.yaml"),
        ],
    )
    assert res.exit_code == 0, res.stderr
    assert [s.estimate_vectors for s in stand_in.calls] == [True, False]
    for sub, kind in (("kf1", "KF1"), ("kf2", "KF2")):
        summary = yaml.safe_load((out / sub / "summary.yaml").read_text())
        assert summary["filter"] == kind
        assert (out / sub / "states.csv").exists()
    comparison = yaml.safe_load((out / "comparison.yaml").read_text())
    assert comparison["schema"] == "imucal.estimate-comparison/1"
    assert set(comparison["table"]["base angle RMS [deg]"]) == {"KF1", "KF2"}
    assert "sum |u error| final [m]" in comparison["table"]
    assert "KF1" in res.stdout and "KF2" in res.stdout and "imu3 position RMS [m]" in res.stdout
    assert (out / "plots" / "position_errors.png").exists()
    usage = cli_runner.invoke(
        cli,
        [
            "estimate",
            str(sim_dir / "mechanism.yaml"),
            "-o",
            str(out),
            "--compare",
            "--fixed-vectors",
        ],
    )
    assert usage.exit_code == 2
    assert "drop --fixed-vectors" in usage.stderr


@pytest.mark.parametrize("partial", [True, False])
def test_divergence_writes_what_it_had_and_exits_1(
    cli_runner: Any, sim_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, partial: bool
) -> None:
    monkeypatch.setattr(
        run_module, "run_filter", StandIn(fail_at=300, partial=partial), raising=False
    )
    out = tmp_path / "div"
    res = cli_runner.invoke(cli, ["estimate", str(sim_dir / "mechanism.yaml"), "-o", str(out)])
    assert res.exit_code == 1
    assert "diverged at t = 3.00 s: joint position constraint of 'elbow'" in res.stderr
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert "diverged at t = 3.00 s" in summary["message"]
    if partial:
        assert summary["status"] == "diverged"
        assert read_states(out / "states.csv").t_ns.size == 300
        assert summary["run"]["steps"] == 300
        assert "reference_errors" in summary
    else:
        # nothing ran: refused, with the reason and the time, and no claimed result
        assert summary["status"] == "refused"
        assert "refused at t = 0.000 s" in res.stderr
        assert summary["steps_run"] == 0 and summary["time_s"] == 0.0
        for claim in ("joint_vectors", "nis", "reference_errors", "run"):
            assert claim not in summary
        assert not (out / "states.csv").exists()


def test_input_errors_exit_1(
    cli_runner: Any, sim_dir: Path, tmp_path: Path, stand_in: StandIn
) -> None:
    res = cli_runner.invoke(cli, ["estimate", str(tmp_path / "none.yaml"), "-o", str(tmp_path)])
    assert res.exit_code == 1 and "none.yaml: no such file" in res.stderr
    mech = sim_dir / "mechanism.yaml"
    data = yaml.safe_load(mech.read_text())
    data["logs"]["imu2"] = "run/missing.csv"
    mech.write_text(yaml.safe_dump(data, sort_keys=False))
    res = cli_runner.invoke(cli, ["estimate", str(mech), "-o", str(tmp_path / "x")])
    assert res.exit_code == 1 and "missing.csv" in res.stderr
    del data["joints"]["elbow"]["vectors"]["imu3"]
    mech.write_text(yaml.safe_dump(data, sort_keys=False))
    res = cli_runner.invoke(cli, ["estimate", str(mech), "-o", str(tmp_path / "x")])
    assert res.exit_code == 1 and "joints.elbow.vectors.imu3: missing" in res.stderr
    assert not stand_in.calls


def test_help_shows_units(cli_runner: Any) -> None:
    res = cli_runner.invoke(cli, ["estimate", "--help"])
    assert res.exit_code == 0
    for text in (
        "--sigma-orientation",
        "deg",
        "--sigma-joint-position",
        "--compare",
        "--true-vectors",
        "--time-tolerance",
    ):
        assert text in res.output

"""``imucal pipeline -o OUT`` end to end on the bundled ``sample_logs/`` (the README's main
job), checked against the simulation truths stored beside the logs.

One run through the command line (default DIR), about half a minute: the noise against
``static/*.truth.yaml``, the calibration and A_mn against ``multipos/*/truth.yaml``, the
estimate against the encoders and the true joint vectors, the report against the files,
and a second run that skips every step.
"""

from __future__ import annotations

import base64
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from commands.main import cli
from imucal.calibration.files import read_calibration
from imucal.io.yamlfile import read_yaml
from imucal.noise.files import read_noise
from imucal.pipeline import MANIFEST_NAME, default_sample_dir, run_pipeline

SAMPLES = default_sample_dir()
UNITS = ("imu0", "imu1", "imu2", "imu3")
BODIES = {"rod1": ("imu0", "imu1"), "rod2": ("imu2", "imu3")}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("pipeline") / "out"
    result = CliRunner().invoke(cli, ["pipeline", "-o", str(out)])
    assert result.exit_code == 0, result.stderr
    return {"out": out, "stdout": result.output, "stderr": result.stderr}


def test_every_step_ran_and_wrote_its_files(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    for step in (*(f"allan:{u}" for u in UNITS), "align", "estimate"):
        assert f"{step}: ran" in run["stdout"]
    assert "estimate: 50 %" in run["stderr"]  # progress on stderr
    expected = [
        *(f"noise/{u}.{ext}" for u in UNITS for ext in ("yaml", "png")),
        "calibration.yaml",
        *(
            f"calibration/{b}_{kind}.png"
            for b in BODIES
            for kind in ("static_intervals", "pose_residuals", "move_residuals")
        ),
        "estimate/states.csv",
        "estimate/summary.yaml",
        *(
            f"estimate/plots/{name}.png"
            for name in (
                "joint_angles",
                "angle_errors",
                "position_errors",
                "velocity_errors",
                "vector_errors",
                "vectors",
                "biases",
            )
        ),
        "report.html",
        "manifest.yaml",
    ]
    for rel in expected:
        assert (out / rel).is_file(), rel
    manifest = read_yaml(out / MANIFEST_NAME)
    assert manifest["status"] == "complete"
    assert Path(manifest["input_dir"]) == SAMPLES.resolve()
    inputs = manifest["steps"]["estimate"]["inputs"]
    assert "OUT/calibration.yaml" in inputs and "OUT/noise/imu3.yaml" in inputs
    assert "mechanism/calibration.truth.yaml" not in inputs


def test_noise_matches_the_static_truth(run: dict[str, Any]) -> None:
    for unit in UNITS:
        fitted = read_noise(run["out"] / "noise" / f"{unit}.yaml")
        truth = read_noise(SAMPLES / "static" / f"{unit}.truth.yaml")
        for sensor in ("gyroscope", "accelerometer"):
            for axis in "xyz":
                got = getattr(fitted, sensor)[axis].white_noise_density
                want = getattr(truth, sensor)[axis].white_noise_density
                assert got == pytest.approx(want, rel=0.03), (unit, sensor, axis)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def test_calibration_matches_the_multiposition_truth(run: dict[str, Any]) -> None:
    fitted = read_calibration(run["out"] / "calibration.yaml")
    for body in BODIES:
        truth = read_calibration(SAMPLES / "multipos" / body / "truth.yaml")
        for unit, want in truth.units.items():
            got = fitted.units[unit]
            assert got.accelerometer is not None and want.accelerometer is not None
            np.testing.assert_allclose(got.accelerometer.bias, want.accelerometer.bias, atol=2e-3)
            np.testing.assert_allclose(
                got.accelerometer.matrix, want.accelerometer.matrix, atol=5e-4
            )
            assert got.gyroscope is not None and want.gyroscope is not None
            np.testing.assert_allclose(got.gyroscope.bias, want.gyroscope.bias, atol=5e-4)
            np.testing.assert_allclose(got.gyroscope.matrix, want.gyroscope.matrix, atol=1.5e-3)
        (want_a,) = truth.alignments
        (got_a,) = [a for a in fitted.alignments if a.body == body]
        assert (got_a.reference, got_a.unit) == (want_a.reference, want_a.unit)
        assert _angle_deg(got_a.matrix, want_a.matrix) < 0.03


def test_estimate_used_the_pipeline_outputs_and_tracks_the_pendulum(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    summary = read_yaml(out / "estimate" / "summary.yaml")
    assert summary["status"] == "complete"
    assert summary["inputs"]["calibration"] == str(out / "calibration.yaml")
    for unit in UNITS:
        assert str(out / "noise" / f"{unit}.yaml") in str(summary["inputs"]["noise"])
    for joint in ("base", "elbow"):
        # against the 12-bit encoders; with the true calibration about 0.08 deg
        assert summary["reference_errors"][joint]["angle_rms_deg"] < 0.2
    errors = summary["joint_vector_errors"]
    assert errors["initial_sum_observable_m"] > 0.2
    assert errors["final_sum_observable_m"] < 0.003


def test_report_shows_the_results_and_embeds_every_figure(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    text = (out / "report.html").read_text(encoding="utf-8")
    assert "All steps succeeded" in text
    assert not re.search(r"(src|href)=\"(?!data:)", text)
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', text)
    assert sorted(base64.b64decode(i) for i in images) == sorted(
        p.read_bytes() for p in out.rglob("*.png")
    )
    summary = read_yaml(out / "estimate" / "summary.yaml")
    rms = summary["reference_errors"]["elbow"]["angle_rms_deg"]
    assert f"<td>{rms:.4g}</td>" in text
    calibration = read_yaml(out / "calibration.yaml")
    euler = calibration["alignments"][0]["euler_zyx_deg"]
    assert "[" + ", ".join(f"{v:.4g}" for v in euler) + "]" in text
    noise = read_yaml(out / "noise" / "imu2.yaml")
    assert f"{noise['accelerometer']['z']['white_noise_density']:.4g}" in text


def test_second_run_skips_every_step(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    before = read_yaml(out / MANIFEST_NAME)["steps"]
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.name != "report.html"}
    again = run_pipeline(None, out)
    assert {s.status for s in again.steps} == {"skipped"}
    after = read_yaml(out / MANIFEST_NAME)["steps"]
    assert {k: v for k, v in after.items() if k != "report"} == {
        k: v for k, v in before.items() if k != "report"
    }
    for path, stamp in stamps.items():
        if path.name != MANIFEST_NAME:
            assert path.stat().st_mtime_ns == stamp, path
    assert "0 ran, 6 skipped" in (out / "report.html").read_text(encoding="utf-8")

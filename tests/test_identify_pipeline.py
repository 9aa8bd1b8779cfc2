"""``imucal pipeline`` on a mechanism file without axes and vectors: identify, then
estimate, and the report shows the identified geometry with its σ."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from identify_sim import make_case, perpendicular

from imucal.kinematics.mechanism import load_mechanism
from imucal.pipeline import PipelineSettings, run_pipeline


def test_pipeline_identifies_a_sketch_then_estimates(tmp_path: Path) -> None:
    folder = tmp_path / "lab" / "mechanism"
    folder.mkdir(parents=True)
    case = make_case(
        folder, seed=6, duration_s=20.0, rate_hz=50.0, rest_s=3.0, drive_s=16.0, rotate=False
    )
    sketch = yaml.safe_load(case.sketch.read_text())
    for joint in sketch["joints"].values():
        joint.pop("axis")
        joint.pop("vectors")
    (folder / "mechanism.yaml").write_text(yaml.safe_dump(sketch, sort_keys=False))
    case.sketch.unlink()
    (folder / "truth.yaml").unlink()
    out = tmp_path / "out"
    run_pipeline(tmp_path / "lab", out, settings=PipelineSettings(figures=False))
    identified = out / "estimate" / "mechanism.identified.yaml"
    mechanism = load_mechanism(identified)
    for joint in mechanism.joints.values():
        assert joint.axis is not None
        assert abs(joint.axis @ np.array([0.0, 0.0, 1.0])) > np.cos(np.radians(0.5))
        for unit, u in joint.vectors_m.items():
            truth = perpendicular(case.vectors[joint.name][unit], case.axes[joint.name][unit])
            assert np.linalg.norm(perpendicular(u, joint.axis) - truth) < 0.005
    summary = yaml.safe_load((out / "estimate" / "summary.yaml").read_text())
    assert summary["status"] == "complete"
    # frames aligned at the start (as the sketch says): the reference angles compare
    for errors in summary["reference_errors"].values():
        assert errors["angle_rms_deg"] < 0.5
    report = (out / "report.html").read_text()
    assert "Geometry identified from the recording" in report
    assert (
        "mechanism.identified.yaml"
        in yaml.safe_load((out / "manifest.yaml").read_text())["steps"]["estimate"][
            "outputs"
        ].__str__()
    )

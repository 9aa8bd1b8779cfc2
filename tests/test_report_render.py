"""The report renders in headless Chromium (Debian's ``chromium``), figures included.

Runs ``scripts/render_report.sh`` (the documented way to check a report by hand) on a
report whose only figure is a pure red block, and checks the screenshot shows that red:
the embedded PNG was decoded and drawn, with no network (the script gives Chromium a
fresh profile and no background networking). Chromium is not a CI requirement: without
``/usr/bin/chromium`` (``apt-get install -y chromium``) this test is skipped.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from imucal.pipeline import StepOutcome
from imucal.report import write_report

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "render_report.sh"
CHROMIUM = Path("/usr/bin/chromium")


def _red_block(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(4, 3), facecolor=(1.0, 0.0, 0.0))
    fig.savefig(path, format="png", dpi=50, facecolor=(1.0, 0.0, 0.0))


def test_render_script_usage(tmp_path: Path) -> None:
    if shutil.which("bash") is None:
        pytest.skip("no bash")
    missing = subprocess.run(
        ["bash", str(SCRIPT), str(tmp_path / "none.html")], capture_output=True, text=True
    )
    assert missing.returncode == 1 and "no such file" in missing.stderr
    usage = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True)
    assert usage.returncode == 2 and "usage" in usage.stderr


@pytest.mark.skipif(
    not CHROMIUM.exists(), reason="Chromium not installed (apt-get install -y chromium)"
)
def test_report_renders_in_headless_chromium(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _red_block(out / "estimate" / "plots" / "joint_angles.png")
    (out / "estimate").mkdir(parents=True, exist_ok=True)
    (out / "estimate" / "summary.yaml").write_text(
        "schema: imucal.estimate/1\nfilter: KF1\nstatus: complete\n"
        "reference_errors:\n  base: {angle_rms_deg: 0.1, angle_max_deg: 0.2}\n"
    )
    report = out / "report.html"
    write_report(report, out, steps=[StepOutcome("estimate", "ran", [], 1.0)])
    shot = tmp_path / "shot.png"
    done = subprocess.run(
        ["bash", str(SCRIPT), str(report), str(shot), "1000x1400"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(shot)
    image = imread(shot)
    assert image.shape[:2] == (1400, 1000)
    rgb = image[..., :3]
    red = (rgb[..., 0] > 0.9) & (rgb[..., 1] < 0.1) & (rgb[..., 2] < 0.1)
    # the 200 x 150 px figure (device scale 1) is drawn: tens of thousands of red pixels
    assert red.sum() > 0.8 * 200 * 150
    assert np.mean(rgb < 0.5) > 0.001  # and dark text

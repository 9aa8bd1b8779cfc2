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


# ------------------------------------------------------------------------------ layout

#: Injected into a copy of the report: records horizontal overflow and broken images in
#: the DOM, which ``chromium --dump-dom`` prints (the report itself has no scripts).
_CHECK = """<script>
window.addEventListener('load', () => {
  const width = document.documentElement.clientWidth;
  const wide = [];
  for (const el of document.querySelectorAll('body *')) {
    const r = el.getBoundingClientRect();
    if (r.right > width + 1) wide.push(el.tagName + ':' + Math.round(r.right));
    if (el.scrollWidth > el.clientWidth + 1 && getComputedStyle(el).overflowX !== 'visible')
      wide.push('scroll ' + el.tagName + ':' + el.scrollWidth + '>' + el.clientWidth);
  }
  const broken = [...document.images].filter(i => !i.complete || i.naturalWidth === 0).length;
  const out = document.createElement('pre');
  out.id = 'layout-check';
  out.textContent = JSON.stringify({
    page: document.documentElement.scrollWidth, width: width, wide: wide,
    images: document.images.length, broken: broken});
  document.body.appendChild(out);
});
</script>"""


def _sample_folder(out: Path) -> None:
    """An output folder with the widest content the sample logs give: four units, long
    negative numbers, long notes and 1210-px-wide figures."""
    import yaml

    def png(path: Path, width_in: float) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig = Figure(figsize=(width_in, 3))
        fig.add_subplot().plot([0, 1], [0, 1])
        fig.savefig(path, format="png", dpi=110)

    def dump(path: Path, data: object) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")

    units = ["imu0", "imu1", "imu2", "imu3"]
    axis = {
        "white_noise_density": -0.0014709974999999999,
        "bias_instability": 1.234567e-05,
        "random_walk": 1.98765e-05,
        "gauss_markov": {"sigma": 0.0196133, "tau_c": 300.123},
        "uncertainty": {"white_noise_density": 1.3e-06},
        "absent": {"bias_instability": "not supported by the curve: " + "x" * 200},
    }
    for unit in units:
        dump(
            out / "noise" / f"{unit}.yaml",
            {
                "schema": "imucal.noise/1",
                "source": {"path": "/a/rather/long/path/to/the/static/log/" + unit + ".csv.gz"},
                "gyroscope": {a: axis for a in "xyz"},
                "accelerometer": {a: axis for a in "xyz"},
            },
        )
        png(out / "noise" / f"{unit}.png", 15.0)
    sensor = {
        "bias": [-0.7921441692368809, -0.8026586317763708, -0.04314317657108019],
        "matrix": [[-1.0073594, 0, 0], [0, -0.96619787, 0], [0, 0, -0.99786113]],
        "residual_rms": 0.000412345,
        "raw_unit": "m/s^2",
        "poses": 24,
        "moves": 23,
        "mode": "moves",
        "non_orthogonality_deg": [-0.123456, -0.654321, -0.111111],
    }
    dump(
        out / "calibration.yaml",
        {
            "schema": "imucal.calibration/1",
            "units": {u: {"accelerometer": sensor, "gyroscope": sensor} for u in units},
            "alignments": [
                {
                    "body": "rod1",
                    "reference": "imu0",
                    "unit": "imu1",
                    "euler_zyx_deg": [-161.3, -35.12, -112.0],
                    "sigma_deg": [0.0031, 0.0031, 0.003],
                    "residual_deg": 0.01055,
                    "poses": 24,
                }
            ],
            "static_poses": {"rod1": {"count": 24, "threshold_k": 10}},
            "warnings": ["w" * 300],
        },
    )
    for suffix in ("static_intervals", "pose_residuals", "move_residuals"):
        png(out / "calibration" / f"rod1_{suffix}.png", 11.0)
    errors = {"position_rms_m": 0.0102, "velocity_rms_m_s": 0.00024}
    dump(
        out / "estimate" / "summary.yaml",
        {
            "schema": "imucal.estimate/1",
            "filter": "KF1",
            "status": "complete",
            "reference_errors": {"base": {"angle_rms_deg": 0.091, "angle_max_deg": 0.156}},
            "reference_unit_errors": {u: errors for u in units},
            "joint_vectors": {"elbow": {u: [-0.0100308, -0.6533144, -0.0233835] for u in units}},
            "joint_vector_sigma_m": {"elbow": {u: [3.2e-05, 3.7e-05, 0.025] for u in units}},
            "joint_vectors_initial": {
                "elbow": {u: [-0.010308, -0.653314, -0.023383] for u in units}
            },
            "joint_vector_errors": {
                "initial_sum_m": 0.35,
                "final_sum_m": 0.075,
                "final_sum_observable_m": 0.0008,
                "final_errors": {"elbow": {u: [-8.6e-07, 8.3e-05, -0.023] for u in units}},
            },
            "nis": {"steps": 36000, "mean_per_dof": 0.231, "fraction_in_95": 0.005},
            "inputs": {
                "notes": ["noise: bias terms taken as zero: " + "; ".join(["imu0 a.b.x"] * 40)]
            },
        },
    )
    for name in ("joint_angles", "position_errors", "velocity_errors", "angle_errors", "biases"):
        png(out / "estimate" / "plots" / f"{name}.png", 11.0)


@pytest.mark.skipif(
    not CHROMIUM.exists(), reason="Chromium not installed (apt-get install -y chromium)"
)
@pytest.mark.parametrize("width", [1024, 1920])
def test_report_fits_the_window_and_every_image_loads(tmp_path: Path, width: int) -> None:
    import json
    import re

    out = tmp_path / "out"
    _sample_folder(out)
    steps = [
        StepOutcome(f"allan:imu{i}", "ran", [f"noise/imu{i}.yaml", f"noise/imu{i}.png"], 1.0)
        for i in range(4)
    ] + [StepOutcome("estimate", "ran", ["estimate/states.csv"] * 5, 6.9, notes=["n" * 500])]
    report = out / "report.html"
    write_report(report, out, steps=steps)
    checked = tmp_path / "checked.html"
    checked.write_text(report.read_text(encoding="utf-8").replace("</body>", _CHECK + "</body>"))
    profile = tmp_path / "profile"
    done = subprocess.run(
        [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
            f"--user-data-dir={profile}",
            f"--window-size={width},1200",
            "--dump-dom",
            f"file://{checked}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    found = re.search(r'<pre id="layout-check">(.*?)</pre>', done.stdout, re.S)
    assert found, done.stderr[-2000:]
    result = json.loads(found.group(1).replace("&quot;", '"').replace("&gt;", ">"))
    assert result["images"] == 4 + 3 + 5
    assert result["broken"] == 0
    assert result["page"] <= result["width"], result
    assert result["wide"] == [], result["wide"][:10]

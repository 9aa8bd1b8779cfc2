"""docs/pipeline.md: its shell lines and Python lines run, and give what ``imucal
pipeline`` gives (the same noise, calibration and states), on a small simulated folder
laid out and named like ``sample_logs/``.

The lines run as written except that the figures are left out (``--plot`` options
dropped, ``figures=False`` for ``run_pipeline``): drawing them costs most of the time,
and the figures are checked by ``tests/test_pipeline_sample_logs.py``.
"""

from __future__ import annotations

import gzip
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from imucal.calibration.files import read_calibration
from imucal.io.yamlfile import read_yaml
from imucal.noise.files import read_noise
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos
from imucal.simulate.pendulum import (
    DriveProfile,
    PendulumConfig,
    config_with_sensors_from,
    simulate_pendulum,
    write_pendulum,
)
from imucal.simulate.static import preset_unit, write_static

DOC = Path(__file__).resolve().parent.parent / "docs" / "pipeline.md"

#: (text in the doc, text run instead): the figures left out
WITHOUT_FIGURES = [
    (" --plot out-sh/noise", ""),
    (" --plot out-sh/calibration", ""),
    (" -o out-sh/estimate --plot", " -o out-sh/estimate"),
    (
        "progress=print)",
        "progress=print, settings=__import__('imucal.pipeline').pipeline.PipelineSettings("
        "figures=False))",
    ),
]


def _without_figures(text: str) -> str:
    for old, new in WITHOUT_FIGURES:
        text = text.replace(old, new)
    return text


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def _gzip(path: Path) -> None:
    with path.open("rb") as src, gzip.open(path.with_suffix(".csv.gz"), "wb") as dst:
        shutil.copyfileobj(src, dst)
    path.unlink()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``cwd/sample_logs`` in the documented layout: 2 static units, 2 bodies, a 10 s run."""
    cwd = tmp_path_factory.mktemp("docs")
    root = cwd / "sample_logs"
    write_static(
        [preset_unit(u) for u in ("imu0", "imu2")],
        root / "static",
        duration_s=1200.0,
        rate_hz=4.0,
        seed=41,
        log_format="csv.gz",
    )
    truths = []
    for body, units, seed in (("rod1", ("imu0", "imu1"), 42), ("rod2", ("imu2", "imu3"), 43)):
        run = simulate_multipos(MultiposConfig(units=units, body=body, poses=14, seed=seed))
        write_multipos(run, root / "multipos" / body)
        for unit in units:
            _gzip(root / "multipos" / body / f"{unit}.csv")
        truths.append(root / "multipos" / body / "truth.yaml")
    config = PendulumConfig(duration_s=10.0, rest_s=3.0, drive=DriveProfile().stretched(6.0))
    run = simulate_pendulum(config_with_sensors_from(config, truths))
    write_pendulum(run, root / "mechanism", compress=True)
    return cwd


@pytest.fixture(scope="module")
def outputs(lab: Path) -> dict[str, Path]:
    """Run the doc's pipeline lines, shell lines and step-by-step Python lines in ``lab``."""
    python_blocks = [_without_figures(b) for b in _blocks("python")]
    assert len(python_blocks) == 2
    (shell,) = [b for b in _blocks("sh") if "imucal allan" in b]
    text = shell + "".join(_blocks("python"))
    assert all(old in text for old, _ in WITHOUT_FIGURES)
    shell = _without_figures(shell)
    assert "--plot" not in shell and "figures=False" in python_blocks[0]
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    done = subprocess.run(
        ["bash", "-e", "-c", shell], cwd=lab, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    here = Path.cwd()
    os.chdir(lab)
    try:
        for block in python_blocks:
            exec(compile(block, str(DOC), "exec"), {"print": lambda *a, **k: None})
    finally:
        os.chdir(here)
    return {name: lab / name for name in ("out-py", "out-sh", "out-api")}


def test_the_shell_and_python_lines_give_the_pipeline_results(outputs: dict[str, Path]) -> None:
    pipeline = outputs["out-py"]
    assert read_yaml(pipeline / "manifest.yaml")["status"] == "complete"
    assert (pipeline / "report.html").is_file()
    assert not list(pipeline.rglob("*.png"))
    for other in (outputs["out-sh"], outputs["out-api"]):
        for unit in ("imu0", "imu2"):
            assert read_noise(other / "noise" / f"{unit}.yaml").accelerometer == (
                read_noise(pipeline / "noise" / f"{unit}.yaml").accelerometer
            )
            assert read_noise(other / "noise" / f"{unit}.yaml").gyroscope == (
                read_noise(pipeline / "noise" / f"{unit}.yaml").gyroscope
            )
        got, want = (read_calibration(p / "calibration.yaml") for p in (other, pipeline))
        assert list(got.units) == list(want.units) == ["imu0", "imu1", "imu2", "imu3"]
        for unit, cal in want.units.items():
            for sensor in ("accelerometer", "gyroscope"):
                a, b = getattr(got.units[unit], sensor), getattr(cal, sensor)
                assert (a.bias == b.bias).all() and (a.matrix == b.matrix).all()
        assert [a.matrix.tolist() for a in got.alignments] == [
            a.matrix.tolist() for a in want.alignments
        ]
        states = (other / "estimate" / "states.csv").read_bytes()
        assert states == (pipeline / "estimate" / "states.csv").read_bytes()
    summary = read_yaml(outputs["out-sh"] / "estimate" / "summary.yaml")
    assert (
        summary["reference_errors"]
        == read_yaml(pipeline / "estimate" / "summary.yaml")["reference_errors"]
    )

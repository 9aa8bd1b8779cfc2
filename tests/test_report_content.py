"""The HTML report: self-contained, and its tables show the numbers of the step files
(in the units their headers name), for an output folder built by hand with known values."""

from __future__ import annotations

import base64
import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    write_calibration,
)
from imucal.io.states import write_summary
from imucal.noise.files import AxisNoise, GaussMarkov, UnitNoise, write_noise
from imucal.pipeline import PipelineLayout, StepOutcome
from imucal.report import build_report, write_report
from imucal.report.html import number


class _Page(HTMLParser):
    """Collects tags, attributes, table cells and the text of the page."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.attrs: list[tuple[str, str, str]] = []
        self.cells: list[str] = []
        self.text: list[str] = []
        self._cell: list[str] | None = None
        self.open: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        if tag not in ("meta", "img", "br"):
            self.open.append(tag)
        for name, value in attrs:
            self.attrs.append((tag, name, value or ""))
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        assert self.open and self.open[-1] == tag, f"</{tag}> closes <{self.open[-1:]}>"
        self.open.pop()
        if tag in ("td", "th") and self._cell is not None:
            self.cells.append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


def _parse(text: str) -> _Page:
    page = _Page()
    page.feed(text)
    page.close()
    assert page.open == [], f"unclosed tags {page.open}"
    return page


def _png(path: Path, label: str) -> bytes:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(2, 1))
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1])
    ax.set_title(label)
    fig.savefig(path, format="png", dpi=40)
    return path.read_bytes()


def _rot(axis: int, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = [k for k in range(3) if k != axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    if axis == 1:  # Ry has the sine signs the other way round
        m[i, j], m[j, i] = s, -s
    return m


GYRO_N = 1.5e-4  # rad/s/√Hz
ACCEL_N = 1.5e-3  # m/s²/√Hz
ACCEL_B = 2.0e-4  # m/s²


@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    gm = GaussMarkov.from_tau(4.5e-5, 310.0)
    gyro = {
        a: AxisNoise(GYRO_N, None, 2.0e-6, gm, absent={"bias_instability": "hump too small"})
        for a in "xyz"
    }
    accel = {a: AxisNoise(ACCEL_N, ACCEL_B, 3.0e-5, None) for a in "xyz"}
    write_noise(
        out / "noise" / "imu0.yaml",
        UnitNoise("imu0", gyro, accel, source={"path": "static/imu0.csv", "samples": 43200}),
    )
    _png(out / "noise" / "imu0.png", "allan")
    matrix = _rot(2, 10.0) @ _rot(1, -5.0) @ _rot(0, 2.0)
    calibration = CalibrationFile(
        units={
            "imu0": UnitCalibration(
                SensorCorrection(np.array([0.1, -0.2, 0.3]), np.diag([1.01, 0.99, 1.02]), 0.002),
                SensorCorrection(np.zeros(3), np.eye(3), math.radians(0.05), raw_unit="rad/s"),
            ),
            "imu1": UnitCalibration(
                SensorCorrection(np.zeros(3), np.eye(3), 0.001, raw_unit="m/s^2"), None
            ),
        },
        alignments=[
            Alignment("rod1", "imu0", "imu1", matrix, 0.0321, np.array([0.004, 0.005, 0.006]))
        ],
    )
    write_calibration(out / "calibration.yaml", calibration)
    _png(out / "calibration" / "rod1_static_intervals.png", "intervals")
    write_summary(
        out / "estimate" / "summary.yaml",
        {
            "filter": "KF1",
            "status": "complete",
            "joint_vectors": {"base": {"imu0": [0.001, 0.1498, 0.02]}},
            "joint_vector_sigma_m": {"base": {"imu0": [4e-5, 5e-5, 0.025]}},
            "joint_vectors_initial": {"base": {"imu0": [0.03, 0.12, 0.02]}},
            "nis": {
                "steps": 100,
                "mean_per_dof": 0.9,
                "median_per_dof": 0.8,
                "fraction_in_95": 0.95,
            },
            "run": {"steps": 100, "duration_s": 1.0, "runtime_s": 0.5, "realtime_factor": 2.0},
            "unobservable": ["joint base: along-axis component held"],
            "reference_errors": {"base": {"angle_rms_deg": 0.1234, "angle_max_deg": 0.5}},
            "reference_unit_errors": {
                "imu0": {
                    "position_rms_m": 0.0123,
                    "position_max_m": 0.02,
                    "position_rms_across_axis_m": 0.004,
                    "velocity_rms_m_s": 0.031,
                    "velocity_max_m_s": 0.09,
                }
            },
            "joint_vector_errors": {
                "initial_sum_m": 0.2,
                "final_sum_m": 0.05,
                "final_sum_observable_m": 0.001,
                "final_errors": {"base": {"imu0": [0.001, -0.0002, 0.02]}},
            },
        },
    )
    _png(out / "estimate" / "plots" / "joint_angles.png", "angles")
    return out


def _row(cells: list[str], first: str, second: str | None = None) -> list[str]:
    for i, cell in enumerate(cells):
        if cell == first and (second is None or cells[i + 1] == second):
            return cells[i:]
    raise AssertionError(f"no row {first} {second}")


def test_report_is_self_contained_and_embeds_every_figure(out_dir: Path) -> None:
    text = build_report(out_dir)
    page = _parse(text)
    assert "script" not in page.tags and "link" not in page.tags and "iframe" not in page.tags
    urls = [v for _, name, v in page.attrs if name in ("src", "href", "srcset", "data")]
    assert urls and all(u.startswith("data:image/png;base64,") for u in urls)
    assert "http://" not in text and "https://" not in text and "url(" not in text
    embedded = sorted(base64.b64decode(u.split(",", 1)[1]) for u in urls)
    files = sorted(p.read_bytes() for p in out_dir.rglob("*.png"))
    assert embedded == files


def test_report_tables_show_the_files_numbers(out_dir: Path) -> None:
    cells = _parse(build_report(out_dir)).cells
    gyro = _row(cells, "gyroscope")  # the gyroscope table: header, then x, y, z
    assert gyro[1:4] == ["N [rad/s/√Hz]", "N 1σ [rad/s/√Hz]", "N [°/√h]"]
    gyro_x = gyro[9:18]
    assert gyro_x[0] == "x"
    assert gyro_x[1] == "1.500e-04"  # N, rad/s/√Hz
    assert gyro_x[3] == f"{GYRO_N * 180 / math.pi * 60:.4g}" == "0.5157"  # °/√h
    assert gyro_x[4] == "—"  # B absent
    assert gyro_x[7:9] == ["4.500e-05", "310"]  # GM σ, τc
    accel_table = _row(cells, "accelerometer", "N [m/s²/√Hz]")
    assert accel_table[3] == "N [µg/√Hz]" and accel_table[5] == "B [µg]"
    accel_z = accel_table[27:36]
    assert accel_z[0] == "z"
    assert accel_z[3] == "153"  # 1.5e-3 m/s²/√Hz = 153 µg/√Hz
    assert accel_z[5] == "20.39"  # 2e-4 m/s² = 20.39 µg
    accel = _row(cells, "imu0", "accel")
    assert accel[3] == "[1.01, 0.99, 1.02]"
    assert "0.2039 mg" in accel[5]
    gyro = _row(cells, "imu0", "gyro")
    assert gyro[5] == "0.05°"
    alignment = _row(cells, "rod1", "imu0")
    assert alignment[3] == "[10, -5, 2]"  # A = Rz(10°) Ry(-5°) Rx(2°)
    assert alignment[4:6] == ["[0.004, 0.005, 0.006]", "0.0321"]
    assert _row(cells, "base")[1:3] == ["0.1234", "0.5"]
    unit = _row(cells, "imu0", "12.3")
    assert unit[1:6] == ["12.3", "20", "4", "31", "90"]  # mm and mm/s
    vectors = _row(cells, "base", "imu0")
    assert vectors[2:6] == [
        "[0.03, 0.12, 0.02]",
        "[0.001, 0.1498, 0.02]",
        "[4.0e-05, 5.0e-05, 0.025]",
        "[0.001, -2.0e-04, 0.02]",
    ]


def test_steps_and_failure_are_stated(out_dir: Path, tmp_path: Path) -> None:
    layout = PipelineLayout(tmp_path, {"imu0": tmp_path / "static" / "imu0.csv"}, {}, None, None)
    steps = [
        StepOutcome("allan:imu0", "skipped", ["noise/imu0.yaml"], 0.0),
        StepOutcome("align", "failed", [], 1.5, message="rod1: only 7 static poses"),
        StepOutcome("estimate", "not run", [], 0.0),
    ]
    path = out_dir / "report.html"
    write_report(path, out_dir, layout=layout, steps=steps)
    page = _parse(path.read_text(encoding="utf-8"))
    text = "".join(page.text)
    assert "The pipeline failed at step align." in text
    assert "rod1: only 7 static poses" in text
    assert _row(page.cells, "align")[2] == "failed"
    assert _row(page.cells, "estimate")[2] == "not run"
    assert "static/imu0.csv → allan, unit imu0" in text
    with pytest.raises(Exception, match="exists"):
        write_report(path, out_dir, layout=layout, steps=steps)


def test_empty_output_folder_gives_a_page(tmp_path: Path) -> None:
    page = _parse(build_report(tmp_path))
    assert "1. The run" in "".join(page.text)
    assert "img" not in page.tags


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (None, "—"),
        (float("nan"), "—"),
        (0.0, "0"),
        (0.12345, "0.1235"),
        (1.5e-7, "1.500e-07"),
        (123456.0, "1.235e+05"),
        (42, "42"),
    ],
)
def test_number_format(value: object, text: str) -> None:
    assert number(value) == text


def test_reasons_once_for_all_units_with_axes_merged(out_dir: Path) -> None:
    text = "".join(_parse(build_report(out_dir)).text)
    assert text.count("hump too small") == 1
    assert "imu0 gyroscope bias_instability (x, y, z): hump too small" in text


def test_opening_answers_against_their_thresholds(out_dir: Path) -> None:
    cells = _parse(build_report(out_dir)).cells
    # N = 1.5e-4 rad/s/√Hz is 0.506× the LY510 datasheet (0.017 °/s/√Hz = 2.97e-4);
    # 1.5e-3 m/s²/√Hz is 1.02× the ADXL335's 150 µg/√Hz on x, y but 0.51× on z
    sensor = _row(cells, "Is my sensor as good as its datasheet?")
    assert sensor[1] == "pass"
    assert "gyroscope 0.51–0.51×" in sensor[2]
    assert "accelerometer 0.51–1×" in sensor[2]
    calibration = _row(cells, "Is the calibration good?")
    assert calibration[1] == "pass" and "imu0 0.204 mg" in calibration[2]
    converged = _row(cells, "Did the filter converge?")
    assert converged[1] == "pass" and "mean 0.9" in converged[2]  # NIS 0.9 per dof
    angles = _row(cells, "How far can I trust the joint angles?")
    assert angles[1] == "pass" and "base ±0.123° RMS" in angles[2]
    assert "the joint-angle reference through the mechanism's nominal geometry" in angles[2]


@pytest.mark.parametrize(
    ("summary", "mark"),
    [
        ({"status": "complete", "nis": {"mean_per_dof": 0.231}}, "doubt"),
        ({"status": "complete", "nis": {"mean_per_dof": 1.3}}, "pass"),
        ({"status": "complete", "nis": {"mean_per_dof": 12.0}}, "fail"),
        ({"status": "diverged", "nis": {"mean_per_dof": 1.0}}, "fail"),
    ],
)
def test_convergence_marks(summary: dict[str, object], mark: str) -> None:
    from imucal.report.verdicts import convergence_answer

    assert convergence_answer(summary).mark == mark


@pytest.mark.parametrize(("rms", "mark"), [(0.4, "pass"), (1.9, "doubt"), (2.5, "fail")])
def test_angle_marks(rms: float, mark: str) -> None:
    from imucal.report.verdicts import angle_answer

    answer = angle_answer({"reference_errors": {"base": {"angle_rms_deg": rms}}})
    assert answer is not None and answer.mark == mark


def test_no_negative_zero() -> None:
    assert number(-0.00001, 1) == "-1e-05"
    assert number(-0.04, 1) == "-0.04"
    assert number(-1e-20) == "-1.000e-20"
    assert number(-0.0) == "0"

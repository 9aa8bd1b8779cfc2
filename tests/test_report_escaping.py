"""The report escapes everything it did not generate, and embeds nothing from outside
its output folder (issue 11, item 2).

Foreign files in the output folder (a calibration.yaml, a noise file, a summary mailed
around) carry ``<script>`` and ``<img onerror>`` strings in every name and note they
can hold; the page must show them as text (the parser sees no such element and no
event attribute), and a body name ``../../outside/secret`` must not make the report read
``outside/secret_static_intervals.png``.
"""

from __future__ import annotations

import base64
from html.parser import HTMLParser
from pathlib import Path

import pytest
import yaml
from matplotlib.figure import Figure

from imucal.report import build_report
from imucal.report.html import embed_figure, inside

SCRIPT = "<script>alert('x')</script>"
IMG = '<img src=x onerror="alert(1)">'
HOSTILE = f"{SCRIPT}{IMG}&amp;\"'"


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.attrs: list[tuple[str, str]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        self.attrs += [(name, value or "") for name, value in attrs]

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(text: str) -> _Tags:
    page = _Tags()
    page.feed(text)
    page.close()
    return page


def _png(path: Path, colour: str = "red") -> bytes:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(1, 1), facecolor=colour)
    fig.savefig(path, format="png", dpi=20, facecolor=colour)
    return path.read_bytes()


def _write(path: Path, data: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")


@pytest.fixture
def hostile(tmp_path: Path) -> Path:
    out = tmp_path / "lab" / "out"
    secret = _png(tmp_path / "outside" / "secret_static_intervals.png", "blue")
    assert secret
    sensor = {
        "bias": [HOSTILE, 0.0, 0.0],
        "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "residual_rms": HOSTILE,
        "raw_unit": HOSTILE,
        "poses": HOSTILE,
        "moves": HOSTILE,
        "mode": HOSTILE,
        "non_orthogonality_deg": HOSTILE,
    }
    _write(
        out / "calibration.yaml",
        {
            "schema": "imucal.calibration/1",
            "units": {HOSTILE: {"accelerometer": sensor, "gyroscope": sensor}},
            "alignments": [
                {
                    "body": HOSTILE,
                    "reference": HOSTILE,
                    "unit": HOSTILE,
                    "euler_zyx_deg": [HOSTILE],
                    "sigma_deg": HOSTILE,
                    "residual_deg": HOSTILE,
                    "poses": HOSTILE,
                }
            ],
            "static_poses": {
                "../../outside/secret": {"count": HOSTILE, "threshold_k": HOSTILE},
                HOSTILE: {"count": 3},
            },
            "warnings": [HOSTILE],
        },
    )
    axis = {
        "white_noise_density": HOSTILE,
        "bias_instability": None,
        "absent": {HOSTILE: HOSTILE},
        "gauss_markov": {"sigma": HOSTILE, "tau_c": HOSTILE},
    }
    _write(
        out / "noise" / "imu0.yaml",
        {
            "schema": "imucal.noise/1",
            "unit": HOSTILE,
            "source": {"path": HOSTILE, "samples": HOSTILE},
            "gyroscope": {a: axis for a in "xyz"},
            "accelerometer": {a: axis for a in "xyz"},
        },
    )
    _write(
        out / "estimate" / "summary.yaml",
        {
            "schema": "imucal.estimate/1",
            "filter": HOSTILE,
            "status": HOSTILE,
            "message": HOSTILE,
            "errors_measured_against": HOSTILE,
            "reference_errors": {HOSTILE: {"angle_rms_deg": HOSTILE, "angle_max_deg": 1}},
            "reference_unit_errors": {HOSTILE: {"position_rms_m": HOSTILE}},
            "reference_body_errors": {HOSTILE: {"orientation_rms_deg": HOSTILE}},
            "reference_notes": [HOSTILE],
            "joint_vectors": {HOSTILE: {HOSTILE: [HOSTILE, 1, 2]}},
            "joint_vector_errors": {"initial_sum_m": HOSTILE, "final_errors": HOSTILE},
            "nis": {"steps": 3, "mean_per_dof": HOSTILE, "fraction_in_95": HOSTILE},
            "unobservable": [HOSTILE],
            "inputs": {"notes": [HOSTILE], "defaulted": {HOSTILE: [HOSTILE]}, "noise": HOSTILE},
        },
    )
    return out


def test_hostile_strings_are_text_not_markup(hostile: Path) -> None:
    text = build_report(hostile)
    page = _parse(text)
    assert "script" not in page.tags
    assert page.tags.count("img") == 0  # no figure exists: every <img> would be injected
    assert not [name for name, _ in page.attrs if name.startswith("on")]
    assert SCRIPT not in text and "<img src=x" not in text
    shown = "".join(page.text)
    assert shown.count(SCRIPT) >= 10  # shown as text, decoded by the parser
    assert IMG in shown


def test_no_file_outside_the_output_folder_is_embedded(hostile: Path) -> None:
    inner = _png(hostile / "calibration" / "rod1_static_intervals.png")
    text = build_report(hostile)
    page = _parse(text)
    embedded = [
        base64.b64decode(v.split(",", 1)[1]) for n, v in page.attrs if v.startswith("data:")
    ]
    secret = (hostile.parent.parent / "outside" / "secret_static_intervals.png").read_bytes()
    assert secret not in embedded
    assert inner not in embedded  # rod1 is not a body of this calibration file
    assert "not a plain name; its figures are not embedded" in "".join(page.text)


def test_embed_figure_refuses_paths_and_links_outside(tmp_path: Path) -> None:
    out = tmp_path / "out"
    outside = tmp_path / "outside.png"
    _png(outside)
    _png(out / "ok.png")
    assert inside(out / "ok.png", out)
    assert not inside(out / ".." / "outside.png", out)
    refused = embed_figure(out / ".." / "outside.png", "x", root=out)
    assert [b.kind for b in refused] == ["paragraph"]
    assert [b.kind for b in embed_figure(out / "ok.png", "x", root=out)] == ["figure"]
    link = out / "link.png"
    try:
        link.symlink_to(outside)
    except OSError:
        pytest.skip("no symbolic links here")
    assert not inside(link, out)
    assert [b.kind for b in embed_figure(link, "x", root=out)] == ["paragraph"]

"""The report's opening answers: a pass / doubt / fail mark per question, against thresholds.

A user of the report asks a few questions before any detail; each answer here is one
line, computed from the step files, with its threshold stated next to it:

- *Is my sensor as good as its datasheet?* The measured white noise density N of each
  sensor axis (``noise/<unit>.yaml``) against the datasheet value that the filter
  assumes by default (:data:`imucal.estimation.inputs.DEFAULT_ACCEL_NOISE`,
  ``DEFAULT_GYRO_NOISE``: the paper's ADXL335 and LY510ALH): pass when the worst axis is
  at most :data:`NOISE_PASS` times the datasheet, doubt up to :data:`NOISE_DOUBT` times.
- *Is the calibration good?* The accelerometer residual RMS | |a| − g | over the static
  poses: pass up to :data:`CAL_PASS_MG`, doubt up to :data:`CAL_DOUBT_MG` (mg).
- *Did the filter converge?* The run completed, and the normalised innovation squared
  per degree of freedom (mean) lies in :data:`NIS_PASS` (doubt inside
  :data:`NIS_DOUBT`): a consistent filter gives 1.
- *How far can I trust the joint angles?* The angle error RMS of each joint against the
  reference the summary names (the simulation's truth, or the encoders): pass up to
  :data:`ANGLE_PASS_DEG`, doubt up to :data:`ANGLE_DOUBT_DEG`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from imucal.report.html import Cell, Section, finite, note, number, table

Mark = Literal["pass", "doubt", "fail", "—"]

NOISE_PASS = 1.25
NOISE_DOUBT = 2.0
CAL_PASS_MG = 5.0
CAL_DOUBT_MG = 20.0
NIS_PASS = (0.5, 2.0)
NIS_DOUBT = (0.2, 5.0)
ANGLE_PASS_DEG = 0.5
ANGLE_DOUBT_DEG = 2.0
G = 9.80665
ENCODERS = "the joint-angle reference through the mechanism's nominal geometry"


@dataclass(frozen=True)
class Answer:
    """One question's answer: its mark, one line of text and the threshold applied."""

    question: str
    mark: Mark
    answer: str
    threshold: str


def _worst(marks: list[Mark]) -> Mark:
    for mark in ("fail", "doubt", "pass"):
        if mark in marks:
            return mark
    return "—"


def _grade(value: float, pass_max: float, doubt_max: float) -> Mark:
    return "pass" if value <= pass_max else "doubt" if value <= doubt_max else "fail"


def reference_label(summary: Mapping[str, Any]) -> str:
    """What a summary's errors are measured against (its ``errors_measured_against``)."""
    value = summary.get("errors_measured_against")
    return str(value) if isinstance(value, str) and value else ENCODERS


def sensor_answer(noise: Mapping[str, Mapping[str, Any]]) -> Answer | None:
    """Measured white noise density per unit against the default datasheet values."""
    from imucal.estimation.inputs import DEFAULT_ACCEL_NOISE, DEFAULT_GYRO_NOISE

    datasheet = {
        "gyroscope": DEFAULT_GYRO_NOISE.white_noise_density,
        "accelerometer": DEFAULT_ACCEL_NOISE.white_noise_density,
    }
    marks: list[Mark] = []
    words: list[str] = []
    for unit, data in noise.items():
        parts = []
        for sensor, values in datasheet.items():
            axes = data.get(sensor)
            if not isinstance(axes, Mapping):
                continue
            ratios = []
            for axis, reference in zip("xyz", values, strict=True):
                entry = axes.get(axis)
                n = finite(entry.get("white_noise_density")) if isinstance(entry, Mapping) else None
                if n is not None and reference > 0:
                    ratios.append(n / reference)
            if ratios:
                worst = max(ratios)
                marks.append(_grade(worst, NOISE_PASS, NOISE_DOUBT))
                parts.append(f"{sensor} {number(min(ratios), 2)}–{number(worst, 2)}×")
        if parts:
            words.append(f"{unit}: " + ", ".join(parts))
    if not marks:
        return None
    return Answer(
        "Is my sensor as good as its datasheet?",
        _worst(marks),
        "White noise density N measured / datasheet, per unit and sensor (range over the "
        "axes): " + "; ".join(words) + ".",
        f"pass ≤ {NOISE_PASS:g}× the datasheet on every axis, doubt ≤ {NOISE_DOUBT:g}×, "
        "else fail. Datasheet: the paper's sensors, "
        f"{DEFAULT_GYRO_NOISE.description}; {DEFAULT_ACCEL_NOISE.description}.",
    )


def calibration_answer(calibration: Mapping[str, Any]) -> Answer | None:
    """Accelerometer residual per unit against the thresholds."""
    units = calibration.get("units")
    if not isinstance(units, Mapping):
        return None
    marks: list[Mark] = []
    words = []
    for unit, sensors in units.items():
        accel = sensors.get("accelerometer") if isinstance(sensors, Mapping) else None
        rms = finite(accel.get("residual_rms")) if isinstance(accel, Mapping) else None
        if rms is None:
            continue
        mg = rms / G * 1e3
        marks.append(_grade(mg, CAL_PASS_MG, CAL_DOUBT_MG))
        words.append(f"{unit} {number(mg, 3)} mg")
    if not marks:
        return None
    return Answer(
        "Is the calibration good?",
        _worst(marks),
        "Accelerometer residual RMS | |a| − g | over the static poses: " + ", ".join(words) + ".",
        f"pass ≤ {CAL_PASS_MG:g} mg per unit, doubt ≤ {CAL_DOUBT_MG:g} mg, else fail.",
    )


def convergence_answer(summary: Mapping[str, Any]) -> Answer:
    """Status and NIS of the estimate against the thresholds."""
    status = str(summary.get("status", ""))
    nis = summary.get("nis") if isinstance(summary.get("nis"), Mapping) else {}
    assert isinstance(nis, Mapping)
    mean = finite(nis.get("mean_per_dof"))
    fraction = finite(nis.get("fraction_in_95"))
    if status != "complete":
        mark: Mark = "fail"
        text = f"No: the filter stopped ({status or 'no status'})."
    elif mean is None:
        mark, text = "—", "The run completed; no NIS statistics to judge its consistency."
    else:
        mark = (
            "pass"
            if NIS_PASS[0] <= mean <= NIS_PASS[1]
            else "doubt"
            if NIS_DOUBT[0] <= mean <= NIS_DOUBT[1]
            else "fail"
        )
        shown = "—" if fraction is None else number(100 * fraction, 3)
        verdict = {
            "pass": "its innovations match its own uncertainty",
            "doubt": "it completed, but its stated uncertainty does not match its innovations"
            + (" (too pessimistic: noise settings larger than needed)" if mean < 1 else "")
            + (" (too optimistic: its 1σ are too small)" if mean > 1 else ""),
            "fail": "its innovations are far from its own uncertainty: treat its 1σ as meaningless",
        }[mark]
        text = (
            f"The run completed; NIS per degree of freedom mean {number(mean, 3)} "
            f"({shown} % of the steps inside the 95 % interval): {verdict}."
        )
    return Answer(
        "Did the filter converge?",
        mark,
        text,
        f"pass: complete and NIS mean per dof in [{NIS_PASS[0]:g}, {NIS_PASS[1]:g}] (1 is "
        f"ideal); doubt in [{NIS_DOUBT[0]:g}, {NIS_DOUBT[1]:g}]; fail otherwise or when the "
        "filter diverged.",
    )


def angle_answer(summary: Mapping[str, Any]) -> Answer | None:
    """Joint angle errors against the summary's reference."""
    joints = summary.get("reference_errors")
    if not isinstance(joints, Mapping) or not joints:
        return None
    marks: list[Mark] = []
    words = []
    for joint, errors in joints.items():
        rms = finite(errors.get("angle_rms_deg")) if isinstance(errors, Mapping) else None
        peak = finite(errors.get("angle_max_deg")) if isinstance(errors, Mapping) else None
        if rms is None:
            continue
        marks.append(_grade(rms, ANGLE_PASS_DEG, ANGLE_DOUBT_DEG))
        words.append(f"{joint} ±{number(rms, 3)}° RMS (largest {number(peak, 3)}°)")
    if not marks:
        return None
    return Answer(
        "How far can I trust the joint angles?",
        _worst(marks),
        ", ".join(words) + f", measured against {reference_label(summary)}.",
        f"pass: RMS ≤ {ANGLE_PASS_DEG:g}° for every joint, doubt ≤ {ANGLE_DOUBT_DEG:g}°, "
        "else fail.",
    )


def answers(
    noise: Mapping[str, Mapping[str, Any]],
    calibration: Mapping[str, Any] | None,
    summary: Mapping[str, Any] | None,
) -> list[Answer]:
    """Every question that the files can answer, in the report's order."""
    out = [sensor_answer(noise)]
    if calibration is not None:
        out.append(calibration_answer(calibration))
    if summary is not None:
        out += [convergence_answer(summary), angle_answer(summary)]
    return [a for a in out if a is not None]


def answers_section(
    noise: Mapping[str, Mapping[str, Any]],
    calibration: Mapping[str, Any] | None,
    summary: Mapping[str, Any] | None,
) -> Section | None:
    """The opening section: one row per question (mark, answer, threshold)."""
    found = answers(noise, calibration, summary)
    if not found:
        return None
    rows: list[list[str | Cell]] = [
        [
            a.question,
            Cell(a.mark, f"mark mark-{a.mark if a.mark != '—' else 'none'}"),
            a.answer,
            a.threshold,
        ]
        for a in found
    ]
    return Section(
        "In short",
        (
            table(
                ["question", "mark", "answer", "threshold"],
                rows,
                text_columns=4,
                wrap_columns=(0, 2, 3),
                css="answers",
            ),
            note("The sections below give the numbers and figures behind each answer."),
        ),
    )

"""The pipeline report: one self-contained HTML page built from the files of an output folder.

The page is made only from what the steps wrote (``noise/*.yaml``, ``calibration.yaml``,
``estimate/summary.yaml`` and the PNG figures beside them), so it describes skipped
steps as faithfully as the ones that just ran. Every string taken from those files is
plain text for the template (:mod:`imucal.report.html`), which escapes it; figures are
embedded only from inside the output folder. Sections:

0. the answers: three questions a user asks (is the sensor as good as its datasheet?
   did the filter converge? how far can I trust the joint angles?), each with a
   pass / doubt / fail mark against a stated threshold (:mod:`imucal.report.verdicts`);
1. the run: status (with the failing step and why), the step table, the input layout;
2. noise per unit and axis (the ``imucal.noise/1`` terms of ``docs/formats.md`` with
   1σ, and in datasheet units), Allan figures;
3. calibration per unit (bias, scale, non-orthogonality, residuals) and the alignments
   A_mn (Euler angles, 1σ, residual), figures;
4. the estimate: errors against what the summary says they are measured against (the
   simulation's truth, or the joint-angle reference through the nominal geometry), the joint
   vectors u (initial, final, 1σ, errors against known vectors), the filter's
   consistency (NIS), notes, figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from imucal.errors import ImucalError
from imucal.io.atomic import atomic_open
from imucal.io.yamlfile import read_yaml
from imucal.report.html import (
    Banner,
    Block,
    Cell,
    Details,
    Heading,
    Section,
    Text,
    bullets,
    embed_figure,
    finite,
    note,
    number,
    page,
    paragraph,
    table,
    vector,
)
from imucal.report.verdicts import answers_section, reference_label

if TYPE_CHECKING:
    from imucal.pipeline import PipelineLayout, StepOutcome

G = 9.80665  # m/s² per g, for the datasheet columns
RAD_TO_DEG = 180.0 / math.pi
AXES = ("x", "y", "z")
#: Longest note shown in the step table; the full text is in the step's own section.
STEP_NOTE_CHARS = 160
#: Notes longer than this are folded (``<details>``) under their first words.
LONG_NOTE_CHARS = 300

STEP_PURPOSE = {
    "allan": "Allan deviation and noise terms of a unit at rest (imucal allan)",
    "align": "accelerometer/gyroscope calibration and unit alignments A_mn (imucal align)",
    "estimate": "joint-constrained EKF on the mechanism run (imucal estimate)",
}

CALIBRATION_FIGURES = (
    (
        "static_intervals",
        "Where the detector found the unit at rest: raw accelerometer per axis (m/s², "
        "as logged) over time, the static poses shaded green. Each pose is one "
        "equation of the calibration; poses should cover many orientations.",
    ),
    (
        "pose_residuals",
        "Is the accelerometer calibrated? Per static pose, | |a| − g | in mg before "
        "(raw) and after calibration; after should be near the sensor's noise.",
    ),
    (
        "move_residuals",
        "Is the gyroscope calibrated? Per move between poses, the angle between the "
        "gravity direction predicted by integrating the rate and the one measured "
        "at the next pose, degrees, before and after calibration.",
    ),
)


def _read(path: Path) -> dict[str, Any] | None:
    """A YAML file's mapping, or None when it is missing or unreadable."""
    if not path.is_file():
        return None
    try:
        data = read_yaml(path)
    except ImucalError:
        return None
    return data if isinstance(data, dict) else None


def _mapping(value: Any) -> Mapping[str, Any]:
    """``value`` when it is a mapping, else an empty one (foreign files may hold anything)."""
    return value if isinstance(value, Mapping) else {}


def _items(value: Any) -> list[Any]:
    return list(value) if isinstance(value, list | tuple) else []


def _plain_name(name: Any) -> str | None:
    """``name`` when it can be part of a file name (no folders, no leading dot), else None."""
    text = str(name)
    if not text or text.startswith(".") or Path(text).name != text or "\\" in text:
        return None
    return text


def _short(text: str, limit: int = STEP_NOTE_CHARS) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


# ------------------------------------------------------------------------------ run


def _step_note(step: StepOutcome) -> str:
    if step.message:
        return _short(step.message, 2 * STEP_NOTE_CHARS)
    if not step.notes:
        return ""
    first = _short(step.notes[0])
    more = len(step.notes) - 1
    return first + (f" (+{more} more note{'s' if more > 1 else ''} below)" if more else "")


def _run_section(
    out_dir: Path, layout: PipelineLayout | None, steps: Sequence[StepOutcome] | None
) -> Section:
    blocks: list[Block] = []
    if steps is not None:
        failed = [s for s in steps if s.status == "failed"]
        if failed:
            blocks.append(
                Banner(
                    "failed",
                    f"The pipeline failed at step {failed[0].name}.",
                    failed[0].message or "",
                    (
                        "The outputs of the steps before it are intact; the later steps did "
                        "not run, and any of their results shown below are from an earlier "
                        "run.",
                    ),
                )
            )
        else:
            blocks.append(
                Banner(
                    "complete",
                    "All steps succeeded",
                    f"({sum(s.status == 'ran' for s in steps)} ran, "
                    f"{sum(s.status == 'skipped' for s in steps)} skipped because their "
                    "inputs had not changed).",
                )
            )
    where: list[str | Text] = []
    if layout is not None:
        where += ["Input folder: ", Text(str(layout.root.resolve()), code=True), ". "]
    where += ["Output folder: ", Text(str(out_dir.resolve()), code=True), "."]
    blocks.append(paragraph(*where))
    if steps is not None:
        rows: list[list[str | Cell]] = []
        for step in steps:
            kind = step.name.split(":")[0]
            outputs = ", ".join(step.outputs[:3]) + (" …" if len(step.outputs) > 3 else "")
            rows.append(
                [
                    step.name,
                    STEP_PURPOSE.get(kind, ""),
                    Cell(step.status, f"status-{step.status.replace(' ', '-')}"),
                    number(step.seconds, 3) if step.status == "ran" else "—",
                    outputs,
                    _step_note(step),
                ]
            )
        blocks.append(Heading("Steps"))
        blocks.append(
            table(
                ["step", "what", "status", "time [s]", "outputs", "notes / message"],
                rows,
                text_columns=2,
                wrap_columns=(4, 5),
            )
        )
    if layout is not None:
        items = [f"static/{p.name} → allan, unit {u}" for u, p in layout.static_logs.items()]
        for body, logs in layout.multipos.items():
            items.append(
                f"multipos/{body}/ → align, body {body} = {', '.join(logs)} "
                f"(reference unit {next(iter(logs))})"
            )
        if layout.mechanism is not None:
            items.append("mechanism/mechanism.yaml → estimate")
        if layout.true_vectors is not None:
            items.append("mechanism/truth.yaml → known joint vectors for the u errors")
        blocks.append(Heading("Input layout"))
        blocks += bullets(items)
    return Section("1. The run", tuple(blocks))


# ------------------------------------------------------------------------------ noise

#: sensor -> (factor to the datasheet unit of N, of B)
_DATASHEET = {
    "gyroscope": (RAD_TO_DEG * 60.0, RAD_TO_DEG * 3600.0),  # rad/s/√Hz -> °/√h, rad/s -> °/h
    "accelerometer": (1e6 / G, 1e6 / G),  # m/s²/√Hz -> µg/√Hz, m/s² -> µg
}
#: sensor -> the SI units of N, B and GM σ, K
_SI_UNITS = {
    "gyroscope": ("rad/s/√Hz", "rad/s", "rad/s²/√Hz"),
    "accelerometer": ("m/s²/√Hz", "m/s²", "m/s³/√Hz"),
}
_DATASHEET_UNITS = {"gyroscope": ("°/√h", "°/h"), "accelerometer": ("µg/√Hz", "µg")}


#: (sensor, term, reason) -> the axes a reason applies to.
Reasons = dict[tuple[str, str, str], list[str]]


def _noise_tables(data: Mapping[str, Any]) -> tuple[list[Block], Reasons]:
    """One table per sensor (units in the column headers), and the absent terms' reasons:
    (sensor, term, reason) -> the axes it applies to."""
    blocks: list[Block] = []
    absent: Reasons = {}
    for sensor in ("gyroscope", "accelerometer"):
        axes = data.get(sensor)
        if not isinstance(axes, Mapping):
            continue
        n_factor, b_factor = _DATASHEET[sensor]
        n_unit, b_unit, k_unit = _SI_UNITS[sensor]
        ds_n, ds_b = _DATASHEET_UNITS[sensor]
        rows: list[list[str]] = []
        for axis in AXES:
            entry = _mapping(axes.get(axis))
            gm = _mapping(entry.get("gauss_markov"))
            n = finite(entry.get("white_noise_density"))
            b = finite(entry.get("bias_instability"))
            rows.append(
                [
                    axis,
                    number(n),
                    number(_mapping(entry.get("uncertainty")).get("white_noise_density"), 2),
                    number(None if n is None else n * n_factor),
                    number(b),
                    number(None if b is None else b * b_factor),
                    number(entry.get("random_walk")),
                    number(gm.get("sigma")),
                    number(gm.get("tau_c")),
                ]
            )
            for term, why in _mapping(entry.get("absent")).items():
                absent.setdefault((sensor, str(term), str(why)), []).append(axis)
        blocks.append(
            table(
                [
                    sensor,
                    f"N [{n_unit}]",
                    f"N 1σ [{n_unit}]",
                    f"N [{ds_n}]",
                    f"B [{b_unit}]",
                    f"B [{ds_b}]",
                    f"K [{k_unit}]",
                    f"GM σ [{b_unit}]",
                    "GM τc [s]",
                ],
                rows,
            )
        )
    return blocks, absent


def _with_unit(text: str, unit: str) -> str:
    return text if text == "—" else f"{text} {unit}"


def _noise_section(out_dir: Path, units: Sequence[str]) -> Section | None:
    if not units:
        return None
    blocks: list[Block] = [
        paragraph(
            "Is each sensor as good as its datasheet? Continuous-time noise terms (the "
            "imucal.noise/1 file of ",
            Text("docs/formats.md", code=True),
            ") fitted to the overlapping Allan deviation: N white noise density (angle / "
            "velocity random walk), B bias instability (IEEE-952 coefficient: Allan "
            "deviation floor = 0.664 B), K random walk, and a first-order Gauss-Markov "
            "bias (σ stationary, τc correlation time). Each column names its unit; N and B are "
            "given twice, in SI units and in the units datasheets use. — : the term is "
            "absent from the fitted model: ruled out by the data (with an upper bound) when "
            "the model describes the curve, not identified when it does not (the reasons "
            "are folded under each table).",
        )
    ]
    reasons: list[str] = []
    for unit in units:
        data = _read(out_dir / "noise" / f"{unit}.yaml")
        blocks.append(Heading(unit))
        if data is None:
            blocks.append(note("No noise file."))
            continue
        source = _mapping(data.get("source"))
        tables, absent = _noise_tables(data)
        for (sensor, term, why), axes in absent.items():
            reasons.append(f"{unit} {sensor} {term} ({', '.join(axes)}): {why}")
        blocks.append(
            note(
                f"{source.get('path', '')}: {number(source.get('samples'), 9)} samples, "
                f"{number(source.get('duration_s'))} s at {number(source.get('rate_hz'))} Hz."
            )
        )
        blocks += tables
        name = _plain_name(unit)
        if name is not None:
            blocks += embed_figure(
                out_dir / "noise" / f"{name}.png",
                f"{unit}: overlapping Allan deviation per axis (points, with the shaded "
                "confidence band), the fitted model (solid) and each fitted term (thin "
                "lines, labelled Q, N, B, K, R, GM); open markers show where N, B, K and the "
                "Gauss-Markov peak are read. A sensor as good as its datasheet has its N "
                "point at or below the datasheet's noise density.",
                root=out_dir,
            )
    if reasons:  # once for every unit, identical reasons of the three axes merged
        blocks.append(Details("Terms absent from the model, and why (every unit)", tuple(reasons)))
    return Section("2. Noise (allan)", tuple(blocks))


# ------------------------------------------------------------------------------ calibration


def _diag(matrix: Any) -> list[float] | None:
    try:
        return [float(matrix[i][i]) for i in range(3)]
    except (TypeError, IndexError, ValueError, KeyError):
        return None


def _calibration_rows(data: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for unit, sensors in _mapping(data.get("units")).items():
        for sensor in ("accelerometer", "gyroscope"):
            entry = _mapping(_mapping(sensors).get(sensor))
            if not entry:
                continue
            residual = finite(entry.get("residual_rms"))
            if sensor == "accelerometer":
                resid = "—" if residual is None else f"{number(residual / G * 1e3)} mg"
                count = f"{number(entry.get('poses'))} poses"
                non_orth = vector(entry.get("non_orthogonality_deg"))
            else:
                resid = "—" if residual is None else f"{number(residual * RAD_TO_DEG)}°"
                mode = str(entry.get("mode", "moves"))
                count = f"{number(entry.get('moves'))} moves" + (
                    "" if mode == "moves" else f" ({mode})"
                )
                non_orth = "—"
            scale = entry.get("scale") or _diag(entry.get("matrix"))
            raw_unit = str(entry.get("raw_unit", "")).replace("^2", "²")
            rows.append(
                [
                    str(unit),
                    "accel" if sensor == "accelerometer" else "gyro",
                    f"{vector(entry.get('bias'))} {raw_unit}",
                    vector(scale, 5),
                    non_orth,
                    resid,
                    count,
                ]
            )
    return rows


def _calibration_section(out_dir: Path) -> Section | None:
    data = _read(out_dir / "calibration.yaml")
    if data is None:
        return None
    blocks: list[Block] = [
        paragraph(
            "Per unit and sensor: calibrated = M @ (raw − bias). Accelerometer residual: "
            "RMS of |calibrated| − g over the static poses; gyroscope residual: RMS angle "
            "between the gravity direction predicted by integrating the calibrated rate over "
            "each move and the one measured at the next pose."
        ),
        Heading("Sensor calibration"),
        table(
            [
                "unit",
                "sensor",
                "bias",
                "scale (diagonal of M)",
                "non-orthogonality [°]",
                "residual RMS",
                "from",
            ],
            _calibration_rows(data),
            text_columns=2,
            wrap_columns=(2, 3, 4, 6),
        ),
    ]
    alignments = [a for a in _items(data.get("alignments")) if isinstance(a, Mapping)]
    if alignments:
        rows = [
            [
                str(a.get("body", "")),
                str(a.get("reference", "")),
                str(a.get("unit", "")),
                vector(a.get("euler_zyx_deg")),
                vector(a.get("sigma_deg"), 2),
                number(a.get("residual_deg")),
                number(a.get("poses"), 6),
            ]
            for a in alignments
        ]
        blocks.append(Heading("Alignment of the units on each body (A_mn)"))
        blocks.append(
            note(
                "A_mn maps a vector in unit n's calibrated frame to reference unit m's; Euler "
                "angles [z, y, x] with A_mn = Rz(z) Ry(y) Rx(x) (degrees); 1σ about the "
                "reference unit's x, y, z axes."
            )
        )
        blocks.append(
            table(
                [
                    "body",
                    "reference m",
                    "unit n",
                    "Euler z, y, x [°]",
                    "1σ x, y, z [°]",
                    "residual [°]",
                    "poses",
                ],
                rows,
                text_columns=3,
            )
        )
    poses = _mapping(data.get("static_poses"))
    blocks += bullets(
        f"body {body}: {number(_mapping(info).get('count'))} static poses found (threshold "
        f"k = {number(_mapping(info).get('threshold_k'))} × the initial-rest variance)"
        for body, info in poses.items()
    )
    warnings = [str(w) for w in _items(data.get("warnings"))]
    if warnings:
        blocks.append(Heading("Warnings"))
        blocks += bullets(warnings)
    folder = out_dir / "calibration"
    names = list(poses) or sorted({p.stem.split("_")[0] for p in folder.glob("*.png")})
    for body in names:
        plain = _plain_name(body)
        if plain is None:
            blocks.append(note(f"body {body!r}: not a plain name; its figures are not embedded."))
            continue
        for suffix, caption in CALIBRATION_FIGURES:
            blocks += embed_figure(
                folder / f"{plain}_{suffix}.png", f"body {body}: {caption}", root=out_dir
            )
    return Section("3. Calibration (align)", tuple(blocks))


# ------------------------------------------------------------------------------ estimate


def estimate_figures(measured_against: str) -> tuple[tuple[str, str], ...]:
    """(file name, caption) of the estimate's figures, captions naming the reference."""
    return (
        (
            "joint_angles.png",
            "How far can I trust the joint angles? Top of each joint: the angle error "
            f"θ_est − θ_ref in degrees against {measured_against} over the whole run; below: "
            "the estimated and the reference angle over the first and the last seconds, "
            "where a drift or a start-up transient would show (Fig. 7 of the paper).",
        ),
        (
            "position_errors.png",
            f"Unit position error |r_est − r_ref| in mm against {measured_against} "
            "(Fig. 8); dashed: without the component along the joint axis, which the joint "
            "constraints cannot observe.",
        ),
        (
            "velocity_errors.png",
            f"Unit velocity error |v_est − v_ref| in mm/s against {measured_against} (Fig. 9)."
            + (
                " The reference velocities are differentiated angles: their own noise (the "
                "angle resolution through the derivative) is part of this error."
                if "derivative" in measured_against
                else ""
            ),
        ),
        (
            "angle_errors.png",
            "Orientation error of each body, degrees (Fig. 10): the component of the error "
            "rotation R_est R_refᵀ about the body's joint axis (revolute joints; otherwise "
            f"the error rotation's angle), against {measured_against}.",
        ),
        (
            "nis.png",
            "Did the filter converge? Its normalised innovation squared per degree of freedom "
            "over time (each step, and its median over 5-s blocks): a consistent filter stays "
            "near 1, with 95 % of the steps inside the green band; far below, its noise "
            "settings are pessimistic; far above, its stated 1σ are too small. A median that "
            "settles after the start shows the filter converging.",
        ),
        (
            "vectors.png",
            "Did the joint vectors settle? Each u estimate's components (m, unit frame) over "
            "time, with the final ±1σ as error bars at the end.",
        ),
        (
            "vector_errors.png",
            "Sum of the absolute errors of the u components against the known (simulated) "
            "vectors, m, log scale (Fig. 11): all components, without the along-axis ones "
            "(observable), and the along-axis ones alone; the markers at t = 0 are the "
            "mechanism's initial vectors.",
        ),
        (
            "biases.png",
            "Estimated accelerometer (m/s², per unit) and gyroscope (deg/s, per body) biases "
            "over time (Fig. 12). The filter models them as Gauss-Markov processes, so they "
            "wander slowly; a jump, or a bias running off beyond a few times its prior σ, "
            "points at a sensor or calibration problem.",
        ),
    )


def _milli(value: Any) -> float | None:
    x = finite(value)
    return None if x is None else 1e3 * x


def _reference_tables(data: Mapping[str, Any], against: str) -> list[Block]:
    joints = _mapping(data.get("reference_errors"))
    if not joints:
        return []
    blocks: list[Block] = [
        Heading(f"Errors against {against}"),
        table(
            ["joint", "angle error RMS [°]", "max [°]"],
            [
                [
                    str(j),
                    number(_mapping(e).get("angle_rms_deg")),
                    number(_mapping(e).get("angle_max_deg")),
                ]
                for j, e in joints.items()
            ],
        ),
    ]
    units = _mapping(data.get("reference_unit_errors"))
    if units:
        blocks.append(
            table(
                [
                    "unit",
                    "position RMS [mm]",
                    "max [mm]",
                    "across the joint axis RMS [mm]",
                    "velocity RMS [mm/s]",
                    "max [mm/s]",
                ],
                [
                    [
                        str(u),
                        number(_milli(_mapping(e).get("position_rms_m"))),
                        number(_milli(_mapping(e).get("position_max_m"))),
                        number(_milli(_mapping(e).get("position_rms_across_axis_m"))),
                        number(_milli(_mapping(e).get("velocity_rms_m_s"))),
                        number(_milli(_mapping(e).get("velocity_max_m_s"))),
                    ]
                    for u, e in units.items()
                ],
            )
        )
    bodies = _mapping(data.get("reference_body_errors"))
    if bodies:
        blocks.append(
            table(
                ["body", "orientation error RMS [°]", "max [°]"],
                [
                    [
                        str(b),
                        number(_mapping(e).get("orientation_rms_deg")),
                        number(_mapping(e).get("orientation_max_deg")),
                    ]
                    for b, e in bodies.items()
                ],
            )
        )
    blocks += bullets(str(n) for n in _items(data.get("reference_notes")))
    return blocks


def _vector_blocks(data: Mapping[str, Any]) -> list[Block]:
    vectors = _mapping(data.get("joint_vectors"))
    if not vectors:
        return []
    initial = _mapping(data.get("joint_vectors_initial"))
    sigma = _mapping(data.get("joint_vector_sigma_m"))
    summary = _mapping(data.get("joint_vector_errors"))
    errors = _mapping(summary.get("final_errors"))
    rows = []
    for joint, per_unit in vectors.items():
        for unit, value in _mapping(per_unit).items():
            rows.append(
                [
                    str(joint),
                    str(unit),
                    vector(_mapping(initial.get(joint)).get(unit)),
                    vector(value),
                    vector(_mapping(sigma.get(joint)).get(unit), 2),
                    vector(_mapping(errors.get(joint)).get(unit), 2),
                ]
            )
    truth = "the known (simulated) vectors" if summary else "known vectors (none given)"
    blocks: list[Block] = [
        Heading("Joint vectors u (from each unit to the joint, unit frame, m)"),
        table(
            [
                "joint",
                "unit",
                "initial (mechanism)",
                "final estimate",
                "final 1σ",
                f"error against {truth}",
            ],
            rows,
            text_columns=2,
        ),
    ]
    if summary:
        blocks.append(
            note(
                "Sum of the absolute error components over all vectors, against the known "
                f"vectors: {number(summary.get('initial_sum_m'))} m initially → "
                f"{number(summary.get('final_sum_m'))} m at the end "
                f"({number(summary.get('final_sum_observable_m'))} m without the components "
                "along the joint axes, which the joint constraints cannot observe)."
            )
        )
    return blocks


def _nis_block(data: Mapping[str, Any]) -> list[Block]:
    nis = _mapping(data.get("nis"))
    if not nis.get("steps"):
        return []
    fraction = finite(nis.get("fraction_in_95"))
    return [
        note(
            "Consistency of the filter (did its own uncertainty match its errors?): the "
            "normalised innovation squared per degree of freedom has mean "
            f"{number(nis.get('mean_per_dof'), 3)} and median "
            f"{number(nis.get('median_per_dof'), 3)}; "
            f"{number(None if fraction is None else 100 * fraction, 3)} % of the steps lie "
            "inside the two-sided 95 % interval. A consistent filter gives a mean near 1 "
            "and about 95 % inside; much below 1 means the filter's noise settings are "
            "pessimistic (it trusts the constraints less than it could), much above 1 "
            "optimistic (its stated 1σ are too small)."
        )
    ]


def _estimate_notes(data: Mapping[str, Any]) -> list[Block]:
    inputs = _mapping(data.get("inputs"))
    notes = [str(n) for n in [*_items(data.get("unobservable")), *_items(inputs.get("notes"))]]
    defaulted = _mapping(inputs.get("defaulted"))
    notes += [
        f"{u}: default noise for {', '.join(map(str, _items(t)))}"
        for u, t in defaulted.items()
        if t
    ]
    if inputs:
        notes.insert(
            0,
            f"inputs: calibration {inputs.get('calibration')}, noise {inputs.get('noise')}, "
            f"reference {inputs.get('reference')}",
        )
    if not notes:
        return []
    unique = list(dict.fromkeys(notes))
    short = [n for n in unique if len(n) <= LONG_NOTE_CHARS]
    blocks: list[Block] = [Heading("Notes"), *bullets(short)]
    for text in unique:
        if len(text) > LONG_NOTE_CHARS:  # long lists (e.g. every bias term taken as zero)
            head, _, rest = text.rpartition(": ")
            if not head:
                head, rest = text, ""
            blocks.append(
                Details(
                    _short(head, STEP_NOTE_CHARS) + " (unfold for the list)",
                    tuple(p.strip() for p in rest.split(";")) if rest else (text,),
                )
            )
    return blocks


def _identified_geometry(folder: Path) -> list[Block]:
    """The geometry ``imucal identify`` gave the estimate (the mechanism was a sketch)."""
    data = _read(folder / "mechanism.identified.yaml")
    if data is None:
        return []
    info = _mapping(_mapping(data.get("identify")).get("joints"))
    rows = []
    for name, joint in _mapping(data.get("joints")).items():
        entry = _mapping(info.get(name))
        for unit, value in _mapping(_mapping(joint).get("vectors")).items():
            rows.append(
                [
                    str(name),
                    str(unit),
                    vector(_mapping(joint).get("axis")),
                    number(entry.get("axis_sigma_deg"), 3),
                    vector(value),
                    vector(_mapping(entry.get("vector_sigmas_m")).get(unit), 2),
                ]
            )
    warnings = [str(w) for e in info.values() for w in _items(_mapping(e).get("warnings"))]
    return [
        Heading("Geometry identified from the recording (imucal identify)"),
        table(
            ["joint", "unit", "axis (n, initial pose)", "axis 1σ [°]", "u [m]", "u 1σ [m]"],
            rows,
            text_columns=2,
        ),
        note(
            "The mechanism file had no axes or vectors; these are the identified ones "
            "(estimate/mechanism.identified.yaml). The component of u along a revolute "
            "axis is not observable (1σ left out)."
        ),
        *bullets(warnings),
    ]


def _estimate_section(out_dir: Path) -> Section | None:
    folder = out_dir / "estimate"
    data = _read(folder / "summary.yaml")
    if data is None:
        return None
    run = _mapping(data.get("run"))
    against = reference_label(data)
    blocks: list[Block] = [
        paragraph(
            f"Filter {data.get('filter', '')}: ",
            Text(str(data.get("status", "")), bold=True),
            f", {number(run.get('steps'), 9)} steps over {number(run.get('duration_s'))} s, "
            f"run time {number(run.get('runtime_s'), 3)} s "
            f"({number(run.get('realtime_factor'), 3)} × real time).",
        )
    ]
    if data.get("message"):
        blocks.append(note(str(data["message"])))
    blocks += _identified_geometry(folder)
    blocks += _reference_tables(data, against)
    blocks += _vector_blocks(data)
    blocks += _nis_block(data)
    blocks += _estimate_notes(data)
    for name, caption in estimate_figures(against):
        blocks += embed_figure(folder / "plots" / name, caption, root=out_dir)
    return Section("4. Estimate", tuple(blocks))


# ------------------------------------------------------------------------------ page


def build_report(
    out_dir: Path,
    *,
    layout: PipelineLayout | None = None,
    steps: Sequence[StepOutcome] | None = None,
    title: str = "imucal pipeline report",
) -> str:
    """The report of an output folder as one HTML document (figures embedded).

    Parameters
    ----------
    out_dir
        The pipeline's output folder.
    layout
        The input folder's layout (for the input list and the unit order), if known;
        otherwise the units are those of ``out_dir/noise/*.yaml``.
    steps
        What happened to each step in this run, if known.
    title
        Page title.
    """
    out_dir = Path(out_dir)
    if layout is not None:
        units = list(layout.static_logs)
    else:
        units = sorted(p.stem for p in (out_dir / "noise").glob("*.yaml"))
    noise = {u: d for u in units if (d := _read(out_dir / "noise" / f"{u}.yaml")) is not None}
    sections = [
        answers_section(
            noise,
            _read(out_dir / "calibration.yaml"),
            _read(out_dir / "estimate" / "summary.yaml"),
        ),
        _run_section(out_dir, layout, steps),
        _noise_section(out_dir, units),
        _calibration_section(out_dir),
        _estimate_section(out_dir),
    ]
    return page(title, [s for s in sections if s is not None])


def write_report(
    path: Path,
    out_dir: Path,
    *,
    layout: PipelineLayout | None = None,
    steps: Sequence[StepOutcome] | None = None,
    force: bool = False,
) -> None:
    """Build the report of ``out_dir`` (:func:`build_report`) and write it atomically."""
    text = build_report(out_dir, layout=layout, steps=steps)
    with atomic_open(Path(path), force=force) as handle:
        handle.write(text)

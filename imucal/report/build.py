"""The pipeline report: one self-contained HTML page built from the files of an output folder.

The page is made only from what the steps wrote (``noise/*.yaml``, ``calibration.yaml``,
``estimate/summary.yaml`` and the PNG figures beside them), so it describes skipped
steps as faithfully as the ones that just ran. Sections:

1. the run: status (with the failing step and why), the step table, the input layout;
2. noise per unit and axis (SPEC §3 terms with 1σ, and in datasheet units), Allan figures;
3. calibration per unit (bias, scale, non-orthogonality, residuals) and the alignments
   A_mn (Euler angles, 1σ, residual), figures;
4. the estimate: errors against the reference (joint angles, unit positions and
   velocities, body orientations), the joint vectors u (initial, final, 1σ, errors
   against known vectors), the filter's consistency (NIS), notes, figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from imucal.errors import ImucalError
from imucal.io.atomic import atomic_open
from imucal.io.yamlfile import read_yaml
from imucal.report.html import bullet_list, esc, figure, number, page, table, vector

if TYPE_CHECKING:
    from imucal.pipeline import PipelineLayout, StepOutcome

G = 9.80665  # m/s² per g, for the datasheet columns
RAD_TO_DEG = 180.0 / math.pi
AXES = ("x", "y", "z")

STEP_PURPOSE = {
    "allan": "Allan deviation and noise terms of a unit at rest (imucal allan)",
    "align": "accelerometer/gyroscope calibration and unit alignments A_mn (imucal align)",
    "estimate": "joint-constrained EKF on the mechanism run (imucal estimate)",
}

CALIBRATION_FIGURES = (
    ("static_intervals", "static intervals found by the detector"),
    ("pose_residuals", "accelerometer residual | |a| − g | per pose, before and after"),
    ("move_residuals", "gyroscope residual per move, before and after"),
)

ESTIMATE_FIGURES = (
    ("joint_angles.png", "Joint angles: estimate and reference"),
    ("angle_errors.png", "Joint angle errors against the reference"),
    ("position_errors.png", "Unit position errors against the reference geometry"),
    ("velocity_errors.png", "Unit velocity errors against the reference geometry"),
    ("vectors.png", "Estimated joint vectors u over time"),
    ("vector_errors.png", "Joint vector errors against the known vectors"),
    ("biases.png", "Estimated accelerometer and gyroscope biases"),
)


def _read(path: Path) -> dict[str, Any] | None:
    """A YAML file's mapping, or None when it is missing or unreadable."""
    if not path.is_file():
        return None
    try:
        return read_yaml(path)
    except ImucalError:
        return None


# ------------------------------------------------------------------------------ run


def _run_section(
    out_dir: Path, layout: PipelineLayout | None, steps: Sequence[StepOutcome] | None
) -> str:
    parts: list[str] = []
    if steps is not None:
        failed = [s for s in steps if s.status == "failed"]
        if failed:
            parts.append(
                '<div class="banner failed"><b>The pipeline failed at step '
                f"{esc(failed[0].name)}.</b> {esc(failed[0].message or '')}<br>"
                "The outputs of the steps before it are intact; the later steps did not "
                "run, and any of their results shown below are from an earlier run.</div>"
            )
        else:
            parts.append(
                '<div class="banner complete"><b>All steps succeeded</b> '
                f"({sum(s.status == 'ran' for s in steps)} ran, "
                f"{sum(s.status == 'skipped' for s in steps)} skipped because their inputs "
                "had not changed).</div>"
            )
    rows = []
    where = [f"Output folder: <code>{esc(out_dir.resolve())}</code>."]
    if layout is not None:
        where.insert(0, f"Input folder: <code>{esc(layout.root.resolve())}</code>.")
    parts.append(f"<p>{' '.join(where)}</p>")
    if steps is not None:
        for step in steps:
            kind = step.name.split(":")[0]
            status = step.status.replace(" ", "-")
            detail = step.message or "; ".join(step.notes)
            rows.append(
                [
                    esc(step.name),
                    esc(STEP_PURPOSE.get(kind, "")),
                    f'<span class="status-{status}">{esc(step.status)}</span>',
                    number(step.seconds, 3) if step.status == "ran" else "—",
                    esc(", ".join(step.outputs[:4]) + (" …" if len(step.outputs) > 4 else "")),
                    esc(detail),
                ]
            )
        parts.append("<h3>Steps</h3>")
        parts.append(
            table(
                ["step", "what", "status", "time [s]", "outputs", "notes / message"],
                rows,
                text_columns=6,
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
        parts.append("<h3>Input layout</h3>" + bullet_list(items))
    return "<h2>1. The run</h2>\n" + "".join(parts)


# ------------------------------------------------------------------------------ noise

#: sensor -> (factor to the datasheet unit of N, of B)
_DATASHEET = {
    "gyroscope": (RAD_TO_DEG * 60.0, RAD_TO_DEG * 3600.0),  # rad/s/√Hz -> °/√h, rad/s -> °/h
    "accelerometer": (1e6 / G, 1e6 / G),  # m/s²/√Hz -> µg/√Hz, m/s² -> µg
}

NOISE_LEGEND = (
    "Units: gyroscope N rad/s/√Hz, B and GM σ rad/s, K rad/s²/√Hz; accelerometer N "
    "m/s²/√Hz, B and GM σ m/s², K m/s³/√Hz. Datasheet columns: gyroscope N in °/√h "
    "(angle random walk) and B in °/h; accelerometer N in µg/√Hz and B in µg."
)


def _noise_rows(data: Mapping[str, Any]) -> tuple[list[list[str]], list[str]]:
    rows: list[list[str]] = []
    absent: list[str] = []
    for sensor in ("gyroscope", "accelerometer"):
        axes = data.get(sensor)
        if not isinstance(axes, Mapping):
            continue
        n_factor, b_factor = _DATASHEET[sensor]
        for axis in AXES:
            entry = axes.get(axis) or {}
            gm = entry.get("gauss_markov") or {}
            sigma = (entry.get("uncertainty") or {}).get("white_noise_density")
            n = entry.get("white_noise_density")
            b = entry.get("bias_instability")
            rows.append(
                [
                    esc(sensor),
                    esc(axis),
                    number(n),
                    number(sigma, 2),
                    number(None if n is None else n * n_factor),
                    number(b),
                    number(None if b is None else b * b_factor),
                    number(entry.get("random_walk")),
                    number(gm.get("sigma")),
                    number(gm.get("tau_c")),
                ]
            )
            for term, why in (entry.get("absent") or {}).items():
                absent.append(f"{sensor} {axis} {term}: {why}")
    return rows, absent


def _noise_section(out_dir: Path, units: Sequence[str]) -> str:
    parts: list[str] = [
        "<p>Continuous-time noise terms (SPEC §3) fitted to the overlapping Allan "
        "deviation: N white noise density (angle / velocity random walk), B bias "
        "instability (IEEE-952 coefficient: Allan deviation floor = 0.664 B), K random "
        "walk, and a first-order Gauss-Markov bias (σ stationary, τc correlation time). "
        "— : the term is not supported by the data (reasons below each table).</p>",
        f'<p class="note">{esc(NOISE_LEGEND)}</p>',
    ]
    shown = 0
    for unit in units:
        data = _read(out_dir / "noise" / f"{unit}.yaml")
        if data is None:
            parts.append(f'<h3>{esc(unit)}</h3><p class="note">No noise file.</p>')
            continue
        shown += 1
        source = data.get("source") or {}
        rows, absent = _noise_rows(data)
        parts.append(f"<h3>{esc(unit)}</h3>")
        parts.append(
            f'<p class="note">{esc(source.get("path", ""))}: {number(source.get("samples"), 9)} '
            f"samples, {number(source.get('duration_s'))} s at {number(source.get('rate_hz'))} "
            "Hz.</p>"
        )
        parts.append(
            table(
                [
                    "sensor",
                    "axis",
                    "N",
                    "N 1σ",
                    "N (datasheet)",
                    "B",
                    "B (datasheet)",
                    "K",
                    "GM σ",
                    "GM τc [s]",
                ],
                rows,
                text_columns=2,
            )
        )
        if absent:
            parts.append(
                "<details><summary>Terms not supported by the data, and why</summary>"
                + bullet_list(absent)
                + "</details>"
            )
        parts.append(figure(out_dir / "noise" / f"{unit}.png", f"{unit}: Allan deviation"))
    if not units:
        return ""
    return "<h2>2. Noise (allan)</h2>\n" + "".join(parts)


# ------------------------------------------------------------------------------ calibration


def _diag(matrix: Any) -> list[float] | None:
    try:
        return [float(matrix[i][i]) for i in range(3)]
    except (TypeError, IndexError, ValueError):
        return None


def _calibration_section(out_dir: Path) -> str:
    data = _read(out_dir / "calibration.yaml")
    if data is None:
        return ""
    parts = [
        "<p>Per unit and sensor: calibrated = M @ (raw − bias). Accelerometer residual: "
        "RMS of |calibrated| − g over the static poses; gyroscope residual: RMS angle "
        "between the gravity direction predicted by integrating the calibrated rate over "
        "each move and the one measured at the next pose.</p>"
    ]
    rows = []
    for unit, sensors in (data.get("units") or {}).items():
        for sensor in ("accelerometer", "gyroscope"):
            entry = (sensors or {}).get(sensor)
            if not entry:
                continue
            residual = entry.get("residual_rms")
            if sensor == "accelerometer":
                resid = (
                    "—"
                    if residual is None
                    else f"{number(residual)} m/s² ({number(residual / G * 1e3)} mg)"
                )
                count = f"{entry.get('poses', '—')} poses"
                non_orth = vector(entry.get("non_orthogonality_deg"))
            else:
                resid = "—" if residual is None else f"{number(residual * RAD_TO_DEG)} °"
                count = f"{entry.get('moves', '—')} moves ({esc(entry.get('mode', ''))})"
                non_orth = "—"
            scale = entry.get("scale") or _diag(entry.get("matrix"))
            rows.append(
                [
                    esc(unit),
                    esc(sensor),
                    vector(entry.get("bias")) + f" {esc(entry.get('raw_unit', ''))}",
                    vector(scale, 5),
                    non_orth,
                    resid,
                    count,
                ]
            )
    parts.append("<h3>Sensor calibration</h3>")
    parts.append(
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
            rows,
            text_columns=2,
        )
    )
    alignments = data.get("alignments") or []
    if alignments:
        rows = [
            [
                esc(a.get("body", "")),
                esc(a.get("reference", "")),
                esc(a.get("unit", "")),
                vector(a.get("euler_zyx_deg")),
                vector(a.get("sigma_deg"), 2),
                number(a.get("residual_deg")),
                number(a.get("poses"), 6),
            ]
            for a in alignments
        ]
        parts.append("<h3>Alignment of the units on each body (A_mn)</h3>")
        parts.append(
            '<p class="note">A_mn maps a vector in unit n\'s calibrated frame to reference '
            "unit m's; Euler angles [z, y, x] with A_mn = Rz(z) Ry(y) Rx(x) (degrees); 1σ "
            "about the reference unit's x, y, z axes.</p>"
        )
        parts.append(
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
    poses = data.get("static_poses") or {}
    if poses:
        parts.append(
            bullet_list(
                f"body {body}: {info.get('count')} static poses found (threshold "
                f"k = {info.get('threshold_k')} × the initial-rest variance)"
                for body, info in poses.items()
            )
        )
    warnings = data.get("warnings") or []
    if warnings:
        parts.append("<h3>Warnings</h3>" + bullet_list(warnings))
    folder = out_dir / "calibration"
    for body in poses or sorted({p.stem.split("_")[0] for p in folder.glob("*.png")}):
        for suffix, caption in CALIBRATION_FIGURES:
            parts.append(figure(folder / f"{body}_{suffix}.png", f"body {body}: {caption}"))
    return "<h2>3. Calibration (align)</h2>\n" + "".join(parts)


# ------------------------------------------------------------------------------ estimate


def _identified_geometry(folder: Path) -> str:
    """The geometry ``imucal identify`` gave the estimate (the mechanism was a sketch)."""
    data = _read(folder / "mechanism.identified.yaml")
    if data is None:
        return ""
    info = (data.get("identify") or {}).get("joints") or {}
    rows = []
    for name, joint in (data.get("joints") or {}).items():
        entry = info.get(name) or {}
        for unit, value in (joint.get("vectors") or {}).items():
            rows.append(
                [
                    esc(name),
                    esc(unit),
                    vector(joint.get("axis")),
                    number(entry.get("axis_sigma_deg"), 3),
                    vector(value),
                    vector((entry.get("vector_sigmas_m") or {}).get(unit), 2),
                ]
            )
    warnings = [w for e in info.values() for w in e.get("warnings") or []]
    return (
        "<h3>Geometry identified from the recording (imucal identify)</h3>"
        + table(
            ["joint", "unit", "axis (n, initial pose)", "axis 1σ [°]", "u [m]", "u 1σ [m]"],
            rows,
            text_columns=2,
        )
        + '<p class="note">The mechanism file had no axes or vectors; these are the '
        "identified ones (estimate/mechanism.identified.yaml). The component of u along a "
        "revolute axis is not observable (1σ left out).</p>" + bullet_list(warnings)
    )


def _estimate_section(out_dir: Path) -> str:
    folder = out_dir / "estimate"
    data = _read(folder / "summary.yaml")
    if data is None:
        return ""
    run = data.get("run") or {}
    parts = [
        f"<p>Filter {esc(data.get('filter', ''))}: <b>{esc(data.get('status', ''))}</b>, "
        f"{number(run.get('steps'), 9)} steps over {number(run.get('duration_s'))} s, "
        f"run time {number(run.get('runtime_s'), 3)} s "
        f"({number(run.get('realtime_factor'), 3)} × real time).</p>"
    ]
    if data.get("message"):
        parts.append(f'<p class="note">{esc(data["message"])}</p>')
    parts.append(_identified_geometry(folder))
    joints = data.get("reference_errors") or {}
    if joints:
        parts.append("<h3>Errors against the reference (encoders)</h3>")
        parts.append(
            table(
                ["joint", "angle error RMS [°]", "max [°]"],
                [
                    [esc(j), number(e.get("angle_rms_deg")), number(e.get("angle_max_deg"))]
                    for j, e in joints.items()
                ],
            )
        )
        units = data.get("reference_unit_errors") or {}
        if units:
            parts.append(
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
                            esc(u),
                            number(_milli(e.get("position_rms_m"))),
                            number(_milli(e.get("position_max_m"))),
                            number(_milli(e.get("position_rms_across_axis_m"))),
                            number(_milli(e.get("velocity_rms_m_s"))),
                            number(_milli(e.get("velocity_max_m_s"))),
                        ]
                        for u, e in units.items()
                    ],
                )
            )
        bodies = data.get("reference_body_errors") or {}
        if bodies:
            parts.append(
                table(
                    ["body", "orientation error RMS [°]", "max [°]"],
                    [
                        [
                            esc(b),
                            number(e.get("orientation_rms_deg")),
                            number(e.get("orientation_max_deg")),
                        ]
                        for b, e in bodies.items()
                    ],
                )
            )
        parts.append(bullet_list(data.get("reference_notes") or []))
    vectors = data.get("joint_vectors") or {}
    if vectors:
        initial = data.get("joint_vectors_initial") or {}
        sigma = data.get("joint_vector_sigma_m") or {}
        errors = (data.get("joint_vector_errors") or {}).get("final_errors") or {}
        rows = []
        for joint, per_unit in vectors.items():
            for unit, value in per_unit.items():
                rows.append(
                    [
                        esc(joint),
                        esc(unit),
                        vector((initial.get(joint) or {}).get(unit)),
                        vector(value),
                        vector((sigma.get(joint) or {}).get(unit), 2),
                        vector((errors.get(joint) or {}).get(unit), 2),
                    ]
                )
        parts.append("<h3>Joint vectors u (from each unit to the joint, unit frame, m)</h3>")
        parts.append(
            table(
                ["joint", "unit", "initial (mechanism)", "final estimate", "final 1σ", "error"],
                rows,
                text_columns=2,
            )
        )
        summary = data.get("joint_vector_errors")
        if summary:
            parts.append(
                f'<p class="note">Sum of the absolute error components over all vectors: '
                f"{number(summary.get('initial_sum_m'))} m initially → "
                f"{number(summary.get('final_sum_m'))} m at the end "
                f"({number(summary.get('final_sum_observable_m'))} m without the components "
                "along the joint axes, which the joint constraints cannot observe).</p>"
            )
    nis = data.get("nis") or {}
    if nis.get("steps"):
        parts.append(
            f'<p class="note">Consistency: normalised innovation squared per degree of freedom '
            f"mean {number(nis.get('mean_per_dof'), 3)}, median "
            f"{number(nis.get('median_per_dof'), 3)} (about 1 for a consistent filter); "
            f"{number(100 * float(nis.get('fraction_in_95', 0.0)), 3)} % of the steps inside "
            "the two-sided 95 % interval.</p>"
        )
    inputs = data.get("inputs") or {}
    notes = [*(data.get("unobservable") or []), *(inputs.get("notes") or [])]
    defaulted = inputs.get("defaulted") or {}
    notes += [f"{u}: default noise for {', '.join(t)}" for u, t in defaulted.items() if t]
    if inputs:
        notes.insert(
            0,
            f"inputs: calibration {inputs.get('calibration')}, noise {inputs.get('noise')}, "
            f"reference {inputs.get('reference')}",
        )
    if notes:
        parts.append("<h3>Notes</h3>" + bullet_list(notes))
    for name, caption in ESTIMATE_FIGURES:
        parts.append(figure(folder / "plots" / name, caption))
    return "<h2>4. Estimate</h2>\n" + "".join(parts)


def _key_results(out_dir: Path, units: Sequence[str]) -> str:
    """The few numbers a reader wants first, from the step files."""
    items: list[str] = []
    for unit in units:
        data = _read(out_dir / "noise" / f"{unit}.yaml")
        if data is None:
            continue
        words = []
        for sensor, factor, label in (
            ("gyroscope", RAD_TO_DEG * 60.0, "°/√h"),
            ("accelerometer", 1e6 / G, "µg/√Hz"),
        ):
            axes = data.get(sensor)
            if isinstance(axes, Mapping):
                values = [(axes.get(a) or {}).get("white_noise_density") for a in AXES]
                text = ", ".join(number(None if v is None else v * factor, 3) for v in values)
                words.append(f"{sensor} white noise x, y, z [{text}] {label}")
        items.append(f"noise {unit}: " + "; ".join(words))
    calibration = _read(out_dir / "calibration.yaml")
    if calibration is not None:
        for unit, sensors in (calibration.get("units") or {}).items():
            accel = (sensors or {}).get("accelerometer") or {}
            gyro = (sensors or {}).get("gyroscope") or {}
            text = f"calibration {unit}: accelerometer residual RMS "
            rms = accel.get("residual_rms")
            text += "—" if rms is None else f"{number(rms / G * 1e3, 3)} mg"
            if gyro.get("residual_rms") is not None:
                text += f", gyroscope {number(gyro['residual_rms'] * RAD_TO_DEG, 3)}°"
            items.append(text)
        for a in calibration.get("alignments") or []:
            items.append(
                f"alignment {a.get('body')}: A({a.get('reference')}, {a.get('unit')}) Euler z, y, "
                f"x {vector(a.get('euler_zyx_deg'))}°, residual {number(a.get('residual_deg'), 3)}°"
            )
    summary = _read(out_dir / "estimate" / "summary.yaml")
    if summary is not None:
        for joint, e in (summary.get("reference_errors") or {}).items():
            items.append(
                f"estimate ({summary.get('status')}): joint {joint} angle error RMS "
                f"{number(e.get('angle_rms_deg'), 3)}° (max {number(e.get('angle_max_deg'), 3)}°) "
                "against the encoders"
            )
        errors = summary.get("joint_vector_errors")
        if errors:
            items.append(
                f"estimate: sum of |u error| {number(errors.get('initial_sum_m'), 3)} m → "
                f"{number(errors.get('final_sum_m'), 3)} m "
                f"({number(errors.get('final_sum_observable_m'), 3)} m across the joint axes)"
            )
    return ("<h3>Key results</h3>" + bullet_list(items)) if items else ""


def _milli(value: Any) -> float | None:
    return None if value is None else 1e3 * float(value)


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
    body = "".join(
        [
            _run_section(out_dir, layout, steps),
            _key_results(out_dir, units),
            _noise_section(out_dir, units),
            _calibration_section(out_dir),
            _estimate_section(out_dir),
        ]
    )
    return page(title, body)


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

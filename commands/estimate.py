"""``imucal estimate``: the joint-constrained EKF on a mechanism -> states.csv, summary.yaml.

Outputs (SPEC §6) under OUTDIR:

- one filter: ``states.csv``, ``summary.yaml`` and, with ``--plot``, ``plots/*.png``;
- ``--compare``: KF1 (u estimated) in ``OUTDIR/kf1/`` and KF2 (u held fixed) in
  ``OUTDIR/kf2/`` (each ``states.csv``, ``summary.yaml``), the table of both in
  ``OUTDIR/comparison.yaml`` (also printed), and with ``--plot`` the figures of both
  filters together in ``OUTDIR/plots/``.

Every file is written whole (temporary file, then rename) and only after the filter has
run; ``summary.yaml`` is written last. When the filter diverges, what it computed up to
then is written (``status: diverged`` in the summary, with the time and reason) and the
command exits with 1. A run refused before its first step (unusable input, no way to
start) writes only a summary with ``status: refused`` and the reason (no estimates), and
exits with 1.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from commands.options import (
    Count,
    assume_units_option,
    command,
    count_option,
    force_option,
    handle_errors,
    initial_rest_option,
    output_option,
    progress,
    quantity,
    time_tolerance_option,
)
from imucal.constants import MAX_CONSTRAINT_UPDATE_EVERY

if TYPE_CHECKING:
    from imucal.errors import EstimationError
    from imucal.estimation.evaluation import RunEvaluation


def _planned_plots(has_reference: bool, has_truth: bool) -> list[str]:
    """The figure files ``--plot`` writes."""
    names = ["joint_angles.png"]
    if has_reference:
        names += ["position_errors.png", "velocity_errors.png", "angle_errors.png"]
    if has_truth:
        names.append("vector_errors.png")
    return [*names, "nis.png", "vectors.png", "biases.png"]


def _deviation(name: str, unit: str, default: float, help_text: str) -> Any:
    """``--sigma-<what>-<unit>`` (old name ``--sigma-<what>`` kept as an alias)."""
    suffix = {"m": "-m", "deg": "-deg", "m/s": "-m-s"}[unit]
    return quantity(
        f"{name}{suffix}",
        unit,
        min=0.0,
        min_open=True,
        max=1e6,
        dest=name.removeprefix("--").replace("-", "_"),
        aliases=(name,),
        help=f"{help_text} [default: the mechanism's filter: section, else {default:g}].",
    )


@command("estimate")
@click.argument(
    "mechanism_file", metavar="MECHANISM.yaml", type=click.Path(path_type=Path, dir_okay=False)
)
@output_option(
    help="Output directory: states.csv, summary.yaml, plots/*.png (kf1/, kf2/ and "
    "comparison.yaml with --compare).",
    file_okay=False,
)
@click.option(
    "--fixed-vectors",
    is_flag=True,
    help="KF2: hold the joint vectors u at the mechanism's values instead of estimating them.",
)
@click.option("--no-adapt", is_flag=True, help="Do not adapt the process noise of u (§3.3).")
@click.option(
    "--estimate-guessed-vectors",
    is_flag=True,
    help="Estimate also the u that imucal identify could not locate from the motion and "
    "wrote at the sketch's guesses (vectors_at_guesses: true); by default they are held "
    "there with identify's sigma.",
)
@click.option(
    "--estimate-unlocated-vectors",
    is_flag=True,
    help="Estimate also the u of joints whose motion in this recording cannot locate them "
    "(summary: start.vector_location); by default they are held at the mechanism's values.",
)
@click.option(
    "--compare",
    is_flag=True,
    help="Run KF1 and KF2 on the same data: OUTDIR/kf1/, OUTDIR/kf2/, comparison.yaml.",
)
@click.option("--plot", is_flag=True, help="Write the figures (paper Figs. 7-12) to OUTDIR/plots/.")
@click.option(
    "--true-vectors",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Known joint vectors u (a truth.yaml with 'vectors:' or a mechanism file): the "
    "geometry of the reference positions, and the u errors of the summary and Fig. 11 "
    "[default: the mechanism's vectors for the reference; no u errors].",
)
@_deviation("--sigma-joint-position", "m", 1e-4, "Joint position constraint deviation")
@_deviation("--sigma-placement", "m", 4e-4, "Placement between units and u consistency deviation")
@_deviation("--sigma-orientation", "deg", 0.1, "Revolute joint orientation constraint deviation")
@_deviation("--sigma-velocity-floor", "m/s", 1e-4, "Velocity constraint deviation floor")
@_deviation(
    "--sigma-vector-initial",
    "m",
    0.025,
    "Initial 1-sigma of each u component, for every u (over the per-vector sigma of a "
    "file written by imucal identify, which are used when this is not given)",
)
@initial_rest_option(
    None,
    "Initial rest used for attitude and biases; must hold still [default: filter: section, "
    "else the longest leading quasi-static window found in the data, down to one sample or "
    "none].",
    dest="initial_rest",
)
@time_tolerance_option(
    "Largest accepted timestamp difference between the units' logs (and between the "
    "logs and the reference, which is otherwise interpolated onto them)."
)
@click.option(
    "--states-format",
    type=click.Choice(["csv", "parquet"]),
    default="csv",
    show_default=True,
    help="File of the per-step states: states.csv, or states.parquet (same columns, "
    "smaller and faster to write and read).",
)
@count_option(
    "--states-every",
    min=1,
    default=1,
    help="Write every N-th filter step to the states file (steps 0, N, 2N, ...); the "
    "summary and plots still use every step.",
)
@click.option(
    "--constraint-update-every",
    type=Count(1, MAX_CONSTRAINT_UPDATE_EVERY),
    default=None,
    help="Update the state with the constraints at every K-th sample only (the "
    "prediction at every sample): an approximate, faster filter for large mechanisms "
    "(an 8-body chain's filter about 3.6x faster at K = 4; its joint angles a few per "
    "cent worse in simulation, 10-30 % on the real trials; summary: "
    "settings.constraint_update_every) [default: the mechanism's filter: section, else "
    "1, the exact filter].",
)
@assume_units_option(
    "Skip the check that the logs' values fit their units (specific force near g in "
    "the quietest moments, rates within physical limits); the problems go to stderr as "
    "notes and to the summary's inputs."
)
@force_option
@handle_errors
def estimate(
    mechanism_file: Path,
    output: Path,
    fixed_vectors: bool,
    no_adapt: bool,
    estimate_guessed_vectors: bool,
    estimate_unlocated_vectors: bool,
    compare: bool,
    plot: bool,
    true_vectors: Path | None,
    sigma_joint_position: float | None,
    sigma_placement: float | None,
    sigma_orientation: float | None,
    sigma_velocity_floor: float | None,
    sigma_vector_initial: float | None,
    initial_rest: float | None,
    time_tolerance: int,
    states_format: str,
    states_every: int,
    constraint_update_every: int | None,
    assume_units: bool,
    force: bool,
) -> None:
    """Track a mechanism with the joint-constrained EKF (Žumer et al. 2014) and estimate
    the joint vectors u.

    MECHANISM.yaml (imucal.mechanism/1) names the bodies, units, joints, logs and,
    optionally, the noise, calibration and joint-angle reference files. Options override
    its filter: section. With a reference the summary holds per-joint angle errors and
    per-unit position and velocity errors through the nominal geometry (the mechanism's
    vectors, or --true-vectors).

    Writes OUTDIR/states.csv and OUTDIR/summary.yaml (and OUTDIR/plots/*.png with
    --plot); with --compare, OUTDIR/kf1/ and OUTDIR/kf2/ hold each filter's files and
    OUTDIR/comparison.yaml the table of both. A diverging filter writes what it had and
    exits with status 1.
    """
    from imucal.runtime import lean_process

    lean_process()  # one OpenBLAS thread, the system allocator for pyarrow: before numpy
    from imucal.estimation.evaluation import find_simulation_truth
    from imucal.estimation.inputs import filter_settings, load_inputs, read_true_vectors
    from imucal.io.atomic import check_writable, keep_outputs
    from imucal.io.reference import read_reference
    from imucal.io.states import write_states, write_summary
    from imucal.kinematics.mechanism import load_mechanism

    if compare and fixed_vectors:
        raise click.UsageError("--compare runs both KF1 and KF2; drop --fixed-vectors")
    mechanism = load_mechanism(mechanism_file)
    overrides = {
        "sigma_joint_position_m": sigma_joint_position,
        "sigma_placement_m": sigma_placement,
        "sigma_orientation_rad": None
        if sigma_orientation is None
        else math.radians(sigma_orientation),
        "sigma_velocity_floor_m_s": sigma_velocity_floor,
        "sigma_vector_initial_m": sigma_vector_initial,
        # a σ given on the command line is for every u, also over identify's per-vector σ
        "vector_sigmas_from_identify": False if sigma_vector_initial is not None else None,
        "initial_rest_s": initial_rest,
        "adaptive": False if no_adapt else None,
        "estimate_vectors": False if fixed_vectors else None,
        "hold_vectors_at_guesses": False if estimate_guessed_vectors else None,
        "hold_unlocated_vectors": False if estimate_unlocated_vectors else None,
        "constraint_update_every": constraint_update_every,
    }
    settings = filter_settings(mechanism.filter, overrides, path=mechanism.source)
    runs = _planned_runs(settings, output, compare=compare)
    states_name = f"states.{states_format}"
    for _, folder, _ in runs:
        for name in (states_name, "summary.yaml"):
            check_writable(folder / name, force=force)
    simulation = find_simulation_truth(mechanism, true_vectors)  # errors against it if any
    if plot:
        for name in _planned_plots(
            mechanism.reference is not None or simulation is not None,
            true_vectors is not None or simulation is not None,
        ):
            check_writable(output / "plots" / name, force=force)
    if compare:
        check_writable(output / "comparison.yaml", force=force)
    _check_paths(output, mechanism_file, mechanism, true_vectors, runs, states_name)

    truth = None if true_vectors is None else read_true_vectors(true_vectors)
    progress(f"reading {len(mechanism.logs)} logs ...")
    inputs = load_inputs(mechanism, time_tolerance_ns=time_tolerance, assume_units=assume_units)
    for note in inputs.notes:
        progress(f"note: {note}")
    reference = None if mechanism.reference is None else read_reference(mechanism.reference)

    # Run every filter first and write afterwards, so that a crash leaves no partial
    # output directory; a divergence writes what the filter had (then exit 1).
    outcomes, folders, failure, failed_without_result = _run_filters(
        mechanism,
        inputs,
        runs,
        reference=reference,
        truth=truth,
        simulation=simulation,
        time_tolerance=time_tolerance,
    )
    for label, outcome in outcomes.items():
        write_states(
            folders[label] / states_name,
            mechanism,
            outcome.result,
            force=force,
            every=states_every,
        )
        write_summary(folders[label] / "summary.yaml", outcome.summary, force=force)
        progress(f"{label}: wrote {folders[label] / states_name}, summary.yaml")
    if failed_without_result is not None and failure is not None:
        folder, label, run_settings = failed_without_result
        _write_failure(folder, mechanism, label, run_settings, str(failure), inputs, force)
    if plot and outcomes:
        _write_plots(output / "plots", mechanism, outcomes, force=force)
    if compare and failure is None:
        _write_comparison(output / "comparison.yaml", outcomes, force=force)
    if failure is not None:
        keep_outputs()  # the record of a diverged run is kept (status: diverged)
        raise failure
    for outcome in outcomes.values():
        _echo(outcome.label, outcome.summary)


def _planned_runs(settings: Any, output: Path, *, compare: bool) -> list[tuple[str, Path, Any]]:
    """(label, folder, settings) of each filter to run: KF1 and KF2 with ``compare``."""
    from dataclasses import replace

    if compare:
        return [
            ("KF1", output / "kf1", replace(settings, estimate_vectors=True)),
            ("KF2", output / "kf2", replace(settings, estimate_vectors=False)),
        ]
    return [("KF1" if settings.estimate_vectors else "KF2", output, settings)]


def _run_filters(
    mechanism: Any,
    inputs: Any,
    runs: list[tuple[str, Path, Any]],
    *,
    reference: Any,
    truth: Any,
    simulation: Any,
    time_tolerance: int,
) -> tuple[
    dict[str, RunEvaluation], dict[str, Path], EstimationError | None, tuple[Path, str, Any] | None
]:
    """Run each filter of ``runs`` (label, folder, settings) and evaluate it, stopping at
    the first failure. Returns the evaluations and folders by label, the failure, and
    (folder, label, settings) of a run refused before its first step."""
    from imucal.compilation import watch_compilation
    from imucal.errors import EstimationError
    from imucal.estimation import run as run_module
    from imucal.estimation.evaluation import evaluate_run
    from imucal.progress import TenthsProgress

    outcomes: dict[str, RunEvaluation] = {}
    folders: dict[str, Path] = {}
    failure: EstimationError | None = None
    failed_without_result: tuple[Path, str, Any] | None = None
    for label, folder, run_settings in runs:
        progress(f"{label}: {inputs.t_ns.size} steps ...")
        watch_compilation(progress)  # a line every few seconds while numba compiles
        reporter = TenthsProgress(progress, label)
        try:
            result = run_module.run_filter(
                mechanism, inputs.units, inputs.t_ns, run_settings, progress=reporter
            )
            status, message = "complete", None
        except EstimationError as exc:
            partial = getattr(exc, "partial", None)
            if partial is None:
                # nothing ran: the run is refused, before its first step
                failure = EstimationError(f"{label} refused at t = 0.000 s (no step run): {exc}")
                failed_without_result = (folder, label, run_settings)
                break
            failure = exc
            status, message = "diverged", str(exc)
            result = partial
        outcomes[label] = evaluate_run(
            mechanism,
            result,
            inputs,
            label=label,
            settings=run_settings,
            reference=reference,
            true_vectors_m=truth,
            truth=simulation,
            status=status,
            message=message,
            time_tolerance_ns=time_tolerance,
        )
        folders[label] = folder
        if failure is not None:
            break
    return outcomes, folders, failure, failed_without_result


def _check_paths(
    output: Path,
    mechanism_file: Path,
    mechanism: Any,
    true_vectors: Path | None,
    runs: Any,
    states_name: str,
) -> None:
    """Refuse an output folder that is a file, or outputs that are inputs."""
    from commands.options import check_outputs
    from imucal.io.atomic import check_folder_writable, output_lock

    check_folder_writable(output)
    # one run at a time writes this folder (released when the command ends)
    click.get_current_context().with_resource(output_lock(output))
    inputs = [mechanism_file, *mechanism.logs.values()]
    for extra in (mechanism.reference, mechanism.calibration, mechanism.noise, true_vectors):
        if extra is not None:
            inputs.append(Path(extra))
    inputs.extend(Path(p) for p in mechanism.noise_files.values())
    targets = [folder / name for _, folder, _ in runs for name in (states_name, "summary.yaml")]
    check_outputs({"-o/--output": targets}, inputs)


def _echo(label: str, s: dict[str, Any]) -> None:
    """Print a run's key results."""
    click.echo(f"{label} ({s['status']}): {s['run']['steps']} steps")
    for joint, units in s["joint_vectors"].items():
        for unit, vector in units.items():
            sigma = s["joint_vector_sigma_m"].get(joint, {}).get(unit)
            text = ", ".join(f"{v:+.4f}" for v in vector)
            extra = "" if sigma is None else " ± " + ", ".join(f"{v:.4f}" for v in sigma)
            click.echo(f"  u {joint}.{unit} = [{text}]{extra} m")
    if s.get("errors_measured_against"):
        click.echo(f"  errors against {s['errors_measured_against']}:")
    for joint, errors in s.get("reference_errors", {}).items():
        click.echo(
            f"  {joint}: angle error RMS {errors['angle_rms_deg']:.3f} deg, "
            f"max {errors['angle_max_deg']:.3f} deg"
        )
    for unit, errors in s.get("reference_unit_errors", {}).items():
        click.echo(
            f"  {unit}: position error RMS {errors['position_rms_m'] * 1e3:.2f} mm "
            f"({errors['position_rms_across_axis_m'] * 1e3:.2f} mm across the joint axis), "
            f"velocity error RMS {errors['velocity_rms_m_s'] * 1e3:.2f} mm/s"
        )
    start = s.get("start") or {}
    if start:
        still = int(start.get("window_still_samples", 0))
        gated = (
            f" ({still} still {'sample turns' if still == 1 else 'samples turn'} at up to "
            f"{start['window_gate_rate_rad_s']:.3f} rad/s, faster than a gyro bias: taken "
            "as motion)"
            if still > start["window_samples"]
            else ""
        )
        click.echo(
            f"  start: {start['window']} window of {start['window_samples']} samples "
            f"({start['window_s']:.3f} s){gated}; attitude from {start['attitude']}"
        )
        from imucal.estimation.start_pose import pose_outcome_line

        if (pose_line := pose_outcome_line(start)) is not None:
            click.echo(f"  {label} {pose_line}", err=True)
        sources = [
            src
            for units in (start.get("vector_sigma_source") or {}).values()
            for src in units.values()
        ]
        if "identify" in sources:
            click.echo(
                f"  start: initial sigma of {sources.count('identify')} of {len(sources)} u "
                "from identify (the mechanism file's identify: section)"
            )
    location = (s.get("start") or {}).get("vector_location") or {}
    if location.get("held"):
        # None: a direction the motion never moves (not located at all)
        sigmas = {joint: list(location["sigma_m"][joint].values()) for joint in location["held"]}
        worst = {j: None if None in v else max(v) for j, v in sigmas.items()}
        click.echo(
            "  u held at the mechanism's values, the motion does not locate them (1 sigma "
            "from the motion): "
            + ", ".join(
                f"{joint} ({'none' if value is None else f'{1e3 * value:.0f} mm'})"
                for joint, value in worst.items()
            )
            + "; --estimate-unlocated-vectors estimates them"
        )
    adaptation = s.get("noise_adaptation") or {}
    for group, info in (adaptation.get("groups") or {}).items():
        if info["first_adapted_s"] is None:
            continue
        added = float(info["max_added_sigma"])
        if group.endswith("velocity"):
            amount = f"{1e3 * added:.3g} mm/s"
        elif group.endswith("orientation"):
            amount = f"{math.degrees(added):.3g} deg"
        else:
            amount = f"{1e3 * added:.3g} mm"
        click.echo(
            f"  adapted R of {group}: up to {amount} added (1-sigma, "
            f"{100 * info['fraction_adapted']:.0f} % of the steps, from t = "
            f"{info['first_adapted_s']:.2f} s)"
        )
    for joint, units in (adaptation.get("vector_range") or {}).get("steps_at_bound", {}).items():
        for unit, steps in units.items():
            if steps:
                click.echo(f"  u {joint}.{unit} held at its plausible range for {steps} steps")
    vector_errors = s.get("joint_vector_errors")
    if vector_errors:
        click.echo(
            f"  sum |u error| against {s.get('vector_errors_measured_against', 'known vectors')}: "
            f"{vector_errors['initial_sum_m']:.4f} -> "
            f"{vector_errors['final_sum_m']:.4f} m "
            f"(without along-axis {vector_errors['final_sum_observable_m']:.4f} m)"
        )


def _write_failure(
    folder: Path,
    mechanism: Any,
    label: str,
    settings: Any,
    message: str,
    inputs: Any,
    force: bool,
) -> None:
    from imucal.estimation.evaluation import inputs_summary
    from imucal.estimation.inputs import settings_to_dict
    from imucal.io.states import SUMMARY_SCHEMA
    from imucal.io.yamlfile import write_yaml

    # a refused run claims no result: no vectors, biases, errors or NIS, only the reason
    write_yaml(
        folder / "summary.yaml",
        {
            "schema": SUMMARY_SCHEMA,
            "filter": label,
            "status": "refused",
            "message": message,
            "reason": message,
            "time_s": 0.0,
            "steps_run": 0,
            "settings": settings_to_dict(settings),
            "inputs": inputs_summary(mechanism, inputs, true_vectors_given=False),
        },
        force=force,
        header="imucal estimate: refused before its first step; no estimates (see reason)",
    )


def _write_plots(
    folder: Path, mechanism: Any, outcomes: dict[str, RunEvaluation], *, force: bool
) -> None:
    from imucal.plots import estimate as figures

    made = figures.run_figures(mechanism, outcomes)
    for name, figure in made.items():
        figures.save_figure(figure, folder / name, force=force)
    progress(f"wrote {len(made)} figures to {folder}")


def _write_comparison(path: Path, outcomes: dict[str, RunEvaluation], *, force: bool) -> None:
    from imucal.io.yamlfile import write_yaml

    rows: list[tuple[str, list[float | None]]] = []
    labels = list(outcomes)

    def row(name: str, pick: Any) -> None:
        values: list[float | None] = []
        for label in labels:
            try:
                values.append(float(pick(outcomes[label].summary)))
            except (KeyError, TypeError):
                values.append(None)
        rows.append((name, values))

    first = outcomes[labels[0]].summary
    for joint in first.get("reference_errors", {}):
        row(
            f"{joint} angle RMS [deg]", lambda s, j=joint: s["reference_errors"][j]["angle_rms_deg"]
        )
    for unit in first.get("reference_unit_errors", {}):
        row(
            f"{unit} position RMS [m]",
            lambda s, u=unit: s["reference_unit_errors"][u]["position_rms_m"],
        )
        row(
            f"{unit} position RMS across axis [m]",
            lambda s, u=unit: s["reference_unit_errors"][u]["position_rms_across_axis_m"],
        )
        row(
            f"{unit} velocity RMS [m/s]",
            lambda s, u=unit: s["reference_unit_errors"][u]["velocity_rms_m_s"],
        )
    for body in first.get("reference_body_errors", {}):
        row(
            f"{body} orientation RMS [deg]",
            lambda s, b=body: s["reference_body_errors"][b]["orientation_rms_deg"],
        )
    if "joint_vector_errors" in first:
        row("sum |u error| final [m]", lambda s: s["joint_vector_errors"]["final_sum_m"])
        row(
            "sum |u error| final, without along-axis [m]",
            lambda s: s["joint_vector_errors"]["final_sum_observable_m"],
        )
    row("NIS mean per dof", lambda s: s["nis"]["mean_per_dof"])
    row("run time [s]", lambda s: s["run"]["runtime_s"])
    data = {
        "schema": "imucal.estimate-comparison/1",
        "filters": {label: {"folder": label.lower()} for label in labels},
        "table": {name: dict(zip(labels, values, strict=True)) for name, values in rows},
    }
    write_yaml(path, data, force=force)
    width = max(len(name) for name, _ in rows)
    click.echo(f"{'':{width}}  " + "  ".join(f"{label:>12}" for label in labels))
    for name, values in rows:
        cells = "  ".join(f"{'-':>12}" if v is None else f"{v:12.6g}" for v in values)
        click.echo(f"{name:{width}}  {cells}")
    progress(f"wrote {path}")

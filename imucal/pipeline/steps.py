"""The steps of a pipeline folder (allan per unit, align, estimate) and the work of each:
the same library calls as the single commands."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from imucal.io.yamlfile import write_yaml
from imucal.pipeline.layout import PipelineLayout
from imucal.pipeline.model import DEFAULT_SETTINGS, PipelineSettings, Progress
from imucal.pipeline.outputs import _Outputs
from imucal.progress import TenthsProgress

if TYPE_CHECKING:
    from imucal.batch import AnalysisJob, JobOutcome, TimedAnalysis


@dataclass
class _Step:
    """One step: its input files (found when its turn comes), settings and work.

    ``seconds_elsewhere`` is the time of its work done before its turn on a worker
    process (``--jobs``), counted in its time.
    """

    name: str
    inputs: Callable[[], dict[str, Path]]
    parameters: dict[str, Any]
    run: Callable[[_Outputs], tuple[list[Path], list[str]]]
    seconds_elsewhere: Callable[[], float] = field(default=lambda: 0.0)


def allan_job(unit: str, log_path: Path, settings: PipelineSettings) -> AnalysisJob:
    """The allan step's work for one unit, as ``imucal allan`` does it (its defaults)."""
    from imucal.batch import AnalysisJob

    taus: Any = list(settings.taus) if isinstance(settings.taus, tuple) else settings.taus
    return AnalysisJob(log_path, unit=unit, taus=taus)


def _allan_step(
    unit: str,
    log_path: Path,
    out_dir: Path,
    settings: PipelineSettings,
    progress: Progress,
    prefetched: dict[str, JobOutcome[TimedAnalysis]],
) -> Callable[[_Outputs], tuple[list[Path], list[str]]]:
    def run(outputs: _Outputs) -> tuple[list[Path], list[str]]:
        from imucal.batch import analyse_file
        from imucal.noise.files import noise_file_header, write_noise

        done = prefetched.get(unit)
        if done is None:
            progress(f"allan {unit}: reading {log_path} ...")
            analysis = analyse_file(allan_job(unit, log_path, settings), progress)
        elif done.error is not None:
            raise done.error
        else:
            assert done.value is not None
            analysis = done.value.analysis
        yaml_path = out_dir / "noise" / f"{unit}.yaml"
        targets = [yaml_path]
        figure = None
        if settings.figures:
            from imucal.plots.allan import allan_figure

            figure = allan_figure(analysis)
            targets.append(out_dir / "noise" / f"{unit}.png")
        flags = outputs.plan(targets)
        # Same file as ``imucal allan`` writes (commands/allan.py composes the same calls).
        write_noise(
            yaml_path,
            analysis.noise,
            extras=analysis.extras(),
            header=noise_file_header("imucal pipeline (allan)"),
            force=flags[yaml_path],
        )
        if figure is not None:
            from imucal.plots.calibration import save_figure

            save_figure(figure, targets[1], force=flags[targets[1]])
        return targets, list(analysis.notes)

    return run


def _align_step(
    layout: PipelineLayout, out_dir: Path, settings: PipelineSettings, progress: Progress
) -> Callable[[_Outputs], tuple[list[Path], list[str]]]:
    def run(outputs: _Outputs) -> tuple[list[Path], list[str]]:

        from imucal.batch import BodyCalibrationJob, calibrate_bodies
        from imucal.calibration.files import write_calibration
        from imucal.calibration.procedure import poor_fits
        from imucal.errors import CalibrationError

        paths = {u: p for body_logs in layout.multipos.values() for u, p in body_logs.items()}
        bodies = {body: list(units) for body, units in layout.multipos.items()}
        # each body read (a log that contradicts its units stops here) and calibrated,
        # as imucal align does
        batch = [
            BodyCalibrationJob(body, tuple(logs.values()), tuple(logs), settings.align)
            for body, logs in layout.multipos.items()
        ]
        result = calibrate_bodies(
            batch, list(paths), progress=lambda line: progress(f"align: {line}")
        ).result
        poor = poor_fits(result)
        if poor:
            raise CalibrationError("the calibration does not describe the data: " + "; ".join(poor))
        calibration = result.written_file(
            paths, settings.align, bodies=bodies, warnings=result.warnings
        )
        yaml_path = out_dir / "calibration.yaml"
        figures = {}
        if settings.figures:
            from imucal.plots.calibration import calibration_figures

            figures = {
                out_dir / "calibration" / n: f for n, f in calibration_figures(result).items()
            }
        flags = outputs.plan([yaml_path, *figures])
        write_calibration(yaml_path, calibration, force=flags[yaml_path])
        if figures:
            from imucal.plots.calibration import save_figure

            for path, figure in figures.items():
                save_figure(figure, path, force=flags[path])
        return [yaml_path, *figures], list(result.warnings)

    return run


def _estimate_mechanism(
    layout: PipelineLayout, noise_files: dict[str, Path], calibration: Path | None
) -> Any:
    from imucal.kinematics.mechanism import load_sketch

    assert layout.mechanism is not None
    mechanism = load_sketch(layout.mechanism)  # complete, or a sketch for identify
    if layout.static_logs:
        units = set(mechanism.units())
        mechanism = replace(
            mechanism,
            noise=None,
            noise_files={u: p for u, p in noise_files.items() if u in units},
        )
    if calibration is not None:
        mechanism = replace(mechanism, calibration=calibration)
    return mechanism


def _estimate_inputs(mechanism: Any, layout: PipelineLayout) -> dict[str, Path]:
    """The files the estimate depends on (label-free: unit/role -> path)."""
    files: dict[str, Path] = {"mechanism": mechanism.source}
    for unit, path in mechanism.logs.items():
        files[f"log {unit}"] = path
    if mechanism.reference is not None:
        files["reference"] = mechanism.reference
    if mechanism.calibration is not None:
        files["calibration"] = mechanism.calibration
    for unit, path in mechanism.noise_files.items():
        files[f"noise {unit}"] = path
    if mechanism.noise is not None:
        noise = Path(mechanism.noise)
        if noise.is_dir():
            for path in sorted(noise.glob("*.yaml")):
                files[f"noise {path.name}"] = path
        else:
            files["noise"] = noise
    if layout.true_vectors is not None:
        files["true vectors"] = layout.true_vectors
    from imucal.io.reference import find_truth_csv

    folders = {Path(mechanism.source).parent}
    if layout.true_vectors is not None:
        folders.add(layout.true_vectors.parent)
    for folder in sorted(folders):  # errors are measured against a simulation's truth
        truth_csv = find_truth_csv(folder)
        if truth_csv is not None:
            files[f"simulation truth {len(files)}"] = truth_csv
    return files


def _estimate_step(
    layout: PipelineLayout,
    out_dir: Path,
    load: Callable[[], Any],
    settings: PipelineSettings,
    progress: Progress,
) -> Callable[[_Outputs], tuple[list[Path], list[str]]]:
    def run(outputs: _Outputs) -> tuple[list[Path], list[str]]:
        mechanism = load()
        from imucal.estimation.evaluation import evaluate_run, find_simulation_truth
        from imucal.estimation.inputs import filter_settings, load_inputs, read_true_vectors
        from imucal.estimation.run import COMPILING_NOTICE, compiled_loop_cached, run_filter
        from imucal.io.reference import read_reference
        from imucal.io.states import write_states, write_summary
        from imucal.kinematics.mechanism import missing_geometry

        identified: dict[str, Any] | None = None
        if missing_geometry(mechanism):  # a sketch: identify its axes and vectors first
            from imucal.identify.run import complete_mechanism

            progress("estimate: the mechanism lacks axes or vectors; identify ...")
            mechanism, identified, _ = complete_mechanism(
                mechanism, out_dir / "estimate", time_tolerance_ns=settings.time_tolerance_ns
            )
        filter_cfg = filter_settings(mechanism.filter, {}, path=mechanism.source)
        truth = None if layout.true_vectors is None else read_true_vectors(layout.true_vectors)
        progress(f"estimate: reading {len(mechanism.logs)} logs ...")
        inputs = load_inputs(mechanism, time_tolerance_ns=settings.time_tolerance_ns)
        reference = None if mechanism.reference is None else read_reference(mechanism.reference)
        label = "KF1" if filter_cfg.estimate_vectors else "KF2"
        progress(f"estimate: {label}, {inputs.t_ns.size} steps ...")
        if not compiled_loop_cached():
            progress(f"estimate: {COMPILING_NOTICE}")
        result = run_filter(
            mechanism,
            inputs.units,
            inputs.t_ns,
            filter_cfg,
            progress=TenthsProgress(progress, "estimate"),
        )
        evaluation = evaluate_run(
            mechanism,
            result,
            inputs,
            label=label,
            settings=filter_cfg,
            reference=reference,
            true_vectors_m=truth,
            truth=find_simulation_truth(mechanism, layout.true_vectors),
            time_tolerance_ns=settings.time_tolerance_ns,
        )
        notes: list[str] = list(inputs.notes)
        folder = out_dir / "estimate"
        figures: dict[Path, Any] = {}
        if settings.figures:
            from imucal.plots.estimate import run_figures

            figures = {
                folder / "plots" / name: figure
                for name, figure in run_figures(mechanism, {label: evaluation}).items()
            }
        states_path, summary_path = folder / "states.csv", folder / "summary.yaml"
        extra = [] if identified is None else [mechanism.source]
        flags = outputs.plan([*extra, states_path, *figures, summary_path])
        if identified is not None:
            write_yaml(mechanism.source, identified, force=flags[mechanism.source])
        write_states(states_path, mechanism, result, force=flags[states_path])
        if figures:
            from imucal.plots.estimate import save_figure

            for path, figure in figures.items():
                save_figure(figure, path, force=flags[path])
        write_summary(summary_path, evaluation.summary, force=flags[summary_path])
        return [*extra, states_path, summary_path, *figures], notes

    return run


def plan_steps(
    layout: PipelineLayout,
    out_dir: Path,
    settings: PipelineSettings = DEFAULT_SETTINGS,
    *,
    progress: Progress | None = None,
    prefetched: dict[str, JobOutcome[TimedAnalysis]] | None = None,
) -> list[_Step]:
    """The steps of a pipeline folder in order (allan per unit, align, estimate).

    ``prefetched``: unit -> its allan analysis (or the error) done before the step's
    turn (``--jobs``, filled in by the caller before the steps run); a unit not in it
    is analysed when its step runs.
    """
    ahead: dict[str, JobOutcome[TimedAnalysis]] = {} if prefetched is None else prefetched
    say: Progress = progress if progress is not None else (lambda _msg: None)
    steps: list[_Step] = []
    noise_files: dict[str, Path] = {}
    allan_parameters = {"taus": settings.taus, "figures": settings.figures}
    for unit, path in layout.static_logs.items():
        steps.append(
            _Step(
                name=f"allan:{unit}",
                inputs=_fixed({"log": path}),
                parameters=allan_parameters,
                run=_allan_step(unit, path, out_dir, settings, say, ahead),
                seconds_elsewhere=_seconds_elsewhere(ahead, unit),
            )
        )
        noise_files[unit] = out_dir / "noise" / f"{unit}.yaml"
    calibration = None
    if layout.multipos:
        steps.append(
            _Step(
                name="align",
                inputs=lambda: {
                    f"log {unit}": p
                    for logs in layout.multipos.values()
                    for unit, p in logs.items()
                },
                parameters={
                    "align": asdict(settings.align),
                    "bodies": {b: list(u) for b, u in layout.multipos.items()},
                    "figures": settings.figures,
                },
                run=_align_step(layout, out_dir, settings, say),
            )
        )
        calibration = out_dir / "calibration.yaml"
    if layout.mechanism is not None:
        # The mechanism is read when the step's turn comes (a bad file fails this step),
        # and its input files (some are outputs of the steps above) are hashed then.
        cache: dict[str, Any] = {}

        def load() -> Any:
            if "mechanism" not in cache:
                cache["mechanism"] = _estimate_mechanism(layout, noise_files, calibration)
            return cache["mechanism"]

        steps.append(
            _Step(
                name="estimate",
                inputs=lambda: _estimate_inputs(load(), layout),
                parameters={
                    "time_tolerance_ns": settings.time_tolerance_ns,
                    "figures": settings.figures,
                },
                run=_estimate_step(layout, out_dir, load, settings, say),
            )
        )
    return steps


def _seconds_elsewhere(
    ahead: dict[str, JobOutcome[TimedAnalysis]], unit: str
) -> Callable[[], float]:
    """The time of ``unit``'s analysis on a worker, once it is done (0 if it was not)."""

    def seconds() -> float:
        done = ahead.get(unit)
        return 0.0 if done is None or done.value is None else done.value.seconds

    return seconds


def _fixed(files: dict[str, Path]) -> Callable[[], dict[str, Path]]:
    return lambda: files

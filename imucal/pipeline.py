"""The lab workflow end to end: ``allan`` on static logs, ``align``, ``estimate``, a report.

A pipeline folder (``DIR``, by default the bundled ``sample_logs/``) holds::

    DIR/static/<unit>.(csv|csv.gz|parquet)            -> allan: OUT/noise/<unit>.yaml, .png
    DIR/multipos/<body>/<unit>.(csv|csv.gz|parquet)   -> align: OUT/calibration.yaml,
                                                         OUT/calibration/*.png
    DIR/mechanism/mechanism.yaml (+ its logs, reference) -> estimate: OUT/estimate/
    DIR/mechanism/truth.yaml (optional: true joint vectors, for the u errors)

Other files in these folders (``*.truth.yaml``, ``truth.yaml``, notes) are ignored. Each
folder is optional, but there must be something to run: ``estimate`` needs the
mechanism; it uses the noise files that ``allan`` has just written (units without one
take the mechanism's own noise defaults) and the calibration that ``align`` has just
written, in place of the files the mechanism names; without ``static/`` or
``multipos/`` the mechanism's own ``noise:`` and ``calibration:`` stay in force.

The multi-position logs of one body folder are one body of ``align``, its units in
file-stem order (the first is the reference unit m of A_mn).

Every run writes ``OUT/manifest.yaml`` (``imucal.pipeline/1``): per step the SHA-256 of
every input file and of the settings, and of every output written. A step whose inputs
and outputs are unchanged since its last successful run is skipped; ``force`` redoes
everything. A step that fails stops the pipeline: the outputs of the earlier steps are
left as written, the manifest records the failure, the report says which step failed
and why, and :class:`PipelineError` is raised. Outputs that the pipeline did not write
itself (or that changed since) are not overwritten unless ``force`` is given.

Nothing here parses command-line options; ``commands/pipeline.py`` is the thin layer.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from imucal import __version__
from imucal.calibration.procedure import AlignSettings
from imucal.errors import ImucalError, InputError, OutputExistsError, SchemaError
from imucal.io.atomic import check_folder_writable, output_lock
from imucal.io.yamlfile import read_yaml, write_yaml
from imucal.names import check_name, is_valid_name, short_repr, unit_from_log_path

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[str], None]

SCHEMA = "imucal.pipeline/1"
MANIFEST_NAME = "manifest.yaml"
REPORT_NAME = "report.html"
LOG_SUFFIXES = (".csv.gz", ".csv", ".parquet")
"""File endings of the logs the pipeline picks up (SPEC §1)."""

StepStatus = Literal["ran", "skipped", "failed", "not run"]


class PipelineError(ImucalError):
    """A step of the pipeline failed; ``step`` names it, ``cause`` is the original error.

    The outputs of the steps before it are intact.
    """

    def __init__(self, step: str, cause: BaseException) -> None:
        self.step = step
        self.cause = cause
        self.steps: list[StepOutcome] = []
        self.manifest: Path | None = None
        self.report: Path | None = None
        super().__init__(
            f"pipeline step '{step}' failed: {cause}\n"
            "(the outputs of the earlier steps are intact; the manifest and the report "
            "record the failure)"
        )


# ------------------------------------------------------------------------------ layout


@dataclass(frozen=True)
class PipelineLayout:
    """What a pipeline folder holds.

    Attributes
    ----------
    root
        The folder.
    static_logs
        Unit -> static log (``root/static``), sorted by unit name.
    multipos
        Body -> unit -> multi-position log (``root/multipos/<body>``), bodies sorted by
        name, units in file-stem order.
    mechanism
        ``root/mechanism/mechanism.yaml``, or ``None``.
    true_vectors
        ``root/mechanism/truth.yaml`` when present (known joint vectors u), or ``None``.
    """

    root: Path
    static_logs: dict[str, Path]
    multipos: dict[str, dict[str, Path]]
    mechanism: Path | None
    true_vectors: Path | None


def _is_log(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(LOG_SUFFIXES)


def _logs_in(folder: Path) -> dict[str, Path]:
    logs: dict[str, Path] = {}
    for path in sorted(p for p in folder.iterdir() if _is_log(p)):
        unit = unit_from_log_path(path)
        if unit in logs:
            raise InputError(
                f"two logs for unit {unit!r}: {logs[unit].name} and {path.name}; keep one",
                path=folder,
            )
        logs[unit] = path
    return dict(sorted(logs.items()))


def find_layout(root: Path) -> PipelineLayout:
    """Inspect a pipeline folder (see the module docstring for the layout).

    Raises
    ------
    InputError
        ``root`` is not a folder, a section folder holds no logs (or two logs of one
        unit), or there is nothing to run.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("not a folder (expected static/, multipos/, mechanism/)", path=root)
    static: dict[str, Path] = {}
    if (root / "static").is_dir():
        static = _logs_in(root / "static")
        if not static:
            raise InputError(
                f"no logs ({', '.join('*' + s for s in LOG_SUFFIXES)}) for allan",
                path=root / "static",
            )
    multipos: dict[str, dict[str, Path]] = {}
    if (root / "multipos").is_dir():
        for folder in sorted(p for p in (root / "multipos").iterdir() if p.is_dir()):
            check_name(folder.name, "body", path=folder)
            logs = _logs_in(folder)
            if not logs:
                raise InputError("no logs for align in this body folder", path=folder)
            multipos[folder.name] = logs
        loose = [p.name for p in (root / "multipos").iterdir() if _is_log(p)]
        if loose:
            raise InputError(
                f"logs directly in multipos/ ({', '.join(sorted(loose))}): put each body's "
                "logs in multipos/<body>/",
                path=root / "multipos",
            )
        if not multipos:
            raise InputError("no body folders (multipos/<body>/<unit>.csv)", path=root / "multipos")
    units = [u for logs in multipos.values() for u in logs]
    for unit in set(units):
        if units.count(unit) > 1:
            raise InputError(f"unit {unit!r} is in two body folders", path=root / "multipos")
    mechanism = root / "mechanism" / "mechanism.yaml"
    truth = root / "mechanism" / "truth.yaml"
    has_mechanism = mechanism.is_file()
    if not (static or multipos or has_mechanism):
        raise InputError(
            "nothing to run: expected static/<unit>.csv, multipos/<body>/<unit>.csv or "
            "mechanism/mechanism.yaml",
            path=root,
        )
    return PipelineLayout(
        root=root,
        static_logs=static,
        multipos=multipos,
        mechanism=mechanism if has_mechanism else None,
        true_vectors=truth if has_mechanism and truth.is_file() else None,
    )


# ------------------------------------------------------------------------------ settings


@dataclass(frozen=True)
class PipelineSettings:
    """Options of the steps (their defaults are those of the single commands).

    Attributes
    ----------
    taus
        Allan averaging times (``"octave"``, ``"decade"``, ``"dense"`` or seconds).
    align
        Options of the calibration.
    time_tolerance_ns
        Largest accepted timestamp difference between the mechanism's logs, ns.
    figures
        Write the figures (PNG) of every step.
    """

    taus: str | tuple[float, ...] = "octave"
    align: AlignSettings = field(default_factory=AlignSettings)
    time_tolerance_ns: int = 0
    figures: bool = True


def _parameters_digest(step: str, values: Mapping[str, Any]) -> str:
    text = json.dumps({"step": step, "imucal": __version__, **values}, sort_keys=True, default=str)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: Path) -> str:
    """``"sha256:<hex>"`` of a file's content.

    Raises
    ------
    InputError
        The file does not exist or cannot be read.
    """
    if Path(path).exists() and not Path(path).is_file():
        raise InputError("not a regular file (a device or pipe cannot be an input)", path=path)
    try:
        with Path(path).open("rb") as handle:
            return "sha256:" + hashlib.file_digest(handle, "sha256").hexdigest()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from exc


# ------------------------------------------------------------------------------ results


@dataclass(frozen=True)
class StepOutcome:
    """What happened to one step in this run.

    Attributes
    ----------
    name
        ``allan:<unit>``, ``align``, ``estimate`` or ``report``.
    status
        ``ran``, ``skipped`` (inputs and outputs unchanged), ``failed`` or ``not run``
        (an earlier step failed).
    outputs
        The step's files (relative to the output folder), written now or before.
    seconds
        Wall time of this run of the step, s (0 when skipped).
    notes
        Warnings and notes of the step (from its last run when skipped).
    message
        Why it failed, or ``None``.
    """

    name: str
    status: StepStatus
    outputs: list[str]
    seconds: float
    notes: list[str] = field(default_factory=list)
    message: str | None = None


@dataclass(frozen=True)
class PipelineResult:
    """Result of :func:`run_pipeline` (when no step failed)."""

    out_dir: Path
    layout: PipelineLayout
    steps: list[StepOutcome]
    manifest: Path
    report: Path

    def status_of(self, step: str) -> StepStatus:
        """The status of the step named ``step``."""
        for outcome in self.steps:
            if outcome.name == step:
                return outcome.status
        raise KeyError(step)


# ------------------------------------------------------------------------------ manifest


def read_manifest(path: Path) -> dict[str, Any]:
    """The ``steps`` mapping of an ``imucal.pipeline/1`` manifest ({} when absent).

    Every record is type-checked (see :func:`validate_manifest`).

    Raises
    ------
    SchemaError
        The file exists but is not a valid pipeline manifest (the key path is named).
    """
    if not Path(path).exists():
        return {}
    return validate_manifest(read_yaml(path, schema=SCHEMA), Path(path))["steps"]


_DIGEST_LENGTH = len("sha256:") + 64


def _safe_relative(rel: object) -> bool:
    """Whether ``rel`` is a relative path of names (no ``..``, no absolute path)."""
    if not isinstance(rel, str) or not rel or rel.startswith("/") or "\\" in rel:
        return False
    return all(is_valid_name(part) for part in rel.split("/"))


def _is_digest(value: object) -> bool:
    return (
        isinstance(value, str)
        and len(value) == _DIGEST_LENGTH
        and value.startswith("sha256:")
        and all(c in "0123456789abcdef" for c in value[7:])
    )


def validate_manifest(data: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """Type-check a manifest's mapping: ``steps`` -> step name -> record with ``status``
    (text), ``outputs`` (relative path of names -> ``sha256:<hex>``), ``inputs`` (label ->
    digest), ``notes`` (texts); ``output_dir`` text.

    Returns
    -------
    dict
        ``data`` with ``steps`` ({} when absent).

    Raises
    ------
    SchemaError
        The first value of a wrong type, naming its key path.
    """
    out = dict(data)
    steps = data.get("steps") or {}
    if not isinstance(steps, dict):
        raise SchemaError("expected a mapping of steps", path=path, key="steps")
    for key in ("output_dir", "input_dir", "status"):
        if key in data and not isinstance(data[key], str):
            raise SchemaError(f"expected text, got {short_repr(data[key])}", path=path, key=key)
    for name, record in steps.items():
        where = f"steps.{name}"
        if not isinstance(name, str) or not isinstance(record, dict):
            raise SchemaError("expected a mapping", path=path, key=where)
        if not isinstance(record.get("status"), str):
            raise SchemaError("expected text", path=path, key=f"{where}.status")
        for section in ("outputs", "inputs"):
            entries = record.get(section) or {}
            if not isinstance(entries, dict):
                raise SchemaError("expected a mapping", path=path, key=f"{where}.{section}")
            for rel, digest in entries.items():
                if section == "outputs" and not _safe_relative(rel):
                    raise SchemaError(
                        f"{short_repr(rel)} is not a path inside the output folder",
                        path=path,
                        key=f"{where}.outputs",
                    )
                if not isinstance(rel, str) or not _is_digest(digest):
                    raise SchemaError(
                        f"expected sha256:<64 hex digits>, got {short_repr(digest)}",
                        path=path,
                        key=f"{where}.{section}.{short_repr(rel)}",
                    )
        notes = record.get("notes") or []
        if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
            raise SchemaError("expected a list of texts", path=path, key=f"{where}.notes")
    out["steps"] = steps
    return out


class _Outputs:
    """Where a step may write: its own earlier outputs, new files, anything with force."""

    def __init__(self, out_dir: Path, owned: Mapping[str, str], force: bool) -> None:
        self.out_dir = out_dir
        self.owned = owned
        self.force = force

    def rel(self, path: Path) -> str:
        return path.relative_to(self.out_dir).as_posix()

    def may_overwrite(self, path: Path) -> bool:
        """Check ``path`` can be written; True when it exists and may be replaced."""
        if not path.exists():
            return False
        if self.force:
            return True
        recorded = self.owned.get(self.rel(path))
        if recorded is not None and file_digest(path) == recorded:
            return True
        why = "changed since the pipeline wrote it" if recorded else "not written by the pipeline"
        raise OutputExistsError(f"{path}: exists already ({why}); use --force to overwrite")

    def plan(self, paths: list[Path]) -> dict[Path, bool]:
        """Check every target before anything is written: path -> force flag to use."""
        return {p: self.may_overwrite(p) for p in paths}


@dataclass
class _Step:
    """One step: its input files (found when its turn comes), settings and work."""

    name: str
    inputs: Callable[[], dict[str, Path]]
    parameters: dict[str, Any]
    run: Callable[[_Outputs], tuple[list[Path], list[str]]]


# ------------------------------------------------------------------------------ steps


def _label(path: Path, root: Path, out_dir: Path) -> str:
    for base, prefix in ((out_dir, "OUT/"), (root, "")):
        try:
            return prefix + Path(path).resolve().relative_to(base.resolve()).as_posix()
        except ValueError:
            continue
    return str(Path(path).resolve())


def _allan_step(
    unit: str, log_path: Path, out_dir: Path, settings: PipelineSettings, progress: Progress
) -> Callable[[_Outputs], tuple[list[Path], list[str]]]:
    def run(outputs: _Outputs) -> tuple[list[Path], list[str]]:
        from imucal.io.readers import read_log
        from imucal.noise.analysis import analyse_log
        from imucal.noise.files import noise_file_header, write_noise

        progress(f"allan {unit}: reading {log_path} ...")
        log = read_log(log_path, unit=unit)
        from imucal.io.validation import require_plausible_units

        require_plausible_units(log)  # values that contradict their units: stop here
        taus: Any = list(settings.taus) if isinstance(settings.taus, tuple) else settings.taus
        analysis = analyse_log(log, taus=taus, progress=progress)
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

        from imucal.calibration.files import write_calibration
        from imucal.calibration.procedure import calibrate
        from imucal.io.readers import read_log

        logs = {}
        paths: dict[str, Path] = {}
        for body_logs in layout.multipos.values():
            for unit, path in body_logs.items():
                progress(f"align: reading {path} ...")
                logs[unit] = read_log(path, unit=unit)
                paths[unit] = path
        bodies = {body: list(units) for body, units in layout.multipos.items()}
        named = ", ".join(f"{body}={','.join(units)}" for body, units in bodies.items())
        progress(f"align: calibrating {named} ...")
        from imucal.calibration.procedure import poor_fits
        from imucal.errors import CalibrationError
        from imucal.io.validation import require_plausible_units

        for log in logs.values():
            require_plausible_units(log)
        result = calibrate(logs, bodies, settings.align)
        poor = poor_fits(result)
        if poor:
            raise CalibrationError("the calibration does not describe the data: " + "; ".join(poor))
        calibration = result.to_calibration_file()
        calibration.extra.update(result.provenance(paths, settings.align, bodies))
        if result.warnings:
            calibration.extra["warnings"] = list(result.warnings)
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


class _FilterProgress:
    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.next = 0.1

    def __call__(self, fraction: float) -> None:
        if fraction + 1e-12 >= self.next:
            self.progress(f"estimate: {100 * min(fraction, 1.0):.0f} %")
            while self.next <= fraction + 1e-12:
                self.next += 0.1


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
            mechanism, inputs.units, inputs.t_ns, filter_cfg, progress=_FilterProgress(progress)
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


def default_sample_dir() -> Path:
    """The bundled ``sample_logs/`` folder (beside the ``imucal`` package)."""
    return Path(__file__).resolve().parent.parent / "sample_logs"


def plan_steps(
    layout: PipelineLayout,
    out_dir: Path,
    settings: PipelineSettings = PipelineSettings(),
    *,
    progress: Progress | None = None,
) -> list[_Step]:
    """The steps of a pipeline folder in order (allan per unit, align, estimate)."""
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
                run=_allan_step(unit, path, out_dir, settings, say),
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


def _fixed(files: dict[str, Path]) -> Callable[[], dict[str, Path]]:
    return lambda: files


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _write_manifest(
    path: Path, layout: PipelineLayout, out_dir: Path, records: Mapping[str, Any], status: str
) -> None:
    data = {
        "schema": SCHEMA,
        "imucal_version": __version__,
        "input_dir": str(layout.root.resolve()),
        "output_dir": str(out_dir.resolve()),
        "status": status,
        "steps": dict(records),
    }
    write_yaml(
        path,
        data,
        force=True,
        header="Written by imucal pipeline: per step the SHA-256 of its inputs (paths "
        "relative to input_dir;\nOUT/ = output_dir) and of its outputs (relative to "
        "output_dir). A step is redone when any of them changes.",
    )


def run_pipeline(
    root: Path | None,
    out_dir: Path,
    *,
    settings: PipelineSettings = PipelineSettings(),
    force: bool = False,
    report: bool = True,
    progress: Progress | None = None,
) -> PipelineResult:
    """Run allan, align and estimate on a pipeline folder and write the report.

    Parameters
    ----------
    root
        The pipeline folder (layout in the module docstring); ``None``: the bundled
        ``sample_logs/``.
    out_dir
        Output folder (created if needed): ``noise/``, ``calibration.yaml``,
        ``calibration/``, ``estimate/``, ``report.html``, ``manifest.yaml``.
    settings
        Options of the steps.
    force
        Redo every step and overwrite outputs that the pipeline did not write.
    report
        Write ``report.html``.
    progress
        Called with progress lines (the command prints them on stderr).

    Returns
    -------
    PipelineResult

    Raises
    ------
    InputError
        The folder's layout is wrong (before anything runs).
    PipelineError
        A step failed (its cause attached); the earlier steps' outputs are intact.
    """
    say: Progress = progress if progress is not None else (lambda _msg: None)
    root = default_sample_dir() if root is None else Path(root)
    out_dir = Path(out_dir)
    layout = find_layout(root)
    check_folder_writable(out_dir)
    _check_folders(root, out_dir)
    with output_lock(out_dir):
        return _run_locked(layout, root, out_dir, settings, force, report, say)


def _run_locked(
    layout: PipelineLayout,
    root: Path,
    out_dir: Path,
    settings: PipelineSettings,
    force: bool,
    report: bool,
    say: Progress,
) -> PipelineResult:
    manifest_path = out_dir / MANIFEST_NAME
    previous = _previous_records(manifest_path, out_dir, force, say)
    owned = {
        rel: digest
        for record in previous.values()
        if isinstance(record, dict)
        for rel, digest in (record.get("outputs") or {}).items()
    }
    outputs = _Outputs(out_dir, owned, force)
    steps = plan_steps(layout, out_dir, settings, progress=say)
    stale = sorted(set(previous) - {s.name for s in steps} - {"report"})
    for name in stale:
        say(f"note: step {name} is no longer part of {root}; its files are left as they are")
    records: dict[str, Any] = {s.name: previous[s.name] for s in steps if s.name in previous}
    outcomes: list[StepOutcome] = []
    failure: PipelineError | None = None
    for step in steps:
        if failure is not None:
            outcomes.append(StepOutcome(step.name, "not run", [], 0.0))
            continue
        started = time.perf_counter()
        old = previous.get(step.name) if isinstance(previous.get(step.name), dict) else None
        try:
            digests = {_label(p, root, out_dir): file_digest(p) for p in step.inputs().values()}
            digests["parameters"] = _parameters_digest(step.name, step.parameters)
            if not force and old is not None and _unchanged(old, digests, out_dir):
                say(f"{step.name}: inputs unchanged, skipped")
                outcomes.append(
                    StepOutcome(
                        step.name,
                        "skipped",
                        list(old.get("outputs") or {}),
                        0.0,
                        notes=list(old.get("notes") or []),
                    )
                )
                continue
            say(f"{step.name}: running ...")
            written, notes = step.run(outputs)
        except (ImucalError, OSError) as exc:
            seconds = time.perf_counter() - started
            failure = PipelineError(step.name, exc)
            records[step.name] = {
                "status": "failed",
                "finished_utc": _now(),
                "seconds": round(seconds, 3),
                "message": str(exc),
                # files of an earlier successful run stay the pipeline's own
                "outputs": dict((old or {}).get("outputs") or {}),
            }
            outcomes.append(StepOutcome(step.name, "failed", [], seconds, message=str(exc)))
            say(f"{step.name}: FAILED: {exc}")
            _write_manifest(manifest_path, layout, out_dir, records, "failed")
            continue
        seconds = time.perf_counter() - started
        rels = [outputs.rel(p) for p in written]
        records[step.name] = {
            "status": "done",
            "finished_utc": _now(),
            "seconds": round(seconds, 3),
            "inputs": digests,
            "outputs": {rel: file_digest(out_dir / rel) for rel in rels},
            "notes": list(notes),
        }
        outcomes.append(StepOutcome(step.name, "ran", rels, seconds, notes=list(notes)))
        say(f"{step.name}: done in {seconds:.1f} s")
        _write_manifest(manifest_path, layout, out_dir, records, "running")
    status = "failed" if failure is not None else "complete"
    report_path = out_dir / REPORT_NAME
    if report:
        from imucal.report import write_report

        try:
            outputs.plan([report_path])
            # the report reads what is in the folder: files of this run and the
            # pipeline's own are trusted, anything else is validated like an input
            _check_foreign(out_dir, _owned_now(records))
            write_report(report_path, out_dir, layout=layout, steps=outcomes, force=True)
            records["report"] = {
                "status": "done",
                "finished_utc": _now(),
                "outputs": {REPORT_NAME: file_digest(report_path)},
            }
            say(f"wrote {report_path}")
        except (ImucalError, OSError) as exc:
            if failure is None:
                failure = PipelineError("report", exc)
                status = "failed"
            say(f"report: FAILED: {exc}")
    _write_manifest(manifest_path, layout, out_dir, records, status)
    if failure is not None:
        failure.steps = outcomes
        failure.manifest = manifest_path
        failure.report = report_path if report else None
        raise failure
    return PipelineResult(
        out_dir=out_dir, layout=layout, steps=outcomes, manifest=manifest_path, report=report_path
    )


def _check_folders(root: Path, out_dir: Path) -> None:
    """Refuse an output folder that is the input folder or inside its sections, and an
    input folder inside the output's own subfolders."""
    r, o = root.resolve(), out_dir.resolve()
    if o == r:
        raise InputError("the output folder is the input folder; write elsewhere", path=out_dir)
    for section in ("static", "multipos", "mechanism"):
        if o.is_relative_to(r / section):
            raise InputError(
                f"the output folder is inside the input's {section}/ folder; write elsewhere",
                path=out_dir,
            )
    for section in ("noise", "calibration", "estimate"):
        if r.is_relative_to(o / section):
            raise InputError(
                f"the input folder is inside the output's {section}/ folder",
                path=root,
            )


def _previous_records(path: Path, out_dir: Path, force: bool, say: Progress) -> dict[str, Any]:
    """The step records of the output folder's manifest, validated.

    A manifest written for another output folder (copied in) is ignored with a warning:
    the files it lists are then not the pipeline's, so they are not overwritten without
    ``force``. An invalid one is an error unless ``force`` (then it is ignored).
    """
    if not path.exists():
        return {}
    try:
        data = validate_manifest(read_yaml(path, schema=SCHEMA), path)
    except SchemaError as exc:
        if force:
            say(f"warning: {exc}; ignored and replaced (--force)")
            return {}
        raise SchemaError(
            f"{exc.message} (not a manifest this pipeline wrote; move it away or use "
            "--force to replace it)",
            path=exc.path,
            line=exc.line,
            key=exc.key,
        ) from exc
    recorded = data.get("output_dir")
    if recorded is None or Path(recorded) != out_dir.resolve():
        say(
            f"warning: {path} was written for another output folder ({short_repr(recorded)}); "
            "its records are ignored and the files there are not overwritten without --force"
        )
        return {}
    steps: dict[str, Any] = data["steps"]
    return steps


def _owned_now(records: Mapping[str, Any]) -> dict[str, str]:
    """Output path (relative) -> digest of every file the manifest's records own."""
    return {
        rel: digest
        for record in records.values()
        if isinstance(record, dict)
        for rel, digest in (record.get("outputs") or {}).items()
    }


def _check_foreign(out_dir: Path, owned: Mapping[str, str]) -> None:
    """Validate, like any input, the files in the output folder that the report reads
    but that no record of the manifest owns (and this run did not write); refuse links that
    lead out of the output folder.

    Raises
    ------
    InputError
        A foreign file is not valid (names, types, schema), or is a link out of the folder.
    """
    from imucal.calibration.files import read_calibration
    from imucal.noise.files import read_noise

    base = out_dir.resolve()
    for folder in ("noise", "calibration", "estimate", "estimate/plots"):
        sub = out_dir / folder
        if not sub.is_dir():
            continue
        for path in sub.iterdir():
            if path.is_symlink() and not path.resolve().is_relative_to(base):
                raise InputError(
                    "a link out of the output folder; the report embeds only files inside it",
                    path=path,
                )
            if path.exists() and not (path.is_file() or path.is_dir()):
                raise InputError("not a regular file; the report reads only files", path=path)
    candidates = [
        *sorted((out_dir / "noise").glob("*.yaml")),
        out_dir / "calibration.yaml",
        out_dir / "estimate" / "summary.yaml",
    ]
    for path in candidates:
        if not path.is_file():
            continue
        rel = path.relative_to(out_dir).as_posix()
        if owned.get(rel) is not None and owned[rel] == file_digest(path):
            continue
        try:
            if rel == "calibration.yaml":
                read_calibration(path)
            elif rel.startswith("noise/"):
                read_noise(path)
            else:
                _check_summary(path)
        except InputError as exc:
            raise InputError(
                f"a file the pipeline did not write, and not valid: {exc}; remove it or "
                "use another output folder",
                path=path,
            ) from exc


def _check_summary(path: Path) -> None:
    data = read_yaml(path, schema="imucal.estimate/1")
    for section in ("joint_vectors", "reference_errors", "reference_unit_errors"):
        value = data.get(section)
        if value is None:
            continue
        if not isinstance(value, dict):
            raise SchemaError("expected a mapping", path=path, key=section)
        for name, inner in value.items():
            check_name(name, "joint or unit", path=path, key=section)
            if isinstance(inner, dict):
                for unit in inner:
                    if section == "joint_vectors":
                        check_name(unit, "unit", path=path, key=f"{section}.{name}")


def _unchanged(record: Mapping[str, Any], digests: Mapping[str, str], out_dir: Path) -> bool:
    """Whether a step's last run is still valid: done, same inputs, outputs untouched."""
    if record.get("status") != "done" or dict(record.get("inputs") or {}) != dict(digests):
        return False
    recorded = record.get("outputs") or {}
    if not recorded:
        return False
    for rel, digest in recorded.items():
        path = out_dir / rel
        if not path.is_file() or file_digest(path) != digest:
            return False
    return True

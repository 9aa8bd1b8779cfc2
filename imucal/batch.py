"""Many logs at once: the same library calls on several processes, or on Dask.

A lab characterises a batch of units (tens of 24-hour logs); each log is independent of
the others, so they can be analysed side by side. :func:`run_jobs` maps a top-level
function over its inputs on ``jobs`` worker processes (``spawn``: a fresh interpreter,
no state shared with the caller) and returns the results in input order, so the
outputs are the same, bit for bit, as a serial run: every job runs the same code on
the same input. :func:`analyse_file` (read one static log, then its Allan analysis),
:func:`calibrate_body_files` (read one body's multi-position logs, then calibrate it) and
:func:`inspect_file` (``imucal info``'s summary of one log) are such functions, used by
``imucal allan --jobs``, ``imucal align --jobs`` and ``imucal info --jobs``.

Beyond one machine the same functions run on Dask (the optional ``dask`` extra)::

    import dask
    from imucal.batch import analyse_file

    tasks = [dask.delayed(analyse_file)(path) for path in paths]
    analyses = dask.compute(*tasks)  # or client.compute(tasks) on a cluster

:func:`run_jobs_dask` does this for any job function, on the scheduler given (a
``dask.distributed.Client``'s, or one of dask's local schedulers).

Memory: each job holds its log (a 24-hour 100 Hz 6-axis log is about 0.5 GB), so N jobs
need N times that.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from imucal.constants import STANDARD_GRAVITY
from imucal.errors import ImucalError, LogError

if TYPE_CHECKING:
    from imucal.calibration.results import AlignResult, BodyResult, UnitResult
    from imucal.calibration.settings import AlignSettings
    from imucal.io.layout import LogLayout
    from imucal.noise.adev import TauSpec
    from imucal.noise.analysis import UnitAnalysis

#: Fewest samples a log needs for ``imucal info`` to summarise it (one row has no rate).
MIN_SAMPLES = 2

A = TypeVar("A")
R = TypeVar("R")


@dataclass(frozen=True)
class JobOutcome(Generic[R]):
    """What one job gave: its value, or the imucal error it raised.

    Attributes
    ----------
    value
        The job function's result; ``None`` when it failed.
    error
        The :class:`~imucal.errors.ImucalError` it raised (bad input), else ``None``.
        Any other exception is a bug and propagates out of :func:`run_jobs`.
    """

    value: R | None
    error: ImucalError | None


def _call(func: Callable[[A], R], item: A) -> JobOutcome[R]:
    try:
        return JobOutcome(func(item), None)
    except ImucalError as exc:
        return JobOutcome(None, exc)


def run_jobs(
    func: Callable[[A], R],
    items: Sequence[A],
    *,
    jobs: int = 1,
    done: Callable[[int, JobOutcome[R]], None] | None = None,
) -> list[JobOutcome[R]]:
    """``[func(item) for item in items]`` on ``jobs`` processes, in input order.

    Parameters
    ----------
    func
        A module-level function (it is pickled to the workers), one argument.
    items
        Its inputs (picklable).
    jobs
        Worker processes, ≥ 1; 1 runs in this process, one item after another. More
        processes than items are not started.
    done
        Called in this process as each outcome is available, with its index (in input
        order with one job; in completion order otherwise).

    Returns
    -------
    list of JobOutcome
        One per item, in input order.

    Raises
    ------
    ValueError
        ``jobs`` < 1.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs!r}")
    outcomes: list[JobOutcome[R] | None] = [None] * len(items)
    workers = min(jobs, len(items))
    if workers <= 1:
        for k, item in enumerate(items):
            outcomes[k] = _call(func, item)
            if done is not None:
                done(k, outcomes[k])  # type: ignore[arg-type]
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(_call, func, item): k for k, item in enumerate(items)}
            from concurrent.futures import as_completed

            for future in as_completed(futures):
                k = futures[future]
                outcomes[k] = future.result()
                if done is not None:
                    done(k, outcomes[k])  # type: ignore[arg-type]
    return [o for o in outcomes if o is not None]


def run_jobs_dask(
    func: Callable[[A], R], items: Sequence[A], *, scheduler: Any = None
) -> list[JobOutcome[R]]:
    """:func:`run_jobs` on Dask: one delayed task per item, computed on ``scheduler``.

    Parameters
    ----------
    func, items
        As for :func:`run_jobs`.
    scheduler
        Anything ``dask.compute(scheduler=...)`` takes: ``"threads"``, ``"processes"``,
        ``"sync"`` (dask's local schedulers) or a ``dask.distributed.Client``; ``None``:
        dask's default (the active client if there is one, else threads).

    Returns
    -------
    list of JobOutcome
        One per item, in input order.

    Raises
    ------
    ImportError
        Dask is not installed (``pip install 'imucal-suite[dask]'``).
    """
    try:
        import dask
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("run_jobs_dask needs dask: pip install 'imucal-suite[dask]'") from exc
    tasks = [dask.delayed(_call)(func, item) for item in items]
    results = dask.compute(*tasks, scheduler=scheduler)
    return list(results)


# ------------------------------------------------------------------ the job functions


@dataclass(frozen=True)
class AnalysisJob:
    """One static log for :func:`analyse_file` (picklable, for the workers).

    Attributes
    ----------
    path
        The log file (any layout :func:`imucal.io.readers.read_log` reads).
    unit
        Unit name; ``None``: the file stem.
    layout
        Layout of a non-EuRoC file, ``None`` for EuRoC.
    taus
        Tau specification of the Allan deviation.
    per_decade
        Points per decade of ``taus="dense"``.
    allow_gaps
        Pool the gap-free segments instead of refusing a log with gaps.
    max_interval_factor
        An interval longer than this many median intervals is a gap.
    declared_accel_unit, declared_gyro_unit
        The units the user's options gave (``None``: the defaults), for the check that
        the values fit their units.
    assume_static
        Skip the check that the unit was at rest (a warning in the result).
    assume_units
        Skip the check that the values fit their units (a warning in the result).
    series
        The column of a single series that is not an IMU channel (``--column``), read
        into the three accelerometer slots: that one channel is analysed
        (:func:`imucal.noise.series.analyse_series`; the IMU checks are not made).
        ``None``: an IMU log.
    """

    path: Path
    unit: str | None = None
    layout: LogLayout | None = None
    taus: TauSpec = "octave"
    per_decade: int = 50
    allow_gaps: bool = False
    max_interval_factor: float = 1.5
    declared_accel_unit: str | None = None
    declared_gyro_unit: str | None = None
    assume_static: bool = False
    assume_units: bool = False
    series: str | None = None


def analyse_file(
    job: AnalysisJob | Path | str,
    progress: Callable[[str], None] | None = None,
    *,
    prepare: Callable[[], None] | None = None,
) -> UnitAnalysis:
    """Read one static log and analyse it (``imucal allan``'s work for one LOG).

    Parameters
    ----------
    job
        The log and options, or just a path (EuRoC layout, octave taus).
    progress
        Called with progress lines (``None`` in worker processes).
    prepare
        Called on the thread that loads the compiled loops while the file is read,
        before it loads them (``imucal allan``: the compile reporter, which imports
        numba).

    Returns
    -------
    UnitAnalysis
        As :func:`imucal.noise.analysis.analyse_log` returns it.

    Raises
    ------
    ImucalError
        The log cannot be read, or cannot be analysed (gaps, motion, saturation, too
        short); the message names the file.
    """
    from imucal.io.readers import read_log
    from imucal.io.validation import AxisRanges, require_plausible_units
    from imucal.noise.stream import CurveStream

    if not isinstance(job, AnalysisJob):
        job = AnalysisJob(Path(job))
    # a worker thread loads numba and the compiled loops (about half a second) while the
    # file is read, then (Parquet) sums each channel's squares as its column arrives
    stream = CurveStream(
        taus=job.taus,
        per_decade=job.per_decade,
        max_interval_factor=job.max_interval_factor,
        prepare=prepare,
    ).start()
    try:
        log = read_log(
            job.path,
            unit=job.unit,
            layout=job.layout,
            allow_gaps=job.allow_gaps,
            max_interval_factor=job.max_interval_factor,
            listener=None if job.series is not None else stream,
        )
    finally:
        stream.close()
    from imucal.noise.analysis import analyse_log  # loaded by the stream's worker by now

    if progress is not None:
        progress(
            f"{log.unit}: {log.n_samples} samples, {log.duration_s:.1f} s at {log.rate_hz:.4g} Hz"
        )
    if job.series is not None:  # one channel, not an IMU: no unit check, one deviation
        from imucal.noise.series import analyse_series

        return analyse_series(
            log,
            job.series,
            taus=job.taus,
            per_decade=job.per_decade,
            allow_gaps=job.allow_gaps,
            max_interval_factor=job.max_interval_factor,
            progress=progress,
        )
    from imucal.threads import concurrently

    # each sensor's ranges in one compiled pass, for the unit check and the saturation
    # check both
    sensors = {"accelerometer": log.accel, "gyroscope": log.gyro}
    scans = concurrently(
        *[lambda v=values: None if v is None else AxisRanges.of(v) for values in sensors.values()]
    )
    ranges = {name: r for name, r in zip(sensors, scans, strict=True) if r is not None}
    unit_warnings = require_plausible_units(
        log,
        declared_accel_unit=job.declared_accel_unit,
        declared_gyro_unit=job.declared_gyro_unit,
        assume_units=job.assume_units,
        ranges=ranges,
    )
    return analyse_log(
        log,
        taus=job.taus,
        per_decade=job.per_decade,
        allow_gaps=job.allow_gaps,
        max_interval_factor=job.max_interval_factor,
        progress=progress,
        assume_static=job.assume_static,
        warnings=unit_warnings,
        ranges=ranges,
        known=stream.known,
    )


@dataclass(frozen=True)
class TimedAnalysis:
    """:func:`analyse_timed`'s result: the analysis and how long it took, s."""

    analysis: UnitAnalysis
    seconds: float


def analyse_timed(job: AnalysisJob) -> TimedAnalysis:
    """:func:`analyse_file` and its time (``imucal pipeline --jobs``: an allan step's
    analysis on a worker, whose time the step's record counts)."""
    started = time.perf_counter()
    analysis = analyse_file(job)
    return TimedAnalysis(analysis, time.perf_counter() - started)


@dataclass(frozen=True)
class BodyCalibrationJob:
    """One body's multi-position logs for :func:`calibrate_body_files` (picklable).

    Attributes
    ----------
    body
        Body name.
    paths
        Its units' logs, reference unit first.
    units
        The units' names, in the order of ``paths``.
    settings
        The calibration's options (:class:`~imucal.calibration.settings.AlignSettings`).
    layout, allow_gaps, max_interval_factor
        How to read the logs (:func:`imucal.io.readers.read_log`).
    declared_accel_unit, declared_gyro_unit
        The units the user's options gave (``None``: the defaults), for the check that
        the values fit their units.
    assume_units
        Skip that check (its findings become warnings).
    """

    body: str
    paths: tuple[Path, ...]
    units: tuple[str, ...]
    settings: AlignSettings
    layout: LogLayout | None = None
    allow_gaps: bool = False
    max_interval_factor: float = 1.5
    declared_accel_unit: str | None = None
    declared_gyro_unit: str | None = None
    assume_units: bool = False


@dataclass(frozen=True)
class BodyCalibration:
    """:func:`calibrate_body_files`' result.

    Attributes
    ----------
    body, units, warnings
        :func:`imucal.calibration.procedure.calibrate_body`'s three results.
    unit_warnings
        Unit -> the warnings of its unit check (``assume_units``), in ``paths`` order.
    """

    body: BodyResult
    units: dict[str, UnitResult]
    warnings: list[str]
    unit_warnings: dict[str, list[str]]


def calibrate_body_files(
    job: BodyCalibrationJob, progress: Callable[[str], None] | None = None
) -> BodyCalibration:
    """Read one body's logs and calibrate it (``imucal align``'s work for one body).

    ``progress``: called with a line before each log is read and before the body is
    calibrated (``None`` in worker processes).

    Raises
    ------
    ImucalError
        A log cannot be read, its values contradict their units, or the body cannot be
        calibrated (:func:`~imucal.calibration.procedure.calibrate_body`).
    """
    from imucal.calibration.procedure import calibrate_body
    from imucal.io.readers import read_log
    from imucal.io.validation import require_plausible_units

    logs = []
    unit_warnings: dict[str, list[str]] = {}
    for path, unit in zip(job.paths, job.units, strict=True):
        if progress is not None:
            progress(f"reading {path} ...")
        log = read_log(
            path,
            unit=unit,
            layout=job.layout,
            allow_gaps=job.allow_gaps,
            max_interval_factor=job.max_interval_factor,
        )
        unit_warnings[unit] = require_plausible_units(
            log,
            declared_accel_unit=job.declared_accel_unit,
            declared_gyro_unit=job.declared_gyro_unit,
            assume_units=job.assume_units,
        )
        logs.append(log)
    if progress is not None:
        progress(f"calibrating {job.body}={','.join(job.units)} ...")
    body, units, warnings = calibrate_body(job.body, logs, job.settings)
    return BodyCalibration(body, units, warnings, unit_warnings)


@dataclass(frozen=True)
class Calibrations:
    """:func:`calibrate_bodies`' result.

    Attributes
    ----------
    result
        Every unit and body, as :func:`imucal.calibration.procedure.calibrate` gives it.
    unit_warnings
        The warnings of the unit checks (``assume_units``), in the order of ``units``.
    """

    result: AlignResult
    unit_warnings: list[str]


def calibrate_bodies(
    batch: Sequence[BodyCalibrationJob],
    units: Sequence[str],
    *,
    jobs: int = 1,
    progress: Callable[[str], None] | None = None,
) -> Calibrations:
    """Every body read and calibrated (:func:`calibrate_body_files`), in this process or
    on ``jobs`` processes, and combined: the same result either way.

    Parameters
    ----------
    batch
        One job per body, in :func:`~imucal.calibration.procedure.body_groups`' order,
        all with the same settings.
    units
        Every unit of the jobs, in the order of the result's units (the logs' order).
    jobs
        Worker processes, ≥ 1; 1: one body after another in this process.
    progress
        Called with progress lines.

    Raises
    ------
    ImucalError
        The first body, in ``batch`` order, that cannot be read or calibrated.
    """
    from imucal.calibration.procedure import combine_bodies

    if jobs == 1 or len(batch) <= 1:
        done = [calibrate_body_files(job, progress) for job in batch]
    else:
        say = progress if progress is not None else (lambda _line: None)
        say(f"calibrating {len(batch)} bodies on {min(jobs, len(batch))} processes ...")
        outcomes = run_jobs(
            calibrate_body_files,
            batch,
            jobs=jobs,
            done=lambda k, _: say(f"{batch[k].body}: done"),
        )
        done = []
        for outcome in outcomes:
            if outcome.error is not None:
                raise outcome.error
            assert outcome.value is not None
            done.append(outcome.value)
    checks: dict[str, list[str]] = {}
    for body in done:
        checks.update(body.unit_warnings)
    gravity = batch[0].settings.gravity_m_s2 if batch else STANDARD_GRAVITY
    return Calibrations(
        combine_bodies(list(units), [(b.body, b.units, b.warnings) for b in done], gravity),
        [warning for unit in units for warning in checks[unit]],
    )


@dataclass(frozen=True)
class InspectionJob:
    """One log for :func:`inspect_file` (``imucal info``'s options).

    Attributes
    ----------
    path
        The log file.
    layout
        Layout of a non-EuRoC file, ``None`` for EuRoC.
    max_interval_factor
        An interval longer than this many median intervals is a gap.
    allow_gaps
        Whether a gap is acceptable (otherwise it is reported as the log's error).
    accel_full_scale, gyro_full_scale
        Saturation levels in the log's units, ``None`` to judge from the data.
    declared_accel_unit, declared_gyro_unit
        The units the user's options gave (``None``: the defaults), for the check that
        the values fit their units.
    """

    path: Path
    layout: LogLayout | None = None
    max_interval_factor: float = 1.5
    allow_gaps: bool = False
    accel_full_scale: float | None = None
    gyro_full_scale: float | None = None
    declared_accel_unit: str | None = None
    declared_gyro_unit: str | None = None


@dataclass(frozen=True)
class Inspection:
    """:func:`inspect_file`'s result.

    Attributes
    ----------
    text
        The printed summary (:func:`imucal.io.summary.format_summary`).
    gap_error
        Why the log's gaps make it unusable (``None`` without gaps or with
        ``allow_gaps``).
    unit_warnings
        Values that contradict their units (``info`` summarises, so these are warnings;
        ``allan`` and ``align`` refuse such a log).
    """

    text: str
    gap_error: str | None
    unit_warnings: tuple[str, ...] = ()


def inspect_file(job: InspectionJob) -> Inspection:
    """Validate one log and summarise it (``imucal info``'s work for one LOG).

    Raises
    ------
    ImucalError
        The log cannot be read (a ``LogError`` naming the file and line).
    """
    from imucal.io.readers import inspect_log
    from imucal.io.summary import format_summary, summarize
    from imucal.io.validation import require_plausible_units

    inspection = inspect_log(
        job.path, layout=job.layout, max_interval_factor=job.max_interval_factor
    )
    if inspection.log.n_samples < MIN_SAMPLES:
        raise LogError(
            f"only {inspection.log.n_samples} sample(s); a log needs at least {MIN_SAMPLES} "
            "to have a rate",
            path=job.path,
        )
    summary = summarize(
        inspection.log,
        max_interval_factor=job.max_interval_factor,
        gap_lines=inspection.gap_lines,
        accel_full_scale=job.accel_full_scale,
        gyro_full_scale=job.gyro_full_scale,
    )
    gap_error = None
    if inspection.gap_error is not None and not job.allow_gaps:
        gap_error = str(inspection.gap_error)
    unit_warnings = require_plausible_units(
        inspection.log,
        declared_accel_unit=job.declared_accel_unit,
        declared_gyro_unit=job.declared_gyro_unit,
        assume_units=True,
    )
    return Inspection(format_summary(summary), gap_error, tuple(unit_warnings))


__all__ = [
    "AnalysisJob",
    "BodyCalibration",
    "BodyCalibrationJob",
    "Calibrations",
    "Inspection",
    "InspectionJob",
    "JobOutcome",
    "TimedAnalysis",
    "analyse_file",
    "analyse_timed",
    "calibrate_bodies",
    "calibrate_body_files",
    "inspect_file",
    "run_jobs",
    "run_jobs_dask",
]

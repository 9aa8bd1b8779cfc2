"""``imucal allan LOG... -o OUT``: Allan deviation, noise terms, Gauss-Markov fit."""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path
from typing import Any

import click

from imucal.runtime import lean_process

# One OpenBLAS thread and pyarrow on the system allocator, set before the imports below
# load numpy (commands.log_options) and before pyarrow loads; and the run ends without
# the interpreter's finalisation (commands.main calls imucal.runtime.exit_now). None of
# it changes a result; about 0.2-0.3 s of CPU of the 24-h run (docs/allan.md, speed).
lean_process()

from commands.log_options import log_layout_options, read_kwargs  # noqa: E402
from commands.options import (  # noqa: E402
    assume_units_option,
    check_outputs,
    command,
    count_option,
    force_option,
    handle_errors,
    jobs_option,
    name_callback,
    output_option,
    progress,
)


class _Taus(click.ParamType):
    name = "octave|decade|dense|LIST"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if not isinstance(value, str):
            return value
        text = value.strip().lower()
        if text in ("octave", "decade", "dense"):
            return text
        try:
            taus = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            self.fail(f"expected octave, decade, dense or comma-separated seconds, got {value!r}")
        if not taus or any(not math.isfinite(t) or t <= 0 for t in taus):
            self.fail(f"taus must be positive seconds, got {value!r}")
        return taus


def _targets(
    logs: tuple[Path, ...], names: list[str], path: Path | None, suffix: str
) -> list[Path | None]:
    if path is None:
        return [None] * len(logs)
    if len(logs) == 1:
        return [path]
    return [path / f"{name}{suffix}" for name in names]


@command("allan")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path, dir_okay=True))
@output_option(
    help="Noise YAML (imucal.noise/1); with several logs a folder that receives <unit>.yaml."
)
@click.option(
    "--plot",
    type=click.Path(path_type=Path),
    default=None,
    help="Allan deviation figure (PNG); with several logs a folder that receives <unit>.png.",
)
@click.option(
    "--kalibr",
    type=click.Path(path_type=Path),
    default=None,
    help="Also write a Kalibr imu.yaml (continuous densities, update_rate, rostopic); with "
    "several logs a folder that receives <unit>.kalibr.yaml.",
)
@click.option(
    "--rostopic",
    default=None,
    callback=lambda ctx, param, value: _rostopic(value),
    help="rostopic written to the Kalibr file: '/'-separated names [default: /<unit>].",
)
@click.option(
    "--taus",
    type=_Taus(),
    default="octave",
    show_default=True,
    help="Averaging times: octave (1, 2, 4, ... samples), decade (1, 2, 4, 10, ...), dense "
    "(--per-decade log-spaced points), or comma-separated seconds. The longest tau is "
    "capped at a quarter of the record.",
)
@count_option(
    "--per-decade",
    min=2,
    max=10000,
    default=50,
    help="Points per decade of --taus dense.",
)
@click.option(
    "--unit",
    default=None,
    callback=name_callback("unit"),
    help="Unit name (one log only) [default: the file stem].",
)
@log_layout_options
@jobs_option(
    "Analyse several logs at once on this many processes (results identical to one "
    "process; each holds its log in memory).",
)
@force_option
@click.option(
    "--assume-static",
    is_flag=True,
    help="Skip the check that the unit was at rest (rate and specific-force direction "
    "within what the noise allows); a warning goes to the log and the noise file. For a "
    "unit known to be at rest, or a series that is not an IMU channel.",
)
@click.option(
    "--column",
    metavar="COL",
    default=None,
    help="Analyse this one column (name or 0-based index) of a text or Parquet file as a "
    "single series that is not an IMU channel (a clock's frequency, a temperature): one "
    "curve and one fit under series: in the file, in the series' own unit; the IMU checks "
    "(at rest, units) are not made. Give the time with --time-column/--time-unit.",
)
@assume_units_option(
    "Skip the check that the values fit their units (specific force at rest near "
    "g, rates within physical limits); a warning goes to the log and the noise file. For "
    "a series that is not an IMU channel."
)
@handle_errors
def allan(
    logs: tuple[Path, ...],
    output: Path,
    plot: Path | None,
    kalibr: Path | None,
    rostopic: str | None,
    taus: Any,
    per_decade: int,
    unit: str | None,
    jobs: int,
    force: bool,
    assume_static: bool,
    assume_units: bool,
    column: str | None,
    **options: Any,
) -> None:
    """Overlapping Allan deviation and noise terms of static IMU logs.

    For each LOG of a unit at rest: the overlapping Allan deviation of every gyroscope and
    accelerometer axis with confidence intervals (equivalent degrees of freedom), a joint
    fit of quantization Q, white noise N, bias instability B (ADEV floor = 0.664 B),
    random walk K, ramp R and a Gauss-Markov bias (sigma, tau_c), each with its 1-sigma
    uncertainty; terms the curve does not support are written as null with the reason.
    Logs that are too short, have gaps (unless --allow-gaps: the gap-free segments are
    pooled), move or saturate are refused with exit status 1 and nothing is written.
    """
    from imucal.batch import AnalysisJob
    from imucal.compilation import watch_compilation
    from imucal.errors import NoiseError
    from imucal.io.atomic import check_writable

    if unit is not None and len(logs) > 1:
        raise click.UsageError("--unit names the unit of a single log; give one LOG with it")
    from imucal.names import unit_from_log_path
    from imucal.runtime import without_huge_pages

    names = [unit] if unit is not None else [unit_from_log_path(p) for p in logs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise NoiseError(
            f"several logs are for unit(s) {', '.join(duplicates)}: their outputs would clash"
        )
    yaml_paths = _targets(logs, names, output, ".yaml")
    plot_paths = _targets(logs, names, plot, ".png")
    kalibr_paths = _targets(logs, names, kalibr, ".kalibr.yaml")
    check_outputs(
        {"-o/--output": yaml_paths, "--plot": plot_paths, "--kalibr": kalibr_paths},
        list(logs),
    )
    for target in (*yaml_paths, *plot_paths, *kalibr_paths):
        if target is not None:
            check_writable(target, force=force)
    if column is not None:  # one series, read into the three accelerometer slots (analysed once)
        if options.get("accel_columns") or options.get("gyro_columns") or kalibr:
            raise click.UsageError(
                "--column is a single series: without --accel-columns, --gyro-columns or --kalibr"
            )
        options.update(accel_columns=",".join([column.strip()] * 3), gyro_columns="none")
        assume_static = assume_units = True
    kwargs = read_kwargs(**options)
    without_huge_pages()  # numpy's large arrays on ordinary pages (docs/allan.md, speed)
    batch = [
        AnalysisJob(
            path,
            name,
            kwargs["layout"],
            taus,
            per_decade,
            kwargs["allow_gaps"],
            kwargs["max_interval_factor"],
            declared_accel_unit=options.get("accel_unit"),
            declared_gyro_unit=options.get("gyro_unit"),
            assume_static=assume_static,
            assume_units=assume_units,
            series=None if column is None else column.strip(),
        )
        for path, name in zip(logs, names, strict=True)
    ]
    # a line every few seconds while numba compiles: registered (importing numba) on the
    # thread that loads the compiled loops while a log is read (one job), else here
    watch = functools.partial(watch_compilation, progress)
    if jobs != 1:
        watch()
    analyses = _analyse_all(batch, names, jobs, watch)
    for analysis in analyses:
        for warning in analysis.noise.warnings:
            click.echo(f"Warning: {analysis.unit}: {warning}", err=True)
    from imucal.noise.export import kalibr_text  # after the read: it loads the analysis

    kalibr_texts = [
        None if target is None else kalibr_text(analysis, rostopic=rostopic)
        for analysis, target in zip(analyses, kalibr_paths, strict=True)
    ]
    # everything analysed: now write (each file whole or not at all)
    for analysis, yaml_path, plot_path, kalibr_path, k_text in zip(
        analyses, yaml_paths, plot_paths, kalibr_paths, kalibr_texts, strict=True
    ):
        assert yaml_path is not None
        _write_outputs(
            analysis, yaml_path, plot_path, kalibr_path, k_text, force=force, column=column
        )
        _summary(analysis, column)


def _analyse_all(batch: list[Any], names: list[str], jobs: int, prepare: Any = None) -> list[Any]:
    """Every job's :class:`~imucal.noise.analysis.UnitAnalysis`, in order, on ``jobs``
    processes; the first failure raised. ``prepare``: for one job, called by
    :func:`imucal.batch.analyse_file` on its loading thread (the compile reporter)."""
    from imucal.batch import analyse_file, run_jobs

    analyses = []
    if jobs == 1:
        for job in batch:
            started = time.perf_counter()
            progress(f"reading {job.path} ...")
            analysis = analyse_file(job, progress, prepare=prepare)
            for note in analysis.notes:
                progress(f"{analysis.unit}: {note}")
            progress(f"{analysis.unit}: done in {time.perf_counter() - started:.1f} s")
            analyses.append(analysis)
    else:
        progress(f"analysing {len(batch)} logs on {min(jobs, len(batch))} processes ...")
        outcomes = run_jobs(
            analyse_file, batch, jobs=jobs, done=lambda k, _: progress(f"{names[k]}: done")
        )
        for outcome in outcomes:
            if outcome.error is not None:
                raise outcome.error
            assert outcome.value is not None
            for note in outcome.value.notes:
                progress(f"{outcome.value.unit}: {note}")
            analyses.append(outcome.value)
    return analyses


def _write_outputs(
    analysis: Any,
    yaml_path: Path,
    plot_path: Path | None,
    kalibr_path: Path | None,
    k_text: str | None,
    *,
    force: bool,
    column: str | None = None,
) -> None:
    """One unit's noise file, and its Kalibr file and figure when asked for."""
    from imucal.io.atomic import atomic_open
    from imucal.noise.files import noise_file_header, write_noise

    if column is not None:
        from imucal.noise.series import write_series

        write_series(yaml_path, analysis, column.strip(), writer="imucal allan", force=force)
    else:
        write_noise(
            yaml_path,
            analysis.noise,
            extras=analysis.extras(),
            header=noise_file_header("imucal allan"),
            force=force,
        )
    progress(f"wrote {yaml_path}")
    if kalibr_path is not None and k_text is not None:
        with atomic_open(kalibr_path, force=force) as handle:
            handle.write(k_text)
        progress(f"wrote {kalibr_path}")
    if plot_path is not None:
        from imucal.plots.allan import write_allan_plot

        write_allan_plot(plot_path, analysis, force=force)
        progress(f"wrote {plot_path}")


def _rostopic(value: str | None) -> str | None:
    """A ROS topic: '/'-separated names (letters, digits, '_'), nothing that could break
    the Kalibr YAML line it is written on."""
    import re

    if value is not None and not re.fullmatch(
        r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", value
    ):
        raise click.BadParameter(
            f"expected a ROS topic such as /imu0 ('/'-separated names of letters, digits "
            f"and '_'), got {value[:60]!r}"
        )
    return value


def _summary(analysis: Any, column: str | None = None) -> None:
    click.echo(f"{analysis.unit} ({analysis.rate_hz:.4g} Hz)")
    if column is not None:
        from imucal.noise.series import series_summary

        click.echo(series_summary(analysis, column.strip()))
        return
    for sensor, fits in (
        ("gyroscope", analysis.noise.gyroscope),
        ("accelerometer", analysis.noise.accelerometer),
    ):
        if fits is None:
            continue
        si = "rad/s" if sensor == "gyroscope" else "m/s²"  # the sensor's SI unit
        k_unit = "rad/s²/√Hz" if sensor == "gyroscope" else "m/s³/√Hz"
        for axis, noise in fits.items():
            gm = noise.gauss_markov

            def fmt(value: float | None, unit: str) -> str:
                return "absent" if value is None else f"{value:.3g} {unit}"

            gm_text = (
                "absent" if gm is None else f"sigma {gm.sigma:.3g} {si}, tau_c {gm.tau_c:.3g} s"
            )
            click.echo(
                f"  {sensor} {axis}: N {fmt(noise.white_noise_density, si + '/√Hz')}, "
                f"B {fmt(noise.bias_instability, si)}, K {fmt(noise.random_walk, k_unit)}, "
                f"GM {gm_text}"
            )

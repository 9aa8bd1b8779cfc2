"""``imucal align``: accelerometer and gyro calibration and A_mn -> imucal.calibration/1."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from commands.log_options import log_layout_options, read_kwargs
from commands.options import (
    assume_units_option,
    check_name_option,
    check_outputs,
    command,
    count_option,
    duration_option,
    force_option,
    handle_errors,
    initial_rest_option,
    jobs_option,
    output_option,
    progress,
    quantity,
)

if TYPE_CHECKING:
    from imucal.calibration.procedure import AlignResult, AlignSettings


def _parse_body(
    ctx: click.Context, param: click.Parameter, values: tuple[str, ...]
) -> dict[str, list[str]]:
    bodies: dict[str, list[str]] = {}
    for text in values:
        name, sep, units = text.partition("=")
        name = name.strip(" ")  # only spaces: a newline is part of the (refused) name
        unit_list = [u.strip(" ") for u in units.split(",") if u.strip(" ")]
        if not sep or not name or not unit_list:
            raise click.BadParameter(f"expected NAME=UNIT,UNIT,..., got {text[:80]!r}")
        check_name_option(name, "body", param)
        for unit in unit_list:
            check_name_option(unit, "unit", param)
        if name.strip() in bodies:
            raise click.BadParameter(f"body {name.strip()!r} given twice")
        if len(set(unit_list)) != len(unit_list):
            raise click.BadParameter(f"body {name.strip()!r} lists a unit twice")
        bodies[name.strip()] = unit_list
    return bodies


@command("align")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path, dir_okay=True))
@click.option(
    "--body",
    "bodies",
    multiple=True,
    callback=_parse_body,
    metavar="NAME=UNIT,UNIT,...",
    help="Units rigidly on one body, recorded together (the first is the reference m of "
    "A_mn). Repeatable. Units in no body are calibrated alone.",
)
@output_option(help="Output calibration YAML (imucal.calibration/1).")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Folder for PNG figures: static intervals, per-pose and per-move residuals.",
)
@quantity(
    "--gravity-m-s2",
    "m/s^2",
    min=9.7,
    max=9.9,
    aliases=("--gravity",),
    help="Local gravity [default: from --latitude-deg/--height-m, else 9.80665].",
)
@quantity(
    "--latitude-deg",
    "deg",
    min=-90.0,
    max=90.0,
    aliases=("--latitude",),
    help="Geodetic latitude for WGS 84 normal gravity.",
)
@quantity(
    "--height-m",
    "m",
    min=-1000.0,
    max=20000.0,
    default=0.0,
    aliases=("--height",),
    help="Height above the ellipsoid (with --latitude-deg).",
)
@initial_rest_option(
    None,
    "Initial rest (Tinit) at the start of every log [default: found from the data: the "
    "samples before the first window whose variance exceeds 10x the session's static level].",
)
@duration_option("--min-rest-s", default=2.0, help="Minimum duration of a static pose.")
@duration_option("--window-s", default=1.0, help="Length of the static detector's variance window.")
@count_option(
    "--min-poses", min=10, max=100000, default=12, help="Refuse fewer static poses than this."
)
@quantity(
    "--match-tolerance-ms",
    "ms",
    min=0,
    min_open=True,
    max=1000.0,
    help="Units' samples match when their timestamps differ by at most this "
    "[default: a quarter of a sampling interval].",
)
@click.option(
    "--gyro",
    "gyro_mode",
    type=click.Choice(["moves", "bias", "none"]),
    default="moves",
    show_default=True,
    help="Gyro calibration: scale and misalignment from the moves between poses, bias "
    "only (identity matrix; rad/s logs), or none. Overridden by --turntable-*.",
)
@quantity(
    "--turntable-rate-deg-s",
    "deg/s",
    min=0,
    min_open=True,
    max=1e5,
    aliases=("--turntable-rate",),
    help="Turntable mode: segments of this known constant rate about the sensor axes.",
)
@quantity(
    "--turntable-angle-deg",
    "deg",
    min=0,
    min_open=True,
    max=3600.0,
    aliases=("--turntable-angle",),
    help="Turntable mode: every move between poses turns by this known angle about one "
    "sensor axis.",
)
@quantity(
    "--min-axis-rotation-deg",
    "deg",
    min=0,
    max=1e6,
    default=180.0,
    help="Each gyro axis must turn at least this much in total during the moves.",
)
@click.option(
    "--alignment-rates/--no-alignment-rates",
    default=True,
    show_default=True,
    help="Use the gyro rates during the moves in A_mn besides the gravity directions.",
)
@jobs_option(
    "Calibrate several bodies at once on this many processes (each reads its own "
    "logs; results identical to one process).",
)
@force_option
@log_layout_options
@assume_units_option(
    "Skip the check that the values fit their units (specific force at rest near "
    "g, rates within physical limits); a warning goes to stderr and the file."
)
@click.option(
    "--keep-poor-fit",
    is_flag=True,
    help="Write a calibration whose residuals are far above what the noise explains "
    "(otherwise exit 1 with the figures); the warning goes to stderr and the file.",
)
@handle_errors
def align(
    logs: tuple[Path, ...],
    bodies: dict[str, list[str]],
    output: Path,
    plot_dir: Path | None,
    gravity_m_s2: float | None,
    latitude_deg: float | None,
    height_m: float,
    initial_rest_s: float | None,
    min_rest_s: float,
    window_s: float,
    min_poses: int,
    match_tolerance_ms: float | None,
    gyro_mode: str,
    turntable_rate_deg_s: float | None,
    turntable_angle_deg: float | None,
    min_axis_rotation_deg: float,
    alignment_rates: bool,
    jobs: int,
    force: bool,
    assume_units: bool,
    keep_poor_fit: bool,
    **layout: Any,
) -> None:
    """Calibrate accelerometers and gyros from multi-position LOGs; A_mn between units.

    Each log is one unit (named by its file stem) that starts with an initial rest and
    then holds at least 12 (18-24 recommended) static poses with every axis up and down,
    turned between them. Correction: calibrated = matrix @ (raw - bias), raw in the log's
    units (m/s^2, rad/s or counts), calibrated in m/s^2 and rad/s.
    """
    from imucal.batch import calibrate_bodies
    from imucal.calibration.accelerometer import normal_gravity
    from imucal.calibration.procedure import AlignSettings, poor_fits
    from imucal.constants import STANDARD_GRAVITY
    from imucal.errors import CalibrationError, InputError
    from imucal.io.atomic import check_folder_writable, check_writable
    from imucal.names import unit_from_log_path

    if turntable_rate_deg_s is not None and turntable_angle_deg is not None:
        raise click.UsageError(
            "give at most one of --turntable-rate-deg-s and --turntable-angle-deg"
        )
    if gravity_m_s2 is not None and latitude_deg is not None:
        raise click.UsageError("give --gravity-m-s2 or --latitude-deg, not both")
    check_outputs({"-o/--output": [output]}, list(logs))
    check_writable(output, force=force)
    if plot_dir is not None:
        check_folder_writable(plot_dir)
    names = [unit_from_log_path(p) for p in logs]
    for name in set(names):
        if names.count(name) > 1:
            raise InputError(f"two logs name the same unit {name!r}: rename one file")
    gravity = gravity_m_s2
    if gravity is None:
        gravity = (
            STANDARD_GRAVITY if latitude_deg is None else normal_gravity(latitude_deg, height_m)
        )
    rate, angle = turntable_rate_deg_s, turntable_angle_deg
    settings = AlignSettings(
        gravity_m_s2=gravity,
        initial_rest_s=initial_rest_s,
        window_s=window_s,
        min_rest_s=min_rest_s,
        min_poses=min_poses,
        match_tolerance_s=None if match_tolerance_ms is None else match_tolerance_ms * 1e-3,
        gyro_mode=_gyro_mode(gyro_mode, rate, angle),  # type: ignore[arg-type]
        turntable_rate_rad_s=None if rate is None else math.radians(rate),
        turntable_angle_rad=None if angle is None else math.radians(angle),
        min_axis_rotation_deg=min_axis_rotation_deg,
        alignment_rates=alignment_rates,
        check_gyro_unit=not assume_units,
    )
    done = calibrate_bodies(
        _body_jobs(logs, names, bodies, settings, layout, assume_units=assume_units),
        names,
        jobs=jobs,
        progress=progress,
    )
    result, file_warnings = done.result, done.unit_warnings
    poor = poor_fits(result)
    if poor and not keep_poor_fit:
        raise CalibrationError(
            "the calibration does not describe the data: "
            + "; ".join(poor)
            + ". Check the units (--accel-unit, --gyro-unit), the initial rest "
            "(--initial-rest-s) and the poses; --keep-poor-fit writes it anyway"
        )
    file_warnings += [f"kept although poor (--keep-poor-fit): {p}" for p in poor]
    _write_outputs(result, settings, logs, names, file_warnings, output, plot_dir, force=force)
    _summary(result)


def _write_outputs(
    result: AlignResult,
    settings: AlignSettings,
    logs: tuple[Path, ...],
    names: list[str],
    file_warnings: list[str],
    output: Path,
    plot_dir: Path | None,
    *,
    force: bool,
) -> None:
    """Check every target, print the warnings, then write the calibration file (with its
    provenance and the warnings) and the figures."""
    from imucal.calibration.files import write_calibration
    from imucal.io.atomic import check_writable

    figures = {}
    if plot_dir is not None:
        from imucal.plots.calibration import calibration_figures

        figures = calibration_figures(result)
        check_outputs(
            {"-o/--output": [output], "--plot": [plot_dir / name for name in figures]},
            list(logs),
        )
        for file_name in figures:
            check_writable(plot_dir / file_name, force=force)
    for warning in [*result.warnings, *file_warnings]:
        click.echo(f"Warning: {warning}", err=True)
    calibration = result.written_file(
        dict(zip(names, logs, strict=True)), settings, warnings=file_warnings
    )
    write_calibration(output, calibration, force=force)
    progress(f"wrote {output}")
    if plot_dir is not None:
        from imucal.plots.calibration import save_figure

        for file_name, figure in figures.items():
            save_figure(figure, plot_dir / file_name, force=force)
            progress(f"wrote {plot_dir / file_name}")


def _gyro_mode(option: str, turntable_rate: float | None, turntable_angle: float | None) -> str:
    """The gyro calibration mode: ``--gyro``, overridden by a turntable option."""
    if turntable_rate is not None:
        return "turntable-rate"
    if turntable_angle is not None:
        return "turntable-angle"
    return option


def _body_jobs(
    logs: tuple[Path, ...],
    names: list[str],
    bodies: dict[str, list[str]],
    settings: AlignSettings,
    layout: dict[str, Any],
    *,
    assume_units: bool,
) -> list[Any]:
    """One :class:`imucal.batch.BodyCalibrationJob` per body (``body_groups``' order)."""
    from imucal.batch import BodyCalibrationJob
    from imucal.calibration.procedure import body_groups

    path_of = dict(zip(names, logs, strict=True))
    kwargs = read_kwargs(**layout)
    return [
        BodyCalibrationJob(
            body=name,
            paths=tuple(path_of[u] for u in units),
            units=tuple(units),
            settings=settings,
            layout=kwargs["layout"],
            allow_gaps=kwargs["allow_gaps"],
            max_interval_factor=kwargs["max_interval_factor"],
            declared_accel_unit=layout.get("accel_unit"),
            declared_gyro_unit=layout.get("gyro_unit"),
            assume_units=assume_units,
        )
        for name, units in body_groups(names, bodies).items()
    ]


def _summary(result: Any) -> None:
    mg = 9.80665e-3
    for body in result.bodies:
        click.echo(
            f"{body.name}: {len(body.intervals)} static poses "
            f"(threshold k = {body.threshold:g} x initial-rest variance)"
        )
    for name, unit in result.units.items():
        fit = unit.accel
        click.echo(
            f"{name}: accelerometer {fit.pose_residual_m_s2.size} poses, residual RMS "
            f"{fit.residual_rms_m_s2 / mg:.3f} mg, non-orthogonality "
            f"{', '.join(f'{v:.3f}' for v in fit.non_orthogonality_deg)} deg"
        )
        if unit.gyro is not None:
            rms = math.degrees(unit.gyro.correction.residual_rms or 0.0)
            click.echo(f"{name}: gyroscope ({unit.gyro.mode}) residual RMS {rms:.4f} deg")
    for body in result.bodies:
        for unit, fit in body.alignments.items():
            z, y, x = fit.euler_zyx_deg
            sx, sy, sz = fit.sigma_deg
            click.echo(
                f"{body.name}: A({body.units[0]},{unit}) euler_zyx [{z:.3f}, {y:.3f}, {x:.3f}] "
                f"deg, 1 sigma [{sx:.4f}, {sy:.4f}, {sz:.4f}] deg, residual "
                f"{fit.residual_deg:.4f} deg"
            )

"""Options that say how to read a log that is not in the EuRoC layout (SPEC §1).

Reuse in any command that reads logs::

    from commands.log_options import log_layout_options, read_kwargs

    @click.command()
    @click.argument("logs", nargs=-1, type=click.Path(path_type=Path))
    @log_layout_options
    @handle_errors
    def mycommand(logs: tuple[Path, ...], **options: Any) -> None:
        for path in logs:
            log = read_log(path, **read_kwargs(**options))

The decorator adds these keyword arguments to the command function (all default to
"EuRoC as in SPEC §1"): ``time_column``, ``gyro_columns``, ``accel_columns``,
``temperature_column``, ``time_unit``, ``gyro_unit``, ``accel_unit``, ``delimiter``,
``comment``, ``skip_rows``, ``no_header``, ``topic``, ``time_source``, ``allow_gaps``,
``max_interval_factor``. :func:`layout_from_options` turns them into a
:class:`~imucal.io.layout.LogLayout` (``None`` when every one is at its default) and
:func:`read_kwargs` into the keyword arguments of :func:`imucal.io.readers.read_log`.
Both ignore keyword arguments that are not theirs, so a command may pass all of its own.

Column rules: a column is a header name or a 0-based index (digits). Columns that are
not given keep their EuRoC names; when ``--accel-columns`` is given without
``--gyro-columns`` the unit is accelerometer-only; ``--gyro-columns none`` says so
explicitly. Given columns must exist in the file.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import click

from commands.options import Count, Quantity
from imucal.io.layout import Column, LogLayout, TimeSource, Triple, time_unit_ns
from imucal.io.logs import ACCEL_COLUMNS, GYRO_COLUMNS, TEMPERATURE_COLUMN, TIMESTAMP_COLUMN

F = TypeVar("F", bound=Callable[..., Any])

OPTION_NAMES = (
    "time_column",
    "gyro_columns",
    "accel_columns",
    "temperature_column",
    "time_unit",
    "gyro_unit",
    "accel_unit",
    "delimiter",
    "comment",
    "skip_rows",
    "no_header",
    "topic",
    "time_source",
    "allow_gaps",
    "max_interval_factor",
)
"""Keyword arguments that :func:`log_layout_options` adds to a command."""

_DELIMITERS = {"tab": "\t", "\\t": "\t", "comma": ",", "semicolon": ";", "space": " "}


def _column(text: str) -> Column:
    text = text.strip()
    return int(text) if text.isdigit() else text


def _triple(text: str, option: str) -> Triple | None:
    if text.strip().lower() == "none":
        return None
    parts = [p for p in text.split(",")]
    if len(parts) != 3 or not all(p.strip() for p in parts):
        raise click.BadParameter(
            f"expected three comma-separated column names or indices (x,y,z), got {text!r}",
            param_hint=option,
        )
    a, b, c = (_column(p) for p in parts)
    return (a, b, c)


class _TimeUnit(click.ParamType):
    name = "UNIT"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        try:
            time_unit_ns(str(value))
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
        return str(value)


def _unit_option(
    name: str, sensor: str, units: tuple[str, ...], conversion: str
) -> Callable[[F], F]:
    """``--gyro-unit`` / ``--accel-unit``: the unit of a sensor's columns (the first of
    ``units`` is the default, the last is raw counts)."""
    return click.option(
        name,
        type=click.Choice(list(units)),
        default=None,
        help=f"Unit of the {sensor} columns; {conversion}, counts are kept as raw counts "
        f"[default: {units[0]}].",
    )


def log_layout_options(func: F) -> F:
    """Add the log-layout options (columns, units, delimiter, header, bag topic, gaps)."""
    options = [
        click.option(
            "--time-column",
            metavar="COL",
            help="Timestamp column (header name or 0-based index) "
            f"[default: {TIMESTAMP_COLUMN!r}].",
        ),
        click.option(
            "--gyro-columns",
            metavar="X,Y,Z",
            help="Gyroscope columns x,y,z (names or indices), or 'none' for an "
            "accelerometer-only unit [default: the EuRoC w_RS_S_* columns if present; "
            "none when --accel-columns is given].",
        ),
        click.option(
            "--accel-columns",
            metavar="X,Y,Z",
            help="Accelerometer columns x,y,z [default: the EuRoC a_RS_S_* columns].",
        ),
        click.option(
            "--temperature-column",
            metavar="COL",
            help=f"Temperature column, degC [default: {TEMPERATURE_COLUMN!r} if present].",
        ),
        click.option(
            "--time-unit",
            type=_TimeUnit(),
            default=None,
            help="Unit of the time column: s, ms, us, ns, or a multiple such as 100us "
            "(Xsens SampleTimeFine) [default: ns]. Decimals are converted to integer ns "
            "exactly.",
        ),
        _unit_option(
            "--gyro-unit", "gyroscope", ("rad/s", "deg/s", "counts"), "deg/s is converted to rad/s"
        ),
        _unit_option(
            "--accel-unit",
            "accelerometer",
            ("m/s^2", "g", "counts"),
            "g is converted with 9.80665 m/s^2",
        ),
        click.option(
            "--delimiter",
            metavar="CHAR",
            default=None,
            help="Cell delimiter: one character, 'tab', or 'whitespace' (runs of spaces "
            "and tabs) [default: ,].",
        ),
        click.option(
            "--comment",
            metavar="TEXT",
            default=None,
            help="Skip lines that start with TEXT, e.g. '//' or '%' [default: none].",
        ),
        click.option(
            "--skip-rows",
            type=Count(min=0, max=10**9),
            default=0,
            show_default=True,
            help="Lines to skip at the top of the file, before the header.",
        ),
        click.option(
            "--no-header",
            is_flag=True,
            help="The file has no header line; give every column by index.",
        ),
        click.option(
            "--topic",
            default=None,
            help="ROS bags: the sensor_msgs/msg/Imu topic (required when there are several).",
        ),
        click.option(
            "--time-source",
            type=click.Choice(["header", "record"]),
            default="header",
            show_default=True,
            help="ROS bags: header.stamp of each message, or the bag's record time.",
        ),
        click.option(
            "--allow-gaps",
            is_flag=True,
            help="Accept gaps in the timestamps (otherwise a gap is an error).",
        ),
        click.option(
            "--max-gap-factor",
            "max_interval_factor",
            type=Quantity(None, min=1.0, min_open=True, max=1e6),
            default=1.5,
            show_default=True,
            help="An interval longer than this many median intervals is a gap.",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _delimiter(text: str | None) -> str | None:
    if text is None:
        return ","
    key = text.strip().lower() if text.strip() else text
    if key in ("whitespace", "ws", "blank"):
        return None
    value = _DELIMITERS.get(key, text)
    if len(value) != 1:
        raise click.BadParameter(
            f"expected one character, 'tab' or 'whitespace', got {text!r}",
            param_hint="--delimiter",
        )
    return value


def layout_from_options(**kwargs: Any) -> LogLayout | None:
    """The :class:`LogLayout` the options describe, or ``None`` for plain EuRoC.

    Parameters
    ----------
    **kwargs
        The command's keyword arguments; those of :data:`OPTION_NAMES` are used, the
        rest ignored. Missing ones take their defaults.

    Raises
    ------
    click.BadParameter
        A malformed column list or delimiter, or an inconsistent combination.
    """
    time_column = kwargs.get("time_column")
    gyro_text = kwargs.get("gyro_columns")
    accel_text = kwargs.get("accel_columns")
    temperature = kwargs.get("temperature_column")
    time_unit = kwargs.get("time_unit")
    gyro_unit = kwargs.get("gyro_unit")
    accel_unit = kwargs.get("accel_unit")
    delimiter_text = kwargs.get("delimiter")
    comment = kwargs.get("comment")
    skip_rows = int(kwargs.get("skip_rows") or 0)
    no_header = bool(kwargs.get("no_header"))
    topic = kwargs.get("topic")
    time_source: TimeSource = "record" if kwargs.get("time_source") == "record" else "header"
    given = [
        time_column,
        gyro_text,
        accel_text,
        temperature,
        time_unit,
        gyro_unit,
        accel_unit,
        delimiter_text,
        comment,
        topic,
    ]
    if (
        all(v is None for v in given)
        and skip_rows == 0
        and not no_header
        and time_source == "header"
    ):
        return None
    accel: Triple = ACCEL_COLUMNS
    if accel_text is not None:
        parsed = _triple(accel_text, "--accel-columns")
        if parsed is None:
            raise click.BadParameter(
                "an IMU log needs accelerometer columns", param_hint="--accel-columns"
            )
        accel = parsed
    gyro: Triple | None = GYRO_COLUMNS
    gyro_optional = False
    if gyro_text is not None:
        gyro = _triple(gyro_text, "--gyro-columns")
    elif accel_text is not None:
        gyro = None
    else:
        gyro_optional = True
    temperature_column: Column | None
    if temperature is not None:
        temperature_column = _column(temperature)
        temperature_optional = False
    else:
        temperature_column = TEMPERATURE_COLUMN
        temperature_optional = True
    try:
        return LogLayout(
            time_column=TIMESTAMP_COLUMN if time_column is None else _column(time_column),
            accel_columns=accel,
            gyro_columns=gyro,
            temperature_column=None if no_header and temperature is None else temperature_column,
            gyro_optional=gyro_optional and not no_header,
            temperature_optional=temperature_optional,
            time_unit=time_unit or "ns",
            gyro_unit=gyro_unit or "rad/s",
            accel_unit=accel_unit or "m/s^2",
            delimiter=_delimiter(delimiter_text),
            comment=comment,
            skip_rows=skip_rows,
            header=not no_header,
            topic=topic,
            time_source=time_source,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc


def read_kwargs(**kwargs: Any) -> dict[str, Any]:
    """Keyword arguments of :func:`imucal.io.readers.read_log` from the options.

    Returns
    -------
    dict
        ``layout``, ``allow_gaps`` and ``max_interval_factor``.
    """
    return {
        "layout": layout_from_options(**kwargs),
        "allow_gaps": bool(kwargs.get("allow_gaps")),
        "max_interval_factor": float(kwargs.get("max_interval_factor") or 1.5),
    }

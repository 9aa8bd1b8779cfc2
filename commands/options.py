"""Options, option types and error handling shared by the subcommands.

Conventions every command follows (checked by ``tests/test_cli_interface.py``, which
walks every option of every command):

- A number with a physical unit says its unit in the option name, as a suffix:
  ``--initial-rest-s``, ``--rate-hz``, ``--time-tolerance-ns``, ``--sigma-placement-m``,
  ``--latitude-deg``, ``--gravity-m-s2`` (see :data:`UNIT_SUFFIXES`). Its type is
  :class:`Quantity` (rejects nan and inf; ``--help`` shows the range and unit).
  Dimensionless numbers and counts use :class:`Quantity` with ``unit=None`` or
  :class:`Count`.
- Old option names stay accepted as hidden aliases (:func:`option` with
  ``aliases=``); giving both the new and the old name is a usage error.
- Commands are made with :func:`command` (class :class:`ImucalCommand`): errors a user
  can cause end in ``Error: ...`` and exit status 1 (bad input) or 2 (usage), anything
  unexpected in one line and a hint to rerun with ``--debug``; a failed run removes the
  files it created (:func:`imucal.io.atomic.output_run`).

Adding an option to a command stays a local change: one decorator line.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from imucal.errors import ImucalError

F = TypeVar("F", bound=Callable[..., Any])

#: unit -> option-name suffix (the unit as written in help and metavar -> ``-suffix``)
UNIT_SUFFIXES: dict[str, str] = {
    "s": "-s",
    "ms": "-ms",
    "us": "-us",
    "ns": "-ns",
    "h": "-h",
    "Hz": "-hz",
    "m": "-m",
    "m/s": "-m-s",
    "m/s^2": "-m-s2",
    "deg": "-deg",
    "deg/s": "-deg-s",
    "rad": "-rad",
    "rad/s": "-rad-s",
}

_ALIAS_PREFIX = "alias__"
DEBUG_ENV = "IMUCAL_DEBUG"
"""Environment variable: when set to 1, unexpected errors show their traceback."""


# ------------------------------------------------------------------------------ types


class Quantity(click.FloatRange):
    """A finite real number in a range, with its unit.

    nan and inf are refused (exit status 2, naming the option); ``--help`` shows the
    range (``x>0``, ``finite``) and the unit.

    Parameters
    ----------
    unit
        Unit as written for people (a key of :data:`UNIT_SUFFIXES`), or ``None`` for a
        dimensionless number (a factor, a ratio) or a value in the log's own units.
    min, max, min_open, max_open
        As for :class:`click.FloatRange`.
    """

    name = "number"

    def __init__(
        self,
        unit: str | None,
        min: float | None = None,
        max: float | None = None,
        *,
        min_open: bool = False,
        max_open: bool = False,
    ) -> None:
        super().__init__(min=min, max=max, min_open=min_open, max_open=max_open)
        self.unit = unit

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.strip().lower().lstrip("+-") in (
            "nan",
            "inf",
            "infinity",
        ):
            self.fail(f"{value!r} is not a finite number ({self._describe_range()})", param, ctx)
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number ({self._describe_range()})", param, ctx)
        return number

    def _describe_range(self) -> str:
        text = super()._describe_range() if (self.min, self.max) != (None, None) else "finite"
        return text if self.unit is None else f"{text}, {self.unit}"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "NUMBER" if self.unit is None else _unit_metavar(self.unit)

    def __repr__(self) -> str:
        return f"Quantity({self.unit!r}, {self._describe_range()})"


def _unit_metavar(unit: str) -> str:
    return {
        "s": "SECONDS",
        "ms": "MS",
        "us": "US",
        "ns": "NS",
        "h": "HOURS",
        "Hz": "HZ",
        "m": "METRES",
        "deg": "DEG",
    }.get(unit, unit.upper().replace("/", "_").replace("^", ""))


class Count(click.IntRange):
    """A whole number in a range (samples, poses, bits, a seed); ``--help`` shows it.

    Parameters
    ----------
    min, max
        Bounds (inclusive unless ``min_open``/``max_open``).
    unit
        Unit of a count that has one (``"ns"`` for a tolerance in integer
        nanoseconds), else ``None``.
    """

    name = "integer"

    def __init__(
        self,
        min: int | None = None,
        max: int | None = None,
        *,
        unit: str | None = None,
        min_open: bool = False,
        max_open: bool = False,
    ) -> None:
        super().__init__(min=min, max=max, min_open=min_open, max_open=max_open)
        self.unit = unit

    def _describe_range(self) -> str:
        text = super()._describe_range() if (self.min, self.max) != (None, None) else "integer"
        return text if self.unit is None else f"{text}, {self.unit}"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "INTEGER" if self.unit is None else _unit_metavar(self.unit)


SEED = Count(0, 2**32 - 1)
"""Type of every ``--seed``: numpy seeds are 0 .. 2^32 - 1."""


# ------------------------------------------------------------------------------ options


def option(*decls: str, aliases: Sequence[str] = (), **kwargs: Any) -> Callable[[F], F]:
    """:func:`click.option` plus hidden ``aliases`` (old names that still work).

    The alias takes the same type; when given it sets the option (giving both is a
    usage error). Needs the command to be an :class:`ImucalCommand`.
    """

    def decorate(func: F) -> F:
        main = click.Option(decls, **kwargs)
        for alias in aliases:
            extra = {
                k: v for k, v in kwargs.items() if k in ("type", "is_flag", "multiple", "nargs")
            }
            click.option(
                alias,
                f"{_ALIAS_PREFIX}{main.name}",
                hidden=True,
                default=None,
                expose_value=True,
                **extra,
            )(func)
        click.option(*decls, **kwargs)(func)
        return func

    return decorate


def quantity(
    name: str,
    unit: str | None,
    *,
    min: float | None = None,
    max: float | None = None,
    min_open: bool = False,
    max_open: bool = False,
    default: float | None = None,
    help: str,
    aliases: Sequence[str] = (),
    dest: str | None = None,
) -> Callable[[F], F]:
    """A numeric option of type :class:`Quantity` (default shown in ``--help``)."""
    decls = (name,) if dest is None else (name, dest)
    return option(
        *decls,
        type=Quantity(unit, min, max, min_open=min_open, max_open=max_open),
        default=default,
        show_default=default is not None,
        help=help,
        aliases=aliases,
    )


def duration_option(
    name: str,
    *,
    default: float | None,
    help: str,
    min_open: bool = True,
    max: float | None = None,
    aliases: Sequence[str] = (),
    dest: str | None = None,
) -> Callable[[F], F]:
    """A duration in seconds (``--...-s``): > 0, or >= 0 with ``min_open=False``."""
    return quantity(
        name,
        "s",
        min=0,  # shown as "x>0, s"
        min_open=min_open,
        max=max,
        default=default,
        dest=dest,
        aliases=aliases,
        help=help,
    )


def count_option(
    name: str, *, min: int, max: int | None = None, default: int, help: str
) -> Callable[[F], F]:
    """A whole-number option of type :class:`Count` (default shown in ``--help``)."""
    return click.option(name, type=Count(min, max), default=default, show_default=True, help=help)


def jobs_option(help: str) -> Callable[[F], F]:
    """``--jobs N``: worker processes, >= 1 (default 1: in this process)."""
    return count_option("--jobs", min=1, default=1, help=help)


def report_written(paths: Sequence[Path]) -> None:
    """A ``wrote PATH`` progress line per file written."""
    for path in paths:
        progress(f"wrote {path}")


def rate_option(help: str = "Sampling rate.", *, dest: str = "rate_hz") -> Callable[[F], F]:
    """``--rate-hz`` (old name ``--rate``): a sampling rate, 0 < rate <= 100 kHz."""
    return quantity(
        "--rate-hz",
        "Hz",
        min=0.0,
        min_open=True,
        max=1e5,
        default=100.0,
        dest=dest,
        aliases=("--rate",),
        help=help,
    )


def initial_rest_option(
    default: float | None, help: str, *, dest: str = "initial_rest_s"
) -> Callable[[F], F]:
    """``--initial-rest-s`` (old name ``--initial-rest``): the rest (Tinit) at the start of
    a log, s, 0 < value <= 10^6."""
    return quantity(
        "--initial-rest-s",
        "s",
        min=0.0,
        min_open=True,
        max=1e6,
        default=default,
        dest=dest,
        aliases=("--initial-rest",),
        help=help,
    )


def time_tolerance_option(help: str) -> Callable[[F], F]:
    """``--time-tolerance-ns`` (old name ``--time-tolerance``): integer ns, >= 0."""
    return option(
        "--time-tolerance-ns",
        "time_tolerance",
        type=Count(min=0, max=10**12, unit="ns"),
        default=0,
        show_default=True,
        aliases=("--time-tolerance",),
        help=help,
    )


def adc_bits_option(help: str) -> Callable[[F], F]:
    """``--adc-bits``: a converter resolution, 6 to 24 bits (default: none)."""
    return click.option("--adc-bits", type=Count(6, 24), default=None, help=help)


def assume_units_option(help: str) -> Callable[[F], F]:
    """``--assume-units``: skip the check that the values fit their units (a flag)."""
    return option("--assume-units", is_flag=True, help=help)


def force_option(func: F) -> F:
    """``--force``: overwrite existing outputs."""
    return click.option("--force", is_flag=True, help="Overwrite existing outputs.")(func)


def output_option(*, help: str, required: bool = True, file_okay: bool = True) -> Callable[[F], F]:
    """``-o/--output PATH``."""

    def decorate(func: F) -> F:
        return click.option(
            "-o",
            "--output",
            type=click.Path(path_type=Path, dir_okay=True, file_okay=file_okay),
            required=required,
            help=help,
        )(func)

    return decorate


def seed_option(func: F) -> F:
    """``--seed``: the random seed (0 .. 2^32 - 1)."""
    return click.option("--seed", type=SEED, default=0, show_default=True, help="Random seed.")(
        func
    )


def unit_names_option(default: str, help: str) -> Callable[[F], F]:
    """``--units A,B,...``: distinct unit names, each checked by :mod:`imucal.names`."""
    return click.option(
        "--units", default=default, show_default=True, callback=parse_unit_names, help=help
    )


def parse_unit_names(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    """Callback of :func:`unit_names_option`: split, check each name, refuse repeats."""
    names = tuple(n.strip(" ") for n in value.split(",") if n.strip(" "))
    if not names or len(set(names)) != len(names):
        raise click.BadParameter(f"expected distinct comma-separated unit names, got {value!r}")
    for name in names:
        check_name_option(name, "unit", param)
    return names


def check_name_option(value: str, what: str, param: click.Parameter | str | None) -> str:
    """``value`` checked by the name rule, as a usage error naming the option."""
    from imucal.errors import InputError
    from imucal.names import check_name

    try:
        return check_name(value, what)
    except InputError as exc:
        if isinstance(param, click.Parameter):
            raise click.BadParameter(exc.message, param=param) from None
        raise click.BadParameter(exc.message, param_hint=param) from None


def name_callback(what: str) -> Callable[[click.Context, click.Parameter, Any], Any]:
    """A click callback checking an optional name option (``--unit``, ``--body``)."""

    def callback(ctx: click.Context, param: click.Parameter, value: Any) -> Any:
        return None if value is None else check_name_option(value, what, param)

    return callback


def check_outputs(
    outputs: Mapping[str, Sequence[Path | None]],
    inputs: Sequence[Path],
    *,
    output_folders: Mapping[str, Path | None] | None = None,
) -> None:
    """Refuse, as a usage error, outputs that are inputs or share a path (resolved once).

    See :func:`imucal.io.atomic.check_paths`; ``None`` entries are skipped.
    """
    from imucal.errors import OutputError
    from imucal.io.atomic import check_paths

    try:
        check_paths(
            {k: [p for p in v if p is not None] for k, v in outputs.items()},
            inputs,
            output_folders={k: v for k, v in (output_folders or {}).items() if v is not None},
        )
    except OutputError as exc:
        raise click.UsageError(str(exc)) from exc


# ------------------------------------------------------------------------------ errors


def _debug_requested() -> bool:
    if os.environ.get(DEBUG_ENV, "") not in ("", "0"):
        return True
    ctx = click.get_current_context(silent=True)
    while ctx is not None:
        if ctx.meta.get("imucal.debug") or ctx.params.get("debug"):
            return True
        ctx = ctx.parent
    return False


def _one_line(text: str, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit] + "..."


def report_unexpected(exc: BaseException) -> None:
    """Print an unexpected error as one line plus the ``--debug`` hint (or the
    traceback when debugging)."""
    if _debug_requested():
        traceback.print_exception(exc)
    where = ""
    if isinstance(exc, OSError) and exc.filename:
        where = f"{exc.filename}: "
    click.echo(f"Error: {where}unexpected {type(exc).__name__}: {_one_line(str(exc))}", err=True)
    if not _debug_requested():
        click.echo(
            "(this is a bug or an input imucal does not check yet; rerun with "
            "`imucal --debug ...` to see the traceback)",
            err=True,
        )


def run_guarded(func: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Call ``func`` the way every command runs: outputs whole or not at all, errors
    as messages and exit statuses (1 bad input, 2 usage), never a traceback."""
    from imucal.io.atomic import output_run

    with output_run():
        try:
            return func(*args, **kwargs)
        except ImucalError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(1)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except OSError as exc:
            name = f"{exc.filename}: " if exc.filename else ""
            click.echo(f"Error: {name}{exc.strerror or exc}", err=True)
            sys.exit(1)
        except RecursionError:
            click.echo("Error: input nested too deeply to process", err=True)
            sys.exit(1)
        except MemoryError:
            click.echo("Error: out of memory (the input is too large)", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("Interrupted; partial outputs removed.", err=True)
            sys.exit(130)
        except Exception as exc:
            if _debug_requested():
                raise
            report_unexpected(exc)
            sys.exit(1)


def handle_errors(func: F) -> F:
    """Run the command body through :func:`run_guarded` (usable on any click command)."""
    if getattr(func, "_imucal_guarded", False):
        return func

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        return run_guarded(func, *args, **kwargs)

    wrapper._imucal_guarded = True  # type: ignore[attr-defined]
    return cast(F, wrapper)


class ImucalCommand(click.Command):
    """A command with imucal's conventions: hidden old option names (aliases), a hidden
    ``--debug`` flag, and :func:`handle_errors` around its body."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        callback = kwargs.get("callback")
        if callback is not None:
            kwargs["callback"] = handle_errors(callback)
        super().__init__(*args, **kwargs)
        self.params.append(
            click.Option(
                ["--debug"],
                is_flag=True,
                hidden=True,
                expose_value=False,
                help="Show the traceback of an unexpected error.",
                callback=_set_debug,
            )
        )

    def invoke(self, ctx: click.Context) -> Any:
        for key in [k for k in ctx.params if k.startswith(_ALIAS_PREFIX)]:
            value = ctx.params.pop(key)
            target = key[len(_ALIAS_PREFIX) :]
            if value is None or value == () or value is False:
                continue
            source = ctx.get_parameter_source(target)
            if source is click.core.ParameterSource.COMMANDLINE:
                raise click.UsageError(
                    f"{_flag(self, target)} is given twice (once under its old name)", ctx
                )
            ctx.params[target] = value
        return super().invoke(ctx)


def _flag(command: click.Command, name: str) -> str:
    for param in command.params:
        if param.name == name and isinstance(param, click.Option):
            return param.opts[-1]
    return name


def _set_debug(ctx: click.Context, param: click.Parameter, value: bool) -> bool:
    if value:
        ctx.meta["imucal.debug"] = True
    return value


Decorator = Callable[[Callable[..., Any]], click.Command]


def command(name: str | None = None, **kwargs: Any) -> Decorator:
    """``@click.command`` with class :class:`ImucalCommand`."""
    kwargs.setdefault("cls", ImucalCommand)
    return cast(Decorator, click.command(name, **kwargs))


def progress(message: str) -> None:
    """A progress line on stderr (never on stdout, which scripts may parse)."""
    click.echo(message, err=True)

"""Options and error handling shared by the subcommands."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from imucal.errors import ImucalError

F = TypeVar("F", bound=Callable[..., Any])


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


def handle_errors(func: F) -> F:
    """Turn :class:`ImucalError` into ``Error: message`` on stderr and exit status 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ImucalError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(1)

    return cast(F, wrapper)


def progress(message: str) -> None:
    """A progress line on stderr (never on stdout, which scripts may parse)."""
    click.echo(message, err=True)

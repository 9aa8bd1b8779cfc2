"""The ``imucal`` command group.

Subcommands are imported only when they run, so ``imucal --help`` answers fast: each is
registered here by module path and a one-line description.
"""

from __future__ import annotations

import importlib
from typing import Any

import click

from imucal import __version__

# name -> (module, attribute, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "info": ("commands.info", "info", "Validate IMU logs and print their summary."),
    "allan": (
        "commands.allan",
        "allan",
        "Allan deviation, noise terms, Gauss-Markov fit -> noise YAML.",
    ),
    "align": (
        "commands.align",
        "align",
        "Accelerometer/gyro calibration and A_mn -> calibration YAML.",
    ),
    "estimate": (
        "commands.estimate",
        "estimate",
        "Joint-constrained EKF on a mechanism -> states, summary.",
    ),
    "identify": ("commands.identify", "identify", "Joint axes and vectors from a recording."),
    "simulate": (
        "commands.simulate",
        "simulate",
        "Simulate logs with known truth (static, multipos, pendulum).",
    ),
    "pipeline": (
        "commands.pipeline",
        "pipeline",
        "Run allan, align and estimate end to end with a report.",
    ),
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        available = [name for name, (module, _, _) in SUBCOMMANDS.items() if _module_exists(module)]
        return sorted(set(available) | set(super().list_commands(ctx)))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in SUBCOMMANDS:
            module_name, attr, _ = SUBCOMMANDS[cmd_name]
            if not _module_exists(module_name):
                return None
            command = getattr(importlib.import_module(module_name), attr)
            assert isinstance(command, click.Command)
            return command
        return super().get_command(ctx, cmd_name)

    def invoke(self, ctx: click.Context) -> Any:
        """Run the subcommand; the last resort: anything unexpected that escapes it (an
        import error, a bug) ends in one line and the ``--debug`` hint, exit status 1."""
        from commands.options import run_guarded

        return run_guarded(super().invoke, ctx)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [
            (name, SUBCOMMANDS[name][2]) for name in self.list_commands(ctx) if name in SUBCOMMANDS
        ]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _module_exists(module_name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module_name) is not None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="imucal")
@click.option(
    "--debug",
    is_flag=True,
    help="Show the full traceback of an unexpected error (also: IMUCAL_DEBUG=1).",
)
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """imucal: characterise, calibrate and track MEMS inertial sensors on mechanisms.

    Units are SI everywhere (s, m, rad, m/s², rad/s); timestamps are integer ns.
    Exit status 0 on success, 1 when an input cannot be used, 2 for wrong usage.
    """
    if debug:
        ctx.meta["imucal.debug"] = True


def main() -> None:
    """Console-script entry point."""
    try:
        cli(prog_name="imucal")
    except SystemExit as exc:
        from imucal.runtime import exit_now

        exit_now(exc.code)  # a lean command (estimate) ends here, without finalisation
        raise

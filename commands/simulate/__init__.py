"""``imucal simulate``: logs with known truth, one module per kind of run."""

from __future__ import annotations

import importlib
import importlib.util

import click

# name -> (module, attribute, one-line help)
KINDS: dict[str, tuple[str, str, str]] = {
    "static": (
        "commands.simulate.static",
        "static",
        "A unit at rest (Allan input); truth as noise YAML.",
    ),
    "multipos": (
        "commands.simulate.multipos",
        "multipos",
        "Units on one body in N static poses; truth as calibration YAML.",
    ),
    "pendulum": (
        "commands.simulate.pendulum",
        "pendulum",
        "The paper's 2-DoF pendulum: 4 units, encoders, mechanism YAML, truth.",
    ),
}


class _LazyKinds(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return [k for k, (m, _, _) in KINDS.items() if importlib.util.find_spec(m) is not None]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in KINDS or importlib.util.find_spec(KINDS[cmd_name][0]) is None:
            return None
        module, attr, _ = KINDS[cmd_name]
        command = getattr(importlib.import_module(module), attr)
        assert isinstance(command, click.Command)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(k, KINDS[k][2]) for k in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=_LazyKinds)
def simulate() -> None:
    """Simulate IMU logs with known truth (deterministic for a given --seed)."""

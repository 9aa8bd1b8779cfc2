"""One interface (issue 13): every option of every command follows the conventions of
``commands/options.py``. The test walks the commands, so an option added later is
checked too:

- long names are lower-case words joined by ``-``; every option has help text;
- every number is a :class:`~commands.options.Quantity` or
  :class:`~commands.options.Count` (so nan and inf are refused and ``--help`` states
  the range); a number with a unit carries it as the suffix of its name (``-s``,
  ``-hz``, ``-m``, ``-deg`` ...);
- one name means one thing: options of the same name in several commands have the
  same type and unit;
- hidden aliases (old names) point at an option of the command and still work.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator

import click
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from commands.main import cli
from commands.options import UNIT_SUFFIXES, Count, Quantity


def _commands(group: click.Group = cli, prefix: str = "") -> Iterator[tuple[str, click.Command]]:
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        assert command is not None, name
        path = f"{prefix}{name}"
        if isinstance(command, click.Group):
            yield from _commands(command, path + " ")
        else:
            yield path, command


COMMANDS = dict(_commands())
OPTIONS = [
    (path, option)
    for path, command in COMMANDS.items()
    for option in command.params
    if isinstance(option, click.Option) and not option.hidden
]
NUMERIC = [(p, o) for p, o in OPTIONS if isinstance(o.type, click.types._NumberParamTypeBase)]


def _id(item: tuple[str, click.Option]) -> str:
    return f"{item[0]} {item[1].opts[-1]}"


def test_every_command_is_walked() -> None:
    assert {"info", "allan", "align", "estimate", "pipeline", "simulate static"} <= set(COMMANDS)
    assert len(NUMERIC) >= 25


@pytest.mark.parametrize("item", OPTIONS, ids=[_id(i) for i in OPTIONS])
def test_option_names_and_help(item: tuple[str, click.Option]) -> None:
    path, option = item
    long = [o for o in option.opts + option.secondary_opts if o.startswith("--")]
    assert long, f"{path}: {option.opts} has no long name"
    for name in long:
        assert re.fullmatch(r"--[a-z0-9]+(-[a-z0-9]+)*", name), f"{path}: {name}"
    assert option.help and option.help.strip(), f"{path} {long[0]}: no help"
    if "--output" in long:
        assert "-o" in option.opts, f"{path}: --output without -o"


@pytest.mark.parametrize("item", NUMERIC, ids=[_id(i) for i in NUMERIC])
def test_numeric_options_are_finite_ranged_and_name_their_unit(
    item: tuple[str, click.Option],
) -> None:
    path, option = item
    name = option.opts[-1]
    assert isinstance(option.type, (Quantity, Count)), (
        f"{path} {name}: use commands.options.Quantity/Count (rejects nan/inf, shows the "
        f"range), not {option.type!r}"
    )
    unit = option.type.unit
    if unit is not None:
        assert unit in UNIT_SUFFIXES, f"{path} {name}: unknown unit {unit!r}"
        assert name.endswith(UNIT_SUFFIXES[unit]), (
            f"{path} {name}: a value in {unit} is named ...{UNIT_SUFFIXES[unit]}"
        )
    ctx = click.Context(COMMANDS[path])
    extra = option.get_help_extra(ctx)
    assert "range" in extra, f"{path} {name}: --help must state the range"
    if unit is not None:
        assert unit in extra["range"], f"{path} {name}: --help must state the unit"
    if isinstance(option.type, Quantity):
        for text in ("nan", "NaN", "inf", "-inf", "+Infinity", "1e999"):
            with pytest.raises(click.BadParameter):
                option.type.convert(text, option, ctx)


def test_one_name_one_meaning() -> None:
    seen: dict[str, tuple[str, str]] = {}
    for path, option in OPTIONS:
        kind = type(option.type).__name__
        unit = getattr(option.type, "unit", None)
        signature = f"{kind}:{unit}"
        for name in option.opts:
            if name in seen and name not in ("--plot",):
                other_path, other = seen[name]
                assert other == signature, f"{name}: {other_path} {other} vs {path} {signature}"
            seen.setdefault(name, (path, signature))


def test_seed_options_share_one_range() -> None:
    seeds = [o for _, o in OPTIONS if o.name == "seed"]
    assert seeds
    for option in seeds:
        assert isinstance(option.type, Count)
        assert (option.type.min, option.type.max) == (0, 2**32 - 1)


def test_hidden_aliases_point_at_an_option() -> None:
    for path, command in COMMANDS.items():
        names = {p.name for p in command.params}
        for param in command.params:
            if param.name and param.name.startswith("alias__"):
                assert isinstance(param, click.Option) and param.hidden
                assert param.name.removeprefix("alias__") in names, f"{path} {param.opts}"


QUANTITIES = [(p, o) for p, o in NUMERIC if isinstance(o.type, Quantity)]


@settings(max_examples=300, deadline=None)
@given(
    index=st.integers(min_value=0, max_value=max(len(QUANTITIES) - 1, 0)),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.floats(allow_nan=True, allow_infinity=True).map(str),
        st.text(max_size=12),
    ),
)
def test_quantity_values_are_finite_in_range_or_refused(index: int, value: str) -> None:
    path, option = QUANTITIES[index]
    assert isinstance(option.type, Quantity)
    ctx = click.Context(COMMANDS[path])
    try:
        number = option.type.convert(value, option, ctx)
    except click.BadParameter:
        return
    assert math.isfinite(number)
    low, high = option.type.min, option.type.max
    if low is not None:
        assert number > low if option.type.min_open else number >= low
    if high is not None:
        assert number < high if option.type.max_open else number <= high


def test_old_names_still_work(tmp_path: object) -> None:
    runner = CliRunner()
    out = f"{tmp_path}/s"
    result = runner.invoke(
        cli, ["simulate", "static", "--hours", "0.0005", "--rate", "10", "-o", out]
    )
    assert result.exit_code == 0, result.stderr
    from imucal.io.readers import read_log

    log = read_log(__import__("pathlib").Path(out) / "imu0.csv")
    assert log.n_samples == 18  # 1.8 s at 10 Hz
    both = runner.invoke(
        cli, ["simulate", "static", "--hours", "1", "--duration-h", "1", "-o", out + "2"]
    )
    assert both.exit_code == 2
    assert "--duration-h" in both.stderr


def test_help_states_ranges_and_units() -> None:
    result = CliRunner().invoke(cli, ["align", "--help"])
    text = " ".join(result.output.split())
    assert "--initial-rest-s SECONDS" in text
    assert "--initial-rest " not in text  # the alias is hidden
    assert "x>0, s" in text

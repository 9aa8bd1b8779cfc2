"""Every ``imucal`` command line in README.md and docs/*.md is a valid command (known
subcommand, known options, values in range), and its input files exist in the project
or are written by an earlier line of the same page; the README's command lines run as
written on the bundled ``sample_logs/`` (the ``slow`` test).

A line with placeholders (``LOG...``, ``[--plot PNG]``) is a synopsis and is only parsed
for its subcommand. Lines that read a user's own files, which the project does not ship,
are listed in :data:`USER_FILES` with the reason.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from commands.main import SUBCOMMANDS, cli

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: file names that stand for a user's own logs in examples of other layouts
USER_FILES = {
    "xsens.txt": "docs/logs.md: an Xsens export (tests/test_io_layouts.py makes one)",
    "imu.csv": "docs/logs.md: a mavlogdump export (tests/test_io_layouts.py makes one)",
    "plain.txt": "docs/logs.md: a plain text log (tests/test_io_layouts.py makes one)",
    "lab/2026-12-13": "docs/pipeline.md: a folder of the user's own",
    "clock.csv": "docs/allan.md: a non-IMU series (tests/test_allan_real_shaped.py runs one)",
}


def _command_lines(page: Path) -> list[tuple[int, str]]:
    """(line number, command) of every ``imucal`` line in the page's code blocks, with
    continuation lines joined and trailing comments dropped."""
    out: list[tuple[int, str]] = []
    in_block = False
    pending: list[str] = []
    start = 0
    variables: dict[str, str] = {}
    for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1):
        if line.lstrip().startswith("```"):
            in_block = not in_block
            continue
        if not in_block:
            continue
        text = line.strip()
        assignment = re.match(r"([a-z_]+)=([^ ;]+);", text)
        if assignment:
            variables[assignment.group(1)] = assignment.group(2)
        for name, value in variables.items():
            text = text.replace(f"${name}", value)
        if pending:
            pending.append(text.rstrip("\\").strip())
            if not text.endswith("\\"):
                out.append((start, " ".join(pending)))
                pending = []
            continue
        words = text.split()
        if (
            len(words) > 1
            and words[0] == "imucal"
            and words[1] in SUBCOMMANDS
            and not text.endswith(":")
            and not re.match(r"imucal [a-z_]+ +[0-9.]+ ", text)
        ):
            text = re.sub(r"\s+#.*$", "", text)
            if text.endswith("\\"):
                pending, start = [text.rstrip("\\").strip()], number
            else:
                out.append((number, text))
    return out


LINES = [(page, number, text) for page in PAGES for number, text in _command_lines(page)]


def _is_synopsis(args: list[str]) -> bool:
    return any(
        a.endswith("...") or a.startswith("[") or re.fullmatch(r"[A-Z][A-Z_]*", a) for a in args
    )


def _resolve(args: list[str]) -> tuple[click.Command, str, list[str]]:
    command: click.Command = cli
    name = "imucal"
    ctx = click.Context(cli)
    while isinstance(command, click.Group):
        if not args or args[0].startswith("-"):
            break
        sub = command.get_command(ctx, args[0])
        assert sub is not None, f"unknown command {args[0]!r}"
        command, name, args = sub, args[0], args[1:]
    return command, name, args


def test_pages_have_command_lines() -> None:
    readme = [t for p, _, t in LINES if p.name == "README.md"]
    assert len(readme) >= 6
    assert {t.split()[1] for t in readme} >= {"info", "allan", "align", "estimate", "pipeline"}


@pytest.mark.parametrize("page, number, text", LINES, ids=[f"{p.name}:{n}" for p, n, _ in LINES])
def test_command_line_is_valid(page: Path, number: int, text: str) -> None:
    args = shlex.split(text)[1:]
    command, name, rest = _resolve(args)
    if _is_synopsis(rest):
        return
    expanded: list[str] = []
    for arg in rest:
        matches = sorted(ROOT.glob(arg)) if "*" in arg else []
        if matches:
            expanded.extend(str(m.relative_to(ROOT)) for m in matches)
        else:
            expanded.append(arg)
    try:
        ctx = command.make_context(name, list(expanded))
    except click.UsageError as exc:
        pytest.fail(f"{page.name}:{number}: {text}\n{exc.format_message()}")
    # inputs: the arguments that name files must exist or come from an earlier line
    earlier = _outputs_before(page, number)
    for param in command.params:
        if not isinstance(param, click.Argument):
            continue
        values = ctx.params.get(param.name or "")
        for value in values if isinstance(values, tuple) else [values]:
            if value is None:
                continue
            rel = str(value)
            if rel in USER_FILES or (ROOT / rel).exists():
                continue
            assert any(rel.startswith(o) for o in earlier), (
                f"{page.name}:{number}: {rel} does not exist in the project and no earlier "
                "line writes it"
            )


def _outputs_before(page: Path, number: int) -> list[str]:
    outs = []
    for p, n, text in LINES:
        if p == page and n < number:
            args = shlex.split(text)
            for flag in ("-o", "--output"):
                if flag in args:
                    outs.append(args[args.index(flag) + 1].rstrip("/"))
    return outs


README_LINES = [t for p, _, t in LINES if p.name == "README.md"]


@pytest.mark.slow
def test_readme_commands_run_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's lines, in order, in a folder that holds ``sample_logs/`` (a link to
    the project's): each exits 0 and writes what it says."""
    (tmp_path / "sample_logs").symlink_to(ROOT / "sample_logs")
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    for text in README_LINES:
        args = shlex.split(text)[1:]
        if args[0] == "pipeline":
            args.append("--no-plots")  # the figures are checked by test_pipeline_sample_logs
        result = runner.invoke(cli, args)
        assert result.exit_code == 0, f"{text}\n{result.stderr}"
    for written in (
        "out/noise/imu0.yaml",
        "out/noise/imu0.png",
        "out/calibration.yaml",
        "out/estimate/summary.yaml",
        "out/simulated/mechanism.yaml",
        "out/pipeline/manifest.yaml",
    ):
        assert (tmp_path / written).is_file(), written

"""Every ``imucal`` command line in README.md and docs/*.md is a valid command (known
subcommand, known options, values in range), and its input files exist in the project
or are written by an earlier line of the same page; and every such line runs as written
on the bundled ``sample_logs/`` (the ``slow`` tests), page by page in a folder of its
own that holds ``sample_logs/`` (a link to the project's), each line exiting 0 and
writing its ``-o`` output.

A line with placeholders (``LOG...``, ``[--plot PNG]``) is a synopsis and is only parsed
for its subcommand. Lines that read a user's own files, which the project does not ship,
are listed in :data:`USER_FILES`: they run on a small generated file of the layout the
page describes (:data:`FEEDS`), or are only parsed, with the reason (:data:`NOT_RUN`).
Shell lines of the same code blocks (the ``sed`` of docs/pipeline.md) run in bash.

To stay fast, the README's lines run once (a module fixture) and are reused: a line of
another page that is a README line is not run again (its outputs are copied), and a
``pipeline`` line writes into the README pipeline's output folder (through a link), so
that it re-runs with every step's inputs unchanged (the full run is the README's).
Pipelines run with ``--no-plots`` (the figures are checked by
``tests/test_pipeline_sample_logs.py``).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np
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
    "mechanism.yaml": "docs/identify.md: the mechanism file identify writes from a sketch",
}


def _write_clock(folder: Path) -> None:
    """docs/allan.md's non-IMU series: 20 000 s of white frequency noise at 1 Hz."""
    rng = np.random.default_rng(0)
    y = 0.5 + 1e-3 * rng.standard_normal(20_000)
    rows = "".join(f"{k},{v:.17g},{v:.17g},{v:.17g}\n" for k, v in enumerate(y.tolist()))
    (folder / "clock.csv").write_text("t_s,y1,y2,y3\n" + rows)


def _write_layout_examples(folder: Path) -> None:
    """docs/logs.md's Xsens, mavlogdump and plain-text exports (tests/test_io_layouts.py)."""
    from test_io_layouts import MAVLOGDUMP, PLAIN, XSENS

    (folder / "xsens.txt").write_text(XSENS)
    (folder / "imu.csv").write_text(MAVLOGDUMP)
    (folder / "plain.txt").write_text(PLAIN)


def _link_lab(folder: Path) -> None:
    """docs/pipeline.md's lab folder: the sample logs stand for a lab's own."""
    (folder / "lab").mkdir()
    (folder / "lab/2026-12-13").symlink_to(ROOT / "sample_logs")


#: user file -> what writes a stand-in of the right layout in the page's folder
FEEDS: dict[str, Callable[[Path], None]] = {
    "clock.csv": _write_clock,
    "xsens.txt": _write_layout_examples,
    "imu.csv": _write_layout_examples,
    "plain.txt": _write_layout_examples,
    "lab/2026-12-13": _link_lab,
}

#: "page:line" -> why that line is only parsed
NOT_RUN = {
    "identify.md:5": "estimates the mechanism file written by the synopsis line above it "
    "(from a sketch of the user's rig; tests/test_identify_*.py run identify, then estimate)",
}

#: shell commands of the docs' code blocks that the tests run (in bash)
SHELL_COMMANDS = ("sed",)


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
        a.endswith("...") or a.startswith("[") or re.fullmatch(r"[A-Z][A-Z_]+", a) for a in args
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


def _shell_lines(page: Path) -> list[tuple[int, str]]:
    """(line number, text) of the page's code-block lines whose command (after
    ``name=value;`` assignments) is one of :data:`SHELL_COMMANDS`, continuations joined."""
    out: list[tuple[int, str]] = []
    in_block = False
    pending: list[str] = []
    start = 0
    for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1):
        if line.lstrip().startswith("```"):
            in_block = not in_block
            continue
        text = line.strip()
        if pending:
            pending.append(text.rstrip("\\").strip())
            if not text.endswith("\\"):
                out.append((start, " ".join(pending)))
                pending = []
            continue
        command = re.sub(r"^([a-z_]+=[^ ;]+; *)+", "", text).split(" ", 1)[0]
        if in_block and command in SHELL_COMMANDS:
            if text.endswith("\\"):
                pending, start = [text.rstrip("\\").strip()], number
            else:
                out.append((number, text))
    return out


def _steps(page: Path) -> list[tuple[int, str, str]]:
    """The page's lines that run, in order: (line number, ``imucal`` or ``shell``, text)."""
    steps = [(n, "shell", t) for n, t in _shell_lines(page)]
    for p, number, text in LINES:
        if p != page or f"{page.name}:{number}" in NOT_RUN:
            continue
        if not _is_synopsis(shlex.split(text)[1:]):
            steps.append((number, "imucal", text))
    return sorted(steps)


def _output(args: list[str]) -> str | None:
    for flag in ("-o", "--output"):
        if flag in args:
            return args[args.index(flag) + 1]
    return None


def _run_step(folder: Path, kind: str, text: str, runner: CliRunner) -> None:
    """Run one line in ``folder`` (the current directory): exit 0 and its output written."""
    if kind == "shell":
        env = {**os.environ, "PWD": str(folder)}
        done = subprocess.run(
            ["bash", "-c", text], cwd=folder, env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, f"{text}\n{done.stderr}"
        return
    args = shlex.split(text)[1:]
    expanded: list[str] = []
    for arg in args:  # the shell's globbing
        matches = sorted(folder.glob(arg)) if "*" in arg else []
        expanded.extend([str(m.relative_to(folder)) for m in matches] or [arg])
    if args[0] == "pipeline":
        expanded.append("--no-plots")
    result = runner.invoke(cli, expanded)
    assert result.exit_code == 0, f"{text}\n{result.output}\n{result.stderr}"
    output = _output(args)
    if output is not None:
        assert (folder / output).exists(), f"{text}: {output} not written"


def _prepare(folder: Path, page: Path) -> None:
    (folder / "sample_logs").symlink_to(ROOT / "sample_logs")
    fed = set()
    for _, _, text in LINES:
        for name, feed in FEEDS.items():
            if feed not in fed and name in shlex.split(text) and page.name in USER_FILES[name]:
                feed(folder)
                fed.add(feed)


README = ROOT / "README.md"


@pytest.fixture(scope="module")
def readme_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder in which the README's lines have run, in order."""
    folder = tmp_path_factory.mktemp("readme")
    _prepare(folder, README)
    cwd = Path.cwd()
    os.chdir(folder)
    try:
        runner = CliRunner()
        for _, kind, text in _steps(README):
            _run_step(folder, kind, text, runner)
    finally:
        os.chdir(cwd)
    return folder


@pytest.mark.slow
def test_readme_commands_run_as_written(readme_run: Path) -> None:
    """The README's lines, in order: each exits 0 and writes what it says."""
    assert len(_steps(README)) >= 6
    for written in (
        "out/noise/imu0.yaml",
        "out/noise/imu0.png",
        "out/calibration.yaml",
        "out/estimate/summary.yaml",
        "out/simulated/mechanism.yaml",
        "out/pipeline/manifest.yaml",
        "out/pipeline/report.html",
    ):
        assert (readme_run / written).is_file(), written


DOC_PAGES = [p for p in PAGES if p != README and _steps(p)]


@pytest.mark.slow
@pytest.mark.parametrize("page", DOC_PAGES, ids=[p.name for p in DOC_PAGES])
def test_docs_commands_run_as_written(
    page: Path, readme_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each page's lines, in order, on the sample logs and the stand-ins of user files;
    README lines and the README pipeline's output are reused (see the module doc)."""
    _prepare(tmp_path, page)
    monkeypatch.chdir(tmp_path)
    readme = {text for _, _, text in _steps(README)}
    runner = CliRunner()
    for _, kind, text in _steps(page):
        args = shlex.split(text)[1:]
        output = _output(args)
        if text in readme:  # ran in the README's folder: its outputs, not a second run
            assert output is not None
            _copy(readme_run / output, tmp_path / output)
            continue
        if args[0] == "pipeline" and output is not None and not (tmp_path / output).exists():
            # the README pipeline's folder (a link: its manifest names the folder it was
            # written for, resolved), so that this run finds every step's inputs unchanged
            (tmp_path / output.rstrip("/")).symlink_to(readme_run / "out/pipeline")
        _run_step(tmp_path, kind, text, runner)


def _copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        shutil.copytree(source, target, symlinks=True, dirs_exist_ok=True)
    else:
        shutil.copy2(source, target)

"""Hostile and broken input (issue 11): every case ends in a clear message, exit status 1
(bad input) or 2 (usage), no traceback, and nothing outside the output folder changes.

Each case runs in a fresh folder ``tmp_path`` holding the inputs (``in/``), a canary
folder (``canary/``) and, for some, an ``outside/`` folder an attack aims at; the whole
folder except ``out/`` is compared before and after. Inputs are tiny logs (a few hundred
samples) made once per session, so the file runs in seconds; the cases that reach the
filter use a 4 s pendulum at 20 Hz.
"""

from __future__ import annotations

import copy
import gzip
import hashlib
import os
import re
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner, Result
from hypothesis import given, settings
from hypothesis import strategies as st

from commands.main import cli

HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
)


# ------------------------------------------------------------------------------ inputs


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``static/imu0.csv`` (72 s at 20 Hz), ``mp/imu0.csv, imu1.csv`` (12 poses at 20 Hz),
    ``pend/`` (a 4 s pendulum at 20 Hz: mechanism.yaml, run/, noise/)."""
    root = tmp_path_factory.mktemp("hostile-inputs")
    runner = CliRunner()
    for argv in (
        [
            "simulate", "static", "--duration-h", "0.02", "--rate-hz", "20",
            "-o", str(root / "static"),
        ],
        [
            "simulate", "multipos", "--poses", "12", "--rate-hz", "20", "--initial-rest-s", "5",
            "--pose-s", "2", "--move-s", "1", "-o", str(root / "mp"),
        ],
        [
            "simulate", "pendulum", "--duration-s", "4", "--rate-hz", "20", "--rest-s", "2",
            "--drive-s", "1", "-o", str(root / "pend"),
        ],
    ):  # fmt: skip
        result = runner.invoke(cli, argv)
        assert result.exit_code == 0, result.output + result.stderr
    return root


def _tree(root: Path, skip: str = "out") -> dict[str, str]:
    """Relative path -> content digest (or '<dir>') of everything under ``root`` except
    ``root/skip``."""
    out: dict[str, str] = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if rel == skip or rel.startswith(skip + "/"):
            continue
        if path.is_symlink():
            out[rel] = f"<link {path.readlink()}>"
        elif path.is_dir():
            out[rel] = "<dir>"
        else:
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@pytest.fixture
def box(inputs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh folder: ``in/`` (copies of the inputs), ``canary/``, ``outside/``; the
    working directory. ``out/`` is where outputs go."""
    shutil.copytree(inputs, tmp_path / "in")
    (tmp_path / "canary").mkdir()
    (tmp_path / "canary" / "keep.txt").write_text("canary\n")
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "secret.png").write_bytes(b"\x89PNG\r\n\x1a\nSECRET")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run(box: Path, argv: list[str], *, code: int, message: str | re.Pattern[str]) -> Result:
    """Invoke ``imucal argv`` in-process; check the exit status, that the message is on
    stderr, that no traceback or exception escaped, and that nothing outside ``out/``
    changed."""
    before = _tree(box)
    result = CliRunner().invoke(cli, argv, catch_exceptions=True)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{type(result.exception).__name__}: {result.exception}"
    )
    assert "Traceback" not in result.stderr + result.output
    assert result.exit_code == code, (result.exit_code, result.stderr, result.output)
    text = " ".join(result.stderr.split())
    if isinstance(message, re.Pattern):
        assert message.search(text), text
    else:
        assert message in text, text
    assert len(result.stderr) < 5000, "messages must stay short"
    assert _tree(box) == before, "something outside out/ changed"
    return result


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def _edit(path: Path, edit: Callable[[str], str]) -> None:
    path.write_text(edit(path.read_text(encoding="utf-8")), encoding="utf-8")


# ------------------------------------------------------------------------------ names


@pytest.mark.parametrize(
    "body",
    ["../../outside/evil", "/tmp/evil", "rod\n1", "rod1\n", ".hidden", "a" * 65, "<b>x</b>"],
)
def test_align_body_names_are_data_not_paths(box: Path, body: str) -> None:
    run(
        box,
        [
            "align", "in/mp/imu0.csv", "in/mp/imu1.csv", "--body", f"{body}=imu0,imu1",
            "-o", "out/cal.yaml", "--plot", "out/figs",
        ],
        code=2,
        message="body name",
    )  # fmt: skip
    assert not (box / "out").exists()


@pytest.mark.parametrize("kind", ["static", "multipos"])
@pytest.mark.parametrize("units", ["../../outside/evil", "/abs/evil", "imu0\nx: 1", "imu0,.."])
def test_simulate_unit_names_are_data_not_paths(box: Path, kind: str, units: str) -> None:
    run(box, ["simulate", kind, "--units", units, "-o", "out/sim"], code=2, message="unit name")
    assert not (box / "out").exists()


def test_simulate_multipos_body_name(box: Path) -> None:
    run(
        box,
        ["simulate", "multipos", "--body", "../x", "-o", "out/sim"],
        code=2,
        message="body name",
    )


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--unit", "imu0\naccelerometer_noise_density: 99.0", "unit name"),
        ("--unit", "imu0\n", "unit name"),
        ("--rostopic", "/imu0\naccelerometer_noise_density: 99.0", "ROS topic"),
    ],
)
def test_kalibr_yaml_cannot_be_injected(box: Path, option: str, value: str, message: str) -> None:
    run(
        box,
        [
            "allan", "in/static/imu0.csv", "-o", "out/n.yaml", "--kalibr", "out/k.yaml",
            option, value,
        ],
        code=2,
        message=message,
    )  # fmt: skip


def test_log_stem_with_newline_is_refused(box: Path) -> None:
    shutil.copy(box / "in/static/imu0.csv", box / "in/imu0\naccelerometer_noise_density: 9.csv")
    run(
        box,
        ["allan", "in/imu0\naccelerometer_noise_density: 9.csv", "-o", "out/n.yaml"],
        code=1,
        message="unit name",
    )


def test_pipeline_body_folder_name_is_checked(box: Path) -> None:
    (box / "lab/multipos/rod 1").mkdir(parents=True)
    shutil.copy(box / "in/mp/imu0.csv", box / "lab/multipos/rod 1/imu0.csv")
    run(box, ["pipeline", "lab", "-o", "out"], code=1, message="body name")


# ------------------------------------------------------------------------------ outputs


def test_output_that_is_an_input_is_refused(box: Path) -> None:
    run(
        box,
        ["allan", "in/static/imu0.csv", "-o", "in/static/imu0.csv", "--force"],
        code=2,
        message="is also an input",
    )


def test_output_that_is_an_input_through_another_spelling(box: Path) -> None:
    run(
        box,
        ["allan", "in/static/imu0.csv", "-o", "in/static/../static/imu0.csv", "--force"],
        code=2,
        message="is also an input",
    )


@pytest.mark.parametrize("other", ["--kalibr", "--plot"])
def test_two_outputs_on_one_path_are_refused(box: Path, other: str) -> None:
    run(
        box,
        ["allan", "in/static/imu0.csv", "-o", "out/n.yaml", other, "out/n.yaml"],
        code=2,
        message="is also the output of",
    )
    assert not (box / "out").exists()


def test_output_onto_an_existing_folder(box: Path) -> None:
    (box / "out/n.yaml").mkdir(parents=True)
    run(box, ["allan", "in/static/imu0.csv", "-o", "out/n.yaml"], code=1, message="is a folder")
    assert not any((box / "out/n.yaml").iterdir())


def test_output_under_a_regular_file(box: Path) -> None:
    _write(box / "out/file", "x\n")
    run(
        box,
        ["allan", "in/static/imu0.csv", "-o", "out/file/n.yaml"],
        code=1,
        message="not a folder",
    )
    run(
        box,
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/file/est"],
        code=1,
        message="out/file is not a folder",
    )
    run(box, ["simulate", "static", "--duration-h", "0.001", "-o", "out/file"], code=1, message="")


def test_existing_outputs_are_kept_without_force(box: Path) -> None:
    _write(box / "out/n.yaml", "mine\n")
    run(box, ["allan", "in/static/imu0.csv", "-o", "out/n.yaml"], code=1, message="--force")
    assert (box / "out/n.yaml").read_text() == "mine\n"


def test_a_failed_run_removes_what_it_began(box: Path) -> None:
    """The second log fails after nothing was written; the first log's would-be outputs
    and the folder made for them are gone (and with the plot folder the same)."""
    _write(box / "in/bad/imu9.csv", HEADER + "1000,0,0,0,0,0,9.8\n")
    run(
        box,
        ["allan", "in/static/imu0.csv", "in/bad/imu9.csv", "-o", "out/noise", "--plot", "out/p"],
        code=1,
        message="imu9.csv",
    )
    assert not (box / "out").exists()


def test_output_run_rollback_removes_new_files_only(tmp_path: Path) -> None:
    from imucal.io.atomic import atomic_open, keep_outputs, output_run

    old = _write(tmp_path / "out/old.txt", "old\n")
    with pytest.raises(RuntimeError), output_run():
        with atomic_open(tmp_path / "out/new/a.txt") as handle:
            handle.write("a")
        with atomic_open(old, force=True) as handle:
            handle.write("replaced")
        raise RuntimeError("boom")
    assert not (tmp_path / "out/new").exists()
    assert old.exists()
    with pytest.raises(SystemExit), output_run():
        with atomic_open(tmp_path / "out/kept.txt") as handle:
            handle.write("k")
        keep_outputs()
        sys.exit(1)
    assert (tmp_path / "out/kept.txt").exists()


# ------------------------------------------------------------------------------ numbers


@pytest.mark.parametrize(
    "argv",
    [
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--gravity-m-s2", "nan"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--gravity", "nan"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--window-s", "nan"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--match-tolerance-ms", "nan"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--min-axis-rotation-deg", "nan"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--latitude", "45", "--height", "1e9"],
        ["align", "in/mp/imu0.csv", "-o", "out/c.yaml", "--latitude", "45", "--height", "nan"],
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e", "--sigma-placement", "nan"],
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e", "--sigma-joint-position", "inf"],
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e", "--initial-rest", "nan"],
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e", "--initial-rest", "1e9"],
        ["info", "in/static/imu0.csv", "--accel-range", "nan"],
        ["info", "in/static/imu0.csv", "--max-gap-factor", "nan"],
        ["simulate", "static", "--hours", "inf", "-o", "out/s"],
        ["simulate", "static", "--hours", "nan", "-o", "out/s"],
        ["simulate", "static", "--rate", "inf", "-o", "out/s"],
        ["simulate", "multipos", "--rate", "nan", "-o", "out/s"],
        ["simulate", "pendulum", "--rate", "-inf", "-o", "out/s"],
        ["simulate", "static", "--seed", "99999999999999999999", "-o", "out/s"],
        ["allan", "in/static/imu0.csv", "-o", "out/n.yaml", "--taus", "1,nan"],
    ],
    ids=lambda argv: " ".join(argv[:1] + argv[-2:]),
)
def test_numeric_options_reject_nan_inf_and_out_of_range(box: Path, argv: list[str]) -> None:
    option = next(a for a in reversed(argv) if a.startswith("--"))
    result = run(box, argv, code=2, message=option.split("-")[2] if "-" in option[2:] else option)
    assert re.search(r"Invalid value for '?-", result.stderr)
    assert not (box / "out").exists()


# ------------------------------------------------------------------------------ YAML


def _bomb(levels: int = 9) -> str:
    """An alias bomb: 10**levels leaves in a few hundred bytes."""
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    return "\n".join(lines) + "\n"


def _mechanism_with(box: Path, edit: Callable[[str], str]) -> list[str]:
    _edit(box / "in/pend/mechanism.yaml", edit)
    return ["estimate", "in/pend/mechanism.yaml", "-o", "out/e"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: _bomb() + t.replace("type: revolute", "type: *a9", 1), "aliases"),
        (lambda t: _bomb() + t.replace("units: [imu0, imu1]", "units: *a9"), "aliases"),
        (lambda t: t + "deep: " + "[" * 20000 + "]" * 20000 + "\n", "nested deeper"),
        (lambda t: t.replace("  rod2:\n", "  rod2:\n    units: [imu2, imu3]\n  rod2:\n"),
         "given twice"),
        (lambda t: t.replace("gravity: [0.0, -9.80665, 0.0]", 'gravity: ["a", -9.8, 0]'),
         "gravity: expected 3 numbers"),
        (lambda t: t.replace("axis: [0.0, 0.0, 1.0]", "axis: {x: 1}", 1), "axis"),
        (lambda t: t.replace("  rod1:", '  "../../outside/secret":', 1).replace(
            "child: rod1", 'child: "../../outside/secret"'), "invalid body name"),
        (lambda t: t.replace("units: [imu0, imu1]", 'units: ["imu0\\n", imu1]'), "unit name"),
        (lambda t: t.replace("type: revolute", "type: [revolute]", 1), "joints.base.type"),
        (lambda t: "!!python/object:os.system {}\n" + t, "not valid YAML"),
        (lambda t: t.replace("schema: imucal.mechanism/1", "schema: 12"), "schema"),
        (lambda t: t.replace("bodies:", "1: 2\nbodies:"), "keys are names"),
        (lambda t: t.replace("units: [imu0, imu1]", "units: " + "x" * 1_000_000), "got 'xxx"),
        (lambda t: t.replace("units: [imu0, imu1]", "units: [" + "1, " * 20_000 + "1]"),
         "expected a unit name"),
    ],
    ids=[
        "alias-bomb-type", "alias-bomb-units", "20000-nested", "duplicate-key", "string-number",
        "mapping-for-vector", "body-path", "trailing-newline-unit", "list-for-string", "tag",
        "schema-number", "number-key", "million-char-string", "20000-item-list",
    ],
)  # fmt: skip
def test_hostile_mechanism_yaml(box: Path, edit: Callable[[str], str], message: str) -> None:
    run(box, _mechanism_with(box, edit), code=1, message=message)
    assert not (box / "out").exists()


def test_huge_yaml_is_refused_by_size(tmp_path: Path) -> None:
    from imucal.errors import SchemaError
    from imucal.io.yamlfile import MAX_YAML_BYTES, read_yaml

    path = tmp_path / "big.yaml"
    with path.open("w") as handle:
        handle.write("schema: imucal.mechanism/1\nx: '")
        handle.truncate(MAX_YAML_BYTES + 10)
    with pytest.raises(SchemaError, match="larger than"):
        read_yaml(path)


def _noise_edit(box: Path, pattern: str, replacement: str) -> None:
    for path in (box / "in/pend/noise").glob("*.yaml"):
        _edit(path, lambda t: re.sub(pattern, replacement, t))


@pytest.mark.parametrize(
    "pattern, replacement, message",
    [
        (r"white_noise_density: [0-9.e+-]+", "white_noise_density: 1.0e+300", "implausibly large"),
        (r"white_noise_density: [0-9.e+-]+", "white_noise_density: abc", "expected a number"),
        (r"unit: imu0", "unit: ../../outside/x", "unit name"),
        (r"sigma: ", "sigma: [1, 2], x_sigma: ", "gauss_markov.sigma: expected a number"),
    ],
    ids=["1e300", "string", "unit-path", "list-sigma"],
)
def test_hostile_noise_files(box: Path, pattern: str, replacement: str, message: str) -> None:
    _noise_edit(box, pattern, replacement)
    run(box, ["estimate", "in/pend/mechanism.yaml", "-o", "out/e"], code=1, message=message)


def test_all_zero_noise_terms_end_in_a_message(box: Path) -> None:
    """Zero noise everywhere is no real sensor's: the filter refuses it before its first
    step, exit 1, no traceback (was "cannot reshape array of size 0"; a zero white noise
    density would make the filter take that channel as exact)."""
    _noise_edit(box, r"(white_noise_density|random_walk|sigma): [0-9.e+-]+", r"\1: 0.0")
    run(
        box,
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e"],
        code=1,
        message="white_noise_density must be positive",
    )


def test_foreign_calibration_with_strings_for_numbers(box: Path) -> None:
    cal = _write(
        box / "in/pend/cal.yaml",
        "schema: imucal.calibration/1\nunits:\n  imu0:\n    accelerometer:\n"
        "      bias: [a, b, c]\n      matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n",
    )
    _edit(box / "in/pend/mechanism.yaml", lambda t: t + f"calibration: {cal.name}\n")
    run(
        box,
        ["estimate", "in/pend/mechanism.yaml", "-o", "out/e"],
        code=1,
        message="units.imu0.accelerometer.bias: expected 3 numbers",
    )


# ------------------------------------------------------------------------------ logs


@pytest.mark.parametrize(
    "content, message",
    [
        (HEADER + "1000,0,0,0,0,0,9.8\n", "only 1 sample"),
        (HEADER + "1000,0,0,0,0,0,9.8\n2000," + "1" * 2_000_000 + ",0,0,0,0,9.8\n"
         "3000,0,0,0,0,0,9.8\n", "line 3"),
        (HEADER + '1000,"' + "x" * 200_000 + "\n", "line 2"),
        (b"\x00\xff\xfe binary", "binary"),
        (gzip.compress(os.urandom(20_000)), "binary"),
        (b"\x1f\x8b\x08\x00garbage", "cannot read"),
        (HEADER.replace("#timestamp [ns]", "#time\x07"), "line 1"),
    ],
    ids=["one-row", "2-million-digits", "huge-quoted-cell", "binary", "gzip-of-garbage",
         "broken-gzip", "control-char-header"],
)  # fmt: skip
def test_hostile_logs(box: Path, content: str | bytes, message: str) -> None:
    path = box / "in/bad.csv.gz" if isinstance(content, bytes) else box / "in/bad.csv"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    result = run(box, ["info", str(path.relative_to(box))], code=1, message=message)
    assert "\x00" not in result.stderr and "\ufffd" not in result.stderr


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
@pytest.mark.parametrize("command", ["info", "allan"])
def test_device_is_not_a_log(box: Path, command: str) -> None:
    argv = [command, "/dev/zero"] + (["-o", "out/n.yaml"] if command == "allan" else [])
    run(box, argv, code=1, message="not a regular file")


def test_device_is_not_a_yaml_file(box: Path) -> None:
    run(box, ["estimate", "/dev/zero", "-o", "out/e"], code=1, message="not a regular file")


# ------------------------------------------------------------------------------ pipeline


def _lab(box: Path) -> Path:
    lab = box / "lab"
    (lab / "static").mkdir(parents=True)
    shutil.copy(box / "in/static/imu0.csv", lab / "static/imu0.csv")
    return lab


def test_copied_manifest_does_not_hand_over_user_files(box: Path) -> None:
    """A manifest from another run copied into out/ (with the files it lists) does not
    make the pipeline overwrite them without --force."""
    lab = _lab(box)
    first = CliRunner().invoke(cli, ["pipeline", str(lab), "-o", "first", "--no-plots"])
    assert first.exit_code == 0, first.stderr
    shutil.copytree(box / "first", box / "out")
    user_file = box / "out/noise/imu0.yaml"
    before = user_file.read_bytes()
    # with figures the step's parameters differ, so it would run and rewrite the file
    result = CliRunner().invoke(cli, ["pipeline", str(lab), "-o", "out"])
    assert result.exit_code == 1, result.stderr
    assert "another output folder" in result.stderr
    assert "--force" in result.stderr + result.output
    assert user_file.read_bytes() == before


def test_invalid_manifest_is_refused_without_force(box: Path) -> None:
    lab = _lab(box)
    _write(
        box / "out/manifest.yaml",
        "schema: imucal.pipeline/1\nsteps:\n  allan:imu0:\n    status: done\n"
        "    outputs: {../../canary/keep.txt: 'sha256:00'}\n",
    )
    run(box, ["pipeline", str(lab), "-o", "out", "--no-plots"], code=1, message="manifest")


def test_foreign_calibration_in_output_folder_is_validated(box: Path) -> None:
    lab = _lab(box)
    _write(
        box / "out/calibration.yaml",
        "schema: imucal.calibration/1\nunits: {}\nalignments:\n  - body: ../../outside/secret\n"
        "    reference: imu0\n    unit: imu1\n    matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n",
    )
    run(box, ["pipeline", str(lab), "-o", "out", "--no-plots"], code=1, message="body name")
    assert not (box / "out/report.html").exists()


def test_link_out_of_the_output_folder_is_refused(box: Path) -> None:
    lab = _lab(box)
    (box / "out/calibration").mkdir(parents=True)
    (box / "out/calibration/rod1_static_intervals.png").symlink_to(box / "outside/secret.png")
    run(box, ["pipeline", str(lab), "-o", "out", "--no-plots"], code=1, message="a link out")


def test_concurrent_pipeline_runs_are_refused(box: Path) -> None:
    from imucal.io.atomic import output_lock

    lab = _lab(box)
    (box / "out").mkdir()
    with output_lock(box / "out"):
        run(
            box,
            ["pipeline", str(lab), "-o", "out", "--no-plots"],
            code=1,
            message="another imucal run",
        )
    assert not (box / "out/manifest.yaml").exists()


def test_failed_pipeline_step_is_printed(box: Path) -> None:
    lab = _lab(box)
    _write(lab / "static/imu1.csv", HEADER + "1000,0,0,0,0,0,9.8\n2000,0,0,0,0,0,9.8\n")
    result = run(box, ["pipeline", str(lab), "-o", "out", "--no-plots"], code=1, message="imu1")
    assert "FAILED: step allan:imu1" in result.output
    assert "manifest.yaml" in result.output


def test_pipeline_output_inside_input_is_refused(box: Path) -> None:
    lab = _lab(box)
    run(box, ["pipeline", str(lab), "-o", str(lab / "static/out")], code=1, message="inside")


# ------------------------------------------------------------------------------ last resort


def test_unexpected_error_is_one_line_with_a_debug_hint(
    box: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import imucal.io.readers as readers

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise ValueError("an internal mistake\nover two lines")

    monkeypatch.setattr(readers, "inspect_log", broken)
    result = run(box, ["info", "in/static/imu0.csv"], code=1, message="unexpected ValueError")
    assert "--debug" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 2
    debug = CliRunner().invoke(cli, ["--debug", "info", "in/static/imu0.csv"])
    assert isinstance(debug.exception, ValueError)


# ------------------------------------------------------------------------------ properties


@settings(max_examples=300, deadline=None)
@given(name=st.text(max_size=80))
def test_a_name_that_passes_is_one_harmless_path_part(name: str) -> None:
    from imucal.errors import InputError
    from imucal.names import MAX_NAME_LENGTH, check_name

    try:
        checked = check_name(name, "unit")
    except InputError as exc:
        assert len(str(exc)) < 400
        return
    assert checked == name and 0 < len(name) <= MAX_NAME_LENGTH
    assert Path(name).parts == (name,) and not Path(name).is_absolute()
    assert name.isascii() and name.isprintable() and not name.startswith((".", "-"))
    assert not set(name) & set("/\\\n\r\t <>&\"':;,$`*?")


@settings(max_examples=200, deadline=None)
@given(body=st.text(max_size=30), unit=st.text(max_size=30))
def test_align_body_option_accepts_only_names(body: str, unit: str) -> None:
    from commands.align import align
    from imucal.names import is_valid_name

    args = ["x.csv", "--body", f"{body}={unit}", "-o", "o.yaml"]
    try:
        ctx = align.make_context("align", args)
    except click.UsageError:
        return
    for name, units in ctx.params["bodies"].items():
        assert is_valid_name(name)
        assert all(is_valid_name(u) for u in units)


def test_an_output_inside_another_output_is_refused(tmp_path: Path) -> None:
    from imucal.errors import OutputError
    from imucal.io.atomic import check_paths

    with pytest.raises(OutputError, match="needs as a folder"):
        check_paths({"-o": [tmp_path / "a"], "--plot": [tmp_path / "a" / "p.png"]}, [])


# ------------------------------------------------------------------------------ structure


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else []
    )
    for key, value in items:
        out.append((*prefix, key))
        out.extend(_paths(value, (*prefix, key)))
    return out


HOSTILE_VALUES: list[Any] = ["abc", "../../x", 5, None, [1, "x"], {"a": 1}, True, -1.0, 1e308, []]


@pytest.mark.parametrize("kind", ["mechanism", "calibration", "noise", "truth"])
def test_every_key_of_a_file_with_a_hostile_value_is_an_input_error(
    inputs: Path, tmp_path: Path, kind: str
) -> None:
    """Each key path of a real file gets each of a few hostile values (a string for a
    number, a mapping for a list, 1e308, ...): the reader either accepts it or raises
    an :class:`ImucalError` naming the file; nothing else escapes."""
    import yaml

    from imucal.calibration.files import read_calibration
    from imucal.errors import ImucalError
    from imucal.estimation.inputs import filter_settings, read_true_vectors
    from imucal.kinematics.mechanism import load_mechanism
    from imucal.noise.files import read_noise

    def read_mechanism(path: Path) -> None:
        mechanism = load_mechanism(path)
        filter_settings(mechanism.filter, {}, path=mechanism.source)

    source, reader = {
        "mechanism": (inputs / "pend/mechanism.yaml", read_mechanism),
        "calibration": (inputs / "mp/truth.yaml", read_calibration),
        "noise": (inputs / "pend/noise/imu0.yaml", read_noise),
        "truth": (inputs / "pend/truth.yaml", read_true_vectors),
    }[kind]
    shutil.copytree(source.parent, tmp_path / "f", dirs_exist_ok=True)
    target = tmp_path / "f" / source.name
    document = yaml.safe_load(source.read_text())
    if kind == "mechanism":
        document["filter"] = {"adaptive": True, "sigma_placement_m": 4e-4}
    checked = 0
    paths = [p for p in _paths(document) if p[0] != "schema" and len(p) <= 3]
    paths = paths[:: max(1, len(paths) // 25)]  # about 25 keys (speed)
    for k, path in enumerate(paths):
        # three values per key, rotating through the list (every value meets many keys)
        for value in (HOSTILE_VALUES[(k + j) % len(HOSTILE_VALUES)] for j in (0, 3, 7)):
            mutated = copy.deepcopy(document)
            node = mutated
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
            target.write_text(
                yaml.dump(mutated, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper))
            )
            try:
                reader(target)
            except ImucalError as exc:
                assert str(target) in str(exc) or "imucal" in str(exc), str(exc)
                assert len(str(exc)) < 1000
            checked += 1
    assert checked > 40


def test_device_as_a_mechanism_reference_or_log(box: Path) -> None:
    mechanism = box / "in/pend/mechanism.yaml"
    _edit(mechanism, lambda t: re.sub(r"(?m)^reference: .*$", "reference: /dev/zero", t))
    run(
        box,
        ["estimate", str(mechanism.relative_to(box)), "-o", "out/e"],
        code=1,
        message="/dev/zero",
    )
    lab = box / "lab"
    shutil.copytree(box / "in/pend", lab / "mechanism")
    _edit(lab / "mechanism/mechanism.yaml", lambda t: t.replace("run/imu0.csv", "/dev/zero"))
    run(box, ["pipeline", "lab", "-o", "out", "--no-plots"], code=1, message="/dev/zero")

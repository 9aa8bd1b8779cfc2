"""``imucal pipeline`` mechanics on small simulated folders: layout, skipping by content
hash, --force, dependencies between steps, protected outputs, a failing middle step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from commands.main import cli
from imucal.errors import InputError
from imucal.io.logs import ImuLog, write_log
from imucal.io.readers import read_log
from imucal.io.yamlfile import read_yaml
from imucal.noise.files import read_noise
from imucal.pipeline import (
    MANIFEST_NAME,
    PipelineError,
    PipelineSettings,
    file_digest,
    find_layout,
    run_pipeline,
)
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos
from imucal.simulate.pendulum import (
    DriveProfile,
    PendulumConfig,
    simulate_pendulum,
    write_pendulum,
)
from imucal.simulate.static import preset_unit, write_static

FAST = PipelineSettings(figures=False)


def _static(root: Path, units: tuple[str, ...] = ("imu0",), seed: int = 5) -> None:
    write_static(
        [preset_unit(u) for u in units],
        root / "static",
        duration_s=1800.0,
        rate_hz=4.0,
        seed=seed,
        force=True,
    )


def _mechanism(root: Path) -> None:
    config = PendulumConfig(
        duration_s=10.0, rest_s=3.0, drive=DriveProfile().stretched(6.0), seed=7
    )
    write_pendulum(simulate_pendulum(config), root / "mechanism")


def _multipos(root: Path) -> None:
    run = simulate_multipos(MultiposConfig(units=("imu0", "imu1"), body="rod1", seed=3))
    write_multipos(run, root / "multipos" / "rod1")


def _records(out: Path) -> dict:
    return read_yaml(out / MANIFEST_NAME)["steps"]


def _bytes(out: Path, records: dict, step: str) -> dict[str, bytes]:
    return {rel: (out / rel).read_bytes() for rel in records[step]["outputs"]}


# ------------------------------------------------------------------------------ layout


def _touch_log(path: Path) -> None:
    log = ImuLog(
        unit="x",
        t_ns=np.arange(3, dtype=np.int64) * 10_000_000,
        accel=np.zeros((3, 3)),
        gyro=np.zeros((3, 3)),
    )
    write_log(path, log, force=True)


def test_layout_is_found_as_documented(tmp_path: Path) -> None:
    for rel in (
        "static/imu1.csv",
        "static/imu0.csv.gz",
        "multipos/rod2/imu3.csv",
        "multipos/rod2/imu2.parquet",
        "multipos/rod1/imu0.csv",
        "multipos/rod1/imu1.csv",
    ):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        _touch_log(tmp_path / rel)
    (tmp_path / "static" / "imu0.truth.yaml").write_text("schema: imucal.noise/1\n")
    (tmp_path / "multipos" / "rod1" / "truth.yaml").write_text("schema: x\n")
    (tmp_path / "mechanism").mkdir()
    (tmp_path / "mechanism" / "mechanism.yaml").write_text("schema: imucal.mechanism/1\n")
    layout = find_layout(tmp_path)
    assert list(layout.static_logs) == ["imu0", "imu1"]
    assert layout.static_logs["imu0"].name == "imu0.csv.gz"
    assert list(layout.multipos) == ["rod1", "rod2"]
    assert list(layout.multipos["rod2"]) == ["imu2", "imu3"]  # file-stem order
    assert layout.mechanism == tmp_path / "mechanism" / "mechanism.yaml"
    assert layout.true_vectors is None


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        ((), "nothing to run"),
        (("static/notes.txt",), "no logs"),
        (("static/imu0.csv", "static/imu0.parquet"), "two logs for unit 'imu0'"),
        (("multipos/imu0.csv", "multipos/rod1/imu1.csv"), "put each body's logs"),
        (("multipos/rod1/imu0.csv", "multipos/rod2/imu0.csv"), "in two body folders"),
        (("multipos/rod1/truth.yaml",), "no logs for align"),
    ],
)
def test_bad_layouts_are_refused(tmp_path: Path, files: tuple[str, ...], expected: str) -> None:
    for rel in files:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        if rel.endswith((".csv", ".parquet")):
            _touch_log(tmp_path / rel)
        else:
            (tmp_path / rel).write_text("x\n")
    with pytest.raises(InputError, match=expected):
        find_layout(tmp_path)


def test_cli_usage_and_layout_errors(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    result = cli_runner.invoke(cli, ["pipeline", str(tmp_path)])
    assert result.exit_code == 2  # -o missing
    result = cli_runner.invoke(cli, ["pipeline", str(tmp_path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert "nothing to run" in result.stderr
    assert not (tmp_path / "out").exists()
    result = cli_runner.invoke(cli, ["pipeline", "--help"])
    assert result.exit_code == 0
    assert "multipos/<body>/<unit>.csv" in result.output


# ------------------------------------------------------------------------------ skipping


def test_rerun_skips_by_content_and_force_redoes(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    _static(src)
    first = run_pipeline(src, out, settings=FAST)
    assert first.status_of("allan:imu0") == "ran"
    records = _records(out)
    before = _bytes(out, records, "allan:imu0")
    mtime = (out / "noise" / "imu0.yaml").stat().st_mtime_ns

    second = run_pipeline(src, out, settings=FAST)
    assert second.status_of("allan:imu0") == "skipped"
    assert (out / "noise" / "imu0.yaml").stat().st_mtime_ns == mtime
    assert _records(out)["allan:imu0"] == records["allan:imu0"]

    # the same bytes written again (new mtime): still skipped, content is what counts
    log = src / "static" / "imu0.csv"
    log.write_bytes(log.read_bytes())
    assert run_pipeline(src, out, settings=FAST).status_of("allan:imu0") == "skipped"

    # other settings are other inputs
    octave_decade = PipelineSettings(figures=False, taus="decade")
    assert run_pipeline(src, out, settings=octave_decade).status_of("allan:imu0") == "ran"
    assert run_pipeline(src, out, settings=octave_decade).status_of("allan:imu0") == "skipped"

    forced = run_pipeline(src, out, settings=FAST, force=True)
    assert forced.status_of("allan:imu0") == "ran"
    assert _bytes(out, _records(out), "allan:imu0") == before  # deterministic
    # a deleted output is redone without --force
    (out / "noise" / "imu0.yaml").unlink()
    assert run_pipeline(src, out, settings=FAST).status_of("allan:imu0") == "ran"
    assert (out / "noise" / "imu0.yaml").read_bytes() == before["noise/imu0.yaml"]


def test_changed_inputs_rerun_their_step_and_the_steps_that_use_its_outputs(
    tmp_path: Path,
) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    _static(src, ("imu0", "imu2"))
    _mechanism(src)
    run_pipeline(src, out, settings=FAST)
    summary = read_yaml(out / "estimate" / "summary.yaml")
    noise_source = str(summary["inputs"]["noise"])
    assert str(out / "noise" / "imu0.yaml") in noise_source  # the pipeline's own noise
    assert str(out / "noise" / "imu2.yaml") in noise_source
    assert "mechanism/noise" not in noise_source
    old_white = read_noise(out / "noise" / "imu2.yaml").accelerometer["x"].white_noise_density

    # a new static log for imu2: allan imu2 and estimate again, allan imu0 not
    write_static(
        [preset_unit("imu2")], src / "static", duration_s=1800.0, rate_hz=4.0, seed=99, force=True
    )
    (src / "static" / "imu2.truth.yaml").unlink()
    again = run_pipeline(src, out, settings=FAST)
    assert [s.status for s in again.steps] == ["skipped", "ran", "ran"]
    new_white = read_noise(out / "noise" / "imu2.yaml").accelerometer["x"].white_noise_density
    assert new_white != old_white

    # a change in a mechanism log: only the estimate
    path = src / "mechanism" / "run" / "imu3.csv"
    log = read_log(path)
    write_log(
        path, ImuLog(unit="imu3", t_ns=log.t_ns, accel=log.accel * 1.001, gyro=log.gyro), force=True
    )
    third = run_pipeline(src, out, settings=FAST)
    assert [s.status for s in third.steps] == ["skipped", "skipped", "ran"]
    assert run_pipeline(src, out, settings=FAST).status_of("estimate") == "skipped"


def test_outputs_not_written_by_the_pipeline_are_protected(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    src, out = tmp_path / "in", tmp_path / "out"
    _static(src)
    run_pipeline(src, out, settings=FAST)
    edited = out / "noise" / "imu0.yaml"
    edited.write_text(edited.read_text() + "# my note\n")
    with pytest.raises(PipelineError, match="changed since the pipeline wrote it") as caught:
        run_pipeline(src, out, settings=FAST)
    assert caught.value.step == "allan:imu0"
    assert edited.read_text().endswith("# my note\n")
    result = cli_runner.invoke(cli, ["pipeline", str(src), "-o", str(out), "--no-plots"])
    assert result.exit_code == 1
    assert "use --force" in result.stderr
    result = cli_runner.invoke(cli, ["pipeline", str(src), "-o", str(out), "--no-plots", "--force"])
    assert result.exit_code == 0, result.stderr
    assert not edited.read_text().endswith("# my note\n")

    # a file of someone else's in the way
    other = tmp_path / "other"
    (other / "noise").mkdir(parents=True)
    (other / "noise" / "imu0.yaml").write_text("mine\n")
    with pytest.raises(PipelineError, match="not written by the pipeline"):
        run_pipeline(src, other, settings=FAST)
    assert (other / "noise" / "imu0.yaml").read_text() == "mine\n"


# ------------------------------------------------------------------------------ failures


def test_failing_middle_step_leaves_earlier_outputs_and_says_what_failed(
    tmp_path: Path, cli_runner
) -> None:  # type: ignore[no-untyped-def]
    src, out = tmp_path / "in", tmp_path / "out"
    _static(src)
    _multipos(src)
    _mechanism(src)
    result = cli_runner.invoke(cli, ["pipeline", str(src), "-o", str(out), "--no-plots"])
    assert result.exit_code == 0, result.stderr
    assert "estimate: ran" in result.output
    records = _records(out)
    kept = {step: _bytes(out, records, step) for step in ("allan:imu0", "align", "estimate")}

    # a NaN cell in a multi-position log: align (the middle step) fails
    bad = src / "multipos" / "rod1" / "imu1.csv"
    lines = bad.read_text().splitlines(keepends=True)
    original = lines[500]
    cells = original.split(",")
    cells[4] = "nan"
    lines[500] = ",".join(cells)
    bad.write_text("".join(lines))
    result = cli_runner.invoke(cli, ["pipeline", str(src), "-o", str(out), "--no-plots"])
    assert result.exit_code == 1
    message = result.stderr
    assert "pipeline step 'align' failed" in message
    assert str(bad) in message and "line 501" in message  # the cause, located
    assert "earlier steps are intact" in message
    for files in kept.values():
        for rel, content in files.items():
            assert (out / rel).read_bytes() == content, rel
    manifest = read_yaml(out / MANIFEST_NAME)
    assert manifest["status"] == "failed"
    assert manifest["steps"]["align"]["status"] == "failed"
    assert "line 501" in manifest["steps"]["align"]["message"]
    assert manifest["steps"]["allan:imu0"] == records["allan:imu0"]
    report = (out / "report.html").read_text()
    assert "The pipeline failed at step align" in report
    assert "line 501" in report

    # fixed again (same content as before): align redone, same calibration, estimate skipped
    lines[500] = original
    bad.write_text("".join(lines))
    result = cli_runner.invoke(cli, ["pipeline", str(src), "-o", str(out), "--no-plots"])
    assert result.exit_code == 0, result.stderr
    assert "align: ran" in result.output
    assert "estimate: skipped" in result.output
    assert (out / "calibration.yaml").read_bytes() == kept["align"]["calibration.yaml"]


def test_a_failing_first_step_runs_nothing_after_it(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    _static(src, ("imu0", "imu1"))
    _mechanism(src)
    (src / "static" / "imu0.csv").write_text("not a log\n")
    with pytest.raises(PipelineError, match="allan:imu0") as caught:
        run_pipeline(src, out, settings=FAST)
    assert isinstance(caught.value.cause, InputError)
    manifest = read_yaml(out / MANIFEST_NAME)
    assert set(manifest["steps"]) == {"allan:imu0", "report"}
    assert not (out / "noise").exists()
    assert not (out / "estimate").exists()
    assert "not run" in (out / "report.html").read_text()
    assert file_digest(out / "report.html") == manifest["steps"]["report"]["outputs"]["report.html"]


# ------------------------------------------------------------------------------ --jobs


def test_jobs_write_the_files_of_a_serial_run_and_skip_alike(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    """Three static logs on two processes: every file and the manifest's records (but
    their times) as a serial run's; a re-run skips alike; a changed log is redone."""
    src = tmp_path / "in"
    _static(src, ("imu0", "imu1", "imu2"))
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}"
        args = ["pipeline", str(src), "-o", str(out), "--no-report", "--jobs", str(jobs)]
        runs[jobs] = cli_runner.invoke(cli, args)
        assert runs[jobs].exit_code == 0, runs[jobs].stderr
    files = {
        j: {
            p.relative_to(tmp_path / f"out{j}"): p.read_bytes()
            for p in (tmp_path / f"out{j}").rglob("*.*")
            if p.name != MANIFEST_NAME
        }
        for j in (1, 2)
    }
    assert len(files[1]) == 7  # three noise files, their figures and the lock file
    assert files[2] == files[1]
    assert "allan: analysing 3 logs on 2 processes" in runs[2].stderr
    steps = {j: _records(tmp_path / f"out{j}") for j in (1, 2)}
    for step in ("allan:imu0", "allan:imu1", "allan:imu2"):
        for key in ("status", "inputs", "outputs", "notes"):
            assert steps[2][step][key] == steps[1][step][key]
    # nothing changed: skipped without a worker; one log changed: only its step runs
    again = cli_runner.invoke(
        cli, ["pipeline", str(src), "-o", str(tmp_path / "out2"), "--jobs", "2", "--no-report"]
    )
    assert again.exit_code == 0 and "analysing" not in again.stderr
    assert again.stdout.count("skipped") == 3
    _static(src, ("imu1",), seed=9)
    changed = cli_runner.invoke(
        cli, ["pipeline", str(src), "-o", str(tmp_path / "out2"), "--jobs", "2", "--no-report"]
    )
    assert changed.exit_code == 0
    assert "allan: analysing 1 logs on 1 processes" in changed.stderr
    assert "allan:imu1: ran" in changed.stdout and changed.stdout.count("skipped") == 2


def test_a_step_analysed_ahead_counts_the_time_of_its_analysis(tmp_path: Path) -> None:
    """With --jobs an allan step writes the analysis it was handed (not a new one) and
    counts that analysis's time on the worker in its own."""
    from imucal.batch import JobOutcome, TimedAnalysis, analyse_file
    from imucal.pipeline.outputs import _Outputs
    from imucal.pipeline.steps import plan_steps

    src, out = tmp_path / "in", tmp_path / "out"
    _static(src, ("imu0", "imu1"))
    layout = find_layout(src)
    # imu1's analysis handed to imu0's step: what the step writes shows which it used
    other = analyse_file(layout.static_logs["imu1"])
    ahead = {"imu0": JobOutcome(TimedAnalysis(other, 123.0), None)}
    steps = {s.name: s for s in plan_steps(layout, out, FAST, prefetched=ahead)}
    assert steps["allan:imu0"].seconds_elsewhere() == 123.0
    assert steps["allan:imu1"].seconds_elsewhere() == 0.0
    outputs = _Outputs(out, {}, force=False)
    steps["allan:imu0"].run(outputs)
    steps["allan:imu1"].run(outputs)
    assert read_noise(out / "noise" / "imu0.yaml") == read_noise(out / "noise" / "imu1.yaml")


def test_jobs_fail_at_the_step_of_the_bad_log_as_a_serial_run(tmp_path: Path) -> None:
    """A log that cannot be used fails its own step at its turn: the steps before it
    are written, the ones after it are not run, as without --jobs."""
    src = tmp_path / "in"
    _static(src, ("imu0", "imu1", "imu2"))
    (src / "static" / "imu1.csv").write_text("not a log\n")
    manifests = []
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}"
        with pytest.raises(PipelineError, match="allan:imu1") as caught:
            run_pipeline(src, out, settings=FAST, jobs=jobs)
        assert isinstance(caught.value.cause, InputError)
        assert [s.status for s in caught.value.steps] == ["ran", "failed", "not run"]
        assert (out / "noise" / "imu0.yaml").is_file()
        assert not (out / "noise" / "imu2.yaml").exists()
        manifests.append(read_yaml(out / MANIFEST_NAME)["steps"]["allan:imu1"]["message"])
    assert manifests[0] == manifests[1]
    with pytest.raises(ValueError, match="jobs"):
        run_pipeline(src, tmp_path / "out0", settings=FAST, jobs=0)


def test_tenths_progress_says_each_tenth_once() -> None:
    """The filter's progress lines (pipeline and estimate): one line per tenth passed, the
    fraction as it stands, none in between."""
    from imucal.progress import TenthsProgress

    lines: list[str] = []
    report = TenthsProgress(lines.append, "estimate")
    for fraction in (0.0, 0.05, 0.1, 0.12, 0.35, 0.39, 0.4, 1.0, 1.0):
        report(fraction)
    assert lines == ["estimate: 10 %", "estimate: 35 %", "estimate: 40 %", "estimate: 100 %"]


def test_names_of_the_split_modules_import_from_where_they_did() -> None:
    """imucal/pipeline.py and calibration/procedure.py were split into modules; every
    public name they defined is still importable from the old path (and is the object of
    its new module)."""
    import importlib

    from imucal.calibration import checks, matching, quality, results, settings

    old = {
        "imucal.pipeline": [
            "LOG_SUFFIXES",
            "MANIFEST_NAME",
            "PipelineError",
            "PipelineLayout",
            "PipelineResult",
            "PipelineSettings",
            "Progress",
            "REPORT_NAME",
            "SCHEMA",
            "StepOutcome",
            "StepStatus",
            "default_sample_dir",
            "file_digest",
            "find_layout",
            "plan_steps",
            "read_manifest",
            "run_pipeline",
            "validate_manifest",
        ],
        "imucal.calibration.procedure": [
            "AlignResult",
            "AlignSettings",
            "BodyResult",
            "GYRO_GAIN_RANGE",
            "GyroMode",
            "MatchedBody",
            "POOR_ACCEL_FLOOR_MG",
            "POOR_FIT_FACTOR",
            "POOR_GYRO_FLOOR_DEG",
            "RATE_FLOOR_FACTOR",
            "SWEEP_TOLERANCE",
            "UnitResult",
            "calibrate",
            "calibrate_body",
            "gyro_gain_from_poses",
            "match_units",
            "poor_fits",
        ],
    }
    for module_name, names in old.items():
        module = importlib.import_module(module_name)
        missing = [n for n in names if not hasattr(module, n)]
        assert not missing, f"{module_name} lost {missing}"
        assert set(names) <= set(module.__all__)
    procedure = importlib.import_module("imucal.calibration.procedure")
    assert procedure.AlignResult is results.AlignResult
    assert procedure.AlignSettings is settings.AlignSettings
    assert procedure.match_units is matching.match_units
    assert procedure.poor_fits is quality.poor_fits
    assert procedure.gyro_gain_from_poses is checks.gyro_gain_from_poses
    # the bundled folder is still found from the package's new depth
    assert (importlib.import_module("imucal.pipeline").default_sample_dir() / "static").is_dir()

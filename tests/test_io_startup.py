"""Reading and writing EuRoC logs stays light: pandas (about 1 s to import) is not loaded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = """
import sys
from pathlib import Path
import numpy as np
from imucal.io import ImuLog, read_log, write_log
out = Path(sys.argv[1])
t = np.arange(100, dtype=np.int64) * 10_000_000
log = ImuLog("u", t, np.ones((100, 3)), np.zeros((100, 3)), np.full(100, 20.0))
for name in ("u.csv", "u.csv.gz", "u.parquet"):
    write_log(out / name, log)
    back = read_log(out / name)
    assert np.array_equal(back.t_ns, t)
print("pandas" in sys.modules)
"""


def test_log_io_does_not_import_pandas(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=root,
        check=True,
    )
    assert result.stdout.strip() == "False", result.stderr


LEAN = """
import os, sys
from imucal.runtime import lean_process
set_now = lean_process()
import numpy, pyarrow
from imucal.estimation.ekf import _openblas_handles
threads = sorted({get() for get, _ in _openblas_handles()})
print(sorted(set_now), pyarrow.default_memory_pool().backend_name, threads, lean_process())
"""


def _python(code: str, *args: str, env: dict[str, str] | None = None) -> str:
    import os

    root = Path(__file__).resolve().parent.parent
    clean = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS",)}
    clean.pop("ARROW_DEFAULT_MEMORY_POOL", None)
    result = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        cwd=root,
        env={**clean, **(env or {})},
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_lean_process_sets_one_blas_thread_and_the_system_pool() -> None:
    """imucal.runtime.lean_process before numpy and pyarrow load: each OpenBLAS at one
    thread, pyarrow on the C library's allocator; once they are loaded it sets nothing."""
    assert _python(LEAN) == ("['ARROW_DEFAULT_MEMORY_POOL', 'OPENBLAS_NUM_THREADS'] system [1] {}")


def test_lean_process_keeps_what_the_user_set() -> None:
    out = _python(LEAN, env={"OPENBLAS_NUM_THREADS": "2", "ARROW_DEFAULT_MEMORY_POOL": "jemalloc"})
    assert out.startswith("[] jemalloc [2]"), out


def test_lean_process_leaves_loaded_libraries_alone() -> None:
    out = _python("import numpy\n" + LEAN)
    assert out.startswith("['ARROW_DEFAULT_MEMORY_POOL'] system"), out
    assert "[1]" not in out


COMMAND = """
import os, sys
sys.argv = ["imucal", "estimate", sys.argv[1], "-o", sys.argv[2]]
from commands.main import cli  # the group itself (main would end the process)
import imucal.io.atomic  # what every command imports before it runs: no numpy yet
assert "numpy" not in sys.modules and "pyarrow" not in sys.modules
try:
    cli(prog_name="imucal")
except SystemExit as exc:
    print(exc.code, os.environ.get("OPENBLAS_NUM_THREADS"), "numpy" in sys.modules)
"""


def test_estimate_sets_the_lean_process_before_numpy_loads(tmp_path: Path) -> None:
    """``imucal estimate`` calls lean_process before anything loads numpy: the variable
    is set only while numpy is not loaded, and the run (a missing mechanism file, exit
    1) loaded numpy after it."""
    out = _python(COMMAND, str(tmp_path / "missing.yaml"), str(tmp_path / "out"))
    assert out == "1 1 True", out


EXIT = """
import atexit, sys, threading, time
from pathlib import Path
from imucal.runtime import exit_now, lean_process
mode = sys.argv[1]
exit_now(5)  # before lean_process: returns
if mode != "plain":
    lean_process()
atexit.register(lambda: Path(sys.argv[2]).write_text("handler ran"))
if mode == "thread":
    threading.Thread(target=time.sleep, args=(0.5,)).start()
sys.stdout.write("written, no newline")
exit_now(3)
print(" -- returned")
"""


def _exit_run(tmp_path: Path, mode: str) -> tuple[int, str, str]:
    import os

    marker = tmp_path / f"{mode}.txt"
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", EXIT, mode, str(marker)],
        capture_output=True,
        text=True,
        cwd=root,
        env={k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"},
        check=False,
    )
    return result.returncode, result.stdout, marker.read_text() if marker.exists() else ""


def test_exit_now_ends_a_lean_process_with_handlers_and_output(tmp_path: Path) -> None:
    """exit_now after lean_process: the status given, the atexit handlers run, the
    buffered output flushed, and nothing after it runs; without lean_process, or with a
    non-daemon thread alive, it returns and the process ends as usual."""
    assert _exit_run(tmp_path, "lean") == (3, "written, no newline", "handler ran")
    assert _exit_run(tmp_path, "plain") == (0, "written, no newline -- returned\n", "handler ran")
    assert _exit_run(tmp_path, "thread") == (
        0,
        "written, no newline -- returned\n",
        "handler ran",
    )


def test_the_console_script_keeps_its_exit_statuses(tmp_path: Path) -> None:
    """``imucal estimate`` through ``commands.main.main`` (which ends a lean command with
    exit_now): 1 and the message for an input that cannot be used, 2 for wrong usage."""
    root = Path(__file__).resolve().parent.parent
    base = [sys.executable, "-m", "imucal", "estimate"]
    missing = subprocess.run(
        [*base, str(tmp_path / "missing.yaml"), "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=root,
        check=False,
    )
    assert missing.returncode == 1 and "missing.yaml: no such file" in missing.stderr
    usage = subprocess.run(
        [*base, "--bogus"], capture_output=True, text=True, cwd=root, check=False
    )
    assert usage.returncode == 2 and "No such option" in usage.stderr

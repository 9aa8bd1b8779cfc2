"""``imucal allan`` loads only what a run needs, in a lean process.

The command sets one OpenBLAS thread and pyarrow's system allocator before anything
loads numpy (``imucal.runtime.lean_process``), and a run on a static log imports none
of the heavy modules it does not use: pandas (pyarrow's ``to_numpy``), scipy.stats,
scipy.optimize and scipy.ndimage (the fit and the checks have their own code),
matplotlib (only with ``--plot``), allantools (a test dependency) and pyarrow.compute
(a cast the Parquet reader no longer makes for float64 and int64 columns).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

NOT_NEEDED = (
    "pandas",
    "scipy.stats",
    "scipy.optimize",
    "scipy.ndimage",
    "matplotlib",
    "allantools",
    "pyarrow.compute",
)

RUN = """
import os, sys
sys.argv = ["imucal", "allan", *sys.argv[1:]]
from commands.main import cli  # the group itself (main would end the process at once)
import imucal.io.atomic  # what every command imports before it runs: no numpy yet
assert "numpy" not in sys.modules and "pyarrow" not in sys.modules
not_needed = os.environ["NOT_NEEDED"].split(",")
try:
    cli(prog_name="imucal")
except SystemExit as exc:
    code = exc.code
print(code, os.environ.get("OPENBLAS_NUM_THREADS"), os.environ.get("ARROW_DEFAULT_MEMORY_POOL"),
      "numpy" in sys.modules, sorted(m for m in not_needed if m in sys.modules))
"""


def _run(*args: str) -> str:
    clean = {
        k: v
        for k, v in os.environ.items()
        if k not in ("OPENBLAS_NUM_THREADS", "ARROW_DEFAULT_MEMORY_POOL")
    }
    result = subprocess.run(
        [sys.executable, "-c", RUN, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**clean, "NOT_NEEDED": ",".join(NOT_NEEDED)},
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip().splitlines()[-1]


def test_allan_sets_the_lean_process_before_numpy_loads(tmp_path: Path) -> None:
    """A run that fails at once (a missing log, exit 1) has already set the variables,
    and loaded numpy only after them."""
    out = _run(str(tmp_path / "missing.csv"), "-o", str(tmp_path / "n.yaml"))
    assert out == "1 1 system True []", out


def test_allan_on_a_parquet_log_imports_only_what_it_needs(tmp_path: Path) -> None:
    """The bundled static log as Parquet: analysed (exit 0) without any module of
    ``NOT_NEEDED``; the same with the CSV log (its reader is pyarrow's CSV parser)."""
    from imucal.io import read_log, write_log

    log = read_log(ROOT / "sample_logs" / "static" / "imu0.csv.gz")
    parquet = tmp_path / "imu0.parquet"
    write_log(parquet, log)
    out = _run(str(parquet), "-o", str(tmp_path / "p.yaml"))
    assert out == "0 1 system True []", out
    csv = str(ROOT / "sample_logs" / "static" / "imu0.csv.gz")
    out = _run(csv, "-o", str(tmp_path / "c.yaml"))
    assert out == "0 1 system True []", out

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

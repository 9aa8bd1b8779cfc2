"""Read time and peak memory of ``imucal.io.read_log`` against plain ``pandas.read_csv``.

Generates a EuRoC CSV of a unit at rest (default 24 h at 100 Hz, 8.64 M rows) in a
temporary folder, then reads it in fresh subprocesses, one reader per process so that
peak resident memory (``ru_maxrss``) belongs to that reader alone, and prints both and
their ratios. Run from the project root::

    .venv/bin/python benchmarks/io.py            # 24 h
    .venv/bin/python benchmarks/io.py --hours 1  # quicker
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys, time
from pathlib import Path
which, path = sys.argv[1], Path(sys.argv[2])


def peak_mb():  # VmHWM: this process' peak resident memory (reset by exec, unlike ru_maxrss)
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM")


import numpy as np
if which == "imucal":
    import pyarrow.compute, pyarrow.csv  # imported by read_log on first use
    from imucal.io.readers import read_log
else:
    import pandas as pd
before = peak_mb()
start = time.perf_counter()
if which == "imucal":
    log = read_log(path)
    rows, check = log.n_samples, float(log.accel[:, 2].sum())
else:
    frame = pd.read_csv(path)
    rows, check = len(frame), float(frame.iloc[:, 6].sum())
elapsed = time.perf_counter() - start
after = peak_mb()
print(json.dumps({"seconds": elapsed, "peak_mb": after, "net_mb": after - before,
                  "rows": rows, "check": check}))
"""


def generate(path: Path, hours: float, rate_hz: float, *, seed: int = 0) -> int:
    """Write a static-unit EuRoC CSV with gyroscope; returns the number of rows."""
    from imucal.io.logs import LogWriter

    n = round(hours * 3600 * rate_hz)
    dt_ns = round(1e9 / rate_hz)
    rng = np.random.default_rng(seed)
    chunk = 500_000
    t0 = 1_403_636_579_758_555_392
    with LogWriter(path, has_gyro=True) as writer:
        for start in range(0, n, chunk):
            m = min(chunk, n - start)
            t = t0 + np.arange(start, start + m, dtype=np.int64) * dt_ns
            gyro = rng.normal(0.0, 0.005, (m, 3))
            accel = rng.normal(0.0, 0.02, (m, 3)) + np.array([0.0, 0.0, 9.80665])
            writer.append(t, accel, gyro)
            print(f"  generating: {100 * (start + m) / n:5.1f} %", end="\r", file=sys.stderr)
    print(file=sys.stderr)
    return n


def measure(which: str, path: Path) -> dict[str, float]:
    """Run one reader in a fresh interpreter and return its timing and memory."""
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", CHILD, which, str(path)],
        check=True,
        capture_output=True,
        text=True,
        cwd=root,
    )
    data: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0, help="log length, h [24]")
    parser.add_argument("--rate", type=float, default=100.0, help="sampling rate, Hz [100]")
    parser.add_argument("--repeat", type=int, default=2, help="runs per reader, best kept [2]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="imucal-bench-") as tmp:
        path = Path(tmp) / "imu0.csv"
        print(f"writing {args.hours:g} h at {args.rate:g} Hz to {path}", file=sys.stderr)
        start = time.perf_counter()
        rows = generate(path, args.hours, args.rate)
        write_s = time.perf_counter() - start
        size_mb = path.stat().st_size / 1e6
        runs: dict[str, list[dict[str, float]]] = {"pandas": [], "imucal": []}
        for k in range(args.repeat):  # interleaved, so load changes hit both alike
            for which in ("pandas", "imucal"):
                print(f"reading with {which} ({k + 1}/{args.repeat})", file=sys.stderr)
                runs[which].append(measure(which, path))
        results: dict[str, dict[str, float]] = {}
        for which, done in runs.items():  # best of the runs
            results[which] = min(done, key=lambda r: r["seconds"])
            results[which]["peak_mb"] = min(r["peak_mb"] for r in done)
            results[which]["net_mb"] = min(r["net_mb"] for r in done)
        assert results["pandas"]["rows"] == results["imucal"]["rows"] == rows
        assert math.isclose(results["pandas"]["check"], results["imucal"]["check"], rel_tol=1e-12)
    output_mb = rows * (8 + 6 * 8) / 1e6
    print(f"log: {rows} rows ({args.hours:g} h at {args.rate:g} Hz), {size_mb:.0f} MB CSV, ")
    print(f"     written by LogWriter in {write_s:.1f} s; arrays in memory {output_mb:.0f} MB")
    print(f"{'reader':<18}{'time [s]':>10}{'peak RSS [MB]':>16}{'read peak [MB]':>16}")
    for which, label in (("pandas", "pandas.read_csv"), ("imucal", "imucal read_log")):
        r = results[which]
        print(f"{label:<18}{r['seconds']:>10.2f}{r['peak_mb']:>16.0f}{r['net_mb']:>16.0f}")
    p, i = results["pandas"], results["imucal"]
    print(
        f"ratio imucal/pandas: time {i['seconds'] / p['seconds']:.2f}, "
        f"peak RSS {i['peak_mb'] / p['peak_mb']:.2f}, "
        f"read peak (peak minus imports) {i['net_mb'] / p['net_mb']:.2f}"
    )
    print("(imucal validates every cell, line and timestamp; pandas only parses)")


if __name__ == "__main__":
    main()

"""Many inputs at once: ``imucal allan --jobs``, ``imucal pipeline --jobs`` and
``imucal align --jobs`` against the serial run of the same command on the same inputs,
in the same run (issue #12).

Simulates N static logs (ADXL335/LY510 units, ``--hours`` at 100 Hz, Parquet) and B
bodies of two units with 10-minute multi-position logs (50 poses), then times each
whole command as a process, ``--jobs 1`` (the baseline) and ``--jobs J``, and prints
wall and CPU time, their ratios to the serial run, and whether both runs wrote the same
files, byte for byte (the pipeline's manifest holds times and is left out). The
pipeline folder holds only the static logs (its allan steps), without figures or
report.

    .venv/bin/python benchmarks/jobs.py [--logs 4] [--hours 6] [--bodies 8] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from imucal.io.logs import ImuLog, write_log
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos
from imucal.simulate.static import preset_unit, simulate_static


def _timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU time (s) of a child process running ``argv`` (it must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _files(folder: Path) -> dict[Path, bytes]:
    return {
        p.relative_to(folder): p.read_bytes()
        for p in folder.rglob("*")
        if p.is_file() and p.name not in ("manifest.yaml", ".imucal.lock")
    }


def _row(label: str, serial: tuple[float, float], parallel: tuple[float, float], jobs: int) -> None:
    print(f"  {label}")
    print(f"    --jobs 1 (baseline): wall {serial[0]:6.2f} s  CPU {serial[1]:6.2f} s")
    print(
        f"    --jobs {jobs}:            wall {parallel[0]:6.2f} s  CPU {parallel[1]:6.2f} s  "
        f"= {serial[0] / parallel[0]:.2f}x faster in wall time, "
        f"{parallel[1] / serial[1]:.2f}x the CPU"
    )


def align_figures(root: Path, imucal: str, bodies: int, jobs: int) -> bool:
    """``imucal align`` on ``bodies`` bodies, serial against ``--jobs jobs``; True when
    both wrote the same calibration file."""
    argv = [imucal, "align"]
    for b in range(bodies):
        units = (f"b{b}u0", f"b{b}u1")
        # 30 s rest + 49 x (8 s pose + 3.6 s move) = 598.4 s per unit
        config = MultiposConfig(
            poses=50,
            units=units,
            body=f"body{b}",
            initial_rest_s=30.0,
            pose_s=8.0,
            move_s=3.6,
            seed=b + 1,
        )
        write_multipos(simulate_multipos(config), root / f"body{b}")
        argv += [str(root / f"body{b}" / f"{u}.csv") for u in units]
        argv += ["--body", f"body{b}={units[0]},{units[1]}"]
    serial = _timed([*argv, "-o", str(root / "serial.yaml"), "--jobs", "1"])
    parallel = _timed([*argv, "-o", str(root / "parallel.yaml"), "--jobs", str(jobs)])
    _row(f"imucal align, {bodies} bodies x 2 units x 10 min at 100 Hz", serial, parallel, jobs)
    return (root / "serial.yaml").read_bytes() == (root / "parallel.yaml").read_bytes()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=4, help="static logs")
    parser.add_argument("--hours", type=float, default=6.0, help="length of each log, h")
    parser.add_argument("--bodies", type=int, default=8, help="bodies for align (0: none)")
    parser.add_argument("--jobs", type=int, default=2, help="processes of the --jobs runs")
    args = parser.parse_args()
    imucal = str(Path(sys.executable).with_name("imucal"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        static = root / "in" / "static"
        static.mkdir(parents=True)
        logs = []
        for k in range(args.logs):
            unit = preset_unit(f"imu{k}", "adxl335")
            sim = simulate_static(unit, duration_s=args.hours * 3600, rate_hz=100.0, seed=20 + k)
            path = static / f"imu{k}.parquet"
            write_log(path, ImuLog(unit=f"imu{k}", t_ns=sim.t_ns, accel=sim.accel, gyro=sim.gyro))
            logs.append(str(path))
        print(
            f"{args.logs} static logs x {args.hours:g} h at 100 Hz (Parquet); "
            f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f} at the start:"
        )
        same = True
        runs = {}
        for jobs in (1, args.jobs):
            runs[("allan", jobs)] = _timed(
                [imucal, "allan", *logs, "-o", str(root / f"allan{jobs}"), "--jobs", str(jobs)]
            )
        same &= _files(root / "allan1") == _files(root / f"allan{args.jobs}")
        _row("imucal allan LOGS -o DIR", runs[("allan", 1)], runs[("allan", args.jobs)], args.jobs)
        for jobs in (1, args.jobs):
            out = root / f"pipeline{jobs}"
            argv = [imucal, "pipeline", str(root / "in"), "-o", str(out), "--no-plots"]
            runs[("pipeline", jobs)] = _timed([*argv, "--no-report", "--jobs", str(jobs)])
        same &= _files(root / "pipeline1") == _files(root / f"pipeline{args.jobs}")
        _row(
            "imucal pipeline DIR -o OUT --no-plots --no-report (static/ only)",
            runs[("pipeline", 1)],
            runs[("pipeline", args.jobs)],
            args.jobs,
        )
        if args.bodies > 0:
            (root / "align").mkdir()
            same &= align_figures(root / "align", imucal, args.bodies, args.jobs)
        print(f"  outputs identical to the serial runs: {same}")
        print(f"  load {os.getloadavg()[0]:.1f} at the end")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Speed of ``imucal align`` on a 10-minute multi-position log at 100 Hz (two units).

Prints the time of each stage and its ratio to a baseline measured in the same run:
``pandas.read_csv`` of the same two CSV files (the least any command reading them pays).

With ``--bodies B`` it times instead the whole command, as a process, on B bodies of
two units each (10-minute logs, seeds 1...B), once with ``--jobs 1`` (the baseline)
and once with ``--jobs J`` (``--jobs``, default 2), prints wall and CPU time and their
ratio to the serial run, and checks that both wrote the same calibration file, byte
for byte.

    .venv/bin/python benchmarks/align.py
    .venv/bin/python benchmarks/align.py --bodies 6 --jobs 2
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

import pandas as pd

from imucal.calibration.files import write_calibration
from imucal.calibration.procedure import AlignSettings, calibrate
from imucal.io.readers import read_log
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos


def _config(
    seed: int, body: str = "body", units: tuple[str, ...] = ("imu0", "imu1")
) -> MultiposConfig:
    # 30 s rest + 49 x (8 s pose + 3.6 s move) = 598.4 s, 59 840 samples per unit.
    return MultiposConfig(
        poses=50,
        units=units,
        body=body,
        initial_rest_s=30.0,
        pose_s=8.0,
        move_s=3.6,
        seed=seed,
    )


def _timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU time (s) of a child process running ``argv`` (it must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def jobs_figures(bodies: int, jobs: int) -> None:
    """``imucal align`` on ``bodies`` bodies, serial against ``--jobs jobs``."""
    imucal = str(Path(sys.executable).with_name("imucal"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        argv = [imucal, "align"]
        for b in range(bodies):
            units = (f"b{b}u0", f"b{b}u1")
            run = simulate_multipos(_config(b + 1, f"body{b}", units))
            write_multipos(run, folder / f"body{b}")
            argv += [str(folder / f"body{b}" / f"{u}.csv") for u in units]
            argv += ["--body", f"body{b}={units[0]},{units[1]}"]
        serial = _timed([*argv, "-o", str(folder / "serial.yaml"), "--jobs", "1"])
        parallel = _timed([*argv, "-o", str(folder / "parallel.yaml"), "--jobs", str(jobs)])
        same = (folder / "serial.yaml").read_bytes() == (folder / "parallel.yaml").read_bytes()
    load = os.getloadavg()[0]
    print(
        f"imucal align, {bodies} bodies x 2 units x 10 min at 100 Hz "
        f"({os.cpu_count()} cores, load {load:.1f}):"
    )
    print(f"  --jobs 1 (baseline): wall {serial[0]:6.2f} s  CPU {serial[1]:6.2f} s")
    print(
        f"  --jobs {jobs}:            wall {parallel[0]:6.2f} s  CPU {parallel[1]:6.2f} s  "
        f"= {serial[0] / parallel[0]:.2f}x faster in wall time, "
        f"{parallel[1] / serial[1]:.2f}x the CPU"
    )
    print(f"  calibration files identical: {same}")
    if not same:
        raise SystemExit("the --jobs run wrote another calibration file than the serial run")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, default=0, help="time --jobs on this many bodies")
    parser.add_argument("--jobs", type=int, default=2, help="processes of the --jobs run")
    args = parser.parse_args()
    if args.bodies > 0:
        jobs_figures(args.bodies, args.jobs)
        return
    # 30 s rest + 49 x (8 s pose + 3.6 s move) = 598.4 s, 59 840 samples per unit.
    config = _config(1)
    run = simulate_multipos(config)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_multipos(run, folder)
        paths = [folder / "imu0.csv", folder / "imu1.csv"]
        t0 = time.perf_counter()
        for path in paths:
            pd.read_csv(path)
        baseline = time.perf_counter() - t0
        t0 = time.perf_counter()
        logs = {p.stem: read_log(p) for p in paths}
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = calibrate(logs, {"body": ["imu0", "imu1"]}, AlignSettings())
        t_cal = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_calibration(folder / "calibration.yaml", result.to_calibration_file())
        t_write = time.perf_counter() - t0
    n = run.logs["imu0"].n_samples
    print(
        f"log: 2 units x {n} samples ({n / config.rate_hz / 60:.1f} min at 100 Hz), "
        f"{len(result.bodies[0].intervals)} poses found"
    )
    print(f"baseline pandas.read_csv (2 files): {baseline:.3f} s")
    for name, value in (("read_log", t_read), ("calibrate", t_cal), ("write", t_write)):
        print(f"{name:>10}: {value:.3f} s  ({value / baseline:.2f} x baseline)")
    total = t_read + t_cal + t_write
    print(f"{'total':>10}: {total:.3f} s  ({total / baseline:.2f} x baseline)")


if __name__ == "__main__":
    main()

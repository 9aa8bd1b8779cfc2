"""Speed of ``imucal align`` on a 10-minute multi-position log at 100 Hz (two units).

Prints the time of each stage and its ratio to a baseline measured in the same run:
``pandas.read_csv`` of the same two CSV files (the least any command reading them pays).

    .venv/bin/python benchmarks/align.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pandas as pd

from imucal.calibration.files import write_calibration
from imucal.calibration.procedure import AlignSettings, calibrate
from imucal.io.readers import read_log
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos


def main() -> None:
    # 30 s rest + 49 x (8 s pose + 3.6 s move) = 598.4 s, 59 840 samples per unit.
    config = MultiposConfig(
        poses=50, units=("imu0", "imu1"), initial_rest_s=30.0, pose_s=8.0, move_s=3.6, seed=1
    )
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

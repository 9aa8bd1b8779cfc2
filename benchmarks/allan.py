"""Benchmark: imucal's overlapping Allan deviation against ``allantools.oadev``, and the
whole ``imucal allan`` command against the floor of any Allan computation.

In process, on the same arrays: 6 channels (a 6-axis IMU) of 24 h at 100 Hz, 8.64 M
samples each, octave taus (imucal's compiled loops loaded beforehand, their start-up
time printed). Printed: both times, their ratio, the largest relative difference of the
deviations, and the peak memory each adds over the input arrays (tracemalloc, which
sees numpy's allocations). Then the dense-tau time.

With ``--command``, the whole ``imucal allan`` command on a simulated Parquet log (and
CSV with ``--csv``). **The floor and the command are both measured as whole processes**
(a fresh interpreter each, imports included, timed by ``/usr/bin/time``: CPU = user +
sys, wall, peak RSS), as a user runs them: the floor is a script that imports numpy and
pyarrow, reads the file and takes one cumulative sum per channel, once with pyarrow's
whole-table reader and once in 64 k-row batches into preallocated arrays, and the batches
once more with numpy's arrays on 4 kB pages (``NUMPY_MADVISE_HUGEPAGE=0``), as the
command has them (transparent huge pages cost seconds of system time on the development
machine); the cheapest of the three in CPU is the floor. Floor and command are run
``--command-repeat`` times, interleaved (the load of a shared machine drifts), and the
medians compared; ``allantools.oadev`` alone runs interleaved with them too (a fresh
process that reads the Parquet log, then times only the six calls), so that the
command's CPU is compared with the baseline's under the same load. Each figure is printed as a ratio
against its baseline of the same run: the command against the floor (CPU and wall),
against ``allantools.oadev`` alone (its in-process time above), the CSV command against
the CSV floor, and the peak RSS against the raw data (the six channels and timestamps as
arrays, 8 bytes a value).

Usage::

    .venv/bin/python benchmarks/allan.py [--hours 24] [--rate 100] [--command [--csv]]
        [--command-repeat 3] [--before REV] [--log PARQUET]

Timings on a shared machine are noisy (the system time of page faults varies most); the
ratios within one run are what counts.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from imucal.noise.adev import allan_deviation  # noqa: E402
from imucal.noise.analysis import load_kernels  # noqa: E402
from imucal.simulate.static import preset_unit, simulate_static  # noqa: E402


def measured(func: Callable[[], Any], *, memory: bool = True) -> tuple[Any, float, float]:
    """Run ``func``; return its result, wall time (s) and peak traced memory (MB).

    The time comes from an untraced run (tracemalloc slows every allocation, and the
    two implementations allocate very differently); the memory from a second, traced run.
    """
    started = time.perf_counter()
    result = func()
    elapsed = time.perf_counter() - started
    peak = 0
    if memory:
        tracemalloc.start()
        func()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return result, elapsed, peak / 1e6


def main() -> None:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="interleaved repetitions")
    parser.add_argument("--command", action="store_true", help="also time `imucal allan`")
    parser.add_argument("--csv", action="store_true", help="with --command, also from CSV")
    parser.add_argument(
        "--command-repeat",
        type=int,
        default=3,
        help="interleaved runs of the floor and the command (medians compared)",
    )
    parser.add_argument(
        "--log",
        type=Path,
        metavar="PARQUET",
        help="with --command, time the commands on this existing 6-channel Parquet log of "
        "the same --hours and --rate (e.g. from imucal simulate static) instead of writing "
        "the simulated one",
    )
    parser.add_argument(
        "--before",
        metavar="REV",
        help="with --command, also run `imucal allan` with the library as at git REV "
        "(benchmarks/before.py) and print the ratio",
    )
    args = parser.parse_args()

    import allantools

    duration = args.hours * 3600.0
    print(f"simulating {args.hours:g} h at {args.rate:g} Hz, 6 channels ...", file=sys.stderr)
    sim = simulate_static(
        preset_unit("bench", "adxl335"), duration_s=duration, rate_hz=args.rate, seed=args.seed
    )
    assert sim.gyro is not None
    data = np.ascontiguousarray(np.hstack([sim.gyro, sim.accel]))
    columns = [np.ascontiguousarray(data[:, c]) for c in range(6)]
    n = data.shape[0]
    raw_mb = data.nbytes / 1e6
    print(f"samples per channel: {n}; raw arrays: {raw_mb:.0f} MB")
    print(f"cpus: {os.cpu_count()}; load average: {os.getloadavg()[0]:.2f}")

    def baseline(taus: np.ndarray) -> np.ndarray:
        devs = []
        for x in columns:
            _, dev, _, _ = allantools.oadev(x, rate=args.rate, data_type="freq", taus=taus)
            devs.append(dev)
        return np.column_stack(devs)

    # numba's start-up (import, LLVM, loops from the disk cache) is paid once per process,
    # as by the command; timed separately, not in the first repetition
    started = time.perf_counter()
    load_kernels()
    print(f"numba start-up (import + cached loops): {time.perf_counter() - started:.2f} s")

    # interleaved repetitions: the load of a shared machine drifts; medians are compared
    taus = np.asarray(2.0 ** np.arange(0, (n // 4).bit_length())) / args.rate
    t_ours_all, t_theirs_all, t_ours1_all, cpu_theirs_all = [], [], [], []
    for _ in range(args.repeat):
        ours, t, _ = measured(lambda: allan_deviation(data, args.rate, "octave"), memory=False)
        t_ours_all.append(t)
        cpu0 = time.process_time()
        theirs, t, _ = measured(lambda: baseline(taus), memory=False)
        cpu_theirs_all.append(time.process_time() - cpu0)
        t_theirs_all.append(t)
        ours1, t, _ = measured(
            lambda: allan_deviation(data, args.rate, "octave", workers=1), memory=False
        )
        t_ours1_all.append(t)
    t_ours, t_theirs, t_ours1 = (
        float(np.median(v)) for v in (t_ours_all, t_theirs_all, t_ours1_all)
    )
    cpu_theirs = float(np.median(cpu_theirs_all))
    assert np.allclose(ours.tau_s, taus)
    _, _, mem_ours = measured(lambda: allan_deviation(data, args.rate, "octave"))
    _, _, mem_theirs = measured(lambda: baseline(taus))
    print(f"octave taus: {taus.size} ({taus[0]:g} s to {taus[-1]:g} s); median of {args.repeat}")
    diff = float(np.max(np.abs(ours.adev - theirs) / theirs))
    diff1 = float(np.max(np.abs(ours1.adev - theirs) / theirs))
    print()
    print("overlapping ADEV, 6 channels, octave taus")
    print(
        f"  allantools.oadev          {t_theirs:8.2f} s   peak +{mem_theirs:7.0f} MB"
        f"   (CPU {cpu_theirs:.2f} s)"
    )
    print(
        f"  imucal (2 threads)        {t_ours:8.2f} s   peak +{mem_ours:7.0f} MB"
        f"   ratio {t_theirs / t_ours:5.1f}x"
    )
    gap = " " * 21
    print(f"  imucal (1 thread)         {t_ours1:8.2f} s{gap}ratio {t_theirs / t_ours1:5.1f}x")
    print(f"  load average now: {os.getloadavg()[0]:.2f}")
    print(f"  largest relative difference: {diff:.2e} (2 threads), {diff1:.2e} (1 thread)")

    dense, t_dense, _ = measured(lambda: allan_deviation(data, args.rate, "dense"), memory=False)
    print(f"  imucal dense ({dense.tau_s.size} taus, 50/decade) {t_dense:6.2f} s")

    if args.command:
        from imucal.io.logs import ImuLog, write_log

        with tempfile.TemporaryDirectory() as tmp:
            log_path = args.log if args.log is not None else Path(tmp) / "imu0.parquet"
            log = ImuLog("imu0", sim.t_ns, sim.accel, sim.gyro)
            if args.log is None:
                write_log(log_path, log)
            csv_path = None
            if args.csv:
                csv_path = Path(tmp) / "imu0.csv"
                write_log(csv_path, log)
            del data, columns, sim, log
            with_t = raw_mb + n * 8 / 1e6  # the int64 timestamps too
            print()
            print(f"whole commands on the {args.hours:g}-h log, fresh processes (CPU = user + sys)")
            rows = [("parquet", log_path)] + ([("csv", csv_path)] if csv_path else [])
            for kind, path in rows:
                assert path is not None
                out = Path(tmp) / f"out-{kind}"
                cmd = [sys.executable, "-m", "imucal", "allan", str(path), "-o"]
                cmd.append(str(out / "a.yaml"))
                full_cmd = [*cmd, "--plot", str(out / "a.png"), "--kalibr", str(out / "k.yaml")]
                runs: dict[str, list[Child]] = {
                    "table": [],
                    "batches": [],
                    "small pages": [],
                    "bare": [],
                    "full": [],
                }
                loads = []
                oadev_cpu: list[float] = []
                for _ in range(max(1, args.command_repeat)):
                    loads.append(os.getloadavg()[0])
                    runs["table"].append(child(_FLOOR, str(path), kind, "table"))
                    runs["batches"].append(child(_FLOOR, str(path), kind, "batches"))
                    # the floor with numpy's arrays on ordinary pages, as the command has
                    # them (commands/allan.py): the same advantage for the baseline
                    runs["small pages"].append(
                        child(_FLOOR, str(path), kind, "batches", env=_SMALL_PAGES)
                    )
                    runs["bare"].append(child(None, *cmd, "--force"))
                    runs["full"].append(child(None, *full_cmd, "--force"))
                    if kind == "parquet":  # the baseline under the same load as the runs
                        oadev_cpu.append(oadev_child(path, args.rate))
                table, batches, small, bare, full = (median_child(runs[k]) for k in runs)
                floor = min(table, batches, small, key=lambda r: r.cpu_s)
                old = None
                if args.before:
                    from before import prepare

                    folder = Path(tmp) / "before"
                    folder.mkdir(exist_ok=True)
                    prefix = prepare(args.before, folder)
                    old = child(None, *prefix, *cmd[3:], "--force")
                print(
                    f"  {kind}: floor = read the file + one cumulative sum per channel; "
                    f"medians of {len(runs['bare'])} interleaved runs (load average "
                    f"{min(loads):.1f}-{max(loads):.1f})"
                )
                for label, r in (
                    ("floor, pyarrow table", table),
                    ("floor, batches", batches),
                    ("floor, batches, 4 kB pages", small),
                ):
                    mark = "  <- the floor (least CPU)" if r is floor else ""
                    print(f"    {label:<28}{r.text()}{mark}")
                for label, r in (("imucal allan", bare), ("  + plot + Kalibr", full)):
                    print(
                        f"    {label:<28}{r.text()}   ratio to floor: "
                        f"CPU {r.cpu_s / floor.cpu_s:4.2f}x, wall {r.wall_s / floor.wall_s:4.2f}x"
                    )
                wall_ratio = bare.wall_s / floor.wall_s
                print(
                    f"    WALL: imucal allan {bare.wall_s:.2f} s = {wall_ratio:.2f}x the floor's "
                    f"{floor.wall_s:.2f} s (target 1.5x); CPU {bare.cpu_s:.2f} s = "
                    f"{bare.cpu_s / floor.cpu_s:.2f}x the floor's {floor.cpu_s:.2f} s"
                )
                if old is not None:
                    print(
                        f"    {'imucal allan at ' + args.before[:10]:<28}{old.text()}   ratio to "
                        f"floor: CPU {old.cpu_s / floor.cpu_s:4.2f}x; now "
                        f"{old.cpu_s / bare.cpu_s:4.2f}x less CPU, "
                        f"RSS {bare.rss_mb / old.rss_mb:4.2f}x"
                    )
                print(
                    f"    imucal allan against allantools.oadev alone (above: CPU "
                    f"{cpu_theirs:.2f} s, wall {t_theirs:.2f} s): {cpu_theirs / bare.cpu_s:4.1f}x "
                    f"less CPU, {t_theirs / bare.wall_s:4.1f}x less wall"
                )
                if oadev_cpu:
                    interleaved = float(np.median(oadev_cpu))
                    print(
                        f"    allantools.oadev alone in a fresh process, interleaved with the runs "
                        f"(CPU of the calls, median of {len(oadev_cpu)}): {interleaved:.2f} s; "
                        f"imucal allan {interleaved / bare.cpu_s:4.1f}x less CPU"
                    )
                print(
                    f"    peak RSS {bare.rss_mb:.0f} MB = {bare.rss_mb / with_t:.2f}x the raw data "
                    f"with timestamps ({with_t:.0f} MB), {bare.rss_mb / raw_mb:.2f}x the 6 channels"
                )
            print(f"  load average now: {os.getloadavg()[0]:.2f}")


_OADEV = """
import sys, time
import numpy as np
import pyarrow.parquet as pq
import allantools
path, rate = sys.argv[1], float(sys.argv[2])
table = pq.read_table(path)
columns = [np.ascontiguousarray(table.column(i).to_numpy()) for i in range(1, 7)]
n = columns[0].shape[0]
taus = np.asarray(2.0 ** np.arange(0, (n // 4).bit_length())) / rate
started = time.process_time()
for x in columns:
    allantools.oadev(x, rate=rate, data_type="freq", taus=taus)
print(time.process_time() - started)
"""
"""``allantools.oadev`` of the six channels of a Parquet log at octave taus, in a fresh
process: the CPU seconds of the calls alone (reading and imports not counted)."""


def oadev_child(path: Path, rate: float) -> float:
    """CPU seconds of :data:`_OADEV` on ``path`` (a fresh process, as the commands)."""
    proc = subprocess.run(
        [sys.executable, "-c", _OADEV, str(path), str(rate)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        raise SystemExit(proc.returncode)
    return float(proc.stdout.split()[-1])


_FLOOR = """
import sys
import numpy as np
path, kind, variant = sys.argv[1:4]
if kind == "parquet":
    import pyarrow.parquet as pq
    if variant == "table":
        table = pq.read_table(path)
        cols = [table.column(i).to_numpy() for i in range(table.num_columns)]
    else:
        f = pq.ParquetFile(path, pre_buffer=False)
        n = f.metadata.num_rows
        width = f.metadata.num_columns
        cols = [np.empty(n, dtype=np.int64)] + [np.empty(n) for _ in range(width - 1)]
        row = 0
        for batch in f.iter_batches(batch_size=65536, use_threads=False):
            k = batch.num_rows
            for c, column in enumerate(batch.columns):
                cols[c][row : row + k] = column.to_numpy()
            row += k
else:
    import pyarrow.csv as pacsv
    if variant == "table":
        table = pacsv.read_csv(path)
        cols = [table.column(i).to_numpy() for i in range(table.num_columns)]
    else:
        parts = [[] for _ in range(7)]
        for batch in pacsv.open_csv(path):
            for c, column in enumerate(batch.columns[:7]):
                parts[c].append(column.to_numpy())
        cols = [np.concatenate(p) for p in parts]
buf = np.empty(cols[0].shape[0])
for x in cols[1:7]:
    np.cumsum(x, out=buf)
"""


@dataclass(frozen=True)
class Child:
    """CPU (user + sys) and wall seconds, the user and system parts, and peak RSS (MB) of
    a child process."""

    cpu_s: float
    wall_s: float
    rss_mb: float
    user_s: float = 0.0
    sys_s: float = 0.0

    def text(self) -> str:
        return (
            f"CPU {self.cpu_s:6.2f} s (user {self.user_s:5.2f}, sys {self.sys_s:5.2f})  "
            f"wall {self.wall_s:6.2f} s  RSS {self.rss_mb:5.0f} MB"
        )


def median_child(runs: list[Child]) -> Child:
    """The median of each figure over ``runs`` (figure by figure)."""
    return Child(
        *(
            float(np.median([getattr(r, name) for r in runs]))
            for name in ("cpu_s", "wall_s", "rss_mb", "user_s", "sys_s")
        )
    )


_SMALL_PAGES = {"NUMPY_MADVISE_HUGEPAGE": "0"}
"""numpy without transparent huge pages for its large arrays (read at its import)."""


def child(script: str | None, *args: str, env: dict[str, str] | None = None) -> Child:
    """Run ``python -c script args`` (or the command ``args``) in a fresh process, with
    ``env`` added to the environment; its CPU time (user + sys), wall time and peak RSS,
    from ``/usr/bin/time`` (a child forked from this big process would inherit its peak
    RSS)."""
    cmd = [sys.executable, "-c", script, *args] if script is not None else list(args)
    environment = {**os.environ, **(env or {})}
    with tempfile.NamedTemporaryFile("r") as report:
        timed = ["/usr/bin/time", "-o", report.name, "-f", "%e %U %S %M", *cmd]
        proc = subprocess.run(
            timed, capture_output=True, text=True, cwd=ROOT, check=False, env=environment
        )
        if proc.returncode != 0:
            print(proc.stderr, file=sys.stderr)
            raise SystemExit(proc.returncode)
        wall, user, system, kb = report.read().split()[-4:]
    return Child(
        float(user) + float(system), float(wall), int(kb) / 1e3, float(user), float(system)
    )


if __name__ == "__main__":
    main()

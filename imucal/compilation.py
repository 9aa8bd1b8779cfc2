"""Tell the user while numba compiles, with an estimate of how long is left.

The compiled loops (:mod:`imucal.estimation.kernel` and, for mechanisms of 100 states
or more, :mod:`imucal.estimation.kernel_large`; :mod:`imucal.noise.adev_kernel`,
:mod:`imucal.noise.scan_kernel`, :mod:`imucal.noise.robust_kernel`) are cached on disk;
only the first run on a machine (or
after their source changed, or with an empty ``NUMBA_CACHE_DIR``) compiles them, which
for the filter's loop takes tens of seconds of CPU with nothing else to show. A command
calls :func:`watch_compilation` once with its progress function; from then on, whenever
numba compiles a function that was not in its cache (numba's ``numba:compile`` event,
fired on cache misses only), a reporter thread sends a line at once and then every
``interval_s`` seconds: the time elapsed and an estimate of the time left (a compile
expected to be short is told only if it lasts more than two seconds).

The estimate is the CPU time that compile took the last time on this machine (stored in
``imucal-compile-times.json`` next to numba's cache of the function's module), or a
figure measured on the development machine when there is none, converted to wall time
by the share of a core the compiling thread has had so far (on a busy machine a compile
gets less than a whole core). Nested compiles (a function's callees) are reported as
part of the outermost one.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: CPU seconds of a compile from an empty cache, measured on the development machine
#: (2 cores, numba 0.68; the filter's loop 24-27 s at load 5-9 after issue #12's second
#: session), used until this machine has measured its own; by function (module-qualified
#: name).
DEFAULT_COMPILE_CPU_S = {
    "imucal.estimation.kernel.run_steps": 25.0,
    "imucal.estimation.kernel_large.run_steps_large": 31.0,
    "imucal.estimation.kernel_decimated.run_steps_decimated": 33.0,
    "imucal.noise.adev_kernel.column_sums": 1.0,
    "imucal.noise.adev_kernel.running_sum_into": 0.3,
    "imucal.noise.adev_kernel.sum_squares_into": 0.8,
    "imucal.noise.scan_kernel.extremes": 1.0,
    "imucal.noise.robust_kernel._kth_pairs": 2.2,
    "imucal.noise.robust_kernel.running_median": 0.4,
    "imucal.noise.scan_kernel.window_moments": 1.0,
    "imucal.noise.scan_kernel.interval_median": 0.4,
    "imucal.noise.scan_kernel.window_sums": 0.7,
    "imucal.noise.robust_kernel._diff_mad_floor": 1.2,
}
#: Used for a function in neither the store nor the table above, CPU s.
FALLBACK_COMPILE_CPU_S = 5.0
#: Name of the file of measured compile times, next to numba's cache files.
STORE_NAME = "imucal-compile-times.json"
#: Seconds between two lines while a compile runs.
INTERVAL_S = 3.0
#: A compile expected to take less CPU than this (s) is told only once it has lasted
#: this long (wall), so that the loops of ``imucal allan`` (about a second) stay quiet.
QUIET_BELOW_S = 2.0

#: Friendlier names of the compiled entry points, for the messages.
LABELS = {
    "imucal.estimation.kernel.run_steps": "the filter's loop",
    "imucal.estimation.kernel_large.run_steps_large": "the filter's loop for large mechanisms",
    "imucal.estimation.kernel_decimated.run_steps_decimated": "the filter's loop with the "
    "constraint update every K-th sample",
    "imucal.noise.adev_kernel.column_sums": "the Allan deviation's loops",
    "imucal.noise.adev_kernel.running_sum_into": "the Allan deviation's loops",
    "imucal.noise.adev_kernel.sum_squares_into": "the Allan deviation's loops",
    "imucal.noise.scan_kernel.extremes": "the static check's scan",
    "imucal.noise.robust_kernel._kth_pairs": "the static and unit checks' medians",
    "imucal.noise.robust_kernel.running_median": "the motion check's running median",
    "imucal.noise.scan_kernel.window_moments": "the unit check's window scan",
    "imucal.noise.scan_kernel.interval_median": "the median sampling interval",
    "imucal.noise.scan_kernel.window_sums": "the motion check's window sums",
    "imucal.noise.robust_kernel._diff_mad_floor": "the motion check's noise bound",
}


def _thread_cpu_clock() -> Callable[[], float]:
    """A function returning the CPU seconds of the calling thread so far, readable from
    another thread (Linux: the thread's CPU clock; elsewhere the process's CPU time)."""
    try:
        clock = time.pthread_getcpuclockid(threading.get_ident())
        time.clock_gettime(clock)
    except (AttributeError, OSError):
        return time.process_time
    return lambda: time.clock_gettime(clock)


def _store_path(dispatcher: Any) -> Path | None:
    """The measured-times file next to numba's cache of ``dispatcher``'s module."""
    cache = getattr(dispatcher, "_cache", None)
    folder = getattr(cache, "_cache_path", None)
    return None if folder is None else Path(folder) / STORE_NAME


def _read_store(path: Path | None) -> dict[str, float]:
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {k: float(v) for k, v in data.items() if isinstance(v, int | float) and v > 0}


def _write_store(path: Path | None, name: str, cpu_s: float) -> None:
    """Record ``cpu_s`` for ``name`` (best effort: a read-only cache stays unrecorded)."""
    if path is None:
        return
    data = _read_store(path)
    data[name] = round(cpu_s, 2)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True), encoding="utf-8")
        tmp.replace(path)
    except OSError:
        tmp.unlink(missing_ok=True)


def expected_cpu_s(name: str, store: dict[str, float]) -> float:
    """The CPU seconds a compile of ``name`` is expected to take (see the module notes)."""
    return store.get(name, DEFAULT_COMPILE_CPU_S.get(name, FALLBACK_COMPILE_CPU_S))


def remaining_text(elapsed_s: float, used_cpu_s: float, expected_s: float) -> str:
    """``"about N s left"`` from the wall time elapsed, the CPU used and the CPU expected.

    The CPU still needed is converted to wall time by the share of a core the compile
    has had so far (at least 5 %, at most one core). Past the expected CPU the text
    says so instead.
    """
    left_cpu = expected_s - used_cpu_s
    if left_cpu <= 0:
        return f"past the {expected_s:.0f} s of CPU expected, nearly done"
    share = min(1.0, max(0.05, used_cpu_s / elapsed_s)) if elapsed_s > 0.5 else 1.0
    return f"about {left_cpu / share:.0f} s left"


class _Reporter:
    """The ``numba:compile`` listener and its reporting thread (one per process)."""

    def __init__(self) -> None:
        self.report: Callable[[str], None] | None = None
        self.interval_s = INTERVAL_S
        self.depth = 0
        self.lock = threading.Lock()
        self.stop: threading.Event | None = None
        self.thread: threading.Thread | None = None
        self.started = 0.0
        self.cpu: Callable[[], float] = time.process_time
        self.cpu0 = 0.0
        self.name = ""
        self.store_path: Path | None = None
        self.announced = False

    def on_start(self, dispatcher: Any) -> None:
        self.depth += 1
        if self.depth != 1 or self.report is None:
            return
        func = dispatcher.py_func
        self.name = f"{func.__module__}.{func.__qualname__}"
        self.store_path = _store_path(dispatcher)
        expected = expected_cpu_s(self.name, _read_store(self.store_path))
        self.cpu = _thread_cpu_clock()
        self.cpu0 = self.cpu()
        self.started = time.perf_counter()
        label = LABELS.get(self.name, self.name)
        report = self.report
        stop = threading.Event()
        self.announced = False
        start_line = (
            f"compiling {label} for this machine (first run only, then cached; "
            f"about {expected:.0f} s of CPU) ..."
        )

        def tick() -> None:
            # a short compile (under QUIET_BELOW_S expected) is only told if it lasts
            if expected >= QUIET_BELOW_S or not stop.wait(QUIET_BELOW_S):
                self.announced = True
                report(start_line)
            while not stop.wait(self.interval_s):
                elapsed = time.perf_counter() - self.started
                used = self.cpu() - self.cpu0
                left = remaining_text(elapsed, used, expected)
                report(f"still compiling {label}: {elapsed:.0f} s elapsed, {left}")

        self.stop = stop
        self.thread = threading.Thread(target=tick, name="imucal-compile-progress", daemon=True)
        self.thread.start()

    def on_end(self) -> None:
        self.depth = max(0, self.depth - 1)
        if self.depth != 0 or self.stop is None:
            return
        self.stop.set()
        if self.thread is not None:
            self.thread.join()
        self.stop, self.thread = None, None
        used = self.cpu() - self.cpu0
        _write_store(self.store_path, self.name, used)
        if self.report is not None and self.announced:
            elapsed = time.perf_counter() - self.started
            self.report(f"compiled in {elapsed:.0f} s ({used:.0f} s of CPU); cached for later runs")


_REPORTER = _Reporter()
_REGISTERED = False


def watch_compilation(
    report: Callable[[str], None] | None, *, interval_s: float = INTERVAL_S
) -> None:
    """From now on, report every numba compile of this process through ``report``.

    Imports numba (about 0.15 s of CPU). Calling it again replaces the function (and
    the interval); ``None`` silences the reports. Compiles that hit numba's disk cache
    are not reported (nothing is compiled).

    Parameters
    ----------
    report
        Called with one line of text, from the compiling thread and from a reporter
        thread (at the start, every ``interval_s`` s, and at the end of each compile).
    interval_s
        Seconds between two lines while a compile runs, > 0.
    """
    global _REGISTERED
    if not interval_s > 0:
        raise ValueError(f"interval_s must be positive, got {interval_s!r}")
    with _REPORTER.lock:
        _REPORTER.report = report
        _REPORTER.interval_s = interval_s
        if _REGISTERED:
            return
        from numba.core import event

        class _Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                _REPORTER.on_start(ev.data["dispatcher"])

            def on_end(self, ev: Any) -> None:
                _REPORTER.on_end()

        event.register("numba:compile", _Listener())
        _REGISTERED = True


__all__ = ["expected_cpu_s", "remaining_text", "watch_compilation"]

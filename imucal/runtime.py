"""Process-wide settings a command makes before numpy and pyarrow are loaded.

Two defaults of the libraries cost a short command CPU without doing anything for it
(measured on ``imucal estimate`` of the bundled 6-minute pendulum, 2-core machine):

- **OpenBLAS threads.** numpy and scipy each load their own OpenBLAS, and each starts a
  pool of threads (one per core) when it loads. The filter multiplies small matrices on
  one thread anyway (``estimation.ekf.single_threaded_blas``); with the pools, importing
  what the command imports took 0.48–0.57 s of CPU, without them 0.37–0.42 s.
  ``OPENBLAS_NUM_THREADS=1`` before numpy is first imported keeps them from starting.
- **pyarrow's memory pool.** pyarrow's default allocator (mimalloc in the wheels)
  reserves its first large arena at the first big read (the simulation truth, the
  logs): 0.1–0.35 s of system CPU on this machine, varying from run to run, for a few
  hundred page faults (the system allocator: 0.0–0.02 s for the same read).
  ``ARROW_DEFAULT_MEMORY_POOL=system`` before pyarrow allocates uses the C library's
  ``malloc`` instead.

Neither changes a result: the same arithmetic runs on one thread either way (the filter
already ran its BLAS single-threaded) and an allocator only places memory. A value the
user set in the environment is kept; a library already loaded is left as it is (the
settings then have no effect, e.g. when a command runs inside a Python session).

A third cost comes at the end: the interpreter's finalisation (clearing the ~700 modules
numpy, scipy, numba, llvmlite and pyarrow bring, and destroying their objects) took
0.1–0.3 s of CPU after the command had written everything. A command that called
:func:`lean_process` ends through :func:`exit_now` instead (the console script's
``main`` calls it with the exit status): the ``atexit`` handlers run, stdout and stderr
are flushed, then the process exits without the finalisation — unless a non-daemon
thread is still alive, in which case the usual exit waits for it.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import threading

__all__ = ["LEAN_DEFAULTS", "exit_now", "lean_process", "without_huge_pages"]

#: Whether :func:`lean_process` was called in this process (then :func:`exit_now` acts).
_LEAN = {"requested": False}

#: Environment variable -> (value, the module that must not be loaded yet for it to act).
LEAN_DEFAULTS: dict[str, tuple[str, str]] = {
    "OPENBLAS_NUM_THREADS": ("1", "numpy"),
    "ARROW_DEFAULT_MEMORY_POOL": ("system", "pyarrow"),
}


def lean_process() -> dict[str, str]:
    """Set :data:`LEAN_DEFAULTS` in ``os.environ`` where the user has not set them and
    the library they steer is not loaded yet.

    Call it first in a command, before anything imports numpy or pyarrow. Child
    processes inherit the settings.

    Returns
    -------
    dict of str to str
        The variables set by this call and their values (empty when none was).
    """
    _LEAN["requested"] = True
    done: dict[str, str] = {}
    for name, (value, module) in LEAN_DEFAULTS.items():
        if name in os.environ or module in sys.modules:
            continue
        os.environ[name] = value
        done[name] = value
    return done


def exit_now(code: object) -> None:
    """End the process with the status of ``sys.exit(code)``, without the interpreter's
    finalisation, when :func:`lean_process` was called and no non-daemon thread other
    than the main one is alive; otherwise return (the caller exits as usual).

    The ``atexit`` handlers run first and stdout and stderr are flushed, so nothing a
    command wrote is lost (its files are closed by then: every output is written whole
    through ``imucal.io.atomic``).

    Parameters
    ----------
    code
        What ``sys.exit`` was given: ``None`` (0), an int, or a message (printed to
        stderr, status 1).
    """
    if not _LEAN["requested"]:
        return
    main = threading.main_thread()
    if threading.current_thread() is not main:
        return
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not main):
        return
    if code is None:
        status = 0
    elif isinstance(code, int) and not isinstance(code, bool):
        status = code & 0xFF
    else:
        print(code, file=sys.stderr)
        status = 1
    run_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_handlers is None:  # not CPython: the usual exit
        return
    run_handlers()
    for stream in (sys.stdout, sys.stderr):
        # a closed pipe: the usual exit would lose what is left too
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(status)


def without_huge_pages() -> bool:
    """Stop numpy from asking the kernel for transparent huge pages for its large arrays,
    in this process and in child processes (``--jobs`` workers inherit the environment),
    unless the user set ``NUMPY_MADVISE_HUGEPAGE`` themselves.

    A 24-hour log's arrays are faulted in once each; with huge pages each fault zeroes
    (and may first compact) 2 MB, which on the development machine cost 1.5-2.5 s of
    system time and 2-3 s of wall time for reading a 24-h 100 Hz log, against 0.3-0.4 s
    with ordinary pages (``docs/allan.md``, speed). The arithmetic is unchanged (the
    results are identical); the compiled loops lose nothing measurable (they stream).

    Returns
    -------
    bool
        Whether the setting was made (``False`` when the user's value is kept).
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    os.environ["NUMPY_MADVISE_HUGEPAGE"] = "0"  # read by numpy at import in the workers
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray  # type: ignore[no-redef]
    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is not None:
        setter(False)
    return True

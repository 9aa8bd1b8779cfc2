"""Process-wide settings a command makes before numpy and pyarrow are loaded.

Two defaults of the libraries cost a short command CPU without doing anything for it
(measured on ``imucal estimate`` of the bundled 6-minute pendulum, 2-core machine):

- **OpenBLAS threads.** numpy and scipy each load their own OpenBLAS, and each starts a
  pool of threads (one per core) when it loads. The filter multiplies small matrices on
  one thread anyway (``estimation.ekf.single_threaded_blas``); starting the two pools
  and then stopping them cost about 0.1 s of CPU per run. ``OPENBLAS_NUM_THREADS=1``
  before numpy is first imported keeps them from starting.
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
"""

from __future__ import annotations

import os
import sys

__all__ = ["LEAN_DEFAULTS", "lean_process"]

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
    done: dict[str, str] = {}
    for name, (value, module) in LEAN_DEFAULTS.items():
        if name in os.environ or module in sys.modules:
            continue
        os.environ[name] = value
        done[name] = value
    return done

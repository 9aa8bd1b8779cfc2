"""Independent calls side by side on threads (compiled loops that release the GIL).

The static and unit checks of a log run the same compiled scans on the gyroscope and on
the accelerometer; :func:`concurrently` runs such calls at once on a machine with more
than one core. Each call computes exactly what it computes alone, so the results do not
depend on the threads.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["concurrently"]


def concurrently(*calls: Callable[[], Any]) -> list[Any]:
    """The results of ``calls``, in order: all but the last on worker threads, the last
    on the calling thread (one after another on a single core). The first exception
    (in call order) is raised once all have finished."""
    if len(calls) <= 1 or (os.cpu_count() or 1) < 2:
        return [call() for call in calls]
    with ThreadPoolExecutor(max_workers=len(calls) - 1) as pool:
        futures = [pool.submit(call) for call in calls[:-1]]
        last: Any = None
        last_error: BaseException | None = None
        try:
            last = calls[-1]()
        except BaseException as exc:  # raised below, after the earlier calls' errors
            last_error = exc
        errors = [f.exception() for f in futures]  # waits for all
    for error in [*errors, last_error]:
        if error is not None:
            raise error
    return [f.result() for f in futures] + [last]

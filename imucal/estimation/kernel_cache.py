"""numba's disk cache of the kernel modules, made stale by a change to any of them.

numba keys a cached function on the source of its own file only, while the compiled code
of :func:`imucal.estimation.kernel.run_steps` includes its callees from the other
``kernel_*`` modules: an edit of :mod:`~imucal.estimation.kernel_update` alone would
leave the cached loop running the old update. Importing this module (each kernel module
does, before its first ``numba.njit(cache=True)``) puts a cache locator in front of
numba's own for the files in :data:`KERNEL_FILES`: the same cache folder and names as
numba's locator for that file, with a source stamp made of the contents of all of them.
Functions of other files are left to numba's locators.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from numba.core import caching

_HERE = Path(__file__).resolve().parent

#: The source files whose compiled functions call one another (the stamp covers all).
KERNEL_FILES = tuple(
    _HERE / name
    for name in (
        "kernel.py",
        "kernel_cache.py",
        "kernel_decimated.py",
        "kernel_large.py",
        "kernel_model.py",
        "kernel_observe.py",
        "kernel_predict.py",
        "kernel_rotations.py",
        "kernel_update.py",
    )
)


def source_stamp() -> tuple[tuple[str, str], ...]:
    """(file name, SHA-256 of its contents) of each of :data:`KERNEL_FILES`."""
    return tuple(
        (path.name, hashlib.sha256(path.read_bytes()).hexdigest()) for path in KERNEL_FILES
    )


class KernelCacheLocator(caching._CacheLocator):
    """numba's locator for a kernel file, with :func:`source_stamp` as the stamp."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self._stamp = source_stamp()

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return str(self._inner.get_cache_path())

    def get_source_stamp(self) -> Any:
        return self._stamp

    def get_disambiguator(self) -> str:
        return str(self._inner.get_disambiguator())

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> KernelCacheLocator | None:
        if Path(py_file).resolve() not in KERNEL_FILES:
            return None
        others: list[Any] = caching.CacheImpl._locator_classes
        for other in others:
            if other is cls:
                continue
            inner = other.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner)
        return None


_LOCATORS: list[Any] = caching.CacheImpl._locator_classes
if KernelCacheLocator not in _LOCATORS:
    _LOCATORS.insert(0, KernelCacheLocator)

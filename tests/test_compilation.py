"""Progress lines while numba compiles (imucal.compilation)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import pytest

from imucal import compilation
from imucal.compilation import STORE_NAME, _Reporter, remaining_text, watch_compilation


def _fake_dispatcher(folder: Path) -> SimpleNamespace:
    def run_steps() -> None:  # stands for a compiled entry point
        return None

    run_steps.__module__ = "imucal.estimation.kernel"
    run_steps.__qualname__ = "run_steps"
    return SimpleNamespace(py_func=run_steps, _cache=SimpleNamespace(_cache_path=str(folder)))


def test_remaining_time_follows_the_cpu_share() -> None:
    # a whole core: 30 s of CPU expected, 10 used -> 20 s left
    assert remaining_text(10.0, 10.0, 30.0) == "about 20 s left"
    # half a core (a busy machine): the 20 s of CPU left take 40 s
    assert remaining_text(20.0, 10.0, 30.0) == "about 40 s left"
    assert "past the 30 s of CPU expected" in remaining_text(40.0, 31.0, 30.0)


def test_a_long_compile_is_reported_every_interval_and_its_time_stored(tmp_path: Path) -> None:
    lines: list[str] = []
    reporter = _Reporter()
    reporter.report = lines.append
    reporter.interval_s = 0.05
    dispatcher = _fake_dispatcher(tmp_path)
    cpu_before = time.thread_time()
    reporter.on_start(dispatcher)
    reporter.on_start(dispatcher)  # a nested compile (a callee) is part of the outer one
    busy = time.perf_counter() + 0.4
    while time.perf_counter() < busy:  # burn CPU like a compile
        pass
    reporter.on_end()
    assert len(lines) == 1 or lines[1].startswith("still compiling")
    reporter.on_end()
    cpu_used = time.thread_time() - cpu_before
    assert lines[0].startswith("compiling the filter's loop for this machine")
    assert "about 25 s of CPU" in lines[0]  # the development machine's figure
    ticks = [ln for ln in lines if ln.startswith("still compiling the filter's loop")]
    assert len(ticks) >= 3, lines
    assert "s elapsed, about" in ticks[0]
    assert lines[-1].startswith("compiled in")
    stored = json.loads((tmp_path / STORE_NAME).read_text())
    cpu = stored["imucal.estimation.kernel.run_steps"]
    assert cpu == pytest.approx(cpu_used, abs=0.02)  # this thread's CPU, not the wall time
    # the next compile of the function expects this machine's own figure
    store = compilation._read_store(tmp_path / STORE_NAME)
    assert compilation.expected_cpu_s("imucal.estimation.kernel.run_steps", store) == cpu


def test_a_short_compile_stays_quiet(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    lines: list[str] = []
    reporter = _Reporter()
    reporter.report = lines.append
    monkeypatch.setitem(compilation.DEFAULT_COMPILE_CPU_S, "imucal.estimation.kernel.run_steps", 1)
    reporter.on_start(_fake_dispatcher(tmp_path))
    reporter.on_end()
    assert lines == []


def test_numba_compiles_are_seen_and_cache_hits_are_not() -> None:
    lines: list[str] = []
    watch_compilation(lines.append, interval_s=0.01)
    try:

        @numba.njit(cache=False)
        def add_one(x: float) -> float:
            return x + 1.0

        assert add_one(1.0) == 2.0  # compiles: reported (unknown function, 5 s expected)
        assert lines and "compiling" in lines[0] and "add_one" in lines[0]
        assert lines[-1].startswith("compiled in")
        count = len(lines)
        assert add_one(2.0) == 3.0  # already compiled: nothing
        assert len(lines) == count
    finally:
        watch_compilation(None)
    with pytest.raises(ValueError, match="interval_s"):
        watch_compilation(None, interval_s=0)


def test_every_named_entry_point_is_a_compiled_function() -> None:
    """The compile-time table and the labels name numba dispatchers that exist (a
    renamed or moved entry point would fall back to the default and its bare name)."""
    import importlib

    assert compilation.LABELS.keys() == compilation.DEFAULT_COMPILE_CPU_S.keys()
    for name in compilation.LABELS:
        module, _, function = name.rpartition(".")
        target = getattr(importlib.import_module(module), function)
        assert isinstance(target, numba.core.registry.CPUDispatcher), name
        assert f"{target.py_func.__module__}.{target.py_func.__qualname__}" == name

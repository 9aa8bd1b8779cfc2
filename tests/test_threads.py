"""imucal.threads.concurrently: results in call order, errors raised in call order."""

from __future__ import annotations

import threading

import pytest

from imucal.threads import concurrently


def test_results_in_call_order_and_on_threads() -> None:
    names: list[str] = []

    def call(k: int) -> int:
        names.append(threading.current_thread().name)
        return k * k

    assert concurrently(*[lambda k=k: call(k) for k in range(4)]) == [0, 1, 4, 9]
    assert threading.current_thread().name in names  # the last ran here
    assert concurrently() == [] and concurrently(lambda: 5) == [5]


def test_first_error_in_call_order_after_all_finished() -> None:
    done: list[int] = []

    def fail(message: str) -> None:
        raise ValueError(message)

    def slow() -> int:
        threading.Event().wait(0.05)
        done.append(1)
        return 1

    with pytest.raises(ValueError, match="first"):
        concurrently(lambda: fail("first"), slow, lambda: fail("last"))
    assert done == [1]

"""The Allan curves' sums of squares of a log computed while the log is still being read.

Reading a 24-hour Parquet log takes about a second on one core; the deviation's sums of
squares about as much CPU again. A :class:`CurveStream` is the reader's
:class:`~imucal.io.parquet.ColumnListener`: the Parquet reader then reads the file one
column after the other, and as each channel is complete a worker thread computes its
sums of squares (:func:`imucal.noise.adev.channel_sums`: the same mean, running sum,
blocks and summation order as :func:`~imucal.noise.adev.allan_deviation`, hence the same
bits) while the reader decodes the next column. The worker first loads the compiled
loops (numba's start-up), as the loader thread of :func:`imucal.batch.analyse_file` did.

Nothing it computed is used unless the reader calls :meth:`CurveStream.complete` (the
whole file read and checked), the log has no gaps and the averaging factors are those
the analysis asks for (:meth:`~imucal.noise.adev.KnownSums.matches`); otherwise the
analysis computes everything itself, as without a stream, so a refused log is refused
with the same message. Channels the worker has not started when the analysis reaches
them are left to the analysis (which shares them between two threads).

Memory: one running-sum buffer (N + 1 doubles: 69 MB for 24 h at 100 Hz), freed when
the worker ends.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from imucal.errors import NoiseError

if TYPE_CHECKING:  # imucal.noise.adev (scipy.special) is imported by the worker
    from imucal.noise.adev import KnownSums, TauSpec

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = ["CurveStream"]

_PENDING, _RUNNING, _DONE, _TAKEN = range(4)


@dataclass
class _Channel:
    """One channel's task: its column (N, 1), its state and, when done, its sums."""

    values: FloatArray
    state: int = _PENDING
    sums: FloatArray | None = None


@dataclass
class _Plan:
    """The averaging factors of the log (known once its timestamps are read)."""

    ms: IntArray
    n_rows: int
    buffer: FloatArray | None = field(default=None, repr=False)


class CurveStream:
    """Sums of squares of a log's channels, computed on a worker thread as they are read.

    Parameters
    ----------
    taus
        Tau specification of the analysis (:func:`imucal.noise.adev.averaging_factors`).
    per_decade
        Points per decade of ``taus="dense"`` (default
        :data:`imucal.noise.adev.DENSE_PER_DECADE`).
    max_interval_factor
        An interval longer than this many median intervals is a gap (a log with gaps
        is left to the analysis).
    prepare
        Called on the worker before it loads the compiled loops (e.g.
        :func:`imucal.compilation.watch_compilation`, which imports numba: off the
        reading thread).
    """

    def __init__(
        self,
        *,
        taus: TauSpec = "octave",
        per_decade: int = 50,
        max_interval_factor: float = 1.5,
        prepare: Callable[[], None] | None = None,
    ) -> None:
        self._prepare = prepare
        self._taus = taus
        self._per_decade = per_decade
        self._max_interval_factor = max_interval_factor
        self._queue: queue.SimpleQueue[tuple[str, Any] | None] = queue.SimpleQueue()
        self._lock = threading.Condition()
        self._channels: dict[tuple[str, int], _Channel] = {}
        self._plan: _Plan | None = None
        self._complete = False
        self._abandoned = False
        self._error: BaseException | None = None
        self._loaded = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imucal-curve-stream", daemon=True)

    # ------------------------------------------------------------------ the worker
    def start(self) -> CurveStream:
        """Start the worker (it loads the compiled loops first); returns ``self``."""
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            if self._prepare is not None:
                self._prepare()
            from imucal.noise.analysis import load_kernels

            load_kernels()
        finally:
            self._loaded.set()
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self._abandoned or self._error is not None:
                continue
            try:
                self._work(*item)
            except NoiseError:
                self._plan = None  # e.g. too short for the taus: the analysis says so
            except BaseException as exc:  # a bug: raised by known()
                self._error = exc
        with self._lock:
            if self._plan is not None:
                self._plan.buffer = None
            self._lock.notify_all()

    def _work(self, kind: str, payload: Any) -> None:
        if kind == "time":
            self._plan = self._plan_of(payload)
            return
        key = payload
        with self._lock:
            channel = self._channels[key]
            plan = self._plan
            if plan is None or channel.state != _PENDING:
                return
            channel.state = _RUNNING
        from imucal.noise.adev import channel_sums

        sums: FloatArray | None = None
        try:
            if plan.buffer is None:
                plan.buffer = np.empty(plan.n_rows + 1)
            sums = channel_sums(channel.values, plan.ms, plan.buffer)
        finally:
            with self._lock:
                channel.state = _DONE
                channel.sums = sums
                self._lock.notify_all()

    def _plan_of(self, t_ns: IntArray) -> _Plan | None:
        """The factors of a gap-free log of these timestamps (as the analysis finds
        them), or ``None`` when it has gaps or is too short."""
        from imucal.io.validation import find_gaps, median_interval_ns
        from imucal.noise.adev import MIN_AVERAGES, averaging_factors

        n_rows = int(t_ns.shape[0])
        if n_rows < 2:
            return None
        median_ns = median_interval_ns(t_ns)
        gaps = find_gaps(t_ns, max_interval_factor=self._max_interval_factor, median_ns=median_ns)
        if gaps:
            return None
        ms = averaging_factors(
            n_rows,
            1e9 / median_ns,
            self._taus,
            min_averages=MIN_AVERAGES,
            per_decade=self._per_decade,
        )
        return _Plan(np.ascontiguousarray(ms, dtype=np.int64), n_rows)

    # ------------------------------------------------------ the reader's listener
    def time_read(self, t_ns: IntArray) -> None:
        """The timestamps are read (the factors follow from them)."""
        self._queue.put(("time", t_ns))

    def channel_read(self, sensor: str, axis: int, values: FloatArray) -> None:
        """Column ``axis`` of ``sensor``'s (N, 3) ``values`` is read: its sums are queued."""
        key = (sensor, axis)
        with self._lock:
            self._channels[key] = _Channel(values[:, axis : axis + 1])
        self._queue.put(("channel", key))

    def complete(self) -> None:
        """The reader read and checked the whole file: the columns are the log's."""
        self._complete = True

    # -------------------------------------------------------------- the analysis
    def close(self) -> None:
        """No more columns (call after the read, whether it succeeded or not); when the
        read did not complete, the queued work is dropped. Waits until the compiled
        loops are loaded (as the analysis calls them next), not for the sums."""
        if not self._complete:
            self._abandoned = True
        self._queue.put(None)
        self._loaded.wait()

    def join(self) -> None:
        """Wait for the worker to end (after :meth:`close`)."""
        self._thread.join()

    def known(self, sensor: str) -> KnownSums | None:
        """The sums of ``sensor``'s channels that the worker computed, once those it is
        computing are done; the channels it has not started are taken from it (left to
        the caller). ``None`` when the read did not complete or the log has gaps.

        Raises
        ------
        BaseException
            An unexpected error of the worker (a bug), raised here.
        """
        if not self._complete:
            return None
        with self._lock:
            keys = [k for k in self._channels if k[0] == sensor]
            for k in keys:
                if self._channels[k].state == _PENDING:
                    self._channels[k].state = _TAKEN
            while any(self._channels[k].state == _RUNNING for k in keys):
                self._lock.wait()
            if self._error is not None:
                raise self._error
            plan = self._plan
            sums = {
                k[1]: c.sums
                for k in keys
                if (c := self._channels[k]).state == _DONE and c.sums is not None
            }
        if plan is None or not sums:
            return None
        from imucal.noise.adev import KnownSums

        return KnownSums(plan.ms, plan.n_rows, sums)

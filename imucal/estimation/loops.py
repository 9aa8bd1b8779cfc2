"""The filter loops: the numpy reference (one step per call) and the compiled chunks.

Both take a :class:`~imucal.estimation.model.FilterModel` and a :class:`_Loop` and return
the same :class:`~imucal.estimation.results.EstimateResult` (or raise the same
:class:`~imucal.estimation.results.FilterDivergedError`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.ekf import UpdateResult, group_nis, update
from imucal.estimation.model import FilterModel
from imucal.estimation.process import (
    propagate_covariance,
    step,
)
from imucal.estimation.results import (
    EstimateResult,
    FilterDivergedError,
    _excitation_notes,
    _Record,
    _result,
)
from imucal.estimation.settings import FilterSettings
from imucal.kinematics.rotations import (
    matrix_to_quat,
    quat_to_matrix,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class _Loop:
    """What the filter loop needs besides the model (see :func:`_run`)."""

    t: IntArray
    settings: FilterSettings
    rec: _Record
    window: int
    limit: float
    adaptive: bool
    accel_mid: FloatArray
    gyro_mid: FloatArray
    gyro_jac: FloatArray
    report_every: int
    noise_settings: FloatArray
    noise_match: FloatArray
    noise_cap: FloatArray
    vector_reference: FloatArray
    vector_bound: float
    #: When given, shape (5, m): receives the matching's state at the end of the run (a
    #: burn-in hands it to the run that follows; see :func:`run._burn_in`).
    noise_match_out: FloatArray | None = None
    #: Numpy loop only: called with (k, the update of step k) after each update.
    update_observer: Callable[[int, UpdateResult], None] | None = None


def update_every(settings: FilterSettings) -> int:
    """``settings.constraint_update_every`` (K), checked: a whole number >= 1.

    Raises
    ------
    EstimationError
        K is not a whole number >= 1 (names the setting).
    """
    every = settings.constraint_update_every
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise EstimationError(f"constraint_update_every must be a whole number >= 1, got {every!r}")
    return int(every)


def window_updates(window: int, every: int) -> int:
    """The updates within a divergence window of ``window`` steps when the constraints
    update every ``every``-th sample (``window / every``, rounded up)."""
    return -(-window // every)


def _failure_text(
    settings: FilterSettings, kind: str, window_sum: float, dof: int, window: int
) -> str:
    if kind == "not finite":
        return "the innovation covariance is not positive definite or the state is not finite"
    mean_ratio = window_sum / (dof * window)
    return (
        "the mean NIS per constraint row over the last "
        f"{settings.divergence_window_s} s is {mean_ratio:.3g}, more than "
        f"{settings.divergence_nis_ratio:g} times its chi-square bound"
    )


def _diverged(
    model: FilterModel,
    loop: _Loop,
    k: int,
    covariance: FloatArray,
    failure: str,
    innovation: FloatArray,
    innovation_cov: FloatArray,
    runtime_s: float,
) -> FilterDivergedError:
    """The error for a failure at step k (prior covariance ``covariance``, ν and S)."""
    obs = model.observations
    t = loop.t
    per_group = group_nis(obs, innovation, innovation_cov)
    finite = [g if math.isfinite(g) else math.inf for g in per_group]
    worst = obs.group_names[int(np.argmax(finite))] if finite else "none"
    time_s = (t[k] - t[0]) * 1e-9
    # no step completed (k == 0): there is nothing to record
    partial = (
        None
        if k == 0
        else _result(
            model,
            loop.rec,
            t,
            k,
            covariance,
            runtime_s,
            [f"stopped at t = {time_s:.3f} s: {failure}"],
        )
    )
    return FilterDivergedError(
        f"the filter diverged at t = {time_s:.3f} s (sample {k}): {failure}; "
        f"largest innovation in constraint '{worst}'",
        time_s=time_s,
        constraint=worst,
        partial=partial,
    )


def _loop_numpy(
    model: FilterModel,
    loop: _Loop,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
) -> EstimateResult:
    """The filter loop through the numpy reference functions, one step per iteration."""
    from imucal.estimation.ekf import NoiseMatching
    from imucal.estimation.state import project_vectors

    every = update_every(loop.settings)
    t, rec, window = loop.t, loop.rec, loop.window
    k_total = t.size
    state = model.initial_state.copy()
    p = model.initial_covariance.copy()
    obs = model.observations
    process = model.process
    noise = model.noise
    gyro = model.gyro
    dt = model.dt_s
    window_sum = 0.0
    groups = len(obs.group_names)
    matching = NoiseMatching(
        extra=np.zeros(obs.rows),
        match=loop.noise_match.copy(),
        alpha=float(loop.noise_settings[0]),
        cap=loop.noise_cap,
        alpha_fast=float(loop.noise_settings[1]),
        threshold=loop.noise_settings[2:].reshape(2, groups),
    )
    start = time.perf_counter()
    innovation = np.zeros(obs.rows)
    innovation_cov = np.zeros((obs.rows, obs.rows))
    for k in range(k_total):
        # the constraint update at every K-th sample (K = 1: every sample)
        res = None
        nis = math.nan
        if k % every == 0:
            res = update(
                obs,
                state,
                p,
                gyro[k],
                adaptive=loop.adaptive,
                gyro_jacobian=loop.gyro_jac[k],
                matching=matching,
            )
            nis = res.nis
            innovation, innovation_cov = res.innovation, res.innovation_cov
        failure = None
        if (res is not None and not math.isfinite(nis)) or not np.all(np.isfinite(state.r)):
            failure = "not finite"
        else:
            old = rec.nis[k - window] if k >= window else 0.0
            old = old if math.isfinite(old) else 0.0
            window_sum += (nis - old) if res is not None else -old
            if res is not None and k >= window and window_sum > loop.limit:
                failure = "windowed NIS"
        if failure is not None:
            text = _failure_text(
                loop.settings,
                failure,
                window_sum,
                rec.dof,
                window_updates(loop.window, every),
            )
            raise _diverged(
                model,
                loop,
                k,
                p,
                text,
                innovation,
                innovation_cov,
                time.perf_counter() - start,
            )
        if res is not None:
            if loop.update_observer is not None:
                loop.update_observer(k, res)
            p = res.covariance
            project_vectors(
                state, model.layout, p, loop.vector_reference, loop.vector_bound, rec.clipped
            )
        rec.r[k] = state.r
        rec.v[k] = state.v
        rec.ba[k] = state.ba
        rec.att[k] = state.att
        rec.bg[k] = state.bg
        rec.u[k] = state.u
        rec.nis[k] = nis
        rec.scale[k, obs.row_group] = matching.extra
        if observer is not None:
            observer(k, p)
        if k + 1 < k_total:
            state, terms = step(process, state, loop.accel_mid[k], loop.gyro_mid[k], float(dt[k]))
            p = propagate_covariance(process, noise, p, terms)
            if k % 1000 == 999:
                # keep the attitude matrices orthonormal
                state.att[...] = quat_to_matrix(matrix_to_quat(state.att))
        if progress is not None and k % loop.report_every == 0:
            progress(k / k_total)
    if loop.noise_match_out is not None:
        loop.noise_match_out[...] = matching.match
    runtime = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    return _result(model, rec, t, k_total, p, runtime, _excitation_notes(model, p))


#: With a covariance observer, the compiled loop stores each step's posterior covariance
#: and runs at most this many steps per call (memory: this many n × n matrices).
_OBSERVED_CHUNK = 128


def _loop_compiled(
    model: FilterModel,
    loop: _Loop,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
) -> EstimateResult:
    """The filter loop in compiled chunks (:func:`kernel.run_steps`), ~1 % of the run each.

    Same steps, checks, records, progress calls and errors as :func:`_loop_numpy`.
    """
    # numba is imported here, not with imucal: loading it (and the compiled kernel from
    # its cache) takes about a second
    from imucal.estimation import kernel

    update_k = update_every(loop.settings)
    t, rec, window = loop.t, loop.rec, loop.window
    k_total = t.size
    n = model.layout.size
    m = model.observations.rows
    km = kernel.pack_model(model.process, model.noise, model.observations)
    init = model.initial_state

    def own(a: FloatArray) -> FloatArray:
        return np.array(a, dtype=np.float64, order="C", copy=True)

    r, v, ba, att, bg, u = (own(x) for x in (init.r, init.v, init.ba, init.att, init.bg, init.u))
    p = own(model.initial_covariance)
    gyro = np.ascontiguousarray(model.gyro, dtype=np.float64)
    gyro_jac = np.ascontiguousarray(loop.gyro_jac, dtype=np.float64)
    accel_mid = np.ascontiguousarray(loop.accel_mid, dtype=np.float64)
    gyro_mid = np.ascontiguousarray(loop.gyro_mid, dtype=np.float64)
    dt = np.ascontiguousarray(model.dt_s, dtype=np.float64)
    status = np.zeros(2)
    innovation = np.zeros(m)
    s = np.zeros((m, m))
    posteriors = np.zeros((_OBSERVED_CHUNK if observer is not None else 1, n, n))
    adaptive = int(loop.adaptive)
    noise_match = own(loop.noise_match)
    noise_scale = np.zeros(m)
    noise_settings = own(loop.noise_settings)
    noise_cap = own(loop.noise_cap)

    steps = kernel.steps_function(n, m, update_k)  # the loop for the model's size and K
    extra: tuple[object, ...] = ()
    if update_k > 1:
        from imucal.estimation.kernel_decimated import decimation_plan, product_form

        plan = decimation_plan(km)
        # the predictions since the last update, carried from one chunk to the next
        extra = (update_k, plan, product_form(plan))

    def run(k0: int, k1: int) -> int:
        failed: int = steps(
            km,
            r,
            v,
            ba,
            att,
            bg,
            u,
            p,
            gyro,
            gyro_jac,
            accel_mid,
            gyro_mid,
            dt,
            rec.r,
            rec.v,
            rec.ba,
            rec.att,
            rec.bg,
            rec.u,
            rec.nis,
            k0,
            k1,
            window,
            loop.limit,
            adaptive,
            status,
            innovation,
            s,
            posteriors,
            int(observer is not None),
            noise_match,
            noise_scale,
            noise_settings,
            noise_cap,
            rec.scale,
            loop.vector_reference,
            loop.vector_bound,
            rec.clipped,
            *extra,
        )
        return failed

    # an empty chunk loads (or compiles) the kernel outside the timed loop
    run(0, 0)
    start = time.perf_counter()
    every = loop.report_every
    k = 0
    while k < k_total:
        # progress after the steps k with k % every == 0, as the per-step loop does
        end = min(k_total, (-(-k // every)) * every + 1)
        if observer is not None:
            end = min(end, k + _OBSERVED_CHUNK)
        failed = run(k, end)
        done = end if failed < 0 else failed
        if observer is not None:
            for j in range(k, done):
                observer(j, posteriors[j - k].copy())
        if failed >= 0:
            kind = "not finite" if status[1] == kernel.FAILED_NOT_FINITE else "windowed NIS"
            text = _failure_text(
                loop.settings,
                kind,
                float(status[0]),
                rec.dof,
                window_updates(loop.window, update_k),
            )
            raise _diverged(
                model, loop, failed, p, text, innovation, s, time.perf_counter() - start
            )
        if progress is not None and (end - 1) % every == 0:
            progress((end - 1) / k_total)
        k = end
    if loop.noise_match_out is not None:
        loop.noise_match_out[...] = noise_match
    runtime = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    return _result(model, rec, t, k_total, p, runtime, _excitation_notes(model, p))

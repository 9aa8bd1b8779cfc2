"""The joint-constrained EKF of Žumer, Slavič & Boltežar (2014): the entry points.

:func:`run_filter` takes calibrated unit data on a common time base, runs the filter of
the paper's §3 (KF1: the joint vectors u in the state; KF2: held fixed) and returns an
:class:`EstimateResult`. See ``docs/estimate.md`` for the model and its numbers.

The parts live in their own modules, all re-exported here: :mod:`.settings` (inputs and
options), :mod:`.start` (initial window and state), :mod:`.model` (:func:`build_model`),
:mod:`.matching` (the R matching's settings), :mod:`.loops` (numpy and compiled loops),
:mod:`.results` (:class:`EstimateResult`, summaries).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal import chi2
from imucal.estimation.ekf import UpdateResult, single_threaded_blas
from imucal.estimation.loops import (
    _Loop,
    _loop_compiled,
    _loop_numpy,
    update_every,
    window_updates,
)
from imucal.estimation.matching import (
    _initial_matching,
    _noise_cap,
    _noise_settings,
    noise_threshold,
)
from imucal.estimation.model import (
    JACOBIAN_RATE_HALF_WINDOW,
    FilterModel,
    build_model,
    jacobian_rates,
)
from imucal.estimation.results import (
    EstimateResult,
    FilterDivergedError,
    _Record,
    correlation_factor,
    noise_adaptation_summary,
)
from imucal.estimation.settings import (
    FilterSettings,
    SensorNoiseParams,
    UnitInput,
    noise_from_error_model,
)
from imucal.estimation.start import (
    MAX_INITIAL_TILT_DEG,
    MAX_REST_ACCEL_STD_M_S2,
    MAX_REST_GYRO_STD_RAD_S,
    QUASI_STATIC_ACCEL_M_S2,
    QUASI_STATIC_GRAVITY_M_S2,
    QUASI_STATIC_GYRO_RAD_S,
    InitialWindow,
    burn_in_samples,
    detect_initial_window,
)
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "COMPILING_NOTICE",
    "JACOBIAN_RATE_HALF_WINDOW",
    "MAX_INITIAL_TILT_DEG",
    "MAX_REST_ACCEL_STD_M_S2",
    "MAX_REST_GYRO_STD_RAD_S",
    "QUASI_STATIC_ACCEL_M_S2",
    "QUASI_STATIC_GRAVITY_M_S2",
    "QUASI_STATIC_GYRO_RAD_S",
    "EstimateResult",
    "FilterDivergedError",
    "FilterModel",
    "FilterSettings",
    "InitialWindow",
    "SensorNoiseParams",
    "UnitInput",
    "build_model",
    "compiled_loop_cached",
    "correlation_factor",
    "detect_initial_window",
    "jacobian_rates",
    "noise_adaptation_summary",
    "noise_from_error_model",
    "noise_threshold",
    "run_filter",
    "run_filter_reference",
]


def run_filter(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    *,
    progress: Callable[[float], None] | None = None,
    covariance_observer: Callable[[int, FloatArray], None] | None = None,
) -> EstimateResult:
    """Run the joint-constrained EKF over a whole run.

    At every sample the constraints are applied (update with the gyroscope samples of
    that step), the posterior is recorded, and the state is propagated with that
    step's accelerometer and gyroscope samples to the next stamp; with
    ``settings.constraint_update_every`` K > 1 the constraints are applied at every
    K-th sample only (the other samples record the prediction, with a NaN NIS and 0
    degrees of freedom; :mod:`imucal.estimation.kernel_decimated`).

    Parameters
    ----------
    mechanism
        Bodies, units, joints, gravity.
    inputs
        Unit -> calibrated data on ``t_ns``.
    t_ns
        Shape (K,), common time stamps, int64 ns.
    settings
        Filter options (KF1/KF2, adaptive, deviations).
    progress
        Called with the completed fraction (0–1) about a hundred times.
    covariance_observer
        Called after each update with the step index and the posterior covariance
        (shape (n, n), in the layout of :func:`build_model`; do not modify it), e.g.
        for NEES in simulation.

    Returns
    -------
    The estimates per step and the run's diagnostics.

    Raises
    ------
    EstimationError
        Unusable input (no rest, a body without gyroscope, ...).
    FilterDivergedError
        NaN, a non-positive-definite innovation covariance, or a windowed NIS far out
        of its bounds; carries the partial result.
    """
    with single_threaded_blas():
        return _run(mechanism, inputs, t_ns, settings, progress, covariance_observer)


def compiled_loop_cached() -> bool:
    """Whether numba's disk cache next to :mod:`kernel` holds the compiled filter loop.

    The first run on a machine compiles it (about a minute); later runs load it in about
    a second. For telling the user before a run; best effort: ``False`` when the cache
    sits elsewhere (numba's user-wide cache for a read-only install) or is older than
    any kernel source (the loop's compiled code holds the callees of every ``kernel*.py``
    module, and :mod:`~imucal.estimation.kernel_cache` makes a change to any of them
    recompile it).
    """
    source = Path(__file__).with_name("kernel.py")
    try:
        built = max(path.stat().st_mtime for path in source.parent.glob("kernel*.py"))
        return any(
            index.stat().st_mtime >= built
            for index in source.with_name("__pycache__").glob("kernel.run_steps-*.nbi")
        )
    except (OSError, ValueError):
        return False


#: Told before a run when :func:`compiled_loop_cached` is false.
COMPILING_NOTICE = (
    "compiling the filter's loop for this machine (first run only, about a minute) ..."
)


def run_filter_reference(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    *,
    progress: Callable[[float], None] | None = None,
    covariance_observer: Callable[[int, FloatArray], None] | None = None,
    update_observer: Callable[[int, UpdateResult], None] | None = None,
) -> EstimateResult:
    """:func:`run_filter` through the numpy reference implementation, step by step.

    The same filter (same arguments, results and errors) with one call of
    :func:`ekf.update`, :func:`process.step` and :func:`process.propagate_covariance`
    per step instead of the compiled loop of :mod:`kernel`. About ten times slower;
    kept as the reference the compiled loop is tested against (the two agree to
    round-off) and as a baseline for the benchmarks.

    ``update_observer(k, update)``, when given, is called after the update of every
    step k of the run (not of a burn-in) with its :class:`ekf.UpdateResult`: the
    innovations ν (m,), their covariance S (m, m) and the nominal R's diagonal, for
    diagnostics such as the NIS per constraint group (``scripts/nis_by_group.py``).
    """
    with single_threaded_blas():
        return _run(
            mechanism,
            inputs,
            t_ns,
            settings,
            progress,
            covariance_observer,
            False,
            update_observer,
        )


def _run(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    progress: Callable[[float], None] | None,
    observer: Callable[[int, FloatArray], None] | None,
    compiled: bool = True,
    update_observer: Callable[[int, UpdateResult], None] | None = None,
) -> EstimateResult:
    model = build_model(mechanism, inputs, t_ns, settings)
    t = np.asarray(t_ns, dtype=np.int64)
    noise_match = _initial_matching(model)
    burn = burn_in_samples(model.start, settings, 1.0 / float(np.median(model.dt_s)), t.size)
    if burn > 0:
        noise_match, entry = _burn_in(model, t[:burn], settings, noise_match, compiled)
        model = replace(model, start={**model.start, "burn_in": entry})
    loop = _make_loop(model, t, settings, noise_match)
    if compiled:
        return _loop_compiled(model, loop, progress, observer)
    return _loop_numpy(model, replace(loop, update_observer=update_observer), progress, observer)


def _burn_in(
    model: FilterModel,
    t: IntArray,
    settings: FilterSettings,
    noise_match: FloatArray,
    compiled: bool,
) -> tuple[FloatArray, dict[str, Any]]:
    """Run the filter over the first samples ``t`` (ns) only to learn the matching of R;
    return the matching's state at their end ((5, m)) and the ``start.burn_in`` entry
    (the stretch, the σ the matching had added per constraint group, in the group's
    unit: m, m/s or rad, and the burn-in's own filter time ``runtime_s``, s). A burn-in
    that diverges leaves the nominal start, and says so."""
    out = noise_match.copy()
    loop = replace(_make_loop(model, t, settings, noise_match), noise_match_out=out)
    entry: dict[str, Any] = {
        "s": float(t.size * np.median(model.dt_s)),
        "samples": int(t.size),
        "how": "a moving start: the filter ran over these samples only to learn the "
        "constraints' R (the matching), then restarted from the same initial state and "
        "P0 with the matching's state at their end",
    }
    try:
        result = (_loop_compiled if compiled else _loop_numpy)(model, loop, None, None)
    except FilterDivergedError as error:
        entry["how"] = f"a moving start: the burn-in stopped ({error}); nominal R kept"
        entry["added_sigma_at_restart"] = {}
        return noise_match, entry
    entry["added_sigma_at_restart"] = {
        name: float(added[-1]) for name, added in result.noise_added_sigma.items()
    }
    # the run's own runtime_s covers the run after the restart only
    entry["runtime_s"] = float(result.runtime_s)
    return out, entry


def _make_loop(
    model: FilterModel, t: IntArray, settings: FilterSettings, noise_match: FloatArray
) -> _Loop:
    """The loop over the samples ``t`` (ns; the model's first ``t.size`` samples), the
    matching starting from ``noise_match`` ((5, m))."""
    k_total = t.size
    layout = model.layout
    nu, nb, nv = len(layout.units), len(layout.bodies), len(layout.vectors)
    dof = model.observations.rows
    rec = _Record(
        r=np.empty((k_total, nu, 3)),
        v=np.empty((k_total, nu, 3)),
        ba=np.empty((k_total, nu, 3)),
        att=np.empty((k_total, nb, 3, 3)),
        bg=np.empty((k_total, nb, 3)),
        u=np.empty((k_total, nv, 3)),
        nis=np.empty(k_total),
        dof=dof,
        scale=np.zeros((k_total, len(model.observations.group_names))),
        clipped=np.zeros(nv, dtype=np.int64),
    )
    gyro = model.gyro
    accel = model.accel_body
    dt = model.dt_s
    window = max(1, round(settings.divergence_window_s / float(np.median(dt))))
    # the constraint update every K-th sample: the window holds ⌈window / K⌉ updates, and
    # the matching forgets per update (K Δt) with its time constants in seconds
    every = update_every(settings)
    # the windowed NIS sum is chi-square with dof·(updates in the window) degrees of
    # freedom for a consistent filter; "far out" = more than divergence_nis_ratio times
    # its 1 − 1e-6 quantile
    loop = _Loop(
        t=t,
        settings=settings,
        rec=rec,
        window=window,
        limit=settings.divergence_nis_ratio
        * float(chi2.ppf(1.0 - 1e-6, dof * window_updates(window, every))),
        adaptive=settings.adaptive and settings.estimate_vectors,
        # inputs of each step: the mean of the samples at its two ends
        accel_mid=0.5 * (accel[:-1] + accel[1:]),
        gyro_mid=0.5 * (gyro[:-1] + gyro[1:]),
        gyro_jac=jacobian_rates(gyro),
        report_every=max(1, k_total // 100),
        noise_settings=_noise_settings(model.observations, settings, float(np.median(dt)) * every),
        noise_match=noise_match,
        noise_cap=_noise_cap(model.observations, settings),
        vector_reference=np.ascontiguousarray(model.initial_state.u, dtype=np.float64).copy(),
        vector_bound=model.vector_range_m,
    )
    return loop

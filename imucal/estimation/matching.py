"""Settings and starting state of the online matching of the constraints' R.

The matching itself runs in the loop (:class:`imucal.estimation.ekf.NoiseMatching` and
the compiled kernel); here its forgetting factors and χ² thresholds
(:func:`noise_threshold`), caps and starting values.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from imucal import chi2
from imucal.errors import EstimationError
from imucal.estimation.model import FilterModel, jacobian_rates
from imucal.estimation.observations import (
    ObservationModel,
)
from imucal.estimation.settings import FilterSettings

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def noise_threshold(alpha: float, false_alarm: float) -> float:
    """Level of an exponential average of χ²₁ samples that a right R exceeds rarely.

    The average ``q̄ ← (1 − α) q̄ + α q`` of independent ``q ~ χ²₁`` (the normalised
    squared innovations of a consistent filter are white) has mean 1 and variance
    ``2 α / (2 − α)``: that of ``χ²_ν / ν`` with ``ν = (2 − α) / α`` degrees of freedom
    (Satterthwaite), whose ``1 − false_alarm`` quantile is returned. A group's rows are
    averaged too, but they are correlated through S, so no more freedom is counted
    (the test errs towards keeping the nominal R).

    Parameters
    ----------
    alpha
        Forgetting factor per step, in (0, 1].
    false_alarm
        Probability of exceeding the level when R is right, in (0, 1).

    Returns
    -------
    The level (dimensionless, > 1).
    """
    dof = (2.0 - alpha) / alpha
    return float(chi2.ppf(1.0 - false_alarm, dof) / dof)


def _noise_settings(obs: ObservationModel, settings: FilterSettings, dt_s: float) -> FloatArray:
    """``[α, α_fast, thresholds slow (groups), thresholds fast (groups)]`` of the matching."""
    groups = len(obs.group_names)
    on = settings.adapt_measurement_noise and settings.noise_adapt_time_s > 0
    if on and not 0.0 < settings.noise_false_alarm < 1.0:
        raise EstimationError(
            f"noise_false_alarm must be a probability in (0, 1), got {settings.noise_false_alarm!r}"
        )
    alpha = min(1.0, dt_s / settings.noise_adapt_time_s) if on else 0.0
    alpha_fast = (
        min(1.0, dt_s / settings.noise_burst_time_s)
        if on and settings.noise_burst_time_s > 0
        else 0.0
    )
    out = np.zeros(2 + 2 * groups)
    out[0], out[1] = alpha, alpha_fast
    if alpha > 0:
        out[2 : 2 + groups] = noise_threshold(alpha, settings.noise_false_alarm)
    if alpha_fast > 0:
        out[2 + groups :] = noise_threshold(alpha_fast, settings.noise_false_alarm)
    return out


def _initial_matching(model: FilterModel) -> FloatArray:
    """The matching's starting state (5, m): averages at the nominal R, nothing held."""
    r_diag = _nominal_noise(model)
    return np.ascontiguousarray(
        np.stack([r_diag, r_diag, np.ones_like(r_diag), np.ones_like(r_diag), 0.0 * r_diag])
    )


def _noise_cap(obs: ObservationModel, settings: FilterSettings) -> FloatArray:
    """The largest adapted variance of each constraint row, shape (m,)."""
    per_group = []
    for name in obs.group_names:
        if name.endswith("velocity"):
            per_group.append(settings.sigma_adapted_max_m_s**2)
        elif name.endswith("orientation"):
            per_group.append(settings.sigma_adapted_max_rad**2)
        else:
            per_group.append(settings.sigma_adapted_max_m**2)
    out: FloatArray = np.asarray(per_group, dtype=np.float64)[obs.row_group]
    return out


def _nominal_noise(model: FilterModel) -> FloatArray:
    """Diagonal of R at the initial state, shape (m,): the matching's starting value."""
    # local imports: the module's import block is left to other changes
    from imucal.estimation.ekf import measurement_noise
    from imucal.estimation.observations import evaluate as evaluate_constraints

    _, hmat = evaluate_constraints(
        model.observations, model.initial_state, model.gyro[0], jacobian_rates(model.gyro[:2])[0]
    )
    out: FloatArray = np.diag(measurement_noise(model.observations, hmat)).copy()
    return out

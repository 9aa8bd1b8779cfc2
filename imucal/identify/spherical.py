"""The spherical joint's fit, and the norm fit of u that the revolute fit also starts from:
Seel et al. 2014's accelerometer norm constraint on simultaneous samples, with the weak or
the sketch's prior on u (:class:`~imucal.identify.fit_types.VectorPrior`).

Moved from :mod:`imucal.identify.joint`, which still gives every name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from imucal.identify.fit_types import (
    ACCEL_BIAS_PRIOR,
    MAX_SAMPLES,
    VECTOR_PRIOR_M,
    JointFit,
    Side,
    VectorPrior,
    _gamma,
)
from imucal.identify.robust_fit import (
    ROBUST_SCALE,
    _correlation_factor,
    _robust_rms,
    _subsample,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class _NormFit:
    u_parent: FloatArray | None
    u_child: FloatArray
    cov: dict[str, FloatArray]
    rms: float
    factor: float
    cost: float
    rms_without_u: float
    #: As ``cov`` with the weak prior in place of the guesses (what the data locate).
    cov_data: dict[str, FloatArray] = field(default_factory=dict)


def _norm_fit(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    u_parent0: FloatArray | None,
    u_child0: FloatArray,
    gravity_norm: float,
    prior: VectorPrior | None = None,
) -> _NormFit:
    """u from Seel's accelerometer constraint with the accelerometer biases.

    ‖f_p − b_p + Γ_p(u_p)‖ = ‖f_c − b_c + Γ_c(u_c)‖ between bodies,
    ‖f_c − b_c + Γ_c(u_c)‖ = g to the ground (the fixed point's specific force is −g).
    It uses only simultaneous samples (no integrated rotation), so gyro scale and
    drift errors do not enter. u has the prior ``prior`` (:class:`VectorPrior`; the
    sketch's guesses or the weak N(0, :data:`VECTOR_PRIOR_M`²)); with a guess the fit
    also starts from it and keeps the cheaper of the two solutions. ``cov_data`` is the
    covariance with the weak prior in place of the guesses.
    """
    prior = prior or VectorPrior()
    idx, _ = _subsample(windows, MAX_SAMPLES)
    sigma = [0.3]
    n_u = 3 if parent.ground else 6
    mean, prior_sigma = prior.stacked(parent.ground)

    def fun(x: FloatArray) -> FloatArray:
        u_c, b_c = x[n_u - 3 : n_u], x[-3:]
        ac = child.force[idx] - b_c + _gamma(child.omega[idx], child.domega[idx], u_c)
        if parent.ground:
            other = np.full(idx.size, gravity_norm)
        else:
            ap = parent.force[idx] - x[n_u : n_u + 3]
            ap = ap + _gamma(parent.omega[idx], parent.domega[idx], x[:3])
            other = np.linalg.norm(ap, axis=1)
        r = (np.linalg.norm(ac, axis=1) - other) / sigma[0]
        return np.concatenate([r, x[n_u:] / ACCEL_BIAS_PRIOR, (x[:n_u] - mean) / prior_sigma])

    u0 = (
        [u_child0]
        if parent.ground
        else [u_parent0 if u_parent0 is not None else np.zeros(3), u_child0]
    )
    starts = [np.concatenate([*u0, np.zeros(n_u)])]
    if prior.any_guess and not np.allclose(starts[0][:n_u], mean):
        starts.append(np.concatenate([mean, np.zeros(n_u)]))
    res = min(
        (least_squares(fun, x0, loss="soft_l1", f_scale=ROBUST_SCALE) for x0 in starts),
        key=lambda found: float(found.cost),
    )
    sigma[0] = max(_robust_rms(fun(res.x)[: idx.size]) * sigma[0], 1e-4)
    res = least_squares(fun, res.x, loss="soft_l1", f_scale=ROBUST_SCALE)
    r = fun(res.x)[: idx.size]
    rms_without_u = _robust_rms(fun(np.zeros_like(res.x))[: idx.size]) * sigma[0]
    factor = _correlation_factor(r, 1)
    jac = np.asarray(res.jac)
    # the data's information is divided by the correlation factor, the priors' is not
    data_rows, prior_rows = jac[: idx.size], jac[idx.size :]
    data_info = data_rows.T @ data_rows / factor
    info = data_info + prior_rows.T @ prior_rows
    cov_all = np.linalg.pinv(info, rcond=1e-12)
    # what the data locate: the weak prior on u in place of the guesses
    bias_rows = prior_rows[:n_u]
    weak = np.zeros_like(info)
    weak[:n_u, :n_u] = np.eye(n_u) / VECTOR_PRIOR_M**2
    cov_weak = np.linalg.pinv(data_info + bias_rows.T @ bias_rows + weak, rcond=1e-12)
    x = np.asarray(res.x)

    def blocks(c: FloatArray) -> dict[str, FloatArray]:
        out = {"u_child": c[n_u - 3 : n_u, n_u - 3 : n_u]}
        if not parent.ground:
            out["u_parent"] = c[:3, :3]
        return out

    return _NormFit(
        u_parent=None if parent.ground else x[:3],
        u_child=x[n_u - 3 : n_u],
        cov=blocks(cov_all),
        rms=_robust_rms(r) * sigma[0],
        factor=factor,
        cost=float(res.cost),
        rms_without_u=rms_without_u,
        cov_data=blocks(cov_weak),
    )


def fit_spherical(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    *,
    u_parent0: FloatArray | None,
    u_child0: FloatArray,
    gravity_norm: float,
    vector_prior: VectorPrior | None = None,
) -> JointFit:
    """The vectors u of a spherical joint from Seel's accelerometer norm constraint
    (:func:`_norm_fit`; ``vector_prior`` its prior of u, :class:`VectorPrior`); the
    excitation (information singular values) is the data's, with the weak prior."""
    nf = _norm_fit(parent, child, windows, u_parent0, u_child0, gravity_norm, vector_prior)
    sv = {
        k: np.sort(1.0 / np.maximum(np.linalg.eigvalsh(v), 1e-300)) for k, v in nf.cov_data.items()
    }
    return JointFit(
        axis_parent=None,
        axis_child=None,
        u_parent=nf.u_parent,
        u_child=nf.u_child,
        cov=nf.cov,
        information_sv=sv,
        residual_rms={"accel": nf.rms, "accel_without_u": nf.rms_without_u},
        correlation_factor=nf.factor,
        angle_range_deg=float("nan"),
        rate_rms_rad_s=float("nan"),
        cost=nf.cost,
        cov_data=nf.cov_data,
    )

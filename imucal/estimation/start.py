"""The start of the filter: the initial window, the rest attitude, placement and velocities.

:func:`detect_initial_window` finds the leading quasi-static stretch; the attitude and
accelerometer biases of each body come from it (:func:`_rest_attitude`), the unit
positions and velocities from the joint constraints at the first sample (:func:`_place`,
:func:`_initial_velocities`); :func:`_start_section` is the ``start`` section of
``summary.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.settings import FilterSettings, UnitInput
from imucal.estimation.state import (
    StateLayout,
)
from imucal.kinematics.mechanism import Mechanism
from imucal.kinematics.rotations import (
    rotvec_to_matrix,
    skew,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


#: A rest whose measured gravity direction differs more than this from the mechanism's
#: initial orientation is an error (the orientation or the rest is wrong).
MAX_INITIAL_TILT_DEG = 10.0
#: Rest checks: per-axis standard deviations above these mean the unit moved.
MAX_REST_GYRO_STD_RAD_S = 0.05
MAX_REST_ACCEL_STD_M_S2 = 0.5
#: Quasi-static window: every sample of every unit stays within these (per axis) of the
#: window's running mean (or within 5σ of its white noise per sample, when larger). A
#: constant rate below the gyro bound cannot be told from a bias: it is carried in the
#: window's σ of the gyro bias (see :func:`detect_initial_window`). A constant rate that
#: no bias explains (beyond :data:`GYRO_BIAS_GATE_SIGMA` σ of the bias prior, plus the
#: bound) is motion and ends the window.
QUASI_STATIC_GYRO_RAD_S = 0.02
QUASI_STATIC_ACCEL_M_S2 = 0.2
#: ... and the first sample's specific force within this of |g| (else no window).
QUASI_STATIC_GRAVITY_M_S2 = 0.5
#: ... and every gyro sample within this many σ of the gyro bias prior of zero (plus the
#: gyro bound): a turn at a constant rate (the KUKA arm 40 s into its trial, 0.39 rad/s
#: about the vertical) stays close to its running mean but is no bias.
GYRO_BIAS_GATE_SIGMA = 3.0


@dataclass(frozen=True)
class InitialWindow:
    """The leading stretch of the log the initial state is taken from.

    Attributes
    ----------
    samples
        Samples in the window (0: none).
    duration_s
        ``samples / rate``, s.
    how
        ``"detected"`` or ``"given"`` (``initial_rest_s``).
    gyro_bound_rad_s, accel_bound_m_s2
        Per-axis bounds the window's samples kept (for its σ), rad/s and m/s².
    still_samples
        Samples the window would hold without the gyro-bias gate (as still as a rest,
        but turning faster than a bias explains); ``samples`` when the gate cut nothing.
    gate_rate_rad_s
        The largest |rate| per axis over those samples, rad/s (0 when the gate cut
        nothing), for the note that says so.
    """

    samples: int
    duration_s: float
    how: str
    gyro_bound_rad_s: float
    accel_bound_m_s2: float
    still_samples: int
    gate_rate_rad_s: float


def detect_initial_window(
    units: list[UnitInput],
    gravity_m_s2: float,
    rate_hz: float,
    *,
    gyro_bias_sigma_rad_s: float,
) -> InitialWindow:
    """The longest leading quasi-static window, down to one sample, or none.

    A sample k is in the window when, for every unit and axis, it lies within the bound
    of the running mean of samples 0…k (gyro: :data:`QUASI_STATIC_GYRO_RAD_S`, accel:
    :data:`QUASI_STATIC_ACCEL_M_S2`, or 5σ of the unit's white noise per sample when
    larger), its rate is one a bias explains (within the gyro bound plus
    :data:`GYRO_BIAS_GATE_SIGMA` × ``gyro_bias_sigma_rad_s`` of zero), and so did every
    sample before it; no window when the first sample's specific force differs from |g|
    by more than :data:`QUASI_STATIC_GRAVITY_M_S2`.

    Parameters
    ----------
    units
        The units' data (accel (K, 3) m/s², gyro (K, 3) rad/s or ``None``, noise).
    gravity_m_s2
        |g|, m/s².
    rate_hz
        Sample rate, Hz.
    gyro_bias_sigma_rad_s
        1σ of the gyro bias prior per axis, rad/s (the filter's
        ``sigma_gyro_bias_initial_rad_s``).
    """
    k_total = units[0].accel_m_s2.shape[0]
    ok = np.ones(k_total, dtype=bool)
    g_bound = QUASI_STATIC_GYRO_RAD_S
    a_bound = QUASI_STATIC_ACCEL_M_S2
    count = np.arange(1, k_total + 1, dtype=np.float64)[:, None]
    rate_ok = np.ones(k_total, dtype=bool)
    largest_rate = np.zeros(k_total)
    for unit in units:
        a_sigma = float(np.max(unit.accel_noise.white_noise_density)) * math.sqrt(rate_hz)
        bound_a = max(a_bound, 5.0 * a_sigma)
        a = unit.accel_m_s2
        if abs(float(np.linalg.norm(a[0])) - gravity_m_s2) > QUASI_STATIC_GRAVITY_M_S2:
            ok[:] = False
        ok &= np.all(np.abs(a - np.cumsum(a, axis=0) / count) <= bound_a, axis=1)
        a_bound = max(a_bound, bound_a)
        if unit.gyro_rad_s is not None and unit.gyro_noise is not None:
            w = unit.gyro_rad_s
            w_sigma = float(np.max(unit.gyro_noise.white_noise_density)) * math.sqrt(rate_hz)
            bound_w = max(QUASI_STATIC_GYRO_RAD_S, 5.0 * w_sigma)
            ok &= np.all(np.abs(w - np.cumsum(w, axis=0) / count) <= bound_w, axis=1)
            bias_bound = bound_w + GYRO_BIAS_GATE_SIGMA * gyro_bias_sigma_rad_s
            rate_ok &= np.all(np.abs(w) <= bias_bound, axis=1)
            largest_rate = np.maximum(largest_rate, np.max(np.abs(w), axis=1))
            g_bound = max(g_bound, bound_w)
    bad = np.nonzero(~ok)[0]
    still = int(bad[0]) if bad.size else k_total
    moving = np.nonzero(~rate_ok[:still])[0]
    samples = int(moving[0]) if moving.size else still
    rate = float(np.max(largest_rate[:still])) if samples < still else 0.0
    return InitialWindow(
        samples,
        samples / rate_hz,
        "detected",
        g_bound,
        a_bound,
        still_samples=still,
        gate_rate_rad_s=rate,
    )


def _rest_attitude(
    body_units: list[str],
    inputs: dict[str, UnitInput],
    nominal: FloatArray,
    gravity: FloatArray,
    window: InitialWindow,
    rate_hz: float,
    settings: FilterSettings,
    body: str,
    notes: list[str],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Attitude and accel biases of one body from the initial window (Gaussian LS).

    Model per unit n: mean specific force f̄_n = A_1nᵀ Aᵀ(−g) + b_n, A = A_nom exp([δθ]×);
    priors δθ ~ N(0, σ_tilt² I) and b_n ~ N(0, σ_b²); noise of the mean per axis
    (N_a² f + B²/3) / n over the window's n samples (white noise plus motion within the
    window's bound B, uniform). Without a window: the mechanism's orientation with
    σ = ``sigma_tilt_no_window_rad`` and the bias priors.

    Returns
    -------
    att, biases, cov
        (3, 3) attitude, (k, 3) biases, ((3 + 3k), (3 + 3k)) covariance of [δθ, b].
    """
    k = len(body_units)
    n_rest = window.samples
    sig_b = []
    for u in body_units:
        gm = np.asarray(inputs[u].accel_noise.gm_sigma, dtype=np.float64)
        sig_b.append(np.where(gm > 0, gm, settings.sigma_accel_bias_initial_m_s2))
    sig_b_arr = np.asarray(sig_b)
    if n_rest == 0:
        prior0 = np.concatenate(
            (np.full(3, settings.sigma_tilt_no_window_rad**2), (sig_b_arr**2).ravel())
        )
        return nominal.copy(), np.zeros((k, 3)), np.diag(prior0)
    means = np.array([inputs[u].accel_m_s2[:n_rest].mean(axis=0) for u in body_units])
    first = inputs[body_units[0]]
    f_body = first.alignment @ means[0]
    expected = nominal.T @ (-gravity)
    cosang = float(np.dot(f_body, expected) / (np.linalg.norm(f_body) * np.linalg.norm(expected)))
    tilt_deg = math.degrees(math.acos(min(1.0, max(-1.0, cosang))))
    if tilt_deg > MAX_INITIAL_TILT_DEG:
        raise EstimationError(
            f"body {body}: the initial rest's gravity direction is {tilt_deg:.1f}° from the "
            f"mechanism's initial orientation (more than {MAX_INITIAL_TILT_DEG:.0f}°); give "
            "the body an initial_orientation or start the log at rest"
        )
    expected_dev = math.degrees(
        math.hypot(
            settings.sigma_initial_tilt_rad, float(np.max(sig_b_arr)) / np.linalg.norm(gravity)
        )
    )
    att = nominal.copy()
    if tilt_deg > 3.0 * expected_dev:
        # the nominal orientation is off: centre the prior on the gravity-aligned attitude
        axis = np.cross(expected, f_body)
        norm = np.linalg.norm(axis)
        if norm > 0:
            angle = math.atan2(norm, float(np.dot(expected, f_body)))
            att = nominal @ rotvec_to_matrix(-axis / norm * angle)
        notes.append(
            f"body {body}: the initial rest's gravity is {tilt_deg:.2f}° from the mechanism's "
            "initial orientation; the initial attitude was aligned with the measured gravity"
        )
    noise_var = np.array(
        [np.asarray(inputs[u].accel_noise.white_noise_density) ** 2 for u in body_units]
    )
    # one Gauss-Newton step around the prior centre (tilts within a few σ: linear enough)
    dim = 3 + 3 * k
    gamma = att.T @ (-gravity)
    jac = np.zeros((3 * k, dim))
    res = np.zeros(3 * k)
    rvar = np.zeros(3 * k)
    for i, u in enumerate(body_units):
        a1n = inputs[u].alignment
        jac[3 * i : 3 * i + 3, :3] = a1n.T @ skew(gamma)
        jac[3 * i : 3 * i + 3, 3 + 3 * i : 6 + 3 * i] = np.eye(3)
        res[3 * i : 3 * i + 3] = means[i] - a1n.T @ gamma
        # variance of the window mean: white noise N² f / n plus motion within the bound
        rvar[3 * i : 3 * i + 3] = (
            noise_var[i] * rate_hz + window.accel_bound_m_s2**2 / 3.0
        ) / n_rest
    prior = np.concatenate((np.full(3, settings.sigma_initial_tilt_rad**2), (sig_b_arr**2).ravel()))
    info = np.diag(1.0 / prior) + jac.T @ (jac / rvar[:, None])
    cov = np.linalg.solve(info, np.eye(dim))
    x = cov @ (jac.T @ (res / rvar))
    att = att @ rotvec_to_matrix(x[:3])
    biases = x[3:].reshape(k, 3)
    return att, biases, (cov + cov.T) / 2.0


def _place(
    mechanism: Mechanism,
    layout: StateLayout,
    att: FloatArray,
    u: FloatArray,
    alignment: FloatArray,
    offsets: FloatArray,
    vec_of: dict[tuple[str, str], int],
) -> FloatArray:
    """Unit positions (nu, 3) from attitudes and joint vectors, ground joints at the origin.

    Each body's joint point comes from its parent (the mean joint point of the parent's
    units); the body's first unit is placed at the mean over its units of
    ``J − A_b (A_1n u_n + ū_1n)``, further units at ``r_1 + A_b ū_1n``.
    """
    r = np.zeros((len(layout.units), 3))
    unit_index = {name: i for i, name in enumerate(layout.units)}
    for b, body in enumerate(mechanism.bodies.values()):
        joint = mechanism.parent_joint(body.name)
        if joint.parent == "ground":
            point = np.zeros(3)
        else:
            pb = layout.bodies.index(joint.parent)
            parent_units = mechanism.bodies[joint.parent].units
            point = np.mean(
                [
                    r[unit_index[m]]
                    + att[pb] @ (alignment[unit_index[m]] @ u[vec_of[(joint.name, m)]])
                    for m in parent_units
                ],
                axis=0,
            )
        first = np.mean(
            [
                point
                - att[b]
                @ (alignment[unit_index[n]] @ u[vec_of[(joint.name, n)]] + offsets[unit_index[n]])
                for n in body.units
            ],
            axis=0,
        )
        for n in body.units:
            r[unit_index[n]] = first + att[b] @ offsets[unit_index[n]]
    return r


def _initial_velocities(
    mechanism: Mechanism,
    layout: StateLayout,
    att: FloatArray,
    u: FloatArray,
    alignment: FloatArray,
    offsets: FloatArray,
    vec_of: dict[tuple[str, str], int],
    omega_n: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Unit velocities (nu, 3), m/s, that satisfy the joint constraints at one sample.

    Ground joints are at rest; a body turning at ``omega_n[b]`` (rad/s, reference frame)
    moves its units at ``v_J + ω × (r − J)`` with J its parent joint point (the mean over
    the parent's units, as in :func:`_place`). Also returns, per unit, the summed lever
    arms |r − J| up the chain, m (for the velocity σ).
    """
    r = _place(mechanism, layout, att, u, alignment, offsets, vec_of)
    unit_index = {name: i for i, name in enumerate(layout.units)}
    v = np.zeros_like(r)
    lever = np.zeros(len(layout.units))
    point_v: dict[str, FloatArray] = {}
    for b, body in enumerate(mechanism.bodies.values()):
        joint = mechanism.parent_joint(body.name)
        if joint.parent == "ground":
            jv, jl = np.zeros(3), 0.0
        else:
            pb = layout.bodies.index(joint.parent)
            parent_units = mechanism.bodies[joint.parent].units
            arms = [
                att[pb] @ (alignment[unit_index[m]] @ u[vec_of[(joint.name, m)]])
                for m in parent_units
            ]
            jv = np.mean(
                [
                    v[unit_index[m]] + np.cross(omega_n[pb], arm)
                    for m, arm in zip(parent_units, arms, strict=True)
                ],
                axis=0,
            )
            jl = float(
                np.mean(
                    [
                        lever[unit_index[m]] + np.linalg.norm(arm)
                        for m, arm in zip(parent_units, arms, strict=True)
                    ]
                )
            )
        point_v[body.name] = jv
        for n in body.units:
            i = unit_index[n]
            arm = -att[b] @ (alignment[i] @ u[vec_of[(joint.name, n)]])
            v[i] = jv + np.cross(omega_n[b], arm)
            lever[i] = jl + float(np.linalg.norm(arm))
    return v, lever


def burn_in_samples(
    start: dict[str, Any], settings: FilterSettings, rate_hz: float, k_total: int
) -> int:
    """Samples of the burn-in before a moving start, 0 for none.

    A start that searched its pose (no quasi-static window of ``pose_search_below_s``:
    ``start`` holds ``pose``) and moves (``start["moving_start"]``: an initial velocity
    above 10 × ``sigma_velocity_initial_m_s``; the KUKA trial, 0.3–1.5 mm/s at its first
    sample, does not) meets the rig's model errors at full rate from its first step,
    while the matching of R starts at the nominal deviations (0.1 mm on a joint): the
    constraints are trusted far beyond what the rig holds and the gyro biases absorb
    the misfit (pend4 cut 1.5 s in: biases 0.1 rad/s, 12σ of their prior, within 0.1 s).
    A rest start gives the matching the rest to learn R at low rates. So a moving start
    first runs the filter over ``burn_in_s`` (or the whole log, when shorter) only to learn
    R, and restarts from the same initial state and P0 with the learned matching state:
    R is a property of the rig, estimated from the data; the state's information is not
    carried over.

    Parameters
    ----------
    start
        The ``start`` section of the model (:func:`_start_section` and the pose entries).
    settings
        ``burn_in_s`` (s), and the matching's switches (``adapt_measurement_noise``,
        ``noise_adapt_time_s``): without a matching there is nothing to learn.
    rate_hz
        Sample rate, Hz.
    k_total
        Samples in the log.
    """
    matching = settings.adapt_measurement_noise and settings.noise_adapt_time_s > 0
    if settings.burn_in_s <= 0 or not matching or "pose" not in start:
        return 0
    if not start["moving_start"]:
        return 0  # a still first sample: the motion builds up as after a rest
    return int(min(k_total, max(2, round(settings.burn_in_s * rate_hz))))


def _start_section(
    window: InitialWindow,
    bodies: list[Any],
    layout: StateLayout,
    p0: FloatArray,
    v0: FloatArray,
    settings: FilterSettings,
) -> dict[str, Any]:
    """The ``start`` section of ``summary.yaml``: how the initial state was obtained."""
    n = window.samples
    sd = np.sqrt(np.diag(p0))
    if n == 0:
        attitude = "the mechanism's frames (initial_orientation or aligned); no window"
        gyro_bias = "prior (no window)"
        accel_bias = "prior (no window)"
    else:
        attitude = f"gravity over the window ({n} samples), around the mechanism's frames"
        gyro_bias = f"window mean rate ({n} samples) fused with the prior"
        accel_bias = f"gravity fit over the window ({n} samples) with the prior"
    return {
        "window": window.how if n > 0 else "none",
        "window_samples": n,
        "window_s": float(window.duration_s) if n > 0 else 0.0,
        "window_bounds": {
            "gyro_rad_s": float(window.gyro_bound_rad_s),
            "accel_m_s2": float(window.accel_bound_m_s2),
            # a still stretch that turns faster than a gyro bias explains: motion
            "gyro_bias_gate_rad_s": float(
                window.gyro_bound_rad_s
                + GYRO_BIAS_GATE_SIGMA * settings.sigma_gyro_bias_initial_rad_s
            ),
        },
        "window_still_samples": int(window.still_samples),
        "window_gate_rate_rad_s": float(window.gate_rate_rad_s),
        "attitude": attitude,
        "gyro_bias": gyro_bias,
        "accel_bias": accel_bias,
        "velocity": "joint constraints at the first sample (measured rates, bias removed)",
        "moving_start": bool(
            float(np.max(np.linalg.norm(v0, axis=1))) > 10 * settings.sigma_velocity_initial_m_s
        ),
        "initial_velocity_m_s": {u: v0[i].tolist() for i, u in enumerate(layout.units)},
        "sigma": {
            "attitude_deg": {
                b.name: np.degrees(sd[layout.theta[i]]).tolist() for i, b in enumerate(bodies)
            },
            "gyro_bias_rad_s": {b.name: sd[layout.bg[i]].tolist() for i, b in enumerate(bodies)},
            "accel_bias_m_s2": {u: sd[layout.ba[i]].tolist() for i, u in enumerate(layout.units)},
            "velocity_m_s": {u: sd[layout.v[i]].tolist() for i, u in enumerate(layout.units)},
            "position_m": {u: sd[layout.r[i]].tolist() for i, u in enumerate(layout.units)},
            "vector_m": settings.sigma_vector_initial_m,
        },
    }

"""Process model of the filter (the paper's eqs. 1–7 and 21) and its Jacobian.

The inputs of a step are the mean of the samples at its two ends (ω̃ and ã: the rate
and specific force over the step to second order; a rectangle rule on instantaneous
samples would lag the attitude by Δt/2). For unit n on body b, with
f_n = A_1n (ã_n − b_a,n) the specific force in the body frame, applied at the mid-step
attitude A_b exp([½ω_b Δt]×), and a_n = A_mid f_n + g::

    r' = r + v Δt + ½ a_n Δt²          (eq. 1, plus the exact constant-acceleration term)
    v' = v + a_n Δt                    (eq. 2)
    b_a' = φ_a b_a,   φ_a = exp(−β_a Δt)            (eq. 6)
    A_b' = A_b exp([ω_b Δt]×),  ω_b = A_1g (ω̃_g − b_ω)   (eq. 3, multiplicative)
    b_ω' = φ_ω b_ω                                     (eq. 7)
    u' = u                                             (eq. 21)

Process noise (continuous densities → discrete variances over Δt):

- accelerometer white noise N_a (m/s²/√Hz): Var δv = N_a² Δt per axis in the unit frame
  (rotated into the reference frame), with the matching ½Δt and ¼Δt² terms for δr;
- gyro white noise N_ω (rad/s/√Hz): Var δθ = N_ω² Δt per axis (one sample has variance
  N² f; the mean of two has half of it, but consecutive steps share a sample, so the
  full N² Δt is kept: slightly conservative);
- biases (Gauss-Markov σ, β plus random walk K): Var w = σ²(1 − φ²) + K² Δt;
- u: none here (the adaptive Q_u of §3.3 is added by the update, see :mod:`ekf`).

The error-state transition F = I + E has E nonzero only inside each body's block
(bodies couple only through the constraints), which :func:`propagate_covariance` uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from imucal.estimation.state import NominalState, StateLayout

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_SKEW_FLAT = np.array([1, 2, 3, 5, 6, 7])
_SKEW_SRC = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def skew_into(out: FloatArray, v: FloatArray) -> FloatArray:
    """Write skew(v) into ``out`` (shape (..., 3, 3), zeros kept on the diagonal)."""
    flat = out.reshape(*out.shape[:-2], 9)
    flat[..., _SKEW_FLAT] = v[..., _SKEW_SRC] * _SKEW_SIGN
    return out


def fast_skew(v: FloatArray) -> FloatArray:
    """skew(v) for v of shape (T, 3), returns (T, 3, 3)."""
    out = np.zeros((v.shape[0], 9))
    out[:, _SKEW_FLAT] = v[:, _SKEW_SRC] * _SKEW_SIGN
    return out.reshape(-1, 3, 3)


def rodrigues(phi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation matrices exp([phi]×) and right Jacobians J_r(phi) for phi of shape (B, 3)."""
    th2 = np.sum(phi * phi, axis=1)
    if float(th2.max(initial=0.0)) < 0.04:
        # |θ| < 0.2: Taylor series in θ², exact to rounding (next terms below 3e-17)
        a = 1.0 - th2 / 6.0 * (1.0 - th2 / 20.0 * (1.0 - th2 / 42.0 * (1.0 - th2 / 72.0)))
        b = 0.5 - th2 / 24.0 * (1.0 - th2 / 30.0 * (1.0 - th2 / 56.0 * (1.0 - th2 / 90.0)))
        c = 1.0 / 6.0 - th2 / 120.0 * (1.0 - th2 / 42.0 * (1.0 - th2 / 72.0 * (1.0 - th2 / 110.0)))
    else:
        th = np.sqrt(th2)
        small = th < 1e-4
        safe = np.where(small, 1.0, th)
        a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
        b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
        c = np.where(small, 1.0 / 6.0 - th2 / 120.0, (1.0 - a) / (safe * safe))
    k = fast_skew(phi)
    k2 = k @ k
    eye = np.eye(3)
    rot = eye + a[:, None, None] * k + b[:, None, None] * k2
    jr = eye - b[:, None, None] * k + c[:, None, None] * k2
    return rot, jr


@dataclass(frozen=True)
class ProcessModel:
    """Constant parameters of the process model (build with :func:`build_process`).

    Attributes
    ----------
    layout
        Error-state layout.
    gravity_m_s2
        Shape (3,), reference frame.
    alignment
        Shape (nu, 3, 3), A_1n per unit.
    gyro_alignment
        Shape (nb, 3, 3), A_1g of each body's rate gyroscope.
    accel_white_var, accel_beta, accel_gm_var, accel_rw_var
        Shape (nu, 3): N_a², β_a, σ_a², K_a² per unit axis.
    gyro_white_var, gyro_beta, gyro_gm_var, gyro_rw_var
        Shape (nb, 3): the same for each body's rate gyroscope.
    e_index
        Flat indices into the dense E block (rows ``[0, core)``, columns
        ``[3 nu, core)``) of the values that :func:`step` returns, in their order.
    e_shape
        Shape of that block.
    isotropic_accel
        Every unit's accelerometer white noise is the same on all axes (Q_v is then
        N² Δt I whatever the attitude).
    """

    layout: StateLayout
    gravity_m_s2: FloatArray
    alignment: FloatArray
    gyro_alignment: FloatArray
    accel_white_var: FloatArray
    accel_beta: FloatArray
    accel_gm_var: FloatArray
    accel_rw_var: FloatArray
    gyro_white_var: FloatArray
    gyro_beta: FloatArray
    gyro_gm_var: FloatArray
    gyro_rw_var: FloatArray
    e_index: IntArray
    e_shape: tuple[int, int]
    isotropic_accel: bool
    identity_alignment: bool
    decay_cache: dict[float, DecayTerms] = field(default_factory=dict, compare=False, repr=False)


def _block_index(layout: StateLayout, rows: IntArray, cols: IntArray) -> IntArray:
    """Flat indices in the dense E block of a batch of (rows, cols) blocks.

    rows, cols: shape (B, p) and (B, q) global error-state indices (cols >= 3 nu).
    Returns shape (B, p, q).
    """
    first_col = 3 * len(layout.units)
    width = layout.core - first_col
    out: IntArray = rows[:, :, None] * width + (cols[:, None, :] - first_col)
    return out


def build_process(
    layout: StateLayout,
    gravity_m_s2: FloatArray,
    alignment: FloatArray,
    gyro_alignment: FloatArray,
    accel_noise: dict[str, FloatArray],
    gyro_noise: dict[str, FloatArray],
) -> ProcessModel:
    """Precompute the process model's constants and index arrays.

    Parameters
    ----------
    layout
        Error-state layout.
    gravity_m_s2
        Shape (3,).
    alignment
        Shape (nu, 3, 3), A_1n.
    gyro_alignment
        Shape (nb, 3, 3), A_1g.
    accel_noise, gyro_noise
        Keys ``white_var``, ``beta``, ``gm_var``, ``rw_var``: shape (nu, 3) / (nb, 3).
    """
    diag3 = np.arange(3)
    ub = layout.unit_body
    parts = [
        _block_index(layout, layout.r, layout.v)[:, diag3, diag3],  # r <- v
        _block_index(layout, layout.v, layout.theta[ub]),  # v <- θ
        _block_index(layout, layout.r, layout.theta[ub]),  # r <- θ
        _block_index(layout, layout.v, layout.ba),  # v <- b_a
        _block_index(layout, layout.r, layout.ba),  # r <- b_a
        _block_index(layout, layout.ba, layout.ba)[:, diag3, diag3],  # b_a <- b_a
        _block_index(layout, layout.theta, layout.theta),  # θ <- θ
        _block_index(layout, layout.theta, layout.bg),  # θ <- b_ω
        _block_index(layout, layout.bg, layout.bg)[:, diag3, diag3],  # b_ω <- b_ω
        _block_index(layout, layout.v, layout.bg[ub]),  # v <- b_ω
        _block_index(layout, layout.r, layout.bg[ub]),  # r <- b_ω
    ]
    white = accel_noise["white_var"]
    return ProcessModel(
        layout=layout,
        gravity_m_s2=np.asarray(gravity_m_s2, dtype=np.float64),
        alignment=np.asarray(alignment, dtype=np.float64),
        gyro_alignment=np.asarray(gyro_alignment, dtype=np.float64),
        accel_white_var=accel_noise["white_var"],
        accel_beta=accel_noise["beta"],
        accel_gm_var=accel_noise["gm_var"],
        accel_rw_var=accel_noise["rw_var"],
        gyro_white_var=gyro_noise["white_var"],
        gyro_beta=gyro_noise["beta"],
        gyro_gm_var=gyro_noise["gm_var"],
        gyro_rw_var=gyro_noise["rw_var"],
        e_index=np.concatenate([p.ravel() for p in parts]),
        e_shape=(layout.core, layout.core - 3 * len(layout.units)),
        isotropic_accel=bool(np.all(white == white[:, :1])),
        identity_alignment=bool(
            np.all(np.asarray(alignment) == np.eye(3))
            and np.all(np.asarray(gyro_alignment) == np.eye(3))
        ),
    )


@dataclass(frozen=True)
class StepTerms:
    """What one prediction step needs besides the new nominal state.

    Attributes
    ----------
    e_values
        Values of E = F − I at ``ProcessModel.e_index``.
    q_accel
        Shape (nu, 3, 3): Var δv of each unit over the step (reference frame), m²/s².
    q_theta
        Shape (nb, 3, 3): Var δθ, rad².
    q_ba, q_bg
        Shape (nu, 3) / (nb, 3): bias process variances.
    dt
        Step, s.
    """

    e_values: FloatArray
    q_accel: FloatArray
    q_theta: FloatArray
    q_ba: FloatArray
    q_bg: FloatArray
    dt: float


def step(
    model: ProcessModel,
    state: NominalState,
    accel_body: FloatArray,
    gyro: FloatArray,
    dt: float,
) -> tuple[NominalState, StepTerms]:
    """Propagate the nominal state over one step and return E and Q.

    Parameters
    ----------
    model
        Process model.
    state
        Nominal state at step k (not modified).
    accel_body
        Shape (nu, 3): A_1n ã_n, each unit's measured specific force over the step (mean
        of the samples at both ends) rotated into its body frame, m/s².
    gyro
        Shape (nb, 3): rate of each body's rate gyroscope over the step (mean of the
        samples at both ends), its own frame, rad/s.
    dt
        Step, s.

    Returns
    -------
    state, terms
        Nominal state at k+1; the Jacobian and noise terms.
    """
    ub = model.layout.unit_body
    align = model.alignment
    ga = model.gyro_alignment
    if model.identity_alignment:
        omega = gyro - state.bg
    else:
        omega = (ga @ (gyro - state.bg)[:, :, None])[:, :, 0]
    nbody = omega.shape[0]
    rot_all, jr_all = rodrigues(np.concatenate((0.5 * dt * omega, dt * omega)))
    rot_half, jr_half = rot_all[:nbody], jr_all[:nbody]
    rot, jr = rot_all[nbody:], jr_all[nbody:]
    # specific force in the body frame, applied at the mid-step attitude
    if model.identity_alignment:
        f_body = accel_body - state.ba
    else:
        f_body = accel_body - (align @ state.ba[:, :, None])[:, :, 0]
    att_mid = state.att @ rot_half
    a_unit = att_mid[ub]
    accel_ref = (a_unit @ f_body[:, :, None])[:, :, 0] + model.gravity_m_s2
    decay = decay_terms(model, dt)
    new = NominalState(
        r=state.r + state.v * dt + (0.5 * dt * dt) * accel_ref,
        v=state.v + accel_ref * dt,
        ba=state.ba * decay.phi_a,
        att=state.att @ rot,
        bg=state.bg * decay.phi_g,
        u=state.u,
    )
    # Jacobian blocks (E = F - I)
    c_unit = a_unit if model.identity_alignment else a_unit @ align  # A_mid A_1n
    af = a_unit @ fast_skew(f_body)  # A_mid [f]x
    v_theta = (af @ np.swapaxes(rot_half, 1, 2)[ub]) * (-dt)
    jga = jr_half if model.identity_alignment else jr_half @ ga
    v_bg = (af @ jga[ub]) * (0.5 * dt * dt)
    v_ba = c_unit * (-dt)
    e_values = np.concatenate(
        (
            decay.r_v,
            v_theta.ravel(),
            (0.5 * dt) * v_theta.ravel(),
            v_ba.ravel(),
            (0.5 * dt) * v_ba.ravel(),
            decay.ba_ba,
            (np.swapaxes(rot, 1, 2) - np.eye(3)).ravel(),
            (jr if model.identity_alignment else jr @ ga).ravel() * (-dt),
            decay.bg_bg,
            v_bg.ravel(),
            (0.5 * dt) * v_bg.ravel(),
        )
    )
    if model.isotropic_accel:
        q_accel = decay.q_accel
    else:
        q_accel = (c_unit * model.accel_white_var[:, None, :]) @ np.swapaxes(c_unit, 1, 2) * dt
    return new, StepTerms(
        e_values=e_values,
        q_accel=q_accel,
        q_theta=decay.q_theta,
        q_ba=decay.q_ba,
        q_bg=decay.q_bg,
        dt=dt,
    )


@dataclass(frozen=True)
class DecayTerms:
    """The parts of a step that depend only on Δt (cached per Δt)."""

    phi_a: FloatArray
    phi_g: FloatArray
    r_v: FloatArray
    ba_ba: FloatArray
    bg_bg: FloatArray
    q_accel: FloatArray
    q_theta: FloatArray
    q_ba: FloatArray
    q_bg: FloatArray


def decay_terms(model: ProcessModel, dt: float) -> DecayTerms:
    """Bias decays, constant E entries and constant Q blocks for a step Δt (cached)."""
    cache = model.decay_cache
    cached = cache.get(dt)
    if cached is not None:
        return cached
    phi_a = np.exp(-model.accel_beta * dt)
    phi_g = np.exp(-model.gyro_beta * dt)
    ga = model.gyro_alignment
    nu = model.accel_beta.shape[0]
    terms = DecayTerms(
        phi_a=phi_a,
        phi_g=phi_g,
        r_v=np.full(3 * nu, dt),
        ba_ba=(phi_a - 1.0).ravel(),
        bg_bg=(phi_g - 1.0).ravel(),
        q_accel=np.eye(3) * (model.accel_white_var[:, :1, None] * dt),
        q_theta=(ga * model.gyro_white_var[:, None, :]) @ np.swapaxes(ga, 1, 2) * dt,
        q_ba=model.accel_gm_var * (1.0 - phi_a * phi_a) + model.accel_rw_var * dt,
        q_bg=model.gyro_gm_var * (1.0 - phi_g * phi_g) + model.gyro_rw_var * dt,
    )
    if len(cache) > 64:
        cache.clear()
    cache[dt] = terms
    return terms


def e_block(model: ProcessModel, terms: StepTerms) -> FloatArray:
    """The dense block of E = F − I: rows ``[0, core)``, columns ``[3 nu, core)``."""
    block = np.zeros(model.e_shape)
    block.flat[model.e_index] = terms.e_values
    return block


def transition_matrix(model: ProcessModel, terms: StepTerms) -> FloatArray:
    """Dense error-state transition F = I + E, shape (size, size) (for tests/baselines)."""
    layout = model.layout
    f = np.eye(layout.size)
    f[: layout.core, 3 * len(layout.units) : layout.core] += e_block(model, terms)
    return f


def noise_matrix(model: ProcessModel, terms: StepTerms) -> FloatArray:
    """Dense process noise Q over the step, shape (size, size)."""
    layout = model.layout
    q = np.zeros((layout.size, layout.size))
    dt = terms.dt
    for n in range(len(layout.units)):
        rv = layout.r[n], layout.v[n]
        qa = terms.q_accel[n]
        q[np.ix_(rv[1], rv[1])] += qa
        q[np.ix_(rv[0], rv[1])] += 0.5 * dt * qa
        q[np.ix_(rv[1], rv[0])] += 0.5 * dt * qa
        q[np.ix_(rv[0], rv[0])] += 0.25 * dt * dt * qa
        q[layout.ba[n], layout.ba[n]] += terms.q_ba[n]
    for b in range(len(layout.bodies)):
        q[np.ix_(layout.theta[b], layout.theta[b])] += terms.q_theta[b]
        q[layout.bg[b], layout.bg[b]] += terms.q_bg[b]
    return q


@dataclass(frozen=True)
class NoiseIndex:
    """Flat indices into P (size × size) where the process noise terms are added."""

    vv: IntArray  # (nu, 3, 3)
    rv: IntArray
    vr: IntArray
    rr: IntArray
    ba: IntArray  # (nu, 3)
    theta: IntArray  # (nb, 3, 3)
    bg: IntArray  # (nb, 3)
    all: IntArray  # all of the above, raveled in this order (unique indices)


def noise_index(layout: StateLayout) -> NoiseIndex:
    """Precompute :class:`NoiseIndex` for a layout."""
    n = layout.size

    def blk(rows: IntArray, cols: IntArray) -> IntArray:
        return rows[:, :, None] * n + cols[:, None, :]

    parts = {
        "vv": blk(layout.v, layout.v),
        "rv": blk(layout.r, layout.v),
        "vr": blk(layout.v, layout.r),
        "rr": blk(layout.r, layout.r),
        "ba": layout.ba * (n + 1),
        "theta": blk(layout.theta, layout.theta),
        "bg": layout.bg * (n + 1),
    }
    return NoiseIndex(**parts, all=np.concatenate([v.ravel() for v in parts.values()]))


def propagate_covariance(
    model: ProcessModel, index: NoiseIndex, p: FloatArray, terms: StepTerms
) -> FloatArray:
    """P⁻ = F P Fᵀ + Q using the structure of F = I + E.

    E is non-zero only in rows ``[0, core)`` and columns ``[3 nu, core)`` (positions,
    the vectors u and nothing else feed nothing), so
    ``F P = P + E P[3nu:core]`` and ``(F P) Fᵀ = F P + (F P)[:, 3nu:core] Eᵀ``: two
    products of a core × (core − 3 nu) block instead of two n × n × n ones.

    Parameters
    ----------
    model, index
        Process model and noise indices.
    p
        Shape (size, size), covariance at step k (not modified).
    terms
        From :func:`step`.

    Returns
    -------
    Shape (size, size), the predicted covariance.
    """
    layout = model.layout
    core = layout.core
    first = 3 * len(layout.units)
    e = np.zeros(model.e_shape)
    e.flat[model.e_index] = terms.e_values
    m = p.copy()
    m[:core] += e @ p[first:core]
    m[:, :core] += m[:, first:core] @ e.T
    flat = m.reshape(-1)
    dt = terms.dt
    qa = terms.q_accel.ravel()
    flat[index.all] += np.concatenate(
        (
            qa,
            (0.5 * dt) * qa,
            (0.5 * dt) * qa,
            (0.25 * dt * dt) * qa,
            terms.q_ba.ravel(),
            terms.q_theta.ravel(),
            terms.q_bg.ravel(),
        )
    )
    return m

"""Least-squares identification of one joint from the two adjacent bodies' signals.

Conventions (see ``docs/identify.md``):

- A *side* is a body seen through its first unit: the body's angular rate ω (rad/s)
  and its derivative ω̇ (rad/s²) in the body frame, and the first unit's specific force
  f (m/s², body frame). The ground is a side with ω = ω̇ = 0 and f = −g, whose frame is
  the reference frame n.
- u is the vector from the unit to the joint centre in the unit's frame (SPEC §5). The
  joint centre's specific force seen from a side is f + Γ_ω(u),
  Γ_ω(u) = ω × (ω × u) + ω̇ × u.
- For a revolute joint j_p (parent frame) and j_c (child frame) are the same physical
  axis. The child's rotation relative to the parent about it has the rate
  θ̇ = ω_c·j_c − ω_p·j_p, and a vector fixed in the parent appears in the child's
  axis-perpendicular plane rotated by φ(t) = φ_w − θ(t) (θ integrated from the start of
  window w; one constant φ_w per window keeps gyro drift out).

Residuals (Seel, Raisch & Schauer 2014, in their vector form): the axis-perpendicular
components of the two rates must map onto each other by φ(t) (they have the same
norm — Seel's gyroscope constraint — and the same direction), and the two joint-centre
specific forces must be the same vector (along the axis and, rotated by φ(t),
perpendicular to it; Seel's accelerometer constraint is their norms). For a spherical
joint no relative rotation is known and only Seel's norm constraint is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.identify.fit_types import ACCEL_BIAS_PRIOR as ACCEL_BIAS_PRIOR
from imucal.identify.fit_types import AXIS_PRIOR_DEG as AXIS_PRIOR_DEG
from imucal.identify.fit_types import GYRO_BIAS_PRIOR as GYRO_BIAS_PRIOR
from imucal.identify.fit_types import HEADING_HOLD_DEG as HEADING_HOLD_DEG
from imucal.identify.fit_types import MAX_SAMPLES as MAX_SAMPLES
from imucal.identify.fit_types import N_REFINED_STARTS as N_REFINED_STARTS
from imucal.identify.fit_types import NUISANCE_WEIGHT as NUISANCE_WEIGHT
from imucal.identify.fit_types import START_SAMPLES as START_SAMPLES
from imucal.identify.fit_types import VECTOR_PRIOR_M as VECTOR_PRIOR_M
from imucal.identify.fit_types import JointFit as JointFit
from imucal.identify.fit_types import Side as Side
from imucal.identify.fit_types import VectorPrior as VectorPrior
from imucal.identify.fit_types import _cross as _cross
from imucal.identify.fit_types import _gamma as _gamma
from imucal.identify.robust_fit import (
    ROBUST_SCALE,
    _correlation_factor,
    _robust_rms,
    _soft_l1_cost,
    _subsample,
    _weighted_normal,
    levenberg_marquardt,
)
from imucal.identify.spherical import _norm_fit as _norm_fit
from imucal.identify.spherical import _NormFit as _NormFit
from imucal.identify.spherical import fit_spherical as fit_spherical

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def perpendicular_basis(j: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors e1, e2 with (j, e1, e2) right-handed orthonormal."""
    j = j / np.linalg.norm(j)
    trial = np.eye(3)[int(np.argmin(np.abs(j)))]
    e1 = trial - (trial @ j) * j
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(j, e1)


class _Chart:
    """Unit vectors near j0: j(a, b) = normalise(j0 + a e1 + b e2) (a, b in rad)."""

    def __init__(self, j0: FloatArray, e1: FloatArray | None = None) -> None:
        self.j0 = j0 / np.linalg.norm(j0)
        if e1 is None:
            self.e1, self.e2 = perpendicular_basis(self.j0)
        else:  # keep the angle reference of φ (recentring must not turn the basis)
            e1 = e1 - (e1 @ self.j0) * self.j0
            self.e1 = e1 / np.linalg.norm(e1)
            self.e2 = np.cross(self.j0, self.e1)

    def at(self, a: float, b: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        j = self.j0 + a * self.e1 + b * self.e2
        j /= np.linalg.norm(j)
        e1 = self.e1 - (self.e1 @ j) * j
        e1 /= np.linalg.norm(e1)
        return j, e1, np.cross(j, e1)


def _rot(phi: FloatArray, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    c, s = np.cos(phi), np.sin(phi)
    return c * x - s * y, s * x + c * y


@dataclass
class _Problem:
    parent: Side
    child: Side
    windows: list[tuple[int, int]]
    idx: IntArray
    win: IntArray
    dt: float
    sigma_gyro: float
    sigma_accel: float
    chart_p: _Chart
    chart_c: _Chart
    axis_priors: tuple[FloatArray | None, FloatArray | None] = (None, None)
    #: (guess, v): the parent's axis held to the guess's heading about v (both (3,),
    #: parent frame), or ``None``.
    hold_parent_heading: tuple[FloatArray, FloatArray] | None = None

    @property
    def n_w(self) -> int:
        return len(self.windows)

    @property
    def n_sides(self) -> int:
        """Sides with a unit (1 for a joint to the ground, else 2)."""
        return 1 if self.parent.ground else 2

    def split(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        n_w = self.n_w
        angles = x[:4]
        phi0 = x[4 : 4 + n_w]
        rest = x[4 + n_w :]
        if self.parent.ground:
            return angles, phi0, np.zeros(3), rest[:3]
        return angles, phi0, rest[:3], rest[3:6]

    def biases(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(b_p, b_c, bw_p, bw_c): accelerometer (m/s²) and gyro (rad/s) biases left in
        the sides' data (zeros for the ground)."""
        k = self.n_sides
        acc = x[4 + self.n_w + 3 * k : 4 + self.n_w + 6 * k]
        gyr = x[4 + self.n_w + 6 * k :]
        if self.parent.ground:
            return np.zeros(3), acc, np.zeros(3), gyr
        return acc[:3], acc[3:], gyr[:3], gyr[3:]

    def theta(self, jp: FloatArray, jc: FloatArray, bias_rate: float = 0.0) -> FloatArray:
        """Integrated joint angle at every sample of the stretch, restarted per window
        (``bias_rate``, rad/s, is subtracted from the joint rate)."""
        rel = self.child.omega @ jc - self.parent.omega @ jp
        c = np.concatenate([[0.0], np.cumsum(0.5 * (rel[1:] + rel[:-1]) * self.dt)])
        starts = np.array([s for s, _ in self.windows])
        elapsed = (self.idx - starts[self.win]) * self.dt
        return np.asarray(c[self.idx] - c[starts[self.win]] - bias_rate * elapsed)

    def parts(self, x: FloatArray) -> dict[str, FloatArray]:
        angles, phi0, u_p, u_c = self.split(x)
        b_p, b_c, bw_p, bw_c = self.biases(x)
        jp, e1p, e2p = self.chart_p.at(angles[0], angles[1])
        jc, e1c, e2c = self.chart_c.at(angles[2], angles[3])
        phi = phi0[self.win] - self.theta(jp, jc, float(bw_c @ jc - bw_p @ jp))
        i = self.idx
        wc, wp = self.child.omega[i] - bw_c, self.parent.omega[i] - bw_p
        gx, gy = _rot(phi, wp @ e1p, wp @ e2p)
        r_gyro = np.concatenate([wc @ e1c - gx, wc @ e2c - gy]) / self.sigma_gyro
        ac = self.child.force[i] - b_c + _gamma(wc, self.child.domega[i], u_c)
        ap = self.parent.force[i]
        if not self.parent.ground:
            ap = ap - b_p + _gamma(wp, self.parent.domega[i], u_p)
        ax, ay = _rot(phi, ap @ e1p, ap @ e2p)
        r_acc = np.concatenate([ac @ jc - ap @ jp, ac @ e1c - ax, ac @ e2c - ay]) / self.sigma_accel
        # Gauge: the joint point on the axis (Seel's convention), exactly.
        gauge = u_c @ jc if self.parent.ground else 0.5 * (u_p @ jp + u_c @ jc)
        extra = [np.array([gauge / 1e-4]), NUISANCE_WEIGHT * phi0]
        if self.parent.ground:
            extra.append(NUISANCE_WEIGHT * angles[:2])
            extra.append(b_c / ACCEL_BIAS_PRIOR)
            extra.append(bw_c / GYRO_BIAS_PRIOR)
        else:
            extra.append(np.concatenate([b_p, b_c]) / ACCEL_BIAS_PRIOR)
            extra.append(np.concatenate([bw_p, bw_c]) / GYRO_BIAS_PRIOR)
        # The sketch's axes as weak priors (sign-free: sin of the angle); they only
        # matter in directions the motion does not observe.
        prior_sigma = np.radians(AXIS_PRIOR_DEG)
        for j, guess in ((jp, self.axis_priors[0]), (jc, self.axis_priors[1])):
            if guess is not None:
                extra.append(np.cross(j, guess) / prior_sigma)
        if self.hold_parent_heading is not None:
            guess, v = self.hold_parent_heading
            extra.append(np.array([np.cross(jp, guess) @ v]) / np.radians(HEADING_HOLD_DEG))
        return {"gyro": r_gyro, "accel": r_acc, "extra": np.concatenate(extra)}

    def fun(self, x: FloatArray) -> FloatArray:
        p = self.parts(x)
        return np.concatenate([p["gyro"], p["accel"], p["extra"]])

    def jac(self, x: FloatArray) -> FloatArray:
        """Forward-difference Jacobian, dense; all φ_w are stepped at once (each touches
        only its window's rows and its prior row)."""
        f0 = self.fun(x)
        n_w = self.n_w
        out = np.zeros((f0.size, x.size))
        for k in range(x.size):
            if 4 <= k < 4 + n_w:
                continue
            h = 1e-7 * max(1.0, abs(float(x[k])))
            xp = x.copy()
            xp[k] += h
            out[:, k] = (self.fun(xp) - f0) / h
        if n_w:
            h = 1e-7
            xp = x.copy()
            xp[4 : 4 + n_w] += h
            df = (self.fun(xp) - f0) / h
            n_s = self.idx.size
            rows = np.concatenate([self.win] * 5)
            samples = np.concatenate([np.arange(n_s) + q * n_s for q in range(5)])
            out[samples, 4 + rows] = df[samples]
            prior = 5 * n_s + 1 + np.arange(n_w)
            out[prior, 4 + np.arange(n_w)] = df[prior]
        return out


def _phi0_start(problem: _Problem, x: FloatArray) -> FloatArray:
    """Closed-form φ_w for given axes and u (complex least squares per window)."""
    angles, _, u_p, u_c = problem.split(x)
    jp, e1p, e2p = problem.chart_p.at(angles[0], angles[1])
    jc, e1c, e2c = problem.chart_c.at(angles[2], angles[3])
    theta = problem.theta(jp, jc)
    i = problem.idx
    wc, wp = problem.child.omega[i], problem.parent.omega[i]
    ac = problem.child.force[i] + _gamma(wc, problem.child.domega[i], u_c)
    ap = problem.parent.force[i]
    if not problem.parent.ground:
        ap = ap + _gamma(wp, problem.parent.domega[i], u_p)
    s_a, s_g = problem.sigma_accel, problem.sigma_gyro
    zc = ((ac @ e1c) + 1j * (ac @ e2c)) / s_a
    zp = ((ap @ e1p) + 1j * (ap @ e2p)) / s_a * np.exp(-1j * theta)
    zc_g = ((wc @ e1c) + 1j * (wc @ e2c)) / s_g
    zp_g = ((wp @ e1p) + 1j * (wp @ e2p)) / s_g * np.exp(-1j * theta)
    prod = zc * np.conj(zp) + zc_g * np.conj(zp_g)
    sums = np.bincount(problem.win, weights=prod.real, minlength=problem.n_w) + 1j * np.bincount(
        problem.win, weights=prod.imag, minlength=problem.n_w
    )
    return np.asarray(np.angle(sums), dtype=np.float64)


def _fit(problem: _Problem, x0: FloatArray, max_nfev: int | None = None) -> FloatArray:
    x, _ = levenberg_marquardt(problem.fun, problem.jac, x0, max_iter=max_nfev or 60)
    return x


def _recentre(problem: _Problem, x: FloatArray) -> FloatArray:
    angles = x[:4]
    jp, e1p, _ = problem.chart_p.at(angles[0], angles[1])
    jc, e1c, _ = problem.chart_c.at(angles[2], angles[3])
    problem.chart_p = _Chart(jp, e1p)
    problem.chart_c = _Chart(jc, e1c)
    x = x.copy()
    x[:4] = 0.0
    return x


def _cost(problem: _Problem, x: FloatArray) -> float:
    r = problem.fun(x)
    z = (r / ROBUST_SCALE) ** 2
    return float(np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))


def principal_directions(omega: FloatArray) -> list[FloatArray]:
    """Eigenvectors of Σ ω ωᵀ (largest first): candidate axes of a body's rotation."""
    vals, vecs = np.linalg.eigh(omega.T @ omega)
    order = np.argsort(vals)[::-1]
    return [vecs[:, k] for k in order]


def fit_revolute(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    rate_hz: float,
    *,
    axis_parent_guesses: list[FloatArray],
    axis_child_guesses: list[FloatArray],
    u_parent0: FloatArray | None,
    u_child0: FloatArray,
    gravity_n: FloatArray,
    axis_priors: tuple[FloatArray | None, FloatArray | None] = (None, None),
    hold_parent_heading: tuple[FloatArray, FloatArray] | None = None,
    vector_prior: VectorPrior | None = None,
    both_child_signs: bool = True,
) -> JointFit:
    """Axis in both frames and the vectors u of a revolute joint.

    The axes (and the rotation about them) come from the vector fit of gyro and
    accelerometer residuals; u is then refined with Seel's norm constraint, which does
    not rely on the integrated rotation. The steps, top-down: the starting axes
    (:func:`_start_axes`), the best of them fitted briefly (:func:`_best_start`), the
    whitened fit on more samples (:func:`_refine`), its covariance
    (:func:`_vector_covariance`), u from the norm constraint (:func:`_seel_vectors`),
    the per-key covariance blocks (:func:`_blocks`) and the joint angle's range
    (:func:`_joint_motion`).

    Parameters
    ----------
    parent, child
        The two sides (``parent.ground`` for a joint to the fixed base).
    windows
        (start, stop) sample ranges of clean data; each gets its own φ_w.
    rate_hz
        Sample rate, Hz.
    axis_parent_guesses, axis_child_guesses
        Candidate starting axes, shape (3,) each (parent: frame n for the ground); every
        pair (and the child's opposite sign) is tried briefly, the best is refined.
    u_parent0, u_child0
        Starting u, m (``u_parent0`` ignored for the ground).
    gravity_n
        Shape (3,), gravity in n, m/s² (used for the ground's starting axis tilt).
    axis_priors
        The sketch's axis in the parent's and child's frames (unit vectors, or
        ``None``): weak priors of :data:`AXIS_PRIOR_DEG` for directions the motion does
        not observe (a body that turns only about gravity).
    hold_parent_heading
        ``(guess, v)``, shape (3,) each in the parent's frame: hold the parent's axis
        at the guess's heading about v (1σ :data:`HEADING_HOLD_DEG`), for a parent that
        turned only about v, where the motion does not observe that heading (its
        gyroscope sees nothing across v, and gravity lies along v).
    vector_prior
        The prior of u in the norm fit (:class:`VectorPrior`; default: the weak prior
        on both sides).
    both_child_signs
        Start from each child guess in both signs (default). ``False`` keeps the given
        signs: for a parent that turned only about v, whose data are the same under a
        half turn about v, (j_p, j_c) and (j_p, −j_c) fit alike (the child's side
        mirrored about v), and only the sketch's frames tell them apart.
    """
    dt = 1.0 / rate_hz
    gravity_norm = float(np.linalg.norm(gravity_n))
    u0 = (
        u_child0
        if parent.ground
        else np.concatenate([u_parent0 if u_parent0 is not None else np.zeros(3), u_child0])
    )
    starts = _start_axes(
        parent, child, axis_parent_guesses, axis_child_guesses, gravity_n, both_child_signs
    )
    problem, x = _best_start(
        parent, child, windows, dt, starts, u0, axis_priors, hold_parent_heading
    )
    x = _refine(problem, x, windows)
    r_final, cov_all, factor, parts = _vector_covariance(problem, x)
    _, phi0, u_p, u_c = problem.split(x)
    jp = problem.chart_p.j0
    jc = problem.chart_c.j0
    nf, u_p, u_c = _seel_vectors(
        parent, child, windows, (u_p, u_c), (jp, jc), gravity_norm, vector_prior or VectorPrior()
    )
    cov, sv = _blocks(cov_all, nf, len(windows), (jp, jc), parent.ground)
    cov_data = _projected_u(nf.cov_data, (jp, jc))
    angle_range_deg, rate_rms_rad_s = _joint_motion(parent, child, windows, (jp, jc), dt)
    return JointFit(
        axis_parent=jp,
        axis_child=jc,
        u_parent=None if parent.ground else u_p,
        u_child=u_c,
        cov=cov,
        information_sv=sv,
        residual_rms={
            "gyro": _robust_rms(parts["gyro"]) * problem.sigma_gyro,
            "accel_vector": _robust_rms(parts["accel"]) * problem.sigma_accel,
            "accel": nf.rms,
            "accel_without_u": nf.rms_without_u,
        },
        correlation_factor=factor,
        angle_range_deg=angle_range_deg,
        rate_rms_rad_s=rate_rms_rad_s,
        phi0_rad=phi0,
        cost=_soft_l1_cost(r_final),
        basis_parent=np.column_stack([jp, problem.chart_p.e1, problem.chart_p.e2]),
        basis_child=np.column_stack([jc, problem.chart_c.e1, problem.chart_c.e2]),
        cov_data=cov_data,
    )


def _start_axes(
    parent: Side,
    child: Side,
    axis_parent_guesses: list[FloatArray],
    axis_child_guesses: list[FloatArray],
    gravity_n: FloatArray,
    both_child_signs: bool = True,
) -> list[tuple[FloatArray, FloatArray]]:
    """The (parent, child) starting axes of a revolute fit: every pair of guesses, the
    child's in both signs (or as given, ``both_child_signs=False``).

    For a joint to the ground the parent's axis (frame n) takes its heading about
    gravity from the guess and its tilt from gravity from the child's mean specific
    force (f·j_c = −g·j_n on average).

    Parameters
    ----------
    parent, child
        The two sides.
    axis_parent_guesses, axis_child_guesses
        Candidate axes, shape (3,) each, not necessarily unit.
    gravity_n
        Shape (3,), gravity in n, m/s².
    both_child_signs
        As :func:`fit_revolute`.

    Returns
    -------
    starts
        ``(j_p, j_c)`` pairs, unit vectors, shape (3,) each.
    """
    g_hat = gravity_n / np.linalg.norm(gravity_n)
    starts: list[tuple[FloatArray, FloatArray]] = []
    for jc0 in axis_child_guesses:
        for sign in (1.0, -1.0) if both_child_signs else (1.0,):
            jc = sign * jc0 / np.linalg.norm(jc0)
            if parent.ground:
                # Tilt of the axis from gravity: f·j_c = −g·j_n on average.
                cos_b = float(
                    np.clip(-np.mean(child.force @ jc) / np.linalg.norm(gravity_n), -1, 1)
                )
                for guess in axis_parent_guesses:
                    h = guess - (guess @ g_hat) * g_hat
                    if np.linalg.norm(h) < 1e-6:
                        h = perpendicular_basis(g_hat)[0]
                    h /= np.linalg.norm(h)
                    starts.append((cos_b * g_hat + np.sqrt(1 - cos_b**2) * h, jc))
            else:
                for jp0 in axis_parent_guesses:
                    starts.append((jp0 / np.linalg.norm(jp0), jc))
    return starts


def _best_start(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    dt: float,
    starts: list[tuple[FloatArray, FloatArray]],
    u0: FloatArray,
    axis_priors: tuple[FloatArray | None, FloatArray | None],
    hold_parent_heading: tuple[FloatArray, FloatArray] | None,
) -> tuple[_Problem, FloatArray]:
    """Rank the starts by their cost with closed-form φ_w on :data:`START_SAMPLES`
    samples, fit the best :data:`N_REFINED_STARTS` briefly and keep the cheapest.

    Parameters
    ----------
    parent, child
        The two sides.
    windows
        Clean (start, stop) sample ranges.
    dt
        Sample interval, s.
    starts
        ``(j_p, j_c)`` starting axes (:func:`_start_axes`).
    u0
        Starting u, m: shape (3,) (child) for the ground, else (6,) (parent, child).
    axis_priors, hold_parent_heading
        As :func:`fit_revolute` (the parent's are dropped for the ground).

    Returns
    -------
    problem, x
        The best start's problem and its parameters.
    """
    idx_s, win_s = _subsample(windows, START_SAMPLES)
    n_u = 3 if parent.ground else 6
    ranked: list[tuple[float, _Problem, FloatArray]] = []
    for jp0, jc0 in starts:
        problem = _Problem(
            parent,
            child,
            windows,
            idx_s,
            win_s,
            dt,
            0.02,
            0.3,
            _Chart(jp0),
            _Chart(jc0),
            (None if parent.ground else axis_priors[0], axis_priors[1]),
            None if parent.ground else hold_parent_heading,
        )
        x0 = np.concatenate([np.zeros(4), np.zeros(len(windows)), u0, np.zeros(2 * n_u)])
        x0[4 : 4 + len(windows)] = _phi0_start(problem, x0)
        ranked.append((_cost(problem, x0), problem, x0))
    ranked.sort(key=lambda item: item[0])
    best: tuple[float, _Problem, FloatArray] | None = None
    for _, problem, x0 in ranked[:N_REFINED_STARTS]:
        x = _fit(problem, x0, max_nfev=20)
        cost = _cost(problem, x)
        if best is None or cost < best[0]:
            best = (cost, problem, x)
    assert best is not None
    return best[1], best[2]


def _refine(problem: _Problem, x: FloatArray, windows: list[tuple[int, int]]) -> FloatArray:
    """The full fit from the best start: to convergence, whitened by its residuals,
    then on :data:`MAX_SAMPLES` samples and whitened again.

    Parameters
    ----------
    problem
        The best start's problem; its charts, noise σ (rad/s, m/s²) and samples are
        updated in place.
    x
        Its parameters.
    windows
        Clean (start, stop) sample ranges.

    Returns
    -------
    x
        The final parameters (recentred: zero chart angles).
    """
    x = _recentre(problem, x)
    x = _fit(problem, x)
    # Whitening from the residuals, then the final fit on more samples.
    parts = problem.parts(x)
    problem.sigma_gyro = max(_robust_rms(parts["gyro"]) * problem.sigma_gyro, 1e-5)
    problem.sigma_accel = max(_robust_rms(parts["accel"]) * problem.sigma_accel, 1e-4)
    idx, win = _subsample(windows, MAX_SAMPLES)
    problem.idx, problem.win = idx, win
    x = _recentre(problem, x)
    x = _fit(problem, x)
    x = _recentre(problem, x)
    parts = problem.parts(x)
    problem.sigma_gyro = max(_robust_rms(parts["gyro"]) * problem.sigma_gyro, 1e-5)
    problem.sigma_accel = max(_robust_rms(parts["accel"]) * problem.sigma_accel, 1e-4)
    x = _fit(problem, x)
    return _recentre(problem, x)


def _vector_covariance(
    problem: _Problem, x: FloatArray
) -> tuple[FloatArray, FloatArray, float, dict[str, FloatArray]]:
    """The vector fit's parameter covariance at x: the robust Gauss-Newton information's
    pseudo-inverse, inflated by the accelerometer residuals' autocorrelation.

    Parameters
    ----------
    problem, x
        The refined fit (:func:`_refine`).

    Returns
    -------
    r_final
        The whitened residuals at x.
    cov_all
        Shape (P, P), covariance of x (chart angles rad², u m², ...).
    factor
        The variance inflation (≥ 1).
    parts
        The residuals by kind (:meth:`_Problem.parts`).
    """
    r_final = problem.fun(x)
    info, _ = _weighted_normal(r_final, problem.jac(x))
    parts = problem.parts(x)
    factor = _correlation_factor(parts["accel"], 3)
    cov_all = np.asarray(np.linalg.pinv(info, rcond=1e-14) * factor, dtype=np.float64)
    return r_final, cov_all, factor, parts


def _seel_vectors(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    u: tuple[FloatArray, FloatArray],
    axes: tuple[FloatArray, FloatArray],
    gravity_norm: float,
    prior: VectorPrior,
) -> tuple[_NormFit, FloatArray, FloatArray]:
    """u refined with Seel's norm constraint (no integrated rotation), from the vector
    fit's u; then moved along the axis to Seel's point.

    Parameters
    ----------
    parent, child
        The two sides.
    windows
        Clean (start, stop) sample ranges.
    u
        The vector fit's (u_parent, u_child), m, shape (3,) each (u_parent unused for
        the ground).
    axes
        The unit axes (j_p, j_c), shape (3,) each, the bodies' frames.
    gravity_norm
        |g|, m/s².
    prior
        The prior of u (:class:`VectorPrior`).

    Returns
    -------
    nf
        The norm fit (its covariance and residuals).
    u_parent, u_child
        Shape (3,) each, m (u_parent as given for the ground).
    """
    u_p, u_c = u
    jp, jc = axes
    nf = _norm_fit(parent, child, windows, None if parent.ground else u_p, u_c, gravity_norm, prior)
    u_c = nf.u_child
    if parent.ground:
        u_c = u_c - (u_c @ jc) * jc
    else:
        assert nf.u_parent is not None
        shift = 0.5 * (nf.u_parent @ jp + u_c @ jc)
        u_p = nf.u_parent - shift * jp
        u_c = u_c - shift * jc
    return nf, u_p, u_c


def _blocks(
    cov_all: FloatArray,
    nf: _NormFit,
    n_w: int,
    axes: tuple[FloatArray, FloatArray],
    ground: bool,
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """The covariance blocks of the axes (from the vector fit, rad², 2 × 2 tangent
    plane) and of u (from the norm fit, m², 3 × 3 with the along-axis gauge removed),
    and their information's singular values, ascending.

    Parameters
    ----------
    cov_all
        Shape (P, P), the vector fit's covariance (:func:`_vector_covariance`).
    nf
        The norm fit (:func:`_seel_vectors`).
    n_w
        Number of windows (φ_w parameters).
    axes
        The unit axes (j_p, j_c), shape (3,) each.
    ground
        A joint to the ground (no u_parent).

    Returns
    -------
    cov, sv
        Keyed by ``"axis_parent"``, ``"axis_child"``, ``"u_parent"`` (not for the
        ground), ``"u_child"``.
    """
    jp, jc = axes
    cols = {"axis_parent": slice(0, 2), "axis_child": slice(2, 4)}
    base = 4 + n_w
    if ground:
        cols["u_child"] = slice(base, base + 3)
    else:
        cols["u_parent"] = slice(base, base + 3)
        cols["u_child"] = slice(base + 3, base + 6)
    assert (3 if ground else 6) == cols["u_child"].stop - base
    cov: dict[str, FloatArray] = {}
    sv: dict[str, FloatArray] = {}
    for key, sl in cols.items():
        if key.startswith("u_"):
            j = jp if key == "u_parent" else jc
            proj = np.eye(3) - np.outer(j, j)
            block = proj @ nf.cov[key] @ proj
            # the excitation is the data's (the weak prior, not the guesses); the
            # along-axis direction is the gauge: drop it
            data_block = proj @ nf.cov_data.get(key, nf.cov[key]) @ proj
            vals = np.sort(np.linalg.eigvalsh(data_block))[1:]
        else:
            block = cov_all[sl, sl]
            vals = np.linalg.eigvalsh(block)
        cov[key] = block
        sv[key] = np.sort(1.0 / np.maximum(vals, 1e-300))
    return cov, sv


def _projected_u(
    cov: dict[str, FloatArray], axes: tuple[FloatArray, FloatArray]
) -> dict[str, FloatArray]:
    """u covariances (m², 3 × 3) with the along-axis gauge projected out.

    Parameters
    ----------
    cov
        ``"u_parent"`` (absent for the ground), ``"u_child"`` -> shape (3, 3).
    axes
        The unit axes (j_p, j_c), shape (3,) each, the bodies' frames.
    """
    jp, jc = axes
    out: dict[str, FloatArray] = {}
    for key, block in cov.items():
        j = jp if key == "u_parent" else jc
        proj = np.eye(3) - np.outer(j, j)
        out[key] = proj @ block @ proj
    return out


def _joint_motion(
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    axes: tuple[FloatArray, FloatArray],
    dt: float,
) -> tuple[float, float]:
    """The range of the joint angle integrated over the windows, deg, and the RMS joint
    rate, rad/s (0 without windows).

    Parameters
    ----------
    parent, child
        The two sides (rates, rad/s, body frames).
    windows
        Clean (start, stop) sample ranges.
    axes
        The unit axes (j_p, j_c), shape (3,) each.
    dt
        Sample interval, s.
    """
    jp, jc = axes
    rel = child.omega @ jc - parent.omega @ jp
    mask = np.zeros(rel.size, dtype=bool)
    for s, e in windows:
        mask[s:e] = True
    theta = np.cumsum(np.where(mask, rel, 0.0)) * dt
    angle_range_deg = float(np.degrees(np.ptp(theta[mask]))) if mask.any() else 0.0
    rate_rms_rad_s = float(np.sqrt(np.mean(rel[mask] ** 2))) if mask.any() else 0.0
    return angle_range_deg, rate_rms_rad_s

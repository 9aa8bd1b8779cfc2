"""Whether the motion of a recording can locate the joint vectors u (KF1).

The filter learns u only through the joints' constraints, and a u error δu shows in
them only through the body's rotation: the joint centre's specific force seen from a
unit is f + (Ω̇ + Ω²) u (Ω = [ω×] in the unit frame), so δu moves it by M δu with
M = Ω̇ + Ω². A body that turns slowly (the KUKA trial: 0.1–0.26 rad/s, a few mm/s² of
centripetal acceleration per 10 cm of u) carries almost no information on u, and what
the filter then does to u is driven by the constraints' model errors, which on a real
rig are millimetres and correlated over seconds: on the KUKA trial, with the mechanism
file's u perturbed by other draws of its 25 mm noise, KF1's u ended up to 120 mm from
the model's and 1.4–12 % of the updates lay above their 99 % NIS bound, against at most
89 mm and 0.9 % with the unlocated u held (docs/estimate.md, "u the motion cannot
locate").

:func:`locate_vectors` measures, before the run, how well the motion locates each u:
the Fisher information of the estimated components of u (⊥ a revolute axis, all three
for a spherical joint) from the rotation alone,

    I = Σ_k (M_k E)ᵀ (M_k E) · (Δt / τ) / σ_f²,

with E the basis of the estimated components (unit frame), σ_f the misfit level of a
real rig's joint model (``FilterSettings.vector_locate_misfit_m_s2``, 0.1 m/s², the
level at which ``imucal identify`` warns that its joint model does not hold) and τ the
time over which that misfit stays correlated (``vector_locate_correlation_s``, 1 s: one
independent sample per τ). ω is the rate's moving mean over ±0.1 s and ω̇ that mean's
central difference over ±0.1 s, so that the gyroscope's noise does not read as motion.
The σ of u is that of I's least-informed direction, √λ_max(I⁻¹). A joint whose σ exceeds
``vector_locate_max_sigma_m`` (0.05 m, identify's "not identifiable from this motion":
twice the paper's 25 mm initial error) for any of its units has its u held at the
mechanism's values, with their prior σ, instead of estimated; the others are estimated
as before. On the development trials this gives identify's verdicts (a batch fit of the
same recordings, an independent method): the pendulum's u 0.9–5.8 mm (identify: 0.4–2.8
mm, located), the KUKA's 19 mm to 4.1 m, every joint but q5 above 50 mm (identify: q5
"poorly determined", the other five "not identifiable"); the simulated pendulum's
0.9–1.7 mm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.settings import FilterSettings, UnitInput
from imucal.estimation.state import perpendicular_basis

FloatArray = npt.NDArray[np.float64]

#: Half-width of the moving mean that smooths the rate, and of the central difference
#: of the smoothed rate that gives ω̇, s.
RATE_SMOOTHING_HALF_WIDTH_S = 0.1
#: Samples per chunk of the information sum.
_CHUNK = 1 << 15

__all__ = [
    "RATE_SMOOTHING_HALF_WIDTH_S",
    "VectorLocation",
    "locate_vectors",
    "motion_information",
    "motion_sigma",
    "sigma_from_information",
]


@dataclass(frozen=True)
class VectorLocation:
    """How well the motion locates each u, and the joints whose u are therefore held.

    Attributes
    ----------
    sigma_m
        Joint -> unit -> 1σ of u in its least-informed estimated direction from the
        motion alone (see the module notes), m; ``inf`` when the motion gives none.
    held
        The joints whose u are held at the mechanism's values (any unit's σ above the
        settings' ``vector_locate_max_sigma_m``).
    """

    sigma_m: dict[str, dict[str, float]]
    held: frozenset[str]


def _skew(w: FloatArray) -> FloatArray:
    """[w×] for every row of w, shape (K, 3) -> (K, 3, 3)."""
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def motion_information(
    rate_rad_s: FloatArray, dt_s: float, misfit_m_s2: float, correlation_s: float
) -> FloatArray:
    """The information on a joint vector u that a body's rotation gives, in its frame.

    Parameters
    ----------
    rate_rad_s
        Shape (K, 3), the body's angular rate in some frame of the body, rad/s, at a
        constant sample interval.
    dt_s
        Sample interval, s.
    misfit_m_s2
        σ_f, the level of the constraints' misfit in specific force, m/s².
    correlation_s
        τ, the time over which the misfit stays correlated, s (one independent sample per τ).

    Returns
    -------
    Shape (3, 3), G = Σ_k M_kᵀ M_k Δt / (τ σ_f²) with M = [ω̇×] + [ω×]², 1/m², in the
    rate's frame (in a frame turned by T: T G Tᵀ); zeros for a log shorter than the
    smoothing.
    """
    raw = np.asarray(rate_rad_s, dtype=np.float64)
    half = max(1, round(RATE_SMOOTHING_HALF_WIDTH_S / dt_s))
    width = 2 * half + 1
    # the rate's noise would read as motion (ω² and ω̇ of noise are not zero on average):
    # ω is a centred moving mean over ±half samples, ω̇ its central difference over ±half
    n_mid = raw.shape[0] - 4 * half  # samples with both
    info = np.zeros((3, 3))
    # in chunks, so that a 24-hour log needs no (K, 3, 3) arrays
    for start in range(0, max(n_mid, 0), _CHUNK):
        stop = min(n_mid, start + _CHUNK)
        seg = raw[start : stop + 4 * half]
        csum = np.concatenate([np.zeros((1, 3)), np.cumsum(seg, axis=0)])
        w = (csum[width:] - csum[:-width]) / width
        skew_w = _skew(w[half:-half])
        dw = (w[2 * half :] - w[: -2 * half]) / (2 * half * dt_s)
        m = _skew(dw) + skew_w @ skew_w  # (chunk, 3, 3)
        info += np.einsum("kij,kil->jl", m, m)
    info *= (dt_s / correlation_s) / misfit_m_s2**2
    return info


def sigma_from_information(info: FloatArray, basis: FloatArray) -> float:
    """1σ of u in its least-informed estimated direction, √λ_max((Eᵀ G E)⁻¹), m.

    Parameters
    ----------
    info
        Shape (3, 3), G from :func:`motion_information` (in u's frame), 1/m².
    basis
        Shape (3, d), orthonormal columns E: the estimated directions of u.

    Returns
    -------
    The σ, m; ``inf`` when Eᵀ G E is singular (a direction the motion never moves).
    """
    eig = np.linalg.eigvalsh(basis.T @ info @ basis)
    if eig[0] <= eig[-1] * 1e-12 or eig[0] <= 0.0:
        return math.inf
    return float(math.sqrt(1.0 / eig[0]))


def motion_sigma(
    rate_rad_s: FloatArray,
    basis: FloatArray,
    dt_s: float,
    misfit_m_s2: float,
    correlation_s: float,
) -> float:
    """1σ of a joint vector u in its least-informed direction from a body's rotation:
    :func:`sigma_from_information` of :func:`motion_information` (same parameters;
    ``rate_rad_s`` and ``basis`` in u's frame), m."""
    info = motion_information(rate_rad_s, dt_s, misfit_m_s2, correlation_s)
    return sigma_from_information(info, basis)


def _estimated_basis(axis_unit: FloatArray | None) -> FloatArray:
    """(3, d): the directions of u the filter estimates (⊥ a revolute axis, or all)."""
    if axis_unit is None:
        return np.eye(3)
    return perpendicular_basis(axis_unit)


def locate_vectors(
    vectors: Sequence[tuple[str, str, FloatArray | None, str]],
    inputs: Mapping[str, UnitInput],
    rate_unit_of: Mapping[str, str],
    dt_s: float,
    settings: FilterSettings,
) -> VectorLocation:
    """How well the motion locates each u, and which joints' u KF1 therefore holds.

    Parameters
    ----------
    vectors
        Per u: (joint, unit, revolute axis in the unit frame or ``None``, joint type),
        as the model lays them out.
    inputs
        Unit -> data; each unit's rate comes from ``rate_unit_of[unit]``'s gyroscope
        (rad/s), turned into the unit's frame through both units' alignments A_1n.
    rate_unit_of
        Unit -> the unit whose gyroscope gives its body's rate.
    dt_s
        The median sample interval, s.
    settings
        ``estimate_vectors``, ``hold_unlocated_vectors`` and the ``vector_locate_*`` levels.

    Returns
    -------
    The σ of every u from the motion (none for KF2, which holds every u); ``held`` is
    empty unless ``hold_unlocated_vectors``. Fixed joints have no estimated u and are
    left out.

    Raises
    ------
    EstimationError
        A misfit level or correlation time that is not positive (named).
    """
    if not settings.estimate_vectors:
        return VectorLocation({}, frozenset())  # KF2 holds every u anyway
    for name in ("vector_locate_misfit_m_s2", "vector_locate_correlation_s"):
        if not getattr(settings, name) > 0.0:
            raise EstimationError(f"filter.{name}: expected a positive number")
    sigma: dict[str, dict[str, float]] = {}
    per_rate_unit: dict[str, FloatArray] = {}  # G once per body, in its rate unit's frame
    for joint, unit, axis_unit, joint_type in vectors:
        if joint_type == "fixed":
            continue
        name = rate_unit_of[unit]
        source = inputs[name]
        assert source.gyro_rad_s is not None
        if name not in per_rate_unit:
            per_rate_unit[name] = motion_information(
                np.asarray(source.gyro_rad_s, dtype=np.float64),
                dt_s,
                settings.vector_locate_misfit_m_s2,
                settings.vector_locate_correlation_s,
            )
        # the source unit's frame -> body frame (A_1n of the source) -> this unit's frame
        turn = inputs[unit].alignment.T @ source.alignment
        info = turn @ per_rate_unit[name] @ turn.T
        sigma.setdefault(joint, {})[unit] = sigma_from_information(
            info, _estimated_basis(axis_unit)
        )
    held: frozenset[str] = frozenset()
    if settings.hold_unlocated_vectors:
        limit = settings.vector_locate_max_sigma_m
        held = frozenset(j for j, per in sigma.items() if max(per.values()) > limit)
    return VectorLocation(sigma, held)

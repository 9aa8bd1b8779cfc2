"""The joint vectors u at the start: their prior σ, the ones held, and what is said of them.

Moved out of :mod:`imucal.estimation.model` (which re-exports the public names): the
per-vector prior σ from ``imucal identify`` (:func:`vector_prior_sigmas`), the joints
held at the sketch's guesses (:func:`guess_held_joints`) or because the motion cannot
locate them (the start entry and notes of :mod:`imucal.estimation.vector_location`),
the plausible range of u, the vectors as the layout takes them, and the notes on the
components held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.settings import FilterSettings, UnitInput
from imucal.estimation.state import StateLayout
from imucal.estimation.vector_location import VectorLocation
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]

__all__ = ["MIN_IDENTIFIED_VECTOR_SIGMA_M", "guess_held_joints", "vector_prior_sigmas"]


def _vector_range(layout: StateLayout, sigmas: FloatArray, settings: FilterSettings) -> float:
    """The plausible-range bound of u, m: one for all (the compiled loop takes one), from
    the widest initial σ of the estimated vectors; 0 (unbounded) for KF2."""
    estimated = [spec.estimated_dims > 0 for spec in layout.vectors]
    if not (settings.estimate_vectors and any(estimated)):
        return 0.0
    return settings.vector_range_sigmas * float(np.max(sigmas[estimated]))


#: Smallest per-vector initial σ taken from ``imucal identify``, m (its own floor of
#: ``filter.sigma_vector_initial_m``): the information σ of a batch fit is a lower bound
#: on real data.
MIN_IDENTIFIED_VECTOR_SIGMA_M = 1e-3


def vector_prior_sigmas(
    mechanism: Mechanism, layout: StateLayout, settings: FilterSettings
) -> tuple[FloatArray, list[str]]:
    """The initial 1σ of each u, m, and where it came from.

    With ``settings.vector_sigmas_from_identify`` (the default) and a mechanism file
    written by ``imucal identify`` (its ``identify:`` mapping), a vector of a joint that
    identify identified (``identified: true``) with a ``vector_sigmas_m`` entry for its
    unit (per unit-frame axis, the along-axis part excluded) starts with
    ``σ = sqrt(Σ σ_i² / d)``, d the number of estimated components (2 ⊥ a revolute
    axis, 3 spherical): isotropic in the estimated directions with identify's total
    variance, at least :data:`MIN_IDENTIFIED_VECTOR_SIGMA_M`. Every other vector (a
    hand-written file, a joint identify did not identify, KF2) takes
    ``sigma_vector_initial_m``.

    Parameters
    ----------
    mechanism
        The mechanism; ``mechanism.identify`` the raw ``identify:`` section or ``{}``.
    layout
        State layout (its vectors, in order).
    settings
        Filter options.

    Returns
    -------
    sigmas, sources
        Shape (nv,) σ per vector, m; per vector ``"identify"`` or
        ``"filter.sigma_vector_initial_m"``.

    Raises
    ------
    EstimationError
        A malformed ``identify.joints.<joint>.vector_sigmas_m.<unit>`` entry (named).
    """
    fallback = "filter.sigma_vector_initial_m"
    sigmas = np.full(len(layout.vectors), settings.sigma_vector_initial_m, dtype=np.float64)
    sources = [fallback] * len(layout.vectors)
    joints = mechanism.identify.get("joints") if mechanism.identify else None
    if not (settings.vector_sigmas_from_identify and settings.estimate_vectors) or not (
        isinstance(joints, dict)
    ):
        return sigmas, sources
    where = f"{mechanism.source}: " if mechanism.source is not None else ""
    held = guess_held_joints(mechanism, settings)
    for i, spec in enumerate(layout.vectors):
        entry = joints.get(spec.joint)
        at_guess = spec.joint in held
        if (spec.estimated_dims == 0 and not at_guess) or not isinstance(entry, dict):
            continue
        per_unit = entry.get("vector_sigmas_m")
        if entry.get("identified") is not True or not isinstance(per_unit, dict):
            continue
        if spec.unit not in per_unit:
            continue
        raw = per_unit[spec.unit]
        try:
            values = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            values = np.zeros(0)
        if values.shape != (3,) or not np.all(np.isfinite(values) & (values >= 0)):
            raise EstimationError(
                f"{where}identify.joints.{spec.joint}.vector_sigmas_m.{spec.unit}: expected "
                f"three finite non-negative numbers (m), got {raw!r}"
            )
        # a held u at the guess: identify's σ over the components it gives (⊥ the axis)
        dims = spec.estimated_dims or (2 if spec.axis_unit is not None else 3)
        total = float(np.sum(values**2)) / dims
        sigmas[i] = max(math.sqrt(total), MIN_IDENTIFIED_VECTOR_SIGMA_M)
        sources[i] = "identify, held at the sketch's guess" if at_guess else "identify"
    return sigmas, sources


def guess_held_joints(mechanism: Mechanism, settings: FilterSettings) -> frozenset[str]:
    """The joints whose vectors the filter holds at the sketch's guesses.

    A joint that ``imucal identify`` marks ``vectors_at_guesses: true`` (with
    ``vectors_identified: false``: the motion could not locate its u, written at the
    sketch's guesses with their σ), when ``settings.hold_vectors_at_guesses`` and KF1.

    Parameters
    ----------
    mechanism
        The mechanism; ``mechanism.identify`` the raw ``identify:`` section or ``{}``.
    settings
        Filter options.

    Returns
    -------
    The joint names (empty for a hand-written file).
    """
    joints = mechanism.identify.get("joints") if mechanism.identify else None
    if not (settings.hold_vectors_at_guesses and settings.estimate_vectors) or not (
        isinstance(joints, dict)
    ):
        return frozenset()
    return frozenset(
        name
        for name, entry in joints.items()
        if name in mechanism.joints
        and mechanism.joints[name].type != "fixed"
        and isinstance(entry, dict)
        and entry.get("vectors_at_guesses") is True
        and entry.get("vectors_identified") is False
    )


def _location_entry(
    location: VectorLocation, unlocated: frozenset[str], settings: FilterSettings
) -> dict[str, Any]:
    """``start.vector_location``: how well the motion locates each u (m; ``null``: not at
    all), the joints held for it and the levels of the test."""
    return {
        "sigma_m": {
            joint: {unit: (s if math.isfinite(s) else None) for unit, s in per.items()}
            for joint, per in location.sigma_m.items()
        },
        "held": sorted(unlocated),
        "max_sigma_m": settings.vector_locate_max_sigma_m,
        "misfit_m_s2": settings.vector_locate_misfit_m_s2,
        "correlation_s": settings.vector_locate_correlation_s,
        "how": "the Fisher information of u from the bodies' rotation alone "
        "(imucal.estimation.vector_location); a joint whose u one of its units locates "
        "to worse than max_sigma_m is held at the mechanism's values",
    }


def _unlocated_notes(
    location: VectorLocation, unlocated: frozenset[str], settings: FilterSettings
) -> list[str]:
    """Notes on the joints whose u are held because the motion cannot locate them."""
    notes = []
    for name in sorted(unlocated):
        worst = max(location.sigma_m[name].values())
        located = "not at all" if not math.isfinite(worst) else f"to {1e3 * worst:.0f} mm"
        notes.append(
            f"joint {name}: the motion locates its vectors u {located} (1 sigma, above "
            f"{1e3 * settings.vector_locate_max_sigma_m:.0f} mm), so they are held at the "
            "mechanism's values with their prior sigma instead of estimated (estimating "
            "them would let only the constraints' model errors move them); "
            "--estimate-unlocated-vectors estimates them"
        )
    return notes


def _guess_held_notes(mechanism: Mechanism, settings: FilterSettings) -> list[str]:
    """Notes on the vectors held at the sketch's guesses (:func:`guess_held_joints`)."""
    return [
        f"joint {name}: identify could not locate its vectors u from the motion, so they "
        "are held at the sketch's guesses with identify's sigma instead of estimated "
        "(estimating them would let only the constraints' model errors move them); "
        "--estimate-guessed-vectors estimates them"
        for name in sorted(guess_held_joints(mechanism, settings))
    ]


def _vector_start(
    layout: StateLayout, sigmas: FloatArray, sources: list[str], vector_range_m: float
) -> dict[str, Any]:
    """The start section's entries on u: initial σ and its source per vector, the range."""
    out: dict[str, Any] = {"vector_sigma_m": {}, "vector_sigma_source": {}}
    for i, spec in enumerate(layout.vectors):
        out["vector_sigma_m"].setdefault(spec.joint, {})[spec.unit] = float(sigmas[i])
        out["vector_sigma_source"].setdefault(spec.joint, {})[spec.unit] = sources[i]
    out["vector_range_m"] = vector_range_m if vector_range_m > 0 else None
    return out


def _vector_specs(
    mechanism: Mechanism, inputs: dict[str, UnitInput], att0: FloatArray
) -> list[tuple[str, str, FloatArray | None, str]]:
    """(joint, unit, revolute axis in the unit frame or ``None``, joint type) per vector u."""
    vec_list: list[tuple[str, str, FloatArray | None, str]] = []
    for joint in mechanism.joints.values():
        for side in (joint.parent, joint.child):
            if side == "ground":
                continue
            b = list(mechanism.bodies).index(side)
            for unit in mechanism.bodies[side].units:
                axis_unit = None
                if joint.type == "revolute":
                    assert joint.axis is not None
                    axis_body = att0[b].T @ np.asarray(joint.axis, dtype=np.float64)
                    axis_unit = inputs[unit].alignment.T @ axis_body
                    axis_unit /= np.linalg.norm(axis_unit)
                if unit not in joint.vectors_m:
                    raise EstimationError(f"joint {joint.name} has no vector for unit {unit}")
                vec_list.append((joint.name, unit, axis_unit, joint.type))
    return vec_list


def _held_vector_notes(mechanism: Mechanism, settings: FilterSettings) -> list[str]:
    """Notes on the components of u the filter holds at the mechanism's values."""
    notes: list[str] = []
    for joint in mechanism.joints.values():
        if not settings.estimate_vectors:
            continue
        if joint.type == "revolute":
            notes.append(
                f"joint {joint.name}: the component of u along the axis is not observable "
                "from the joint's constraints; held at the mechanism's values "
                f"(±{settings.sigma_vector_initial_m:g} m) for "
                + ", ".join(
                    u
                    for u in (
                        list(mechanism.bodies.get(joint.parent, _NO_BODY).units)
                        + list(mechanism.bodies[joint.child].units)
                    )
                )
                + "; positions along the axis are relative to these values"
            )
        elif joint.type == "fixed":
            notes.append(
                f"joint {joint.name} (fixed): any point of a rigid connection is a valid joint "
                "point, so its vectors are held at the mechanism's values"
            )
    if not settings.estimate_vectors:
        notes.append("the joint vectors u are held at the mechanism's values (KF2)")
    return notes


@dataclass(frozen=True)
class _NoBody:
    units: tuple[str, ...] = ()


_NO_BODY = _NoBody()

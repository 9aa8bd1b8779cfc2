"""The prior of every joint's vectors u for the fit: the sketch's rough guesses, with the
1σ the user states (``--vector-guess-sigma-m`` or the sketch's
``identify.vector_guess_sigma_m``), or the weak N(0, ``joint.VECTOR_PRIOR_M``²) where the
sketch gives none.

Moved from :mod:`imucal.identify.run`, which still gives ``vector_guess_sigma`` under its
old name.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from imucal.errors import IdentifyError, MechanismError
from imucal.estimation.run import UnitInput
from imucal.identify.joint import VECTOR_PRIOR_M, VectorPrior
from imucal.identify.results import (
    VECTOR_GUESS_SIGMA_KEY,
    VECTOR_GUESS_SIGMA_M,
    IdentifySettings,
)
from imucal.kinematics.mechanism import GROUND, Joint, Mechanism

FloatArray = npt.NDArray[np.float64]


def vector_guess_sigma(mechanism: Mechanism, settings: IdentifySettings) -> float:
    """The 1σ per component of the sketch's u guesses, m: ``settings``'s when given
    (``--vector-guess-sigma-m``), else the sketch's ``identify.vector_guess_sigma_m``,
    else :data:`VECTOR_GUESS_SIGMA_M`.

    Raises
    ------
    MechanismError
        The sketch's key is not a positive finite number of metres (named with the file).
    """
    if settings.vector_guess_sigma_m is not None:
        value = float(settings.vector_guess_sigma_m)
        if not (math.isfinite(value) and value > 0.0):
            raise IdentifyError(f"vector_guess_sigma_m must be > 0 m, got {value!r}")
        return value
    raw = (mechanism.identify or {}).get(VECTOR_GUESS_SIGMA_KEY)
    if raw is None:
        return VECTOR_GUESS_SIGMA_M
    ok = isinstance(raw, (int, float)) and not isinstance(raw, bool)
    if not ok or not (math.isfinite(float(raw)) and 0.0 < float(raw) <= 10.0):
        raise MechanismError(
            f"expected the 1 sigma of the sketch's vector guesses, a number of metres in "
            f"(0, 10], got {raw!r}",
            path=mechanism.source,
            key=f"identify.{VECTOR_GUESS_SIGMA_KEY}",
        )
    return float(raw)


def _vector_priors(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    guess_sigma_m: float,
    notes: list[str],
) -> dict[str, VectorPrior]:
    """Every moving joint's prior of u in its bodies' (first units') frames.

    A body whose u the sketch gives (for any of its units n, each carried to the first
    unit as A_1n u_n + ū_1n with the calibration's alignment and the placement offsets,
    and averaged) has that guess as the mean with ``guess_sigma_m``; the others the weak
    N(0, :data:`VECTOR_PRIOR_M`²).

    Parameters
    ----------
    mechanism
        The sketch.
    units
        Unit -> calibrated data (its alignment, unit frame -> body frame).
    guess_sigma_m
        1σ per component of a guess, m.
    notes
        Appended to (which joints have guesses).
    """
    priors: dict[str, VectorPrior] = {}
    guessed: list[str] = []

    def side(body_name: str, joint: Joint) -> tuple[FloatArray, float, bool]:
        body = mechanism.bodies[body_name]
        carried = [
            units[unit].alignment @ joint.vectors_m[unit] + body.offsets_m[unit]
            for unit in body.units
            if unit in joint.vectors_m
        ]
        if not carried:
            return np.zeros(3), VECTOR_PRIOR_M, False
        # several units' guesses of one body: their mean (σ kept, as they may share errors)
        return np.mean(np.asarray(carried, dtype=float), axis=0), guess_sigma_m, True

    for joint in mechanism.joints.values():
        if joint.type == "fixed":
            continue
        c_mean, c_sigma, c_guess = side(joint.child, joint)
        p_mean, p_sigma, p_guess = np.zeros(3), VECTOR_PRIOR_M, False
        if joint.parent != GROUND:
            p_mean, p_sigma, p_guess = side(joint.parent, joint)
        priors[joint.name] = VectorPrior(p_mean, p_sigma, c_mean, c_sigma, p_guess, c_guess)
        if p_guess or c_guess:
            guessed.append(joint.name)
    if guessed:
        notes.append(
            f"the sketch's vectors u of {', '.join(guessed)} are the mean of their prior, "
            f"1 sigma {guess_sigma_m:g} m per component (identify.{VECTOR_GUESS_SIGMA_KEY} "
            "or --vector-guess-sigma-m); they decide u only where the motion does not"
        )
    return priors

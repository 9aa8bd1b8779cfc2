"""Results of the noise fit: term estimates, Gauss-Markov, graphical readings, adequacy."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from imucal.noise.terms import (
    FLICKER_FACTOR,
    GM_PEAK_RATIO,
    GM_PEAK_TAU_RATIO,
    gauss_markov_avar_discrete,
    ieee_shape,
)

FloatArray = npt.NDArray[np.float64]


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TermEstimate:
    """One IEEE-952 coefficient.

    Attributes
    ----------
    name
        Term name (see ``IEEE_TERMS``).
    value
        Coefficient (units in the module docstring), or ``None`` when absent.
    sigma
        Its 1σ uncertainty, or ``None``.
    reason
        Why the term is absent (``None`` when present).
    """

    name: str
    value: float | None
    sigma: float | None = None
    reason: str | None = None


@dataclass(frozen=True)
class GaussMarkovEstimate:
    """Gauss-Markov bias fitted jointly with the other terms.

    Attributes
    ----------
    sigma, sigma_sigma
        Stationary σ and its 1σ uncertainty, unit (``None`` when absent).
    tau_c, tau_c_sigma
        Correlation time and its 1σ uncertainty, s.
    reason
        Why it is absent (``None`` when present).
    """

    sigma: float | None
    sigma_sigma: float | None = None
    tau_c: float | None = None
    tau_c_sigma: float | None = None
    reason: str | None = None

    @property
    def beta(self) -> float | None:
        """1/τc, 1/s."""
        return None if self.tau_c is None else 1.0 / self.tau_c


@dataclass(frozen=True)
class TangentReadings:
    """Classic graphical readings of the Allan deviation curve (diagnostics only).

    Attributes
    ----------
    white_noise_density
        N: the slope −½ line tangent to the curve from below, read at τ = 1 s.
    white_noise_tau_s
        τ where that line touches the curve, s.
    bias_instability
        B = minimum deviation / 0.664.
    bias_instability_tau_s
        τ of the minimum, s.
    random_walk
        K: the slope +½ line tangent to the curve from below, read at τ = 3 s.
    random_walk_tau_s
        τ where it touches, s.
    gauss_markov_sigma, gauss_markov_tau_c
        The shortcut σ = min/0.6174, τc = τmin/1.8926 (biased when white noise and
        random walk shape the minimum; reported for comparison only).
    """

    white_noise_density: float
    white_noise_tau_s: float
    bias_instability: float
    bias_instability_tau_s: float
    random_walk: float
    random_walk_tau_s: float
    gauss_markov_sigma: float
    gauss_markov_tau_c: float


@dataclass(frozen=True)
class Adequacy:
    """How well the fitted model describes the measured curve.

    Attributes
    ----------
    chi2_per_dof
        χ²/dof of the bias-corrected log misfit (1 for a model that explains the curve
        to its scatter; neighbouring octave points are correlated, so values up to a few
        are still consistent).
    inside_1sigma, inside_3sigma
        Fractions of the taus where the model lies inside the curve's 68.3 % and 99.73 %
        intervals (about 0.68 and 1.0 for an exact model).
    within_10_percent
        Fraction of the taus where the model's deviation is within 10 % of the curve.
    failing_tau_s
        Taus where the model lies outside the 3σ interval, s.
    adequate
        At most ``ADEQUACY_FAIL_FRACTION`` of the taus fail.
    within_10_percent_expected
        The fraction of the taus where an exactly right model would be within 10 % of
        the curve, on average, given the estimates' degrees of freedom (each AVAR̂·ν/AVAR
        is χ²_ν): what ``within_10_percent`` can be compared with. On a 3-hour record
        with octave taus it is about 0.85: the last octaves scatter by more than 10 %.
    """

    chi2_per_dof: float
    inside_1sigma: float
    inside_3sigma: float
    within_10_percent: float
    failing_tau_s: tuple[float, ...]
    adequate: bool
    within_10_percent_expected: float = float("nan")


@dataclass(frozen=True)
class NoiseFit:
    """Noise terms of one axis.

    Attributes
    ----------
    terms
        IEEE term name -> estimate.
    gauss_markov
        The Gauss-Markov estimate.
    tangent
        Graphical readings (diagnostics).
    dt_s
        Sampling interval τ0 used by the discrete Gauss-Markov AVAR, s.
    chi2, dof
        Misfit of the final model and its degrees of freedom.
    notes
        Human-readable remarks (e.g. why a term was dropped).
    adequacy
        How well the model describes the curve (:class:`Adequacy`).
    more_gauss_markov
        Further Gauss-Markov processes (longer τc) beyond ``gauss_markov``.
    bounds
        Absent IEEE term -> the largest coefficient the curve allows: the value at which
        the term alone would exceed the curve's 3σ upper bound at some tau.
    """

    terms: dict[str, TermEstimate]
    gauss_markov: GaussMarkovEstimate
    tangent: TangentReadings
    dt_s: float
    chi2: float
    dof: int
    notes: tuple[str, ...] = field(default=())
    adequacy: Adequacy | None = None
    more_gauss_markov: tuple[GaussMarkovEstimate, ...] = field(default=())
    bounds: dict[str, float] = field(default_factory=dict)

    @property
    def all_gauss_markov(self) -> tuple[GaussMarkovEstimate, ...]:
        """Every Gauss-Markov process present (the main one first)."""
        main = () if self.gauss_markov.sigma is None else (self.gauss_markov,)
        return main + tuple(g for g in self.more_gauss_markov if g.sigma is not None)

    def term_avar(self, tau_s: FloatArray) -> dict[str, FloatArray]:
        """AVAR of each present term at ``tau_s``, unit² (same shape)."""
        tau = np.asarray(tau_s, dtype=np.float64)
        out: dict[str, FloatArray] = {}
        for name, term in self.terms.items():
            if term.value is not None:
                out[name] = term.value**2 * ieee_shape(name, tau)
        total = np.zeros_like(tau)
        for gm in self.all_gauss_markov:
            if gm.sigma is not None and gm.tau_c is not None:
                total = total + gauss_markov_avar_discrete(tau, gm.sigma, gm.tau_c, self.dt_s)
        if self.all_gauss_markov:
            out["gauss_markov"] = total  # all Gauss-Markov processes together
        return out

    def model_avar(self, tau_s: FloatArray) -> FloatArray:
        """AVAR of the whole fitted model at ``tau_s``, unit²."""
        tau = np.asarray(tau_s, dtype=np.float64)
        total = np.zeros_like(tau)
        for values in self.term_avar(tau).values():
            total = total + values
        return total


def tangent_readings(tau_s: FloatArray, adev: FloatArray) -> TangentReadings:
    """Graphical readings of one axis' Allan deviation (shapes (T,)), see the class."""
    white = adev * np.sqrt(tau_s)  # slope −½ line through each point, value at τ = 1
    walk = adev * np.sqrt(3.0 / tau_s)  # slope +½ line, value at τ = 3
    i_n, i_k, i_b = int(np.argmin(white)), int(np.argmin(walk)), int(np.argmin(adev))
    return TangentReadings(
        white_noise_density=float(white[i_n]),
        white_noise_tau_s=float(tau_s[i_n]),
        bias_instability=float(adev[i_b] / math.sqrt(FLICKER_FACTOR)),
        bias_instability_tau_s=float(tau_s[i_b]),
        random_walk=float(walk[i_k]),
        random_walk_tau_s=float(tau_s[i_k]),
        gauss_markov_sigma=float(adev[i_b] / GM_PEAK_RATIO),
        gauss_markov_tau_c=float(tau_s[i_b] / GM_PEAK_TAU_RATIO),
    )

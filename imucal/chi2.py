"""χ² quantiles without importing :mod:`scipy.stats`.

``scipy.stats`` costs about 1.7 s of CPU to import (it loads scipy.spatial, optimize,
interpolate and every distribution), more than the whole filter of a short
``imucal estimate`` run. Its ``chi2.ppf`` is ``2·gammaincinv(df/2, q)`` (``scipy.special``,
a fraction of that import); :func:`ppf` computes the same expression, so the numbers are
identical. ``from imucal import chi2`` then ``chi2.ppf(q, df)`` reads like the scipy call.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import numpy.typing as npt
from scipy.special import gammaincinv

FloatArray = npt.NDArray[np.float64]


@overload
def ppf(q: float, df: float) -> float: ...
@overload
def ppf(q: float | FloatArray, df: FloatArray) -> FloatArray: ...
@overload
def ppf(q: FloatArray, df: float | FloatArray) -> FloatArray: ...


def ppf(q: float | FloatArray, df: float | FloatArray) -> float | FloatArray:
    """Quantile of the χ² distribution with ``df`` degrees of freedom at probability ``q``.

    Parameters
    ----------
    q
        Probability, 0 to 1; scalar or array (broadcast with ``df``).
    df
        Degrees of freedom, > 0; non-positive values give NaN, as scipy does.

    Returns
    -------
    float or ndarray
        A float when both arguments are scalars, else an array of their broadcast shape.
    """
    dof = np.asarray(df, dtype=np.float64)
    prob = np.asarray(q, dtype=np.float64)
    value = 2.0 * gammaincinv(np.where(dof > 0, dof, np.nan) / 2.0, prob)
    if value.ndim == 0:
        return float(value)
    return np.asarray(value, dtype=np.float64)

"""Per-pose helpers of the calibration: pose means, rough gravity directions from raw
means, and the derivative of the calibrated directions with respect to the fit's
parameters."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit, calibrated_directions
from imucal.calibration.static import StaticInterval

FloatArray = npt.NDArray[np.float64]


def _pose_means(values: FloatArray, intervals: list[StaticInterval]) -> FloatArray:
    return np.array([values[i.slice].mean(axis=0) for i in intervals])


def _direction_jacobian(fit: AccelFit, means: FloatArray) -> FloatArray:
    """d(direction)/d(parameters) per pose by central differences, shape (P, 3, 9)."""
    p = fit.parameters
    jac = np.empty((means.shape[0], 3, p.size))
    for j in range(p.size):
        step = 1e-6 * max(abs(p[j]), 1e-3)
        hi, lo = p.copy(), p.copy()
        hi[j] += step
        lo[j] -= step
        jac[:, :, j] = (calibrated_directions(hi, means) - calibrated_directions(lo, means)) / (
            2.0 * step
        )
    return jac


def _centred_directions(means: FloatArray) -> FloatArray:
    """Rough gravity directions from raw pose means: centred by the mid-range, scaled."""
    centre = 0.5 * (means.max(axis=0) + means.min(axis=0))
    span = 0.5 * (means.max(axis=0) - means.min(axis=0))
    span = np.where(span > 0, span, 1.0)
    d = (means - centre) / span
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    out: FloatArray = d / np.where(norm > 0, norm, 1.0)
    return out

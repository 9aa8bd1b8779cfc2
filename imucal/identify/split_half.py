"""The split-half check of a revolute joint's fit: the same fit on the two halves of the
stretch, whose axes and u must agree when the motion determines them.

Moved from :mod:`imucal.identify.run`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.identify.joint import JointFit, Side, VectorPrior, fit_revolute

FloatArray = npt.NDArray[np.float64]


#: Shortest half (samples) that the split-half check fits.
SPLIT_MIN_SAMPLES = 20


@dataclass(frozen=True)
class _SplitHalf:
    """The split-half check of one revolute joint (:func:`_split_half_axes`).

    Attributes
    ----------
    axis_deg
        Angle between the halves' axes in the parent's and in the child's frame, deg.
    vector_diff_m
        ``"u_parent"``/``"u_child"`` -> shape (3,), the halves' u difference across the
        axis, m, body frame.
    """

    axis_deg: tuple[float, float]
    vector_diff_m: dict[str, FloatArray]


def _split_half_axes(
    fit: JointFit,
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    rate_hz: float,
    gravity_n: FloatArray,
    priors: tuple[FloatArray | None, FloatArray | None],
    hold: tuple[FloatArray, FloatArray] | None = None,
    vector_prior: VectorPrior | None = None,
) -> _SplitHalf | None:
    """The axes and u fitted on the first and on the second half of the windows: the
    angle between the halves' axes in the parent's and in the child's frame, deg, and
    their u difference across the axis. With a single window (a recording shorter than
    two windows) its two halves are fitted instead; ``None`` when they would be shorter
    than :data:`SPLIT_MIN_SAMPLES`.

    An empirical check of the axis 1σ: the halves see different motion, so model errors
    that the information matrix of the whole fit cannot reveal (a u the motion does not
    determine, an axis direction excited only through them) make them disagree. Each
    half starts from the whole fit's axes and u.
    """
    if not windows or fit.axis_parent is None or fit.axis_child is None:
        return None
    if len(windows) >= 2:
        half = len(windows) // 2
        halves = (windows[:half], windows[half:])
    else:  # one window (a short recording): its two halves
        s0, e0 = windows[0]
        mid = (s0 + e0) // 2
        if mid - s0 < SPLIT_MIN_SAMPLES:
            return None
        halves = ([(s0, mid)], [(mid, e0)])
    axes: list[tuple[FloatArray, FloatArray]] = []
    vectors: list[tuple[FloatArray | None, FloatArray]] = []
    for part in halves:
        f = fit_revolute(
            parent,
            child,
            part,
            rate_hz,
            axis_parent_guesses=[fit.axis_parent],
            axis_child_guesses=[fit.axis_child],
            u_parent0=fit.u_parent,
            u_child0=fit.u_child,
            gravity_n=gravity_n,
            axis_priors=priors,
            hold_parent_heading=hold,
            vector_prior=vector_prior,
            # with the heading held, the halves keep the whole fit's branch
            both_child_signs=hold is None,
        )
        assert f.axis_parent is not None and f.axis_child is not None
        axes.append((f.axis_parent, f.axis_child))
        vectors.append((f.u_parent, f.u_child))

    def angle(a: FloatArray, b: FloatArray) -> float:  # sign-free
        return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))

    def across(d: FloatArray, j: FloatArray) -> FloatArray:
        return np.asarray(d - (d @ j) * j)

    du: dict[str, FloatArray] = {"u_child": across(vectors[0][1] - vectors[1][1], fit.axis_child)}
    up0, up1 = vectors[0][0], vectors[1][0]
    if up0 is not None and up1 is not None:
        du["u_parent"] = across(up0 - up1, fit.axis_parent)
    return _SplitHalf((angle(axes[0][0], axes[1][0]), angle(axes[0][1], axes[1][1])), du)

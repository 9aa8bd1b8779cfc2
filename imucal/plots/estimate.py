"""Figures of ``imucal estimate``, after the paper's Figs. 7-12 (matplotlib Figure API).

Every function takes results keyed by a label (``"KF1"``, ``"KF2"``) so that one figure
can show both filters of ``--compare``:

- :func:`joint_angles_figure` (Fig. 7): joint angles against the reference, deg;
- :func:`position_error_figure` (Fig. 8): norm of the position error per unit, mm;
- :func:`velocity_error_figure` (Fig. 9): norm of the velocity error per unit, mm/s;
- :func:`angle_error_figure` (Fig. 10): orientation error of each body about its joint
  axis, deg;
- :func:`vector_error_figure` (Fig. 11): sum of the absolute u-vector error components
  over time (needs the true vectors);
- :func:`vector_estimates_figure`: the u estimates over time with their final 1σ (when
  the true vectors are unknown);
- :func:`bias_figure` (Fig. 12): accelerometer and gyroscope bias estimates;
- :func:`nis_figure`: the filter's consistency, NIS per degree of freedom over time.

:func:`run_figures` makes every figure that applies to evaluated runs (as ``imucal
estimate --plot`` and ``imucal pipeline`` draw them); :func:`save_figure` writes a PNG
atomically.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from imucal.estimation.evaluation import RunEvaluation
from imucal.estimation.reference import ReferenceComparison, VectorErrors
from imucal.estimation.run import EstimateResult
from imucal.kinematics.mechanism import Mechanism
from imucal.plots.style import legend_outside
from imucal.plots.style import save_figure as save_figure

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
AXES = ("x", "y", "z")


def _panel(ax: Axes, ylabel: str, *, small: bool = False, **legend: Any) -> None:
    """Label a panel's y axis, draw its grid and put its legend beside it."""
    ax.set_ylabel(ylabel, fontsize="small" if small else None)
    ax.grid(alpha=0.3)
    legend_outside(ax, **legend)


def _t_s(t_ns: IntArray, t0_ns: int) -> FloatArray:
    out: FloatArray = (np.asarray(t_ns) - t0_ns).astype(np.float64) * 1e-9
    return out


def _first(mapping: Mapping[str, ReferenceComparison]) -> ReferenceComparison:
    return next(iter(mapping.values()))


#: Length of the zoomed windows of the joint-angle figure, s.
ZOOM_S = 10.0
#: A joint "moves" once its reference leaves its initial angle by more than this, rad.
MOVE_THRESHOLD_RAD = float(np.radians(0.5))


def _zoom_windows(t: FloatArray, ref: FloatArray | None) -> list[tuple[float, float]]:
    """The first seconds after the motion starts and the last seconds of the run, s."""
    span = float(t[-1] - t[0])
    length = min(ZOOM_S, span / 3.0) if span > 0 else 1.0
    start = float(t[0])
    if ref is not None and ref.size:
        moved = np.flatnonzero(np.abs(ref - ref[0]) > MOVE_THRESHOLD_RAD)
        if moved.size:
            start = max(float(t[0]), float(t[moved[0]]) - 0.2 * length)
    return [(start, min(start + length, float(t[-1]))), (float(t[-1]) - length, float(t[-1]))]


def joint_angles_figure(
    results: Mapping[str, EstimateResult], comparisons: Mapping[str, ReferenceComparison]
) -> Figure:
    """Per joint: the angle error over the whole run, and zooms on its start and end (deg).

    With a reference, each joint has a full-width panel of θ_est − θ_ref (deg) over the
    whole run, and below it the estimated and the reference angle over the first
    :data:`ZOOM_S` seconds after the joint starts moving and over the last ones, where a
    start-up transient or a drift shows (the whole run at 100 Hz would draw as a solid
    band). Without a reference, the estimated angles over the whole run.

    Parameters
    ----------
    results
        Label -> result.
    comparisons
        Label -> comparison with the reference (may be empty).
    """
    first = next(iter(results.values()))
    joints = list(first.joint_angles_rad) or ["(none)"]
    t0 = int(first.t_ns[0])
    if not comparisons:
        fig = Figure(figsize=(11, 2.8 * len(joints) + 0.6), layout="constrained")
        axes = fig.subplots(len(joints), 1, sharex=True, squeeze=False)[:, 0]
        for ax, joint in zip(axes, joints, strict=True):
            for label, res in results.items():
                if joint in res.joint_angles_rad:
                    angle = np.degrees(res.joint_angles_rad[joint])
                    ax.plot(_t_s(res.t_ns, t0), angle, lw=0.8, label=label)
            _panel(ax, f"{joint} angle [deg]")
        axes[-1].set_xlabel("time [s]")
        fig.suptitle("Joint angles (Fig. 7; no reference to compare with)")
        return fig
    cmp0 = _first(comparisons)
    fig = Figure(figsize=(11, 4.6 * len(joints) + 0.6), layout="constrained")
    grid = fig.add_gridspec(2 * len(joints), 2)
    t_ref = _t_s(cmp0.t_ns, t0)
    for k, joint in enumerate(joints):
        ref = cmp0.reference.joint_angles_rad.get(joint)
        top = fig.add_subplot(grid[2 * k, :])
        for label, cmp in comparisons.items():
            err = cmp.angle_error_rad.get(joint)
            if err is not None:
                top.plot(_t_s(cmp.t_ns, t0), np.degrees(err), lw=0.6, label=f"{label} error")
        top.axhline(0.0, color="k", lw=0.6)
        top.set_ylabel(f"{joint} θ_est − θ_ref [deg]", fontsize="small")
        top.set_xlabel("time [s]")
        top.grid(alpha=0.3)
        legend_outside(top)
        for c, (lo, hi) in enumerate(_zoom_windows(t_ref, ref)):
            ax = fig.add_subplot(grid[2 * k + 1, c])
            if ref is not None:
                inside = (t_ref >= lo) & (t_ref <= hi)
                ax.plot(
                    t_ref[inside], np.degrees(ref[inside]), color="k", lw=1.6, label="reference"
                )
            for label, res in results.items():
                t = _t_s(res.t_ns, t0)
                inside = (t >= lo) & (t <= hi)
                angle = res.joint_angles_rad[joint][inside] + _phi0(cmp0, res, joint)
                ax.plot(t[inside], np.degrees(angle), lw=0.9, ls="--", label=label)
            ax.set_xlim(lo, hi)
            ax.set_title(
                f"{joint}: {'first' if c == 0 else 'last'} {hi - lo:.0f} s", fontsize="small"
            )
            ax.set_ylabel("angle [deg]", fontsize="small")
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
            if c == 1:
                legend_outside(ax)
    fig.suptitle("Joint angles (Fig. 7): error over the run, and the first and last seconds")
    return fig


def _phi0(cmp: ReferenceComparison, res: EstimateResult, joint: str) -> float:
    """The angle of the initial pose (what the estimate's angle is measured from), rad."""
    err = cmp.angle_error_rad.get(joint)
    ref = cmp.reference.joint_angles_rad.get(joint)
    if err is None or ref is None or not err.size:
        return 0.0
    # err = θ_est + φ0 − θ_ref at the compared samples; φ0 is the same at every one
    i = int(cmp.index[0])
    return float(err[0] + ref[0] - res.joint_angles_rad[joint][i])


def _error_figure(
    comparisons: Mapping[str, ReferenceComparison],
    errors: str,
    units: list[str],
    ylabel: str,
    title: str,
    scale: float = 1.0,
    secondary: str | None = None,
    secondary_label: str = "",
) -> Figure:
    fig = Figure(figsize=(11, 2.4 * len(units) + 0.6), layout="constrained")
    axes = fig.subplots(len(units), 1, sharex=True, squeeze=False)[:, 0]
    t0 = int(_first(comparisons).t_ns[0])
    for ax, unit in zip(axes, units, strict=True):
        for label, cmp in comparisons.items():
            err = getattr(cmp, errors)[unit]
            t = _t_s(cmp.t_ns, t0)
            line = ax.plot(t, scale * np.linalg.norm(err, axis=1), lw=0.7, label=label)[0]
            if secondary is not None:
                other = getattr(cmp, secondary)[unit]
                ax.plot(
                    t,
                    scale * np.linalg.norm(other, axis=1),
                    lw=0.7,
                    ls="--",
                    color=line.get_color(),
                    label=f"{label} {secondary_label}",
                )
        _panel(ax, f"{unit} {ylabel}")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return fig


def position_error_figure(
    comparisons: Mapping[str, ReferenceComparison], units: list[str]
) -> Figure:
    """Norm of the position error |r_est − r_ref| (plotted in mm) per unit (Fig. 8), and
    (dashed) without its component along the body's joint axis."""
    return _error_figure(
        comparisons,
        "position_error_m",
        units,
        "|Δr| [mm]",
        "Absolute position error (Fig. 8); dashed: without the along-axis component",
        scale=1e3,
        secondary="position_error_across_axis_m",
        secondary_label="across axis",
    )


def velocity_error_figure(
    comparisons: Mapping[str, ReferenceComparison], units: list[str]
) -> Figure:
    """Norm of the velocity error |v_est − v_ref| (plotted in mm/s) per unit (Fig. 9)."""
    return _error_figure(
        comparisons,
        "velocity_error_m_s",
        units,
        "|Δv| [mm/s]",
        "Absolute velocity error (Fig. 9)",
        scale=1e3,
    )


def angle_error_figure(comparisons: Mapping[str, ReferenceComparison]) -> Figure:
    """Orientation error of each body (deg): about its parent joint axis when revolute,
    else the angle of the error rotation (Fig. 10)."""
    cmp0 = _first(comparisons)
    bodies = list(cmp0.orientation_error_rad)
    fig = Figure(figsize=(11, 2.4 * len(bodies) + 0.6), layout="constrained")
    axes = fig.subplots(len(bodies), 1, sharex=True, squeeze=False)[:, 0]
    t0 = int(cmp0.t_ns[0])
    for ax, body in zip(axes, bodies, strict=True):
        about_axis = body in cmp0.axis_angle_error_rad
        for label, cmp in comparisons.items():
            err = (
                cmp.axis_angle_error_rad[body]
                if about_axis
                else np.linalg.norm(cmp.orientation_error_rad[body], axis=1)
            )
            ax.plot(_t_s(cmp.t_ns, t0), np.degrees(err), lw=0.7, label=label)
        _panel(ax, f"{body} {'Δθ about axis' if about_axis else '|Δθ|'} [deg]")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Orientation error (Fig. 10)")
    return fig


def vector_error_figure(errors: Mapping[str, VectorErrors], t_ns: Mapping[str, IntArray]) -> Figure:
    """Sum of the absolute components of the u-vector errors over time, m (Fig. 11).

    Parameters
    ----------
    errors
        Label -> vector errors (all components, the observable part, the along-axis
        part).
    t_ns
        Label -> the result's timestamps.
    """
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax = fig.subplots()
    t0 = int(next(iter(t_ns.values()))[0])
    for label, err in errors.items():
        t = _t_s(t_ns[label], t0)

        def full(values: FloatArray, n: int = t.size) -> FloatArray:
            # vectors held fixed (KF2) give one value: constant over time
            return np.broadcast_to(values, (n,))

        line = ax.plot(t, full(err.sum_m), lw=1.0, label=f"{label}: all components")[0]
        ax.plot(
            [t[0], t[0]],
            [err.initial_sum_m, err.initial_sum_observable_m],
            ls="none",
            marker="o",
            color=line.get_color(),
            label=f"{label}: mechanism's initial vectors",
        )
        for values, style, width, what in (
            (err.sum_observable_m, "--", 1.0, "without along-axis"),
            (err.sum_along_axis_m, ":", 0.8, "along joint axes"),
        ):
            colour = line.get_color()
            ax.plot(t, full(values), lw=width, ls=style, color=colour, label=f"{label}: {what}")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Σ |Δu| [m]")
    ax.grid(alpha=0.3, which="both")
    legend_outside(ax)
    fig.suptitle("Sum of the absolute errors of the u-vector components (Fig. 11)")
    return fig


def vector_estimates_figure(result: EstimateResult) -> Figure:
    """Each u estimate's components over time, with the final ±1σ as error bars (m)."""
    pairs = [(j, u) for j, units in result.vectors_m.items() for u in units]
    fig = Figure(figsize=(11, 2.0 * len(pairs) + 0.6), layout="constrained")
    axes = fig.subplots(len(pairs), 1, sharex=True, squeeze=False)[:, 0]
    t = _t_s(result.t_ns, int(result.t_ns[0]))
    for ax, (joint, unit) in zip(axes, pairs, strict=True):
        values = np.atleast_2d(result.vectors_m[joint][unit])
        values = np.broadcast_to(values, (t.size, 3))
        sigma = result.vector_sigma_m.get(joint, {}).get(unit)
        for i, name in enumerate(AXES):
            line = ax.plot(t, values[:, i], lw=0.8, label=f"u_{name}")[0]
            if sigma is not None:
                ax.errorbar(t[-1], values[-1, i], yerr=sigma[i], color=line.get_color(), capsize=3)
        _panel(ax, f"{joint}.{unit} [m]", small=True, fontsize="x-small")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Joint vector estimates u (unit frames), final ±1σ at the end")
    return fig


def bias_figure(results: Mapping[str, EstimateResult]) -> Figure:
    """Accelerometer (per unit, m/s²) and gyroscope (per body, deg/s) biases (Fig. 12)."""
    first = next(iter(results.values()))
    rows = [("accel", u) for u in first.accel_bias_m_s2] + [
        ("gyro", b) for b in first.gyro_bias_rad_s
    ]
    fig = Figure(figsize=(11, 2.0 * len(rows) + 0.6), layout="constrained")
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    t0 = int(first.t_ns[0])
    styles = ["-", "--", ":", "-."]
    for ax, (kind, name) in zip(axes, rows, strict=True):
        for k, (label, res) in enumerate(results.items()):
            t = _t_s(res.t_ns, t0)
            if kind == "accel":
                values = res.accel_bias_m_s2[name]
            else:
                values = np.degrees(res.gyro_bias_rad_s[name])
            for i, axis in enumerate(AXES):
                ax.plot(
                    t,
                    values[:, i],
                    lw=0.8,
                    ls=styles[k % len(styles)],
                    color=f"C{i}",
                    label=f"{label} {axis}" if len(results) > 1 else axis,
                )
        unit = "[m/s²]" if kind == "accel" else "[deg/s]"
        ax.set_ylabel(f"{name} b_{'a' if kind == 'accel' else 'ω'} {unit}", fontsize="small")
        ax.grid(alpha=0.3)
        legend_outside(ax, fontsize="x-small", ncols=len(results))
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Bias estimates (Fig. 12)")
    return fig


#: Width of the running median of the NIS figure, s.
NIS_MEDIAN_S = 5.0


def nis_figure(results: Mapping[str, EstimateResult]) -> Figure:
    """Did the filter converge? NIS per degree of freedom over time.

    Each step's normalised innovation squared divided by its degrees of freedom (thin),
    its median over consecutive blocks of :data:`NIS_MEDIAN_S` (thick), the consistent
    value 1 and the band in which 95 % of the steps of a consistent filter fall
    (two-sided χ² bounds at the run's median number of degrees of freedom, divided by it).
    """
    from scipy.stats import chi2

    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax = fig.subplots()
    first = next(iter(results.values()))
    t0 = int(first.t_ns[0])
    for label, res in results.items():
        dof = np.asarray(res.nis_dof, dtype=np.float64)
        valid = (dof > 0) & np.isfinite(res.nis)
        if not np.any(valid):
            continue
        t = _t_s(res.t_ns, t0)[valid]
        ratio = np.asarray(res.nis, dtype=np.float64)[valid] / dof[valid]
        line = ax.plot(t, ratio, lw=0.3, alpha=0.35, label=f"{label}: each step")[0]
        step_s = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        width = max(1, min(round(NIS_MEDIAN_S / step_s), ratio.size))
        blocks = ratio.size // width
        medians = np.median(ratio[: blocks * width].reshape(blocks, width), axis=1)
        centres = t[: blocks * width].reshape(blocks, width).mean(axis=1)
        colour = line.get_color()
        label_median = f"{label}: median per {NIS_MEDIAN_S:g} s"
        ax.plot(centres, medians, lw=1.6, marker=".", color=colour, label=label_median)
        d = float(np.median(dof[valid]))
        ax.axhspan(
            chi2.ppf(0.025, d) / d,
            chi2.ppf(0.975, d) / d,
            color="tab:green",
            alpha=0.12,
            label=f"95 % of a consistent filter ({d:.0f} dof)",
        )
    ax.axhline(1.0, color="k", lw=0.8, label="consistent: 1")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    _panel(ax, "NIS / degrees of freedom")
    fig.suptitle(
        "Filter consistency: NIS per degree of freedom (near 1 and inside the band when the "
        "filter's own uncertainty matches its errors)",
        fontsize="medium",
    )
    return fig


def run_figures(mechanism: Mechanism, runs: Mapping[str, RunEvaluation]) -> dict[str, Figure]:
    """Every figure that applies to the evaluated runs, by PNG file name.

    Parameters
    ----------
    mechanism
        The mechanism (unit order of the error figures).
    runs
        Label (``"KF1"``, ``"KF2"``) -> evaluated run; at least one. The u estimates
        figure shows the first run.

    Returns
    -------
    ``joint_angles.png``, ``nis.png`` and ``biases.png`` always, ``vectors.png`` (the first run's u
    estimates), the error figures of Figs. 8–10 when a reference was compared and
    ``vector_errors.png`` when the true vectors were known.
    """
    results = {label: run.result for label, run in runs.items()}
    comparisons = {label: run.comparison for label, run in runs.items() if run.comparison}
    units = mechanism.units()
    made = {"joint_angles.png": joint_angles_figure(results, comparisons)}
    if comparisons:
        made["position_errors.png"] = position_error_figure(comparisons, units)
        made["velocity_errors.png"] = velocity_error_figure(comparisons, units)
        made["angle_errors.png"] = angle_error_figure(comparisons)
    errors = {label: run.vector_errors for label, run in runs.items() if run.vector_errors}
    if errors:
        made["vector_errors.png"] = vector_error_figure(
            errors, {label: results[label].t_ns for label in errors}
        )
    made["nis.png"] = nis_figure(results)
    made["vectors.png"] = vector_estimates_figure(next(iter(results.values())))
    made["biases.png"] = bias_figure(results)
    return made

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
- :func:`bias_figure` (Fig. 12): accelerometer and gyroscope bias estimates.

:func:`run_figures` makes every figure that applies to evaluated runs (as ``imucal
estimate --plot`` and ``imucal pipeline`` draw them); :func:`save_figure` writes a PNG
atomically.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from imucal.estimation.evaluation import RunEvaluation
from imucal.estimation.reference import ReferenceComparison, VectorErrors
from imucal.estimation.run import EstimateResult
from imucal.io.atomic import atomic_path
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
AXES = ("x", "y", "z")


def _t_s(t_ns: IntArray, t0_ns: int) -> FloatArray:
    out: FloatArray = (np.asarray(t_ns) - t0_ns).astype(np.float64) * 1e-9
    return out


def _first(mapping: Mapping[str, ReferenceComparison]) -> ReferenceComparison:
    return next(iter(mapping.values()))


def joint_angles_figure(
    results: Mapping[str, EstimateResult], comparisons: Mapping[str, ReferenceComparison]
) -> Figure:
    """Joint angles (deg) of each filter over time, with the reference when given.

    Parameters
    ----------
    results
        Label -> result.
    comparisons
        Label -> comparison with the reference (may be empty).
    """
    first = next(iter(results.values()))
    joints = list(first.joint_angles_rad)
    n = max(len(joints), 1)
    fig = Figure(figsize=(11, 2.8 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t0 = int(first.t_ns[0])
    for ax, joint in zip(axes, joints, strict=False):
        if comparisons:
            cmp = _first(comparisons)
            ref = cmp.reference.joint_angles_rad.get(joint)
            if ref is not None:
                ax.plot(_t_s(cmp.t_ns, t0), np.degrees(ref), color="k", lw=1.2, label="reference")
        for label, res in results.items():
            angle = res.joint_angles_rad[joint]
            ax.plot(_t_s(res.t_ns, t0), np.degrees(angle), lw=0.8, label=label)
        ax.set_ylabel(f"{joint} angle [deg]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Joint angles (Fig. 7)")
    return fig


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
        ax.set_ylabel(f"{unit} {ylabel}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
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
        ax.set_ylabel(f"{body} {'Δθ about axis' if about_axis else '|Δθ|'} [deg]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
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
        ax.plot(
            t,
            full(err.sum_observable_m),
            lw=1.0,
            ls="--",
            color=line.get_color(),
            label=f"{label}: without along-axis",
        )
        ax.plot(
            t,
            full(err.sum_along_axis_m),
            lw=0.8,
            ls=":",
            color=line.get_color(),
            label=f"{label}: along joint axes",
        )
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Σ |Δu| [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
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
        ax.set_ylabel(f"{joint}.{unit} [m]", fontsize="small")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="x-small", ncols=3)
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
        ax.legend(loc="upper right", fontsize="x-small", ncols=3 * len(results))
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Bias estimates (Fig. 12)")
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
    ``joint_angles.png`` and ``biases.png`` always, ``vectors.png`` (the first run's u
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
    made["vectors.png"] = vector_estimates_figure(next(iter(results.values())))
    made["biases.png"] = bias_figure(results)
    return made


def save_figure(fig: Figure, path: Path, *, force: bool = False, dpi: int = 110) -> None:
    """Write ``fig`` as PNG to ``path`` atomically."""
    with atomic_path(Path(path), force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)

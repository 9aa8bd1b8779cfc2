"""Figures of ``imucal align`` (matplotlib Figure API, headless).

- :func:`static_intervals_figure`: each unit's raw accelerometer over time with the
  static poses shaded;
- :func:`pose_residuals_figure`: per-pose ``‖calibrated‖ − g`` before and after;
- :func:`move_residuals_figure`: per-move gravity-direction error of the gyro
  integration before and after.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from imucal.calibration.procedure import AlignResult, BodyResult
from imucal.plots.style import legend_outside
from imucal.plots.style import save_figure as save_figure

MG = 9.80665e-3  # m/s² per milli-g


def static_intervals_figure(body: BodyResult, raw_units: dict[str, str] | None = None) -> Figure:
    """Raw accelerometer of each unit of ``body`` with its static intervals shaded.

    ``raw_units``: unit -> the log's accelerometer unit (``m/s^2`` or ``counts``) for the
    axis labels (default ``m/s^2``).
    """
    n = len(body.units)
    fig = Figure(figsize=(11, 2.6 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t_s = (body.t_ns - body.t_ns[0]) * 1e-9
    for ax, unit in zip(axes, body.units, strict=True):
        raw = body.raw_accel[unit]
        for axis, name in enumerate("xyz"):
            ax.plot(t_s, raw[:, axis], lw=0.6, label=name)
        for i, iv in enumerate(body.intervals):
            ax.axvspan(
                t_s[iv.start],
                t_s[iv.stop - 1],
                color="tab:green",
                alpha=0.15,
                label="static" if i == 0 else None,
            )
        shown = (raw_units or {}).get(unit, "m/s^2").replace("m/s^2", "m/s²")
        ax.set_ylabel(f"{unit} raw accelerometer [{shown}]")
        legend_outside(ax)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"body {body.name}: {len(body.intervals)} static poses (threshold k = {body.threshold:g})"
    )
    return fig


def pose_residuals_figure(result: AlignResult, units: list[str]) -> Figure:
    """Per-pose accelerometer residual ``‖calibrated‖ − g`` before and after, in mg."""
    fig = Figure(figsize=(10, 2.6 * len(units) + 0.6), layout="constrained")
    axes = fig.subplots(len(units), 1, squeeze=False)[:, 0]
    for ax, unit in zip(axes, units, strict=True):
        fit = result.units[unit].accel
        poses = np.arange(fit.pose_residual_m_s2.size)
        ax.bar(poses - 0.2, fit.pose_residual_before_m_s2 / MG, 0.4, label="before")
        ax.bar(poses + 0.2, fit.pose_residual_m_s2 / MG, 0.4, label="after")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_ylabel(f"{unit}: |a| − g [mg]")
        ax.set_title(f"{unit}: RMS after {fit.residual_rms_m_s2 / MG:.3f} mg", fontsize="small")
        legend_outside(ax)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("static pose")
    return fig


def move_residuals_figure(result: AlignResult, units: list[str]) -> Figure | None:
    """Per-move gyro residual (gravity direction after the move) before/after, degrees.

    Returns ``None`` when none of ``units`` has a gyro calibrated from moves.
    """
    fitted = [u for u in units if result.units[u].gyro is not None]
    if not fitted:
        return None
    fig = Figure(figsize=(10, 2.6 * len(fitted) + 0.6), layout="constrained")
    axes = fig.subplots(len(fitted), 1, squeeze=False)[:, 0]
    for ax, unit in zip(axes, fitted, strict=True):
        gyro = result.units[unit].gyro
        assert gyro is not None
        moves = np.arange(gyro.move_residual_deg.size)
        ax.bar(moves - 0.2, gyro.move_residual_before_deg, 0.4, label="before")
        ax.bar(moves + 0.2, gyro.move_residual_deg, 0.4, label="after")
        ax.set_yscale("log")
        ax.set_ylabel(f"{unit}: gravity direction error [deg]", fontsize="small")
        rms = float(np.sqrt(np.mean(gyro.move_residual_deg**2)))
        ax.set_title(f"{unit}: gyro ({gyro.mode}), RMS after {rms:.4f} deg", fontsize="small")
        legend_outside(ax)
        ax.grid(alpha=0.3, which="both")
    axes[-1].set_xlabel(
        "move"
        if all(result.units[u].gyro.mode == "moves" for u in fitted)  # type: ignore[union-attr]
        else "move / segment"
    )
    return fig


def calibration_figures(result: AlignResult) -> dict[str, Figure]:
    """All figures of a calibration, keyed by file name (``*.png``)."""
    figures: dict[str, Figure] = {}
    for body in result.bodies:
        raw_units = {u: result.units[u].accel_raw_unit for u in body.units if u in result.units}
        figures[f"{body.name}_static_intervals.png"] = static_intervals_figure(body, raw_units)
        units = list(body.units)
        figures[f"{body.name}_pose_residuals.png"] = pose_residuals_figure(result, units)
        moves = move_residuals_figure(result, units)
        if moves is not None:
            figures[f"{body.name}_move_residuals.png"] = moves
    return figures

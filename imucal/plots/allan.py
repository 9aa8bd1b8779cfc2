"""Allan deviation figure: one panel per sensor, every axis with its confidence band,
the fitted model and each term's line, and the points where N, B and K are read.

Built with the :class:`matplotlib.figure.Figure` API (no pyplot), headless.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from imucal.io.atomic import atomic_path
from imucal.noise.analysis import SensorAnalysis, UnitAnalysis
from imucal.noise.model import FLICKER_FACTOR

AXIS_COLOURS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
TERM_STYLES = {
    "quantization": ("Q", (0, (1, 1))),
    "white_noise_density": ("N", (0, (5, 2))),
    "bias_instability": ("B", (0, (3, 1, 1, 1))),
    "random_walk": ("K", (0, (7, 2, 1, 2))),
    "rate_ramp": ("R", (0, (1, 2))),
    "gauss_markov": ("GM", (0, (4, 2, 1, 2, 1, 2))),
}


#: (matplotlib marker, meaning) of the open markers on every axis's curve.
MARKER_KEYS = (
    ("v", "N: model at τ = 1 s"),
    ("s", "B: the Allan floor (0.664 B)"),
    ("^", "K: model at τ = 3 s"),
    ("D", "GM: Gauss-Markov peak"),
)


def _panel(ax: Axes, sensor: SensorAnalysis) -> None:
    allan = sensor.allan
    tau = allan.tau_s
    fine = np.geomspace(tau[0], tau[-1], 300)
    for c, axis in enumerate(sensor.fits):  # x, y, z (one axis for a single series)
        colour = AXIS_COLOURS[axis]
        fit = sensor.fits[axis]
        ax.fill_between(
            tau, allan.ci_low[:, c], allan.ci_high[:, c], color=colour, alpha=0.18, lw=0
        )
        ax.loglog(tau, allan.adev[:, c], "o", ms=3, color=colour, label=f"{axis} measured")
        ax.loglog(
            fine, np.sqrt(fit.model_avar(fine)), "-", lw=1.3, color=colour, label=f"{axis} model"
        )
        for name, values in fit.term_avar(fine).items():
            label, style = TERM_STYLES[name]
            ax.loglog(fine, np.sqrt(values), ls=style, lw=0.8, color=colour, alpha=0.7)
            k = int(np.argmax(values / np.maximum(fit.model_avar(fine), 1e-300)))
            ax.annotate(label, (fine[k], np.sqrt(values[k])), fontsize=7, color=colour)
        # where the coefficients are read on their lines
        terms = fit.terms
        n = terms["white_noise_density"].value
        if n is not None:
            ax.plot([1.0], [n], "v", color=colour, ms=7, mfc="white")
        b = terms["bias_instability"].value
        if b is not None:
            i_min = int(np.argmin(allan.adev[:, c]))
            ax.plot(
                [tau[i_min]], [b * np.sqrt(FLICKER_FACTOR)], "s", color=colour, ms=6, mfc="white"
            )
        k_rw = terms["random_walk"].value
        if k_rw is not None:
            ax.plot([3.0], [k_rw], "^", color=colour, ms=7, mfc="white")
        gm = fit.gauss_markov
        if gm.sigma is not None and gm.tau_c is not None:
            ax.plot([1.8926 * gm.tau_c], [0.6174 * gm.sigma], "D", color=colour, ms=5, mfc="white")
    low = float(np.nanmin(allan.ci_low))
    high = float(np.nanmax(allan.ci_high))
    ax.set_ylim(low / 8.0, high * 2.0)  # term lines continue beyond the data: keep it readable
    ax.set_xlabel("averaging time tau [s]")
    unit = sensor.unit_label
    ax.set_ylabel(f"Allan deviation [{unit}]")
    ax.set_title(f"{sensor.sensor} (band: {100 * allan.ci:.0f} % confidence)")
    ax.grid(True, which="both", alpha=0.3)
    # the marker codes are legend entries of their own (grey: they apply to every axis)
    for marker, text in MARKER_KEYS:
        ax.plot([], [], marker, color="0.4", mfc="white", ms=6, label=text)
    ax.plot([], [], ls=(0, (5, 2)), color="0.4", lw=0.8, label="thin: each fitted term")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=3, frameon=False)


def allan_figure(analysis: UnitAnalysis) -> Figure:
    """The figure of one unit (one panel per sensor)."""
    sensors = list(analysis.sensors.values())
    figure = Figure(figsize=(7.5 * len(sensors), 6.0), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, len(sensors), squeeze=False)[0]
    for ax, sensor in zip(axes, sensors, strict=True):
        _panel(ax, sensor)
    figure.suptitle(f"{analysis.unit}: overlapping Allan deviation, {analysis.rate_hz:.4g} Hz")
    return figure


def write_allan_plot(path: Path, analysis: UnitAnalysis, *, force: bool = False) -> None:
    """Save the unit's Allan figure as PNG, atomically."""
    figure = allan_figure(analysis)
    with atomic_path(Path(path), force=force) as tmp:
        figure.savefig(tmp, format="png", dpi=110)

"""Figures of the report that carry a verdict: what they draw is what the data say."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from imucal.plots.estimate import NIS_MEDIAN_S, nis_figure
from imucal.plots.style import legend_outside


@dataclass
class _Run:
    t_ns: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray


def _run(scale: float, dof: int = 24, seconds: float = 60.0, seed: int = 0) -> _Run:
    rng = np.random.default_rng(seed)
    n = int(seconds * 100)
    return _Run(
        t_ns=1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000,
        nis=scale * chi2.rvs(dof, size=n, random_state=rng),
        nis_dof=np.full(n, dof, dtype=np.int64),
    )


def _median_line(fig: object, label: str) -> np.ndarray:
    (ax,) = fig.axes  # type: ignore[attr-defined]
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return np.asarray(line.get_ydata())


def test_nis_figure_median_and_band_of_a_consistent_filter() -> None:
    fig = nis_figure({"KF1": _run(1.0)})
    medians = _median_line(fig, f"KF1: median per {NIS_MEDIAN_S:g} s")
    assert medians.size == 12  # 60 s in 5-s blocks
    # the median of χ²(24)/24 is 0.972; 500 samples per block
    assert np.all(np.abs(medians - chi2.median(24) / 24) < 0.05)
    (ax,) = fig.axes
    band = [p for p in ax.patches if "95 %" in p.get_label()]
    assert len(band) == 1
    low, high = band[0].get_extents().y0, band[0].get_extents().y1
    assert low < high  # drawn; its limits are the χ² quantiles
    legend = ax.get_legend()
    assert legend is not None
    texts = [t.get_text() for t in legend.get_texts()]
    assert "consistent: 1" in texts and any("95 % of a consistent filter" in t for t in texts)


def test_nis_figure_shows_a_pessimistic_filter_below_one() -> None:
    medians = _median_line(nis_figure({"KF1": _run(0.23)}), f"KF1: median per {NIS_MEDIAN_S:g} s")
    assert np.all(medians < 0.3)


def test_legends_sit_beside_the_axes() -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="a")
    legend_outside(ax)
    fig.canvas.draw()
    legend_box = ax.get_legend().get_window_extent()
    assert legend_box.x0 >= ax.get_window_extent().x1  # right of the plot area, not on it

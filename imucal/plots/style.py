"""What every figure shares: legends placed beside the data, never on it, and PNG output.

Built with the :class:`matplotlib.figure.Figure` API (no pyplot), headless.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from imucal.io.atomic import atomic_path


def legend_outside(ax: Axes, **kwargs: Any) -> None:
    """The axes' legend to the right of the plot area (constrained layout makes room).

    Parameters
    ----------
    ax
        The axes whose labelled artists go into the legend.
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.legend` (e.g. ``fontsize``, ``ncols``).
    """
    options: dict[str, Any] = {"fontsize": "small", "frameon": False}
    options.update(kwargs)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **options)


def save_figure(fig: Figure, path: Path, *, force: bool = False, dpi: int = 110) -> None:
    """Write ``fig`` as PNG to ``path`` atomically (refusing to overwrite unless force)."""
    with atomic_path(Path(path), force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)

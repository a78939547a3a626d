"""Shared matplotlib helpers: Agg backend, one style, consistent method colours.

Every figure of the toolkit goes through :func:`new_figure` and :func:`save` so that
fonts, sizes, colours and the "illustrative" notes look the same everywhere.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402

log = logging.getLogger(__name__)

#: colours and line styles per curve family (FEM, EFG, known answers, yield surfaces)
STYLE = {
    "fem": dict(color="#1f5fa8", linestyle="-", label="FEM (TRI6)"),
    "efg": dict(color="#d1531f", linestyle="--", label="EFG"),
    "analytic": dict(color="black", linestyle=":", linewidth=2.0, label="semi-analytic"),
    "material": dict(color="#1f5fa8", linestyle="-", linewidth=1.8, label="return mapping"),
    "initial": dict(color="0.55", linestyle="--", linewidth=1.2),
    "final": dict(color="#2a9d3f", linestyle="-", linewidth=1.2),
}

RC = {
    "figure.dpi": 110, "savefig.dpi": 110, "font.size": 9.5, "axes.titlesize": 10.5,
    "axes.labelsize": 9.5, "legend.fontsize": 8.5, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False, "lines.linewidth": 1.6,
}

ILLUSTRATIVE = "analytic default hardening — illustrative, not experimental data"


def new_figure(ncols: int = 1, nrows: int = 1, width: float = 5.0, height: float = 4.0,
               **kwargs):
    """A (figure, axes) pair in the toolkit style; ``width``/``height`` per panel (in)."""
    with plt.rc_context(RC):
        fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows),
                                 squeeze=False, layout="constrained", **kwargs)
    for ax in axes.ravel():
        _style_axes(ax)
    return fig, (axes[0, 0] if axes.size == 1 else axes.ravel())


def _style_axes(ax) -> None:
    for key, value in (("top", False), ("right", False)):
        ax.spines[key].set_visible(value)
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=RC["font.size"])


def note(fig, text: str) -> None:
    """A small italic note at the bottom of the figure (e.g. :data:`ILLUSTRATIVE`)."""
    fig.supxlabel(text, fontsize=8, style="italic", color="0.35")


def save(fig, path: str | Path) -> Path:
    """Write the figure (PNG by the suffix), close it and log the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with plt.rc_context(RC):
        fig.savefig(path)
    plt.close(fig)
    log.info("wrote %s", path)
    return path

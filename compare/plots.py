"""Comparison figures of a run directory (INTERFACE.md "Results layout").

:func:`plot_run` is called at the end of every ``python -m compare run`` and by
``python -m compare plot DIR``.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

METHODS = ("fem", "efg")


def read_curve(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``curve.csv`` as float arrays (empty arrays if it has no rows)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    data = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name: data[:, j] for j, name in enumerate(header)}


def methods_present(out: Path) -> list[str]:
    """The methods of ``out`` that have a curve.csv."""
    return [m for m in METHODS if (Path(out) / m / "curve.csv").exists()]


def plot_curve(out: Path) -> Path | None:
    """``out/figures/curve.png``: force against displacement of each method."""
    from compare.plotting import STYLE, new_figure, save

    methods = methods_present(out)
    if not methods:
        log.warning("%s: no curve.csv of any method; no curve figure", out)
        return None
    fig, ax = new_figure(width=5.5, height=4.0)
    for m in methods:
        c = read_curve(Path(out) / m / "curve.csv")
        if c:
            ax.plot(np.abs(c["displacement"]), c["force"], **STYLE[m])
    ax.set_xlabel("displacement of the obstacle |u| (mm)")
    ax.set_ylabel("force (N)")
    ax.legend()
    return save(fig, Path(out) / "figures" / "curve.png")


def plot_run(out: Path) -> list[Path]:
    """All figures of the run directory ``out``; returns the paths written."""
    out = Path(out)
    written = []
    p = plot_curve(out)
    if p is not None:
        written.append(p)
    return written

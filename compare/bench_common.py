"""Shared helpers of the benchmarks: case loading, timers, fits, machine load."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)

CASES = Path(__file__).resolve().parent.parent / "cases"


def case_path(name: str) -> Path:
    """Path of a case file under ``cases/`` (``"indentation"``, ``"verify/lame_tube"``)."""
    return CASES / f"{name}.toml"


def load(name: str, overrides: list[str] | None = None):
    """The validated case ``cases/<name>.toml`` with ``--set``-style overrides
    (:func:`foamfe.case.load_case`: ``mesh.size`` replaces ``mesh.divisions`` and vice
    versa)."""
    from foamfe.case import load_case

    return load_case(case_path(name), overrides or [])


def cylinder_divisions(dofs: int, aspect: float = 2.0) -> tuple[int, int]:
    """(nr, nz) of a structured TRI6 cylinder mesh with about ``dofs`` DOFs.

    DOFs = 2 (2 nr + 1)(2 nz + 1) with nz = aspect * nr, so
    nr ~ sqrt(dofs / (8 aspect)).
    """
    nr = max(1, int(round(np.sqrt(dofs / (8.0 * aspect)))))
    return nr, max(1, int(round(aspect * nr)))


def best_time(fn: Callable[[], object], repeat: int = 3) -> tuple[float, object]:
    """Best wall time of ``repeat`` calls of ``fn`` and the last result."""
    best, out = np.inf, None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def power_fit(x, y) -> tuple[float, float]:
    """Least-squares fit y = c x^k in log-log; returns (k, c)."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    k, lc = np.polyfit(lx, ly, 1)
    return float(k), float(np.exp(lc))


def loadavg() -> list[float]:
    """1, 5 and 15 minute load averages (how busy the shared machine was)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return [float("nan")] * 3


def quiet_logs(names=("foamfe", "efg", "skfem", "compare.run", "compare.plots", "compare.report")) -> None:
    """Silence the per-step logs of the solvers while benchmarking."""
    for name in names:
        logging.getLogger(name).setLevel(logging.WARNING)

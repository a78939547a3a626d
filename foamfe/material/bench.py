"""Throughput of the material update with tangent (points per second).

``python -m foamfe.material.bench`` logs both numbers.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..memory import recycle_freed_memory
from .base import MaterialState
from .foam import CrushableFoam
from .hardening import analytic_hardening
from .parameters import FoamParameters

log = logging.getLogger(__name__)


def _loaded_state(mat: CrushableFoam, n: int, rng: np.random.Generator) -> tuple[np.ndarray, MaterialState]:
    """States on the yield surface (a compressive multiaxial step), and F loaded further."""
    F0 = np.tile([1.0, 0.0, 0.0, 1.0, 1.0], (n, 1))
    F0[:, 3] -= 0.10 + 0.05 * rng.random(n)
    F0[:, :4] += 0.02 * rng.standard_normal((n, 4))
    upd = mat.update(F0, mat.initial_state(n), tangent=False)
    F1 = F0.copy()
    F1[:, 3] -= 0.02
    F1[:, :4] += 0.005 * rng.standard_normal((n, 4))
    return F1, upd.state


def throughput(n: int = 100_000, plastic: bool = False, repeats: int = 3, seed: int = 0,
               clock: str = "wall") -> float:
    """Points per second of ``CrushableFoam.update(F, state, tangent=True)``.

    Elastic: small random strains from the natural state (every point elastic).
    Plastic: states on the yield surface after a compressive step, loaded further (every
    point plastic). The best of ``repeats`` timings is used; ``clock="cpu"`` times with
    the process CPU clock (steadier on a shared, loaded machine).
    """
    if clock not in ("wall", "cpu"):
        raise ValueError(f"throughput: clock must be 'wall' or 'cpu', got {clock!r}")
    timer = time.perf_counter if clock == "wall" else time.process_time
    rng = np.random.default_rng(seed)
    prm = FoamParameters()
    mat = CrushableFoam(prm, analytic_hardening(prm))
    if plastic:
        F, state = _loaded_state(mat, n, rng)
    else:
        F = np.tile([1.0, 0.0, 0.0, 1.0, 1.0], (n, 1)) + 1e-4 * rng.standard_normal((n, 5))
        state = mat.initial_state(n)
    best = np.inf
    for _ in range(repeats):
        t0 = timer()
        upd = mat.update(F, state, tangent=True)
        best = min(best, timer() - t0)
    share = upd.plastic.mean()
    if upd.failed.any() or share != (1.0 if plastic else 0.0):
        raise RuntimeError(f"throughput: unexpected benchmark state (plastic share {share:.3f}, "
                           f"{int(upd.failed.sum())} failed)")
    return n / best


def main() -> None:  # pragma: no cover - manual benchmark
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    recycle_freed_memory()   # as the command line does
    for plastic in (False, True):
        kind = "plastic" if plastic else "elastic"
        log.info("material update with tangent, %s: %.3g points/s (wall), %.3g points/s (CPU)",
                 kind, throughput(plastic=plastic), throughput(plastic=plastic, clock="cpu"))


if __name__ == "__main__":  # pragma: no cover
    main()

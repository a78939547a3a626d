"""Set-up cost of the EFG shape functions.

``python -m efg.bench`` times the default study mesh (cylinder R 25, H 50, 40 x 80
quads: 6400 TRI6 cells, 13041 nodes, 26082 DOFs) and logs the figures.
"""

from __future__ import annotations

import logging
import time

from foamfe.geometry import Mesh6, cylinder
from foamfe.memory import recycle_freed_memory

from .discretization import efg_discretization, support_statistics

log = logging.getLogger(__name__)


def setup_report(mesh: Mesh6, basis: str = "quadratic", support_factor: float = 1.5,
                 repeat: int = 3) -> dict[str, float]:
    """Time :func:`efg_discretization` (best of ``repeat``) and describe its cost.

    Returns
    -------
    dict with ``seconds`` (best wall time of the whole set-up: supports, neighbour
    search, MLS at volume and boundary points, checks and ``node_values``),
    ``cpu_seconds`` (best process CPU time, all threads: a steadier figure on a
    shared machine),
    ``points`` (volume + boundary integration points), ``points_per_second``,
    ``evaluations_per_second`` (also counting the MLS evaluations at the nodes),
    ``vci_seconds`` and ``vci_points_per_second`` (the same set-up with the variationally
    consistent test gradients of the case default ``integration = "vci"``), and the
    :func:`support_statistics` of the volume points.
    """
    def timed(integration: str):
        best = cpu = float("inf")
        for _ in range(max(1, repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            disc = efg_discretization(mesh, basis=basis, support_factor=support_factor,
                                      integration=integration)
            best = min(best, time.perf_counter() - t0)
            cpu = min(cpu, time.process_time() - c0)
        return disc, best, cpu

    disc, best, cpu = timed("gauss")
    _, vci, _ = timed("vci")
    points = disc.volume.size + sum(b.size for b in disc.boundary.values())
    out = {"seconds": best, "cpu_seconds": cpu, "points": points,
           "points_per_second": points / best,
           "evaluations_per_second": (points + disc.nnodes) / best,
           "vci_seconds": vci, "vci_points_per_second": points / vci,
           "dofs": disc.ndofs}
    out.update(support_statistics(disc))
    out["points"] = points
    return out


def setup_throughput(mesh: Mesh6, basis: str = "quadratic", support_factor: float = 1.5,
                     repeat: int = 3) -> float:
    """Integration points (volume + boundary) set up per second, best of ``repeat``."""
    return setup_report(mesh, basis, support_factor, repeat)["points_per_second"]


def main() -> None:  # pragma: no cover - a study, not a test
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    recycle_freed_memory()   # as the command line does
    rep = setup_report(cylinder(25.0, 50.0, 40, 80), repeat=5)
    for key, value in rep.items():
        log.info("%-24s %s", key, f"{value:.4g}" if isinstance(value, float) else value)


if __name__ == "__main__":  # pragma: no cover
    main()

"""Where one Newton iteration spends its time, and how that scales with the DOFs.

One iteration of :meth:`foamfe.solver.Solver._newton` is, in order,

    F = D u + I                         (kinematics, ``volume.apply``)
    P, A, state = material.update(F)    (return mapping + consistent tangent)
    s, C = term.evaluate(D_t u, t)      (contact, EBC constraints)
    r = sum w D^T s, K = sum w D^T C D  (``assembly.vector`` / ``assembly.matrix``)
    K_ff du_f = -r_f                    (free block gather + sparse LU)

and each piece is timed here on its own (best of ``repeat``: the first calls at a size
pay the page faults of their new arrays, which a run amortizes) at a representative
state: the uniaxial case (cylinder R 25, H 50, top plate) compressed homogeneously to
``t`` (3 % axial strain at t = 0.05: every point plastic, the plate in contact).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from .bench_common import best_time, cylinder_divisions, load, power_fit

log = logging.getLogger(__name__)


def _homogeneous_u(disc, H: float, dz: float) -> np.ndarray:
    """Nodal values of u_r = 0, u_z = -dz Z / H (reproduced exactly by FEM and MLS)."""
    X = disc.mesh.nodes
    u = np.zeros(disc.ndofs)
    u[1::2] = -dz * X[:, 1] / H
    return u


def build_solver(case, method: str):
    """(solver, set-up seconds) of ``case`` with ``method``, built as ``run_method`` does."""
    from compare.run import build_solver as build

    t0 = time.perf_counter()
    solver = build(case, method)
    return solver, time.perf_counter() - t0


def iteration_split(dofs: int, method: str, repeat: int = 3, t: float = 0.05,
                    linear_solver: str = "auto") -> dict:
    """Time the pieces of one Newton iteration of the uniaxial case at about ``dofs``.

    Returns
    -------
    dict: dofs, points, nnz, setup (s), kinematics, material, contact, constraints,
    assembly, gather, linear (s, best of ``repeat``), linear_first (the first solve,
    with pardiso's symbolic analysis), evaluate (a whole ``Solver._evaluate``),
    iteration (sum of the pieces), fem_overhead_to_solve = (material + assembly) /
    linear, linear_solver, repeat.
    """
    nr, nz = cylinder_divisions(dofs)
    # krylov_reuse 0: every timed solve is a factorization (the floor of an iteration)
    case = load("uniaxial_compression", [f"mesh.divisions=[{nr}, {nz}]",
                                         f"solver.linear_solver=\"{linear_solver}\"",
                                         "solver.krylov_reuse=0"])
    solver, setup = build_solver(case, method)
    H = case.geometry.height
    d = float(np.linalg.norm(case.obstacle[0].displacement)) * t
    u = _homogeneous_u(solver.problem.disc, H, 1.01 * d)   # slight penetration: contact on
    u[solver.problem.fixed_dofs] = t * solver.problem.fixed_values
    from foamfe.contact.term import ContactTerm

    mat, state = solver.problem.material, solver.state
    out = {"method": method, "dofs": solver.ndofs, "points": solver.problem.disc.volume.size,
           "nnz": solver.assembly.nnz, "setup": setup, "linear_solver": solver.linear.kind,
           "repeat": repeat}

    out["kinematics"], F = best_time(lambda: solver.volume.apply(u), repeat)
    out["material"], upd = best_time(lambda: mat.update(F, state, tangent=True), repeat)
    out["plastic_share"] = float(np.mean(upd.plastic))
    vectors, matrices = {"volume": upd.P}, {"volume": upd.A}
    times = {"contact": 0.0, "constraints": 0.0}
    for term in solver.problem.terms:
        def ev(term=term):
            return term.evaluate(term.operator.apply(u), t)
        dt, (s, C) = best_time(ev, repeat)
        times["contact" if isinstance(term, ContactTerm) else "constraints"] += dt
        vectors[term.name], matrices[term.name] = s, C
    out.update(times)

    def assemble():
        r = solver.assembly.vector({"volume": upd.P}) + solver.assembly.vector(
            {k: v for k, v in vectors.items() if k != "volume"})
        return r, solver.assembly.matrix(matrices)
    out["assembly"], (r, K) = best_time(assemble, repeat)
    out["gather"], Kff = best_time(lambda: solver._free_part(K), repeat)
    b = r[solver.free]
    t0 = time.perf_counter()
    solver.linear.solve(Kff, b)
    out["linear_first"] = time.perf_counter() - t0
    out["linear"], _ = best_time(lambda: solver.linear.solve(Kff, b), repeat)
    out["evaluate"], _ = best_time(lambda: solver._evaluate(u, t)[1](), max(1, repeat - 1))
    out["iteration"] = sum(out[k] for k in ("kinematics", "material", "contact", "constraints",
                                             "assembly", "gather", "linear"))
    out["fem_overhead_to_solve"] = (out["material"] + out["assembly"]) / out["linear"]
    log.info("  %s %6d DOFs: material %.3f s, assembly %.3f s, contact %.3f s, constraints "
             "%.3f s, linear %.3f s (first %.3f s), iteration %.3f s", method.upper(),
             out["dofs"], out["material"], out["assembly"], out["contact"],
             out["constraints"], out["linear"], out["linear_first"], out["iteration"])
    return out


def scaling(sizes: dict[str, list[int]], repeat: int = 5) -> dict:
    """:func:`iteration_split` over DOF counts per method and the fitted exponent k of
    time per iteration ~ DOFs^k (least squares in log-log)."""
    out = {}
    for method, dofs_list in sizes.items():
        rows = [iteration_split(n, method, repeat) for n in dofs_list]
        fit = {}
        if len(rows) >= 2:
            x = [r["dofs"] for r in rows]
            for key in ("iteration", "material", "assembly", "linear"):
                fit[key] = power_fit(x, [r[key] for r in rows])[0]
        out[method] = {"rows": rows, "exponent": fit}
        log.info("  %s time per iteration ~ DOFs^%.2f", method.upper(), fit.get("iteration", np.nan))
    return out

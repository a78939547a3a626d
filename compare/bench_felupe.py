"""Peer comparison with FElupe on one axisymmetric TRI6 Neo-Hookean problem.

Both codes solve the same problem: a cylinder R = 25, H = 50 mm, the bottom face
clamped (u = 0), the top face clamped to a rigid platen moving u_z = -10 mm in five
equal increments, u_r = 0 on the axis; the same TRI6 mesh, the same 7-point rule, the
same Neo-Hookean strain energy

.. math:: W = \\frac{\\mu}{2}\\left(J^{-2/3}\\, \\mathrm{tr}\\,C - 3\\right)
          + \\frac{K}{2}(J - 1)^2,

and the same relative residual tolerance (residual of the free DOFs over the
reaction norm of the prescribed ones).

Our side runs with adaptive stepping allowed, so that a failed increment is cut back
rather than ending the run (earlier versions of our solver moved the prescribed DOFs
before the first iteration, which inverted the top cells on a 2 mm increment); the
curve points are the same five (``outputs = 5``) and the steps taken are reported. FElupe is GPL and used here as a black box
through its public API only; nothing of it is copied.

FElupe's axisymmetric fields order the components (axial, radial), so its mesh is ours
with the coordinates swapped, (Z, R), and the cells reordered to stay counter-clockwise.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from foamfe.material.neohooke import NeoHooke

log = logging.getLogger(__name__)

# ----------------------------------------------------------------------------- our side
PROBLEM = dict(radius=25.0, height=50.0, move=10.0, increments=5, mu=1.0, bulk=5.0)


def _case_text(nr: int, nz: int, tol: float, linear_solver: str) -> str:
    p = PROBLEM
    return f"""
[case]
name = "felupe_peer"
description = "Neo-Hookean cylinder compressed between clamped platens (peer comparison)"
[geometry]
kind = "cylinder"
radius = {p['radius']}
height = {p['height']}
[mesh]
divisions = [{nr}, {nz}]
[material]
model = "hencky"
[[boundary]]
where = "axis"
ur = 0.0
[[boundary]]
where = "bottom"
ur = 0.0
uz = 0.0
[[boundary]]
where = "top"
ur = 0.0
uz = {-p['move']}
[loading]
steps = {p['increments']}
adaptive = true
outputs = {p['increments']}
[solver]
tol = {tol}
max_iter = 30
linear_solver = "{linear_solver}"
"""


def run_ours(nr: int, nz: int, tol: float = 1e-6, linear_solver: str = "pardiso") -> dict:
    """Our FEM on the peer problem: times, iterations and the force-displacement curve."""
    from foamfe.case import build_mesh, parse_case
    from foamfe.fem import fem_discretization
    from foamfe.problem import build_problem, solver_settings
    from foamfe.solver import Solver

    t0 = time.perf_counter()
    case = parse_case(_case_text(nr, nz, tol, linear_solver))
    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    problem = build_problem(case, disc, NeoHooke(PROBLEM["mu"], PROBLEM["bulk"]))
    solver = Solver(problem, solver_settings(case))
    t1 = time.perf_counter()
    status, reason = solver.run()
    t2 = time.perf_counter()
    if status != "finished":
        raise RuntimeError(f"our FEM stopped on the peer problem: {reason}")
    its = solver.total_iterations
    curve = [r for r in solver.history if r.output]   # the five curve points
    return {"code": "foamfe", "linear_solver": solver.linear.kind, "dofs": disc.ndofs,
            "setup": t1 - t0, "solve": t2 - t1, "total": t2 - t0, "iterations": its,
            "per_iteration": (t2 - t1) / its, "steps": solver.step,
            "displacement": [r.displacement for r in curve], "force": [r.force for r in curve],
            "iterations_per_step": [r.iterations for r in solver.history]}


# --------------------------------------------------------------------------- FElupe side
def run_felupe(nr: int, nz: int, tol: float = 1e-6, linear_solver: str = "pardiso") -> dict:
    """FElupe (black box) on the same mesh, rule, material, loads and tolerance."""
    import felupe as fem
    from scipy.sparse.linalg import spsolve

    from foamfe.geometry import cylinder

    if linear_solver == "pardiso":
        import pypardiso
        solve = pypardiso.spsolve
    elif linear_solver == "superlu":
        solve = spsolve
    else:
        raise ValueError(f"run_felupe: linear_solver must be pardiso or superlu, not {linear_solver!r}")
    p = PROBLEM
    t0 = time.perf_counter()
    m6 = cylinder(p["radius"], p["height"], nr, nz)
    points = np.ascontiguousarray(m6.nodes[:, ::-1])           # (Z, R): axial, radial
    cells = np.ascontiguousarray(m6.cells[:, [0, 2, 1, 5, 4, 3]])  # counter-clockwise again
    mesh = fem.Mesh(points, cells, "triangle6")
    region = fem.RegionQuadraticTriangle(mesh, quadrature=fem.TriangleQuadrature(order=5))
    field = fem.FieldContainer([fem.FieldAxisymmetric(region, dim=2)])
    H = p["height"]
    bounds = {
        "bottom": fem.Boundary(field[0], fx=0.0),
        "top_r": fem.Boundary(field[0], fx=H, skip=(1, 0)),
        "top_z": fem.Boundary(field[0], fx=H, skip=(0, 1)),
        "axis": fem.Boundary(field[0], fy=0.0, skip=(1, 0)),
    }
    dof0, dof1 = fem.dof.partition(field, bounds)
    solid = fem.SolidBody(fem.NeoHooke(mu=p["mu"], bulk=p["bulk"]), field)
    top = np.flatnonzero(np.isclose(points[:, 0], H))
    t1 = time.perf_counter()
    disp, force, its = [], [], []
    for k in range(1, p["increments"] + 1):
        bounds["top_z"].value = -p["move"] * k / p["increments"]
        ext0 = fem.dof.apply(field, bounds, dof0)
        res = fem.newtonraphson(items=[solid], x0=field, dof1=dof1, dof0=dof0, ext0=ext0,
                                solver=solve, tol=tol, verbose=0, maxiter=30)
        if not res.success:
            raise RuntimeError(f"FElupe did not converge at increment {k}")
        its.append(int(res.iterations))
        f = np.asarray(res.fun).reshape(-1, 2)
        disp.append(p["move"] * k / p["increments"])
        force.append(float(-f[top, 0].sum()))   # reaction on the platen, + in compression
    t2 = time.perf_counter()
    n = sum(its)
    return {"code": "felupe", "linear_solver": linear_solver, "dofs": int(field[0].values.size),
            "setup": t1 - t0, "solve": t2 - t1, "total": t2 - t0, "iterations": n,
            "per_iteration": (t2 - t1) / n, "steps": len(its), "displacement": disp,
            "force": force,
            "iterations_per_step": its}


def compare_peer(dofs_list: list[int], tol: float = 1e-6,
                 solvers=("pardiso", "superlu")) -> dict:
    """Both codes with both linear solvers at each DOF count.

    Returns
    -------
    dict: rows (one per code, solver and size that finished), failures (code, solver,
    size and reason of the runs that did not), and per size the speed-ups of our FEM
    over FElupe, each with its fastest linear solver (total time and time per Newton
    iteration), and the largest relative difference of the reaction-force curves.
    """
    from .bench_common import cylinder_divisions

    # untimed warm-up of both codes with each solver on a small mesh: the first run in a
    # process pays imports and first calls (0.78 s of pypardiso measured), not the method
    for solver in solvers:
        for run in (run_ours, run_felupe):
            try:
                run(4, 8, tol, solver)
            except Exception as err:  # noqa: BLE001 - a timed run below records any failure
                log.debug("warm-up of %s with %s failed: %s", run.__name__, solver, err)
    rows, sizes, failures = [], [], []
    for dofs in dofs_list:
        nr, nz = cylinder_divisions(dofs)
        here = []
        for solver in solvers:
            for run in (run_ours, run_felupe):
                try:
                    r = run(nr, nz, tol, solver)
                except Exception as err:  # a code that does not converge is a result
                    code = "foamfe" if run is run_ours else "felupe"
                    failures.append({"code": code, "linear_solver": solver, "dofs": dofs,
                                     "reason": f"{type(err).__name__}: {err}"})
                    log.warning("  %-7s %-8s ~%d DOFs failed: %s", code, solver, dofs,
                                failures[-1]["reason"])
                    continue
                log.info("  %-7s %-8s %6d DOFs: total %.2f s (setup %.2f), %d iterations, "
                         "%.3f s/iteration, final force %.4g N", r["code"], solver, r["dofs"],
                         r["total"], r["setup"], r["iterations"], r["per_iteration"],
                         r["force"][-1])
                here.append(r)
        rows += here
        if {r["code"] for r in here} != {"foamfe", "felupe"}:
            continue  # nothing to compare at this size (see failures)
        ours = min((r for r in here if r["code"] == "foamfe"), key=lambda r: r["total"])
        peer = min((r for r in here if r["code"] == "felupe"), key=lambda r: r["total"])
        # per iteration with the same linear solver (the definition)
        same = next((r for r in here if r["code"] == "felupe"
                     and r["linear_solver"] == ours["linear_solver"]), peer)
        fo, fp = np.array(ours["force"]), np.array(peer["force"])
        sizes.append({"dofs": ours["dofs"], "ours": ours["linear_solver"],
                      "felupe": peer["linear_solver"],
                      "speedup": peer["total"] / ours["total"],
                      "iteration_speedup": same["per_iteration"] / ours["per_iteration"],
                      "solve_speedup": peer["solve"] / ours["solve"],
                      "force_difference": float(np.max(np.abs(fo - fp)) / np.max(np.abs(fp)))})
    return {"rows": rows, "sizes": sizes, "failures": failures, "problem": dict(PROBLEM),
            "tol": tol}


# ------------------------------------------------------------------------ patch test
def uniaxial_exact(move: float) -> float:
    """Exact reaction of homogeneous uniaxial stress of the peer cylinder (N, over 2 pi):
    lateral stretch from P_RR = P_TT = 0 at lambda_z = 1 - move / H, F = -P_ZZ pi R^2."""
    from scipy.optimize import brentq

    p = PROBLEM
    mat, lz = NeoHooke(p["mu"], p["bulk"]), 1.0 - move / p["height"]
    P = lambda lr: mat.update(np.array([[lr, 0.0, 0.0, lz, lr]]), None, False).P[0]  # noqa: E731
    lr = brentq(lambda x: P(x)[0], 0.5, 2.0, xtol=1e-15)
    return float(-P(lr)[3] * np.pi * p["radius"] ** 2)


def patch_test(nr: int = 5, nz: int = 10, move: float = 0.01, tol: float = 1e-9) -> dict:
    """Homogeneous uniaxial stress (frictionless platens: bottom u_z = 0, top u_z = -move,
    axis u_r = 0) with both codes on the same TRI6 mesh, against the exact force; and
    FElupe with linear triangles for contrast. A TRI6 discretization must reproduce a
    homogeneous state to round-off."""
    import felupe as fem
    from foamfe.case import build_mesh, parse_case
    from foamfe.fem import fem_discretization
    from foamfe.geometry import cylinder
    from foamfe.problem import build_problem, solver_settings
    from foamfe.solver import Solver

    p = PROBLEM
    exact = uniaxial_exact(move)
    text = _case_text(nr, nz, tol, "superlu").replace("ur = 0.0\nuz = 0.0", "uz = 0.0")
    text = text.replace(f"ur = 0.0\nuz = {-p['move']}", f"uz = {-move}")
    case = parse_case(text)
    solver = Solver(build_problem(case, fem_discretization(build_mesh(case)),
                                  NeoHooke(p["mu"], p["bulk"])), solver_settings(case))
    solver.run()
    out = {"exact": exact, "foamfe_tri6": solver.history[-1].force / exact - 1.0}
    m6 = cylinder(p["radius"], p["height"], nr, nz)
    H = p["height"]
    for label, quadratic in (("felupe_tri6", True), ("felupe_tri3", False)):
        if quadratic:
            mesh = fem.Mesh(np.ascontiguousarray(m6.nodes[:, ::-1]),
                            np.ascontiguousarray(m6.cells[:, [0, 2, 1, 5, 4, 3]]), "triangle6")
            region = fem.RegionQuadraticTriangle(mesh, quadrature=fem.TriangleQuadrature(order=5))
        else:
            pts = m6.nodes[: m6.nvertices, ::-1]
            mesh = fem.Mesh(np.ascontiguousarray(pts),
                            np.ascontiguousarray(m6.cells[:, [0, 2, 1]]), "triangle")
            region = fem.RegionTriangle(mesh)
        field = fem.FieldContainer([fem.FieldAxisymmetric(region, dim=2)])
        bounds = {"bottom": fem.Boundary(field[0], fx=0.0, skip=(0, 1)),
                  "top": fem.Boundary(field[0], fx=H, skip=(0, 1), value=-move),
                  "axis": fem.Boundary(field[0], fy=0.0, skip=(1, 0))}
        dof0, dof1 = fem.dof.partition(field, bounds)
        ext0 = fem.dof.apply(field, bounds, dof0)
        solid = fem.SolidBody(fem.NeoHooke(mu=p["mu"], bulk=p["bulk"]), field)
        res = fem.newtonraphson(items=[solid], x0=field, dof1=dof1, dof0=dof0, ext0=ext0,
                                tol=tol, verbose=0)
        f = np.asarray(res.fun).reshape(-1, 2)
        top = np.isclose(mesh.points[:, 0], H)
        out[label] = float(-f[top, 0].sum() / exact - 1.0)
    log.info("  patch test (relative force error): ours TRI6 %.1e, FElupe TRI6 %.1e, "
             "FElupe TRI3 %.1e", out["foamfe_tri6"], out["felupe_tri6"], out["felupe_tri3"])
    return out

"""Work-precision: error against wall time over mesh refinements, FEM and EFG variants.

Problems and references:

- Lamé tube (``verify/lame_tube``, plane strain, internal pressure p): the linear
  elastic solution :math:`u_r = (1+\\nu)/E\\,[(1-2\\nu) C_1 R + C_2/R]`,
  :math:`C_1 = p a^2/(b^2-a^2)`, :math:`C_2 = p a^2 b^2/(b^2-a^2)`, against the odd
  part in the load of the finite-strain response, (u(p) - u(-p))/2, at the case's
  p = 1e-4 MPa: it differs from the linear solution by O(p^3) (~1e-9 relative), where
  the plain response floors at O(p) (5e-5 at 1e-4 MPa, 5e-7 at 1e-6). The run with -p
  is the measurement's, not the method's: the wall time is that of the +p run. Tight
  tolerances (Newton 1e-10, EBC 2e-11 mm = 1e-7 of u_r) keep the solver's own error
  below the discretization's. Error: relative L2 norm of the
  displacement over the volume points,
  :math:`\\|u_h - u\\|_{L^2} / \\|u\\|_{L^2}` (dV = 2 pi R dA), and the same for the
  displacement gradient (an energy-like norm).
- Homogeneous compression (``verify/homogeneous_compression``): the semi-analytic
  uniaxial-stress force (:func:`compare.metrics.analytic_force`) at the top face's
  actual final displacement (the plate penetrates by up to ``contact.tol_gap``);
  error: relative difference of the final force.
- Indentation: no closed form; the reference is the finest FEM run made here (named
  in the results). Error: relative difference of the final punch force.
"""

from __future__ import annotations

import logging

import numpy as np

from .bench_common import load
from .bench_runs import run_solver

log = logging.getLogger(__name__)

#: (label, method, overrides) of the discretizations compared
VARIANTS = {
    "FEM": ("fem", []),
    "EFG quadratic s=1.5": ("efg", ["efg.basis=\"quadratic\"", "efg.support_factor=1.5"]),
    "EFG quadratic s=2.0": ("efg", ["efg.basis=\"quadratic\"", "efg.support_factor=2.0"]),
    "EFG linear s=1.5": ("efg", ["efg.basis=\"linear\"", "efg.support_factor=1.5"]),
    "EFG linear s=2.0": ("efg", ["efg.basis=\"linear\"", "efg.support_factor=2.0"]),
    # one VCI order above the default: the optimal Lamé rate, but stalls contact cases
    "EFG linear s=1.5 VCI 1": ("efg", ["efg.basis=\"linear\"", "efg.support_factor=1.5",
                                       "efg.vci_order=1"]),
    # 9 times the volume points, 4 times the edge points: the quadratic basis' optimal
    # Lamé rate (tests/test_verify_efg.py)
    "EFG quadratic s=1.5, 63+12 points": ("efg", ["efg.basis=\"quadratic\"",
                                                  "efg.support_factor=1.5", "efg.quadrature=63",
                                                  "efg.edge_quadrature=12"]),
}


def lame_solution(case, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u_r, du_r/dR, u_r/R) of the plane-strain Lamé tube of ``case`` at radii R."""
    from foamfe.case import build_material

    g = case.geometry
    a, b = g.inner_radius, g.outer_radius
    p = next(bc.pressure for bc in case.boundary if bc.where == "inner")
    mat = build_material(case)
    E = float(mat.youngs_modulus(np.array([case.material.rho_rel]))[0])
    nu = case.material.nu
    C1, C2 = p * a * a / (b * b - a * a), p * a * a * b * b / (b * b - a * a)
    A, B = (1 + nu) / E * (1 - 2 * nu) * C1, (1 + nu) / E * C2
    return A * R + B / R, A - B / R ** 2, A + B / R ** 2


def lame_errors(run: dict, u: np.ndarray | None = None) -> dict:
    """Relative L2 errors of u and of grad u of a finished Lamé run against the exact
    one (``u``: other nodal values on the run's discretization, e.g. the odd part)."""
    solver = run["solver"]
    case = solver.case
    pts = solver.problem.disc.volume
    u = solver.u if u is None else u
    w = pts.weight
    ur, dur, hoop = lame_solution(case, pts.R)
    uh = solver.volume.apply(u) - np.array([1.0, 0.0, 0.0, 1.0, 1.0])   # grad u (5 comps)
    loc = solver.volume.local(u)                     # (n, 2k) local DOFs
    uh_r = np.einsum("pk,pk->p", pts.N, loc[:, 0::2])
    uh_z = np.einsum("pk,pk->p", pts.N, loc[:, 1::2])
    eu = np.sqrt(np.sum(w * ((uh_r - ur) ** 2 + uh_z ** 2)) / np.sum(w * ur ** 2))
    g = np.zeros_like(uh)
    g[:, 0], g[:, 4] = dur, hoop
    eg = np.sqrt(np.sum(w[:, None] * (uh - g) ** 2) / np.sum(w[:, None] * g ** 2))
    return {"error_L2": float(eu), "error_H1": float(eg)}


def _lame_odd_part_errors(run: dict, name: str, overrides: list[str]) -> dict:
    """:func:`lame_errors` of (u(p) - u(-p))/2, solving again with -p on the same
    discretization (module docstring); NaN errors when that run fails."""
    from .run import build_solver

    case = run["solver"].case
    i = next(k for k, bc in enumerate(case.boundary) if bc.where == "inner")
    flipped = load(name, overrides + [f"boundary.{i}.pressure={-case.boundary[i].pressure}"])
    disc = run["solver"].problem.disc
    minus = build_solver(flipped, disc.method, disc=disc)
    status, reason = minus.run()
    if status != "finished":
        nan = float("nan")
        return {"error": nan, "error_L2": nan, "error_H1": nan, "status": f"-p run {status}",
                "reason": reason}
    errors = lame_errors(run, 0.5 * (run["solver"].u - minus.u))
    return {**errors, "error": errors["error_L2"]}


def _variants(names: list[str] | None):
    return {k: v for k, v in VARIANTS.items() if names is None or k in names}


def study(problem: str, meshes: list[list[str]], variants: list[str] | None = None,
          reference: list[str] | None = None) -> dict:
    """Error and wall time of each variant on each mesh of ``problem``.

    ``problem`` is ``lame``, ``homogeneous`` or ``indentation``; ``meshes`` are
    override lists (one per refinement); ``reference`` (indentation) the overrides of
    the reference FEM run.
    """
    name = {"lame": "verify/lame_tube", "homogeneous": "verify/homogeneous_compression",
            "indentation": "indentation"}[problem]
    base = {"lame": ["solver.tol=1e-10", "efg.tol_constraint=1e-12",
                     "contact.max_augmentations=400"],
            "homogeneous": ["solver.tol=1e-10"],
            "indentation": []}[problem]
    ref_force, ref_info = None, None
    if problem != "indentation":  # untimed: the first run pays imports and caches
        run_solver(load(name, base + meshes[0]), "fem")
    if problem == "indentation":
        r = run_solver(load(name, base + (reference or [])), "fem")
        ref_force = r["final_force"]
        ref_info = {"overrides": reference, "dofs": r["dofs"], "final_force": ref_force,
                    "wall": r["wall"], "status": r["status"]}
    rows = []
    for label, (method, extra) in _variants(variants).items():
        for mesh in meshes:
            case = load(name, base + mesh + extra)
            try:
                r = run_solver(case, method)
            except Exception as err:  # an unstable EFG set-up is a result, not a crash
                log.warning("  %s %s: %s", label, mesh, err)
                rows.append({"variant": label, "mesh": mesh, "status": "failed",
                             "reason": str(err), "error": float("nan"), "wall": float("nan")})
                continue
            r["solver"].case = case
            row = {"variant": label, "mesh": mesh, "dofs": r["dofs"], "wall": r["wall"],
                   "solve": r["solve"], "steps": r["steps"], "iterations": r["iterations"],
                   "status": r["status"], "reason": r["reason"]}
            if r["status"] != "finished":
                row["error"] = float("nan")
            elif problem == "lame":
                row.update(_lame_odd_part_errors(r, name, base + mesh + extra))
            elif problem == "homogeneous":
                from .metrics import analytic_force
                # at the top face's actual axial displacement (weighted mean of u_z over
                # its boundary points): the plate penetrates by up to tol_gap, which
                # would otherwise show up as a force error
                top = r["solver"].problem.disc.boundary["top"]
                d = -float(np.average(top.interpolate(r["solver"].u)[:, 1], weights=top.weight))
                fa = float(analytic_force(case, np.array([d]))[0])
                row["error"] = float(abs(r["final_force"] - fa) / abs(fa))
            else:
                row["final_force"] = r["final_force"]
                row["error"] = float("nan")   # set below, once the reference is known
            rows.append(row)
            log.info("  %-20s %6d DOFs: error %.3e, %.2f s", label, row["dofs"], row["error"],
                     row["wall"])
    if problem == "indentation":
        if not np.isfinite(ref_force or np.nan):
            # the reference run stopped: fall back to the finest finished FEM run here
            fem = [r for r in rows if r["variant"] == "FEM" and r["status"] == "finished"]
            if fem:
                best = max(fem, key=lambda r: r["dofs"])
                ref_force = best["final_force"]
                ref_info["fallback"] = {"mesh": best["mesh"], "dofs": best["dofs"],
                                        "final_force": ref_force}
        for r in rows:
            if r["status"] == "finished" and np.isfinite(ref_force or np.nan):
                r["error"] = float(abs(r["final_force"] - ref_force) / abs(ref_force))
    return {"problem": problem, "case": name, "rows": rows, "reference": ref_info}


def _finite(x) -> bool:
    return x is not None and bool(np.isfinite(x)) and x > 0


def fem_time_at_error(rows: list[dict], error: float) -> float:
    """FEM's wall time at ``error``, interpolated log-log between the two consecutive
    FEM runs (by time) whose errors bracket it; NaN outside FEM's range (no
    extrapolation). Where the FEM errors are not monotone the first bracket counts:
    the least time at which FEM reaches that error."""
    fem = sorted((r["wall"], r["error"]) for r in rows
                 if r["variant"] == "FEM" and _finite(r["error"]) and _finite(r["wall"]))
    for (t0, e0), (t1, e1) in zip(fem, fem[1:]):
        if min(e0, e1) <= error <= max(e0, e1) and e0 != e1:
            a = np.log(error / e0) / np.log(e1 / e0)
            return float(np.exp(np.log(t0) + a * np.log(t1 / t0)))
    return float("nan")


def equal_error_ratios(result: dict) -> list[dict]:
    """Each finished EFG run's wall time against FEM's at the same error
    (:func:`fem_time_at_error`): ratio > 1 means FEM gets there faster."""
    out = []
    for r in result["rows"]:
        if r["variant"] == "FEM" or not (_finite(r["error"]) and _finite(r["wall"])):
            continue
        t_fem = fem_time_at_error(result["rows"], r["error"])
        out.append({"variant": r["variant"], "mesh": r["mesh"], "dofs": r.get("dofs"),
                    "error": r["error"], "wall": r["wall"], "fem_wall": t_fem,
                    "ratio": r["wall"] / t_fem if np.isfinite(t_fem) else float("nan")})
    return out


def plot_study(result: dict, path) -> None:
    """Log-log figure: error against wall time, one line per variant."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.2))
    drawn = False
    for label in dict.fromkeys(r["variant"] for r in result["rows"]):
        # bench.json stores a missing error (NaN) as null
        rs = [r for r in result["rows"] if r["variant"] == label and _finite(r["error"])]
        if rs:
            drawn = True
            ax.loglog([r["wall"] for r in rs], [r["error"] for r in rs], "o-", label=label)
    from matplotlib.ticker import NullFormatter
    ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels overlap on short ranges
    ax.set_xlabel("wall time (s, set-up + solve)")
    ylabel = {"lame": "relative L2 error of u", "homogeneous": "relative error of the final force",
              "indentation": "relative error of the final force"}[result["problem"]]
    ax.set_ylabel(ylabel)
    title = result["case"]
    if result.get("reference"):
        title += f" (reference: FEM {result['reference']['dofs']} DOFs)"
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if drawn:  # outside the axes: the curves fill the whole plot
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

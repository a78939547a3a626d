"""Whole solver runs for the benchmarks: wall time, steps, iterations, final force.

Runs are made in memory (no fields, no checkpoints) with the same objects as
:func:`compare.run.run_method`, so the EFG/FEM ratios compare the solvers alone.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from .bench_common import load
from .run import time_split
from .bench_timing import build_solver

log = logging.getLogger(__name__)


def run_solver(case, method: str) -> dict:
    """Run ``case`` with ``method``; set-up and solve wall times, steps, iterations, curve.

    Returns
    -------
    dict: method, status, reason, dofs, setup, solve, wall (= setup + solve), steps,
    iterations, t, displacement, force (per converged step), final_force,
    factorizations, time_split (run.json's, with no output written), solver.
    """
    solver, setup = build_solver(case, method)
    t0 = time.perf_counter()
    status, reason = solver.run()
    solve = time.perf_counter() - t0
    h = solver.history
    out = {"method": method, "status": status, "reason": reason, "dofs": solver.ndofs,
           "setup": setup, "solve": solve, "wall": setup + solve, "steps": solver.step,
           "iterations": solver.total_iterations, "t": [r.t for r in h],
           "displacement": [r.displacement for r in h], "force": [r.force for r in h],
           "final_force": h[-1].force if h and status == "finished" else float("nan"),
           "factorizations": solver.linear.stats["factorizations"],
           "time_split": time_split(solver, setup, 0.0, setup + solve),  # no output
           "solver": solver}
    log.info("  %s %-22s %6d DOFs: %s, %d steps, %d iterations, %.2f s (set-up %.2f s), "
             "final force %.5g N", method.upper(), case.case.name, out["dofs"], status,
             out["steps"], out["iterations"], out["wall"], setup, out["final_force"])
    return out


_warmed: set[str] = set()


def warm_up(*methods: str) -> None:
    """Run a tiny case once per method and process, untimed: the first run in a process
    pays for loading the compiled kernels and the solver libraries (measured: FEM's
    uniaxial case 1.84 s first, 0.57 s after), which would otherwise fall on whichever
    timed run comes first."""
    for method in methods:
        if method not in _warmed:
            log.info("  warm-up (untimed):")
            run_solver(load("uniaxial_compression", ["mesh.divisions=[2, 4]"]), method)
            _warmed.add(method)


def strip(run: dict) -> dict:
    """A run without the solver object and the per-step arrays (for bench.json)."""
    return {k: v for k, v in run.items()
            if k not in ("solver", "t", "displacement", "force")}


def case_ratios(cases: dict[str, list[str]], efg_overrides: list[str] | None = None) -> dict:
    """EFG/FEM wall-time ratio per case: ``cases`` maps a case name to its overrides."""
    warm_up("fem", "efg")
    out = {}
    for name, overrides in cases.items():
        case = load(name, overrides)
        fem = run_solver(case, "fem")
        efg = run_solver(load(name, overrides + list(efg_overrides or [])), "efg")
        out[name] = {"overrides": overrides, "fem": strip(fem), "efg": strip(efg),
                     "efg_to_fem_time": efg["wall"] / fem["wall"],
                     "efg_to_fem_solve": efg["solve"] / fem["solve"],
                     "force_difference": abs(efg["final_force"] - fem["final_force"])
                     / abs(fem["final_force"])}
        log.info("  %s: EFG/FEM wall time %.2f", name, out[name]["efg_to_fem_time"])
    return out


def load_stepping(cases: dict[str, list[str]], fine_steps: int, method: str = "fem") -> dict:
    """Adaptive stepping (the case's own) against a run of ``fine_steps`` equal steps.

    The fine run has fixed equal steps (no cutback). If it stops early, both runs are
    compared at the last time both reached (``compared_at_t``; the adaptive steps land
    on the output times k/outputs).

    Returns per case: adaptive_steps, adaptive_iterations, adaptive_wall, fine_steps,
    fine_wall, adaptive_error_vs_fine = |F_adaptive(1) - F_fine(1)| / |F_fine(1)|.
    """
    warm_up(method)
    out = {}
    for name, overrides in cases.items():
        adaptive = run_solver(load(name, overrides), method)
        fine = run_solver(load(name, overrides + [f"loading.steps={fine_steps}",
                                                  "loading.adaptive=false",
                                                  f"loading.max_steps={max(2000, fine_steps)}"]),
                          method)
        ta, tf = np.array(adaptive["t"]), np.array(fine["t"])
        common = [t for t in ta if np.any(np.abs(tf - t) < 1e-9)]
        t_cmp = max(common) if common else float("nan")
        err = float("nan")
        if common:
            fa = adaptive["force"][int(np.argmin(np.abs(ta - t_cmp)))]
            ff = fine["force"][int(np.argmin(np.abs(tf - t_cmp)))]
            err = abs(fa - ff) / abs(ff)
        out[name] = {"method": method, "overrides": overrides,
                     "adaptive_steps": adaptive["steps"],
                     "adaptive_iterations": adaptive["iterations"],
                     "adaptive_wall": adaptive["wall"], "adaptive_force": adaptive["final_force"],
                     "fine_steps": fine["steps"], "fine_iterations": fine["iterations"],
                     "fine_wall": fine["wall"], "fine_force": fine["final_force"],
                     "adaptive_error_vs_fine": float(err), "compared_at_t": t_cmp,
                     "adaptive_status": adaptive["status"], "fine_status": fine["status"],
                     "adaptive_reason": adaptive["reason"], "fine_reason": fine["reason"]}
        log.info("  %s: adaptive %d steps, fixed %d steps, force difference %.2e at t = %.3g",
                 name, adaptive["steps"], fine["steps"], err, t_cmp)
    return out


def efg_levers(name: str, overrides: list[str], variants: dict[str, list[str]]) -> dict:
    """EFG cost levers on one case at the FEM's DOFs: each variant's wall time and answer.

    FEM runs once with ``overrides``; each EFG variant adds its own overrides (basis,
    support factor, modified Newton, load stepping...). Per variant: the run's figures,
    the support statistics of its volume points (neighbours, row width, tangent
    non-zeros per DOF), ``efg_to_fem_time`` and ``force_difference`` (final force
    relative to FEM's). A variant that changes the load stepping (``loading.*``) changes
    FEM's answer and cost too, so FEM also runs with it (``fem_same_loading``, and
    ``efg_to_fem_time_same_loading``): whether EFG tolerates larger steps than FEM.
    """
    from efg.discretization import support_statistics

    warm_up("fem", "efg")
    fem = run_solver(load(name, overrides), "fem")
    rows = {}
    for label, extra in variants.items():
        try:
            efg = run_solver(load(name, overrides + extra), "efg")
        except ValueError as err:  # an unstable support is refused before any solve
            rows[label] = {"overrides": extra, "status": "rejected", "reason": str(err)}
            continue
        stats = support_statistics(efg["solver"].problem.disc)
        rows[label] = {"overrides": extra, **strip(efg), **stats,
                       "efg_to_fem_time": efg["wall"] / fem["wall"],
                       "force_difference": (efg["final_force"] - fem["final_force"])
                       / abs(fem["final_force"])}
        loading = [o for o in extra if o.startswith("loading.")]
        if loading:
            same = run_solver(load(name, overrides + loading), "fem")
            rows[label]["fem_same_loading"] = strip(same)
            rows[label]["efg_to_fem_time_same_loading"] = efg["wall"] / same["wall"]
        log.info("  EFG %-28s EFG/FEM wall time %.2f, force difference %+.2e", label,
                 rows[label]["efg_to_fem_time"], rows[label]["force_difference"])
    return {"case": name, "overrides": overrides, "fem": strip(fem), "variants": rows}

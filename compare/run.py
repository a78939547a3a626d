"""Run a case with FEM, EFG or both on identical DOFs, writing results step by step."""

from __future__ import annotations

import logging
import signal
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

METHODS = ("fem", "efg")


def build_discretization(case, mesh, method: str):
    """The FEM or EFG discretization of ``mesh`` (the EFG nodes are the TRI6 nodes)."""
    if method == "fem":
        from foamfe.fem import fem_discretization
        return fem_discretization(mesh)
    from efg import efg_discretization
    return efg_discretization(mesh, basis=case.efg.basis, support_factor=case.efg.support_factor)


class _Terminated(Exception):
    """SIGTERM, handled like Ctrl-C."""


def _raise_terminated(signum, frame):
    raise _Terminated()


def _progress(quiet: bool):
    """A tqdm bar over t in [0, 1] on a terminal, else None."""
    if quiet or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=1.0, unit="t", bar_format="{l_bar}{bar}| t={n:.3f} [{elapsed}<{remaining}]")


def point_fields(state) -> dict[str, np.ndarray]:
    """Per-volume-point fields written to the snapshots."""
    return {"q": state.q, "p": state.p, "eps_v_p": state.eps_v_p, "rho_rel": state.rho_rel}


def run_method(case, method: str, mesh, out: Path, quiet: bool = False,
               restart: Path | None = None) -> dict:
    """Run one method; returns its run.json summary (status finished|stopped|interrupted)."""
    from foamfe.case import build_material
    from foamfe.output import RunWriter
    from foamfe.problem import build_problem, solver_settings
    from foamfe.solver import Solver

    t0 = time.perf_counter()
    disc = build_discretization(case, mesh, method)
    material = build_material(case)
    solver = Solver(build_problem(case, disc, material), solver_settings(case))
    writer = RunWriter(out, disc, method, restart=restart is not None)
    wall0 = 0.0
    if restart is not None:
        data = writer.load_checkpoint()
        if data is None:
            raise FileNotFoundError(f"{out / method}: no checkpoint to restart from")
        solver.restore(data)
        wall0 = float(data.get("wall_time", 0.0))
    summary = {"method": method, "status": "running", "reason": "", "steps": solver.step,
               "newton_iterations": solver.total_iterations, "wall_time": wall0,
               "dofs": disc.ndofs, "cells": len(mesh.cells), "points": disc.volume.size}
    writer.write_summary(summary)
    if restart is None:
        writer.write_fields(0.0, solver.u, point_fields(solver.state))
    every = case.output.checkpoint_every
    bar = _progress(quiet)

    def on_step(rec):
        wall = wall0 + time.perf_counter() - t0
        writer.write_step({"t": rec.t, "displacement": rec.displacement, "force": rec.force,
                           "newton_iters": rec.iterations, "wall_time": wall, "step": rec.step,
                           "dt": rec.dt})
        if rec.output and case.output.fields:
            writer.write_fields(rec.t, solver.u, point_fields(solver.state))
        if every and rec.step % every == 0:
            writer.save_checkpoint({**solver.checkpoint(), "wall_time": wall})
        summary.update(steps=rec.step, newton_iterations=solver.total_iterations, wall_time=wall)
        if bar is not None:
            bar.update(rec.t - bar.n)

    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        status, reason = solver.run(on_step)
    except (KeyboardInterrupt, _Terminated):
        status, reason = "interrupted", f"interrupted at t = {solver.t:.6g} (last converged step)"
    finally:
        signal.signal(signal.SIGTERM, previous)
        if bar is not None:
            bar.close()
    summary.update(status=status, reason=reason, wall_time=wall0 + time.perf_counter() - t0)
    if status != "finished":
        writer.save_checkpoint({**solver.checkpoint(), "wall_time": summary["wall_time"]})
    writer.write_summary(summary)
    (log.info if status == "finished" else log.warning)(
        "%s: %s (%s) — %d steps, %d Newton iterations, %.2f s, %d DOFs", method.upper(),
        status, reason, summary["steps"], summary["newton_iterations"], summary["wall_time"],
        summary["dofs"])
    return summary


def run_case(case, methods=METHODS, out: Path | None = None, quiet: bool = False,
             restart: Path | None = None) -> int:
    """Run ``case`` with each method; exit status 0 (all finished) or 1 (stopped early)."""
    from foamfe.case import build_mesh, case_to_toml
    from foamfe.output import write_case_toml

    out = Path(restart or out or Path("results") / case.case.name)
    out.mkdir(parents=True, exist_ok=True)
    write_case_toml(out, case_to_toml(case))
    mesh = build_mesh(case)
    summaries = {}
    for method in methods:
        summaries[method] = run_method(case, method, mesh, out, quiet, restart)
        if summaries[method]["status"] == "interrupted":
            return 1
    from compare.plots import plot_run
    plot_run(out)
    return 0 if all(s["status"] == "finished" for s in summaries.values()) else 1

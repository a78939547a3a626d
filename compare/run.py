"""Run a case with FEM, EFG or both on identical DOFs, writing results step by step.

Robustness contract (INTERFACE.md): whatever happens — Newton failure, SIGINT, SIGTERM —
the files in ``DIR/<method>/`` describe the same converged step: ``curve.csv`` holds one
row per converged step, ``fields.pvd`` only complete snapshots, ``checkpoint.npz`` the
state of the last row and ``run.json`` the status (finished | stopped | interrupted).
Signals are deferred while a step's results are written, so a step is either fully on
disk or not at all; ``--restart DIR`` resumes from the checkpoint and reproduces the
uninterrupted run.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from compare.metrics import METHODS, has_results
from foamfe.compat import tomllib

log = logging.getLogger(__name__)


#: Case sections that may change between a run and its restart (numerical controls
#: only); anything else would make the checkpoint belong to another problem.
RESTART_MUTABLE = ("case", "loading", "solver", "output")


def build_discretization(case, mesh, method: str):
    """The FEM or EFG discretization of ``mesh`` (the EFG nodes are the TRI6 nodes)."""
    if method == "fem":
        from foamfe.fem import fem_discretization
        return fem_discretization(mesh)
    from efg import EFGStabilityError, efg_discretization
    from foamfe.case import CaseError
    try:
        return efg_discretization(mesh, basis=case.efg.basis,
                                  support_factor=case.efg.support_factor,
                                  integration=case.efg.integration,
                                  vci_order=None if case.efg.vci_order == "auto"
                                  else case.efg.vci_order,
                                  cell_points=case.efg.quadrature,
                                  edge_points=case.efg.edge_quadrature)
    except EFGStabilityError as err:  # invalid input: exit 2 with the diagnosis
        raise CaseError(case.source, "efg.support_factor", str(err),
                        "a support that covers every integration point") from None


class _Terminated(Exception):
    """SIGTERM, handled like Ctrl-C."""


class SignalGuard:
    """SIGINT/SIGTERM as exceptions, deferred inside :meth:`deferred` sections.

    Outside a deferred section SIGINT raises ``KeyboardInterrupt`` and SIGTERM
    ``_Terminated`` at once (so a long Newton iteration is interrupted); inside one the
    signal is remembered and raised when the outermost section ends, so the section
    (writing one step's results) is never torn. Handlers can only be installed in the
    main thread; elsewhere the guard does nothing.
    """

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)):
        self.signals = signals
        self.depth = 0
        self.pending: int | None = None
        self._previous: dict = {}

    def _handler(self, signum, frame):
        if self.depth > 0:
            self.pending = signum
            return
        self._raise(signum)

    @staticmethod
    def _raise(signum):
        if signum == signal.SIGINT:
            raise KeyboardInterrupt()
        raise _Terminated()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._previous[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()
        return False

    @contextlib.contextmanager
    def deferred(self):
        """A section that signals cannot tear; a signal received inside is raised at
        its end (unless another exception is already propagating)."""
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        if self.depth == 0 and self.pending is not None:
            signum, self.pending = self.pending, None
            self._raise(signum)


def _progress(quiet: bool):
    """A tqdm bar over t in [0, 1] on a terminal, else None."""
    if quiet or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=1.0, unit="t", bar_format="{l_bar}{bar}| t={n:.3f} [{elapsed}<{remaining}]")


def point_fields(solver) -> dict[str, np.ndarray]:
    """Per-volume-point fields written to the snapshots: q, p, eps_v_p, rho_rel and the
    ellipticity indicator of the last converged tangent
    (:func:`foamfe.material.localization.ellipticity`: <= 0 where it has lost
    ellipticity, i.e. where the model localizes)."""
    state = solver.state
    return {"q": state.q, "p": state.p, "eps_v_p": state.eps_v_p, "rho_rel": state.rho_rel,
            "ellipticity": solver.committed_ellipticity()}


def node_fields(solver) -> dict[str, np.ndarray] | None:
    """Nodal fields of the snapshots: the contact pressure t_N where there is contact."""
    if not solver.problem.terms:
        return None
    from foamfe.contact.term import normal_traction_at_nodes
    t_N = normal_traction_at_nodes(solver.problem.terms, solver.problem.disc.nnodes)
    return None if t_N is None else {"t_N": t_N}


def obstacle_loads(solver) -> dict[str, float]:
    """curve.csv's ``force_<name>``: the load on each obstacle along its motion (N, total
    over 2 pi) when there are several; ``force`` is the first one's."""
    terms = [t for t in solver.problem.terms if hasattr(t, "obstacle")]
    return {f"force_{t.obstacle.name}": t.load() for t in terms} if len(terms) > 1 else {}


def check_environment(case) -> None:
    """Raise :class:`~foamfe.case.CaseError` for a case this machine cannot run: a
    ``solver.linear_solver = "pardiso"`` without a pypardiso that loads."""
    from foamfe.case import CaseError
    from foamfe.linsolve import pardiso_available

    if case.solver.linear_solver == "pardiso" and not pardiso_available():
        raise CaseError(case.source, "solver.linear_solver", "'pardiso', but pypardiso is "
                        "not installed here or does not load",
                        "'auto' or 'superlu' (or pip install pypardiso)")


def build_solver(case, method: str, mesh=None, disc=None):
    """The :class:`foamfe.solver.Solver` of ``case`` with ``method``: on ``disc`` if
    given, else on the discretization of ``mesh`` (default: the case's mesh)."""
    from foamfe.case import build_material, build_mesh
    from foamfe.problem import build_problem, solver_settings
    from foamfe.solver import Solver

    check_environment(case)
    if disc is None:
        disc = build_discretization(case, build_mesh(case) if mesh is None else mesh, method)
    return Solver(build_problem(case, disc, build_material(case)), solver_settings(case))


def _frozen(data: dict) -> dict:
    """A deep copy of checkpoint data (the solver may reuse its arrays)."""
    return {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
            for k, v in data.items()}


def _signal_name(err: BaseException) -> str:
    return "SIGINT" if isinstance(err, KeyboardInterrupt) else "SIGTERM"


class _Recorder:
    """One method's results on disk as its run goes (the contract of this module): the
    run.json summary, the checkpoint of the last written row and the seconds spent
    writing. Call each method inside a :meth:`SignalGuard.deferred` section."""

    def __init__(self, case, method: str, solver, out: Path, restart: bool, t0: float,
                 setup: float):
        from foamfe.kernels import compiled_module
        from foamfe.output import RunWriter

        self.case, self.solver, self.t0, self.setup = case, solver, t0, setup
        disc = solver.problem.disc
        self.writer = RunWriter(out, disc, method, restart=restart)
        data = self.writer.load_checkpoint() if restart else None
        self.wall0 = 0.0  # wall time before the restart
        if data is not None:
            if np.shape(data["u"]) != (disc.ndofs,):
                raise ValueError(f"{self.writer.checkpoint_path}: {np.shape(data['u'])} "
                                 f"displacements for {disc.ndofs} DOFs (another case?)")
            solver.restore(data)
            self.wall0 = float(data.get("wall_time", 0.0))
            log.info("%s: restarting at step %d, t = %.6g", method.upper(), solver.step,
                     solver.t)
        kernels = "numba" if compiled_module("foamfe.assembly_kernel") is not None else "numpy"
        self.summary = {"method": method, "status": "running", "reason": "",
                        "steps": solver.step, "newton_iterations": solver.total_iterations,
                        "wall_time": self.wall0, "dofs": disc.ndofs,
                        "cells": len(disc.mesh.cells), "points": disc.volume.size,
                        "linear_solver": solver.linear.kind, "kernels": kernels}
        t_out = time.perf_counter()
        self.writer.write_summary(self.summary)
        if data is None and case.output.fields:
            self._snapshot()   # t = 0, the reference configuration
        self.committed = _frozen(solver.checkpoint())  # the state of the last curve row
        self.output = time.perf_counter() - t_out     # seconds spent writing results

    def _snapshot(self) -> None:
        s = self.solver
        self.writer.write_fields(s.t, s.u, point_fields(s), node_fields(s))

    def _times(self, now: float) -> dict:
        wall = self.wall0 + now - self.t0
        return dict(wall_time=wall, **self.solver.linear.stats,
                    time_split=time_split(self.solver, self.setup, self.output, wall))

    def step(self, rec) -> None:
        """Write a converged step: its curve row, then (and only then) its checkpoint,
        a snapshot at output times, a restart file every ``checkpoint_every`` steps."""
        t_out = time.perf_counter()
        row = {"t": rec.t, "displacement": rec.displacement, "force": rec.force,
               "newton_iters": rec.iterations, "wall_time": self.wall0 + t_out - self.t0,
               "step": rec.step, "dt": rec.dt}
        if self.case.solver.stabilization > 0:
            row.update(viscous=rec.viscous, viscous_work=rec.viscous_work)
        row.update(obstacle_loads(self.solver))
        self.writer.write_step(row)
        self.committed = _frozen(self.solver.checkpoint())
        self.summary.update(steps=rec.step, newton_iterations=self.solver.total_iterations)
        if rec.output and self.case.output.fields:
            self._snapshot()
        every = self.case.output.checkpoint_every
        if every and rec.step % every == 0:
            self.writer.save_checkpoint({**self.committed, "wall_time": row["wall_time"]})
        now = time.perf_counter()
        self.output += now - t_out
        self.summary.update(self._times(now))

    def finish(self, status: str, reason: str, kernels_compiled: int) -> None:
        """The final summary, the checkpoint of the last converged state (at a finish
        only if ``checkpoint_every`` > 0) and, on any end but 'finished', its snapshot."""
        summary, solver = self.summary, self.solver
        summary.update(status=status, reason=reason, kernels_compiled=kernels_compiled,
                       **self._times(time.perf_counter()))
        # the state of the last row (to resume from, unless finished), before anything else
        if status != "finished" or self.case.output.checkpoint_every:
            self.writer.save_checkpoint({**self.committed, "wall_time": summary["wall_time"]})
        at_last_row = float(self.committed["t"]) == solver.t  # not after a failed write
        try:
            if at_last_row:
                summary["lost_ellipticity_points"] = lost_ellipticity(solver)
            snaps = self.writer.snapshots()
            if status != "finished" and self.case.output.fields and solver.step \
                    and at_last_row and (not snaps or snaps[-1][0] < solver.t):
                self._snapshot()  # where the run stopped
        except Exception:
            if status != "failed":
                raise
            log.exception("%s: the last snapshot failed too", summary["method"].upper())
        self.writer.write_summary(summary)


def run_method(case, method: str, mesh, out: Path, quiet: bool = False,
               restart: Path | None = None, prebuilt: tuple | None = None) -> dict:
    """Run one method; returns its run.json summary (status finished|stopped|interrupted|
    failed: an unexpected exception, logged with its traceback).

    ``prebuilt`` is (discretization of ``mesh``, seconds, numba kernels compiled) of a
    discretization built beforehand (:func:`prebuild`), counted in the set-up and wall
    times and the compiled kernels; without it the discretization is built here.

    With ``restart`` the solver resumes from ``DIR/<method>/checkpoint.npz`` (rows and
    snapshots after it are dropped); without a checkpoint the method starts afresh.
    The checkpoint written on a stop or an interruption is the state of the last
    converged step, i.e. of the last row of ``curve.csv``.
    """
    from foamfe.kernels import compiled_in_this_process

    disc, seconds, compiled = prebuilt or (None, 0.0, 0)
    t0 = time.perf_counter() - seconds
    compiled0 = compiled_in_this_process() - compiled
    with SignalGuard() as guard:
        try:
            solver = build_solver(case, method, mesh, disc)
        except (KeyboardInterrupt, _Terminated) as err:
            name = _signal_name(err)
            log.warning("%s: %s while setting up; nothing written", method.upper(), name)
            return {"method": method, "status": "interrupted", "reason": f"{name} during "
                    "set-up", "steps": 0, "newton_iterations": 0, "wall_time": 0.0, "dofs": 0}
        with guard.deferred():
            recorder = _Recorder(case, method, solver, out, restart is not None, t0,
                                 time.perf_counter() - t0)
        summary = recorder.summary
        bar = _progress(quiet)

        def on_step(rec):
            with guard.deferred():
                recorder.step(rec)
            if bar is not None:
                bar.update(rec.t - bar.n)

        try:
            status, reason = solver.run(on_step)
        except (KeyboardInterrupt, _Terminated) as err:
            status = "interrupted"
            reason = (f"{_signal_name(err)} at t = {solver.t:.6g}; resume from the last "
                      f"converged step (step {summary['steps']}) with --restart")
        except Exception as err:  # a defect: keep what was computed and say where it broke
            log.exception("%s: internal error", method.upper())
            status = "failed"
            reason = (f"internal error after step {summary['steps']} (t = "
                      f"{float(recorder.committed['t']):.6g}): {type(err).__name__}: "
                      f"{err}; the results up to that step are kept (please report this "
                      "with the case)")
        finally:
            if bar is not None:
                bar.close()
        with guard.deferred():
            recorder.finish(status, reason, compiled_in_this_process() - compiled0)
    (log.info if status == "finished" else log.warning)(
        "%s: %s (%s) — %d steps, %d Newton iterations, %.2f s, %d DOFs", method.upper(),
        status, reason, summary["steps"], summary["newton_iterations"], summary["wall_time"],
        summary["dofs"])
    if "time_split" in summary:
        log.info("%s: time (s) %s", method.upper(), ", ".join(
            f"{k} {v:.3g}" for k, v in summary["time_split"].items()))
    return summary


def time_split(solver, setup: float, output: float, wall: float) -> dict[str, float]:
    """run.json's ``time_split``: the wall seconds of each part of the solve
    (:attr:`foamfe.solver.Solver.timings`), of this process's set-up (discretization and
    problem) and of its writing of curve rows, fields and checkpoints up to the last
    step, and ``other``, the rest of ``wall``: stepping and commits, the set-up and
    output of the earlier processes of a restarted run."""
    split = {"setup": setup, "output": output, **solver.timings}
    split["other"] = wall - sum(split.values())
    return split


def lost_ellipticity(solver) -> int:
    """Volume points whose last converged tangent has lost ellipticity (Rice's
    criterion, :func:`foamfe.material.localization.ellipticity` <= 0): where they are,
    the quasi-static problem is ill-posed and the answer depends on the mesh."""
    return int(np.count_nonzero(solver.committed_ellipticity() <= 0))


def check_restart_case(out: Path, text: str) -> None:
    """Refuse a restart with a case that differs from ``DIR/case.toml`` outside the
    numerical controls :data:`RESTART_MUTABLE` (raises :class:`CaseError`)."""
    from foamfe.case import CaseError

    path = Path(out) / "case.toml"
    try:
        old = tomllib.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise CaseError(path, "--restart", f"unreadable ({type(err).__name__}: {err})",
                        "the case.toml a run wrote") from None
    new = tomllib.loads(text)
    changed = _changed_sections(old, new, RESTART_MUTABLE)
    if changed:
        raise CaseError("<command line>", "--restart",
                        f"the case differs from {path} in [{'], ['.join(changed)}]",
                        "the same case and --set options as the run being resumed "
                        f"(only [{'], ['.join(RESTART_MUTABLE)}] may change)")


def _changed_sections(old: dict, new: dict, ignored) -> list[str]:
    """The top-level sections of two parsed cases that differ, but for ``ignored``."""
    return sorted(k for k in set(old) | set(new) if k not in ignored and old.get(k) != new.get(k))


def _drop_results_of_another_case(out: Path, text: str) -> None:
    """Before a fresh run into ``out``: remove each method's results that belong to
    another case than ``text`` (``out/case.toml`` differs outside [case] and [output],
    and for FEM's results outside [efg] too; or is missing or unreadable), the methods
    about to run included (their set-up may still fail), so that ``out`` never holds,
    and a report never compares, two cases."""
    import shutil

    path = Path(out) / "case.toml"
    try:
        old = tomllib.loads(path.read_text())
    except (OSError, ValueError):   # none, or not one of ours: nothing in it can be trusted
        old = None
    new = tomllib.loads(text)
    for method in METHODS:
        d = Path(out) / method
        if not has_results(d):
            continue
        ignored = {"case", "output"} | ({"efg"} if method == "fem" else set())
        if old is not None and not _changed_sections(old, new, ignored):
            continue
        log.warning("%s: removing %s, the results of another case (%s)", method.upper(), d,
                    path)
        shutil.rmtree(d)


def _finished_summary(out: Path, method: str) -> dict | None:
    """The run.json of a method that already finished in ``out``, else None."""
    path = Path(out) / method / "run.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return summary if summary.get("status") == "finished" else None


def prebuild(case, mesh, method: str) -> tuple:
    """(discretization, seconds, numba kernels compiled) of ``method`` on ``mesh``, built
    under a :class:`SignalGuard` (SIGINT/SIGTERM raise; nothing is written)."""
    from foamfe.kernels import compiled_in_this_process

    t, compiled = time.perf_counter(), compiled_in_this_process()
    with SignalGuard():
        disc = build_discretization(case, mesh, method)
    return disc, time.perf_counter() - t, compiled_in_this_process() - compiled


def _resume_hint(out: Path, methods) -> int:
    """Say how to resume an interrupted run (the exit status 1 of a stop)."""
    method = "" if list(methods) == list(METHODS) else f" --method {methods[0]}"
    log.warning("resume with: python -m compare run %s --restart %s%s",
                Path(out) / "case.toml", out, method)
    return 1


def run_case(case, methods=METHODS, out: Path | None = None, quiet: bool = False,
             restart: Path | None = None) -> int:
    """Run ``case`` with each method; exit status 0 (all finished) or 1 (stopped early,
    interrupted or failed). With ``restart`` methods that finished are kept as they are and
    the others resume from their checkpoints."""
    from foamfe.case import build_mesh, case_to_toml
    from foamfe.output import write_case_toml

    out = Path(restart or out or Path("results") / case.case.name)
    text = case_to_toml(case)
    if restart is not None:
        check_restart_case(out, text)
    done = {m: _finished_summary(out, m) if restart is not None else None for m in methods}
    # the last input checks come before anything is written or run: the machine's, and
    # EFG's set-up (every point covered by enough nodes, well-conditioned moments)
    check_environment(case)
    mesh = build_mesh(case)
    built = {}
    if "efg" in methods and done["efg"] is None:
        try:
            built["efg"] = prebuild(case, mesh, "efg")
        except (KeyboardInterrupt, _Terminated) as err:
            log.warning("EFG: %s while setting up; nothing written", _signal_name(err))
            return 1
    if restart is None:
        _drop_results_of_another_case(out, text)
    out.mkdir(parents=True, exist_ok=True)
    write_case_toml(out, text)
    summaries = {}
    for method in methods:
        if done[method] is not None:
            log.info("%s: already finished in %s; kept", method.upper(), out)
            summaries[method] = done[method]
            continue
        try:
            summaries[method] = run_method(case, method, mesh, out, quiet, restart,
                                           built.pop(method, None))
        except (KeyboardInterrupt, _Terminated):  # a signal just after the last write
            log.warning("%s: interrupted after its results were written", method.upper())
            return _resume_hint(out, methods)
        if summaries[method]["status"] == "interrupted":
            return _resume_hint(out, methods)
    from compare.plots import plot_run
    from foamfe.case import CaseError
    try:
        plot_run(out)
    except CaseError as err:   # the runs' own results are complete; say what went wrong
        log.warning("figures and report skipped: %s", err)
    except KeyboardInterrupt:
        log.warning("interrupted while drawing the figures; the results are complete, and "
                    "`python -m compare plot %s` draws them", out)
        return 1
    return 0 if all(s["status"] == "finished" for s in summaries.values()) else 1

"""Load stepping, Newton's method, cutback and augmented-Lagrangian loops.

The global problem is R(u, t) = f_int(u) + sum_terms f_term(u, t) = 0 on the free DOFs,
with essential conditions either eliminated (interpolating methods: FEM) or imposed by
boundary terms (EFG). State (material, multipliers, friction history) is committed only
when a step has converged; a failed step leaves no trace.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import scipy.sparse as sp

from .assembly import Assembly, PointOperator
from .discretization import Discretization
from .linsolve import LinearSolver
from .material.base import Material, MaterialState
from .material.localization import ellipticity

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolverSettings:
    """Load stepping and Newton settings (see the case file's [loading] and [solver])."""

    steps: int = 20             # initial number of increments over t in [0, 1]
    adaptive: bool = True       # grow after easy steps, cut back on failure
    outputs: int = 10           # field snapshots at t = k/outputs (steps land on them)
    max_steps: int = 2000       # converged steps before giving up
    min_step: float = 1e-6      # smallest increment of t before the run stops
    growth: float = 1.5         # increment growth after an easy step
    cutback: float = 0.5        # increment factor after a failed step
    max_increment: float = 1.0  # largest increment of t
    easy_iterations: int = 5    # a step that needed at most this many iterations is easy
    tol: float = 1e-6           # residual norm relative to the reaction norm
    max_iter: int = 25
    stall_iterations: int = 6   # fail when |R| has not halved within this many iterations
    stall_tol_factor: float = 10.0  # ...unless the best iterate is within this times tol
    line_search: bool = True
    linear_solver: str = "auto"
    max_augmentations: int = 20
    stabilization_adaptive: bool = True  # Problem.damping only after repeated failures
    tangent_every: int = 1      # new tangent every k Newton iterations (1: full Newton)
    krylov_reuse: int = 0       # LU factors kept as a Krylov preconditioner (0: off)


class StepFailed(Exception):
    """A step could not be completed; the reason says which check failed and where,
    ``where`` is that place (R, Z) in the reference configuration when there is one."""

    def __init__(self, reason: str, where: np.ndarray | None = None):
        super().__init__(reason)
        self.where = where


class Term(Protocol):
    """A boundary contribution (contact, constraint, pressure) through a point operator.

    ``evaluate`` returns the point force s (n, c) and its derivative C (n, c, c) with
    respect to the operator's point quantities y, so that the term adds
    ``sum_p w_p D_p^T s_p`` to the residual and ``sum_p w_p D_p^T C_p D_p`` to the tangent.
    """

    name: str
    operator: PointOperator

    def evaluate(self, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]: ...

    def augment(self, y: np.ndarray, t: float) -> bool: ...

    def commit(self) -> None: ...

    def rollback(self) -> None: ...

    def reaction(self) -> np.ndarray: ...


@dataclass
class Problem:
    r"""A discretized boundary value problem.

    fixed_dofs / fixed_values: DOFs eliminated with u = t * fixed_values (FEM only).
    terms: boundary terms (contact, EBC by augmented Lagrangian, pressure).
    monitor: maps (solver) -> (displacement, force) for the load-displacement curve.
    damping: (ndofs,) viscous stabilization coefficients c_i, or None (off): the
        residual gains the pseudo-viscous force :math:`c_i (u_i - u_{n,i}) / \Delta t`
        and the tangent :math:`c_i / \Delta t` on its diagonal (see
        :func:`foamfe.problem.stabilization_damping`).
    """

    disc: Discretization
    material: Material
    fixed_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    fixed_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    terms: list = field(default_factory=list)
    monitor: Callable | None = None
    damping: np.ndarray | None = None


@dataclass
class StepRecord:
    """What the solver reports after each converged step."""

    step: int
    t: float
    dt: float
    iterations: int
    residuals: list[float]
    displacement: float
    force: float
    output: bool
    viscous: float = 0.0       # |viscous force| / |internal force| (stabilization only)
    viscous_work: float = 0.0  # work of the viscous forces on the free DOFs so far (N mm, over 2 pi)


#: the parts of a solve that :attr:`Solver.timings` times
TIMED_PARTS = ("kinematics", "material", "boundary", "residual", "tangent", "linear")


class Solver:
    """Newton's method with adaptive load stepping for one :class:`Problem`.

    :attr:`timings` sums the wall seconds of each part of the solve over the run
    (:data:`TIMED_PARTS`: F at the points and its check, the material update, the
    boundary terms' forces and derivatives, the residual's assembly, the tangent's
    assembly with its free block, the linear solves), rejected line-search trials and
    failed steps included: what the run spent where.
    """

    def __init__(self, problem: Problem, settings: SolverSettings = SolverSettings()):
        self.problem = problem
        self.settings = settings
        disc = problem.disc
        self.ndofs = disc.ndofs
        self.volume = PointOperator.deformation_gradient(disc.volume)
        ops = {"volume": self.volume}
        ops.update({term.name: term.operator for term in problem.terms})
        self.assembly = Assembly(self.ndofs, ops)
        self.linear = LinearSolver(settings.linear_solver, settings.krylov_reuse)
        self.timings = dict.fromkeys(TIMED_PARTS, 0.0)
        self._timing: str | None = None  # the part being timed
        free = np.ones(self.ndofs, dtype=bool)
        free[problem.fixed_dofs] = False
        self.free = np.flatnonzero(free)
        self._free_block = self._submatrix_map(self.free)
        self.u = np.zeros(self.ndofs)
        self.du_last = np.zeros(self.ndofs)   # last converged increment (predictor)
        self.dt_last = 0.0
        self.t = 0.0
        self.dt = 1.0 / settings.steps
        self.step = 0
        self.total_iterations = 0
        self.state: MaterialState = problem.material.initial_state(disc.volume.size)
        self.f_int = np.zeros(self.ndofs)
        self.tangent: np.ndarray | None = None  # material dP/dF of the last converged step
        # the tangent of the last converged iterate, assembled on demand (Newton's own K)
        self._iterate_tangent = self._committed_K = None
        # plastic multipliers of the last converged step, and of the last evaluation: the
        # start of the material's local solves (over whole FEM runs 4.6 evaluations per
        # plastic point without them, 3.1-3.4 with them; returnmap.solve_local)
        self.multiplier: np.ndarray | None = None
        self._guess: np.ndarray | None = None
        self._ellipticity: np.ndarray | None = None  # its indicator, once asked for
        self.history: list[StepRecord] = []
        self.viscous = self.viscous_work = 0.0
        # share of Problem.damping in use (see _adapt_stabilization)
        self.damping_scale = 0.0 if settings.stabilization_adaptive else 1.0
        if problem.damping is not None:  # CSR positions of the diagonal, for c / dt
            a = self.assembly
            rows = np.repeat(np.arange(self.ndofs), np.diff(a.indptr))
            self._diagonal = np.flatnonzero(a.indices == rows)
            assert len(self._diagonal) == self.ndofs, "the pattern lacks diagonal entries"

    @contextlib.contextmanager
    def _timed(self, part: str):
        """Add the block's wall time to ``timings[part]``; parts never nest, so none
        is counted twice."""
        if self._timing is not None:
            raise RuntimeError(f"timing {part!r} inside {self._timing!r} would count it twice")
        self._timing, t0 = part, time.perf_counter()
        try:
            yield
        finally:
            self.timings[part] += time.perf_counter() - t0
            self._timing = None

    # --- residual and tangent -------------------------------------------------------
    def _submatrix_map(self, keep: np.ndarray):
        """Positions in the global CSR data of the block K[keep][:, keep], computed once
        (the pattern is fixed), so each iteration extracts it by one gather."""
        a = self.assembly
        tagged = sp.csr_matrix((np.arange(1, a.nnz + 1, dtype=float), a.indices, a.indptr),
                               shape=(self.ndofs,) * 2)[keep][:, keep]
        return (tagged.data.astype(np.int64) - 1, tagged.indices, tagged.indptr,
                bool(tagged.has_sorted_indices))

    def _free_part(self, K: sp.csr_matrix) -> sp.csr_matrix:
        """K[free][:, free] by one gather (K itself when no DOF is fixed: EFG's
        essential conditions are boundary terms, and the copy took 2.4 ms an iteration
        on the indentation)."""
        if len(self.free) == self.ndofs:
            return K
        pos, indices, indptr, is_sorted = self._free_block
        n = len(self.free)
        with self._timed("tangent"):
            Kf = sp.csr_matrix((K.data[pos], indices, indptr), shape=(n, n))
        Kf.has_sorted_indices = is_sorted
        return Kf

    def _evaluate(self, u: np.ndarray, t: float, dt: float | None = None):
        """Residual, tangent and the reaction norm at (u, t); raises StepFailed.

        ``dt`` is the increment that the material's rate and the pseudo-viscous term
        see, t minus the last converged time unless given.

        The tangent is returned as a function that assembles it on first call: most
        evaluations (converged iterates, rejected line-search trials) never need it,
        and for EFG the assembly of K is the largest cost of an iteration.
        """
        with self._timed("kinematics"):
            F = self.volume.apply(u)
            # each factor of J = det_RZ(F) F_thth: their product is > 0 when both are < 0
            factor = np.minimum(F[:, 0] * F[:, 3] - F[:, 1] * F[:, 2], F[:, 4])
        if not np.all(factor > 0):
            i = int(np.argmin(factor))
            pts = self.problem.disc.volume
            raise StepFailed(f"inverted cell: det_RZ(F) or F_thth = {factor[i]:.3g} <= 0 at "
                             f"point {i} (R = {pts.R[i]:.4g}, Z = {pts.Z[i]:.4g})", pts.X[i])
        dt = t - self.t if dt is None else dt
        with self._timed("material"):
            upd = self.problem.material.update(F, self.state, tangent=True, dt=dt,
                                               guess=self._guess)
        if np.any(upd.failed):
            i = int(np.flatnonzero(upd.failed)[0])
            pts = self.problem.disc.volume
            raise StepFailed(f"return mapping failed at {int(upd.failed.sum())} points "
                             f"(first: point {i}, R = {pts.R[i]:.4g}, Z = {pts.Z[i]:.4g})",
                             pts.X[i])
        self._guess = upd.multiplier
        vectors, term_matrices = self._boundary_terms(u, t)
        matrices = {"volume": upd.A, **term_matrices}
        with self._timed("residual"):
            f_int = self.assembly.vector({"volume": upd.P})
            f_ext = self.assembly.vector(vectors)  # what the boundary terms apply, as -forces
            R = f_int + f_ext
        c = self._damping
        damped = c is not None and dt > 0  # pseudo-viscous stabilization (none at dt = 0)
        if damped:
            R += c * (u - self.u) / dt

        def tangent() -> sp.csr_matrix:
            with self._timed("tangent"):
                K = self.assembly.matrix(matrices)
                if damped:
                    K.data[self._diagonal] += c / dt
            return K
        ref = max(np.linalg.norm(f_int[self.problem.fixed_dofs]), np.linalg.norm(f_ext),
                  self._force_floor)
        return R, functools.cache(tangent), upd, ref, f_int

    @property
    def _damping(self) -> np.ndarray | None:
        c = self.problem.damping
        return None if c is None or self.damping_scale == 0 else self.damping_scale * c

    @functools.cached_property
    def _force_floor(self) -> float:
        """A force far below any meaningful load: 1e-12 E(rho* = 1) V^(2/3)."""
        E = float(self.problem.material.youngs_modulus(np.ones(1))[0])
        return 1e-12 * E * self.problem.disc.volume.weight.sum() ** (2 / 3)

    # --- one Newton solve -----------------------------------------------------------
    def _line_search(self, u: np.ndarray, du: np.ndarray, t: float, rn: float):
        """Backtracking on the residual norm along the Newton direction ``du``.

        Armijo condition :math:`|R(u + \\alpha\\,du)| \\le (1 - c\\,\\alpha)\\,|R(u)|`
        (c = 1e-4), alpha = 1, 1/2, ..., 1/32; a trial that cannot be evaluated
        (inverted cell, failed return mapping) counts as rejected. If no alpha satisfies
        it, the trial with the smallest residual is taken even if it is above |R(u)|
        (near a kink of the residual, e.g. a contact or elastic/plastic status change,
        Newton often converges after one such step); :meth:`_newton` fails the step
        when the residual stagnates. Returns (alpha, evaluation at u + alpha du).
        """
        free = self.free
        best = None
        alpha = 1.0
        for _ in range(self.LS_TRIALS):
            try:
                trial = self._evaluate(u + alpha * du, t)
            except StepFailed:
                alpha *= 0.5
                continue
            r = np.linalg.norm(trial[0][free])
            if r <= (1.0 - 1e-4 * alpha) * rn:
                return alpha, trial
            if best is None or r < best[0]:
                best = (r, alpha, trial)
            alpha *= 0.5
        if best is None:
            raise StepFailed("line search: no trial point could be evaluated")
        return best[1], best[2]

    def _largest_residual(self, R: np.ndarray) -> tuple[str, np.ndarray]:
        """Where the failed solve left the largest residual (the "where" of a stop):
        its description and the node's reference position."""
        dof = int(self.free[np.argmax(np.abs(R[self.free]))])
        X = self.problem.disc.mesh.nodes[dof // 2]
        return (f"largest residual {R[dof]:.3g} N in u_{'rz'[dof % 2]} of node {dof // 2} "
                f"(R = {X[0]:.4g}, Z = {X[1]:.4g})"), X

    def _localization_note(self, where: np.ndarray | None) -> str:
        """How close the place of a stop is to the points whose last converged tangent
        has lost ellipticity (:func:`foamfe.material.localization.ellipticity`), as a
        clause for the stop reason ("" when none has or the stop names no place)."""
        if where is None:
            return ""
        lost = self.committed_ellipticity() <= 0
        if not lost.any():
            return ""
        d = np.hypot(*(self.problem.disc.volume.X[lost] - where).T).min()
        return (f"; {int(lost.sum())} points of the last converged state have lost "
                f"ellipticity, the nearest {d:.3g} mm from there (localization: the "
                f"quasi-static problem is ill-posed there, see the ellipticity field)")

    #: consecutive failed attempts of a step after which adaptive stabilization engages
    #: (one or two cutbacks are ordinary; a third means the path is hard to follow)
    STABILIZE_AFTER = 3

    #: halvings tried by the line search (alpha down to 1/32)
    LS_TRIALS = 6

    def _newton(self, u: np.ndarray, t: float):
        """Newton's method on the free DOFs at time t from the start value u.

        Converged when :math:`|R_{free}| \\le tol \\cdot ref` (ref: the reaction norm,
        see :meth:`_evaluate`). Fails (raises StepFailed, so the step is cut back) when
        the residual is not finite, diverges (1e3 times the first), did not drop below
        half its best value within ``stall_iterations`` iterations (stagnation: an
        active set or an elastic/plastic status cycling near a kink of the residual,
        which a smaller increment resolves), or after ``max_iter`` iterations.

        Relaxed acceptance (stated in the log): a stagnating solve whose best iterate has
        :math:`|R_{free}| \\le stall\\_tol\\_factor \\cdot tol \\cdot ref` returns that
        iterate instead of failing. Such a floor does not shrink with the increment (it
        comes from a cycling status near a kink, seen in the indentation case at
        2.6e-6 with tol 1e-6), so cutting back cannot remove it. The accepted residual
        is the last entry of the returned residual list.
        """
        s = self.settings
        residuals: list[float] = []
        R, K, upd, ref, f_int = self._evaluate(u, t)
        free = self.free
        best, best_it = np.inf, 0
        refresh = True  # the first iteration of a step always factorizes
        for it in range(s.max_iter + 1):
            rn = np.linalg.norm(R[free])
            residuals.append(rn / ref)
            if not np.isfinite(rn):
                raise StepFailed("the residual is not finite")
            if rn <= s.tol * ref:
                self._iterate_tangent = K
                return u, upd, f_int, it, residuals
            if it == s.max_iter:
                break
            if it > 3 and residuals[-1] > 1e3 * residuals[0]:
                text, where = self._largest_residual(R)
                raise StepFailed(f"Newton diverged (|R|/ref = {residuals[-1]:.3g}; {text})",
                                 where)
            if residuals[-1] < 0.5 * best:
                best, best_it = residuals[-1], it
            if residuals[-1] <= min(residuals):
                kept = (u, upd, f_int, residuals[-1], K)
            if it - best_it >= s.stall_iterations:
                if kept[3] <= s.stall_tol_factor * s.tol:
                    log.info("    Newton stagnated; accepting the best iterate, |R|/ref = "
                             "%.3g <= %g tol (stall_tol_factor)", kept[3], s.stall_tol_factor)
                    residuals.append(kept[3])
                    self._iterate_tangent = kept[4]
                    return kept[0], kept[1], kept[2], it, residuals
                text, where = self._largest_residual(R)
                raise StepFailed(f"Newton stagnated at |R|/ref = {residuals[-1]:.3g} "
                                 f"(best {kept[3]:.3g}, tol {s.tol:g}) after {it} iterations; "
                                 f"{text}", where)
            # modified Newton: reuse the last factorization while it still halves |R|
            reuse = it % s.tangent_every != 0 and not refresh
            try:
                du = np.zeros_like(u)
                if reuse:
                    with self._timed("linear"):
                        du[free] = -self.linear.resolve(R[free])
                else:
                    Kf = self._free_part(K())
                    with self._timed("linear"):
                        du[free] = -self.linear.solve(Kf, R[free])
            except np.linalg.LinAlgError as err:
                raise StepFailed(f"linear solve failed: {err}") from None
            if s.line_search:
                alpha, trial = self._line_search(u, du, t, rn)
            else:
                alpha, trial = 1.0, self._evaluate(u + du, t)
            # the iterate's residual (with its own reference) and the step taken from it
            log.debug("    it %2d  |R|/ref %.3e  alpha %.3f", it + 1, rn / ref, alpha)
            u = u + alpha * du
            R, K, upd, ref, f_int = trial
            refresh = reuse and np.linalg.norm(R[free]) > 0.5 * rn
        text, where = self._largest_residual(R)
        raise StepFailed(f"Newton did not converge in {s.max_iter} iterations "
                         f"(|R|/ref = {residuals[-1]:.3g}, tol {s.tol:g}; {text})", where)

    # --- one load step --------------------------------------------------------------
    def _try_step(self, t_new: float, dt: float):
        p = self.problem
        u = self.u.copy()
        self._guess = self.multiplier   # not a failed attempt's, also in the predictor
        if self.dt_last > 0:
            u += self.du_last * (dt / self.dt_last)  # linear predictor
        else:
            u = self._tangent_predictor(t_new)
        u[p.fixed_dofs] = t_new * p.fixed_values
        if self.multiplier is not None and self.dt_last > 0:  # as the predictor scales du
            self._guess = self.multiplier * (dt / self.dt_last)
        iterations = 0
        residuals: list[float] = []
        for _ in range(self.settings.max_augmentations):
            u, upd, f_int, its, res = self._newton(u, t_new)
            iterations += its
            residuals += res
            satisfied = True
            for term in p.terms:
                satisfied &= term.augment(term.operator.apply(u), t_new)
            if satisfied:
                return u, upd, f_int, iterations, residuals
        raise StepFailed(f"augmented Lagrangian not satisfied after "
                         f"{self.settings.max_augmentations} augmentations")

    #: forward-difference step of the boundary terms' rate in the tangent predictor,
    #: relative to the increment (their forces are piecewise linear in t: any small
    #: step gives the rate; forward, so that points just touching an obstacle count)
    PREDICTOR_DIFFERENCE = 1e-6

    def _tangent_predictor(self, t_new: float) -> np.ndarray:
        r"""First-step start value: the load increment pushed through the tangent of the
        converged state,

        .. math:: \Delta u_f = -K_{ff}^{-1} \left(K_{fc}\, \Delta u_c
                  + \frac{\partial R_f}{\partial t}\, \Delta t\right),

        with the prescribed DOFs' increment :math:`\Delta u_c` and the rate of the
        boundary terms' forces at fixed u (an obstacle's motion, a displacement imposed
        by a constraint term, a pressure). Moving only the prescribed DOFs would crush
        the cells along that boundary; starting from u_n would make an obstacle's whole
        increment a penetration, also of the points of a neighbouring edge at a corner
        (the outer wall under the uniaxial case's plate: with 20 fixed steps its first
        Newton iterate pulled the corner 0.39 mm inwards and the step failed; from this
        start it converges).
        """
        p = self.problem
        dt = t_new - self.t
        u = self.u.copy()
        try:
            delta = self.PREDICTOR_DIFFERENCE * dt
            # the tangent at t + delta: points that only touch an obstacle at t are in
            # contact there, so their penalty stiffness carries the obstacle's motion;
            # the material's rate and the pseudo-viscous term see the step's dt
            K = self._evaluate(self.u, self.t + delta, dt)[1]()
            rate = (self._boundary_forces(self.u, self.t + delta)
                    - self._boundary_forces(self.u, self.t)) / delta
            rhs = rate[self.free] * dt
            if len(p.fixed_dofs):
                rhs += K[self.free][:, p.fixed_dofs] @ (dt * p.fixed_values)
            if not np.any(rhs):
                return u
            Kf = self._free_part(K)
            with self._timed("linear"):
                u[self.free] -= self.linear.solve(Kf, rhs)
        except (StepFailed, np.linalg.LinAlgError):
            return self.u.copy()  # fall back to the plain start value
        return u

    def _boundary_terms(self, u: np.ndarray, t: float) -> tuple[dict, dict]:
        """Each boundary term's point forces and their derivatives at (u, t), by name."""
        vectors, matrices = {}, {}
        with self._timed("boundary"):
            for term in self.problem.terms:
                vectors[term.name], matrices[term.name] = term.evaluate(
                    term.operator.apply(u), t)
        return vectors, matrices

    def _boundary_forces(self, u: np.ndarray, t: float) -> np.ndarray:
        """The boundary terms' part of the residual at (u, t) (minus their forces)."""
        vectors = self._boundary_terms(u, t)[0]
        with self._timed("residual"):
            return self.assembly.vector(vectors)

    def _commit(self, u, upd, f_int, dt):
        self.viscous = 0.0
        if self._damping is not None:
            # the free DOFs' share: at prescribed DOFs the support carries the viscous force
            du = (u - self.u)[self.free]
            f_visc = self._damping[self.free] * du / dt
            self.viscous_work += float(f_visc @ du)
            self.viscous = np.linalg.norm(f_visc) / max(np.linalg.norm(f_int), self._force_floor)
        self.du_last = u - self.u
        self.dt_last = dt
        self.u = u
        self.state, self.multiplier = upd.state, upd.multiplier
        self.tangent, self._ellipticity = upd.A, None
        self._committed_K = self._iterate_tangent
        self.f_int = f_int
        for term in self.problem.terms:
            term.commit()

    def _adapt_stabilization(self, failures: int = 0, easy: bool = False) -> None:
        """Adaptive stabilization: full damping from the STABILIZE_AFTER-th failed attempt
        of a step, halved after each easy step, off below 1/64."""
        if self.problem.damping is None or not self.settings.stabilization_adaptive:
            return
        if failures >= self.STABILIZE_AFTER and self.damping_scale < 1.0:
            log.info("    %d failed attempts: viscous stabilization on", failures)
            self.damping_scale = 1.0  # the retry is stabilized (and smaller)
        elif easy and self.damping_scale:
            self.damping_scale = 0.5 * self.damping_scale if self.damping_scale > 1 / 64 else 0.0

    def run(self, callback: Callable[[StepRecord], None] | None = None) -> tuple[str, str]:
        """Step from the current t to 1. Returns (status, reason): status is
        "finished" or "stopped"; the state up to the last converged step is kept."""
        s = self.settings
        outputs = np.linspace(0.0, 1.0, s.outputs + 1)[1:]
        failures = 0  # consecutive failed attempts of the current step
        while self.t < 1.0 - 1e-12:
            if self.step >= s.max_steps:
                return "stopped", f"max_steps = {s.max_steps} reached at t = {self.t:.6g}"
            next_out = outputs[np.searchsorted(outputs, self.t + 1e-12)]
            planned = min(self.dt, s.max_increment)
            dt = min(planned, next_out - self.t)
            t_new = next_out if abs(self.t + dt - next_out) < 1e-12 else self.t + dt
            try:
                u, upd, f_int, its, res = self._try_step(t_new, dt)
            except StepFailed as err:
                self.rollback()
                failures += 1
                self._adapt_stabilization(failures=failures)
                if not s.adaptive or dt * s.cutback < s.min_step:
                    return "stopped", (f"step {self.step + 1} at t = {t_new:.6g} "
                                       f"(dt = {dt:.3g}) failed: {err}"
                                       + self._localization_note(err.where))
                log.info("step %d  t=%.5f  dt=%.3g failed (%s); cutting back",
                         self.step + 1, t_new, dt, err)
                self.dt = dt * s.cutback
                continue
            except BaseException:  # an interruption: the terms stay at the last converged step
                self.rollback()
                raise
            failures = 0
            self._commit(u, upd, f_int, dt)
            self.t = t_new
            self.step += 1
            self.total_iterations += its
            disp, force = self.problem.monitor(self) if self.problem.monitor else (np.nan, np.nan)
            rec = StepRecord(self.step, t_new, dt, its, res, disp, force,
                             output=t_new == next_out,
                             viscous=self.viscous,
                             viscous_work=self.viscous_work)
            self.history.append(rec)
            log.info("step %4d  t=%.5f  dt=%.3g  it=%2d  |R|/ref: %s", rec.step, t_new, dt, its,
                     " ".join(f"{r:.1e}" for r in res))
            # the next step's controls before the callback, whose checkpoint must hold
            # them for a restart to take the same steps
            self._adapt_stabilization(easy=its <= s.easy_iterations)
            if s.adaptive and dt < planned:
                # shortened to land on an output time: the next step resumes the planned
                # increment, so the step sequence (and, through the step-size error,
                # the answer) depends little on the number of outputs
                self.dt = planned
            elif s.adaptive and its <= s.easy_iterations:
                self.dt = dt * s.growth
            elif s.adaptive:
                self.dt = dt
            if callback:
                callback(rec)
        return "finished", "reached t = 1"

    def rollback(self) -> None:
        """Return the boundary terms to the last converged step (:meth:`run` does after
        a failed or an interrupted step; u, the material state and the tangent are only
        replaced on commit)."""
        for term in self.problem.terms:
            term.rollback()

    def committed_tangent(self) -> np.ndarray:
        """(n, 5, 5) material tangent dP/dF of the last converged step: the algorithmic
        tangent of its final iterate. Before the first step (or the first step after a
        restart, whose checkpoint holds no tangent), that of a zero increment from the
        committed state, i.e. the elastic one."""
        if self.tangent is None:
            F = self.volume.apply(self.u)
            self.tangent = self.problem.material.update(F, self.state, tangent=True).A
        return self.tangent

    def committed_ellipticity(self) -> np.ndarray:
        """(n,) :func:`foamfe.material.localization.ellipticity` of
        :meth:`committed_tangent` (computed once per converged step)."""
        if self._ellipticity is None:
            self._ellipticity = ellipticity(self.committed_tangent())
        return self._ellipticity

    def committed_stiffness(self) -> sp.csr_matrix:
        """Free block :math:`K_{ff}` of the tangent at the last converged state, for
        studies of the discrete problem's stability (``compare.spectrum``).

        It is Newton's own tangent at the converged iterate (the material's algorithmic
        tangent, contact and friction as that iterate saw them, before the step's last
        multiplier update; with the pseudo-viscous c/dt when stabilized), assembled on
        demand: call it before the next step starts. Before the first step, or after a
        restart, it is assembled from :meth:`committed_tangent` and each boundary term
        at (u, t) with its committed history (friction at a zero increment: its stick
        stiffness).
        """
        if self._committed_K is not None:
            return self._free_part(self._committed_K())
        _, matrices = self._boundary_terms(self.u, self.t)
        self.rollback()  # evaluating left trial values in the terms
        K = self.assembly.matrix({"volume": self.committed_tangent(), **matrices})
        return self._free_part(K)

    # --- restart --------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """Everything needed to resume from the last converged step."""
        out = {"u": self.u, "du_last": self.du_last, "dt_last": self.dt_last, "t": self.t,
               "dt": self.dt, "step": self.step, "total_iterations": self.total_iterations,
               "viscous_work": self.viscous_work, "damping_scale": self.damping_scale}
        # the run's counts so far, so that a restarted run's summary covers all of it
        out.update({f"timing:{k}": v for k, v in self.timings.items()})
        out.update({f"linear:{k}": v for k, v in self.linear.stats.items()})
        if self.multiplier is not None:
            out["multiplier"] = self.multiplier
        for k, v in vars(self.state).items():
            out[f"state.{k}"] = v
        for term in self.problem.terms:
            for k, v in getattr(term, "checkpoint", lambda: {})().items():
                out[f"{term.name}.{k}"] = v
        return out

    def restore(self, data: dict) -> None:
        """Resume from :meth:`checkpoint` data: the converged state, the step control,
        the counts so far and each term's history."""
        self.u = np.array(data["u"])
        self.du_last = np.array(data["du_last"])
        for k in ("dt_last", "t", "dt"):
            setattr(self, k, float(data[k]))
        self.step = int(data["step"])
        self.total_iterations = int(data["total_iterations"])
        self.viscous_work = float(data.get("viscous_work", 0.0))
        self.damping_scale = float(data.get("damping_scale", self.damping_scale))
        for k in self.timings:
            self.timings[k] = float(data.get(f"timing:{k}", 0.0))
        for k in self.linear.stats:
            self.linear.stats[k] = int(data.get(f"linear:{k}", 0))
        self.state = type(self.state)(**{k: np.array(data[f"state.{k}"])
                                         for k in vars(self.state)})
        self.tangent = self._ellipticity = self._committed_K = None
        self.multiplier = np.array(data["multiplier"]) if "multiplier" in data else None
        for term in self.problem.terms:
            prefix = f"{term.name}."
            part = {k[len(prefix):]: np.array(v) for k, v in data.items() if k.startswith(prefix)}
            if part and hasattr(term, "restore"):
                term.restore(part)

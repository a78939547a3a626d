"""From a case to a discretized :class:`~foamfe.solver.Problem` (either method)."""

from __future__ import annotations

import numpy as np

from .discretization import Discretization
from .solver import Problem, SolverSettings
from .terms import ConstraintTerm, PressureTerm, edge_lengths

#: 'auto' EBC penalty: EPS_U_FACTOR * E(rho0) / h. Neighbouring constraint points of
#: MLS shape functions are strongly coupled, and with 1e2 Uzawa contracted by only
#: ~0.9 per update (uniaxial case, 5 mm cells); 1e4 satisfies the constraints in one
#: or two updates and sparse LU copes with the conditioning.
EPS_U_FACTOR = 1e4


def solver_settings(case) -> SolverSettings:
    """The :class:`SolverSettings` of a case's [loading], [solver] and [contact]."""
    lo, so, co = case.loading, case.solver, case.contact
    return SolverSettings(steps=lo.steps, adaptive=lo.adaptive, outputs=lo.outputs,
                          max_steps=lo.max_steps, min_step=lo.min_step, growth=lo.growth,
                          cutback=lo.cutback, max_increment=lo.max_increment,
                          tol=so.tol, max_iter=so.max_iter,
                          line_search=so.line_search, linear_solver=so.linear_solver,
                          max_augmentations=co.max_augmentations,
                          stabilization_adaptive=so.stabilization_adaptive,
                          tangent_every=so.tangent_every, krylov_reuse=so.krylov_reuse)


def body_size(disc: Discretization) -> float:
    """The body's largest extent in R or Z (mm): the length scale of the EBC tolerance."""
    return float(np.ptp(disc.mesh.nodes, axis=0).max())


def build_problem(case, disc: Discretization, material) -> Problem:
    """Boundary conditions, pressures and obstacles of ``case`` on ``disc``.

    Prescribed displacements are eliminated for FEM and imposed by the augmented
    Lagrangian method at boundary points for EFG (MLS shape functions do not
    interpolate). The monitored curve is that of the first obstacle, or else of the
    first boundary with a prescribed non-zero displacement, or else of the first
    pressure.
    """
    mesh = disc.mesh
    E0 = float(material.youngs_modulus(np.array([case.material.rho_rel]))[0])
    h = float(np.median(mesh.cell_size()))
    fixed: dict[int, float] = {}
    terms: list = []
    monitor = None

    for i, bc in enumerate(case.boundary):
        values = np.array([0.0 if bc.ur is None else bc.ur, 0.0 if bc.uz is None else bc.uz])
        mask = np.array([bc.ur is not None, bc.uz is not None])
        if mask.any():
            if disc.interpolating:
                nodes = mesh.edge_nodes(bc.where)
                dofs = [2 * nodes + a for a in (0, 1) if mask[a]]
                vals = [np.full(len(nodes), values[a]) for a in (0, 1) if mask[a]]
                for d, v in zip(np.concatenate(dofs), np.concatenate(vals)):
                    fixed[int(d)] = float(v)
                if monitor is None and np.any(values != 0):
                    monitor = _dof_monitor(np.concatenate(dofs), values)
            else:
                pts = disc.boundary[bc.where]
                eps = _penalty(case.efg.penalty, E0, h)
                term = ConstraintTerm(f"bc{i}_{bc.where}", pts,
                                      np.broadcast_to(mask, (pts.size, 2)),
                                      np.broadcast_to(values, (pts.size, 2)), eps,
                                      edge_lengths(mesh, bc.where, pts.group), h,
                                      case.efg.tol_constraint * body_size(disc))
                terms.append(term)
                if monitor is None and np.any(values != 0):
                    monitor = _term_monitor(term, values)
        if bc.pressure is not None:
            pts = disc.boundary[bc.where]
            term = PressureTerm(f"p{i}_{bc.where}", pts, bc.pressure,
                                edge_lengths(mesh, bc.where, pts.group))
            terms.append(term)
            if monitor is None:
                monitor = _term_monitor(term, None)

    if case.obstacle:
        from .contact.term import contact_terms  # only cases with obstacles need it
        cterms = contact_terms(case, disc, material, E0)
        terms = cterms + terms
        first = cterms[0]
        d = np.linalg.norm(first.obstacle.displacement)
        monitor = lambda solver: (solver.t * float(d), first.load())  # noqa: E731

    dofs = np.array(sorted(fixed), dtype=np.int64)
    damping = None
    if case.solver.stabilization > 0:
        damping = stabilization_damping(disc, case.solver.stabilization, E0)
    return Problem(disc, material, dofs, np.array([fixed[d] for d in dofs]), terms, monitor,
                   damping)


def stabilization_damping(disc: Discretization, zeta: float, E0: float) -> np.ndarray:
    r"""Per-DOF coefficients of the pseudo-viscous stabilization force.

    .. math:: f^{visc}_i = c_i\,\frac{u_i - u_{n,i}}{\Delta t},\qquad
              c_i = \zeta\,\frac{E_0}{L^2}\,m_i,\qquad
              m_I = V\,\frac{\sum_p N_I(x_p)^2 w_p}{\sum_J \sum_p N_J(x_p)^2 w_p}

    with t the pseudo-time of the load stepping (t in [0, 1]), E_0 = E(rho*_0), L the
    body size and m the diagonally scaled (HRZ) lumped volume matrix, positive for
    TRI6 and MLS shape functions alike, both DOFs of a node alike. A displacement rate
    equal to the whole load history per unit t then meets a viscous stress of order
    zeta E_0 (u/L): zeta is the ratio of viscous to elastic force at equal
    "strain per unit t". This is the quasi-static stabilization of commercial codes for
    problems that lose stability locally (here: softening in the tension zone and crush
    fronts under a punch); it changes the answer, so the run reports the viscous force
    and work (curve.csv ``viscous``, ``viscous_work``; metrics.json ``viscous_max``,
    ``viscous_work_fraction``).
    """
    pts = disc.volume
    diag = np.bincount(pts.nodes.ravel(), (pts.N ** 2 * pts.weight[:, None]).ravel(),
                       minlength=disc.nnodes)
    m = diag * pts.weight.sum() / diag.sum()
    return np.repeat(zeta * E0 / body_size(disc) ** 2 * m, 2)


def _penalty(value, E0: float, h: float) -> float:
    return EPS_U_FACTOR * E0 / h if value == "auto" else float(value)


def _direction(values: np.ndarray | None) -> np.ndarray | None:
    if values is None or not np.any(values):
        return None
    return values / np.linalg.norm(values)


def _dof_monitor(dofs: np.ndarray, values: np.ndarray):
    """Displacement and reaction of an eliminated boundary along its motion."""
    d = _direction(values)
    comp = dofs % 2

    def monitor(solver):
        f = np.array([solver.f_int[dofs[comp == a]].sum() for a in (0, 1)])
        return solver.t * float(np.linalg.norm(values)), float(f @ d)
    return monitor


def _term_monitor(term, values: np.ndarray | None):
    """Displacement and force of a term (obstacle, constraint, pressure)."""
    d = _direction(values)

    def monitor(solver):
        f = term.reaction()
        if d is None:  # pressure: the edge's mean motion along it, the resultant's size
            return term.displacement(solver.u), float(np.linalg.norm(f))
        return solver.t * float(np.linalg.norm(values)), float(f @ d)
    return monitor

"""Obstacles as terms of the global problem (the solver's :class:`~foamfe.solver.Term`)."""

from __future__ import annotations

import numpy as np

from ..assembly import PointOperator
from ..points import concatenate
from .assembly import ContactPair, facet_size
from .laws import auto_penalty, contact_response
from .obstacles import Plate, Polyline, Punch, Sphere


def make_obstacle(cfg, index: int = 0):
    """A rigid obstacle from an ``[[obstacle]]`` table of the case."""
    common = dict(displacement=tuple(cfg.displacement), friction=cfg.friction,
                  name=cfg.name or f"{cfg.kind}{index}")
    if cfg.kind == "plate":
        return Plate(cfg.point, cfg.normal, **common)
    if cfg.kind == "sphere":
        return Sphere(cfg.center, cfg.radius, **common)
    if cfg.kind == "punch":
        return Punch(cfg.radius, cfg.fillet, cfg.tip, **common)
    if cfg.kind == "polyline":
        return Polyline(cfg.points, side=cfg.side, **common)
    raise ValueError(f"unknown obstacle kind {cfg.kind!r}")


class ContactTerm:
    """Unilateral contact with Coulomb friction of one obstacle against boundary points.

    The body receives the traction f (augmented Lagrangian normal part, regularised
    Coulomb tangential part, see :mod:`foamfe.contact.laws`), so the term adds
    :math:`-\\sum_p w_p f_p \\cdot \\delta u_h(x_p)` to the residual and
    :math:`-\\sum_p w_p N^T (\\partial f/\\partial x) N` to the tangent.
    """

    def __init__(self, name: str, obstacle, points, eps_N, eps_T, tol_gap: float,
                 facets: np.ndarray | None = None, penalties=None):
        self.name = name
        # state -> (eps_N, eps_T): 'auto' penalties that follow the converged stiffness
        self.penalties = penalties
        self.facets = facets  # (ngroups, nodes) boundary facet of each group of points
        self.obstacle = obstacle
        self.pair = ContactPair(obstacle, points, eps_N, eps_T)
        self.operator = PointOperator.displacement(points)
        self.X = points.X
        self.tol_gap = tol_gap
        self.response = None   # of the last evaluation
        self._committed = None  # of the last converged step

    def evaluate(self, y: np.ndarray, t: float):
        p = self.pair
        self.response = contact_response(self.obstacle, self.X + y, t, p.lam, p.eps_N,
                                         p.eps_T, p.history, p.points.weight)
        return -self.response.f, -self.response.K

    def augment(self, y: np.ndarray, t: float) -> bool:
        """Uzawa update until the penetration and the multiplier change are small
        (:meth:`ContactPair.augment` of the last evaluation)."""
        return self.pair.augment(self.response, self.tol_gap)

    def commit(self, state=None) -> None:
        """Accept the converged step; 'auto' penalties then follow the stiffness of the
        converged material ``state`` (a MaterialState) for the next step."""
        self.pair.commit(self.response)
        self._committed = self.response
        if self.penalties is not None and state is not None:
            self.pair.set_penalties(*self.penalties(state))

    def rollback(self) -> None:
        """Back to the last converged step, its response included (what the reaction,
        the load and the contact pressure of a stopped run report)."""
        self.pair.rollback()
        self.response = self._committed

    def reaction(self) -> np.ndarray:
        """(2,) total force the obstacle applies to the body (N, over 2*pi)."""
        return -self.response.reaction if self.response is not None else np.zeros(2)

    def load(self) -> float:
        """The force on the body along the obstacle's motion (curve.csv ``force``)."""
        return float(self.response.load) if self.response is not None else 0.0

    def checkpoint(self) -> dict:
        return self.pair.checkpoint()

    def restore(self, data: dict) -> None:
        self.pair.restore(data)


def contact_terms(case, disc, material) -> list[ContactTerm]:
    """One term per obstacle, on the boundary points of every edge but the axis.

    'auto' penalties: :func:`foamfe.contact.auto_penalty` with h the size of the boundary
    facet of each point and E the current modulus E(rho*) there, the largest over the
    volume points of the facet's cell, from the last converged state (SPEC.md §5: the
    foam stiffens as it compacts). A number given in [contact] stays fixed.
    """
    mesh = disc.mesh
    names = [n for n in disc.boundary if n != "axis"]
    points = concatenate([disc.boundary[n] for n in names])
    h = np.concatenate([facet_size(mesh, n)[disc.boundary[n].cell] for n in names])
    owner = np.concatenate([mesh.edge_cells(n)[disc.boundary[n].cell] for n in names])
    co = case.contact
    fixed_N = None if co.penalty_normal == "auto" else float(co.penalty_normal)
    fixed_T = None if co.penalty_tangential == "auto" else float(co.penalty_tangential)

    def penalties(state) -> tuple[np.ndarray, np.ndarray]:
        E_cell = np.zeros(len(mesh.cells))
        np.maximum.at(E_cell, disc.volume.cell, material.youngs_modulus(state.rho_rel))
        eps_N, eps_T = auto_penalty(E_cell[owner], h)
        return (eps_N if fixed_N is None else np.full_like(h, fixed_N),
                eps_T if fixed_T is None else np.full_like(h, fixed_T))

    follow = penalties if fixed_N is None or fixed_T is None else None
    eps_N, eps_T = penalties(material.initial_state(disc.volume.size))
    facets = np.vstack([mesh.edges[n] for n in names])
    terms = []
    for i, cfg in enumerate(case.obstacle):
        obs = make_obstacle(cfg, i)
        terms.append(ContactTerm(f"contact{i}_{obs.name}", obs, points, eps_N, eps_T,
                                 co.tol_gap, facets, follow))
    return terms


def normal_traction_at_nodes(terms: list, nnodes: int) -> np.ndarray | None:
    """Nodal contact pressure t_N (MPa, nominal: per unit reference area, as the Total
    Lagrangian contact terms integrate it) of all contact terms, for the field snapshots.

    Each boundary facet gets the mean t_N of its Gauss points; a node takes the mean over
    those of its facets that are in contact (t_N > 0), so that a node at the rim of the
    contact zone or at a corner (the top face's outer node, which the free outer wall
    shares) carries the contact's pressure, not half of it; 0 away from contact. None
    without contact terms.
    """
    contact = [t for t in terms if isinstance(t, ContactTerm) and t.facets is not None]
    if not contact:
        return None
    out = np.zeros(nnodes)
    for term in contact:
        if term.response is None:
            continue
        per_facet = term.response.t_N.reshape(len(term.facets), -1).mean(axis=1)
        touching = per_facet > 0.0
        nodes = term.facets[touching].ravel()
        count = np.bincount(nodes, minlength=nnodes)
        total = np.bincount(nodes, np.repeat(per_facet[touching], term.facets.shape[1]),
                            nnodes)
        out += np.divide(total, count, out=np.zeros(nnodes), where=count > 0)
    return out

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
                 facets: np.ndarray | None = None):
        self.name = name
        self.facets = facets  # (ngroups, nodes) boundary facet of each group of points
        self.obstacle = obstacle
        self.pair = ContactPair(obstacle, points, eps_N, eps_T)
        self.operator = PointOperator.displacement(points)
        self.X = points.X
        self.tol_gap = tol_gap
        self.response = None   # of the last evaluation
        self._at = None         # its (y, t)
        self._committed = None  # of the last converged step

    def evaluate(self, y: np.ndarray, t: float):
        p = self.pair
        self.response = contact_response(self.obstacle, self.X + y, t, p.lam, p.eps_N,
                                         p.eps_T, p.history, p.points.weight)
        self._at = (np.array(y, copy=True), t)
        return -self.response.f, -self.response.K

    def augment(self, y: np.ndarray, t: float) -> bool:
        """Uzawa update until the penetration and the multiplier change are small
        (:meth:`ContactPair.augment`) at the accepted (y, t), evaluated again if the last
        evaluation was another iterate's (a rejected line-search trial, or a later
        iterate than the one a stagnating Newton solve accepts), so that the test, the
        multipliers and the committed history all belong to the accepted state."""
        if self._at is None or self._at[1] != t or not np.array_equal(self._at[0], y):
            self.evaluate(y, t)
        return self.pair.augment(self.response, self.tol_gap)

    def commit(self) -> None:
        self.pair.commit(self.response)
        self._committed = self.response

    def rollback(self) -> None:
        """Back to the last converged step, its response included (what the reaction,
        the load and the contact pressure of a stopped run report)."""
        self.pair.rollback()
        self.response, self._at = self._committed, None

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


def contact_terms(case, disc, material, E0: float) -> list[ContactTerm]:
    """One term per obstacle, on the boundary points of every edge but the axis.

    'auto' penalties: :func:`foamfe.contact.auto_penalty` with E = E(rho0) and h the
    size of the boundary facet of each point, fixed for the run; an 'auto' eps_T with a
    given eps_N is its ratio (0.1) times that eps_N. (Penalties that
    followed the current modulus E(rho*), as SPEC.md §5 suggests, were measured and
    dropped: changing from step to step where the foam densifies, they stopped the
    extreme compression of the cone slice at 84 mm instead of 97.6 mm; CASES.md.)
    """
    names = [n for n in disc.boundary if n != "axis"]
    points = concatenate([disc.boundary[n] for n in names])
    h = np.concatenate([facet_size(disc.mesh, n)[disc.boundary[n].cell] for n in names])
    eps_N, eps_T = auto_penalty(E0, h)
    co = case.contact
    if co.penalty_normal != "auto":   # an 'auto' eps_T keeps its ratio to the eps_N used
        eps_T = eps_T * (float(co.penalty_normal) / eps_N)
        eps_N = np.full_like(h, float(co.penalty_normal))
    if co.penalty_tangential != "auto":
        eps_T = np.full_like(h, float(co.penalty_tangential))
    facets = np.vstack([disc.mesh.edges[n] for n in names])
    terms = []
    for i, cfg in enumerate(case.obstacle):
        obs = make_obstacle(cfg, i)
        terms.append(ContactTerm(f"contact{i}_{obs.name}", obs, points, eps_N, eps_T,
                                 co.tol_gap, facets))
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

"""A contact pair's state, and a plain assembly of its nodal forces and tangent.

:class:`ContactPair` keeps one obstacle's multipliers and friction history (what
:class:`foamfe.contact.term.ContactTerm` commits and rolls back); :func:`assemble`
scatters a response into ``r_c = sum_p N^T f_p w_p`` and ``K_c = d r_c / du`` by COO,
the reference against which the tests check the shared assembly's contact rows.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import Mesh6
from ..points import PointSet
from .laws import (ContactResponse, SlipHistory, augmentation_converged, contact_response,
                   update_multipliers)
from .obstacles import Obstacle


def current_positions(points: PointSet, u: np.ndarray) -> np.ndarray:
    """Current positions ``x = X + u_h(X)`` (n, 2) of the points."""
    return points.X + points.interpolate(u)


def facet_size(mesh: Mesh6, name: str) -> np.ndarray:
    """(ne,) length of each boundary edge ``name`` (index it with ``points.cell``)."""
    return mesh.edge_size(name)


def assemble(points: PointSet, response: ContactResponse, ndofs: int):
    """Nodal contact forces and their tangent, from the active points only.

    .. math:: r_{2i+a} = \\sum_p N_{pi} f_{pa} w_p, \\qquad
              K_{2i+a,\\,2j+b} = \\sum_p N_{pi} N_{pj} K_{pab} w_p

    Returns
    -------
    r : (ndofs,) contact forces on the body (N).
    K : (ndofs, ndofs) CSR matrix ``dr/du`` (non-symmetric with friction).
    """
    a = np.flatnonzero(response.active)
    N, w = points.N[a], points.weight[a]
    dofs = 2 * points.nodes[a][:, :, None] + np.arange(2)  # (m, k, 2)
    fw = response.f[a] * w[:, None]
    r = np.bincount(dofs.ravel(), weights=(N[:, :, None] * fw[:, None, :]).ravel(),
                    minlength=ndofs)
    vals = np.einsum("pi,pj,pab->piajb", N, N, response.K[a] * w[:, None, None])
    m, k = N.shape
    rows = np.broadcast_to(dofs[:, :, :, None, None], (m, k, 2, k, 2))
    cols = np.broadcast_to(dofs[:, None, None, :, :], (m, k, 2, k, 2))
    K = sp.coo_matrix((vals.ravel(), (rows.ravel(), cols.ravel())),
                      shape=(ndofs, ndofs)).tocsr()
    return r, K


class ContactPair:
    """One obstacle against one boundary point set, with its multipliers and history.

    The working multipliers change in the augmentation loop; :meth:`commit` makes the
    last response the converged state, :meth:`rollback` forgets everything since the
    last commit (a failed step leaves no trace).

    Parameters
    ----------
    obstacle : the rigid obstacle.
    points : boundary integration points that may touch it.
    eps_N, eps_T : (n,) or scalar penalties (see :func:`foamfe.contact.auto_penalty`).
    """

    def __init__(self, obstacle: Obstacle, points: PointSet, eps_N, eps_T) -> None:
        self.obstacle, self.points = obstacle, points
        n = points.size
        self.eps_N = np.broadcast_to(np.asarray(eps_N, dtype=float), (n,)).copy()
        self.eps_T = np.broadcast_to(np.asarray(eps_T, dtype=float), (n,)).copy()
        self.lam = np.zeros(n)
        self.history = SlipHistory.initial(n)
        self._committed = (self.lam.copy(), self.history.copy())

    def evaluate(self, u: np.ndarray, t: float) -> ContactResponse:
        """Response at nodal displacements ``u`` and time ``t`` (nothing is stored)."""
        return contact_response(self.obstacle, current_positions(self.points, u), t,
                                self.lam, self.eps_N, self.eps_T, self.history,
                                self.points.weight)

    def assemble(self, response: ContactResponse, ndofs: int):
        """``(r, K)`` of :func:`assemble` for this pair."""
        return assemble(self.points, response, ndofs)

    def augment(self, response: ContactResponse, tol_gap: float) -> bool:
        """After a converged Newton solve: True if the augmentation has converged
        (:func:`~foamfe.contact.laws.augmentation_converged`), otherwise update the
        multipliers (``lambda_N <- t_N``) and return False."""
        if augmentation_converged(response, self.lam, self.eps_N, tol_gap):
            return True
        self.lam = update_multipliers(response)
        return False

    def commit(self, response: ContactResponse) -> None:
        """Accept a converged step: keep its multipliers and friction history."""
        self.lam = update_multipliers(response)
        self.history = response.history.copy()
        self._committed = (self.lam.copy(), self.history.copy())

    def rollback(self) -> None:
        """Back to the last committed state (after a failed step)."""
        self.lam = self._committed[0].copy()
        self.history = self._committed[1].copy()

    def checkpoint(self) -> dict:
        """The committed state as plain arrays (for restart files)."""
        lam, hist = self._committed
        touching = np.isfinite(hist.xi)  # xi is NaN where a point is not in contact
        return {"lam": lam.copy(), "xi": np.where(touching, hist.xi, 0.0),
                "touching": touching, "t_T": hist.t_T.copy()}

    def restore(self, data: dict) -> None:
        """Resume from :meth:`checkpoint` data."""
        xi = np.array(data["xi"], dtype=float)
        if "touching" in data:  # files never hold NaN; restore the in-memory marker
            xi[~np.asarray(data["touching"], dtype=bool)] = np.nan
        self._committed = (np.array(data["lam"], dtype=float),
                           SlipHistory(xi, np.array(data["t_T"], dtype=float)))
        self.rollback()

"""Boundary terms of the global problem: essential conditions by the augmented
Lagrangian method (for non-interpolating approximations) and follower pressure."""

from __future__ import annotations

import dataclasses

import numpy as np

from .assembly import PointOperator
from .geometry import Mesh6
from .points import PointSet
from .quadrature import line_rule


def edge_lengths(mesh: Mesh6, name: str, n: int = 3) -> np.ndarray:
    """Reference length element ds * w_q of each of the ``n`` Gauss points per edge on a
    named edge, in the order of :func:`foamfe.quadrature.edge_points` (edge by edge)."""
    return np.outer(mesh.edge_size(name), line_rule(n)[1]).ravel()


def with_weight(points: PointSet, weight: np.ndarray) -> PointSet:
    """The same points with other integration weights."""
    return dataclasses.replace(points, weight=weight)


class ConstraintTerm:
    """Prescribed displacement components at boundary points by the augmented Lagrangian.

    With the constraint :math:`c_p = m_p \\odot (u_h(x_p) - t\\,\\bar u_p)` the term adds

    .. math:: \\sum_p w_p (\\lambda_p + \\varepsilon c_p) \\cdot \\delta u_h(x_p)

    to the residual and :math:`\\varepsilon \\sum_p w_p\\, m_p\\, N N^T` to the tangent;
    after each converged Newton solve, Uzawa's update
    :math:`\\lambda \\leftarrow \\lambda + \\varepsilon c` until
    :math:`\\max |c| \\le` ``tol``. Uzawa contracts the violation by
    :math:`1/(1 + \\varepsilon s_i)` per update in each mode i of the constraint's
    compliance: where an update gains less than a factor 4, epsilon is raised tenfold
    (Bertsekas' rule), up to ``PENALTY_GROWTH_MAX`` times its initial value, a given
    penalty included, and kept for the rest of the run once its step converges (a failed
    attempt's raise is rolled back with its multipliers, so a restart from the last
    checkpoint takes the same path). The weights are positive on the axis too
    (:math:`w_p = 2\\pi\\,\\max(R_p, \\ell)\\, ds`), so a constraint at R = 0 is enforced.

    Parameters
    ----------
    name : unique name of the term.
    points : boundary points of the edge.
    mask : (n, 2) bool, the constrained components (u_r, u_z).
    values : (n, 2) prescribed displacement at t = 1 (mm).
    penalty : epsilon (N/mm^3: force per area per displacement).
    ds : (n,) reference length weights of the points (see :func:`edge_lengths`).
    length : ell, a length scale for the axis weight (the cell size).
    tol : admissible constraint violation (mm).
    """

    def __init__(self, name: str, points: PointSet, mask: np.ndarray, values: np.ndarray,
                 penalty: float, ds: np.ndarray, length: float, tol: float):
        w = 2 * np.pi * np.maximum(points.R, length) * ds
        self.name = name
        self.operator = PointOperator.displacement(with_weight(points, w))
        self.weight = w
        self.mask = mask.astype(float)
        self.values = values * self.mask
        self.penalty = self.penalty_committed = float(penalty)
        self.penalty_limit = self.PENALTY_GROWTH_MAX * self.penalty
        self.tol = tol
        self.lam = np.zeros_like(self.mask)
        self.lam_committed = self.lam.copy()
        self._force = np.zeros(2)
        self._last_violation = np.inf   # of this step's previous update

    #: the largest factor by which :meth:`augment` raises the penalty (the LU of the
    #: tangent keeps Newton's 1e-10 tolerance reachable at 100 times the 'auto' value, not at
    #: 1e3: tests/test_verify_efg.py's patch test then stagnates at 2e-9)
    PENALTY_GROWTH_MAX = 100.0

    def violation(self, y: np.ndarray, t: float) -> np.ndarray:
        return self.mask * (y - t * self.values)

    def evaluate(self, y: np.ndarray, t: float):
        s = self.mask * (self.lam + self.penalty * self.violation(y, t))
        self._force = -(s * self.weight[:, None]).sum(axis=0)
        C = self.penalty * np.einsum("pa,ab->pab", self.mask, np.eye(2))
        return s, C

    def augment(self, y: np.ndarray, t: float) -> bool:
        c = self.violation(y, t)
        worst = np.abs(c).max(initial=0.0)
        if worst <= self.tol:
            return True
        self.lam = self.lam + self.penalty * c
        if worst > 0.25 * self._last_violation:
            self.penalty = min(10.0 * self.penalty, self.penalty_limit)
        self._last_violation = worst
        return False

    def commit(self) -> None:
        self.lam_committed = self.lam.copy()
        self.penalty_committed = self.penalty
        self._last_violation = np.inf

    def rollback(self) -> None:
        self.lam = self.lam_committed.copy()
        self.penalty = self.penalty_committed
        self._last_violation = np.inf

    def reaction(self) -> np.ndarray:
        """(2,) total force the constraint applies to the body (N, over 2*pi)."""
        return self._force

    def checkpoint(self) -> dict:
        return {"lam": self.lam_committed, "penalty": np.array(self.penalty_committed)}

    def restore(self, data: dict) -> None:
        self.lam_committed = data["lam"].copy()
        self.lam = data["lam"].copy()
        if "penalty" in data:     # checkpoints before the adaptive penalty have none
            self.penalty = self.penalty_committed = float(data["penalty"])


class PressureTerm:
    """Follower pressure p (MPa, positive pushing into the body) on a boundary edge.

    The external force on the current surface, per reference length ds_0, is

    .. math:: f = -t\\,p\\; 2\\pi r\\, (x_{,s}\\cdot e_z,\\; -x_{,s}\\cdot e_r),
              \\quad r = R + u_r,\\; x_{,s} = T + u_{,s}

    (T the reference unit tangent, body on the left, so (x_{,s,z}, -x_{,s,r}) is the
    outward normal times the stretch); the term's point quantities are
    (u_r, u_z, u_{r,s}, u_{z,s}) and its tangent is the exact derivative.
    """

    def __init__(self, name: str, points: PointSet, pressure: float, ds: np.ndarray):
        n, k = points.nodes.shape
        T = np.column_stack([-points.normal[:, 1], points.normal[:, 0]])
        dN_ds = points.dN_dR * T[:, :1] + points.dN_dZ * T[:, 1:]
        D = np.zeros((n, 4, 2 * k))
        D[:, 0, 0::2] = points.N
        D[:, 1, 1::2] = points.N
        D[:, 2, 0::2] = dN_ds
        D[:, 3, 1::2] = dN_ds
        self.name = name
        self.operator = PointOperator(with_weight(points, ds), D)
        self.R = points.R
        self.T = T
        self.normal = points.normal
        self.pressure = float(pressure)
        self.ds = ds
        self._force = np.zeros(2)

    def evaluate(self, y: np.ndarray, t: float):
        n = len(y)
        r = self.R + y[:, 0]
        xs = self.T + y[:, 2:4]
        c = t * self.pressure * 2 * np.pi
        # residual = f_int - f_ext: the term contributes -f
        s = np.zeros((n, 4))
        s[:, 0] = c * r * xs[:, 1]
        s[:, 1] = -c * r * xs[:, 0]
        C = np.zeros((n, 4, 4))
        C[:, 0, 0] = c * xs[:, 1]
        C[:, 0, 3] = c * r
        C[:, 1, 0] = -c * xs[:, 0]
        C[:, 1, 2] = -c * r
        self._force = -(s[:, :2] * self.ds[:, None]).sum(axis=0)
        return s, C

    def augment(self, y, t) -> bool:
        return True

    def commit(self) -> None:
        pass

    def rollback(self) -> None:
        pass

    def reaction(self) -> np.ndarray:
        return self._force

    def displacement(self, u: np.ndarray) -> float:
        r"""The edge's mean displacement along the pressure (into the body, mm),

        .. math:: \bar d = -\frac{\sum_p w_p R_p\, n_p \cdot u_h(x_p)}{\sum_p w_p R_p}

        with w the edge weights and n the outward reference normal: the motion that,
        times the resultant force, is the work of a uniform pressure to first order."""
        y = self.operator.apply(u)
        w = self.R * self.ds
        return float(-np.einsum("pi,pi->p", y[:, :2], self.normal) @ w / w.sum())

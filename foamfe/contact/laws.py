"""Unilateral contact (augmented Lagrangian) and regularised Coulomb friction.

Per contact point, with the projection (g, n, kappa, xi) of its current position x and
the tangent ``tau = (n_Z, -n_R)``, the traction on the body is

.. math:: f = t_N\\,n - t_T\\,\\tau, \\qquad
          t_N = \\langle \\lambda_N - \\varepsilon_N g \\rangle,

    t_T^{tr} = t_{T,n} + \\varepsilon_T (\\xi - \\xi_n), \\qquad
    t_T = t_T^{tr} \\ \\text{if}\\ |t_T^{tr}| \\le \\mu t_N, \\ \\text{else}\\
          \\mu t_N \\operatorname{sign} t_T^{tr},

so the friction force opposes the slip of the body relative to the obstacle (xi is the
convected coordinate of the closest point on the obstacle's profile, in the obstacle's
frame). With the rate of rotation of the normal ``c = kappa / (1 + kappa g)`` (0 on
flat parts, 1/(r + g) on arcs, 1/g at convex corners):

.. math:: \\partial g/\\partial x = n, \\quad \\partial n/\\partial x = c\\,\\tau\\tau^T,
          \\quad \\partial\\tau/\\partial x = -c\\,n\\tau^T, \\quad
          \\partial\\xi/\\partial x = (1 - c g)\\,\\tau,

and the consistent tangent ``K = df/dx`` is

.. math:: K = -\\varepsilon_N n n^T + t_N c\\,\\tau\\tau^T
              - \\tau \\otimes \\partial t_T/\\partial x + t_T c\\, n\\tau^T,

with ``dt_T/dx = eps_T (1 - c g) tau`` in stick and ``-mu eps_N sign(t_T) n`` in slip
(non-symmetric). Inactive points (``lambda_N - eps_N g <= 0``, so ``t_N = 0`` exactly)
get f = 0, K = 0 without any further work.

Friction history (:class:`SlipHistory`): xi and t_T at the last converged step, NaN xi
where the point was not in contact then. A point that comes into contact starts with
``t_T = 0`` and sticks from there on (its reference xi is set when the step is
committed), an O(step) approximation of the first contact instant.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..kernels import compiled_module
from .obstacles import Obstacle, Projection

log = logging.getLogger(__name__)


@dataclass
class SlipHistory:
    """Committed friction history at n contact points.

    Attributes
    ----------
    xi : (n,) convected coordinate of the closest point at the last converged step,
        NaN where the point was not in contact.
    t_T : (n,) tangential traction at the last converged step (MPa).
    """

    xi: np.ndarray
    t_T: np.ndarray

    @classmethod
    def initial(cls, n: int) -> "SlipHistory":
        """No point in contact yet."""
        return cls(np.full(n, np.nan), np.zeros(n))

    def copy(self) -> "SlipHistory":
        return SlipHistory(self.xi.copy(), self.t_T.copy())


@dataclass
class ContactResponse:
    """Tractions and their tangent at n contact points for one obstacle.

    Attributes
    ----------
    f : (n, 2) traction on the body per unit weight (MPa); the nodal external force is
        ``sum_p N_pi f_p w_p``.
    K : (n, 2, 2) ``df/dx`` (consistent, non-symmetric with friction).
    t_N : (n,) normal traction ``<lambda_N - eps_N g>`` (MPa), >= 0; the next
        multipliers (see :func:`update_multipliers`).
    t_T : (n,) tangential traction (after the Coulomb return).
    g : (n,) gaps; normal : (n, 2) normals; xi : (n,) convected coordinates.
    active : (n,) t_N > 0. slip : (n,) active points that slide.
    history : trial friction history; commit it only after a converged step.
    reaction : (2,) total force on the obstacle ``-sum f w`` (N, over 2 pi), or None.
    load : force on the body along ``obs.direction`` ``(sum f w) . d`` (N), positive
        when the obstacle pushes on the body along its motion; for an obstacle that
        does not move (``direction`` None) the magnitude of the resultant; None
        without weights.
    """

    f: np.ndarray
    K: np.ndarray
    t_N: np.ndarray
    t_T: np.ndarray
    g: np.ndarray
    normal: np.ndarray
    xi: np.ndarray
    active: np.ndarray
    slip: np.ndarray
    history: SlipHistory
    reaction: np.ndarray | None = None
    load: float | None = None

    @property
    def penetration(self) -> float:
        """Largest penetration ``max(-g)`` over the active points (mm), 0 if none."""
        return float(np.max(-self.g[self.active], initial=0.0))


def _per_point(value, n: int, what: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    if np.any(v < 0) or not np.all(np.isfinite(v)):
        raise ValueError(f"contact: {what} must be finite and >= 0")
    return v


def normal_rate(kappa: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Rate of rotation of the normal, ``c = kappa / (1 + kappa g) = 1/(1/kappa + g)``.

    0 on flat parts (kappa = 0), 1/(r + g) on convex arcs, 1/g at convex corners
    (kappa = inf); 0 where the denominator vanishes (a point exactly on a corner, whose
    normal is then the fixed bisector).
    """
    inv = np.divide(1.0, kappa, out=np.full(kappa.shape, np.inf), where=kappa != 0)
    den = inv + g
    return np.divide(1.0, den, out=np.zeros(kappa.shape), where=np.isfinite(den) & (den != 0))


def _law(p: Projection, lam, eps_N, eps_T, mu: float, hist: SlipHistory | None):
    """Tractions and tangent at active points only (all arrays already restricted)."""
    n, tau = p.n, p.tau
    c = normal_rate(p.kappa, p.g)
    t_N = lam - eps_N * p.g  # > 0 here
    nn = n[:, :, None] * n[:, None, :]
    tt = tau[:, :, None] * tau[:, None, :]
    K = -eps_N[:, None, None] * nn + (t_N * c)[:, None, None] * tt
    m = len(t_N)
    t_T, slip = np.zeros(m), np.zeros(m, dtype=bool)
    if mu > 0 and hist is not None:
        old = ~np.isnan(hist.xi)
        dxi = np.where(old, p.xi - np.where(old, hist.xi, 0.0), 0.0)
        trial = np.where(old, hist.t_T + eps_T * dxi, 0.0)
        limit = mu * t_N
        slip = old & (np.abs(trial) > limit)
        sgn = np.sign(trial)
        t_T = np.where(slip, limit * sgn, trial)
        # dt_T/dx: stick eps_T (1 - c g) tau, slip -mu eps_N sign n, fresh contact 0
        dT = np.where(slip[:, None], (-mu * eps_N * sgn)[:, None] * n,
                      np.where(old, eps_T * (1.0 - c * p.g), 0.0)[:, None] * tau)
        K += -tau[:, :, None] * dT[:, None, :] + (t_T * c)[:, None, None] * (
            n[:, :, None] * tau[:, None, :])
    f = t_N[:, None] * n - t_T[:, None] * tau
    return f, K, t_N, t_T, slip


def contact_response(obs: Obstacle, x: np.ndarray, t: float, lam_N, eps_N, eps_T=0.0,
                     slip_state: SlipHistory | None = None,
                     weight: np.ndarray | None = None) -> ContactResponse:
    """Contact tractions on the body at the points ``x`` (current positions, (n, 2)).

    Parameters
    ----------
    obs : the obstacle (its position at ``t``, its friction coefficient).
    x : (n, 2) current positions ``X + u_h(X)`` of the contact points.
    t : pseudo-time.
    lam_N : (n,) or scalar normal multipliers (MPa), 0 for a pure penalty method.
    eps_N, eps_T : (n,) or scalar normal and tangential penalties (N/mm^3).
    slip_state : committed friction history (None = no point in contact before);
        ignored when ``obs.friction == 0``.
    weight : (n,) point weights (2 pi R ds); when given, the reaction is computed.

    Returns
    -------
    ContactResponse, with ``f = t_N n - t_T tau`` and ``K = df/dx`` (module docstring).

    Computed by :mod:`foamfe.contact.kernel` when the compiled kernels run
    (:mod:`foamfe.kernels`).
    """
    compiled = compiled_module("foamfe.contact.kernel")
    if compiled is not None:
        return compiled.contact_response(obs, x, t, lam_N, eps_N, eps_T, slip_state, weight)
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    npts = len(x)
    lam = _per_point(lam_N, npts, "lam_N")
    epsN = _per_point(eps_N, npts, "eps_N")
    epsT = _per_point(eps_T, npts, "eps_T")
    proj = obs.project(x, t)
    active = lam - epsN * proj.g > 0
    a = np.flatnonzero(active)
    f, K = np.zeros((npts, 2)), np.zeros((npts, 2, 2))
    t_N, t_T, slip = np.zeros(npts), np.zeros(npts), np.zeros(npts, dtype=bool)
    mu = obs.friction
    if a.size:
        sub = Projection(*(v[a] for v in proj))
        hist = None
        if mu > 0:
            h = slip_state if slip_state is not None else SlipHistory.initial(npts)
            hist = SlipHistory(h.xi[a], h.t_T[a])
        f[a], K[a], t_N[a], t_T[a], slip[a] = _law(sub, lam[a], epsN[a], epsT[a], mu, hist)
    history = SlipHistory(np.where(active, proj.xi, np.nan), t_T.copy())
    reaction = load = None
    if weight is not None:
        total = (f * np.asarray(weight, dtype=float)[:, None]).sum(axis=0)
        reaction = -total
        d = obs.direction
        load = float(total @ d) if d is not None else float(np.hypot(*total))
    return ContactResponse(f, K, t_N, t_T, proj.g, proj.n, proj.xi, active, slip,
                           history, reaction, load)


def update_multipliers(response: ContactResponse) -> np.ndarray:
    """Uzawa update after a converged Newton solve, ``lambda_N <- t_N``."""
    return response.t_N.copy()


def augmentation_converged(response: ContactResponse, lam_N, eps_N,
                           tol_gap: float) -> bool:
    """True when the penetration and the change of the multipliers, measured as the gap
    it corresponds to, are both at most ``tol_gap`` (mm), so that one tolerance governs
    both whatever the penalty:

    .. math:: \\max(-g) \\le tol_{gap}, \\quad
              \\max |t_N - \\lambda_N| / \\varepsilon_N \\le tol_{gap}
    """
    change = np.max(np.abs(response.t_N - lam_N) / eps_N, initial=0.0)
    ok = response.penetration <= tol_gap and change <= tol_gap
    log.debug("contact augmentation: penetration %.3e mm, multiplier change %.3e mm",
              response.penetration, change)
    return bool(ok)


def auto_penalty(E, h, factor: float = 10.0, ratio: float = 0.1):
    """Penalties scaled by the local stiffness, so no value has to be hunted for.

    .. math:: \\varepsilon_N = \\text{factor}\\cdot E/h, \\qquad
              \\varepsilon_T = \\text{ratio}\\cdot\\varepsilon_N

    E/h is the stiffness per unit area of a boundary layer of cells of size h; with
    factor 10 the penalty stiffens the contact ~10 times more than the body, so each
    Uzawa update removes roughly 90 % of the remaining penetration while the tangent
    stays well conditioned. ratio = 0.1 is the presentation's eps_T/eps_N
    (1e3/1e4); the elastic slip before sliding is then mu t_N / eps_T.

    Parameters
    ----------
    E : (n,) or scalar Young's modulus at the contact points (MPa; the cases use E(rho*_0),
        see :func:`foamfe.contact.term.contact_terms`).
    h : (n,) or scalar local cell size (mm), e.g. :func:`foamfe.contact.facet_size`.
    """
    E, h = np.asarray(E, dtype=float), np.asarray(h, dtype=float)
    if np.any(E <= 0) or np.any(h <= 0) or factor <= 0 or ratio < 0:
        raise ValueError("auto_penalty: E, h and factor must be > 0, ratio >= 0")
    eps_N = factor * E / h
    return eps_N, ratio * eps_N

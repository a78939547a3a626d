"""Compiled contact response (numba, optional): :func:`.laws.contact_response` point by
point.

The same equations as :mod:`.primitives` (closest point on segments, arcs and corners;
the nearest claim, the first piece winning ties) and :mod:`.laws` (augmented Lagrangian
normal traction, regularised Coulomb friction, the consistent tangent), in one loop over
the points. The numpy code stays the reference and the fallback (:mod:`foamfe.kernels`);
the tests compare the two. It exists because a contact boundary has a few hundred
points, where numpy's cost is the number of its calls, not the points: on the
indentation's 204 contact points one evaluation takes 534 µs with numpy, 66 µs here
(FEM's run evaluates it about 400 times).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .laws import ContactResponse, SlipHistory
from .primitives import ARC, SEGMENT

_jit = njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _piece(row, x0, x1):
    """(dist, g, n0, n1, kappa, xbar0, xbar1, xi) of one piece (primitives.*.closest)."""
    kind = row[0]
    if kind == SEGMENT:
        a0, a1, d0, d1, lo, hi, xi0 = row[1], row[2], row[3], row[4], row[5], row[6], row[7]
        r0, r1 = x0 - a0, x1 - a1
        s = r0 * d0 + r1 * d1
        n0, n1 = -d1, d0
        g = r0 * n0 + r1 * n1
        dist = abs(g) if lo <= s <= hi else math.inf
        return dist, g, n0, n1, 0.0, a0 + s * d0, a1 + s * d1, xi0 + s
    if kind == ARC:
        c0, c1, r, mid, half, o, xi_mid = row[1], row[2], row[3], row[4], row[5], row[6], row[7]
        r0, r1 = x0 - c0, x1 - c1
        rho = math.hypot(r0, r1)
        phi = o * ((mid - math.atan2(r1, r0) + math.pi) % (2.0 * math.pi) - math.pi)
        if rho > 0.0:
            e0, e1 = r0 / rho, r1 / rho
        else:   # at the centre every direction is closest: the sector's middle
            e0, e1 = math.cos(mid), math.sin(mid)
        g = o * (rho - r)
        dist = abs(g) if abs(phi) <= half else math.inf
        return dist, g, o * e0, o * e1, o / r, c0 + r * e0, c1 + r * e1, xi_mid + r * phi
    v0, v1, p0, p1, o, xi_v = row[1], row[2], row[3], row[4], row[5], row[6]
    r0, r1 = x0 - v0, x1 - v1
    d = math.hypot(r0, r1)
    if d > 0.0:
        e0, e1 = r0 / d, r1 / d
    else:       # on the vertex: the bisector
        e0, e1 = o * p0, o * p1
    return d, o * d, o * e0, o * e1, o * math.inf, v0, v1, xi_v


@_jit
def _response(table, x, c, lam, eps_N, eps_T, mu, xi_n, t_T_n, f, K, t_N, t_T, g, nrm,
              xi, active, slip, xi_new):
    """Fill the per-point arrays of a ContactResponse; 0, or the first failed check:
    1 a position is not finite (no piece's distance is), 2-4 lam, eps_N, eps_T not
    finite and >= 0."""
    friction = mu > 0.0
    for i in range(x.shape[0]):
        for code, v in ((2, lam[i]), (3, eps_N[i]), (4, eps_T[i])):
            if not (math.isfinite(v) and v >= 0.0):
                return code
    for i in range(x.shape[0]):
        y0, y1 = x[i, 0] - c[0], x[i, 1] - c[1]
        best = 0
        dbest = math.inf
        for k in range(table.shape[0]):
            dk = _piece(table[k], y0, y1)[0]
            if dk < dbest:
                best, dbest = k, dk
        if not math.isfinite(dbest):
            return 1
        _, gi, n0, n1, kappa, _, _, xii = _piece(table[best], y0, y1)
        g[i], nrm[i, 0], nrm[i, 1], xi[i] = gi, n0, n1, xii
        tN = lam[i] - eps_N[i] * gi
        for a in range(2):
            f[i, a] = 0.0
            for b in range(2):
                K[i, a, b] = 0.0
        t_N[i], t_T[i], slip[i], active[i], xi_new[i] = 0.0, 0.0, False, False, math.nan
        if not tN > 0.0:
            continue        # apart: no traction, no tangent, no friction work
        active[i], t_N[i], xi_new[i] = True, tN, xii
        den = (1.0 / kappa if kappa != 0.0 else math.inf) + gi   # laws.normal_rate
        cr = 1.0 / den if math.isfinite(den) and den != 0.0 else 0.0
        u0, u1 = n1, -n0                                          # tau
        eN = eps_N[i]
        K[i, 0, 0] = -eN * n0 * n0 + tN * cr * u0 * u0
        K[i, 0, 1] = -eN * n0 * n1 + tN * cr * u0 * u1
        K[i, 1, 0] = -eN * n1 * n0 + tN * cr * u1 * u0
        K[i, 1, 1] = -eN * n1 * n1 + tN * cr * u1 * u1
        tT = 0.0
        if friction and not math.isnan(xi_n[i]):   # fresh contact: t_T = 0, sticks
            trial = t_T_n[i] + eps_T[i] * (xii - xi_n[i])
            limit = mu * tN
            if abs(trial) > limit:
                sgn = 1.0 if trial > 0.0 else -1.0
                tT = limit * sgn
                slip[i] = True
                s = -mu * eN * sgn                    # dt_T/dx = s n
                q0, q1 = s * n0, s * n1
            else:
                tT = trial
                s = eps_T[i] * (1.0 - cr * gi)        # dt_T/dx = s tau
                q0, q1 = s * u0, s * u1
            w = tT * cr
            K[i, 0, 0] += -u0 * q0 + w * n0 * u0
            K[i, 0, 1] += -u0 * q1 + w * n0 * u1
            K[i, 1, 0] += -u1 * q0 + w * n1 * u0
            K[i, 1, 1] += -u1 * q1 + w * n1 * u1
        t_T[i] = tT
        f[i, 0] = tN * n0 - tT * u0
        f[i, 1] = tN * n1 - tT * u1
    return 0


def _points(value, n: int) -> np.ndarray:
    """(n,) contiguous float array of a per-point or scalar input."""
    if isinstance(value, np.ndarray) and value.shape == (n,) and value.dtype == np.float64:
        return np.ascontiguousarray(value)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def contact_response(obs, x: np.ndarray, t: float, lam_N, eps_N, eps_T=0.0,
                     slip_state: SlipHistory | None = None,
                     weight: np.ndarray | None = None) -> ContactResponse:
    """:func:`.laws.contact_response` computed by :func:`_response`."""
    x = np.ascontiguousarray(x, dtype=float).reshape(-1, 2)
    n = len(x)
    lam, eN, eT = _points(lam_N, n), _points(eps_N, n), _points(eps_T, n)
    mu = obs.friction
    hist = slip_state if slip_state is not None and mu > 0 else SlipHistory.initial(n)
    f, K = np.empty((n, 2)), np.empty((n, 2, 2))
    t_N, t_T, g, xi, xi_new = (np.empty(n) for _ in range(5))
    nrm = np.empty((n, 2))
    active, slip = np.empty(n, bool), np.empty(n, bool)
    failed = _response(obs.piece_table, x, obs.offset(t), lam, eN, eT, mu,
                       np.ascontiguousarray(hist.xi, dtype=float),
                       np.ascontiguousarray(hist.t_T, dtype=float),
                       f, K, t_N, t_T, g, nrm, xi, active, slip, xi_new)
    if failed == 1:
        raise ValueError("contact projection: non-finite point positions")
    if failed:
        what = ("lam_N", "eps_N", "eps_T")[failed - 2]
        raise ValueError(f"contact: {what} must be finite and >= 0")
    reaction = load = None
    if weight is not None:
        total = np.asarray(weight, dtype=float) @ f
        reaction = -total
        d = obs.direction
        load = float(total @ d) if d is not None else float(np.hypot(*total))
    return ContactResponse(f, K, t_N, t_T, g, nrm, xi, active, slip,
                           SlipHistory(xi_new, t_T.copy()), reaction, load)

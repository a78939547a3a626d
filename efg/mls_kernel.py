"""Compiled (numba, optional) MLS shape functions: :func:`efg.mls.mls_shape` point by point.

The same quantities as the numpy reference — the moment matrix A(x) of the shifted and
scaled basis, its Cholesky inverse, Φ_I = w_I p_I^T A^{-1} p(x) and the gradients from
A γ_{,k} = p_{,k} - Σ w_{I,k} c_I p_I, the count and the 1-norm condition number — for
the quartic and cubic weights, one group of points at a time over numba's threads.
Switched by :mod:`foamfe.kernels`; importing this module imports numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .mls import ShapeValues, exponents
from .weights import cubic, quartic

#: weight functions the kernel knows (others run in numpy)
KINDS = {quartic: 0, cubic: 1}


@njit(cache=True, nogil=True, error_model="numpy")
def _weight(r, kind):
    """(w(r), w'(r)/r) of efg.weights.quartic (kind 0) or cubic (kind 1)."""
    s = max(1.0 - r, 0.0)
    if kind == 0:
        return s * s * s * (1.0 + 3.0 * r), -12.0 * s * s
    if r <= 0.5:
        return 2.0 / 3.0 - 4.0 * r * r + 4.0 * r * r * r, -8.0 + 12.0 * r
    return 4.0 / 3.0 * s * s * s, -4.0 * s * s / r


@njit(cache=True, nogil=True, error_model="numpy")
def _basis(xi, eta, m, p):
    """p = (1, ξ, η, ξ², ξη, η²)[:m]."""
    p[0], p[1], p[2] = 1.0, xi, eta
    if m == 6:
        p[3], p[4], p[5] = xi * xi, xi * eta, eta * eta


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _shape_batch(xp, xn, rn, valid, m, kind, gradients, N, dNR, dNZ, count, cond):
    G, g, k = xp.shape[0], xp.shape[1], xn.shape[1]
    for a in prange(G):
        PI = np.empty((k, m))       # scaled nodal basis p_I
        A = np.empty((m, m))
        L = np.empty((m, m))
        X = np.empty((m, m))
        Ainv = np.empty((m, m))
        px = np.empty(m)
        gam = np.empty(m)
        rhs = np.empty((2, m))
        gk = np.empty((2, m))
        w = np.empty(k)
        gw = np.empty((2, k))
        c = np.empty(k)
        cR = (xp[a, :, 0].sum()) / g
        cZ = (xp[a, :, 1].sum()) / g
        hs, nv = 0.0, 0
        for I in range(k):
            if valid[a, I]:
                hs += rn[a, I]
                nv += 1
        h = hs / max(nv, 1)
        for I in range(k):
            _basis((xn[a, I, 0] - cR) / h, (xn[a, I, 1] - cZ) / h, m, PI[I])
        for q in range(g):
            xR, xZ = xp[a, q, 0], xp[a, q, 1]
            n_in = 0
            for I in range(k):
                w[I], gw[0, I], gw[1, I] = 0.0, 0.0, 0.0
                if not valid[a, I]:
                    continue
                dR, dZ = xR - xn[a, I, 0], xZ - xn[a, I, 1]
                ir = 1.0 / rn[a, I]
                r = np.sqrt(dR * dR + dZ * dZ) * ir
                wi, gi = _weight(r, kind)
                w[I] = wi
                gw[0, I], gw[1, I] = gi * ir * ir * dR, gi * ir * ir * dZ
                if wi != 0.0:
                    n_in += 1
            count[a, q] = n_in
            for i in range(m):
                for j in range(m):
                    A[i, j] = 0.0
            for I in range(k):
                if w[I] != 0.0:
                    for i in range(m):
                        wp = w[I] * PI[I, i]
                        for j in range(i + 1):
                            A[i, j] += wp * PI[I, j]
            for i in range(m):  # symmetric: the upper triangle from the lower
                for j in range(i + 1, m):
                    A[i, j] = A[j, i]
            ok = n_in >= m
            tiny = 0.0
            for i in range(m):
                tiny = max(tiny, abs(A[i, i]))
            tiny *= 1e-15
            # Cholesky A = L L^T, X = L^-1, A^-1 = X^T X (as efg.mls.spd_inverse)
            for j in range(m):
                d = A[j, j]
                for t in range(j):
                    d -= L[j, t] * L[j, t]
                if not d > tiny:
                    ok = False
                    d = 1.0
                L[j, j] = np.sqrt(d)
                for i in range(j + 1, m):
                    s = A[i, j]
                    for t in range(j):
                        s -= L[i, t] * L[j, t]
                    L[i, j] = s / L[j, j]
            if not ok:
                cond[a, q] = np.inf
                for I in range(k):
                    N[a, q, I] = 0.0
                    if gradients:
                        dNR[a, q, I] = 0.0
                        dNZ[a, q, I] = 0.0
                continue
            for i in range(m):
                X[i, i] = 1.0 / L[i, i]
                for j in range(i):
                    s = 0.0
                    for t in range(j, i):
                        s += L[i, t] * X[t, j]
                    X[i, j] = -s / L[i, i]
            for i in range(m):
                for j in range(i + 1):
                    s = 0.0
                    for t in range(i, m):
                        s += X[t, i] * X[t, j]
                    Ainv[i, j] = s
                    Ainv[j, i] = s
            na = ni = 0.0
            for i in range(m):
                ra = ri = 0.0
                for j in range(m):
                    ra += abs(A[i, j])
                    ri += abs(Ainv[i, j])
                na, ni = max(na, ra), max(ni, ri)
            cond[a, q] = na * ni
            _basis((xR - cR) / h, (xZ - cZ) / h, m, px)
            for i in range(m):
                s = 0.0
                for j in range(m):
                    s += Ainv[i, j] * px[j]
                gam[i] = s
            for I in range(k):
                s = 0.0
                for i in range(m):
                    s += PI[I, i] * gam[i]
                c[I] = s
                N[a, q, I] = w[I] * s
            if not gradients:
                continue
            # A gamma_,k = p_,k - sum_I w_I,k c_I p_I
            xi, eta = (xR - cR) / h, (xZ - cZ) / h
            for i in range(m):
                rhs[0, i] = 0.0
                rhs[1, i] = 0.0
            rhs[0, 1] = 1.0 / h
            rhs[1, 2] = 1.0 / h
            if m == 6:
                rhs[0, 3], rhs[0, 4] = 2.0 * xi / h, eta / h
                rhs[1, 4], rhs[1, 5] = xi / h, 2.0 * eta / h
            for I in range(k):
                if gw[0, I] != 0.0 or gw[1, I] != 0.0:
                    for d in range(2):
                        f = gw[d, I] * c[I]
                        for i in range(m):
                            rhs[d, i] -= f * PI[I, i]
            for d in range(2):
                for i in range(m):
                    s = 0.0
                    for j in range(m):
                        s += Ainv[i, j] * rhs[d, j]
                    gk[d, i] = s
            for I in range(k):
                sR = sZ = 0.0
                for i in range(m):
                    sR += PI[I, i] * gk[0, i]
                    sZ += PI[I, i] * gk[1, i]
                dNR[a, q, I] = w[I] * sR + gw[0, I] * c[I]
                dNZ[a, q, I] = w[I] * sZ + gw[1, I] * c[I]


def mls_shape(xp, xn, rn, valid, degree: int, kind: int, out=None,
              gradients: bool = True) -> ShapeValues:
    """:func:`efg.mls.mls_shape` with the weight of ``kind`` (see :data:`KINDS`)."""
    G, g, _ = xp.shape
    k = xn.shape[1]
    m = len(exponents(degree))
    if out is not None:
        N, dR, dZ = out
    else:
        N = np.empty((G, g, k))
        dR, dZ = (np.empty((G, g, k)), np.empty((G, g, k))) if gradients else (None, None)
    if not gradients:
        dR = dZ = np.empty((1, 1, 1))
    count = np.empty((G, g), dtype=np.intp)
    cond = np.empty((G, g))
    _shape_batch(np.ascontiguousarray(xp, dtype=float), np.ascontiguousarray(xn, dtype=float),
                 np.ascontiguousarray(rn, dtype=float), np.ascontiguousarray(valid), m, kind,
                 gradients, N, dR, dZ, count, cond)
    if not gradients:
        dR = dZ = None
    return ShapeValues(N, dR, dZ, count, cond)

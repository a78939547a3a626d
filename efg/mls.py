"""Moving least squares shape functions, batched over groups of points.

For an evaluation point x with neighbours I (weights w_I(x) = w(|x - x_I| / r_I)) and a
polynomial basis p of complete degree 1 (m = 3) or 2 (m = 6),

.. math::
    A(x) = \\sum_I w_I(x)\\, p_I p_I^T, \\qquad
    \\Phi_I(x) = p(x)^T A(x)^{-1} w_I(x)\\, p_I ,

with the basis shifted to a fixed centre :math:`\\bar x` and scaled by a length h,
:math:`p_I = p((x_I - \\bar x)/h)`, so that A is well conditioned. Polynomial
reproduction makes Φ independent of :math:`\\bar x` and h; we take the centre of the
point's group and the mean support radius of the group's neighbours, so the nodal basis
values are shared by all points of a group. With :math:`\\gamma = A^{-1} p(x)` and
:math:`c_I = p_I^T \\gamma`,

.. math::
    \\Phi_I = w_I c_I, \\qquad
    A \\gamma_{,k} = p_{,k} - \\sum_I w_{I,k} c_I p_I, \\qquad
    \\Phi_{I,k} = w_I\\, p_I^T \\gamma_{,k} + w_{I,k} c_I

(the derivative of A is never formed). Every entry of :math:`p p^T` is a monomial of
degree ≤ 2·degree, so A is gathered from 2·degree-order moments
:math:`\\sum_I w_I \\xi_I^a \\eta_I^b` (15 instead of 36 sums for the quadratic basis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from foamfe.kernels import compiled_module

BASES = {"linear": 1, "quadratic": 2}


def exponents(degree: int) -> np.ndarray:
    """(m, 2) exponents (a, b) of the monomials ξ^a η^b of total degree ≤ ``degree``.

    Ordered by degree, then by decreasing a: 1, ξ, η, ξ², ξη, η², ...
    """
    return np.array([(d - j, j) for d in range(degree + 1) for j in range(d + 1)])


def monomials(xi: np.ndarray, eta: np.ndarray, degree: int) -> np.ndarray:
    """Monomials :math:`\\xi^a \\eta^b`, a + b ≤ degree, stacked on a new FIRST axis.

    Built by the recurrence :math:`\\xi^a\\eta^b = \\xi \\cdot \\xi^{a-1}\\eta^b`
    (a = 0: :math:`\\eta^b = \\eta \\cdot \\eta^{b-1}`), one product per monomial, in the order
    of :func:`exponents`; the component-first layout keeps every row contiguous.
    """
    e = exponents(degree)
    out = np.empty((len(e),) + np.shape(xi))
    out[0] = 1.0
    lookup = {tuple(x): q for q, x in enumerate(e)}
    for q, (a, b) in enumerate(e[1:], start=1):
        if a > 0:
            np.multiply(out[lookup[a - 1, b]], xi, out=out[q])
        else:
            np.multiply(out[lookup[a, b - 1]], eta, out=out[q])
    return out


def monomial_gradients(q: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """∂/∂ξ and ∂/∂η of the monomials ``q`` (from :func:`monomials`, same degree).

    .. math:: \\partial_\\xi (\\xi^a\\eta^b) = a\\,\\xi^{a-1}\\eta^b, \\quad
              \\partial_\\eta (\\xi^a\\eta^b) = b\\,\\xi^a\\eta^{b-1}
    """
    e = exponents(degree)
    lookup = {tuple(x): i for i, x in enumerate(e)}
    dxi, deta = np.zeros_like(q), np.zeros_like(q)
    for i, (a, b) in enumerate(e):
        if a > 0:
            np.multiply(q[lookup[a - 1, b]], a, out=dxi[i])
        if b > 0:
            np.multiply(q[lookup[a, b - 1]], b, out=deta[i])
    return dxi, deta


def moment_index(degree: int) -> np.ndarray:
    """(m*m,) index of the monomial p_a p_b in the list of degree 2·degree monomials."""
    e, e2 = exponents(degree), exponents(2 * degree)
    lookup = {tuple(x): q for q, x in enumerate(e2)}
    return np.array([lookup[tuple(a + b)] for a in e for b in e])


def spd_inverse(A: np.ndarray, rtol: float = 1e-15) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of many small symmetric positive definite matrices, vectorised.

    Cholesky :math:`A = L L^T`, :math:`X = L^{-1}` by forward substitution, then
    :math:`A^{-1} = X^T X`; the loops run over the matrix size m only, every
    operation acts on all matrices at once (component-first layout).

    Parameters
    ----------
    A : (m, m, ...) matrices, components first.
    rtol : a pivot below ``rtol`` times the largest diagonal entry marks the matrix
        as not positive definite.

    Returns
    -------
    Ainv : (..., m, m) inverses, matrices last (the layout ``np.matmul`` wants);
        meaningless where not ok.
    ok : (...) True where the Cholesky factorisation succeeded.
    """
    m = A.shape[0]
    ok = np.ones(A.shape[2:], dtype=bool)
    tiny = rtol * np.abs(np.einsum("ii...->i...", A)).max(axis=0)
    # Cholesky, entry by entry: every operation is one contiguous (...)-array op
    L = [[None] * m for _ in range(m)]
    inv_d = [None] * m  # 1 / L_jj
    for j in range(m):
        d = A[j, j].copy()
        for k in range(j):
            d -= L[j][k] * L[j][k]
        bad = ~(d > tiny)
        if bad.any():
            ok &= ~bad
            d[bad] = 1.0
        np.sqrt(d, out=d)
        L[j][j], inv_d[j] = d, 1.0 / d
        for i in range(j + 1, m):
            s = A[i, j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            s *= inv_d[j]
            L[i][j] = s
    # X = L^{-1} (lower triangular) by forward substitution
    X = [[None] * m for _ in range(m)]
    for i in range(m):
        X[i][i] = inv_d[i]
        for j in range(i):
            s = L[i][j] * X[j][j]
            for k in range(j + 1, i):
                s += L[i][k] * X[k][j]
            s *= -inv_d[i]
            X[i][j] = s
    # A^{-1} = X^T X, each entry once (symmetric): (X^T X)_ij = sum_{k >= i} X_ki X_kj
    Ainv = np.empty(A.shape[2:] + (m, m))
    for i in range(m):
        for j in range(i + 1):
            s = X[i][i] * X[i][j]
            for k in range(i + 1, m):
                s += X[k][i] * X[k][j]
            Ainv[..., i, j] = s
            Ainv[..., j, i] = s
    return Ainv, ok


@dataclass
class ShapeValues:
    """MLS values at groups of points (G groups of g points, rows of width k).

    Attributes
    ----------
    N, dN_dR, dN_dZ : (G, g, k) shape functions and reference gradients (the gradients
        are None when not asked for).
    count : (G, g) number of neighbours with w_I(x) > 0.
    cond : (G, g) 1-norm condition number of A(x) in the scaled basis
        (``np.linalg.cond(A, 1)``); inf where A is singular or count < m.
    """

    N: np.ndarray
    dN_dR: np.ndarray
    dN_dZ: np.ndarray
    count: np.ndarray
    cond: np.ndarray


def mls_shape(xp: np.ndarray, xn: np.ndarray, rn: np.ndarray, valid: np.ndarray,
              degree: int, weight, out: tuple | None = None,
              gradients: bool = True) -> ShapeValues:
    """MLS shape functions and gradients for G groups of g points.

    Parameters
    ----------
    xp : (G, g, 2) evaluation points.
    xn : (G, k, 2) coordinates of each group's neighbour nodes (padded rows).
    rn : (G, k) their support radii.
    valid : (G, k) False on padding entries (they get w = 0).
    degree : 1 (linear basis) or 2 (quadratic basis).
    weight : callable r -> (w(r), w'(r)/r), see :mod:`efg.weights`.
    out : optional (N, dN_dR, dN_dZ) arrays of shape (G, g, k) to write into.
    gradients : False skips the gradients (dN_dR, dN_dZ are then None): the values at
        the nodes, for output, need N only.

    Returns
    -------
    ShapeValues. Points with count < m or a singular A get N = 0 and cond = inf; the
    caller decides what to do with them (:func:`efg.discretization` raises).

    With numba (see :mod:`foamfe.kernels`) the quartic and cubic weights run in the
    compiled :mod:`efg.mls_kernel`, point by point.
    """
    compiled = compiled_module("efg.mls_kernel")
    if compiled is not None and weight in compiled.KINDS:
        return compiled.mls_shape(xp, xn, rn, valid, degree, compiled.KINDS[weight], out,
                                  gradients)
    G, g, _ = xp.shape
    m = len(exponents(degree))
    centre = xp.mean(axis=1)  # (G, 2), the basis shift x̄
    nv = np.maximum(valid.sum(axis=1), 1)
    h = np.where(valid, rn, 0.0).sum(axis=1) / nv  # (G,) scaling length
    hc = h[:, None]
    # padding entries move far outside their own support (w = 0 there, no masking
    # passes later) while their scaled monomials stay of moderate size: with L at
    # least the largest radius and the group's spread, r >= (4*sqrt(2) - 1) > 1
    spread = np.abs(xp - centre[:, None]).max(axis=(1, 2))
    L = np.maximum(rn.max(axis=1, initial=0.0), spread)
    L = np.where(L > 0, L, 1.0)[:, None]
    xn = np.where(valid[..., None], xn, (centre + 4.0 * L)[:, None, :])
    rn = np.where(valid, rn, L)

    # weights and their x-gradients, (G, g, k)
    dR = xp[:, :, None, 0] - xn[:, None, :, 0]
    dZ = xp[:, :, None, 1] - xn[:, None, :, 1]
    inv_r = (1.0 / rn)[:, None, :]
    r = dR * dR
    r += dZ * dZ
    np.sqrt(r, out=r)
    r *= inv_r
    w, gw = weight(r)
    count = np.count_nonzero(w, axis=-1)

    # scaled nodal basis (G, nq, k) and moments (G, nq, g) -> A (m, m, G, g)
    Q = monomials((xn[..., 0] - centre[:, :1]) / hc, (xn[..., 1] - centre[:, 1:]) / hc,
                  2 * degree).transpose(1, 0, 2)
    Pt = Q[:, :m]  # (G, m, k): the basis monomials come first
    M = np.matmul(Q, np.swapaxes(w, 1, 2))
    A = np.swapaxes(M, 0, 1)[moment_index(degree)].reshape(m, m, G, g)

    ok = count >= m
    if not ok.all():
        A[:, :, ~ok] = np.eye(m)[..., None]  # these points are rejected below
    Ainv, pd = spd_inverse(A)
    ok &= pd
    # 1-norm condition number; A and its inverse are symmetric, so row sums will do
    cond = np.abs(A).sum(axis=0).max(axis=0) * np.abs(Ainv).sum(axis=-1).max(axis=-1)
    cond[~ok] = np.inf

    # basis at the points and its x-gradient, (m, G, g)
    p = monomials((xp[..., 0] - centre[:, :1]) / hc, (xp[..., 1] - centre[:, 1:]) / hc,
                  degree)
    gamma = np.matmul(Ainv, p.transpose(1, 2, 0)[..., None])[..., 0]  # (G, g, m)
    c = np.matmul(gamma, Pt)  # (G, g, k), c_I = p_I . gamma
    if not gradients:
        N = np.multiply(w, c, out=None if out is None else out[0])
        N[~ok] = 0.0
        return ShapeValues(N, None, None, count, cond)

    gw *= inv_r
    gw *= inv_r
    WC = np.empty((G, 2 * g, r.shape[-1]))  # becomes [w_I,R c_I ; w_I,Z c_I]
    np.multiply(gw, dR, out=WC[:, :g])
    np.multiply(gw, dZ, out=WC[:, g:])
    WC[:, :g] *= c
    WC[:, g:] *= c
    pxi, peta = monomial_gradients(p, degree)
    N, dN_dR, dN_dZ = out if out is not None else (np.empty_like(w) for _ in range(3))
    np.multiply(w, c, out=N)
    # A gamma_,k = p_,k - sum_I w_I,k c_I p_I, both directions at once
    rhs = np.stack([pxi, peta]).transpose(2, 0, 3, 1) / h[:, None, None, None]
    rhs -= np.matmul(WC, np.swapaxes(Pt, 1, 2)).reshape(G, 2, g, m)
    gk = np.matmul(Ainv[:, None], rhs[..., None])[..., 0]  # (G, 2, g, m)
    for j, dN in enumerate((dN_dR, dN_dZ)):
        np.matmul(gk[:, j], Pt, out=dN)  # (G, g, k)
        dN *= w
        dN += WC[:, j * g:(j + 1) * g]
    if not ok.all():
        bad = ~ok
        N[bad], dN_dR[bad], dN_dZ[bad] = 0.0, 0.0, 0.0
    return ShapeValues(N, dN_dR, dN_dZ, count, cond)

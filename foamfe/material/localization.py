"""Loss of ellipticity (Rice's localization criterion) from the material tangent.

A deformation band with unit normal N (in the reference R–Z plane) can form where the
acoustic tensor of the tangent :math:`\\mathbb{A} = \\partial P / \\partial F`,

.. math:: Q_{ik}(N) = \\mathbb{A}_{iJkL}\\, N_J N_L \\qquad (i, k, J, L \\in \\{R, Z\\}),

becomes singular: :math:`\\det Q(N) \\le 0` for some N (Rice 1976; de Borst et al.,
"Nonlinear finite element analysis of solids and structures", §6.2). There the
quasi-static boundary value problem is ill-posed: a rate-independent softening or
strongly non-associated material then localizes into bands as thin as the mesh allows,
and the answers depend on the mesh. Only in-plane normals are scanned (axisymmetric
bands are cones in the R–Z plane).

With :math:`N = (\\cos\\theta, \\sin\\theta)` every entry of Q is a quadratic form in
(cos θ, sin θ), so det Q(θ) is a quartic form; it is even in N, so θ ∈ [0, π) suffices.
"""

from __future__ import annotations

import numpy as np

# index of the component F_iJ in the (RR, RZ, ZR, ZZ, TT) layout
_F = {(0, 0): 0, (0, 1): 1, (1, 0): 2, (1, 1): 3}


def acoustic_quartic(A: np.ndarray) -> np.ndarray:
    """Coefficients of :math:`\\det Q(\\theta) = \\sum_{j=0}^{4} a_j \\cos^{4-j}\\theta
    \\sin^j\\theta` at every point.

    Parameters
    ----------
    A : (n, 5, 5) tangent dP/dF, components (RR, RZ, ZR, ZZ, TT).

    Returns
    -------
    (n, 5) coefficients a_0 … a_4.
    """
    A = np.asarray(A, dtype=float)

    def quadratic(i, k):  # Q_ik = c² A_iRkR + c s (A_iRkZ + A_iZkR) + s² A_iZkZ
        return (A[:, _F[i, 0], _F[k, 0]], A[:, _F[i, 0], _F[k, 1]] + A[:, _F[i, 1], _F[k, 0]],
                A[:, _F[i, 1], _F[k, 1]])

    def product(x, y):  # coefficients of the product of two quadratic forms
        return np.stack([x[0] * y[0], x[0] * y[1] + x[1] * y[0],
                         x[0] * y[2] + x[1] * y[1] + x[2] * y[0],
                         x[1] * y[2] + x[2] * y[1], x[2] * y[2]], axis=1)

    return product(quadratic(0, 0), quadratic(1, 1)) - product(quadratic(0, 1), quadratic(1, 0))


def ellipticity(A: np.ndarray, angles: int = 36) -> np.ndarray:
    """Normalized ellipticity indicator at every point.

    .. math:: e = \\frac{\\min_\\theta \\det Q(\\theta)}{\\max_\\theta |\\det Q(\\theta)|}
              \\in [-1, 1]

    e = 1 for an isotropic elastic tangent (det Q independent of N), e ≤ 0 where the
    tangent has lost ellipticity. det Q (period π in θ) is sampled at ``angles``
    normals; the smallest sample is refined twice at the vertex of the parabola
    through it and its neighbours at ±Δθ, then ±Δθ/4 (the maximum is the sampled one, or |min| where that is larger).

    Parameters
    ----------
    A : (n, 5, 5) tangent dP/dF.
    angles : samples of θ in [0, π).

    Returns
    -------
    (n,) e (1 where det Q vanishes for every N, i.e. A = 0).
    """
    step = np.pi / angles
    a0, a1, a2, a3, a4 = acoustic_quartic(A).T.copy()

    def value(theta):  # the quartic at θ (one per point, or a column for all), nested in sin θ
        c, s = np.cos(theta), np.sin(theta)
        c2 = c * c
        return a0 * c2 * c2 + s * (a1 * c2 * c + s * (a2 * c2 + s * (a3 * c + s * a4)))

    d = value(np.arange(angles)[:, None] * step).T               # (n, angles)
    theta, h = d.argmin(axis=1) * step, step
    low = d.min(axis=1)
    for _ in range(2):
        left, mid, right = value(theta - h), value(theta), value(theta + h)
        curvature = left - 2 * mid + right
        shift = np.divide(0.5 * (left - right), curvature, out=np.zeros(len(d)),
                          where=curvature > 0)
        theta = theta + np.clip(shift, -1.0, 1.0) * h
        low = np.minimum(low, value(theta))
        h /= 4
    scale = np.maximum(np.abs(d).max(axis=1), -low)  # the refined minimum may exceed the samples
    return np.divide(low, scale, out=np.ones(len(d)), where=scale > 0)

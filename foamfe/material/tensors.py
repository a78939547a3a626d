"""Closed-form functions of symmetric 2x2 tensors (the R-Z block; the hoop entry is apart).

A symmetric positive 2x2 tensor b with mean m = (b11 + b22)/2, half difference
w = (b11 - b22)/2, determinant D = b11 b22 - b12^2 and y = (w^2 + b12^2)/m^2 (< 1) has

    ln b = 1/2 ln D I + h(y) (b - m I)/m,   h(y) = atanh(sqrt y)/sqrt y = sum y^k/(2k+1),

an analytic function of the entries: no eigenvectors, no special case for equal
eigenvalues (a Taylor series is used for small y, where the closed form cancels).
"""

from __future__ import annotations

import numpy as np

_Y_SERIES = 0.02   # below this y use the series (closed-form relative error < 1e-14 above)
_N_TERMS = 12      # y^12/25 < 1e-21 at the switch


def h_and_slope(y: np.ndarray, m: np.ndarray, D: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h(y) = atanh(sqrt y)/sqrt y and h'(y) = (1/(1 - y) - h)/(2y).

    ``m, D, d = m sqrt(y)`` are passed to evaluate the closed form stably at large
    stretch ratios: atanh(sqrt y) = 1/2 ln(l1/l2), l1 = m + d, l2 = D/l1, 1 - y = D/m^2.
    """
    h = np.empty_like(y)
    dh = np.empty_like(y)
    small = y < _Y_SERIES
    if small.any():
        ys = y[small]
        hs = np.full_like(ys, 1.0 / (2 * _N_TERMS + 1))
        dhs = np.full_like(ys, _N_TERMS / (2 * _N_TERMS + 1))
        for k in range(_N_TERMS - 1, -1, -1):
            hs = hs * ys + 1.0 / (2 * k + 1)
            if k >= 1:
                dhs = dhs * ys + k / (2 * k + 1)
        h[small] = hs
        dh[small] = dhs
    big = ~small
    if big.any():
        yb, mb, Db, db = y[big], m[big], D[big], d[big]
        l1 = mb + db
        hb = 0.5 * np.log(l1 * l1 / Db) * mb / db   # ln(l1/l2) = ln(l1^2/D)
        h[big] = hb
        dh[big] = (mb * mb / Db - hb) / (2.0 * yb)
    return h, dh


def log_sym2(b11: np.ndarray, b12: np.ndarray, b22: np.ndarray, D: np.ndarray | None = None,
             derivative: bool = False):
    """eps = 1/2 ln b of symmetric positive 2x2 tensors, optionally with d eps / d b.

    eps11 = 1/4 ln D + c w,  eps22 = 1/4 ln D - c w,  eps12 = c b12,  c = h(y)/(2m).

    Parameters
    ----------
    b11, b12, b22 : (n,) entries of b.
    D : (n,) det b if known more accurately than b11 b22 - b12^2 (e.g. det(F)^2 det G).
    derivative : also return L (3, 3, n) (component-first), L[i, j] = d eps_i / d b_j with
        the orders (11, 12, 22) for both (b12 treated as one independent variable).

    Returns
    -------
    (eps11, eps12, eps22) or (eps11, eps12, eps22, L)
    """
    m = 0.5 * (b11 + b22)
    w = 0.5 * (b11 - b22)
    if D is None:
        D = b11 * b22 - b12 * b12
    r2 = w * w + b12 * b12
    y = r2 / (m * m)
    h, dh = h_and_slope(y, m, D, np.sqrt(r2))
    c = h / (2.0 * m)
    q = 0.25 * np.log(D)
    e11, e22, e12 = q + c * w, q - c * w, c * b12
    if not derivative:
        return e11, e12, e22
    n = b11.shape[0]
    iD4 = 0.25 / D
    gq = (b22 * iD4, -2.0 * b12 * iD4, b11 * iD4)          # grad of 1/4 ln D
    im = 1.0 / m
    im2 = im * im
    ym = y * im
    gy = (w * im2 - ym, 2.0 * b12 * im2, -w * im2 - ym)      # grad of y
    k1 = dh * 0.5 * im
    k2 = 0.5 * c * im
    gc = (k1 * gy[0] - k2, k1 * gy[1], k1 * gy[2] - k2)      # grad of c (grad m = (1/2, 0, 1/2))
    L = np.empty((3, 3, n))
    hc = 0.5 * c
    L[0, 0] = gq[0] + w * gc[0] + hc
    L[0, 1] = gq[1] + w * gc[1]
    L[0, 2] = gq[2] + w * gc[2] - hc
    L[2, 0] = gq[0] - w * gc[0] - hc
    L[2, 1] = gq[1] - w * gc[1]
    L[2, 2] = gq[2] - w * gc[2] + hc
    L[1, 0] = b12 * gc[0]
    L[1, 1] = b12 * gc[1] + c
    L[1, 2] = b12 * gc[2]
    return e11, e12, e22, L


def exp2_sym2(e11: np.ndarray, e12: np.ndarray, e22: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b = exp(2 eps) of symmetric 2x2 tensors.

    exp(A) = e^m [cosh(d) I + sinh(d)/d (A - m I)], m = tr A/2, d = sqrt(w^2 + A12^2),
    with A = 2 eps (sinh(d)/d by its series for small d).
    """
    m = e11 + e22
    w = e11 - e22
    a12 = 2.0 * e12
    d = np.sqrt(w * w + a12 * a12)
    em = np.exp(np.minimum(m, 700.0))
    ch = np.cosh(np.minimum(d, 700.0))
    small = d < 1e-4
    with np.errstate(invalid="ignore", divide="ignore"):
        sh = np.where(small, 1.0 + d * d / 6.0, np.sinh(np.minimum(d, 700.0)) / np.where(small, 1.0, d))
    return em * (ch + sh * w), em * sh * a12, em * (ch - sh * w)

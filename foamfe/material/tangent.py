"""The consistent tangent A = dP/dF of the foam update (see :mod:`foamfe.material.foam`).

    d tau = (2G/g) dev(d eps) + I (a_v d eps_v + a_e n:d eps + a_eta d eta)
            + s (b_v d eps_v + b_e n:d eps + b_eta d eta),
    d eps = L : d b^e_tr,  d b^e_tr = dF G_n F^T + F G_n dF^T,  d eta = dE/E,
    dP = d tau F^-T - P dF^T F^-T.
"""

from __future__ import annotations

import numpy as np

_SQRT6 = np.sqrt(6.0)
_DELTA = np.array([1.0, 0.0, 1.0, 1.0])   # identity in (rr, rz, zz, tt)


def plastic_coefficients(prm, p_tr: np.ndarray, q_tr: np.ndarray, K: np.ndarray, G: np.ndarray,
                         sol, ok: np.ndarray) -> tuple[np.ndarray, ...]:
    """Coefficients of d tau at plastic points from linearising the local problem.

    With a = 1 + 2 K b^2 dl, g = 1 + 6 G dl and the yield derivatives
    Phi_p = 2p + p_t - p_c, Phi_q = 2q/alpha^2, Phi_e = -(p + p_t) H:
    d dl = L_v d eps_v + L_e n:d eps + L_eta d eta, and d(-p), ds follow from
    p = p_tr/a, s = s_tr/g.
    """
    b2 = prm.beta ** 2
    a, g, p, q, dl, pc, H = sol.a[ok], sol.g[ok], sol.p[ok], sol.q[ok], sol.dl[ok], sol.p_c[ok], sol.H[ok]
    iK = 1.0 / K
    Phi_p = 2.0 * p + prm.p_t - pc
    Phi_q = 2.0 * q / prm.alpha ** 2
    Phi_e = -(p + prm.p_t) * H
    Phi_pp = Phi_p - Phi_e * iK
    ia, ig = 1.0 / a, 1.0 / g
    P2 = -2.0 * b2 * dl * p * ia
    P3 = -2.0 * K * b2 * p * ia
    Q2 = -6.0 * dl * q * ig
    Q3 = -6.0 * G * q * ig
    iden = 1.0 / (Phi_pp * P3 + Phi_q * Q3)
    Cp = Phi_pp * ia + Phi_e * iK
    Cq = Phi_q * ig
    CK = Phi_pp * P2 - Phi_e * (p_tr - p) * iK * iK
    CG = Phi_q * Q2
    Lv = Cp * K * iden
    Le = -Cq * _SQRT6 * G * iden
    Leta = -(Cp * p_tr + Cq * q_tr + CK * K + CG * G) * iden
    a_v = K * ia - P3 * Lv
    a_e = -P3 * Le
    a_eta = -(p_tr * ia + P2 * K) - P3 * Leta
    b_v = -6.0 * G * Lv * ig
    b_e = -6.0 * G * Le * ig
    b_eta = (1.0 - 6.0 * G * Leta) * ig
    return a_v, a_e, a_eta, b_v, b_e, b_eta


def fill_tangent(A, L, Ms, F33, Ws, ds, dd, ss, P, cdev, fac, a_v, a_e, a_eta, b_v, b_e, b_eta) -> None:
    """Fill A = dP/dF (n, 5, 5) by the chain rule (see the module docstring).

    ``L`` (3, 3, n) is d eps/d b (in-plane), ``Ms`` = F G_n, ``Ws`` = F^-T, ``ds`` the
    trial deviatoric strain and ``dd`` = ds:ds, ``ss`` the final deviatoric stress,
    ``cdev`` = 2G/g, ``fac`` = d eta/d ln J; the coefficients as above (``a_e`` None
    when no point is plastic).

    Works component-first ((rows, cols, n) arrays: contiguous per entry, no strided
    broadcasting), then transposes once into A.
    """
    n = F33.shape[0]
    M11, M12, M21, M22 = Ms
    W11, W12, W21, W22 = Ws
    # d eps / dF: in-plane rows (11, 12, 22) = L . d b/dF, hoop row = dF33/F33
    Je = np.zeros((4, 5, n))
    L0, L1, L2 = L[:, 0], L[:, 1], L[:, 2]
    Je[:3, 0] = 2.0 * L0 * M11 + L1 * M21
    Je[:3, 1] = 2.0 * L0 * M12 + L1 * M22
    Je[:3, 2] = L1 * M11 + 2.0 * L2 * M21
    Je[:3, 3] = L1 * M12 + 2.0 * L2 * M22
    iF33 = 1.0 / F33
    Je[3, 4] = iF33
    dev = Je[0] + Je[2] + Je[3]                    # d eps_v / dF (5, n)
    deta = np.empty((5, n))                        # d eta / dF = fac F^-T
    deta[0], deta[1], deta[2], deta[3], deta[4] = W11, W12, W21, W22, iF33
    deta *= fac
    vol = a_v * dev + a_eta * deta
    dvs = b_eta * deta
    if a_e is not None:
        d11, d12, d22, d33 = ds
        pos = dd > 0
        inv = np.zeros(n)
        inv[pos] = 1.0 / np.sqrt(dd[pos])
        nde = (d11 * inv) * Je[0] + (2.0 * d12 * inv) * Je[1] + (d22 * inv) * Je[2] + (d33 * inv) * Je[3]
        vol += a_e * nde
        dvs += b_v * dev + b_e * nde
    Jt = Je
    Jt *= cdev
    vol -= (cdev / 3.0) * dev
    Jt[0] += vol
    Jt[2] += vol
    Jt[3] += vol
    for i in range(4):
        Jt[i] += ss[i] * dvs
    # dP = d tau F^-T - P dF^T F^-T
    Ac = np.empty((5, 5, n))
    np.multiply(Jt[0], W11, out=Ac[0])
    Ac[0] += Jt[1] * W21
    np.multiply(Jt[0], W12, out=Ac[1])
    Ac[1] += Jt[1] * W22
    np.multiply(Jt[1], W11, out=Ac[2])
    Ac[2] += Jt[2] * W21
    np.multiply(Jt[1], W12, out=Ac[3])
    Ac[3] += Jt[2] * W22
    np.multiply(Jt[3], iF33, out=Ac[4])
    Pm = ((P[:, 0], P[:, 1]), (P[:, 2], P[:, 3]))
    Wm = ((W11, W12), (W21, W22))
    for i in range(2):
        for j in range(2):
            for l in range(2):
                for k in range(2):
                    Ac[2 * i + j, 2 * l + k] -= Pm[i][k] * Wm[l][j]
    Ac[4, 4] -= P[:, 4] * iF33
    A[:] = Ac.transpose(2, 0, 1)

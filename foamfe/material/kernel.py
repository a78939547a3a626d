"""Compiled point kernel of :meth:`CrushableFoam.update` (numba, optional).

The same equations as :mod:`foamfe.material.foam`, :mod:`.returnmap`, :mod:`.tangent`
and :mod:`.tensors`, written for one point at a time and compiled, so that the update
is not bound by numpy's temporaries: the trial state, the scalar local Newton solve of
the exponential-map return, the Duvaut–Lions blend and the consistent tangent. The
numpy implementation stays the reference (tests compare the two to round-off) and the
fallback (:mod:`foamfe.kernels`): without numba, with ``FOAMFE_KERNELS=numpy``, for table
hardening laws and for the substepping of failed points. Importing this module imports
numba (about 0.5 s): :mod:`.foam` does so on first use.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .hardening import AnalyticHardening, _conversion_constants
from .returnmap import STEP_TOL

_SQRT6 = math.sqrt(6.0)
# ``tangent`` values of point() beyond True/False, for the substepping: the tangent's parts
# (L, Je, coef) without A, or A and its parts
_PARTS, _ALL = 2, 3


def constants(material) -> tuple[np.ndarray, np.ndarray] | None:
    """(model constants, hardening constants) for the kernel, or None where it does not
    apply (hardening other than the analytic law)."""
    prm = material.params
    hard = material.hardening
    if type(hard) is not AnalyticHardening:
        return None
    model = np.array([prm.rho_rel, prm.c * prm.E_matrix, prm.gamma, prm.nu, prm.alpha,
                      prm.beta ** 2, prm.p_t, prm.p_c0, material.yield_tol,
                      material.max_iter, float(material.elastic_only), prm.beta])
    a, b, pt = _conversion_constants(prm)
    law = np.array([prm.sigma_c0, hard.h, hard.s_d, hard.eps_d, hard._inv_vol,
                    hard._sigma_min, hard.p_c_min, a, b, pt])
    return model, law


_NO_GUESS = np.zeros(0)   # point() reads a guess only from an array of all the points


def update(F, Fn, be_n, eps_n, tangent: bool, model, law, r: float, out: dict,
           substeps: int = 1, guess: np.ndarray | None = None) -> None:
    """Fill ``out`` (the arrays of :meth:`CrushableFoam.update`) at every point; plastic
    points in ``substeps`` substeps (rate-independent only); the local solves start from
    ``guess`` (n,) where that is > 0 (single returns only)."""
    A = out["A"] if tangent else np.empty((1, 5, 5))
    guess = _NO_GUESS if guess is None else np.ascontiguousarray(guess, dtype=float)
    _kernel(np.ascontiguousarray(F), np.ascontiguousarray(Fn), np.ascontiguousarray(be_n),
            np.ascontiguousarray(eps_n), tangent, model, law, float(r), int(substeps),
            out["P"], A, out["be"], out["eps"], out["tau"], out["rho"], out["failed"],
            out["plastic"], out["local"], guess, out["dl"])


# numba caches the compiled functions on disk (__pycache__): the first run pays ~6 s.
# Fast-math without "nnan"/"ninf" (the inadmissible-F checks need isfinite): fused
# multiply-adds, reciprocals and reassociation, 6-8 % faster (23.4 -> 22.0 ms plastic,
# 9.7 -> 8.9 ms elastic for 44.8k points on one thread); still numpy's values to 1e-12
_FASTMATH = {"contract", "arcp", "reassoc", "nsz"}
_jit = njit(cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)


@_jit
def hardening(e, law):
    """p_c(eps_v_p) and its slope, clamped at p_c_min (AnalyticHardening)."""
    s0, h, s_d, eps_d, inv_vol = law[0], law[1], law[2], law[3], law[4]
    s_min, pc_min, a, b, pt = law[5], law[6], law[7], law[8], law[9]
    ea = e * inv_vol
    ied = 1.0 / eps_d
    ex = math.exp(min(ea * ied, 250.0))
    sig = s0 + h * ea + s_d * (ex - 1.0)
    dsig = h + s_d * ied * ex
    s = max(sig, s_min)
    iden = 1.0 / (pt + s * (1.0 / 3.0))
    pc = s * (a * s + b) * iden if sig >= s_min else 0.0
    dpc = (a * s * s * (1.0 / 3.0) + 2.0 * a * pt * s + b * pt) * (iden * iden) * dsig * inv_vol
    if pc < pc_min:
        return pc_min, 0.0
    return pc, dpc


@_jit
def residual(dl, p_tr, q_tr, K, G, eps_n, model, law):
    """r(dl), dr/d(dl) and (a, g, p, q, eps_v_p, p_c, H) of returnmap._residual."""
    ia2 = 1.0 / model[4] ** 2
    b2, pt, s = model[5], model[6], 1.0 / model[7] ** 2
    a = 1.0 + 2.0 * K * b2 * dl
    g = 1.0 + 6.0 * G * dl
    ia, ig = 1.0 / a, 1.0 / g
    p = p_tr * ia
    q = q_tr * ig
    ev = eps_n + (p_tr - p) / K
    pc, H = hardening(ev, law)
    r = (q * q * ia2 + (p + pt) * (p - pc)) * s
    dp = -2.0 * K * b2 * p * ia
    dq = -6.0 * G * q * ig
    de = 2.0 * b2 * p * ia
    dr = (2.0 * q * dq * ia2 + dp * (p - pc) + (p + pt) * (dp - H * de)) * s
    scale = max(1.0, (q * q * ia2 + (abs(p) + pt) * (abs(p) + pc)) * s)
    return r, dr, scale, a, g, p, q, ev, pc, H


@_jit
def solve_local(p_tr, q_tr, K, G, eps_n, pc_n, model, law, guess):
    """returnmap.solve_local at one point, from ``guess`` where that is > 0:
    (converged, dl, a, g, p, q, eps_v_p, p_c, H)."""
    alpha, b2, pt, beta = model[4], model[5], model[6], model[11]
    if beta > 0.0:
        root = True if pt > 0.0 else p_tr > 0.0
    else:
        root = (p_tr + pt) * (p_tr - pc_n) < 0.0
    dl = 0.0
    at_dl = False    # the values below are already those at dl
    stepped = False  # dl is one Newton step beyond the last evaluation
    if root:
        inside = -(p_tr + pt) * (p_tr - pc_n)
        x = guess
        if not x > 0.0:  # the closed-form estimate (returnmap.initial_guess)
            x = 0.0
            if inside > 0.0:
                x = (q_tr / (alpha * math.sqrt(inside)) - 1.0) / (6.0 * G)
            elif p_tr > pc_n and b2 > 0.0:
                x = (p_tr / pc_n - 1.0) / (2.0 * K * b2)
        if not (math.isfinite(x) and x > 0.0):
            x = 0.0
        lo, hi = 0.0, math.inf
        xs = 1.0 / (6.0 * G + 2.0 * K * b2)
        dl = x
        for _ in range(int(model[9])):
            r, dr, scale, a, g, p, q, ev, pc, H = residual(x, p_tr, q_tr, K, G, eps_n,
                                                           model, law)
            dr = dr + 12.0 * G * r / g
            if r > 0.0:
                lo = x
            else:
                hi = x
            if abs(r) <= 1e-13 * scale or (math.isfinite(hi) and hi - lo <= 4e-16 * hi) \
                    or not math.isfinite(r):
                dl, at_dl = x, True
                break
            xn = x - r / dr if dr != 0.0 else math.nan
            if abs(r) <= STEP_TOL * scale and dr < 0.0 and lo < xn < hi \
                    and abs(xn - x) <= 1e-7 * xn:
                # the last Newton step (returnmap.solve_local): p_c to first order,
                # H from x; their errors are O(step^2) and O(step)
                a = 1.0 + 2.0 * K * b2 * xn
                g = 1.0 + 6.0 * G * xn
                p = p_tr / a
                q = q_tr / g
                ev_n = eps_n + (p_tr - p) / K
                pc = pc + H * (ev_n - ev)
                dl, ev, at_dl, stepped = xn, ev_n, True, True
                break
            if not (dr < 0.0 and lo < xn < hi and math.isfinite(xn)):
                xn = 0.5 * (lo + hi) if math.isfinite(hi) else max(4.0 * x, xs)
            x = xn
            dl = x
    if not at_dl:
        r, dr, scale, a, g, p, q, ev, pc, H = residual(dl, p_tr, q_tr, K, G, eps_n, model,
                                                       law)
    ok = stepped or (root and math.isfinite(r) and abs(r) <= 1e-10 * scale and dl >= 0.0)
    return ok, dl, a, g, p, q, ev, pc, H


@_jit
def log_sym2(b11, b12, b22, D, L):
    """tensors.log_sym2 with derivative L (filled) at one point: (e11, e12, e22)."""
    m = 0.5 * (b11 + b22)
    w = 0.5 * (b11 - b22)
    r2 = w * w + b12 * b12
    y = r2 / (m * m)
    if y < 0.02:
        h = 1.0 / 25.0
        dh = 12.0 / 25.0
        for k in range(11, -1, -1):
            h = h * y + 1.0 / (2 * k + 1)
            if k >= 1:
                dh = dh * y + k / (2 * k + 1)
    else:
        d = math.sqrt(r2)
        l1 = m + d
        h = 0.5 * math.log(l1 * l1 / D) * m / d
        dh = (m * m / D - h) / (2.0 * y)
    c = h / (2.0 * m)
    q = 0.25 * math.log(D)
    iD4 = 0.25 / D
    gq0, gq1, gq2 = b22 * iD4, -2.0 * b12 * iD4, b11 * iD4
    im = 1.0 / m
    im2 = im * im
    ym = y * im
    gy0, gy1, gy2 = w * im2 - ym, 2.0 * b12 * im2, -w * im2 - ym
    k1 = dh * 0.5 * im
    k2 = 0.5 * c * im
    gc0, gc1, gc2 = k1 * gy0 - k2, k1 * gy1, k1 * gy2 - k2
    hc = 0.5 * c
    L[0, 0] = gq0 + w * gc0 + hc
    L[0, 1] = gq1 + w * gc1
    L[0, 2] = gq2 + w * gc2 - hc
    L[2, 0] = gq0 - w * gc0 - hc
    L[2, 1] = gq1 - w * gc1
    L[2, 2] = gq2 - w * gc2 + hc
    L[1, 0] = b12 * gc0
    L[1, 1] = b12 * gc1 + c
    L[1, 2] = b12 * gc2
    return q + c * w, c * b12, q - c * w


@_jit
def point(i, F, Fn, be_n, eps_n, tangent, model, law, rr, P, A, be, eps_out, tau,
          rho_out, failed, plastic, local, L, Je, Jt, coef, dl_in, dl_out):
    """The update of point i (CrushableFoam._core at one point) into the output arrays;
    L, Je, Jt and coef are the caller's scratch, dl_in the guesses (empty: none)."""
    rho0, cE, gamma, nu, alpha = model[0], model[1], model[2], model[3], model[4]
    b2, pt, pc0, ytol = model[5], model[6], model[7], model[8]
    elastic_only = model[10] != 0.0
    F11, F12, F21, F22, F33 = F[i, 0], F[i, 1], F[i, 2], F[i, 3], F[i, 4]
    j = F11 * F22 - F12 * F21
    bad = not (math.isfinite(F11) and math.isfinite(F12) and math.isfinite(F21)
               and math.isfinite(F22) and math.isfinite(F33) and j > 0.0 and F33 > 0.0)
    if bad:
        F11, F12, F21, F22, F33 = 1.0, 0.0, 0.0, 1.0, 1.0
        j = 1.0
    # G_n = F_n^-1 b^e_n F_n^-T
    a11, a12, a21, a22, a33 = Fn[i, 0], Fn[i, 1], Fn[i, 2], Fn[i, 3], Fn[i, 4]
    ijn = 1.0 / (a11 * a22 - a12 * a21)
    i11, i12, i21, i22 = a22 * ijn, -a12 * ijn, -a21 * ijn, a11 * ijn
    c11, c12, c22, c33 = be_n[i, 0], be_n[i, 1], be_n[i, 2], be_n[i, 3]
    t11 = i11 * c11 + i12 * c12
    t12 = i11 * c12 + i12 * c22
    t21 = i21 * c11 + i22 * c12
    t22 = i21 * c12 + i22 * c22
    G11 = t11 * i11 + t12 * i12
    G12 = t11 * i21 + t12 * i22
    G22 = t21 * i21 + t22 * i22
    G33 = c33 / (a33 * a33)
    detG = (c11 * c22 - c12 * c12) * ijn * ijn
    # trial b^e = F G F^T and its logarithm
    M11 = F11 * G11 + F12 * G12
    M12 = F11 * G12 + F12 * G22
    M21 = F21 * G11 + F22 * G12
    M22 = F21 * G12 + F22 * G22
    b11 = M11 * F11 + M12 * F12
    b12 = M11 * F21 + M12 * F22
    b22 = M21 * F21 + M22 * F22
    b33 = F33 * F33 * G33
    e11, e12, e22 = log_sym2(b11, b12, b22, j * j * detG, L)
    e33 = 0.5 * math.log(b33)
    # density-dependent moduli
    rho = rho0 / (j * F33)
    rho_s = min(rho, 1.0)
    E = cE * rho_s ** gamma
    K = E / (3.0 * (1.0 - 2.0 * nu))
    Gm = E / (2.0 * (1.0 + nu))
    ev = e11 + e22 + e33
    m3 = ev / 3.0
    d11, d22, d33, d12 = e11 - m3, e22 - m3, e33 - m3, e12
    dd = d11 * d11 + d22 * d22 + d33 * d33 + 2.0 * d12 * d12
    p_tr = -K * ev
    q_tr = _SQRT6 * Gm * math.sqrt(dd)
    p, ginv, eps_new = p_tr, 1.0, eps_n[i]
    is_plastic, local_fail, dl = False, False, 0.0
    a_v, a_e, a_eta, b_v, b_e, b_eta = K, 0.0, K * ev, 0.0, 0.0, 1.0
    a_h, b_h = 0.0, 0.0   # the coefficients of d eps_v_p,n (used by the substepping)
    if not elastic_only and not bad:
        pc_n = hardening(eps_n[i], law)[0]
        phi = (q_tr * q_tr / alpha ** 2 + (p_tr + pt) * (p_tr - pc_n)) / pc0 ** 2
        if phi > ytol:
            guess = dl_in[i] if dl_in.shape[0] else 0.0
            ok, dl, a, g, ps, qs, evs, pc, H = solve_local(p_tr, q_tr, K, Gm, eps_n[i],
                                                           pc_n, model, law, guess)
            if not ok and guess > 0.0:  # a poor guess must not fail a solvable point
                ok, dl, a, g, ps, qs, evs, pc, H = solve_local(p_tr, q_tr, K, Gm, eps_n[i],
                                                               pc_n, model, law, 0.0)
            if not ok:
                local_fail = True
            else:
                is_plastic = True
                p, ginv, eps_new = ps, 1.0 / g, evs
                if tangent:  # tangent.plastic_coefficients
                    iK = 1.0 / K
                    Phi_p = 2.0 * ps + pt - pc
                    Phi_q = 2.0 * qs / alpha ** 2
                    Phi_e = -(ps + pt) * H
                    Phi_pp = Phi_p - Phi_e * iK
                    ia, ig = 1.0 / a, 1.0 / g
                    P2 = -2.0 * b2 * dl * ps * ia
                    P3 = -2.0 * K * b2 * ps * ia
                    Q2 = -6.0 * dl * qs * ig
                    Q3 = -6.0 * Gm * qs * ig
                    iden = 1.0 / (Phi_pp * P3 + Phi_q * Q3)
                    Cp = Phi_pp * ia + Phi_e * iK
                    Cq = Phi_q * ig
                    CK = Phi_pp * P2 - Phi_e * (p_tr - ps) * iK * iK
                    CG = Phi_q * Q2
                    Lv = Cp * K * iden
                    Le = -Cq * _SQRT6 * Gm * iden
                    Leta = -(Cp * p_tr + Cq * q_tr + CK * K + CG * Gm) * iden
                    a_v = K * ia - P3 * Lv
                    a_e = -P3 * Le
                    a_eta = -(p_tr * ia + P2 * K) - P3 * Leta
                    b_v = -6.0 * Gm * Lv * ig
                    b_e = -6.0 * Gm * Le * ig
                    b_eta = (1.0 - 6.0 * Gm * Leta) * ig
                    Lh = -Phi_e * iden
                    a_h = -P3 * Lh
                    b_h = -6.0 * Gm * Lh * ig
                if math.isfinite(rr):  # Duvaut-Lions: (trial + r return) / (1 + r)
                    ginv_inf = ginv
                    p = (p_tr + rr * p) / (1.0 + rr)
                    ginv = (1.0 + rr * ginv_inf) / (1.0 + rr)
                    eps_new = (eps_n[i] + rr * eps_new) / (1.0 + rr)
                    if tangent:  # foam._blend_coefficients
                        w, wr = 1.0 / (1.0 + rr), rr / (1.0 + rr)
                        to_s = ginv_inf / ginv
                        a_v = w * K + wr * a_v
                        a_e = wr * a_e
                        a_eta = w * K * ev + wr * a_eta
                        b_v = wr * to_s * b_v
                        b_e = wr * to_s * b_e
                        b_eta = (w + wr * ginv_inf * b_eta) / ginv
    # stress
    c2 = 2.0 * Gm * ginv
    s11, s12, s22, s33 = c2 * d11, c2 * d12, c2 * d22, c2 * d33
    tau[i, 0] = s11 - p
    tau[i, 1] = s12
    tau[i, 2] = s22 - p
    tau[i, 3] = s33 - p
    ij = 1.0 / j
    W11, W12, W21, W22 = F22 * ij, -F21 * ij, -F12 * ij, F11 * ij   # F^-T
    P0 = tau[i, 0] * W11 + s12 * W21
    P1 = tau[i, 0] * W12 + s12 * W22
    P2_ = s12 * W11 + tau[i, 2] * W21
    P3_ = s12 * W12 + tau[i, 2] * W22
    P4 = tau[i, 3] / F33
    # new b^e: the trial where elastic, exp(2 eps^e) where plastic (tensors.exp2_sym2)
    if is_plastic:
        em = -p / (3.0 * K)
        x11, x12, x22 = em + ginv * d11, ginv * d12, em + ginv * d22
        mm = x11 + x22
        ww = x11 - x22
        y12 = 2.0 * x12
        dx = math.sqrt(ww * ww + y12 * y12)
        emm = math.exp(min(mm, 700.0))
        ch = math.cosh(min(dx, 700.0))
        sh = 1.0 + dx * dx / 6.0 if dx < 1e-4 else math.sinh(min(dx, 700.0)) / dx
        be[i, 0] = emm * (ch + sh * ww)
        be[i, 1] = emm * sh * y12
        be[i, 2] = emm * (ch - sh * ww)
        be[i, 3] = math.exp(2.0 * (em + ginv * d33))
    else:
        be[i, 0], be[i, 1], be[i, 2], be[i, 3] = b11, b12, b22, b33
    eps_out[i] = eps_new
    dl_out[i] = dl if is_plastic else 0.0
    rho_out[i] = rho_s
    plastic[i] = is_plastic
    local[i] = local_fail
    failed[i] = bad or local_fail
    if bad:
        P0 = P1 = P2_ = P3_ = P4 = 0.0
    P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4] = P0, P1, P2_, P3_, P4
    if not tangent:
        return
    if bad:
        for a_ in range(5):
            for b_ in range(5):
                A[i, a_, b_] = 0.0
        return
    # consistent tangent (tangent.fill_tangent at one point)
    fac = -gamma if rho < 1.0 else 0.0
    iF33 = 1.0 / F33
    inv = 1.0 / math.sqrt(dd) if dd > 0.0 else 0.0
    if tangent >= _PARTS:
        _store(coef, a_v, a_e, a_eta, b_v, b_e, b_eta, a_h, b_h, p, ginv, K, ev,
               d11, d12, d22, d33, inv, fac, p_tr, c2)
    for a_ in range(4):
        for b_ in range(5):
            Je[a_, b_] = 0.0
    for k in range(3):
        Je[k, 0] = 2.0 * L[k, 0] * M11 + L[k, 1] * M21
        Je[k, 1] = 2.0 * L[k, 0] * M12 + L[k, 1] * M22
        Je[k, 2] = L[k, 1] * M11 + 2.0 * L[k, 2] * M21
        Je[k, 3] = L[k, 1] * M12 + 2.0 * L[k, 2] * M22
    Je[3, 4] = iF33
    if tangent == _PARTS:
        return
    cdev = c2
    ss0, ss1, ss2, ss3 = s11, s12, s22, s33
    for b_ in range(5):
        dev = Je[0, b_] + Je[2, b_] + Je[3, b_]
        if b_ == 0:
            deta = fac * W11
        elif b_ == 1:
            deta = fac * W12
        elif b_ == 2:
            deta = fac * W21
        elif b_ == 3:
            deta = fac * W22
        else:
            deta = fac * iF33
        vol = a_v * dev + a_eta * deta
        dvs = b_eta * deta
        if is_plastic:
            nde = (d11 * inv) * Je[0, b_] + (2.0 * d12 * inv) * Je[1, b_] \
                + (d22 * inv) * Je[2, b_] + (d33 * inv) * Je[3, b_]
            vol += a_e * nde
            dvs += b_v * dev + b_e * nde
        vol -= (cdev / 3.0) * dev
        Jt[0, b_] = Je[0, b_] * cdev + vol + ss0 * dvs
        Jt[1, b_] = Je[1, b_] * cdev + ss1 * dvs
        Jt[2, b_] = Je[2, b_] * cdev + vol + ss2 * dvs
        Jt[3, b_] = Je[3, b_] * cdev + vol + ss3 * dvs
    for b_ in range(5):
        A[i, 0, b_] = Jt[0, b_] * W11 + Jt[1, b_] * W21
        A[i, 1, b_] = Jt[0, b_] * W12 + Jt[1, b_] * W22
        A[i, 2, b_] = Jt[1, b_] * W11 + Jt[2, b_] * W21
        A[i, 3, b_] = Jt[1, b_] * W12 + Jt[2, b_] * W22
        A[i, 4, b_] = Jt[3, b_] * iF33
    # - P dF^T F^-T: A[2i+j, 2l+k] -= P_ik W_lj
    Pm00, Pm01, Pm10, Pm11 = P0, P1, P2_, P3_
    for ii in range(2):
        for jj in range(2):
            for ll in range(2):
                for kk in range(2):
                    Pik = (Pm00 if kk == 0 else Pm01) if ii == 0 else (Pm10 if kk == 0 else Pm11)
                    Wlj = (W11 if jj == 0 else W12) if ll == 0 else (W21 if jj == 0 else W22)
                    A[i, 2 * ii + jj, 2 * ll + kk] -= Pik * Wlj
    A[i, 4, 4] -= P4 * iF33



# -- substepping with its consistent tangent ---------------------------------------------------
# With m > 1 (CrushableFoam.substep_size) a plastic point is integrated in m equal
# substeps F_k = F_n + (k/m)(F - F_n): backward Euler is first order along a
# non-proportional path. The state between substeps is s = (G, eps_v_p) with
# G = F^-1 b^e F^-T, and the tangent chains through the substeps:
#     dP/dF = dP/dF_m|s + dP/ds_(m-1) J_(m-1),   J_k = (k/m) ds_k/dF_k + ds_k/ds_(k-1) J_(k-1)
# point() leaves the parts this needs in ``coef`` (when tangent >= _PARTS), in this order:
# a_v, a_e, a_eta, b_v, b_e, b_eta, a_h, b_h (the linearisation coefficients, a_h and b_h
# those of eps_v_p,n), p, g^-1, K, eps_v of the trial, its deviator d11, d12, d22, d33,
# 1/|dev eps_tr|, d eta/d ln J, p_tr, 2G g^-1.

@_jit
def _store(c, *values):
    for k in range(len(values)):
        c[k] = values[k]


@_jit
def _dstress(c, de0, de1, de2, de3, deta, dh):
    """(-dp, d ln(2G g^-1)) of a change of the trial log strain (de0..de3), of
    eta = ln E and of eps_v_p,n (the coefficients a_*, b_* of ``point``; a_e, b_v, b_e
    vanish at elastic points)."""
    dev = de0 + de2 + de3
    nde = (c[12] * de0 + 2.0 * c[13] * de1 + c[14] * de2 + c[15] * de3) * c[16]
    mdp = c[0] * dev + c[1] * nde + c[2] * deta + c[6] * dh
    dl = c[3] * dev + c[4] * nde + c[5] * deta + c[7] * dh
    return mdp, dl


@_jit
def _trial_strain_by_G(F, L, G33, Jg):
    """d eps_tr / dG (4 x 4) at fixed F: d b_tr = F dG F^T, eps_33 = ln(F33^2 G33)/2."""
    F11, F12, F21, F22 = F[0], F[1], F[2], F[3]
    # d(b11, b12, b22) per (dG11, dG12, dG22)
    db = ((F11 * F11, 2.0 * F11 * F12, F12 * F12),
          (F11 * F21, F11 * F22 + F12 * F21, F12 * F22),
          (F21 * F21, 2.0 * F21 * F22, F22 * F22))
    for k in range(3):
        for c in range(3):
            Jg[k, c] = L[k, 0] * db[0][c] + L[k, 1] * db[1][c] + L[k, 2] * db[2][c]
        Jg[k, 3] = 0.0
    Jg[3, 0] = Jg[3, 1] = Jg[3, 2] = 0.0
    Jg[3, 3] = 0.5 / G33


@_jit
def _state_jacobian(F, be, G, c, Je, Jg, D):
    """D = d(G11, G12, G22, G33, eps_v_p) of one plastic substep with respect to
    (F11, F12, F21, F22, F33, G11, G12, G22, G33, eps_v_p,n) (5 x 10).

    Chain: the trial log strain, (-dp, d ln g^-1) from ``_dstress``, the elastic log strain
    x = -p/(3K) I + g^-1 dev eps_tr, b^e = exp(2x) (its closed-form derivative) and
    G = F^-1 b^e F^-T.
    """
    F11, F12, F21, F22, F33 = F[0], F[1], F[2], F[3], F[4]
    p, ginv, K, ev, fac, p_tr = c[8], c[9], c[10], c[11], c[17], c[18]
    d11, d12, d22, d33 = c[12], c[13], c[14], c[15]
    ij = 1.0 / (F11 * F22 - F12 * F21)
    W11, W12, W21, W22 = F22 * ij, -F21 * ij, -F12 * ij, F11 * ij   # F^-T
    i11, i12, i21, i22 = W11, W21, W12, W22                         # F^-1
    # the elastic log strain x of the new state and exp(2x)
    em = -p / (3.0 * K)
    x11, x12, x22 = em + ginv * d11, ginv * d12, em + ginv * d22
    mm, ww, y12 = x11 + x22, x11 - x22, 2.0 * x12
    dx = math.sqrt(ww * ww + y12 * y12)
    emm = math.exp(min(mm, 700.0))
    if dx < 1e-2:
        S = 1.0 + dx * dx / 6.0 * (1.0 + dx * dx / 20.0)
        T = 1.0 / 3.0 + dx * dx * (1.0 / 30.0 + dx * dx / 840.0)
    else:
        S = math.sinh(min(dx, 700.0)) / dx
        T = (math.cosh(min(dx, 700.0)) - S) / (dx * dx)
    G11n, G12n, G22n, G33n = G[0], G[1], G[2], G[3]
    for col in range(10):
        dF0 = dF1 = dF2 = dF3 = dF4 = 0.0
        dh = 0.0
        if col < 5:
            e0, e1, e2, e3 = Je[0, col], Je[1, col], Je[2, col], Je[3, col]
            deta = fac * (W11, W12, W21, W22, 1.0 / F33)[col]
            if col == 0:
                dF0 = 1.0
            elif col == 1:
                dF1 = 1.0
            elif col == 2:
                dF2 = 1.0
            elif col == 3:
                dF3 = 1.0
            else:
                dF4 = 1.0
        elif col < 9:
            e0, e1, e2, e3 = Jg[0, col - 5], Jg[1, col - 5], Jg[2, col - 5], Jg[3, col - 5]
            deta = 0.0
        else:
            e0 = e1 = e2 = e3 = 0.0
            deta = 0.0
            dh = 1.0
        mdp, dlc = _dstress(c, e0, e1, e2, e3, deta, dh)
        dev = e0 + e2 + e3
        dlg = dlc - deta                      # d ln g^-1
        dem = (mdp + p * deta) / (3.0 * K)
        dx11 = dem + ginv * (d11 * dlg + e0 - dev / 3.0)
        dx12 = ginv * (d12 * dlg + e1)
        dx22 = dem + ginv * (d22 * dlg + e2 - dev / 3.0)
        dx33 = dem + ginv * (d33 * dlg + e3 - dev / 3.0)
        dmm, dww, dy = dx11 + dx22, dx11 - dx22, 2.0 * dx12
        u = ww * dww + y12 * dy
        db0 = be[0] * dmm + emm * (S * u + T * u * ww + S * dww)
        db1 = be[1] * dmm + emm * (T * u * y12 + S * dy)
        db2 = be[2] * dmm + emm * (S * u - T * u * ww - S * dww)
        db3 = 2.0 * be[3] * dx33
        # dG = F^-1 db F^-T - H - H^T, H = F^-1 dF G
        t11 = i11 * db0 + i12 * db1
        t12 = i11 * db1 + i12 * db2
        t21 = i21 * db0 + i22 * db1
        t22 = i21 * db1 + i22 * db2
        q11 = dF0 * G11n + dF1 * G12n
        q12 = dF0 * G12n + dF1 * G22n
        q21 = dF2 * G11n + dF3 * G12n
        q22 = dF2 * G12n + dF3 * G22n
        h11 = i11 * q11 + i12 * q21
        h12 = i11 * q12 + i12 * q22
        h21 = i21 * q11 + i22 * q21
        h22 = i21 * q12 + i22 * q22
        D[0, col] = t11 * i11 + t12 * i12 - 2.0 * h11
        D[1, col] = t11 * i21 + t12 * i22 - h12 - h21
        D[2, col] = t21 * i21 + t22 * i22 - 2.0 * h22
        D[3, col] = db3 / (F33 * F33) - 2.0 * G33n * dF4 / F33
        D[4, col] = dh - dev - ev * deta + mdp / K - (p_tr - p) * deta / K


@_jit
def _stress_by_state(F, c, Jg, tau, Ps):
    """dP/d(G11, G12, G22, G33, eps_v_p,n) at fixed F (5 x 5): P = tau F^-T."""
    F11, F12, F21, F22, F33 = F[0], F[1], F[2], F[3], F[4]
    ij = 1.0 / (F11 * F22 - F12 * F21)
    W11, W12, W21, W22 = F22 * ij, -F21 * ij, -F12 * ij, F11 * ij
    p, c2 = c[8], c[19]
    s0, s1, s2, s3 = tau[0] + p, tau[1], tau[2] + p, tau[3] + p
    for col in range(5):
        if col < 4:
            e0, e1, e2, e3, dh = Jg[0, col], Jg[1, col], Jg[2, col], Jg[3, col], 0.0
        else:
            e0 = e1 = e2 = e3 = 0.0
            dh = 1.0
        mdp, dlc = _dstress(c, e0, e1, e2, e3, 0.0, dh)
        vol = mdp - c2 / 3.0 * (e0 + e2 + e3)
        t0 = e0 * c2 + vol + s0 * dlc
        t1 = e1 * c2 + s1 * dlc
        t2 = e2 * c2 + vol + s2 * dlc
        t3 = e3 * c2 + vol + s3 * dlc
        Ps[0, col] = t0 * W11 + t1 * W21
        Ps[1, col] = t0 * W12 + t1 * W22
        Ps[2, col] = t1 * W11 + t2 * W21
        Ps[3, col] = t1 * W12 + t2 * W22
        Ps[4, col] = t3 / F33


@_jit
def substepped(i, m, F, Fn, be_n, eps_n, tangent, model, law, P, A, be, eps_out, tau,
               rho_out, failed, plastic, local, L, Je, Jt, coef, w, dl_out):
    """The update of point i in m substeps (rate-independent), overwriting its outputs;
    ``w`` is the scratch of :func:`substep_scratch`."""
    Fk, Fid, Gk, Gn, ek, Pk, Ak, bek, epk, tauk, rhok, fk, pk, lk, J, Jn, D, Jg, Ps, zero, dlk = w
    total_dl = 0.0
    # s_0: G_n = F_n^-1 b^e_n F_n^-T (point() with F_n = I reads b^e_n as G)
    _new_G(Fn[i], be_n[i], Gk)
    ek[0] = eps_n[i]
    for a_ in range(5):
        Fid[0, a_] = 1.0 if a_ in (0, 3, 4) else 0.0
        for b_ in range(5):
            J[a_, b_] = 0.0
    chained = False     # J != 0: some earlier substep was plastic
    any_plastic = False
    for k in range(1, m + 1):
        f = k / m
        for a_ in range(5):
            Fk[0, a_] = Fn[i, a_] + f * (F[i, a_] - Fn[i, a_])
        mode = (_ALL if k == m else _PARTS) if tangent else 0
        point(0, Fk, Fid, Gk, ek, mode, model, law, math.inf, Pk, Ak, bek, epk, tauk,
              rhok, fk, pk, lk, L, Je, Jt, coef, zero, dlk)   # substeps start cold
        total_dl += dlk[0]
        if fk[0]:
            failed[i], local[i] = True, lk[0]
            return
        any_plastic = any_plastic or pk[0]
        step_chain = tangent and pk[0] and k < m   # the state's derivative is needed
        if step_chain or (tangent and k == m and chained):
            _trial_strain_by_G(Fk[0], L, Gk[0, 3], Jg)
        if tangent and k == m and chained:   # A = dP/dF_m|s + dP/ds_(m-1) J_(m-1)
            _stress_by_state(Fk[0], coef, Jg, tauk[0], Ps)
            for a_ in range(5):
                for b_ in range(5):
                    acc = Ak[0, a_, b_]
                    for c in range(5):
                        acc += Ps[a_, c] * J[c, b_]
                    Ak[0, a_, b_] = acc
        # the new state G_k = F_k^-1 b^e_k F_k^-T (unchanged where the substep is elastic)
        if pk[0]:
            _new_G(Fk[0], bek[0], Gn)
            if step_chain:
                _state_jacobian(Fk[0], bek[0], Gn[0], coef, Je, Jg, D)
                for a_ in range(5):
                    for b_ in range(5):
                        acc = f * D[a_, b_]
                        for c in range(5):
                            acc += D[a_, 5 + c] * J[c, b_]
                        Jn[a_, b_] = acc
                for a_ in range(5):
                    for b_ in range(5):
                        J[a_, b_] = Jn[a_, b_]
                chained = True
            for a_ in range(4):
                Gk[0, a_] = Gn[0, a_]
            ek[0] = epk[0]
    for a_ in range(5):
        P[i, a_] = Pk[0, a_]
        if tangent:
            for b_ in range(5):
                A[i, a_, b_] = Ak[0, a_, b_]
    for a_ in range(4):
        be[i, a_] = bek[0, a_]
        tau[i, a_] = tauk[0, a_]
    eps_out[i], rho_out[i] = epk[0], rhok[0]
    plastic[i], failed[i], local[i] = any_plastic, False, False
    dl_out[i] = total_dl


@_jit
def _new_G(F, be, out):
    """G = F^-1 b^e F^-T into the first row of ``out``."""
    F11, F12, F21, F22, F33 = F[0], F[1], F[2], F[3], F[4]
    ij = 1.0 / (F11 * F22 - F12 * F21)
    i11, i12, i21, i22 = F22 * ij, -F12 * ij, -F21 * ij, F11 * ij
    t11 = i11 * be[0] + i12 * be[1]
    t12 = i11 * be[1] + i12 * be[2]
    t21 = i21 * be[0] + i22 * be[1]
    t22 = i21 * be[1] + i22 * be[2]
    out[0, 0] = t11 * i11 + t12 * i12
    out[0, 1] = t11 * i21 + t12 * i22
    out[0, 2] = t21 * i21 + t22 * i22
    out[0, 3] = be[3] / (F33 * F33)


@_jit
def substep_scratch():
    """The scratch arrays of :func:`substepped`, allocated once per thread block."""
    return (np.empty((1, 5)), np.empty((1, 5)), np.empty((1, 4)), np.empty((1, 4)), np.empty(1),
            np.empty((1, 5)), np.empty((1, 5, 5)), np.empty((1, 4)), np.empty(1),
            np.empty((1, 4)), np.empty(1), np.zeros(1, np.bool_), np.zeros(1, np.bool_),
            np.zeros(1, np.bool_), np.empty((5, 5)), np.empty((5, 5)), np.empty((5, 10)),
            np.empty((4, 4)), np.empty((5, 5)), np.zeros(1), np.empty(1))


@njit(cache=True, nogil=True, parallel=True, error_model="numpy", fastmath=_FASTMATH)
def _kernel(F, Fn, be_n, eps_n, tangent, model, law, rr, msub, P, A, be, eps_out, tau,
            rho_out, failed, plastic, local, dl_in, dl_out):
    """All points, in 64 blocks spread over numba's threads."""
    n = F.shape[0]
    nblocks = 64
    for blk in prange(nblocks):
        L = np.empty((3, 3))
        Je = np.empty((4, 5))
        Jt = np.empty((4, 5))
        coef = np.zeros(20)
        w = substep_scratch()
        for i in range(blk * n // nblocks, (blk + 1) * n // nblocks):
            point(i, F, Fn, be_n, eps_n, tangent, model, law, rr, P, A, be, eps_out, tau,
                  rho_out, failed, plastic, local, L, Je, Jt, coef, dl_in, dl_out)
            if msub > 1 and (plastic[i] or local[i]) and not math.isfinite(rr):
                substepped(i, msub, F, Fn, be_n, eps_n, tangent, model, law, P, A, be,
                           eps_out, tau, rho_out, failed, plastic, local, L, Je, Jt, coef, w,
                           dl_out)


"""Semi-analytic homogeneous solutions (SPEC.md §7): scalar equations, solved by scipy.

Independent of the 3D return mapping: they use only the yield surface, the flow rule
reduced to the path and the Hencky law, for monotonic loading from the natural state.

Uniaxial stress (tau_zz = sigma, lateral stresses 0). On the yield surface
q = |sigma|, p = -sigma/3, so sigma follows from p_c(eps_v_p) alone (the inverse of the
uniaxial-hydrostatic conversion). The flow direction is fixed along the path, which gives
eps_v_p = (1 - 2 nu_p) eps_a_p (eps_a_p = axial plastic log strain, positive in
compression) and a lateral plastic strain nu_p eps_a_p. The elastic strains are
sigma/E and -nu sigma/E with E = E(rho*), rho* = min(rho0/J, 1) and
ln J = (1 - 2 nu) sigma/E - eps_v_p: implicit in J, solved first. The total axial log
strain is sigma/E - eps_a_p.

Hydrostatic (F = lam I, ln J = 3 ln lam known): p = -K(rho*) (ln J + eps_v_p); on the
cap p = p_c(eps_v_p), i.e. -ln J = p_c(eps_v_p)/K + eps_v_p; in tension p = -p_t.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from .hardening import Hardening, sigma_from_pc
from .parameters import FoamParameters

_XTOL = 1e-300
_RTOL = 8.9e-16


def _modulus(prm: FoamParameters, lnJ: float) -> float:
    """E(rho*) with rho* = min(rho0 exp(-ln J), 1)."""
    return prm.c * prm.E_matrix * min(prm.rho_rel * np.exp(-lnJ), 1.0) ** prm.gamma


def _lnJ_uniaxial(prm: FoamParameters, sigma: float, eps_v_p: float) -> float:
    """Solve x = (1 - 2 nu) sigma / E(x) - eps_v_p for x = ln J."""
    f = lambda x: x - (1.0 - 2.0 * prm.nu) * sigma / _modulus(prm, x) + eps_v_p
    x0 = (1.0 - 2.0 * prm.nu) * sigma / _modulus(prm, -eps_v_p) - eps_v_p
    if f(x0) == 0.0:
        return x0
    width = max(abs(x0 + eps_v_p), 1e-12)
    lo, hi = x0 - width, x0 + width
    for _ in range(200):
        if f(lo) < 0.0 < f(hi):
            return brentq(f, lo, hi, xtol=_XTOL, rtol=_RTOL, maxiter=500)
        width *= 2.0
        lo, hi = x0 - width, x0 + width
    raise RuntimeError(f"uniaxial solution: no ln J for sigma = {sigma:g}")


def _uniaxial_point(prm: FoamParameters, hard: Hardening, eps_z: float) -> dict[str, float]:
    nu, nu_p = prm.nu, prm.nu_p
    if eps_z == 0.0:
        return dict(stress=0.0, eps_a_p=0.0, eps_v_p=0.0, lnJ=0.0, lateral=0.0)
    tension = eps_z > 0.0
    lnJ_el = (1.0 - 2.0 * nu) * eps_z
    sig_el = _modulus(prm, lnJ_el) * eps_z
    pc0 = float(hard.p_c(0.0))
    y0 = float(sigma_from_pc(prm, pc0, tension=tension))
    if abs(sig_el) <= y0:
        return dict(stress=sig_el, eps_a_p=0.0, eps_v_p=0.0, lnJ=lnJ_el, lateral=-nu * eps_z)
    sign = 1.0 if tension else -1.0

    def state(eps_a: float):
        ev = (1.0 - 2.0 * nu_p) * eps_a
        sigma = sign * float(sigma_from_pc(prm, hard.p_c(ev), tension=tension))
        x = _lnJ_uniaxial(prm, sigma, ev)
        return sigma, ev, x, _modulus(prm, x)

    def g(eps_a: float) -> float:
        sigma, _, _, E = state(eps_a)
        return sigma / E - eps_a - eps_z

    lo, hi = (0.0, -eps_z) if not tension else (-eps_z, 0.0)
    eps_a = brentq(g, lo, hi, xtol=_XTOL, rtol=_RTOL, maxiter=500)
    sigma, ev, x, E = state(eps_a)
    return dict(stress=sigma, eps_a_p=eps_a, eps_v_p=ev, lnJ=x, lateral=-nu * sigma / E + nu_p * eps_a)


def uniaxial_stress_solution(params: FoamParameters, hard: Hardening, strain) -> dict[str, np.ndarray]:
    """Uniaxial stress along monotonic paths to each axial log strain in ``strain``.

    Returns
    -------
    dict of arrays like ``strain``: strain (ln lam_z), stress (tau_zz, MPa), p, q,
    eps_v_p, eps_a_p, rho_rel, lateral_strain (ln lam_r).
    """
    eps = np.atleast_1d(np.asarray(strain, dtype=float))
    rows = [_uniaxial_point(params, hard, float(e)) for e in eps]
    stress = np.array([r["stress"] for r in rows])
    lnJ = np.array([r["lnJ"] for r in rows])
    return dict(strain=eps, stress=stress, p=-stress / 3.0, q=np.abs(stress),
                eps_v_p=np.array([r["eps_v_p"] for r in rows]),
                eps_a_p=np.array([r["eps_a_p"] for r in rows]),
                rho_rel=np.minimum(params.rho_rel * np.exp(-lnJ), 1.0),
                lateral_strain=np.array([r["lateral"] for r in rows]))


def _hydrostatic_point(prm: FoamParameters, hard: Hardening, lnJ: float) -> tuple[float, float]:
    E = _modulus(prm, lnJ)
    K = E / (3.0 * (1.0 - 2.0 * prm.nu))
    p_el = -K * lnJ
    pc0 = float(hard.p_c(0.0))
    if -prm.p_t <= p_el <= pc0:
        return p_el, 0.0
    if prm.beta == 0.0:
        raise ValueError("hydrostatic solution: nu_p = 0.5 allows no volumetric plastic flow, "
                         f"the hydrostatic state at ln J = {lnJ:g} is not admissible")
    if p_el < -prm.p_t:   # tension: the ellipse meets the axis at p = -p_t
        p = -prm.p_t
        return p, -lnJ - p / K
    f = lambda ev: float(hard.p_c(ev)) / K + ev + lnJ
    ev = brentq(f, 0.0, -lnJ, xtol=_XTOL, rtol=_RTOL, maxiter=500)
    return float(hard.p_c(ev)), ev


def hydrostatic_solution(params: FoamParameters, hard: Hardening, strain) -> dict[str, np.ndarray]:
    """Hydrostatic loading F = lam I to each ln lam in ``strain`` (ln J = 3 strain).

    Returns
    -------
    dict of arrays: strain (ln lam), stress (tr tau/3 = -p, MPa), p, q (= 0), eps_v_p,
    rho_rel.
    """
    eps = np.atleast_1d(np.asarray(strain, dtype=float))
    sol = np.array([_hydrostatic_point(params, hard, 3.0 * float(e)) for e in eps]).reshape(-1, 2)
    p, ev = sol[:, 0], sol[:, 1]
    return dict(strain=eps, stress=-p, p=p, q=np.zeros_like(p), eps_v_p=ev,
                rho_rel=np.minimum(params.rho_rel * np.exp(-3.0 * eps), 1.0))

"""Homogeneous strain paths driven through a material (one point, exact kinematics).

Paths (INTERFACE.md, ``python -m compare material``):
- ``uniaxial``: uniaxial stress, F = diag(lam_r, lam_z, lam_r) with lam_r solved so that
  tau_rr = tau_tt = 0; strain = ln lam_z, stress = tau_zz;
- ``hydrostatic``: F = lam I; strain = ln lam, stress = tr(tau)/3 = -p;
- ``shear``: simple shear F = I + gamma e_r (x) e_z; strain = gamma, stress = tau_rz.
"""

from __future__ import annotations

import logging

import numpy as np

from .base import MaterialState, MaterialUpdate

log = logging.getLogger(__name__)

PATHS = ("uniaxial", "hydrostatic", "shear")
_KEYS = ("strain", "stress", "p", "q", "eps_v_p", "rho_rel")


def _check(upd: MaterialUpdate, k: int, what: str) -> None:
    if upd.failed[0]:
        raise RuntimeError(f"run_path: increment {k}: the material update failed ({what})")


def _uniaxial_increment(mat, lam_z: float, guesses, state: MaterialState, k: int,
                        tol: float, floor: float,
                        max_iter: int = 60) -> tuple[MaterialUpdate, float]:
    """Solve tau_rr(lam_r) = 0 at fixed lam_z by a safeguarded Newton method.

    tau_rr = lam_r P_RR, d tau_rr/d lam_r = lam_r (A[RR, RR] + A[RR, TT]) + P_RR
    (lam_r sits in F_RR and F_TT). tau_rr may be non-monotone in lam_r (e.g. nu_p = 0.5,
    whose admissible window is narrow), so the step always goes downhill in |tau_rr|
    direction, -tau_rr/|slope|, stays inside the bracket of sign changes found so far
    (bisection otherwise), and is halved while the update fails. ``guesses`` are
    starting values tried in order.
    """
    def at(lr: float) -> MaterialUpdate:
        return mat.update(np.array([[lr, 0.0, 0.0, lam_z, lr]]), state, tangent=True)

    for lam_r in guesses:
        upd = at(lam_r)
        if not upd.failed[0]:
            break
    _check(upd, k, f"lam_r = {lam_r:.6g}")
    lo, hi = -np.inf, np.inf          # tau_rr(lo) < 0 < tau_rr(hi)
    for _ in range(max_iter):
        r = upd.state.tau[0, 0]
        scale = max(abs(upd.state.tau[0, 2]), floor)
        if abs(r) <= tol * scale:
            return upd, lam_r
        if r < 0:
            lo = max(lo, lam_r)
        else:
            hi = min(hi, lam_r)
        dr = lam_r * (upd.A[0, 0, 0] + upd.A[0, 0, 4]) + upd.P[0, 0]
        step = -r / abs(dr) if dr != 0.0 else -np.sign(r) * 1e-3 * lam_r
        if abs(step) <= 2e-15 * lam_r:   # at the round-off floor of tau_rr
            return upd, lam_r
        new = lam_r + step
        if not lo < new < hi:
            new = 0.5 * (lo + hi) if np.isfinite(lo) and np.isfinite(hi) else \
                lam_r + 0.5 * ((lo if np.isfinite(lo) else hi) - lam_r)
        for _ in range(40):
            trial = at(new)
            if not trial.failed[0]:
                break
            new = 0.5 * (lam_r + new)
        else:
            raise RuntimeError(f"run_path: increment {k}: no admissible lateral stretch "
                               f"(lam_z = {lam_z:.6g}, lam_r = {lam_r:.6g})")
        lam_r, upd = new, trial
    raise RuntimeError(f"run_path: increment {k}: tau_rr = 0 not reached in {max_iter} "
                       f"iterations (residual {upd.state.tau[0, 0]:.3e} MPa)")


def run_path(mat, path: str, strain: float, steps: int = 100, tol: float = 1e-13) -> dict[str, np.ndarray]:
    """Drive one material point along a homogeneous path from 0 to ``strain``.

    Each increment starts from the state committed after the previous converged one.

    Parameters
    ----------
    mat : any :class:`~foamfe.material.base.Material` (``CrushableFoam``, ``Hencky``,
        ``NeoHooke``, ...): only its contract is used.
    path : ``"uniaxial"``, ``"hydrostatic"`` or ``"shear"``.
    strain : final ln lam_z (uniaxial), ln lam (hydrostatic) or gamma (shear).
    steps : number of equal increments.
    tol : uniaxial lateral equilibrium |tau_rr| <= tol max(|tau_zz|, 1e-3 E0), with E0
        the material's modulus at rest.

    Returns
    -------
    dict with arrays (steps + 1,): strain, stress, p, q, eps_v_p, rho_rel (and lam_r for
    the uniaxial path).

    Raises
    ------
    ValueError for an unknown path or steps < 1; RuntimeError naming the increment when
    a point fails or the lateral equilibrium does not converge, with the rows of the
    increments that converged as its ``partial`` attribute.
    """
    if path not in PATHS:
        raise ValueError(f"run_path: path must be one of {PATHS}, got {path!r}")
    if int(steps) < 1:
        raise ValueError(f"run_path: steps must be >= 1, got {steps!r}")
    steps = int(steps)
    state = mat.initial_state(1)
    if path == "uniaxial":
        floor = 1e-3 * float(mat.youngs_modulus(state.rho_rel)[0])  # of the equilibrium test
        # the lateral contraction ratio of the tangent at rest (tau_rr = 0):
        # A[RR, ZZ] / (A[RR, RR] + A[RR, TT]), lambda / (2 (lambda + mu)) if isotropic,
        # for the first guess of each increment
        rest = mat.update(state.F.copy(), state)
        _check(rest, 0, "at rest")
        A0 = rest.A[0]
        nu = float(A0[0, 3] / (A0[0, 0] + A0[0, 4]))
    rows = {key: np.zeros(steps + 1) for key in _KEYS}
    rows["rho_rel"][0] = state.rho_rel[0]
    lam_r = 1.0
    lam_r_hist = np.ones(steps + 1)
    prev_lr = 1.0
    try:
        for k in range(1, steps + 1):
            x = strain * k / steps
            if path == "uniaxial":
                dx = strain / steps
                elastic = lam_r * float(np.exp(-nu * dx))  # elastic lateral contraction
                isochoric = lam_r * float(np.exp(-0.5 * dx))
                guesses = ((lam_r * lam_r / prev_lr, elastic, isochoric, lam_r) if k > 1
                           else (elastic, isochoric, lam_r))
                upd, lr = _uniaxial_increment(mat, float(np.exp(x)), guesses, state, k, tol,
                                              floor)
                prev_lr, lam_r = lam_r, lr
                lam_r_hist[k] = lr
                stress = upd.state.tau[0, 2]
            elif path == "hydrostatic":
                lam = float(np.exp(x))
                upd = mat.update(np.array([[lam, 0.0, 0.0, lam, lam]]), state, tangent=False)
                _check(upd, k, f"ln lam = {x:.6g}")
                t = upd.state.tau[0]
                stress = (t[0] + t[2] + t[3]) / 3.0
            else:
                upd = mat.update(np.array([[1.0, x, 0.0, 1.0, 1.0]]), state, tangent=False)
                _check(upd, k, f"gamma = {x:.6g}")
                stress = upd.state.tau[0, 1]
            state = upd.state  # commit only after the increment converged
            rows["strain"][k] = x
            rows["stress"][k] = stress
            rows["p"][k] = state.p[0]
            rows["q"][k] = state.q[0]
            rows["eps_v_p"][k] = state.eps_v_p[0]
            rows["rho_rel"][k] = state.rho_rel[0]
    except RuntimeError as err:   # the increments that converged go with the error
        err.partial = {key: v[:k] for key, v in rows.items()}
        raise
    if path == "uniaxial":
        rows["lam_r"] = lam_r_hist
    log.debug("run_path %s to %g in %d steps: final stress %.6g MPa", path, strain, steps,
              rows["stress"][-1])
    return rows

"""Crushable foam (volumetric hardening) and Hencky elasticity at finite strain.

Multiplicative split F = F^e F^p, Hencky law on b^e with density-dependent moduli,
elliptic yield surface, non-associated flow and the exponential-map return of SPEC.md §1;
axisymmetric (the hoop direction is always principal). All points are processed at once
(in cache-sized chunks); elastic points skip the plastic work.

Trial state. With G_n = F_n^-1 b^e_n F_n^-T (= C^p_n^-1, fixed during the step),
b^e_tr = F G_n F^T (= f b^e_n f^T with f = F F_n^-1) and eps_tr = 1/2 ln b^e_tr.

Consistent tangent. A = dP/dF with P = tau F^-T is obtained by the chain rule

    d tau = (2G/g) dev(d eps) + I (a_v d eps_v + a_e n:d eps + a_eta d eta)
            + s (b_v d eps_v + b_e n:d eps + b_eta d eta),
    d eps = L : d b^e_tr,  d b^e_tr = dF G_n F^T + F G_n dF^T,
    d eta = dE/E = -gamma dJ/J (0 where rho* = 1),
    dP = d tau F^-T - P dF^T F^-T,

where n = dev eps_tr/|dev eps_tr| and the scalar coefficients come from linearising the
local equations (elastic: a_v = K, a_eta = K eps_v, b_eta = 1, the others 0).
"""

from __future__ import annotations

import functools
import logging
import math

import numpy as np

from ..kernels import compiled_module
from .base import IDENTITY_F, MaterialState, MaterialUpdate
from .hardening import Hardening, analytic_hardening
from .parameters import FoamParameters
from .returnmap import solve_local
from .tangent import fill_tangent, plastic_coefficients
from .tensors import exp2_sym2, log_sym2

log = logging.getLogger(__name__)

_SQRT6 = np.sqrt(6.0)
_DELTA = np.array([1.0, 0.0, 1.0, 1.0])   # identity in (rr, rz, zz, tt)


def _blend_coefficients(cf, r, K, ev, ginv_inf, ginv):
    """Tangent coefficients (see :mod:`foamfe.material.tangent`) of the Duvaut–Lions
    stress (τ_tr + r τ_∞)/(1 + r).

    The trial's are a_v = K, a_eta = K ε_v, b_eta = 1 (a_e = b_v = b_e = 0) with its
    deviator s_tr; the return's multiply s_∞ = g_∞⁻¹ s_tr. Both deviators are written
    as multiples of the blended s = ginv s_tr, ginv = (1 + r g_∞⁻¹)/(1 + r), so the s
    terms are rescaled by 1/ginv (the trial's) and g_∞⁻¹/ginv (the return's).
    """
    a_v, a_e, a_eta, b_v, b_e, b_eta = cf
    w, wr = 1.0 / (1.0 + r), r / (1.0 + r)
    to_s = ginv_inf / ginv
    return (w * K + wr * a_v, wr * a_e, w * K * ev + wr * a_eta,
            wr * to_s * b_v, wr * to_s * b_e, (w + wr * ginv_inf * b_eta) / ginv)


def _outputs(n: int, tangent: bool, zero_multipliers: bool = True) -> dict:
    """The arrays one update fills at n points (the compiled kernel writes every
    multiplier; the numpy path only the plastic ones, so it needs them zeroed)."""
    return dict(P=np.empty((n, 5)), A=np.empty((n, 5, 5)) if tangent else None,
                be=np.empty((n, 4)), eps=np.empty(n), tau=np.empty((n, 4)), rho=np.empty(n),
                failed=np.zeros(n, bool), plastic=np.zeros(n, bool), local=np.zeros(n, bool),
                dl=np.zeros(n) if zero_multipliers else np.empty(n))


class CrushableFoam:
    """Finite-strain crushable foam with volumetric hardening (implements ``Material``).

    Parameters
    ----------
    params : FoamParameters
    hardening : Hardening, default ``analytic_hardening(params)``.
    chunk : points per vectorised block (keeps temporaries in cache).
    yield_tol : a trial state is plastic when Phi_tr > yield_tol * p_c0^2.
    max_iter : local Newton iterations.
    substeps : numbers of substeps tried, in order, where the local solve fails.
    relaxation_time : η of the optional Duvaut–Lions viscoplastic regularization, in the
        units of the ``dt`` given to :meth:`update` (the solver's pseudo-time t ∈ [0, 1]);
        0 (default) is the rate-independent model of SPEC.md. See :meth:`update`.
    substep_size : the largest time increment of one return, in the units of ``dt``:
        plastic points of an update over dt return in m = ceil(dt / substep_size) equal
        substeps of F (at most ``max_substeps``; m is the same for all points and all
        iterations of a step, so the update stays a smooth function of F), with the
        tangent chained through them. Backward Euler is first order along a
        non-proportional path, and this takes that step-size error out of the material.
        0 (default): one return per update. Rate-independent only.
    """

    elastic_only = False

    def __init__(self, params: FoamParameters, hardening: Hardening | None = None, *,
                 chunk: int = 8192, yield_tol: float = 1e-12, max_iter: int = 80,
                 substeps: tuple[int, ...] = (4, 16), relaxation_time: float = 0.0,
                 substep_size: float = 0.0, max_substeps: int = 32) -> None:
        self.params = params
        self.hardening = analytic_hardening(params) if hardening is None else hardening
        self.chunk = int(chunk)
        self.yield_tol = float(yield_tol)
        self.max_iter = int(max_iter)
        self.substeps = tuple(substeps)
        if not relaxation_time >= 0.0:
            raise ValueError(f"relaxation_time must be >= 0, got {relaxation_time!r}")
        self.relaxation_time = float(relaxation_time)
        if not substep_size >= 0.0 or int(max_substeps) < 1:
            raise ValueError(f"substep_size must be >= 0 and max_substeps >= 1, got "
                             f"{substep_size!r} and {max_substeps!r}")
        if substep_size > 0.0 and relaxation_time > 0.0:
            raise ValueError("substep_size applies to the rate-independent model only "
                             "(relaxation_time = 0)")
        self.substep_size = float(substep_size)
        self.max_substeps = int(max_substeps)

    # -- contract -------------------------------------------------------------------------
    def initial_state(self, n: int) -> MaterialState:
        """Undeformed, stress-free state: F = I, b^e = I, eps_v_p = 0, rho* = rho*_0."""
        return MaterialState(
            F=np.tile(IDENTITY_F, (n, 1)),
            be=np.tile(_DELTA, (n, 1)),
            eps_v_p=np.zeros(n),
            tau=np.zeros((n, 4)),
            rho_rel=np.full(n, self.params.rho_rel),
        )

    def youngs_modulus(self, rho_rel: np.ndarray) -> np.ndarray:
        """E(rho*) = c E_M (rho*)^gamma (MPa)."""
        return self.params.youngs_modulus(rho_rel)

    def yield_function(self, tau: np.ndarray, eps_v_p: np.ndarray) -> np.ndarray:
        """Phi = q^2/alpha^2 + (p + p_t)(p - p_c(eps_v_p)) of Kirchhoff stresses (n, 4)."""
        prm = self.params
        tr = tau[:, 0] + tau[:, 2] + tau[:, 3]
        p = -tr / 3.0
        m = tr / 3.0
        ss = (tau[:, 0] - m) ** 2 + (tau[:, 2] - m) ** 2 + (tau[:, 3] - m) ** 2 + 2 * tau[:, 1] ** 2
        pc = self.hardening.p_c(eps_v_p) if not self.elastic_only else np.full(p.shape, prm.p_c0)
        return 1.5 * ss / prm.alpha ** 2 + (p + prm.p_t) * (p - pc)

    def update(self, F: np.ndarray, state: MaterialState, tangent: bool = True,
               dt: float | None = None, guess: np.ndarray | None = None) -> MaterialUpdate:
        """Stress, consistent tangent and trial state at F from the committed ``state``.

        With a ``relaxation_time`` η > 0 and a time increment ``dt`` (None: the
        rate-independent update), plastic points follow the Duvaut–Lions law in its
        backward-Euler form (Simo & Hughes, Computational Inelasticity, §2.7): with
        r = dt/η, the elastic log strain, the stress and εᵥᵖ are
        :math:`x = (x_{tr} + r\\, x_\\infty)/(1 + r)`, between the trial (x_tr, r = 0)
        and the rate-independent return (x_∞, r → ∞); the tangent blends alike. The state
        then lies outside the yield surface by an overstress that relaxes with time η.
        With a ``substep_size`` > 0, plastic points return in
        :meth:`substep_count` (dt) substeps of F, tangent chained through them.
        ``guess`` (n,), the ``multiplier`` of an earlier update from the same ``state``
        (the last Newton iterate), starts the single returns' local Newton solves where
        it is > 0 (:func:`.returnmap.solve_local`): the answer changes within their
        tolerance only (1e-12 of P and A, tests), and a point that fails from its guess
        is solved again from the closed-form start.

        Pure: ``state`` is not modified. Points where the kinematics is inadmissible
        (det F <= 0, F_TT <= 0, non-finite) or the return mapping fails even with
        substepping are flagged in ``failed``; there the state is the committed one and
        P, A are finite placeholders (trial elastic values, or zero).
        """
        F = np.asarray(F, dtype=float)
        n = F.shape[0]
        if F.shape != (n, 5):
            raise ValueError(f"update: F must have shape (n, 5), got {F.shape}")
        if guess is not None and np.shape(guess) != (n,):
            raise ValueError(f"update: guess must have shape ({n},), got {np.shape(guess)}")
        out = _outputs(n, tangent, zero_multipliers=self._kernel is None)
        r = self._relaxation_ratio(dt)
        m = self.substep_count(dt)
        if self._kernel is not None:
            compiled, consts = self._kernel
            compiled(F, state.F, state.be, state.eps_v_p, tangent, *consts, r, out, m, guess)
        else:
            for start in range(0, n, self.chunk):
                sl = slice(start, min(start + self.chunk, n))
                self._core(F[sl], state.F[sl], state.be[sl], state.eps_v_p[sl], tangent,
                           {k: (v[sl] if v is not None else None) for k, v in out.items()}, r,
                           None if guess is None else guess[sl])
            if m > 1:
                self._substep_plastic(F, state, m, tangent, out)
        retry = np.flatnonzero(out["local"])
        if retry.size:
            self._substep_fallback(F, state, retry, tangent, out, r)
        failed = out["failed"]
        new_F = F.copy()
        if failed.any():  # failed points keep the committed state (finite by construction)
            new_F[failed] = state.F[failed]
            out["be"][failed] = state.be[failed]
            out["eps"][failed] = state.eps_v_p[failed]
            out["tau"][failed] = state.tau[failed]
            out["rho"][failed] = state.rho_rel[failed]
            out["dl"][failed] = 0.0
            log.debug("material update: %d of %d points failed", int(failed.sum()), n)
        new_state = MaterialState(new_F, out["be"], out["eps"], out["tau"], out["rho"])
        return MaterialUpdate(out["P"], out["A"], new_state, failed, out["plastic"], out["dl"])

    @functools.cached_property
    def _kernel(self):
        """(update function, constants) of the compiled kernel (:mod:`.kernel`), or None
        when the numpy implementation runs (no numba, FOAMFE_KERNELS=numpy, table
        hardening)."""
        kernel = compiled_module("foamfe.material.kernel")
        if kernel is None:
            return None
        consts = kernel.constants(self)
        return None if consts is None else (kernel.update, consts)

    def _relaxation_ratio(self, dt: float | None) -> float:
        """r = dt / η of the Duvaut–Lions blend; inf for the rate-independent update."""
        if dt is None or self.relaxation_time == 0.0:
            return np.inf
        return max(float(dt), 0.0) / self.relaxation_time

    # -- the computation on one block ----------------------------------------------------------
    def _core(self, F, Fn, be_n, eps_n, tangent, out, r: float = np.inf, guess=None) -> None:
        prm = self.params
        Fc = F.T.copy()            # component-first: contiguous rows
        F11, F12, F21, F22, F33 = Fc
        with np.errstate(invalid="ignore", over="ignore"):   # inadmissible F is flagged
            j = F11 * F22 - F12 * F21
            bad = ~(np.isfinite(Fc).all(axis=0) & (j > 0) & (F33 > 0))
        if bad.any():
            Fc[:, bad] = IDENTITY_F[:, None]
            j = F11 * F22 - F12 * F21

        # G_n = F_n^-1 b^e_n F_n^-T
        a11, a12, a21, a22, a33 = Fn.T.copy()
        ijn = 1.0 / (a11 * a22 - a12 * a21)
        i11, i12, i21, i22 = a22 * ijn, -a12 * ijn, -a21 * ijn, a11 * ijn
        c11, c12, c22, c33 = be_n.T.copy()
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
        res = log_sym2(b11, b12, b22, D=j * j * detG, derivative=tangent)
        e11, e12, e22 = res[:3]
        e33 = 0.5 * np.log(b33)

        # density-dependent moduli
        J = j * F33
        rho = prm.rho_rel / J
        unclamped = rho < 1.0
        rho_s = np.minimum(rho, 1.0)
        E = prm.c * prm.E_matrix * rho_s ** prm.gamma
        K = E / (3.0 * (1.0 - 2.0 * prm.nu))
        Gm = E / (2.0 * (1.0 + prm.nu))

        ev = e11 + e22 + e33
        m3 = ev / 3.0
        d11, d22, d33, d12 = e11 - m3, e22 - m3, e33 - m3, e12
        dd = d11 * d11 + d22 * d22 + d33 * d33 + 2.0 * d12 * d12
        p_tr = -K * ev
        q_tr = _SQRT6 * Gm * np.sqrt(dd)

        p = p_tr.copy()
        ginv = np.ones_like(p)
        eps_new = eps_n.copy()
        plastic = np.zeros(p.shape, bool)
        local_fail = np.zeros(p.shape, bool)
        sol = idx = None
        if not self.elastic_only:
            pc_n = self.hardening.p_c(eps_n)
            phi = (q_tr * q_tr / prm.alpha ** 2 + (p_tr + prm.p_t) * (p_tr - pc_n)) / prm.p_c0 ** 2
            trial_plastic = (phi > self.yield_tol) & ~bad
            idx = np.flatnonzero(trial_plastic)
            if idx.size:
                sol = solve_local(p_tr[idx], q_tr[idx], K[idx], Gm[idx], eps_n[idx], prm,
                                  self.hardening, max_iter=self.max_iter,
                                  guess=None if guess is None else guess[idx])
                local_fail[idx[~sol.converged]] = True
                ok = sol.converged
                idx_ok = idx[ok]
                plastic[idx_ok] = True
                out["dl"][idx_ok] = sol.dl[ok]
                p[idx_ok] = sol.p[ok]
                ginv[idx_ok] = 1.0 / sol.g[ok]
                eps_new[idx_ok] = sol.eps_v_p[ok]
                if np.isfinite(r):  # Duvaut-Lions: (trial + r return) / (1 + r)
                    ginv_inf = ginv[idx_ok]
                    p[idx_ok] = (p_tr[idx_ok] + r * p[idx_ok]) / (1.0 + r)
                    ginv[idx_ok] = (1.0 + r * ginv_inf) / (1.0 + r)
                    eps_new[idx_ok] = (eps_n[idx_ok] + r * eps_new[idx_ok]) / (1.0 + r)

        # stress
        c2 = 2.0 * Gm * ginv
        s11, s12, s22, s33 = c2 * d11, c2 * d12, c2 * d22, c2 * d33
        tau = out["tau"]
        tau[:, 0] = s11 - p
        tau[:, 1] = s12
        tau[:, 2] = s22 - p
        tau[:, 3] = s33 - p
        ij = 1.0 / j
        W11, W12, W21, W22 = F22 * ij, -F21 * ij, -F12 * ij, F11 * ij   # F^-T
        P = out["P"]
        P[:, 0] = tau[:, 0] * W11 + s12 * W21
        P[:, 1] = tau[:, 0] * W12 + s12 * W22
        P[:, 2] = s12 * W11 + tau[:, 2] * W21
        P[:, 3] = s12 * W12 + tau[:, 2] * W22
        P[:, 4] = tau[:, 3] / F33

        # new elastic left Cauchy-Green tensor: b_tr where elastic, exp(2 eps^e) where plastic
        be = out["be"]
        be[:, 0], be[:, 1], be[:, 2], be[:, 3] = b11, b12, b22, b33
        if plastic.any():
            k = np.flatnonzero(plastic)
            gk = ginv[k]
            em = -p[k] / (3.0 * K[k])
            x11, x12, x22 = exp2_sym2(em + gk * d11[k], gk * d12[k], em + gk * d22[k])
            be[k, 0], be[k, 1], be[k, 2] = x11, x12, x22
            be[k, 3] = np.exp(2.0 * (em + gk * d33[k]))

        out["eps"][:] = eps_new
        out["rho"][:] = rho_s
        out["plastic"][:] = plastic
        out["local"][:] = local_fail
        out["failed"][:] = bad | local_fail
        if bad.any():
            P[bad] = 0.0

        if not tangent:
            return
        n = p.shape[0]
        # scalar coefficients of d tau (elastic values, then the plastic points)
        a_v = K.copy()
        a_eta = K * ev
        b_eta = np.ones(n)
        a_e = b_v = b_e = None
        if plastic.any():
            ok = sol.converged
            k = idx[ok]
            a_e, b_v, b_e = np.zeros(n), np.zeros(n), np.zeros(n)
            cf = plastic_coefficients(prm, p_tr[k], q_tr[k], K[k], Gm[k], sol, ok)
            if np.isfinite(r):
                cf = _blend_coefficients(cf, r, K[k], ev[k], 1.0 / sol.g[ok], ginv[k])
            a_v[k], a_e[k], a_eta[k], b_v[k], b_e[k], b_eta[k] = cf
        fill_tangent(out["A"], res[3], (M11, M12, M21, M22), F33, (W11, W12, W21, W22),
                      (d11, d12, d22, d33), dd, (s11, s12, s22, s33), P, c2,
                      np.where(unclamped, -prm.gamma, 0.0), a_v, a_e, a_eta, b_v, b_e, b_eta)
        if bad.any():
            out["A"][bad] = 0.0

    # -- substepping where the local solve fails -----------------------------------------------
    def _substepped(self, F, state: MaterialState, m: int, r: float = np.inf):
        """Run the increment F_n -> F in m equal substeps of F (no tangent), each with
        the relaxation ratio r / m.

        Returns the last update (its ``plastic``: plastic in any substep) and a mask of the
        points that succeeded in every substep.
        """
        st = state
        Fn = state.F
        ok = np.ones(F.shape[0], bool)
        plastic = np.zeros(F.shape[0], bool)
        dl = np.zeros(F.shape[0])
        for k in range(1, m + 1):
            upd = self.update_nosub(Fn + (k / m) * (F - Fn), st, r / m)
            ok &= ~upd.failed
            plastic |= upd.plastic
            dl += upd.multiplier
            st = upd.state
        upd.plastic, upd.multiplier = plastic, dl
        return upd, ok

    def update_nosub(self, F, state: MaterialState, r: float = np.inf) -> MaterialUpdate:
        """One update without tangent and without substepping (used by the fallback);
        r is the Duvaut–Lions ratio dt / η (inf: rate-independent)."""
        out = _outputs(F.shape[0], tangent=False)
        self._core(F, state.F, state.be, state.eps_v_p, False, out, r)
        st = MaterialState(F.copy(), out["be"], out["eps"], out["tau"], out["rho"])
        return MaterialUpdate(out["P"], None, st, out["failed"], out["plastic"], out["dl"])

    def substep_count(self, dt: float | None) -> int:
        """m = ceil(dt / substep_size) in [1, max_substeps]; 1 without substep_size or dt."""
        if self.substep_size <= 0.0 or dt is None or not dt > 0.0:
            return 1
        return int(min(self.max_substeps, max(1, math.ceil(dt / self.substep_size - 1e-9))))

    def _substep_plastic(self, F, state, m, tangent, out) -> None:
        """The numpy path of ``substep_size``: the plastic points rerun in m substeps,
        tangent by central differences (the compiled kernel chains it)."""
        idx = np.flatnonzero(out["plastic"] | out["local"])
        ok = self._apply_substepped(F, state, idx, m, tangent, out)
        out["local"][idx] = out["failed"][idx] = ~ok

    def _substep_fallback(self, F, state, retry, tangent, out, r: float = np.inf) -> None:
        """Retry failed local solves with m substeps of F (m from ``self.substeps``)."""
        for m in self.substeps:
            if retry.size == 0:
                return
            ok = self._apply_substepped(F, state, retry, m, tangent, out, r)
            if ok.any():
                log.debug("material update: %d points recovered with %d substeps",
                          int(ok.sum()), m)
            retry = retry[~ok]
        if retry.size:
            log.debug("material update: %d points failed the return mapping", retry.size)

    def _apply_substepped(self, F, state, idx, m, tangent, out, r: float = np.inf):
        """Points ``idx`` in m substeps of F into ``out``; returns the mask of those that
        succeeded. Their tangent is the central difference of the substepped map (step
        1e-6 max(1, |F_c|), accuracy about 1e-8 relative)."""
        Fr, sr = F[idx], state.take(idx)
        upd, ok = self._substepped(Fr, sr, m, r)
        if ok.any():
            good = idx[ok]
            out["P"][good] = upd.P[ok]
            out["be"][good] = upd.state.be[ok]
            out["eps"][good] = upd.state.eps_v_p[ok]
            out["tau"][good] = upd.state.tau[ok]
            out["rho"][good] = upd.state.rho_rel[ok]
            out["plastic"][good] = upd.plastic[ok]
            out["dl"][good] = upd.multiplier[ok]
            out["failed"][good] = False
            if tangent:
                Fg, sg = Fr[ok], sr.take(ok)
                A = out["A"][good]
                for c in range(5):
                    h = 1e-6 * np.maximum(1.0, np.abs(Fg[:, c]))
                    Fp, Fm = Fg.copy(), Fg.copy()
                    Fp[:, c] += h
                    Fm[:, c] -= h
                    up, okp = self._substepped(Fp, sg, m, r)
                    um, okm = self._substepped(Fm, sg, m, r)
                    both = okp & okm
                    A[both, :, c] = (up.P[both] - um.P[both]) / (2.0 * h[both, None])
                out["A"][good] = A
        return ok


class Hencky(CrushableFoam):
    """Hencky hyperelasticity with density-dependent moduli: the foam without yield."""

    elastic_only = True

    def __init__(self, params: FoamParameters, *, chunk: int = 8192) -> None:
        super().__init__(params, analytic_hardening(params), chunk=chunk)

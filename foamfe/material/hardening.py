"""Volumetric hardening laws p_c(eps_v_p) of the crushable foam (SPEC.md §1).

Two sources: the illustrative analytic uniaxial curve (NOT experimental data) and user
tables, either p_c against eps_v_p or the uniaxial curve sigma_c against eps_a_p,
converted point by point. Tables are interpolated by PCHIP (monotone, never a global
polynomial) and extrapolated linearly with the end slopes. Every law is clamped from
below, p_c >= p_c_min, with zero slope where the clamp is active, so that dilatant flow
(negative eps_v_p) never degenerates the yield ellipse.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from .parameters import FoamParameters

_EXP_MAX = 250.0  # exp() argument cap: finite (squarable) values for absurd trial strains


def _conversion_constants(params: FoamParameters) -> tuple[float, float, float]:
    """a = 1/alpha^2 + 1/9, b = p_t/3 and p_t of the uniaxial <-> hydrostatic conversion."""
    return 1.0 / params.alpha ** 2 + 1.0 / 9.0, params.p_t / 3.0, params.p_t


def pc_from_sigma(params: FoamParameters, sigma_c) -> tuple[np.ndarray, np.ndarray]:
    """Hydrostatic strength from the uniaxial one and its derivative.

    Implements p_c = sigma_c [sigma_c (1/alpha^2 + 1/9) + p_t/3] / (p_t + sigma_c/3)
    (the point of the yield ellipse through p = sigma_c/3, q = sigma_c) and
    dp_c/dsigma_c = (a sigma^2/3 + 2 a p_t sigma + b p_t) / (p_t + sigma/3)^2,
    for sigma_c > 0.
    """
    a, b, pt = _conversion_constants(params)
    s = np.asarray(sigma_c, dtype=float)
    den = pt + s / 3.0
    pc = s * (a * s + b) / den
    dpc = (a * s * s / 3.0 + 2.0 * a * pt * s + b * pt) / (den * den)
    return pc, dpc


def sigma_from_pc(params: FoamParameters, p_c, tension: bool = False) -> np.ndarray:
    """Inverse conversion: the uniaxial yield stress sigma > 0 on the ellipse of p_c.

    Compression (p = sigma/3, q = sigma) solves a sigma^2 + (b - p_c/3) sigma - p_c p_t = 0;
    tension (p = -sigma/3) solves a sigma^2 + (p_c/3 - b) sigma - p_c p_t = 0, with
    a = 1/alpha^2 + 1/9, b = p_t/3. The positive root is taken in a cancellation-free form.
    """
    a, b, pt = _conversion_constants(params)
    pc = np.asarray(p_c, dtype=float)
    B = (pc / 3.0 - b) if tension else (b - pc / 3.0)
    C = pc * pt
    disc = np.sqrt(B * B + 4.0 * a * C)
    with np.errstate(divide="ignore", invalid="ignore"):
        alt = 2.0 * C / (B + disc)
    return np.where(B <= 0.0, (disc - B) / (2.0 * a), alt)


class Hardening:
    """Base class of the hardening laws: clamp, slope and the uniaxial curve.

    Subclasses implement ``_raw(eps_v_p) -> (p_c, dp_c)`` without the clamp.
    """

    def __init__(self, params: FoamParameters) -> None:
        self.params = params
        self.p_c_min = params.p_c_min

    def _raw(self, eps_v_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def p_c_and_slope(self, eps_v_p) -> tuple[np.ndarray, np.ndarray]:
        """p_c = max(p_c_raw(eps_v_p), p_c_min) and its slope (0 where clamped)."""
        e = np.asarray(eps_v_p, dtype=float)
        pc, dpc = self._raw(e)
        clamped = pc < self.p_c_min
        return np.where(clamped, self.p_c_min, pc), np.where(clamped, 0.0, dpc)

    def p_c(self, eps_v_p) -> np.ndarray:
        """Hydrostatic compressive strength p_c(eps_v_p) (MPa)."""
        return self.p_c_and_slope(eps_v_p)[0]

    def dp_c(self, eps_v_p) -> np.ndarray:
        """Hardening modulus dp_c/deps_v_p (MPa)."""
        return self.p_c_and_slope(eps_v_p)[1]

    def sigma_c(self, eps_a_p) -> np.ndarray:
        """Uniaxial compressive yield stress the model produces at axial plastic strain
        eps_a_p: sigma on the ellipse of p_c((1 - 2 nu_p) eps_a_p)."""
        e = np.asarray(eps_a_p, dtype=float)
        return sigma_from_pc(self.params, self.p_c((1.0 - 2.0 * self.params.nu_p) * e))


class AnalyticHardening(Hardening):
    """sigma_c(eps) = sigma_c0 + h eps + s_d (exp(eps/eps_d) - 1), converted pointwise.

    Illustrative only (not experimental data). p_c(eps_v_p) = conversion of
    sigma_c(eps_v_p / (1 - 2 nu_p)); for nu_p = 0.5 there is no volumetric plastic strain
    and p_c stays at the conversion of sigma_c(0) = sigma_c0.
    """

    def __init__(self, params: FoamParameters, h: float, s_d: float, eps_d: float) -> None:
        super().__init__(params)
        for name, value in (("h", h), ("s_d", s_d)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"analytic_hardening: {name} = {value!r} must be >= 0")
        if not np.isfinite(eps_d) or eps_d <= 0:
            raise ValueError(f"analytic_hardening: eps_d = {eps_d!r} must be > 0")
        self.h, self.s_d, self.eps_d = float(h), float(s_d), float(eps_d)
        one_m = 1.0 - 2.0 * params.nu_p
        self._inv_vol = 1.0 / one_m if one_m > 1e-14 else 0.0
        # below sigma_min the conversion gives p_c < p_c_min (it is monotone in sigma)
        self._sigma_min = float(sigma_from_pc(params, self.p_c_min))

    def _sigma_and_slope(self, eps_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ex = np.exp(np.minimum(eps_a / self.eps_d, _EXP_MAX))
        sig = self.params.sigma_c0 + self.h * eps_a + self.s_d * (ex - 1.0)
        return sig, self.h + self.s_d / self.eps_d * ex

    def _raw(self, eps_v_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sig, dsig = self._sigma_and_slope(eps_v_p * self._inv_vol)
        low = sig < self._sigma_min
        pc, dpc = pc_from_sigma(self.params, np.maximum(sig, self._sigma_min))
        pc = np.where(low, 0.0, pc)  # clamped to p_c_min by the caller
        return pc, dpc * dsig * self._inv_vol

    def sigma_c(self, eps_a_p) -> np.ndarray:
        """The defining uniaxial curve sigma_c(eps_a_p) (MPa), unclamped."""
        return self._sigma_and_slope(np.asarray(eps_a_p, dtype=float))[0]


class _Pchip1D:
    """PCHIP through (x, y), continued linearly with the end slopes on both sides."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x0, self.x1 = float(x[0]), float(x[-1])
        self.f = PchipInterpolator(x, y, extrapolate=True)
        self.df = self.f.derivative()
        self.y0, self.y1 = float(y[0]), float(y[-1])
        self.s0, self.s1 = float(self.df(self.x0)), float(self.df(self.x1))

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xc = np.clip(x, self.x0, self.x1)
        y, dy = self.f(xc), self.df(xc)
        lo, hi = x < self.x0, x > self.x1
        y = np.where(lo, self.y0 + self.s0 * (x - self.x0), np.where(hi, self.y1 + self.s1 * (x - self.x1), y))
        dy = np.where(lo, self.s0, np.where(hi, self.s1, dy))
        return y, dy


class TableHardening(Hardening):
    """p_c(eps_v_p) from a table, PCHIP inside, linear with the end slopes outside."""

    def __init__(self, params: FoamParameters, eps_v_p: np.ndarray, p_c: np.ndarray) -> None:
        super().__init__(params)
        self.eps_v_p, self.p_c_table = eps_v_p, p_c
        self._interp = _Pchip1D(eps_v_p, p_c)

    def _raw(self, eps_v_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._interp(eps_v_p)


class ConstantHardening(Hardening):
    """p_c independent of eps_v_p (used for nu_p = 0.5 uniaxial tables: no volumetric flow)."""

    def __init__(self, params: FoamParameters, p_c: float) -> None:
        super().__init__(params)
        self.value = float(p_c)

    def _raw(self, eps_v_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full(eps_v_p.shape, self.value), np.zeros(eps_v_p.shape)


def analytic_hardening(params: FoamParameters, h: float = 0.05, s_d: float = 0.002,
                       eps_d: float = 0.25) -> AnalyticHardening:
    """The SPEC's default illustrative curve sigma_c0 + h eps + s_d (exp(eps/eps_d) - 1)."""
    return AnalyticHardening(params, h, s_d, eps_d)


def _check_table(name_x: str, x, name_y: str, y) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.size != y.size or x.size < 2:
        raise ValueError(f"table_hardening: {name_x} and {name_y} need the same length >= 2 "
                         f"(got {x.size} and {y.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"table_hardening: {name_x} and {name_y} must be finite")
    if np.any(np.diff(x) <= 0):
        raise ValueError(f"table_hardening: {name_x} must be strictly increasing")
    if np.any(y <= 0):
        raise ValueError(f"table_hardening: {name_y} must be > 0")
    return x, y


def table_hardening(params: FoamParameters, *, eps_v_p=None, p_c=None, eps_a_p=None,
                    sigma_c=None) -> Hardening:
    """Hardening from a table: either ``eps_v_p, p_c`` or the uniaxial ``eps_a_p, sigma_c``.

    The uniaxial table is converted point by point with
    p_c = sigma_c [sigma_c (1/alpha^2 + 1/9) + p_t/3] / (p_t + sigma_c/3) and
    eps_v_p = (1 - 2 nu_p) eps_a_p, then interpolated like a p_c table. With nu_p = 0.5
    eps_v_p never changes: p_c is held at the value converted from sigma_c(eps_a_p = 0).
    """
    if (eps_v_p is None) == (eps_a_p is None) or (eps_v_p is None) != (p_c is None) \
            or (eps_a_p is None) != (sigma_c is None):
        raise ValueError("table_hardening: give either eps_v_p and p_c, or eps_a_p and sigma_c")
    if eps_v_p is not None:
        x, y = _check_table("eps_v_p", eps_v_p, "p_c", p_c)
        return TableHardening(params, x, y)
    x, s = _check_table("eps_a_p", eps_a_p, "sigma_c", sigma_c)
    one_m = 1.0 - 2.0 * params.nu_p
    if one_m <= 1e-14:
        s0 = _Pchip1D(x, s)(np.array([0.0]))[0][0]
        return ConstantHardening(params, float(pc_from_sigma(params, s0)[0]))
    return TableHardening(params, one_m * x, pc_from_sigma(params, s)[0])

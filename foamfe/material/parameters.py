"""Parameters of the crushable-foam model (SPEC.md §1) and the quantities derived from them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FoamParameters:
    """Material constants of the crushable foam; validated on construction.

    The defaults are the project's documented reading of the presentation's values.

    Attributes
    ----------
    E_matrix : Young's modulus of the solid matrix E_M (MPa), > 0.
    c, gamma : density scaling E(rho*) = c E_M (rho*)^gamma; c > 0, gamma >= 0.
    rho_rel : initial relative density rho*_0, 0 < rho_rel <= 1.
    nu : elastic Poisson ratio, 0 <= nu < 0.5.
    nu_p : plastic Poisson ratio, -1 < nu_p <= 0.5.
    sigma_c0 : initial uniaxial compressive yield stress (MPa), > 0.
    p_c0 : initial hydrostatic compressive yield pressure (MPa), > 0.
    k_t : p_t / p_c0, ratio of hydrostatic tensile to compressive strength, >= 0.
    p_c_min_fraction : floor p_c >= p_c_min_fraction * p_c0, 0 < fraction <= 1.
    """

    E_matrix: float = 928.092
    c: float = 1.0
    gamma: float = 1.54
    rho_rel: float = 0.049
    nu: float = 0.25
    nu_p: float = 0.0
    sigma_c0: float = 0.082034
    p_c0: float = 0.040470
    k_t: float = 0.10
    p_c_min_fraction: float = 0.05

    def __post_init__(self) -> None:
        for name in ("E_matrix", "c", "gamma", "rho_rel", "nu", "nu_p", "sigma_c0",
                     "p_c0", "k_t", "p_c_min_fraction"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool) \
                    or not math.isfinite(value):
                raise ValueError(f"FoamParameters.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        checks = [
            ("E_matrix", self.E_matrix > 0, "> 0"),
            ("c", self.c > 0, "> 0"),
            ("gamma", self.gamma >= 0, ">= 0"),
            ("rho_rel", 0 < self.rho_rel <= 1, "in (0, 1]"),
            ("nu", 0 <= self.nu < 0.5, "in [0, 0.5)"),
            ("nu_p", -1 < self.nu_p <= 0.5, "in (-1, 0.5]"),
            ("sigma_c0", self.sigma_c0 > 0, "> 0"),
            ("p_c0", self.p_c0 > 0, "> 0"),
            ("k_t", self.k_t >= 0, ">= 0"),
            ("p_c_min_fraction", 0 < self.p_c_min_fraction <= 1, "in (0, 1]"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"FoamParameters.{name} = {getattr(self, name)!r} is invalid: "
                                 f"must be {allowed}")
        if not 0 < self.k < 3:
            raise ValueError(f"FoamParameters.sigma_c0 / p_c0 (k = {self.k:.6g}) is invalid: "
                             "the crushable-foam surface needs 0 < k < 3")

    @property
    def k(self) -> float:
        """k = sigma_c0 / p_c0."""
        return self.sigma_c0 / self.p_c0

    @property
    def alpha(self) -> float:
        """Shape of the yield ellipse, alpha = 3k / sqrt((3 k_t + k)(3 - k))."""
        k = self.k
        return 3.0 * k / math.sqrt((3.0 * self.k_t + k) * (3.0 - k))

    @property
    def beta(self) -> float:
        """Flow potential shape, beta = (3/sqrt 2) sqrt((1 - 2 nu_p)/(1 + nu_p))."""
        return 3.0 / math.sqrt(2.0) * math.sqrt((1.0 - 2.0 * self.nu_p) / (1.0 + self.nu_p))

    @property
    def p_t(self) -> float:
        """Hydrostatic tensile strength p_t = k_t p_c0 (MPa)."""
        return self.k_t * self.p_c0

    @property
    def p_c_min(self) -> float:
        """Lower clamp of the compressive strength, p_c_min_fraction * p_c0 (MPa)."""
        return self.p_c_min_fraction * self.p_c0

    @property
    def E0(self) -> float:
        """Young's modulus at the initial density, c E_M rho*_0^gamma (MPa)."""
        return self.c * self.E_matrix * self.rho_rel ** self.gamma

    def youngs_modulus(self, rho_rel):
        """E(rho*) = c E_M (rho*)^gamma (MPa)."""
        return self.c * self.E_matrix * np.asarray(rho_rel, dtype=float) ** self.gamma

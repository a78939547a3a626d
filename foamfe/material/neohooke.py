"""A compressible Neo-Hookean solid: the elastic material of the FElupe peer comparison
(``compare/bench_felupe.py``), and a second, history-free example of the material
contract (:mod:`foamfe.material.base`).
"""

from __future__ import annotations

import numpy as np

from .base import IDENTITY_F, MaterialState, MaterialUpdate

_ROW = np.array([0, 0, 1, 1, 2])   # (RR, RZ, ZR, ZZ, TT) -> 3x3 row
_COL = np.array([0, 1, 0, 1, 2])   # -> 3x3 column
_DIAG = np.arange(5)


def _component(i: int, j: int) -> int:
    """The 5-vector index of the 3x3 entry (i, j); 5 (a zero) where F^-T has none."""
    hits = np.flatnonzero((_ROW == i) & (_COL == j))
    return int(hits[0]) if len(hits) else 5


# H_ab = G[k_b, J_a] G[i_a, L_b] for a = (i_a, J_a), b = (k_b, L_b), flattened (a, b)
_H_LEFT = np.array([_component(_ROW[b], _COL[a]) for a in range(5) for b in range(5)])
_H_RIGHT = np.array([_component(_ROW[a], _COL[b]) for a in range(5) for b in range(5)])


class NeoHooke:
    """Compressible Neo-Hookean solid in the axisymmetric 5-component form.

    .. math:: P = \\mu J^{-2/3}\\left(F - \\tfrac{I_1}{3} F^{-T}\\right)
              + K (J - 1) J F^{-T}, \\qquad I_1 = F:F,

    .. math:: \\mathbb{A} = \\frac{\\partial P}{\\partial F}
              = c\\left(\\mathbb{I} - \\tfrac23 g\\otimes f + \\tfrac{I_1}{3} H\\right)
              - \\tfrac23 c\\,(f - \\tfrac{I_1}{3} g)\\otimes g
              + K(2J^2 - J)\\, g\\otimes g - K(J^2 - J)\\, H,

    with c = mu J^(-2/3), f = F and g = F^-T as 5-vectors, and
    H_ab = g_(k_b J_a) g_(i_a L_b) for a = (i_a, J_a), b = (k_b, L_b) — the
    derivative of F^-T. Implements :class:`foamfe.material.base.Material`.
    """

    elastic_only = True

    def __init__(self, mu: float, bulk: float) -> None:
        if not (mu > 0 and bulk > 0):
            raise ValueError(f"NeoHooke: mu and bulk must be > 0, got {mu}, {bulk}")
        self.mu, self.bulk = float(mu), float(bulk)

    def initial_state(self, n: int) -> MaterialState:
        return MaterialState(F=np.tile(IDENTITY_F, (n, 1)),
                             be=np.tile([1.0, 0.0, 1.0, 1.0], (n, 1)), eps_v_p=np.zeros(n),
                             tau=np.zeros((n, 4)), rho_rel=np.ones(n))

    def youngs_modulus(self, rho_rel: np.ndarray) -> np.ndarray:
        """Small-strain E = 9 K mu / (3 K + mu), the same at every density."""
        E = 9.0 * self.bulk * self.mu / (3.0 * self.bulk + self.mu)
        return np.full(np.shape(rho_rel), E)

    @staticmethod
    def _inverse_transpose(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(g, J): the 5 components of F^-T and J = det F (block 2x2 plus hoop)."""
        a, b, c, d, t = F.T
        det2 = a * d - b * c
        g = np.column_stack([d / det2, -c / det2, -b / det2, a / det2, 1.0 / t])
        return g, det2 * t

    def update(self, F: np.ndarray, state: MaterialState, tangent: bool = True,
               dt: float | None = None, guess: np.ndarray | None = None) -> MaterialUpdate:
        """P, A = dP/dF and the (trivial) new state at F; no history (and no local
        solve for ``guess`` to start)."""
        F = np.asarray(F, dtype=float)
        n = len(F)
        g, J = self._inverse_transpose(F)
        failed = ~(J > 0)
        Js = np.where(failed, 1.0, J)
        I1 = (F * F).sum(axis=1)
        c = self.mu * Js ** (-2.0 / 3.0)
        kv = self.bulk * (Js - 1.0) * Js
        P = c[:, None] * (F - I1[:, None] / 3.0 * g) + kv[:, None] * g
        A = None
        if tangent:
            # A = c I - 2c/3 (g(x)F + F(x)g) + (2c I1/9 + K(2J^2 - J)) g(x)g + (c I1/3 - kv) H,
            # written in few (n, 5, 5) passes: this update is most of an iteration
            gF = g[:, :, None] * F[:, None, :]
            A = gF + gF.transpose(0, 2, 1)
            A *= (-2.0 / 3.0 * c)[:, None, None]
            A += g[:, :, None] * (g * (2.0 / 9.0 * c * I1
                                       + self.bulk * (2.0 * Js ** 2 - Js))[:, None])[:, None, :]
            g0 = np.column_stack([g, np.zeros(n)])  # component 5: the zeros of F^-T
            A += (g0[:, _H_LEFT] * g0[:, _H_RIGHT]).reshape(n, 5, 5) * (
                c * I1 / 3.0 - kv)[:, None, None]
            A[:, _DIAG, _DIAG] += c[:, None]
        # Kirchhoff stress tau = P F^T in (rr, rz, zz, tt) for the p, q fields
        tau = np.column_stack([P[:, 0] * F[:, 0] + P[:, 1] * F[:, 1],
                               P[:, 0] * F[:, 2] + P[:, 1] * F[:, 3],
                               P[:, 2] * F[:, 2] + P[:, 3] * F[:, 3], P[:, 4] * F[:, 4]])
        be = np.column_stack([F[:, 0] ** 2 + F[:, 1] ** 2, F[:, 0] * F[:, 2] + F[:, 1] * F[:, 3],
                              F[:, 2] ** 2 + F[:, 3] ** 2, F[:, 4] ** 2])
        new = MaterialState(F=F.copy(), be=be, eps_v_p=np.zeros(n), tau=tau, rho_rel=np.ones(n))
        return MaterialUpdate(P=P, A=A, state=new, failed=failed, plastic=np.zeros(n, bool))

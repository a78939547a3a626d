"""The material contract: what the assembly and the solver may rely on.

Component orders (axisymmetric, hoop direction always principal):
- deformation gradient and first Piola-Kirchhoff stress, 5 components:
  ``(RR, RZ, ZR, ZZ, TT)``;
- symmetric tensors (b^e, tau), 4 components: ``(rr, rz, zz, tt)``.

A material is any object with the methods of :class:`Material`: ``initial_state(n)``,
``update(F, state)`` and ``youngs_modulus(rho_rel)``. ``update`` is a pure function of
its arguments: it returns a *trial* state and never modifies ``state``; the caller
commits the trial state once the global step converged. Its tangent is
``A[p, i, j] = dP_i/dF_j`` in the 5-component order. (An elastic example outside the
case files: ``foamfe.material.NeoHooke``.)
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

F_COMPONENTS = ("RR", "RZ", "ZR", "ZZ", "TT")
#: F = I in that order
IDENTITY_F = np.array([1.0, 0.0, 0.0, 1.0, 1.0])
IDENTITY_F.flags.writeable = False
SYM_COMPONENTS = ("rr", "rz", "zz", "tt")


@dataclass
class MaterialState:
    """State at n points after an update (all arrays have n rows).

    A material with more internal variables returns a dataclass subclass with more
    fields; copies, subsets and checkpoints keep its class and every field.

    Attributes
    ----------
    F : (n, 5) deformation gradient this state belongs to.
    be : (n, 4) elastic left Cauchy-Green tensor b^e.
    eps_v_p : (n,) volumetric plastic strain -ln J^p (positive on compaction).
    tau : (n, 4) Kirchhoff stress (MPa).
    rho_rel : (n,) current relative density min(rho0/J, 1).
    """

    F: np.ndarray
    be: np.ndarray
    eps_v_p: np.ndarray
    tau: np.ndarray
    rho_rel: np.ndarray

    def take(self, index) -> "MaterialState":
        """The state at a subset of points (a copy)."""
        return type(self)(*(getattr(self, f.name)[index].copy() for f in fields(self)))

    def put(self, index, other: "MaterialState") -> None:
        """Overwrite the points ``index`` with ``other`` (in place)."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(other, f.name)

    def copy(self) -> "MaterialState":
        return type(self)(*(getattr(self, f.name).copy() for f in fields(self)))

    @property
    def p(self) -> np.ndarray:
        """Pressure p = -tr(tau)/3, positive in compression."""
        t = self.tau
        return -(t[:, 0] + t[:, 2] + t[:, 3]) / 3.0

    @property
    def q(self) -> np.ndarray:
        """Mises equivalent stress q = sqrt(3/2 s:s) of the Kirchhoff stress."""
        t = self.tau
        m = (t[:, 0] + t[:, 2] + t[:, 3]) / 3.0
        ss = (t[:, 0] - m) ** 2 + (t[:, 2] - m) ** 2 + (t[:, 3] - m) ** 2 + 2 * t[:, 1] ** 2
        return np.sqrt(1.5 * ss)


@dataclass
class MaterialUpdate:
    """What ``Material.update`` returns.

    Attributes
    ----------
    P : (n, 5) first Piola-Kirchhoff stress P = tau F^-T.
    A : (n, 5, 5) consistent tangent dP/dF, or None when not requested.
    state : trial state (commit it only when the global step converged).
    failed : (n,) True where the return mapping did not converge; P, A and state hold
        finite placeholder values there (never NaN), and the step must be rejected.
    plastic : (n,) True where the update was plastic.
    multiplier : (n,) plastic multiplier of the return (0 where elastic), or None for a
        material without a local solve. Passed back as ``update(..., guess=)`` it starts
        the local solves of the next update from the same committed state there.
    """

    P: np.ndarray
    A: np.ndarray | None
    state: MaterialState
    failed: np.ndarray
    plastic: np.ndarray
    multiplier: np.ndarray | None = None


class Material(Protocol):
    """Anything with these methods can be used by the assembly and the solver."""

    def initial_state(self, n: int) -> MaterialState:
        """The undeformed, stress-free state at n points."""
        ...

    def update(self, F: np.ndarray, state: MaterialState, tangent: bool = True,
               dt: float | None = None, guess: np.ndarray | None = None) -> MaterialUpdate:
        """Stress (and tangent) at deformation gradient F from the committed state; dt
        is the time since it (None: no time scale, for rate-independent use). ``guess``
        is the ``multiplier`` of an earlier update from the same state, or None: a start
        for the local solves that changes the result within their tolerance only."""
        ...

    def youngs_modulus(self, rho_rel: np.ndarray) -> np.ndarray:
        """E(rho*) (MPa); 'auto' penalties are scaled by E(rho*_0)."""
        ...

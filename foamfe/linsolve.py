"""Sparse LU for the non-symmetric tangent (never Cholesky or CG: the flow rule is
non-associated and friction is non-symmetric)."""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

log = logging.getLogger(__name__)


def pardiso_available() -> bool:
    try:
        import pypardiso  # noqa: F401  (heavy: imported only when asked for)
    except Exception:
        return False
    return True


class LinearSolver:
    """Solve K x = b with pypardiso when installed (``auto``), else SuperLU.

    SuperLU uses the MMD ordering on the pattern of K + K^T, which suits the
    structurally symmetric matrices of finite elements.
    """

    def __init__(self, kind: str = "auto"):
        if kind not in ("auto", "superlu", "pardiso"):
            raise ValueError(f"linear_solver must be auto, superlu or pardiso, not {kind!r}")
        if kind == "pardiso" and not pardiso_available():
            raise ValueError("linear_solver = 'pardiso' but pypardiso is not installed "
                             "(pip install pypardiso, or use 'auto' or 'superlu')")
        self.kind = "pardiso" if kind == "pardiso" or (kind == "auto" and pardiso_available()) else "superlu"
        self._pardiso = None

    def solve(self, K: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        """x with K x = b; raises ``np.linalg.LinAlgError`` if K is singular."""
        if self.kind == "pardiso":
            import pypardiso
            if self._pardiso is None:
                self._pardiso = pypardiso.PyPardisoSolver(mtype=11)  # real non-symmetric
            x = self._pardiso.solve(K.tocsr(), b)
        else:
            try:
                x = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(b)
            except RuntimeError as err:  # "Factor is exactly singular"
                raise np.linalg.LinAlgError(str(err)) from err
        if not np.all(np.isfinite(x)):
            raise np.linalg.LinAlgError("the tangent is singular (non-finite solution)")
        return x

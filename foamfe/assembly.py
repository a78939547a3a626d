"""Fields at points and global assembly into a sparse pattern computed once.

A :class:`PointOperator` maps the local DOFs of each point's nodes to ``c`` point
quantities, ``y_p = D_p u_loc + y0`` — the deformation gradient (c = 5) for volume
points, the displacement (c = 2) for boundary points. Residual and tangent
contributions are the work-conjugate forms

.. math:: r = \\sum_p w_p D_p^T s_p, \\qquad K = \\sum_p w_p D_p^T C_p D_p,

summed over the points of each group (cell or facet) before one scatter into the
global matrix, whose sparsity pattern :class:`Assembly` computes once.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .points import PointSet

_IDENTITY_F = np.array([1.0, 0.0, 0.0, 1.0, 1.0])  # (RR, RZ, ZR, ZZ, TT)


def _local_dofs(nodes: np.ndarray) -> np.ndarray:
    """(m, k) node ids -> (m, 2k) interleaved DOFs (u_r, u_z per node)."""
    dofs = np.empty((nodes.shape[0], 2 * nodes.shape[1]), dtype=np.int64)
    dofs[:, 0::2] = 2 * nodes
    dofs[:, 1::2] = 2 * nodes + 1
    return dofs


class PointOperator:
    """A linear map from nodal DOFs to ``c`` quantities at each point of a set.

    Parameters
    ----------
    points : the point set.
    D : (n, c, 2k) local operator at each point.
    offset : (c,) constant part ``y0`` (the identity for F).
    D_test : (n, c, 2k) operator of the test functions if it differs from ``D``
        (Petrov-Galerkin: r = sum w D_test^T s, K = sum w D_test^T C D).
    """

    def __init__(self, points: PointSet, D: np.ndarray, offset: np.ndarray | None = None,
                 D_test: np.ndarray | None = None):
        self.points = points
        self.D = D
        self.D_test = D if D_test is None else D_test
        self.offset = np.zeros(D.shape[1]) if offset is None else offset
        self.group = points.group
        self.dofs = _local_dofs(points.nodes[:: points.group])  # (ngroups, 2k)

    @classmethod
    def deformation_gradient(cls, points: PointSet) -> "PointOperator":
        """F at volume points, components (RR, RZ, ZR, ZZ, TT).

        .. math:: F_{RR} = 1 + u_{r,R},\\; F_{RZ} = u_{r,Z},\\; F_{ZR} = u_{z,R},\\;
                  F_{ZZ} = 1 + u_{z,Z},\\; F_{\\theta\\theta} = 1 + u_r / R
        """
        if np.any(points.R <= 0):
            raise ValueError("volume points must lie off the axis (R > 0)")
        n, k = points.nodes.shape

        def operator(dN_dR, dN_dZ):
            D = np.zeros((n, 5, 2 * k))
            D[:, 0, 0::2] = dN_dR
            D[:, 1, 0::2] = dN_dZ
            D[:, 2, 1::2] = dN_dR
            D[:, 3, 1::2] = dN_dZ
            D[:, 4, 0::2] = points.N / points.R[:, None]
            return D

        D_test = None
        if points.dN_dR_test is not None:
            D_test = operator(points.dN_dR_test, points.dN_dZ_test)
        return cls(points, operator(points.dN_dR, points.dN_dZ), _IDENTITY_F, D_test)

    @classmethod
    def displacement(cls, points: PointSet) -> "PointOperator":
        """u = (u_r, u_z) at the points: :math:`u_p = \\sum_i N_i(x_p) u_i`."""
        n, k = points.nodes.shape
        D = np.zeros((n, 2, 2 * k))
        D[:, 0, 0::2] = points.N
        D[:, 1, 1::2] = points.N
        return cls(points, D)

    def local(self, u: np.ndarray) -> np.ndarray:
        """(n, 2k) local DOF values of every point."""
        return np.repeat(u[self.dofs], self.group, axis=0)

    def apply(self, u: np.ndarray) -> np.ndarray:
        """(n, c) point quantities y = D u_loc + y0."""
        return np.einsum("pcd,pd->pc", self.D, self.local(u)) + self.offset

    def active_groups(self, values: np.ndarray) -> np.ndarray | None:
        """Ids of the groups with a non-zero value, or None when all are (the
        common case for volume points; contact touches few boundary groups)."""
        nz = np.any(values.reshape(len(self.dofs), -1) != 0, axis=1)
        return None if nz.all() else np.flatnonzero(nz)

    def _points(self, groups: np.ndarray | None):
        if groups is None:
            return slice(None)
        return (groups[:, None] * self.group + np.arange(self.group)).ravel()

    def local_vector(self, s: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """(ngroups, 2k) group sums of w D^T s for point values s (n, c)."""
        p = self._points(groups)
        ws = s[p] * self.points.weight[p, None]
        v = np.einsum("pcd,pc->pd", self.D_test[p], ws)
        return v.reshape(-1, self.group, v.shape[1]).sum(axis=1)

    def local_matrix(self, C: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """(ngroups, 2k, 2k) group sums of w D^T C D for point matrices C (n, c, c)."""
        p = self._points(groups)
        D = self.D[p]
        n, c, m = D.shape
        WCD = np.matmul(C[p] * self.points.weight[p, None, None], D)  # (n, c, 2k)
        Dg = self.D_test[p].reshape(-1, self.group * c, m)  # stack the group's points
        return np.matmul(Dg.transpose(0, 2, 1), WCD.reshape(-1, self.group * c, m))


class Assembly:
    """Global vectors and matrices over several point operators, one fixed pattern.

    Parameters
    ----------
    ndofs : number of global DOFs.
    operators : name -> PointOperator; each contributes on its own DOF blocks.
    """

    def __init__(self, ndofs: int, operators: dict[str, PointOperator]):
        self.ndofs = ndofs
        self.operators = operators
        keys = {}
        # (row, col) keys: int32 when they fit, which halves the sort of the EFG pattern
        key_type = np.int32 if ndofs * ndofs < 2**31 else np.int64
        for name, op in operators.items():
            d = op.dofs.astype(key_type)
            keys[name] = (d[:, :, None] * key_type(ndofs) + d[:, None, :]).ravel()
        uniq, inverse = np.unique(np.concatenate(list(keys.values())), return_inverse=True)
        idx_type = np.int32 if len(uniq) < 2**31 else np.int64
        inverse = inverse.astype(idx_type)
        bounds = np.cumsum([0] + [len(k) for k in keys.values()])
        self._maps = {name: inverse[a:b] for name, a, b in zip(keys, bounds[:-1], bounds[1:])}
        rows, cols = np.divmod(uniq.astype(np.int64), ndofs)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=ndofs))])
        self.indices = cols.astype(idx_type)
        self.nnz = len(uniq)

    def vector(self, contributions: dict[str, np.ndarray]) -> np.ndarray:
        """Global vector :math:`\\sum_p w_p D_p^T s_p` from point values s (n, c)."""
        out = np.zeros(self.ndofs)
        for name, s in contributions.items():
            op = self.operators[name]
            groups = op.active_groups(s)
            dofs = op.dofs if groups is None else op.dofs[groups]
            if dofs.size:
                out += np.bincount(dofs.ravel(), op.local_vector(s, groups).ravel(), self.ndofs)
        return out

    def matrix(self, contributions: dict[str, np.ndarray]) -> sp.csr_matrix:
        """Global CSR matrix :math:`\\sum_p w_p D_p^T C_p D_p` in the fixed pattern."""
        data = np.zeros(self.nnz)
        for name, C in contributions.items():
            op = self.operators[name]
            groups = op.active_groups(C)
            where = self._maps[name] if groups is None else \
                self._maps[name].reshape(len(op.dofs), -1)[groups]
            if where.size:
                data += np.bincount(where.ravel(), op.local_matrix(C, groups).ravel(), self.nnz)
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.ndofs,) * 2)


class Assembler:
    """Volume assembly of the Total Lagrangian weak form for one point set.

    .. math:: R(u) = \\int_{\\Omega_0} P : \\delta F \\, dV, \\qquad
              K = \\int_{\\Omega_0} \\delta F : \\mathbb{A} : \\Delta F \\, dV,
              \\quad dV = 2\\pi R\\, dA
    """

    def __init__(self, points: PointSet, ndofs: int):
        self.op = PointOperator.deformation_gradient(points)
        self.assembly = Assembly(ndofs, {"volume": self.op})

    def deformation_gradient(self, u: np.ndarray) -> np.ndarray:
        """(n, 5) deformation gradient at the points."""
        return self.op.apply(u)

    def residual(self, P: np.ndarray) -> np.ndarray:
        """Internal force vector from the first Piola-Kirchhoff stress P (n, 5)."""
        return self.assembly.vector({"volume": P})

    def tangent(self, A: np.ndarray) -> sp.csr_matrix:
        """Tangent stiffness from the material tangent A = dP/dF (n, 5, 5)."""
        return self.assembly.matrix({"volume": A})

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

import functools

import numpy as np
import scipy.sparse as sp

from .kernels import compiled_module
from .material.base import IDENTITY_F
from .points import PointSet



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
    rows : for the deformation gradient, its distinct rows (dN/dR, dN/dZ, N/R) as
        (n, 3, k) arrays of the trial and of the test functions: D holds each twice among
        zeros, and the compiled kernels of F and of the residual read these instead (a
        third of the memory traffic), as does the tangent of six-node rows.
    """

    def __init__(self, points: PointSet, D: np.ndarray, offset: np.ndarray | None = None,
                 D_test: np.ndarray | None = None,
                 rows: tuple[np.ndarray, np.ndarray] | None = None):
        self.points = points
        self.D = D
        self.D_test = D if D_test is None else D_test
        self.offset = np.zeros(D.shape[1]) if offset is None else offset
        self.group = points.group
        self.dofs = _local_dofs(points.nodes[:: points.group])  # (ngroups, 2k)
        self.rows = rows

    @functools.cached_property
    def _compiled(self):
        """:mod:`foamfe.assembly_kernel`, or None (numpy; see :mod:`foamfe.kernels`)."""
        return compiled_module("foamfe.assembly_kernel")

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
            D[:, 4, 0::2] = n_R
            return D

        n_R = points.N / points.R[:, None]
        test = (points.dN_dR, points.dN_dZ) if points.dN_dR_test is None \
            else (points.dN_dR_test, points.dN_dZ_test)
        D_test = None if points.dN_dR_test is None else operator(*test)
        rows = tuple(np.ascontiguousarray(np.stack([dR, dZ, n_R], axis=1))
                     for dR, dZ in ((points.dN_dR, points.dN_dZ), test))
        return cls(points, operator(points.dN_dR, points.dN_dZ), IDENTITY_F, D_test, rows)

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
        if self._compiled is not None:
            return self._compiled.apply_linear(self, u) + self.offset
        return np.einsum("pcd,pd->pc", self.D, self.local(u)) + self.offset

    def active_groups(self, values: np.ndarray) -> np.ndarray | None:
        """Ids of the groups with a non-zero value, or None when all are (the
        common case for volume points; contact touches few boundary groups)."""
        v = values.reshape(len(self.dofs), -1)
        nz = v[:, 0] != 0   # decides almost every volume group: a full scan costs 7 % of K
        rest = np.flatnonzero(~nz)
        nz[rest] = np.any(v[rest] != 0, axis=1)
        return None if nz.all() else np.flatnonzero(nz)

    def _points(self, groups: np.ndarray | None):
        if groups is None:
            return slice(None)
        return (groups[:, None] * self.group + np.arange(self.group)).ravel()

    def local_vector(self, s: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """(ngroups, 2k) group sums of w D^T s for point values s (n, c)."""
        if self._compiled is not None:
            return self._compiled.local_vector(self, s, groups)
        p = self._points(groups)
        ws = s[p] * self.points.weight[p, None]
        v = np.einsum("pcd,pc->pd", self.D_test[p], ws)
        return v.reshape(-1, self.group, v.shape[1]).sum(axis=1)

    #: the widths of :attr:`width_classes` are multiples of this
    WIDTH_STEP = 8

    @functools.cached_property
    def width_classes(self) -> list[tuple[np.ndarray, int]]:
        """Groups by the length of their row without padding, rounded up to a multiple
        of :attr:`WIDTH_STEP`: [(group ids, width)], so that the long-row products skip
        the padding (EFG rows of a graded mesh are half padding: 44 % of the entries of
        the indentation case are useful). Padding repeats a row's first node at its end;
        if any row is padded otherwise, all groups form one class of the full width.
        """
        nodes = self.dofs[:, 0::2]
        G, k = nodes.shape
        pad = np.zeros(nodes.shape, dtype=bool)
        pad[:, 1:] = nodes[:, 1:] == nodes[:, :1]
        length = k - pad.sum(axis=1)
        if not np.array_equal(pad, np.arange(k) >= np.maximum(length, 1)[:, None]):
            return [(np.arange(G), k)]
        width = np.minimum(-(-length // self.WIDTH_STEP) * self.WIDTH_STEP, k)
        return [(np.flatnonzero(width == w), int(w)) for w in np.unique(width)]

    def _direction_operators(self, groups: np.ndarray | None, width: int):
        """Compact operators per displacement direction a (u_r: a = 0, u_z: a = 1) of the
        given groups (None: all), their rows cut to the first ``width`` nodes.

        Column 2i + a of D acts on u_a of node i, and only some rows of D touch each
        direction (for F: rows RR, RZ, TT on u_r; ZR, ZZ on u_z), so
        :math:`K_{ab} = \\sum_p T_{a,p}^T (w C_p)_{[rows_a, rows_b]} G_{b,p}` with the
        non-zero rows only: half the work of the interleaved product. Returns
        ((rows_a, G_a (n, n_a, width)) for a = 0, 1) for the trial operator and
        ((rows_a, T_a (ngroups, width, group n_a)) ...) for the test operator, each T_a
        stacking the group's points along its last axis.
        """
        p = self._points(groups)
        trial, test = [], []
        for a in range(2):
            Da = self.D[p][:, :, a::2][:, :, :width]
            rows = np.flatnonzero(np.any(Da != 0, axis=(0, 2)))
            trial.append((rows, np.ascontiguousarray(Da[:, rows])))
            Ta = self.D_test[p][:, :, a::2][:, :, :width]
            rows_t = np.flatnonzero(np.any(Ta != 0, axis=(0, 2)))
            Tt = Ta[:, rows_t].reshape(-1, self.group, len(rows_t), width).transpose(0, 3, 1, 2)
            test.append((rows_t, np.ascontiguousarray(Tt).reshape(len(Tt), width, -1)))
        return trial, test

    @functools.cached_property
    def _split(self):
        """:meth:`_direction_operators` of all groups at the full row width."""
        return self._direction_operators(None, self.D.shape[2] // 2)

    @functools.cached_property
    def _class_split(self):
        """:meth:`_direction_operators` of each of the :attr:`width_classes`."""
        return [self._direction_operators(g, w) for g, w in self.width_classes]

    @staticmethod
    def _blocks(wC: np.ndarray, trial, test, out: np.ndarray) -> np.ndarray:
        """out[a, b] = sum over each group's points of T_a^T (wC)[rows_a, rows_b] G_b."""
        for b, (rows_b, Gb) in enumerate(trial):
            for a, (rows_a, Ta) in enumerate(test):
                if len(rows_a) == 0 or len(rows_b) == 0:
                    out[a, b] = 0.0
                    continue
                X = np.matmul(wC[:, rows_a[:, None], rows_b], Gb)    # (n, n_a, k)
                np.matmul(Ta, X.reshape(len(Ta), -1, X.shape[-1]), out=out[a, b])
        return out

    def local_blocks(self, C: np.ndarray, groups: np.ndarray | None = None,
                     out: np.ndarray | None = None, width_class: int | None = None
                     ) -> np.ndarray:
        """(2, 2, ngroups, k, k) group sums of w D^T C D, split by direction:
        ``out[a, b, g, i, j]`` couples u_a of node i to u_b of node j of group g's row.

        .. math:: K_{ab} = \\sum_{p \\in g} T_{a,p}^T\\, (w_p C_p)_{[rows_a, rows_b]}\\, G_{b,p}

        ``width_class`` i instead restricts to the groups of ``width_classes[i]`` and
        their rows to its width. ``out`` is an array of the result's shape to write into:
        EFG's are hundreds of MB, and a fresh one pays its page faults on every call.
        """
        if width_class is not None:
            groups, k = self.width_classes[width_class]
            trial, test = self._class_split[width_class]
            p = self._points(groups)
        else:
            k = self.D.shape[2] // 2
            trial, test = self._split
            p = self._points(groups)
            if groups is not None:
                trial = [(rows, Gb[p]) for rows, Gb in trial]
                test = [(rows, Ta[groups]) for rows, Ta in test]
        wC = C[p] * self.points.weight[p, None, None]
        ng = len(self.dofs) if groups is None else len(groups)
        out = np.empty((2, 2, ng, k, k)) if out is None else out
        return self._blocks(wC, trial, test, out)

    def local_matrix(self, C: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """(ngroups, 2k, 2k) group sums of w D^T C D for point matrices C (n, c, c),
        local DOFs interleaved as in ``dofs`` (one product over all rows: cheaper than
        :meth:`local_blocks` for short rows such as the FEM's k = 6)."""
        if self._compiled is not None:
            return self._compiled.local_matrix(self, C, groups)
        p = self._points(groups)
        D = self.D[p]
        n, c, m = D.shape
        WCD = np.matmul(C[p] * self.points.weight[p, None, None], D)  # (n, c, 2k)
        Dg = self.D_test[p].reshape(-1, self.group * c, m)  # stack the group's points
        return np.matmul(Dg.transpose(0, 2, 1), WCD.reshape(-1, self.group * c, m))


class Assembly:
    """Global vectors and matrices over several point operators, one fixed pattern.

    The pattern is built on the nodes: node I couples to node J when both lie in the
    row of one group (cell, facet); every coupled node pair gives the 2 x 2 DOF block
    (2I + a, 2J + b). The CSR positions of the four entries of each block are fixed
    arithmetic in the node pattern (row 2I + a of the DOF matrix holds, in column
    order, the pairs (2J, 2J + 1) of the deg(I) neighbours J of I):

    .. math:: \\mathrm{pos}(2I + a, 2J + b) = 4 p_I + 2 a\\, \\deg I + 2 r_{IJ} + b,

    with :math:`p_I` the node pattern's row pointer and :math:`r_{IJ}` the rank of J
    in row I. The node pattern (a quarter of the DOF pairs) is a sparse product; each
    local entry keeps its node pair (long rows, :meth:`PointOperator.local_blocks`) or
    its CSR position (short rows, :meth:`PointOperator.local_matrix`), so ``matrix`` is
    a few sparse products (or bincounts) per operator.

    Parameters
    ----------
    ndofs : number of global DOFs (2 per node).
    operators : name -> PointOperator; each contributes on its own DOF blocks.
    """

    def __init__(self, ndofs: int, operators: dict[str, PointOperator]):
        self.ndofs = ndofs
        self.operators = operators
        nn = (ndofs + 1) // 2
        # node pattern: I couples to J when both lie in one group's row, i.e. the
        # non-zeros of B^T B for the group-node incidence B (rows sorted by column)
        rows = {name: op.dofs[:, 0::2] // 2 for name, op in operators.items()}  # (G, k)
        pattern = sp.csr_matrix((nn, nn))
        for r in rows.values():
            B = sp.csr_matrix((np.ones(r.size), r.ravel(), np.arange(0, r.size + 1, r.shape[1])),
                              shape=(r.shape[0], nn))
            pattern = pattern + B.T @ B
        pattern.sort_indices()
        nptr, J = pattern.indptr, pattern.indices
        deg = np.diff(nptr)
        I = np.repeat(np.arange(nn), deg)
        # node-pair keys, ascending; int32 when they fit
        key_type = np.int32 if nn * nn < 2**31 else np.int64
        uniq = I.astype(key_type) * key_type(nn) + J.astype(key_type)
        inverse = {}  # node-pair index of every local pair (group, i, j) of each operator
        for name, r in rows.items():
            r = r.astype(key_type)
            inverse[name] = np.searchsorted(uniq, (r[:, :, None] * key_type(nn)
                                                   + r[:, None, :]).ravel())
        self.nnz = 4 * len(uniq)
        idx_type = np.int32 if self.nnz < 2**31 else np.int64
        base = (4 * nptr[I] + 2 * (np.arange(len(uniq)) - nptr[I])).astype(idx_type)
        second = base + (2 * deg[I]).astype(idx_type)
        pos = (base, base + 1, second, second + 1)   # blocks (a, b) = 00, 01, 10, 11
        indptr = np.empty(2 * nn + 1, dtype=np.int64)
        indptr[0:-1:2] = 4 * nptr[:-1]
        indptr[1::2] = 4 * nptr[:-1] + 2 * deg
        indptr[-1] = self.nnz
        self.indptr = indptr[: ndofs + 1]
        self.indices = np.empty(self.nnz, dtype=idx_type)
        for ab, p in enumerate(pos):
            self.indices[p] = 2 * J + ab % 2
        # where every local entry goes. Long rows (local_blocks, (a, b, group, i, j), per
        # width class): to its node pair, summed there for the four direction blocks at
        # once, then placed at the pairs' four CSR positions (a quarter of the index
        # memory and of the scatter's random writes). Short rows (local_matrix, (group,
        # i, a, j, b)): straight to the CSR position. Keys (name, class), class None for
        # all groups at full width. bincount wants intp indices, so small maps are
        # stored as intp (no conversion per call).
        total = sum(len(v) for v in inverse.values())
        map_type = np.intp if 4 * total <= 2**23 else idx_type
        self._pair_pos = pos
        self._targets: dict[tuple, tuple[np.ndarray, int]] = {}
        self._blocks: dict[str, bool] = {}
        for name, op in operators.items():
            G, m = op.dofs.shape
            node_pos = inverse[name].astype(map_type)
            self._blocks[name] = blocks = m // 2 >= self.BLOCKS_MIN_ROW
            if blocks:
                self._targets[name, None] = (node_pos, len(uniq))
                square = node_pos.reshape(G, m // 2, m // 2)
                for i, (groups, w) in enumerate(op.width_classes):
                    self._targets[name, i] = (square[groups, :w, :w].ravel(), len(uniq))
            else:
                node_pos = node_pos.reshape(G, m // 2, m // 2)
                where = np.empty((G, m // 2, 2, m // 2, 2), dtype=map_type)
                for ab, p in enumerate(pos):
                    where[:, :, ab // 2, :, ab % 2] = p[node_pos]
                self._targets[name, None] = (where.ravel(), self.nnz)
        self._scatter: dict[tuple, sp.csr_matrix | None] = {}
        self._buffers: dict[tuple, np.ndarray] = {}
        self._plans: dict[str, tuple | None] = {}
        self._scatter_plans: dict[str, tuple | None] = {}

    #: shortest row (nodes per group) assembled by direction blocks (measured: EFG rows
    #: of 30-60 nodes gain 1.3-1.8x, FEM rows of 6 lose 1.4x to the per-block overhead)
    BLOCKS_MIN_ROW = 12

    #: largest number of scatter targets kept as a sparse matrix (12 bytes each; its
    #: product gathers without write conflicts and beats bincount, whose writes miss
    #: cache: 29M local entries of the EFG indentation, 0.077 s against 0.092 s)
    SPARSE_SCATTER_MAX = 2**25

    def _long_row_plan(self, name: str):
        """For the compiled long-row kernel (None: numpy): each group's unpadded row
        length, where its local entries go, and the order in which two threads add the
        groups into the CSR data without conflicts (see :func:`_conflict_free_levels`):
        ``parts`` (the group ids) and ``bounds``. Where: the CSR position of each local
        entry (2I, 2J) (G, k, k) and each row's shift to (2I + 1, 2J) (G, k)."""
        if name not in self._plans:
            self._plans[name] = self._make_long_row_plan(name)
        return self._plans[name]

    def _make_long_row_plan(self, name: str):
        op = self.operators[name]
        if op._compiled is None:
            return None
        nodes, pad = _row_nodes(op)
        G, k = nodes.shape
        length = k - pad.sum(axis=1)
        if not np.array_equal(pad, np.arange(k) >= np.maximum(length, 1)[:, None]):
            return None  # padding inside a row
        parts, bounds = _conflict_free_levels(nodes, pad, _group_centres(op),
                                              length.astype(float) ** 2)
        node_pos = self._targets[name, None][0].reshape(G, k, k)
        base, second = self._pair_pos[0], self._pair_pos[2]
        first = base[node_pos]                                       # of (2I, 2J)
        shift = second[node_pos[:, :, 0]] - base[node_pos[:, :, 0]]  # to (2I + 1, 2J)
        return length.astype(np.intp), (first, shift), parts, bounds

    def _scatter_plan(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """For the compiled scatter of short rows: (parts, bounds) of
        :func:`_conflict_free_levels` with equal work per group, or None when no group
        can run in parallel (the serial scatter then). Measured, FEM tangent of 51k DOFs
        on two threads: 3.3 -> 2.0 ms."""
        if name not in self._scatter_plans:
            op = self.operators[name]
            nodes, pad = _row_nodes(op)
            parts, bounds = _conflict_free_levels(nodes, pad, _group_centres(op),
                                                  np.ones(len(nodes)))
            self._scatter_plans[name] = (parts, bounds) if bounds[-2] > 0 else None
        return self._scatter_plans[name]

    def _buffer(self, key: tuple) -> np.ndarray:
        """The reused output array of ``local_blocks`` for ``key`` = (name, width class)."""
        if key not in self._buffers:
            groups, w = self.operators[key[0]].width_classes[key[1]]
            self._buffers[key] = np.empty((2, 2, len(groups), w, w))
        return self._buffers[key]

    def _scatter_matrix(self, key: tuple) -> sp.csr_matrix | None:
        """S (targets, entries) with one 1 per column at the entry's target (node pair or
        CSR position), so that the sums are :math:`S v`; None when too large to keep."""
        if key not in self._scatter:
            target, size = self._targets[key]
            S = None
            if len(target) <= self.SPARSE_SCATTER_MAX:
                S = sp.csc_matrix((np.ones(len(target)), target, np.arange(len(target) + 1)),
                                  shape=(size, len(target))).tocsr()
            self._scatter[key] = S
        return self._scatter[key]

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

    def _add(self, data: np.ndarray, pairs: np.ndarray, key: tuple, values: np.ndarray,
             groups: np.ndarray | None = None) -> None:
        """Sum local values of ``key`` (of the given groups: None for all) into the CSR
        ``data`` (short rows) or the node-pair sums ``pairs`` (4, pairs) (long rows)."""
        blocks = self._blocks[key[0]]
        target, size = self._targets[key]
        S = self._scatter_matrix(key) if groups is None else None
        if groups is not None:
            target = target.reshape(len(self.operators[key[0]].dofs), -1)[groups].ravel()
        compiled = self.operators[key[0]]._compiled
        if compiled is not None and not blocks:
            plan = self._scatter_plan(key[0]) if groups is None else None
            if plan is None:
                compiled.scatter_add(values.reshape(-1), target, data)
            else:
                compiled.scatter_levels(values.reshape(-1), target, values[0].size, *plan,
                                        data)
            return
        for acc, v in zip(pairs if blocks else [data], values.reshape(4 if blocks else 1, -1)):
            acc += S @ v if S is not None else np.bincount(target, v, size)

    def matrix(self, contributions: dict[str, np.ndarray]) -> sp.csr_matrix:
        """Global CSR matrix :math:`\\sum_p w_p D_p^T C_p D_p` in the fixed pattern."""
        data = np.zeros(self.nnz)
        pairs = None  # node-pair sums of the numpy long-row path, made when needed
        for name, C in contributions.items():
            op, blocks = self.operators[name], self._blocks[name]
            groups = op.active_groups(C)
            if groups is not None and groups.size == 0:
                continue
            if not blocks:
                self._add(data, pairs, (name, None), op.local_matrix(C, groups), groups)
                continue
            plan = self._long_row_plan(name)
            if plan is not None:
                length, where, parts, bounds = plan  # where: see _make_long_row_plan
                if groups is not None:  # (contact: the groups touching an obstacle)
                    active = np.zeros(len(op.dofs), dtype=bool)
                    active[groups] = True
                    keep = active[parts]
                    parts = parts[keep]
                    bounds = np.r_[0, np.cumsum(keep)][bounds]
                # F's operator from its distinct rows, any other from D and D_test
                kernel, rows = ((op._compiled.long_rows_f, op.rows) if op.rows is not None
                                else (op._compiled.long_rows, (op.D, op.D_test)))
                kernel(*rows, op.points.weight, np.ascontiguousarray(C), op.group, length,
                       *where, parts, bounds, data)
                continue
            pairs = np.zeros((4, self.nnz // 4)) if pairs is None else pairs
            if groups is not None:
                self._add(data, pairs, (name, None), op.local_blocks(C, groups), groups)
            else:
                for i in range(len(op.width_classes)):
                    out = op.local_blocks(C, out=self._buffer((name, i)), width_class=i)
                    self._add(data, pairs, (name, i), out)
        if pairs is not None:
            for p, v in zip(self._pair_pos, pairs):
                data[p] += v
        K = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.ndofs,) * 2)
        K.has_sorted_indices = self._sorted  # known: spares pardiso's check a pass
        return K

    @functools.cached_property
    def _sorted(self) -> bool:
        """Whether the pattern's column indices ascend in every row."""
        return bool(sp.csr_matrix((np.ones(self.nnz), self.indices, self.indptr),
                                  shape=(self.ndofs,) * 2).has_sorted_indices)


def _row_nodes(op: PointOperator) -> tuple[np.ndarray, np.ndarray]:
    """(G, k) node ids of each group's row and where they are padding (a repeat of the
    row's first id)."""
    nodes = op.dofs[:, 0::2] // 2
    pad = np.zeros(nodes.shape, dtype=bool)
    pad[:, 1:] = nodes[:, 1:] == nodes[:, :1]
    return nodes, pad


def _group_centres(op: PointOperator) -> np.ndarray:
    """(G, 2) mean (R, Z) of each group's points."""
    G = len(op.dofs)
    return np.column_stack([op.points.R.reshape(G, -1).mean(axis=1),
                            op.points.Z.reshape(G, -1).mean(axis=1)])


def _conflict_free_levels(nodes: np.ndarray, pad: np.ndarray, centre: np.ndarray,
                          work: np.ndarray, counts: tuple[int, ...] = (4, 6, 8)
                          ) -> tuple[np.ndarray, np.ndarray]:
    """An order of the groups for two threads that never add into the same entries.

    The groups are cut into S stripes of equal work across one axis. Stripes of one
    parity share no node when a stripe is wider than a row's reach, so the even
    stripes run first, dealt alternately to the two threads, then the odd ones; the
    groups that do share a node with another stripe of their parity run last, on one
    thread. Of S in ``counts`` and both axes the split with the shortest two-thread
    time (by ``work``) is kept. By that count, on the EFG cases' tangents: 50-52 % of
    the one-thread time, against 59-73 % for recursive halving and 64-71 % for one cut
    with a serial interface (measured: the indentation's volume tangent 0.062 -> 0.049 s,
    the cone slice's 0.037 -> 0.023 s); graph colouring loses the cache locality of
    neighbouring groups (45 % slower on one thread).

    Parameters
    ----------
    nodes, pad : (G, k) node ids of the rows and where they are padding.
    centre : (G, 2) group centres; work : (G,) cost of each group.

    Returns
    -------
    parts : the group ids, level by level (half 0, half 1), then the rest, ascending
    within each; bounds : (2 levels + 2,) positions in ``parts``: level l's halves are
    ``parts[bounds[2l]:bounds[2l+1]]`` and ``parts[bounds[2l+1]:bounds[2l+2]]``, the
    rest ``parts[bounds[-2]:bounds[-1]]`` (two levels, even and odd stripes; empty
    when no split has a stripe free of clashes).
    """
    G, nn = len(nodes), int(nodes.max(initial=0)) + 1
    # slot of each group: 2 parity + thread in the levels, 4 for the serial rest
    best_time, best_slot = work.sum(), np.full(G, 4)
    for axis in (0, 1):
        x = centre[:, axis]
        order = np.argsort(x, kind="stable")
        cum = np.cumsum(work[order])
        for S in counts:
            if G < S:
                continue
            cuts = x[order][np.searchsorted(cum, cum[-1] * np.arange(1, S) / S)]
            stripe = np.searchsorted(cuts, x)
            used = np.zeros((S, nn), dtype=bool)
            for k in range(S):
                used[k, nodes[stripe == k][~pad[stripe == k]]] = True
            slot = 2 * (stripe % 2) + (stripe // 2) % 2
            for parity in (0, 1):  # a node in two stripes of one parity: serial
                clash = used[parity::2].sum(axis=0) > 1
                slot[(stripe % 2 == parity) & np.any(clash[nodes] & ~pad, axis=1)] = 4
            load = np.bincount(slot, work, minlength=5)
            time = max(load[0], load[1]) + max(load[2], load[3]) + load[4]
            if time < best_time:
                best_time, best_slot = time, slot
    parts = [np.flatnonzero(best_slot == j) for j in range(5)]
    bounds = np.r_[0, np.cumsum([len(p) for p in parts])]
    return np.concatenate(parts).astype(np.intp), bounds.astype(np.intp)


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

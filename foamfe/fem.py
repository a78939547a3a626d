"""The scikit-fem TRI6 discretization: fills the point-set contract for FEM.

This is the only module of the core that imports scikit-fem. Volume points use the
shared 7-point rule of :mod:`foamfe.quadrature` (so FEM and EFG integrate at the very
same points) and boundary points the shared 3-point Gauss rule on each named edge.
Shape functions are the quadratic Lagrange functions of ``ElementTriP2``; their values
and reference gradients come from scikit-fem's ``CellBasis`` and ``FacetBasis``.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from .discretization import Discretization
from .geometry import Mesh6
from .points import PointSet
from .quadrature import edge_points, line_rule, triangle_rule, volume_points

logger = logging.getLogger(__name__)

NLINE = 3  # Gauss points per boundary edge (exact to degree 5 along the edge)


def skfem_mesh(mesh: Mesh6):
    """The scikit-fem ``MeshTri`` of the vertices of a TRI6 mesh.

    Vertex order and cell vertex order are kept (``sort_t=False``; ``MeshTri1``
    sorts each cell's vertices by default, which would flip half the cells), so skfem
    vertex ``i`` is Mesh6 node ``i`` and local vertex ``j`` of cell ``c`` is
    ``mesh.cells[c, j]``; the local P2 order v0 v1 v2 m01 m12 m02 is then Mesh6's.
    """
    from skfem import MeshTri

    p = mesh.nodes[: mesh.nvertices].T
    t = mesh.cells[:, :3].T
    return MeshTri(np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(t),
                   sort_t=False)


def cell_basis(mesh: Mesh6, m=None):
    """``CellBasis(MeshTri, ElementTriP2)`` on the shared 7-point rule.

    skfem expects ``quadrature=(X, W)`` with ``X`` of shape (2, nq) in the reference
    triangle (0,0), (1,0), (0,1) and ``W`` summing to its area 1/2 — the convention
    of :func:`foamfe.quadrature.triangle_rule`, transposed.
    """
    from skfem import CellBasis, ElementTriP2

    m = skfem_mesh(mesh) if m is None else m
    xi, w = triangle_rule()
    return CellBasis(m, ElementTriP2(), quadrature=(xi.T.copy(), w))


def dof_permutation(basis, mesh: Mesh6) -> np.ndarray:
    """Mesh6 node id of every scalar skfem P2 DOF, ``perm[skfem_dof] = node``.

    Found by matching ``basis.doflocs`` against ``mesh.nodes`` (nearest neighbour,
    tolerance 1e-9 of the mesh extent) and checked to be a bijection.
    """
    X = basis.doflocs.T
    if len(X) != len(mesh.nodes):
        raise ValueError(f"skfem has {len(X)} P2 DOFs, the TRI6 mesh {len(mesh.nodes)} nodes")
    dist, perm = cKDTree(mesh.nodes).query(X)
    extent = np.ptp(mesh.nodes, axis=0).max()
    if dist.max() > 1e-9 * extent:
        raise ValueError("skfem P2 DOF locations do not coincide with the TRI6 nodes")
    if len(np.unique(perm)) != len(perm):
        raise ValueError("skfem P2 DOFs do not map one-to-one onto the TRI6 nodes")
    return perm


def _basis_arrays(basis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nelems, nq, 6) values and global gradients of the local P2 functions."""
    N = np.stack([np.asarray(b[0]) for b in basis.basis], axis=-1)
    g = np.stack([b[0].grad for b in basis.basis], axis=-1)  # (2, nelems, nq, 6)
    return N, g[0], g[1]


def _volume_set(mesh: Mesh6, basis, perm: np.ndarray) -> PointSet:
    """Volume points, 7 per cell, cell by cell: w_p = 2 pi R_p |det J| w_q."""
    N, dR, dZ = _basis_arrays(basis)
    nc, nq, nb = N.shape
    x = basis.mapping.F(basis.X)  # (2, nc, nq) global coordinates
    R, Z = x[0].ravel(), x[1].ravel()
    weight = (2 * np.pi * x[0] * basis.dx).ravel()
    nodes = np.repeat(perm[basis.element_dofs.T], nq, axis=0)  # (nc*nq, 6)

    Xref, wref, cref, _ = volume_points(mesh.nodes, mesh.cells)
    if not (np.allclose(np.column_stack([R, Z]), Xref, rtol=0, atol=1e-12 * _extent(mesh))
            and np.allclose(weight, wref, rtol=1e-12, atol=0)):
        raise RuntimeError("skfem quadrature points differ from foamfe.quadrature.volume_points")
    return PointSet(R=R, Z=Z, weight=weight, nodes=nodes, N=N.reshape(-1, nb),
                    dN_dR=dR.reshape(-1, nb), dN_dZ=dZ.reshape(-1, nb), cell=cref,
                    group=nq)


def _facet_ids(m, edges: np.ndarray) -> np.ndarray:
    """skfem facet index of each (start, end) vertex pair."""
    nv = m.p.shape[1]
    fkey = np.sort(m.facets, axis=0)
    fkey = fkey[0].astype(np.int64) * nv + fkey[1]
    order = np.argsort(fkey)
    a, b = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    pos = np.searchsorted(fkey, key, sorter=order)
    pos = np.clip(pos, 0, len(order) - 1)
    find = order[pos]
    if not np.array_equal(fkey[find], key):
        raise ValueError("a boundary edge is not an edge of the mesh")
    return find


def _edge_set(mesh: Mesh6, m, perm: np.ndarray, edges: np.ndarray) -> PointSet:
    """Boundary points of one named edge, in the order of ``edge_points``.

    .. math:: w_p = 2\\pi R_p\\, L_e\\, w_q,\\quad n = (t_Z, -t_R)/|t|
    """
    from skfem import ElementTriP2, FacetBasis

    X, weight, edge, _, normal = edge_points(mesh.nodes, edges, NLINE)
    ne = len(edges)
    find = _facet_ids(m, edges)
    s, w = line_rule(NLINE)
    fb = FacetBasis(m, ElementTriP2(), quadrature=(s[None, :].copy(), w), facets=find)
    if np.any(m.f2t[1, find] != -1):
        raise ValueError("a named edge is not on the boundary of the mesh")

    N, dR, dZ = _basis_arrays(fb)  # (ne, nq, 6), facet-local point order
    x = fb.mapping.G(fb.X, find=find)  # (2, ne, nq)
    # skfem traverses a facet from its own first vertex; reverse the (symmetric)
    # Gauss points of facets it traverses against our body-on-the-left direction.
    Xe = X.reshape(ne, NLINE, 2)
    fwd = np.hypot(*(x[:, :, 0] - Xe[:, 0].T)) <= np.hypot(*(x[:, :, 0] - Xe[:, -1].T))
    q = np.where(fwd[:, None], np.arange(NLINE), np.arange(NLINE)[::-1])
    r = np.arange(ne)[:, None]
    N, dR, dZ = N[r, q], dR[r, q], dZ[r, q]
    xg = np.stack([x[0][r, q], x[1][r, q]], axis=-1).reshape(-1, 2)
    if not np.allclose(xg, X, rtol=0, atol=1e-12 * _extent(mesh)):
        raise RuntimeError("skfem facet points differ from foamfe.quadrature.edge_points")

    cells = fb.tind  # the owning cell of each facet
    nodes = np.repeat(perm[fb.element_dofs.T], NLINE, axis=0)
    assert np.array_equal(np.sort(nodes[::NLINE], axis=1), np.sort(mesh.cells[cells], axis=1))
    nb = N.shape[-1]
    return PointSet(R=X[:, 0].copy(), Z=X[:, 1].copy(), weight=weight, nodes=nodes,
                    N=N.reshape(-1, nb), dN_dR=dR.reshape(-1, nb), dN_dZ=dZ.reshape(-1, nb),
                    cell=edge, group=NLINE, normal=normal)


def _extent(mesh: Mesh6) -> float:
    return float(np.ptp(mesh.nodes, axis=0).max())


def fem_discretization(mesh: Mesh6) -> Discretization:
    """The TRI6 finite-element discretization of a mesh.

    Fields at a point are ``u_h(x_p) = sum_i N_i(x_p) u_i`` with the six quadratic
    Lagrange functions of the cell that holds the point; nodal parameters are nodal
    displacements (``interpolating=True``).

    Parameters
    ----------
    mesh : TRI6 mesh with straight edges (mid-edge nodes at the midpoints).

    Returns
    -------
    Discretization
        ``volume``: 7 points per cell, cell by cell (``group=7``), weight
        ``2 pi R |det J| w_q``; ``boundary[name]``: 3 Gauss points per edge of each
        named edge in the order of :func:`foamfe.quadrature.edge_points`
        (``group=3``), ``nodes`` the owning cell's nodes, weight ``2 pi R L w_q``,
        outward normal.
    """
    m = skfem_mesh(mesh)
    basis = cell_basis(mesh, m)
    perm = dof_permutation(basis, mesh)
    volume = _volume_set(mesh, basis, perm)
    boundary = {name: _edge_set(mesh, m, perm, e) for name, e in mesh.edges.items()
                if len(e)}
    logger.info("FEM TRI6: %d cells, %d nodes, %d volume points", len(mesh.cells),
                len(mesh.nodes), volume.size)
    return Discretization(method="fem", mesh=mesh, volume=volume, boundary=boundary,
                          interpolating=True, node_values=None)

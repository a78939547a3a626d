"""Variationally consistent integration (VCI) of the EFG weak form on background cells.

Gauss quadrature of MLS shape functions on background cells does not integrate the
divergence identity exactly, so EFG fails the patch test (measured: 2e-3 to 6e-3 in u
on a 4 x 6 cylinder with the 7-point rule). Following Chen, Hillman & Rüter (2013), the
*test* function gradients are corrected so that, for every node I and every test
monomial q of the correction space, the quadrature satisfies the axisymmetric
integration constraints exactly:

.. math::

   \\sum_v w\\,[(\\tilde\\Phi_{I,R} + \\Phi_I/R)\\,q + \\Phi_I q_{,R}]
       = \\sum_b w\\, \\Phi_I\\, q\\, n_R, \\qquad
   \\sum_v w\\,[\\tilde\\Phi_{I,Z}\\, q + \\Phi_I q_{,Z}] = \\sum_b w\\, \\Phi_I\\, q\\, n_Z,

(v volume points, b boundary points, w = 2πR dA or 2πR ds), with
:math:`\\tilde\\nabla\\Phi_I = \\nabla\\Phi_I + \\sum_\\beta c_{I\\beta}\\, q_\\beta(x)` on the
support of I. ``order`` n uses the monomials q = ξ^a η^b, a + b <= n (order 0: q = 1,
the linear patch test; order 1: q in {1, ξ, η}, the quadratic patch test; order 2 adds
ξ², ξη, η²), with ξ, η the coordinates relative to x_I scaled by the support radius.
A correction space richer than the basis needs makes the quadrature error smaller for
smooth non-polynomial stresses (Lamé tube, quadratic basis: the L2 error of u drops
about tenfold from order 1 to order 2, tests/test_verify_efg.py). The trial
gradients stay the MLS ones, so F reproduces homogeneous deformations exactly
(Petrov-Galerkin). VCI makes the volume sums consistent with the boundary sums; it does
not make either accurate for non-polynomial fields, so the optimal Lamé rate needs finer
rules as well (``efg_discretization(cell_points=63, edge_points=12)``), above all on the
edges that carry a traction.

The volume sums and the corrections run compiled when numba is there
(:mod:`efg.vci_kernel`, switched by :mod:`foamfe.kernels`); the numpy code below is the
reference.
"""

from __future__ import annotations

import numpy as np

from foamfe.kernels import compiled_module
from foamfe.points import PointSet


def _exponents(order: int) -> list[tuple[int, int]]:
    """(a, b) of the test monomials :math:`\\xi^a \\eta^b`, a + b <= ``order``."""
    return [(d - b, b) for d in range(order + 1) for b in range(d + 1)]


def _entries(points: PointSet, nodes: np.ndarray, radii: np.ndarray, order: int):
    """Support entries (point, slot) of a point set, their node, the test monomials
    :math:`q = \\xi^a \\eta^b` (a + b <= ``order``) and their gradients, each (ne, nq)."""
    pid, slot = np.nonzero(points.N != 0)
    node = points.nodes[pid, slot]
    h = radii[node]
    xi = (points.R[pid] - nodes[node, 0]) / h
    eta = (points.Z[pid] - nodes[node, 1]) / h
    ex = _exponents(order)
    q = np.column_stack([xi**a * eta**b for a, b in ex])
    q_R = np.column_stack([a * xi**max(a - 1, 0) * eta**b / h for a, b in ex])
    q_Z = np.column_stack([b * xi**a * eta**max(b - 1, 0) / h for a, b in ex])
    return pid, slot, node, q, q_R, q_Z


def _node_sums(node: np.ndarray, values: np.ndarray, nnodes: int) -> np.ndarray:
    """(nnodes, ...) sums of per-entry values (ne, ...) over the entries of each node."""
    flat = values.reshape(len(node), -1)
    out = np.stack([np.bincount(node, flat[:, j], nnodes) for j in range(flat.shape[1])], 1)
    return out.reshape((nnodes,) + values.shape[1:])


def vci_test_gradients(volume: PointSet, boundary: list[PointSet], nodes: np.ndarray,
                       radii: np.ndarray, order: int) -> PointSet:
    """The volume point set with VCI-corrected test gradients (module docstring).

    Parameters
    ----------
    volume : volume points with the MLS shape functions.
    boundary : point sets covering the whole boundary (all edges).
    nodes : (nn, 2) node coordinates; radii : (nn,) support radii.
    order : degree n >= 0 of the correction monomials (0 constant, 1 linear, 2 quadratic).
    """
    nn = len(nodes)
    compiled = compiled_module("efg.vci_kernel")
    ea, eb = (np.array(e, dtype=np.int64) for e in zip(*_exponents(order)))
    nq = len(ea)
    if compiled is not None:
        M, res_R, res_Z = np.zeros((nn, nq, nq)), np.zeros((nn, nq)), np.zeros((nn, nq))
        compiled.volume_sums(volume.R, volume.Z, volume.weight, volume.nodes, volume.N,
                             volume.dN_dR, volume.dN_dZ, nodes, radii, ea, eb, M, res_R,
                             res_Z)
    else:
        pid, slot, node, q, q_R, q_Z = _entries(volume, nodes, radii, order)
        w = volume.weight[pid]
        N = volume.N[pid, slot]
        M = _node_sums(node, w[:, None, None] * q[:, :, None] * q[:, None, :], nn)
        res_R = -_node_sums(node, w[:, None] * ((volume.dN_dR[pid, slot] + N / volume.R[pid])
                                                 [:, None] * q + N[:, None] * q_R), nn)
        res_Z = -_node_sums(node, w[:, None] * (volume.dN_dZ[pid, slot][:, None] * q
                                                 + N[:, None] * q_Z), nn)
    for b in boundary:
        bp, bs, bn, bq, _, _ = _entries(b, nodes, radii, order)
        wb = (b.weight[bp] * b.N[bp, bs])[:, None] * bq
        res_R += _node_sums(bn, wb * b.normal[bp, :1], nn)
        res_Z += _node_sums(bn, wb * b.normal[bp, 1:], nn)
    # nodes whose support holds no volume point keep their gradients (M = 0)
    ok = np.abs(np.linalg.det(M)) > 0
    c_R, c_Z = np.zeros_like(res_R), np.zeros_like(res_Z)
    c_R[ok] = np.linalg.solve(M[ok], res_R[ok][..., None])[..., 0]
    c_Z[ok] = np.linalg.solve(M[ok], res_Z[ok][..., None])[..., 0]
    dR_test, dZ_test = volume.dN_dR.copy(), volume.dN_dZ.copy()
    if compiled is not None:
        compiled.corrected_gradients(volume.R, volume.Z, volume.nodes, volume.N, nodes, radii,
                                     ea, eb, c_R, c_Z, dR_test, dZ_test)
    else:
        dR_test[pid, slot] += np.einsum("eq,eq->e", q, c_R[node])
        dZ_test[pid, slot] += np.einsum("eq,eq->e", q, c_Z[node])
    return PointSet(volume.R, volume.Z, volume.weight, volume.nodes, volume.N, volume.dN_dR,
                    volume.dN_dZ, volume.cell, volume.group, volume.normal, dR_test, dZ_test)

"""Nodal supports and the neighbour search (scipy KDTree).

A *group* is a set of consecutive integration points that share one row of node ids:
the 7 points of a background cell, the 3 Gauss points of a boundary edge, or a single
point. A node belongs to a group's row when its support covers at least one point of
the group (the union of the points' neighbour sets).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import KDTree

from foamfe.kernels import compiled_module


def support_radii(nodes: np.ndarray, cells: np.ndarray, factor: float) -> np.ndarray:
    """Support radius of every node.

    .. math:: r_I = s \\cdot \\max_{i \\in \\mathcal{N}(I)} \\| x_I - x_i \\|

    where :math:`\\mathcal{N}(I)` are the nodes of the cells that contain node I and
    s is the influence (support) factor.

    Parameters
    ----------
    nodes : (nn, 2) node coordinates.
    cells : (nc, nen) node ids of the cells (any number of nodes per cell).
    factor : the support factor s > 0.

    Returns
    -------
    (nn,) support radii r_I (0 for nodes in no cell).
    """
    x = nodes[cells]  # (nc, nen, 2)
    dR = x[:, :, None, 0] - x[:, None, :, 0]
    dZ = x[:, :, None, 1] - x[:, None, :, 1]
    d2 = (dR * dR + dZ * dZ).max(axis=2).ravel()  # (nc*nen,) per cell and node
    # maximum over the cells of each node: sort by node id, reduce each run
    ids = cells.ravel()
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    rho2 = np.zeros(len(nodes))
    rho2[ids[starts]] = np.maximum.reduceat(d2[order], starts)
    return factor * np.sqrt(rho2)


def group_rows(points: np.ndarray, group: int, nodes: np.ndarray, radii: np.ndarray,
               search: NodeSearch | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Node ids whose supports cover at least one point of each group.

    A node I is a neighbour of point x when :math:`\\|x - x_I\\| < r_I` (the weight
    vanishes at the support boundary). Candidates come from KDTree queries of the
    group centres against the nodes (:class:`NodeSearch`) with the filter
    :math:`\\|c - x_I\\| < r_I + \\rho` (:math:`\\rho` the centre-to-point radius of a
    group), then the exact test on every point.

    Parameters
    ----------
    points : (G*group, 2) integration points, group by group.
    group : points per group.
    nodes : (nn, 2) node coordinates; radii : (nn,) support radii.
    search : the :class:`NodeSearch` of these nodes and radii to reuse (built when
        None and needed: with numba the compiled :mod:`efg.support_kernel` searches
        node by node instead).

    Returns
    -------
    rows : (G, k) node ids, ascending within a row, padded with the row's first id
        (0 for a row without neighbours); k is the largest neighbour count.
    valid : (G, k) True where ``rows`` holds a genuine neighbour.
    """
    xg = points.reshape(-1, group, 2)
    G, nn = len(xg), len(nodes)
    centre = xg.mean(axis=1)
    rho = np.linalg.norm(xg - centre[:, None], axis=-1).max(axis=1)  # (G,)
    compiled = compiled_module("efg.support_kernel")
    if compiled is not None:
        return compiled.group_rows(xg, centre, rho, nodes, radii)
    search = NodeSearch(nodes, radii) if search is None else search
    gid, nid, dist = search.candidates(centre, rho)
    # exact test where the group's disc straddles the support boundary (the margins
    # leave every tie to it, as in the compiled search); one point slot at a time so
    # that every gather is one-dimensional
    ri = radii[nid]
    keep = dist < (ri - rho[gid]) * (1.0 - 1e-12)
    band = np.flatnonzero(~keep)
    gb, r2 = gid[band], ri[band] ** 2
    nR, nZ = nodes[nid[band], 0], nodes[nid[band], 1]
    XR, XZ = np.ascontiguousarray(xg[..., 0].T), np.ascontiguousarray(xg[..., 1].T)
    hit = np.zeros(len(band), dtype=bool)
    for j in range(group):
        a = XR[j][gb]
        a -= nR
        a *= a
        b = XZ[j][gb]
        b -= nZ
        b *= b
        a += b
        hit |= a < r2
    keep[band] = hit
    key = np.sort(gid[keep] * nn + nid[keep])  # by group, then node id
    gid, nid = key // nn, key % nn

    n_per = np.bincount(gid, minlength=G)
    k = max(int(n_per.max(initial=0)), 1)
    start = np.concatenate([[0], np.cumsum(n_per)[:-1]])
    pos = np.arange(len(gid)) - start[gid]
    valid = np.zeros((G, k), dtype=bool)
    valid[gid, pos] = True
    rows = np.zeros((G, k), dtype=np.intp)
    rows[gid, pos] = nid
    rows = np.where(valid, rows, rows[:, :1])
    return rows, valid


class NodeSearch:
    """KD-trees of the nodes, one per class of similar support radius.

    A tree-tree query with one scalar radius runs at C speed without Python lists,
    but must use the largest radius of its nodes; grouping the nodes into classes whose
    radii differ by at most ``ratio`` keeps the candidate discs tight on graded meshes
    and on meshes whose vertex and mid-edge supports differ (a uniform TRI6 mesh has
    four radii between 0.5 and 1 times the largest; the classes cut the candidates by
    a third).

    Parameters
    ----------
    nodes : (nn, 2) node coordinates; radii : (nn,) support radii (nodes with
        r_I = 0 support nothing and are left out).
    ratio : largest radius ratio within a class.
    """

    def __init__(self, nodes: np.ndarray, radii: np.ndarray, ratio: float = 1.3):
        self.nodes, self.radii, self.ratio = nodes, radii, ratio

    @functools.cached_property
    def classes(self) -> list[tuple[np.ndarray, KDTree, float]]:
        """(node ids, their tree, their largest radius) per class; built on the first
        query (the compiled search does not need them)."""
        ids = np.flatnonzero(self.radii > 0)
        r = self.radii[ids]
        cls = np.floor(np.log(r / r.min()) / np.log(self.ratio) + 1e-9)
        members = (ids[cls == c] for c in np.unique(cls))
        return [(sel, KDTree(self.nodes[sel]), float(self.radii[sel].max())) for sel in members]

    def candidates(self, centre: np.ndarray, rho: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs (group, node) with :math:`d = \\|c_g - x_I\\| < r_I + \\rho_g` (up to a
        relative 1e-12 more), and d.

        Parameters
        ----------
        centre : (G, 2) group centres; rho : (G,) group radii.
        """
        tree = KDTree(centre)
        reach = float(rho.max(initial=0.0))
        parts = []
        for sel, node_tree, rmax in self.classes:
            pairs = tree.sparse_distance_matrix(node_tree, rmax + reach, output_type="ndarray")
            gid, nid, dist = pairs["i"].astype(np.intp), sel[pairs["j"]], pairs["v"]
            near = dist < (self.radii[nid] + rho[gid]) * (1.0 + 1e-12)
            parts.append((gid[near], nid[near], dist[near]))
        return tuple(np.concatenate(x) for x in zip(*parts))

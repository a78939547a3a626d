"""Compiled (numba, optional) neighbour search: :func:`efg.support.group_rows` node by node.

The numpy reference queries KD-trees from the group centres, which on a graded mesh
must use the largest radius of a class of nodes. Here every node I visits the buckets of
group centres within its own reach :math:`r_I + \\rho_{max}`, keeps the groups with
:math:`\\|c_g - x_I\\| < r_I + \\rho_g` and applies the exact test
:math:`\\min_q \\|x_q - x_I\\| < r_I` to them, in parallel over the nodes; a counting
sort then makes the rows group by group with ascending node ids. Same rows and flags as
the numpy path. Switched by :mod:`foamfe.kernels`; importing this module imports numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True, error_model="numpy")
def _covered(I, xg, centre, rho, nodes, radii, order, bstart, origin, h, shape, reach,
             out, base, write):
    """Number of groups whose points node I covers; their ids go to ``out[base:]``
    when ``write``."""
    r = radii[I]
    if r <= 0.0:
        return 0
    xI, zI = nodes[I, 0], nodes[I, 1]
    R = r + reach
    i0 = max(int(np.floor((xI - R - origin[0]) / h)), 0)
    i1 = min(int(np.floor((xI + R - origin[0]) / h)), shape[0] - 1)
    j0 = max(int(np.floor((zI - R - origin[1]) / h)), 0)
    j1 = min(int(np.floor((zI + R - origin[1]) / h)), shape[1] - 1)
    r2 = r * r
    n = 0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            b = i * shape[1] + j
            for s in range(bstart[b], bstart[b + 1]):
                g = order[s]
                dR, dZ = centre[g, 0] - xI, centre[g, 1] - zI
                lim = (r + rho[g]) * (1.0 + 1e-12)  # a disc test, never tighter than exact
                if dR * dR + dZ * dZ >= lim * lim:
                    continue
                for q in range(xg.shape[1]):
                    a, c = xg[g, q, 0] - xI, xg[g, q, 1] - zI
                    if a * a + c * c < r2:
                        if write:
                            out[base + n] = g
                        n += 1
                        break
    return n


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _pairs(xg, centre, rho, nodes, radii, order, bstart, origin, h, shape, reach):
    """(offsets, groups): the groups node I covers are groups[offsets[I]:offsets[I+1]]."""
    nn = nodes.shape[0]
    counts = np.zeros(nn, dtype=np.intp)
    none = np.empty(0, dtype=np.intp)
    for I in prange(nn):
        counts[I] = _covered(I, xg, centre, rho, nodes, radii, order, bstart, origin, h,
                             shape, reach, none, 0, False)
    offsets = np.zeros(nn + 1, dtype=np.intp)
    offsets[1:] = np.cumsum(counts)
    groups = np.empty(offsets[nn], dtype=np.intp)
    for I in prange(nn):
        _covered(I, xg, centre, rho, nodes, radii, order, bstart, origin, h, shape, reach,
                 groups, offsets[I], True)
    return offsets, groups


@njit(cache=True, nogil=True, error_model="numpy")
def _rows(offsets, groups, G):
    """Rows (G, k) of ascending node ids padded with the first, and their flags."""
    per = np.zeros(G, dtype=np.intp)
    for p in range(groups.shape[0]):
        per[groups[p]] += 1
    k = max(per.max() if G else 0, 1)
    rows = np.zeros((G, k), dtype=np.intp)
    valid = np.zeros((G, k), dtype=np.bool_)
    fill = np.zeros(G, dtype=np.intp)
    for I in range(offsets.shape[0] - 1):  # ascending I: ascending ids within a row
        for p in range(offsets[I], offsets[I + 1]):
            g = groups[p]
            rows[g, fill[g]] = I
            valid[g, fill[g]] = True
            fill[g] += 1
    for g in range(G):
        for c in range(fill[g], k):
            rows[g, c] = rows[g, 0]
    return rows, valid


def group_rows(xg: np.ndarray, centre: np.ndarray, rho: np.ndarray, nodes: np.ndarray,
               radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`efg.support.group_rows` from the groups' points (G, g, 2), centres and
    radii."""
    G = len(xg)
    active = radii > 0
    # buckets about half a typical support across (a few dozen per node), but no more
    # buckets than about four per group (strongly graded meshes)
    origin = centre.min(axis=0) if G else np.zeros(2)
    extent = centre.max(axis=0) - origin if G else np.zeros(2)
    h = max(0.5 * float(np.median(radii[active])) if active.any() else 1.0, 1e-300)
    while (extent[0] / h + 1.0) * (extent[1] / h + 1.0) > 4.0 * G + 16.0:
        h *= 2.0
    ij = np.floor((centre - origin) / h).astype(np.intp)
    shape = ij.max(axis=0) + 1 if G else np.ones(2, dtype=np.intp)
    bucket = ij[:, 0] * shape[1] + ij[:, 1]
    order = np.argsort(bucket, kind="stable")
    bstart = np.zeros(shape[0] * shape[1] + 1, dtype=np.intp)
    np.cumsum(np.bincount(bucket, minlength=shape[0] * shape[1]), out=bstart[1:])
    offsets, groups = _pairs(np.ascontiguousarray(xg, dtype=float), centre, rho,
                             np.ascontiguousarray(nodes, dtype=float),
                             np.ascontiguousarray(radii, dtype=float), order, bstart,
                             origin.astype(float), h, shape.astype(np.intp),
                             float(rho.max(initial=0.0)))
    return _rows(offsets, groups, G)

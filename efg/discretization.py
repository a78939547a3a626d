"""The EFG discretization on the nodes and background cells of a TRI6 mesh.

Nodes: exactly the mesh nodes (vertices and mid-edge nodes), two DOFs each, as in FEM.
Integration: the FEM's 7-point rule on the same triangles and the 3-point Gauss rule on
the named boundary edges by default; both can be refined (``cell_points`` = 7 s^2: the
7-point rule on s^2 sub-triangles of each cell; ``edge_points``: Gauss points per edge),
which the MLS functions, not polynomials on the cells, need for optimal convergence
(tests/test_verify_efg.py). Shape functions are computed once (Total Lagrangian).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from foamfe.discretization import Discretization
from foamfe.geometry import Mesh6
from foamfe.points import PointSet
from foamfe.quadrature import edge_points as edge_rule
from foamfe.quadrature import volume_points

from .mls import BASES, exponents, mls_shape
from .support import NodeSearch, group_rows, support_radii
from .vci import vci_test_gradients
from .weights import weight_function

log = logging.getLogger(__name__)

#: target number of (point, neighbour) entries per batch: big enough to amortise numpy
#: call overhead, small enough to stay in cache
CHUNK_ENTRIES = 60_000

#: default VCI correction degree per basis: the least that passes the basis' patch test.
#: One order more is opt-in (``vci_order``): it restores the linear basis' optimal Lamé L2
#: rate (order 0: rates 0.99, 0.85; order 1: 1.91, 2.01 on 8 x 2 ... 32 x 8) and cuts the
#: quadratic basis' Lamé L2 error about tenfold (16 x 4: 2.7e-4 -> 2.5e-5), but with it
#: the coarse Hertz contact case stalls in Newton (linear order 1 at t = 0.016, quadratic
#: order 2 likewise; tests/test_verify_efg.py), so the defaults stay robust
VCI_ORDER = {"linear": 0, "quadratic": 1}


def cell_subdivisions(cell_points: int) -> int:
    """s for ``cell_points`` = 7 s^2 (the 7-point rule on s^2 sub-triangles per cell)."""
    s = int(round(np.sqrt(cell_points / 7)))
    if s < 1 or 7 * s * s != cell_points:
        raise ValueError(f"EFG points per cell must be 7 s^2 (7, 28, 63, 112, ...), got "
                         f"{cell_points!r}")
    return s


class EFGStabilityError(ValueError):
    """An integration point has too few neighbours or an ill-conditioned moment matrix."""


@dataclass
class PointInfo:
    """Stability data of one point set: per point neighbour count and cond(A)."""

    count: np.ndarray
    cond: np.ndarray
    width: int  # padded row width k


@dataclass
class EFGInfo:
    """What the set-up found, for the stability and cost studies.

    Attributes
    ----------
    basis, weight, support_factor, max_condition : the settings used.
    radii : (nn,) support radii r_I.
    volume : PointInfo of the volume points.
    boundary : edge name -> PointInfo.
    nodes : PointInfo of the evaluation at the nodes (node_values).
    """

    basis: str
    weight: str
    support_factor: float
    max_condition: float
    radii: np.ndarray
    volume: PointInfo
    boundary: dict[str, PointInfo] = field(default_factory=dict)
    nodes: PointInfo | None = None


def _shape_rows(points: np.ndarray, group: int, nodes: np.ndarray, radii: np.ndarray,
                degree: int, weight, search: NodeSearch | None = None) -> dict:
    """Rows, shape functions, counts and cond(A) of all points (see ``mls_shape``).

    Returns a dict with ``rows`` (n, k) (one row per point, repeated within a group),
    ``N``, ``dN_dR``, ``dN_dZ`` (n, k), ``count``, ``cond`` (n,) and ``valid`` (G, k).
    """
    rows, valid = group_rows(points, group, nodes, radii, search)
    G, k = rows.shape
    n = G * group
    N, dR, dZ = (np.empty((n, k)) for _ in range(3))
    count, cond = np.empty(n, dtype=np.intp), np.empty(n)
    xg = points.reshape(G, group, 2)
    step = max(1, CHUNK_ENTRIES // (group * k))
    for a in range(0, G, step):
        b = min(a + step, G)
        sl = slice(a * group, b * group)
        sv = mls_shape(xg[a:b], nodes[rows[a:b]], radii[rows[a:b]], valid[a:b],
                       degree, weight,
                       out=tuple(x[sl].reshape(b - a, group, k) for x in (N, dR, dZ)))
        count[sl], cond[sl] = sv.count.ravel(), sv.cond.ravel()
    rows = rows if group == 1 else np.repeat(rows, group, axis=0)
    return {"rows": rows, "N": N, "dN_dR": dR, "dN_dZ": dZ, "count": count, "cond": cond,
            "valid": valid}


def _node_values(nodes: np.ndarray, radii: np.ndarray, degree: int, weight,
                 search: NodeSearch, group: int = 4):
    """Sparse :math:`\\Phi_J(x_I)`: the MLS evaluated at the node positions.

    Nodes are evaluated ``group`` at a time (consecutive nodes along Z within strips
    about one cell wide across R) so that the neighbour search and the per-row work
    are shared, as for the cells; each batch uses its own row width.

    Returns
    -------
    node_values : (nn, nn) CSR matrix; count, cond : (nn,) per node; width : the
    largest row width used.
    """
    nn = len(nodes)
    # strips about one cell wide, each padded to a multiple of ``group`` by repeating its
    # last node, so that a group never spans two strips and stays as compact as a cell
    strip = np.floor(nodes[:, 0] / (np.median(radii[radii > 0]) / 1.5)).astype(np.intp)
    order = np.lexsort((nodes[:, 1], strip))
    _, start, cnt = np.unique(strip[order], return_index=True, return_counts=True)
    padded = -(-cnt // group) * group
    dest = np.repeat(np.cumsum(padded) - padded - start, cnt) + np.arange(nn)
    slot = np.full(padded.sum(), -1, dtype=np.intp)
    slot[dest] = np.arange(nn)
    real = slot >= 0
    slot = slot[np.maximum.accumulate(np.where(real, np.arange(len(slot)), 0))]
    idx = order[slot]  # node evaluated at each slot
    G = len(idx) // group
    pts = nodes[idx].reshape(G, group, 2)
    rows, valid = group_rows(pts.reshape(-1, 2), group, nodes, radii, search)
    n_per = valid.sum(axis=1)
    count, cond = np.empty(G * group, dtype=np.intp), np.empty(G * group)
    data, cols, owner = [], [], []
    step = max(1, CHUNK_ENTRIES // (group * rows.shape[1]))
    for a in range(0, G, step):
        b = min(a + step, G)
        k = int(n_per[a:b].max())
        r = rows[a:b, :k]
        sv = mls_shape(pts[a:b], nodes[r], radii[r], valid[a:b, :k], degree, weight,
                       gradients=False)
        count[a * group:b * group], cond[a * group:b * group] = (sv.count.ravel(),
                                                                 sv.cond.ravel())
        nz = sv.N != 0
        nz &= real[a * group:b * group].reshape(b - a, group, 1)
        g_, p_, c_ = np.nonzero(nz)
        data.append(sv.N[nz])
        cols.append(r[g_, c_])
        owner.append(idx[(a + g_) * group + p_])
    node_values = sp.csr_matrix((np.concatenate(data), (np.concatenate(owner),
                                                        np.concatenate(cols))),
                                shape=(nn, nn))
    out_count, out_cond = np.empty(nn, dtype=np.intp), np.empty(nn)
    out_count[idx[real]], out_cond[idx[real]] = count[real], cond[real]
    return node_values, out_count, out_cond, int(n_per.max())


def _required_factor(x: np.ndarray, nodes: np.ndarray, rho: np.ndarray, factor: float,
                     degree: int, weight, max_condition: float) -> float | None:
    """Smallest support factor (steps of 0.05 above ``factor``, up to 4) that makes
    point x stable; None if there is none. All candidate factors in one batch."""
    grid = np.arange(np.floor(factor / 0.05 + 1e-9) * 0.05 + 0.05, 4.0001, 0.05)
    t = np.hypot(*(nodes - x).T) / np.where(rho > 0, rho, np.inf)
    near = np.flatnonzero(t < grid[-1])
    if len(near) == 0:
        return None
    G = len(grid)
    sv = mls_shape(np.broadcast_to(x, (G, 1, 2)), np.broadcast_to(nodes[near], (G,) + (len(near), 2)),
                   grid[:, None] * rho[near], np.ones((G, len(near)), bool), degree, weight)
    good = (sv.count[:, 0] >= len(exponents(degree))) & (sv.cond[:, 0] <= max_condition)
    return float(grid[np.argmax(good)]) if good.any() else None


def _stability_error(failures: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
                     nodes: np.ndarray, radii: np.ndarray, factor: float, basis: str,
                     weight, max_condition: float) -> EFGStabilityError:
    """The EFGStabilityError of the failing point sets ``failures`` (label, points,
    count, cond): it names the worst point of the first set, how many fail in each, and
    the fix.

    The suggested support factor is the largest of those that the worst points of every
    failing set need (the fewest neighbours, the worst conditioned, and up to 40 more
    failing points per set), so that it is enough for all of them.
    """
    degree = BASES[basis]
    m = len(exponents(degree))
    rho = radii / factor
    needs, counts, worst = [], [], []
    for label, points, count, cond in failures:
        idx = np.flatnonzero((count < m) | ~(cond <= max_condition))
        worst.append(int(idx[np.lexsort((-cond[idx], count[idx]))[0]]))  # fewest first
        counts.append(f"{len(idx)} of {len(count)} {label} points")
        sample = np.unique(np.concatenate([[worst[-1], idx[np.argmax(cond[idx])]],
                                           idx[:: max(1, len(idx) // 40)]]))
        needs += [_required_factor(points[i], nodes, rho, factor, degree, weight,
                                   max_condition) for i in sample]
    label, points, count, cond = failures[0]   # the message names the first set's worst
    p = worst[0]
    R, Z = points[p]
    if count[p] < m:
        why = f"it sees {count[p]} node(s), the {basis} basis needs at least {m}"
    else:
        why = (f"its {count[p]} nodes give an ill-conditioned moment matrix (nodes on a "
               f"line or conic)")
    if any(s is None for s in needs):
        fix = (f"no support_factor up to 4 gives cond(A) <= {max_condition:.3g} here: "
               f"change the mesh near this point (from Python, efg_discretization's "
               f"max_condition may be raised; it is not a case key)")
    else:
        fix = f"raise support_factor to at least {max(needs):.2f}"
    if basis == "quadratic":
        fix += ", or use basis='linear' (needs only 3 neighbours)"
    return EFGStabilityError(
        f"EFG unstable at {label} point {p} (R, Z) = ({R:.6g}, {Z:.6g}): {why}; "
        f"cond(A) = {cond[p]:.3g} (max_condition {max_condition:.3g}). "
        f"{', '.join(counts)} fail with support_factor {factor:g}. Fix: {fix}. "
        f"(Any support_factor > 1 puts every point inside the supports of all nodes of "
        f"its cell, so A is never singular.)")


def efg_discretization(mesh: Mesh6, basis: str = "quadratic", support_factor: float = 1.5,
                       weight: str = "quartic", max_condition: float = 1e12,
                       return_info: bool = False, integration: str = "gauss",
                       vci_order: int | None = None, cell_points: int = 7,
                       edge_points: int = 3) -> Discretization | tuple[Discretization, EFGInfo]:
    """Element-Free Galerkin discretization on the nodes and cells of a TRI6 mesh.

    Parameters
    ----------
    mesh : the TRI6 mesh; its nodes are the EFG nodes, its cells the background cells.
    basis : "linear" (m = 3) or "quadratic" (m = 6) MLS basis.
    support_factor : s in :math:`r_I = s \\max_{i \\in \\mathcal N(I)} \\|x_I - x_i\\|`.
    weight : "quartic" (default) or "cubic" spline.
    max_condition : largest accepted 1-norm condition number of the scaled A(x).
    return_info : also return an :class:`EFGInfo` with counts and condition numbers.
    integration : "gauss" (plain 7-point rule, SPEC.md's; the default here) or "vci"
        (the same points with variationally consistent test gradients, :mod:`efg.vci`:
        passes the patch test; the case files' default, ``[efg] integration``).
    vci_order : degree of the VCI correction monomials; default :data:`VCI_ORDER` of
        the basis.
    cell_points : volume points per background cell, 7 s^2: the 7-point rule on each of
        s^2 sub-triangles (the rows stay one per cell).
    edge_points : Gauss points per boundary edge (loads, constraints, contact and the
        VCI boundary terms).

    Returns
    -------
    Discretization (method "efg", not interpolating, node_values = Φ_J(x_I)), and the
    EFGInfo when ``return_info``.

    Raises
    ------
    EFGStabilityError
        When a volume, boundary or nodal evaluation point has fewer than m neighbours
        or cond(A) > max_condition; the message names the point and the fix.
    """
    if integration not in ("gauss", "vci"):
        raise ValueError(f"EFG integration {integration!r} is not known; use 'gauss' or 'vci'")
    if basis not in BASES:
        raise ValueError(f"EFG basis {basis!r} is not known; use one of {tuple(BASES)}")
    if not support_factor > 0:
        raise ValueError(f"EFG support_factor must be > 0, got {support_factor!r}")
    wfun = weight_function(weight)
    degree = BASES[basis]
    nodes = np.asarray(mesh.nodes, dtype=float)
    radii = support_radii(nodes, mesh.cells, support_factor)

    search = NodeSearch(nodes, radii)
    m = len(exponents(degree))
    failures = []   # every point set is checked before the error names the fix for all

    def check(label, points, out):
        if np.any((out["count"] < m) | ~(out["cond"] <= max_condition)):
            failures.append((label, points, out["count"], out["cond"]))

    X, wq, cell, _ = volume_points(nodes, mesh.cells, cell_subdivisions(cell_points))
    out = _shape_rows(X, cell_points, nodes, radii, degree, wfun, search)
    check("volume", X, out)
    volume = PointSet(X[:, 0].copy(), X[:, 1].copy(), wq, out["rows"], out["N"],
                      out["dN_dR"], out["dN_dZ"], cell, group=cell_points)
    vinfo = PointInfo(out["count"], out["cond"], out["rows"].shape[1])

    # all boundary edges in one batch, then split: each edge keeps its own row width
    names = list(mesh.edges)
    ne = int(edge_points)
    sets = [edge_rule(nodes, mesh.edges[name], ne) for name in names]
    boundary, binfo = {}, {}
    if names:
        out = _shape_rows(np.vstack([e[0] for e in sets]), ne, nodes, radii, degree, wfun,
                          search)
        start = 0
        for name, (Xe, we, edge, _, normal) in zip(names, sets):
            sl = slice(start, start + len(Xe))
            start += len(Xe)
            k = int(out["valid"][sl.start // ne: sl.stop // ne].sum(axis=1).max())
            part = {key: out[key][sl] for key in ("count", "cond")}
            part.update({key: np.ascontiguousarray(out[key][sl, :k])
                         for key in ("rows", "N", "dN_dR", "dN_dZ")})
            check(f"boundary '{name}'", Xe, part)
            boundary[name] = PointSet(Xe[:, 0].copy(), Xe[:, 1].copy(), we, part["rows"],
                                      part["N"], part["dN_dR"], part["dN_dZ"], edge,
                                      group=ne, normal=normal)
            binfo[name] = PointInfo(part["count"], part["cond"], k)

    node_values, count, cond, width = _node_values(nodes, radii, degree, wfun, search)
    check("nodal", nodes, {"count": count, "cond": cond})
    if failures:
        raise _stability_error(failures, nodes, radii, support_factor, basis, wfun,
                               max_condition)
    ninfo = PointInfo(count, cond, width)

    log.info("EFG %s basis, s = %g: %d volume points, %.1f neighbours per point "
             "(row width %d), max cond(A) %.3g", basis, support_factor, len(X),
             vinfo.count.mean(), vinfo.width, vinfo.cond.max())
    if integration == "vci":
        order = VCI_ORDER[basis] if vci_order is None else int(vci_order)
        volume = vci_test_gradients(volume, list(boundary.values()), nodes, radii, order)
    disc = Discretization("efg", mesh, volume, boundary, interpolating=False,
                          node_values=node_values)
    if return_info:
        return disc, EFGInfo(basis, weight, float(support_factor), float(max_condition),
                             radii, vinfo, binfo, ninfo)
    return disc


def support_statistics(disc: Discretization) -> dict[str, float]:
    """Cost figures of a discretization's volume point set.

    Returns
    -------
    dict with ``points``, ``mean_neighbours`` and ``max_neighbours`` (entries with
    N ≠ 0 per point), ``row_width`` (padded k), ``matrix_nnz`` (nonzeros of the
    2-DOF-per-node stiffness pattern that the shared rows produce: node pairs of a
    common row, times 4) and ``nnz_per_dof``.
    """
    vol = disc.volume
    nz = (vol.N != 0).sum(axis=1)
    rows = vol.nodes[::vol.group]
    valid = (vol.N.reshape(-1, vol.group, vol.nodes.shape[1]) != 0).any(axis=1)
    G, k = rows.shape
    inc = sp.csr_matrix((np.ones(valid.sum()), (np.repeat(np.arange(G), k)[valid.ravel()],
                                                rows[valid])), shape=(G, disc.nnodes))
    pattern = (inc.T @ inc).tocsr()
    return {"points": int(vol.size), "mean_neighbours": float(nz.mean()),
            "max_neighbours": int(nz.max()), "row_width": int(k),
            "matrix_nnz": int(4 * pattern.nnz), "nnz_per_dof": 4 * pattern.nnz / disc.ndofs}

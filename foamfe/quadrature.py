"""Quadrature rules shared by FEM and EFG, so both integrate at the very same points."""

from __future__ import annotations

import numpy as np


def triangle_rule() -> tuple[np.ndarray, np.ndarray]:
    """The 7-point degree-5 rule (Radon; Strang & Fix) on the reference triangle.

    Returns
    -------
    xi : (7, 2) points in the triangle (0, 0), (1, 0), (0, 1).
    w : (7,) weights summing to the reference area 1/2.
    """
    s = np.sqrt(15.0)
    a1, b1 = (6 - s) / 21, (9 + 2 * s) / 21
    a2, b2 = (6 + s) / 21, (9 - 2 * s) / 21
    w1, w2 = (155 - s) / 1200, (155 + s) / 1200
    xi = np.array([[1 / 3, 1 / 3],
                   [a1, a1], [b1, a1], [a1, b1],
                   [a2, a2], [b2, a2], [a2, b2]])
    w = np.array([9 / 40, w1, w1, w1, w2, w2, w2]) / 2
    return xi, w


def line_rule(n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre rule with ``n`` points on [0, 1] (exact to degree 2n - 1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


def volume_points(nodes: np.ndarray, cells: np.ndarray):
    """Points and weights of the 7-point rule on every straight-sided triangle.

    .. math:: w_p = 2\\pi R_p \\, |\\det J| \\, w_q

    Parameters
    ----------
    nodes : (nn, 2) node coordinates (R, Z).
    cells : (nc, >=3) cells; the first three columns are the vertices (CCW).

    Returns
    -------
    X : (nc*7, 2) point coordinates, cell by cell.
    weight : (nc*7,) weights including 2*pi*R.
    cell : (nc*7,) the cell of each point.
    xi : (nc*7, 2) reference coordinates of each point in its cell.
    """
    xq, wq = triangle_rule()
    v = nodes[cells[:, :3]]  # (nc, 3, 2)
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    X = v[:, None, 0] + xq[None, :, :1] * e1[:, None] + xq[None, :, 1:] * e2[:, None]
    weight = 2 * np.pi * X[..., 0] * np.abs(det)[:, None] * wq[None, :]
    nc, nq = len(cells), len(wq)
    return (X.reshape(-1, 2), weight.ravel(), np.repeat(np.arange(nc), nq),
            np.tile(xq, (nc, 1)))


def edge_points(nodes: np.ndarray, edges: np.ndarray, n: int = 3):
    """Gauss points on straight boundary edges.

    .. math:: w_p = 2\\pi R_p \\, L_e \\, w_q

    Parameters
    ----------
    nodes : (nn, 2) node coordinates.
    edges : (ne, >=2) edges as (start, end[, mid]) node ids, traversed with the body on
        the left, so the outward normal is (t_Z, -t_R).

    Returns
    -------
    X : (ne*n, 2) points; weight : (ne*n,); edge : (ne*n,) edge index;
    s : (ne*n,) position along the edge in [0, 1]; normal : (ne*n, 2) outward normal.
    """
    sq, wq = line_rule(n)
    a, b = nodes[edges[:, 0]], nodes[edges[:, 1]]
    t = b - a
    length = np.hypot(t[:, 0], t[:, 1])
    X = a[:, None] + sq[None, :, None] * t[:, None]
    weight = 2 * np.pi * X[..., 0] * length[:, None] * wq[None, :]
    normal = np.column_stack([t[:, 1], -t[:, 0]]) / length[:, None]
    ne = len(edges)
    return (X.reshape(-1, 2), weight.ravel(), np.repeat(np.arange(ne), n),
            np.tile(sq, ne), np.repeat(normal, n, axis=0))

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


def _affine(v: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Images (nt, nq, 2) of reference points xi (nq, 2) in triangles v (nt, 3, 2), and
    det J (nt,) of x = v_0 + xi_1 (v_1 - v_0) + xi_2 (v_2 - v_0)."""
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    X = v[:, None, 0] + xi[None, :, :1] * e1[:, None] + xi[None, :, 1:] * e2[:, None]
    return X, e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def composite_triangle_rule(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The 7-point rule on each of the s^2 congruent sub-triangles of the reference
    triangle (s = ``subdivisions``): 7 s^2 points, sub-triangle by sub-triangle.

    Exact for the same polynomials as the 7-point rule (degree 5); for integrands that
    are only piecewise smooth inside a cell (MLS shape functions, whose supports end
    inside cells) its error falls with s. s = 1 is :func:`triangle_rule` itself.
    """
    xq, wq = triangle_rule()
    s = int(subdivisions)
    if s < 1:
        raise ValueError(f"subdivisions must be >= 1, got {subdivisions!r}")
    corners = []  # (v0, v1, v2) of each sub-triangle in units of 1/s
    for i in range(s):
        for j in range(s - i):
            corners.append(((i, j), (i + 1, j), (i, j + 1)))
            if i + j < s - 1:
                corners.append(((i + 1, j + 1), (i, j + 1), (i + 1, j)))
    X, _ = _affine(np.array(corners, dtype=float) / s, xq)
    return X.reshape(-1, 2), np.tile(wq / s**2, s * s)


def line_rule(n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre rule with ``n`` points on [0, 1] (exact to degree 2n - 1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


def volume_points(nodes: np.ndarray, cells: np.ndarray, subdivisions: int = 1):
    """Points and weights of the 7-point rule on every straight-sided triangle (on each
    of its ``subdivisions``^2 sub-triangles: :func:`composite_triangle_rule`).

    .. math:: w_p = 2\\pi R_p \\, |\\det J| \\, w_q

    Parameters
    ----------
    nodes : (nn, 2) node coordinates (R, Z).
    cells : (nc, >=3) cells; the first three columns are the vertices (CCW).

    Returns
    -------
    X : (nc*nq, 2) point coordinates, cell by cell (nq = 7 subdivisions^2).
    weight : (nc*nq,) weights including 2*pi*R.
    cell : (nc*nq,) the cell of each point.
    xi : (nc*nq, 2) reference coordinates of each point in its cell.
    """
    xq, wq = composite_triangle_rule(subdivisions)
    X, det = _affine(nodes[cells[:, :3]], xq)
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

"""Structured TRI6 meshes of the axisymmetric bodies in the R-Z half plane.

A body is the image of the unit square under (xi, eta) -> (R, Z) with
Z = H*eta and R = r_in(Z) + xi*(r_out(Z) - r_in(Z)); every quad of the grid is split
into two triangles with alternating diagonals (no preferred direction), and the
mid-edge nodes of the six-node triangles are the midpoints of straight edges.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

EDGE_NAMES = ("axis", "bottom", "top", "outer", "inner")


@dataclass(frozen=True)
class Mesh6:
    """A six-node-triangle mesh; pure numpy, shared by FEM and EFG.

    Attributes
    ----------
    nodes : (nn, 2) reference coordinates (R, Z): the vertices first, then the
        mid-edge nodes.
    cells : (nc, 6) node ids, counter-clockwise: v0, v1, v2, m01, m12, m02.
    edges : name -> (ne, 3) boundary edges (start, end, mid) traversed with the body on
        the left; names among ``EDGE_NAMES``.
    nvertices : the number of vertex nodes (they come first in ``nodes``).
    """

    nodes: np.ndarray
    cells: np.ndarray
    edges: dict[str, np.ndarray] = field(default_factory=dict)
    nvertices: int = 0

    @property
    def ndofs(self) -> int:
        return 2 * len(self.nodes)

    def edge_nodes(self, name: str) -> np.ndarray:
        """Sorted ids of all nodes (vertices and mid-edge) on the named edge."""
        return np.unique(self.edges[name])

    def cell_size(self) -> np.ndarray:
        """(nc,) longest vertex-to-vertex edge of each cell (mm)."""
        v = self.nodes[self.cells[:, :3]]
        d = v - np.roll(v, -1, axis=1)
        return np.hypot(d[..., 0], d[..., 1]).max(axis=1)

    def edge_size(self, name: str) -> np.ndarray:
        """(ne,) reference length of each boundary edge of ``name`` (mm), end to end."""
        e = self.edges[name]
        d = self.nodes[e[:, 1]] - self.nodes[e[:, 0]]
        return np.hypot(d[:, 0], d[:, 1])


def graded(n: int, ratio: float = 1.0) -> np.ndarray:
    """``n + 1`` points on [0, 1] with consecutive intervals in geometric ``ratio``.

    ratio < 1 refines towards 1, ratio > 1 towards 0; the last interval is
    ``ratio**(n-1)`` times the first.
    """
    if n < 1:
        raise ValueError("graded: n must be >= 1")
    if abs(ratio - 1.0) < 1e-12:
        return np.linspace(0.0, 1.0, n + 1)
    h = ratio ** (np.arange(n) / max(n - 1, 1))
    return np.concatenate([[0.0], np.cumsum(h) / h.sum()])


def mapped_mesh(xi: np.ndarray, eta: np.ndarray, r_in, r_out, height: float) -> Mesh6:
    """TRI6 mesh of {r_in(Z) <= R <= r_out(Z), 0 <= Z <= height}.

    Parameters
    ----------
    xi, eta : increasing grid coordinates on [0, 1] across and along the body.
    r_in, r_out : callables Z -> R of the inner and outer walls (r_in = 0: the axis).
    height : body height (mm).
    """
    nx, ny = len(xi) - 1, len(eta) - 1
    XI, ETA = np.meshgrid(xi, eta, indexing="ij")  # (nx+1, ny+1)
    Z = height * ETA
    R = r_in(Z) + XI * (r_out(Z) - r_in(Z))
    vert = np.column_stack([R.ravel(), Z.ravel()])
    vid = np.arange(len(vert)).reshape(nx + 1, ny + 1)

    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = vid[i, j], vid[i + 1, j], vid[i + 1, j + 1], vid[i, j + 1]
    flip = (i + j) % 2 == 1  # alternate the diagonal in a checkerboard
    t1 = np.where(flip[:, None], np.column_stack([a, b, d]), np.column_stack([a, b, c]))
    t2 = np.where(flip[:, None], np.column_stack([b, c, d]), np.column_stack([a, c, d]))
    tri = np.vstack([t1, t2])

    # mid-edge nodes: one per unique edge, numbered after the vertices
    pairs = np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1)
    uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
    mid = len(vert) + inv.reshape(3, -1).T  # (nc, 3): m01, m12, m02
    nodes = np.vstack([vert, vert[uniq].mean(axis=1)])
    cells = np.column_stack([tri, mid])

    edge_key = uniq[:, 0] * len(vert) + uniq[:, 1]  # sorted, as np.unique returns them

    def edge_chain(v: np.ndarray) -> np.ndarray:
        start, end = v[:-1], v[1:]
        key = np.minimum(start, end) * len(vert) + np.maximum(start, end)
        return np.column_stack([start, end, len(vert) + np.searchsorted(edge_key, key)])

    inner_name = "axis" if np.allclose(r_in(Z), 0.0) else "inner"
    edges = {
        "bottom": edge_chain(vid[:, 0]),
        "outer": edge_chain(vid[-1, :]),
        "top": edge_chain(vid[::-1, -1]),
        inner_name: edge_chain(vid[0, ::-1]),
    }
    return Mesh6(nodes=nodes, cells=cells, edges=edges, nvertices=len(vert))


def cylinder(radius: float, height: float, nr: int, nz: int,
             grading_r: float = 1.0, grading_z: float = 1.0) -> Mesh6:
    """Solid cylinder 0 <= R <= radius, 0 <= Z <= height."""
    return mapped_mesh(graded(nr, grading_r), graded(nz, grading_z),
                       lambda z: 0.0 * z, lambda z: radius + 0.0 * z, height)


def tube(inner_radius: float, outer_radius: float, height: float, nr: int, nz: int,
         grading_r: float = 1.0, grading_z: float = 1.0) -> Mesh6:
    """Thick-walled tube inner_radius <= R <= outer_radius."""
    return mapped_mesh(graded(nr, grading_r), graded(nz, grading_z),
                       lambda z: inner_radius + 0.0 * z, lambda z: outer_radius + 0.0 * z,
                       height)


def frustum(radius_bottom: float, radius_top: float, height: float, nr: int, nz: int,
            grading_r: float = 1.0, grading_z: float = 1.0) -> Mesh6:
    """Cone slice: solid, radius varying linearly from bottom to top."""
    return mapped_mesh(graded(nr, grading_r), graded(nz, grading_z), lambda z: 0.0 * z,
                       lambda z: radius_bottom + (radius_top - radius_bottom) * z / height,
                       height)

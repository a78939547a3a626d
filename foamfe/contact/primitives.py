"""Closest-point projection onto the pieces of a rigid profile: segments, arcs, corners.

Every profile is traversed with the body on its *left*; the outward normal of a piece
(pointing from the obstacle towards the body) is therefore the left normal of the
travel direction, and the tangent is ``tau = (n_Z, -n_R)`` = the travel direction.

Each piece *claims* the points whose perpendicular foot lies on it (a segment: the
slab over it; an arc: its angular sector; a corner: every point) and returns for all
points the unsigned distance (``inf`` where unclaimed), the signed gap, the normal,
the signed curvature, the closest point and the arc-length coordinate ``xi`` of the
closest point along the profile. The obstacle keeps the nearest claim. Corners are
listed after the segments so that a tie (a point on the edge of a slab) goes to the
segment, whose normal is well defined.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class Piece(NamedTuple):
    """Closest-point data of one piece for n points (see the module docstring)."""

    dist: np.ndarray   # (n,) |g| where claimed, inf elsewhere
    g: np.ndarray      # (n,) signed gap, positive = apart
    n: np.ndarray      # (n, 2) outward unit normal at the closest point
    kappa: np.ndarray  # (n,) signed curvature: +1/r convex arc, +inf convex corner
    xbar: np.ndarray   # (n, 2) closest point
    xi: np.ndarray     # (n,) arc-length coordinate of xbar along the profile


def left_normal(d: np.ndarray) -> np.ndarray:
    """Left normal ``(-d_Z, d_R)`` of a direction (the side the body is on)."""
    return np.array([-d[1], d[0]])


@dataclass(frozen=True)
class Segment:
    """Points ``a + s d`` with ``lo <= s <= hi`` (lo/hi may be infinite: rays, lines).

    .. math:: s = (x - a)\\cdot d, \\quad g = (x - a)\\cdot n, \\quad
              \\bar x = a + s\\,d, \\quad \\xi = \\xi_0 + s, \\quad \\kappa = 0
    """

    a: np.ndarray
    d: np.ndarray  # unit travel direction
    lo: float
    hi: float
    xi0: float

    def row(self) -> list[float]:
        """The piece as numbers (:func:`table`)."""
        return [SEGMENT, *self.a, *self.d, self.lo, self.hi, self.xi0]

    def closest(self, x: np.ndarray) -> Piece:
        rel = x - self.a
        s = rel @ self.d
        nrm = left_normal(self.d)
        g = rel @ nrm
        claimed = (s >= self.lo) & (s <= self.hi)
        return Piece(np.where(claimed, np.abs(g), np.inf), g,
                     np.broadcast_to(nrm, x.shape), np.zeros(len(x)),
                     self.a + s[:, None] * self.d, self.xi0 + s)


def wrap(a: np.ndarray) -> np.ndarray:
    """Angle wrapped into [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Arc:
    """Circular arc of centre ``c`` and radius ``r``, sector ``|phi| <= half``.

    ``orient = +1``: convex (the obstacle is inside the circle, travel clockwise);
    ``-1``: concave (the body is inside, travel counter-clockwise). With
    ``rho = |x - c|``, ``e = (x - c)/rho`` and the travel angle
    ``phi = orient * wrap(theta_mid - theta)``:

    .. math:: g = o(\\rho - r), \\quad n = o\\,e, \\quad \\kappa = o/r, \\quad
              \\bar x = c + r e, \\quad \\xi = \\xi_{mid} + r\\varphi
    """

    c: np.ndarray
    r: float
    theta_mid: float
    half: float
    orient: int
    xi_mid: float

    def row(self) -> list[float]:
        """The piece as numbers (:func:`table`)."""
        return [ARC, *self.c, self.r, self.theta_mid, self.half, self.orient, self.xi_mid]

    def closest(self, x: np.ndarray) -> Piece:
        rel = x - self.c
        rho = np.hypot(rel[:, 0], rel[:, 1])
        theta = np.arctan2(rel[:, 1], rel[:, 0])
        phi = self.orient * wrap(self.theta_mid - theta)
        claimed = np.abs(phi) <= self.half
        # at the centre every direction is closest: take the sector's middle
        mid = np.array([np.cos(self.theta_mid), np.sin(self.theta_mid)])
        safe = rho > 0
        e = np.where(safe[:, None], rel / np.where(safe, rho, 1.0)[:, None], mid)
        g = self.orient * (rho - self.r)
        return Piece(np.where(claimed, np.abs(g), np.inf), g, self.orient * e,
                     np.full(len(x), self.orient / self.r), self.c + self.r * e,
                     self.xi_mid + self.r * phi)


@dataclass(frozen=True)
class Corner:
    """A corner (vertex) ``v`` where the travel direction turns; claims every point.

    A convex corner (the obstacle is the inside of the turn) is closest only to points
    outside the obstacle, a concave one only to points inside, so with
    ``d = |x - v|`` and ``o = +1`` (convex) or ``-1`` (concave):

    .. math:: g = o\\,d, \\quad n = o\\,(x - v)/d, \\quad \\kappa = o\\,\\infty, \\quad
              \\bar x = v, \\quad \\xi = \\xi_v

    At ``d = 0`` the normal is the corner's bisector ``pseudo``.
    """

    v: np.ndarray
    pseudo: np.ndarray
    orient: int
    xi_v: float

    def row(self) -> list[float]:
        """The piece as numbers (:func:`table`)."""
        return [CORNER, *self.v, *self.pseudo, self.orient, self.xi_v, 0.0]

    def closest(self, x: np.ndarray) -> Piece:
        rel = x - self.v
        d = np.hypot(rel[:, 0], rel[:, 1])
        safe = d > 0
        e = np.where(safe[:, None], rel / np.where(safe, d, 1.0)[:, None],
                     self.orient * self.pseudo)
        n = len(x)
        return Piece(d, self.orient * d, self.orient * e,
                     np.full(n, self.orient * np.inf), np.broadcast_to(self.v, x.shape),
                     np.full(n, self.xi_v))


def outline(pieces: list, extent: float, per_arc: int = 16) -> np.ndarray:
    """(m, 2) points along a profile in the order of xi, for drawing it: segment ends,
    ``per_arc`` points on each arc (:math:`\\theta = \\theta_{mid} - o\\varphi`,
    :math:`\\xi = \\xi_{mid} + r\\varphi`), the corners; infinite segments and rays are
    cut ``extent`` beyond their finite end (or either side of their point)."""
    samples: list[tuple[float, np.ndarray]] = []
    for p in pieces:
        if isinstance(p, Segment):
            lo = p.lo if np.isfinite(p.lo) else (min(0.0, p.hi) if np.isfinite(p.hi)
                                                 else 0.0) - extent
            hi = p.hi if np.isfinite(p.hi) else max(0.0, lo) + extent
            samples += [(p.xi0 + s, p.a + s * p.d) for s in (lo, hi)]
        elif isinstance(p, Arc):
            for phi in np.linspace(-p.half, p.half, per_arc):
                theta = p.theta_mid - p.orient * phi
                samples.append((p.xi_mid + p.r * phi,
                                p.c + p.r * np.array([np.cos(theta), np.sin(theta)])))
        else:
            samples.append((p.xi_v, p.v))
    samples.sort(key=lambda item: item[0])
    return np.array([x for _, x in samples]).reshape(-1, 2)


#: the first column of :func:`table`
SEGMENT, ARC, CORNER = 0.0, 1.0, 2.0


def table(pieces: list) -> np.ndarray:
    """(pieces, 8) the profile as numbers, for the compiled projection
    (:mod:`foamfe.contact.kernel`): kind, then the fields of the piece in order."""
    return np.array([p.row() for p in pieces], dtype=float).reshape(-1, 8)


def nearest(pieces: list, x: np.ndarray) -> Piece:
    """The nearest claim over all pieces, for every point (first piece wins ties)."""
    parts = [p.closest(x) for p in pieces]
    dist = np.stack([p.dist for p in parts])
    k = np.argmin(dist, axis=0)
    rows = np.arange(len(x))
    if not np.all(np.isfinite(dist[k, rows])):
        raise ValueError("contact projection: non-finite point positions")
    pick = lambda name: np.stack([getattr(p, name) for p in parts])[k, rows]  # noqa: E731
    return Piece(*(pick(name) for name in Piece._fields))


def chain(points: np.ndarray, xi_start: float = 0.0) -> list:
    """Pieces of an open polyline traversed in the given order, body on the left.

    The first and the last segments are extended to rays (the profile continues
    straight beyond its ends); a corner is added wherever the direction turns:
    convex where it turns right (cross product < 0), concave where it turns left.
    """
    p = np.asarray(points, dtype=float)
    t = np.diff(p, axis=0)
    length = np.hypot(t[:, 0], t[:, 1])
    if np.any(length <= 1e-12 * max(1.0, np.abs(p).max())):
        raise ValueError("polyline: consecutive points must differ")
    d = t / length[:, None]
    xi = xi_start + np.concatenate([[0.0], np.cumsum(length)])
    m = len(d)
    segments = [Segment(p[i], d[i], -np.inf if i == 0 else 0.0,
                        np.inf if i == m - 1 else length[i], xi[i]) for i in range(m)]
    corners = []
    for i in range(1, m):
        cross = d[i - 1, 0] * d[i, 1] - d[i - 1, 1] * d[i, 0]
        if abs(cross) < 1e-12:
            continue
        bis = left_normal(d[i - 1]) + left_normal(d[i])
        nb = np.hypot(*bis)
        bis = bis / nb if nb > 1e-12 else left_normal(d[i])
        corners.append(Corner(p[i], bis, 1 if cross < 0 else -1, xi[i]))
    return segments + corners

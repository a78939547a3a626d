"""Rigid obstacles in the R-Z plane, moving rigidly by ``displacement * t``.

Each obstacle is a profile of segments, arcs and corners (:mod:`.primitives`) fixed in
its own frame; at time t a point x is projected as ``x - displacement * t`` and the
closest point is moved back. The normal always points out of the obstacle, towards the
body side (for a point that is apart it points from the closest point to the point),
and ``g = (x - xbar) . n`` is the signed gap.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from .primitives import Arc, Segment, chain, nearest, table


class Projection(NamedTuple):
    """Closest-point projection of n points onto an obstacle.

    Attributes
    ----------
    g : (n,) signed gap (mm), positive = apart, negative = penetration.
    n : (n, 2) outward unit normal of the obstacle at the closest point.
    kappa : (n,) signed curvature at the closest point: 0 on flat parts, 1/r on convex
        arcs, +inf at convex corners (where ``n = (x - xbar)/|x - xbar|``), negative for
        concave parts.
    xbar : (n, 2) closest point (current position of the obstacle).
    xi : (n,) arc-length coordinate of the closest point along the profile, in the
        obstacle's frame (the convected coordinate friction measures slip with).
    """

    g: np.ndarray
    n: np.ndarray
    kappa: np.ndarray
    xbar: np.ndarray
    xi: np.ndarray

    @property
    def tau(self) -> np.ndarray:
        """(n, 2) unit tangent ``(n_Z, -n_R)``, the direction in which xi increases."""
        return np.column_stack([self.n[:, 1], -self.n[:, 0]])


def _vec2(value, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be two finite numbers [R, Z], got {value!r}")
    return v


class Obstacle:
    """Common part of all rigid obstacles.

    Parameters
    ----------
    displacement : rigid translation (dR, dZ) at t = 1 (mm); position at t is
        ``reference + displacement * t``.
    friction : Coulomb coefficient mu >= 0 (0 = frictionless, friction work skipped).
    name : label used in logs and result files.
    """

    kind = "obstacle"

    def __init__(self, displacement=(0.0, 0.0), friction: float = 0.0,
                 name: str | None = None) -> None:
        self.displacement = _vec2(displacement, f"{self.kind}.displacement")
        mu = float(friction)
        if not np.isfinite(mu) or mu < 0:
            raise ValueError(f"{self.kind}.friction must be >= 0, got {friction!r}")
        self.friction = mu
        self.name = name or self.kind
        self.pieces: list = []

    def offset(self, t: float) -> np.ndarray:
        """Rigid translation of the obstacle at time t, ``displacement * t``."""
        return self.displacement * float(t)

    def project(self, x: np.ndarray, t: float = 0.0) -> Projection:
        """Closest-point projection of the points ``x`` (n, 2) at time ``t``.

        .. math:: \\bar x = \\arg\\min_{y \\in \\Gamma(t)} |x - y|, \\quad
                  g = (x - \\bar x)\\cdot n

        Loops over the few pieces of the profile, vectorised over the points.
        """
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        c = self.offset(t)
        p = nearest(self.pieces, x - c)
        return Projection(p.g, p.n, p.kappa, p.xbar + c, p.xi)

    @functools.cached_property
    def piece_table(self) -> np.ndarray:
        """The profile as a (pieces, 8) array (:func:`~.primitives.table`), for the
        compiled contact kernel."""
        return table(self.pieces)

    def _rest_direction(self) -> np.ndarray | None:
        return None

    @property
    def direction(self) -> np.ndarray | None:
        """Unit direction the load is measured along: the motion if the obstacle
        moves, else the direction a fixed obstacle of this kind pushes (None: use the
        resultant's magnitude)."""
        d = self.displacement
        nd = np.hypot(*d)
        return d / nd if nd > 0 else self._rest_direction()

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, "
                f"displacement={self.displacement.tolist()}, friction={self.friction})")


class Plate(Obstacle):
    """Rigid half-space through ``point`` with unit ``normal`` pointing towards the body.

    .. math:: g = (x - p(t))\\cdot n, \\quad \\bar x = x - g\\,n
    """

    kind = "plate"

    def __init__(self, point, normal, **kw) -> None:
        super().__init__(**kw)
        self.point = _vec2(point, "plate.point")
        nrm = _vec2(normal, "plate.normal")
        size = np.hypot(*nrm)
        if size == 0:
            raise ValueError("plate.normal must be non-zero")
        self.normal = nrm / size
        d = np.array([self.normal[1], -self.normal[0]])
        self.pieces = [Segment(self.point, d, -np.inf, np.inf, 0.0)]

    def _rest_direction(self) -> np.ndarray:
        return self.normal


class Sphere(Obstacle):
    """Rigid sphere: a circle of ``radius`` centred on the axis; the body is outside.

    .. math:: g = |x - c(t)| - r, \\quad n = (x - c)/|x - c|, \\quad \\kappa = 1/r

    ``xi`` is r times the clockwise angle from the equator on the R > 0 side (the
    branch cut is on the R < 0 side, away from any body point).
    """

    kind = "sphere"

    def __init__(self, center, radius: float, **kw) -> None:
        super().__init__(**kw)
        self.center = _vec2(center, "sphere.center")
        if abs(self.center[0]) > 1e-12 * max(1.0, abs(self.center[1])):
            raise ValueError("sphere.center must lie on the axis (R = 0)")
        self.radius = float(radius)
        if not self.radius > 0:
            raise ValueError("sphere.radius must be > 0")
        self.pieces = [Arc(self.center, self.radius, 0.0, np.pi, 1, 0.0)]


class Punch(Obstacle):
    """Flat cylindrical punch pushing down on a body below it.

    The profile, traversed with the body on the left: the vertical side R = radius
    (a ray going up to infinity), the fillet arc of radius ``fillet`` centred at
    (radius - fillet, Z_tip + fillet) from angle 0 to -pi/2, then the flat face
    Z = Z_tip from R = radius - fillet towards the axis (continued beyond it, so points
    on the axis never sit on an end). ``fillet = 0`` gives a sharp convex corner.
    ``xi = -R`` on the flat face.
    """

    kind = "punch"

    def __init__(self, radius: float, fillet: float = 0.0, tip=(0.0, 0.0), **kw) -> None:
        super().__init__(**kw)
        self.radius, self.fillet = float(radius), float(fillet)
        self.tip = _vec2(tip, "punch.tip")
        if not self.radius > 0:
            raise ValueError("punch.radius must be > 0")
        if not 0 <= self.fillet < self.radius:
            raise ValueError("punch.fillet must satisfy 0 <= fillet < radius")
        if abs(self.tip[0]) > 1e-12 * max(1.0, abs(self.tip[1])):
            raise ValueError("punch.tip must lie on the axis (R = 0)")
        a, f, zt = self.radius, self.fillet, self.tip[1]
        xi_face = -(a - f)                  # xi at the face's outer end (xi = -R there)
        xi_side = xi_face - np.pi * f / 2   # xi at the side's lower end
        if f > 0:
            down = Segment(np.array([a, zt + f]), np.array([0.0, -1.0]), -np.inf, 0.0,
                           xi_side)
            arc = Arc(np.array([a - f, zt + f]), f, -np.pi / 4, np.pi / 4, 1,
                      xi_side + np.pi * f / 4)
            face = Segment(np.array([a - f, zt]), np.array([-1.0, 0.0]), 0.0, np.inf,
                           xi_face)
            self.pieces = [down, arc, face]
        else:
            self.pieces = chain([[a, zt + 1.0], [a, zt], [0.0, zt]], xi_side - 1.0)

    def _rest_direction(self) -> np.ndarray:
        return np.array([0.0, -1.0])


class Polyline(Obstacle):
    """General open profile through ``points``; the body is on ``side`` ("left" or
    "right") of the direction of travel from the first to the last point.

    The end segments are continued as rays; corners are sharp (convex corners give
    ``kappa = +inf`` and a normal rotating with the point). ``xi`` is the arc length
    from the first point (of the reversed list for ``side = "right"``).
    """

    kind = "polyline"

    def __init__(self, points, side: str = "left", **kw) -> None:
        super().__init__(**kw)
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2 or not np.all(np.isfinite(p)):
            raise ValueError("polyline.points must be at least two [R, Z] pairs")
        if side not in ("left", "right"):
            raise ValueError(f"polyline.side must be 'left' or 'right', got {side!r}")
        self.points, self.side = p, side
        self.pieces = chain(p if side == "left" else p[::-1])

"""The seam between discretizations and mechanics: a set of integration points.

FEM and EFG differ only in how nodal parameters become fields at points; both fill
this contract and everything downstream (material, assembly, contact, solver) sees
nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PointSet:
    """Integration points with the shape functions of the nodes they see.

    Fields at a point follow ``u(x_p) = sum_i N[p, i] * u[nodes[p, i]]``.

    Attributes
    ----------
    R, Z : (n,) reference coordinates of the points (mm).
    weight : (n,) integration weight including the revolution, 2*pi*R*dA for volume
        points and 2*pi*R*ds for boundary points (mm^3 and mm^2).
    nodes : (n, k) node ids. Rows are padded with a valid id and ``N = 0``.
        Consecutive points of one cell (or facet) share the same row, which lets the
        assembly sum them before scattering (see ``group``).
    N, dN_dR, dN_dZ : (n, k) shape functions and their reference gradients.
    cell : (n,) background cell (volume sets) or boundary facet (boundary sets).
    group : number of consecutive points that share one row of ``nodes``.
    normal : (n, 2) outward unit reference normal (boundary sets only).
    dN_dR_test, dN_dZ_test : (n, k) gradients of the *test* functions when they differ
        from the trial gradients (EFG with variationally consistent integration:
        Petrov-Galerkin), else None.
    """

    R: np.ndarray
    Z: np.ndarray
    weight: np.ndarray
    nodes: np.ndarray
    N: np.ndarray
    dN_dR: np.ndarray
    dN_dZ: np.ndarray
    cell: np.ndarray
    group: int = 1
    normal: np.ndarray | None = None
    dN_dR_test: np.ndarray | None = None
    dN_dZ_test: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, k = self.nodes.shape
        for name in ("N", "dN_dR", "dN_dZ"):
            if getattr(self, name).shape != (n, k):
                raise ValueError(f"PointSet.{name} must have shape {(n, k)}")
        for name in ("R", "Z", "weight", "cell"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"PointSet.{name} must have shape {(n,)}")
        if n % self.group:
            raise ValueError("PointSet: the number of points is not a multiple of group")

    @property
    def size(self) -> int:
        return self.nodes.shape[0]

    @property
    def X(self) -> np.ndarray:
        """(n, 2) reference coordinates."""
        return np.column_stack([self.R, self.Z])

    def interpolate(self, u: np.ndarray) -> np.ndarray:
        """Displacement at the points, (n, 2), from the nodal vector ``u`` (2*nnodes,).

        .. math:: u_h(x_p) = \\sum_i N_i(x_p)\\, u_i
        """
        uu = u.reshape(-1, 2)[self.nodes]  # (n, k, 2)
        return np.einsum("pk,pkc->pc", self.N, uu)


def concatenate(sets: list[PointSet]) -> PointSet:
    """One point set from several (rows padded to a common width with N = 0).

    The result keeps ``group`` only if all sets share it."""
    k = max(s.nodes.shape[1] for s in sets)

    def pad(a: np.ndarray, fill_from_first: bool) -> np.ndarray:
        extra = k - a.shape[1]
        if extra == 0:
            return a
        fill = np.repeat(a[:, :1], extra, axis=1) if fill_from_first else np.zeros((len(a), extra))
        return np.hstack([a, fill])

    groups = {s.group for s in sets}
    normals = [s.normal for s in sets]
    return PointSet(
        R=np.concatenate([s.R for s in sets]),
        Z=np.concatenate([s.Z for s in sets]),
        weight=np.concatenate([s.weight for s in sets]),
        nodes=np.vstack([pad(s.nodes, True) for s in sets]),
        N=np.vstack([pad(s.N, False) for s in sets]),
        dN_dR=np.vstack([pad(s.dN_dR, False) for s in sets]),
        dN_dZ=np.vstack([pad(s.dN_dZ, False) for s in sets]),
        cell=np.concatenate([s.cell for s in sets]),
        group=groups.pop() if len(groups) == 1 else 1,
        normal=None if any(n is None for n in normals) else np.vstack(normals),
    )

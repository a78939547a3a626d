"""What a discretization (FEM or EFG) hands to the shared solver."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .geometry import Mesh6
from .points import PointSet


@dataclass
class Discretization:
    """Point sets and node data of one method on a TRI6 mesh.

    Attributes
    ----------
    method : "fem" or "efg".
    mesh : the TRI6 mesh; its nodes carry the DOFs (2 per node, interleaved
        ``u_r, u_z``), for both methods ("identical DOFs").
    volume : volume integration points (7 per cell, cell by cell).
    boundary : edge name -> boundary integration points on that edge.
    interpolating : True when nodal parameters are nodal displacements (FEM), so
        essential conditions can be imposed by elimination; False for EFG.
    node_values : (nn, nn) sparse matrix Phi with u_h(x_I) = sum_J Phi[I, J] u_J,
        None for an interpolating method (identity).
    """

    method: str
    mesh: Mesh6
    volume: PointSet
    boundary: dict[str, PointSet] = field(default_factory=dict)
    interpolating: bool = True
    node_values: sp.spmatrix | None = None

    @property
    def nnodes(self) -> int:
        return len(self.mesh.nodes)

    @property
    def ndofs(self) -> int:
        return 2 * self.nnodes

    def displacement_at_nodes(self, u: np.ndarray) -> np.ndarray:
        """(nn, 2) displacement u_h at the node positions."""
        U = u.reshape(-1, 2)
        return U.copy() if self.node_values is None else np.asarray(self.node_values @ U)

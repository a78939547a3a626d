"""efg — the Element-Free Galerkin discretization.

Moving least squares shape functions on the nodes of a TRI6 mesh, integrated on its
cells with the same rules as FEM, filling the :class:`foamfe.points.PointSet`
contract. Imports foamfe only (never scikit-fem).
"""

from .discretization import (EFGInfo, EFGStabilityError, PointInfo, efg_discretization,
                             support_statistics)
from .mls import mls_shape
from .support import NodeSearch, group_rows, support_radii
from .weights import cubic, quartic, weight_function

__all__ = ["EFGInfo", "EFGStabilityError", "PointInfo", "efg_discretization",
           "support_statistics", "mls_shape", "NodeSearch", "group_rows",
           "support_radii", "cubic", "quartic", "weight_function"]

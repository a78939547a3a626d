"""The compiled VCI kernel (numba) against the numpy reference: the same corrected test
gradients for the correction orders 0, 1 and 2, on a mesh whose rows are padded."""

from __future__ import annotations

import numpy as np
import pytest

from efg.discretization import efg_discretization
from efg.support import support_radii
from efg.vci import vci_test_gradients
from foamfe.geometry import cylinder

pytest.importorskip("numba")


@pytest.mark.parametrize("order", [0, 1, 2])
@pytest.mark.parametrize("basis", ["linear", "quadratic"])
def test_compiled_equals_numpy(monkeypatch, order, basis):
    mesh = cylinder(25.0, 50.0, 3, 5)
    disc = efg_discretization(mesh, basis=basis, integration="gauss")
    nodes = np.asarray(mesh.nodes, dtype=float)
    radii = support_radii(nodes, mesh.cells, 1.5)
    vol, edges = disc.volume, list(disc.boundary.values())
    assert np.any(vol.N == 0)  # padded slots, which both must skip
    monkeypatch.delenv("FOAMFE_KERNELS", raising=False)
    a = vci_test_gradients(vol, edges, nodes, radii, order)
    monkeypatch.setenv("FOAMFE_KERNELS", "numpy")
    b = vci_test_gradients(vol, edges, nodes, radii, order)
    for name in ("dN_dR_test", "dN_dZ_test"):
        x, y = getattr(a, name), getattr(b, name)
        correction = np.abs(y - getattr(vol, name[:5])).max()
        assert correction > 1e-6  # the correction is there to compare
        assert np.allclose(x, y, rtol=0, atol=1e-12 * np.abs(y).max()), name

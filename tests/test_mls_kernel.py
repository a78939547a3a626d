"""The compiled MLS kernel (numba) against the numpy reference: the same shape functions,
gradients, counts and condition numbers, with padding, too few neighbours and both
weights and bases."""

from __future__ import annotations

import numpy as np
import pytest

from efg.mls import mls_shape
from efg.weights import cubic, quartic

pytest.importorskip("numba")


def _batch(rng, G=40, g=7, k=30):
    """Groups of g points near a centre, k candidate nodes each, some rows padded (the
    padding invalid) and a few groups with only 4 valid nodes (too few for m = 6)."""
    centre = rng.uniform(1.0, 10.0, (G, 1, 2))
    xp = centre + rng.uniform(-0.5, 0.5, (G, g, 2))
    xn = centre + rng.uniform(-1.5, 1.5, (G, k, 2))
    rn = rng.uniform(1.2, 2.2, (G, k))
    valid = np.ones((G, k), bool)
    for a in range(G):
        valid[a, rng.integers(k // 2, k + 1):] = False
    valid[:3, 4:] = False
    return xp, xn, rn, valid


@pytest.mark.parametrize("weight", [quartic, cubic])
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("gradients", [True, False])
def test_compiled_equals_numpy(monkeypatch, weight, degree, gradients):
    xp, xn, rn, valid = _batch(np.random.default_rng(degree))
    monkeypatch.delenv("FOAMFE_KERNELS", raising=False)
    a = mls_shape(xp, xn, rn, valid, degree, weight, gradients=gradients)
    monkeypatch.setenv("FOAMFE_KERNELS", "numpy")
    b = mls_shape(xp, xn, rn, valid, degree, weight, gradients=gradients)
    assert np.array_equal(a.count, b.count)
    assert np.array_equal(np.isinf(a.cond), np.isinf(b.cond)) and np.isinf(a.cond).any()
    fin = np.isfinite(b.cond)
    assert np.allclose(a.cond[fin], b.cond[fin], rtol=1e-9)
    # round-off of two summation orders: bounded by eps times cond(A) at each point
    tol = 1e-14 * np.where(fin, b.cond, 1.0)[..., None]
    for name in ("N", "dN_dR", "dN_dZ") if gradients else ("N",):
        x, y = getattr(a, name), getattr(b, name)
        assert np.all(np.abs(x - y) <= tol * (1.0 + np.abs(y).max(axis=-1, keepdims=True))), name
    if not gradients:
        assert a.dN_dR is None and a.dN_dZ is None
    assert np.all(a.N[~fin] == 0)
    assert np.all(a.N[:, :, :][~np.broadcast_to(valid[:, None, :], a.N.shape)] == 0)

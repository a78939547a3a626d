"""The spectrum of the converged tangent (compare.spectrum) and the matrices it is taken
of (Solver.committed_stiffness, consistent_mass)."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from compare.run import build_solver
from compare.spectrum import MAX_DENSE, consistent_mass, prune, spectrum
from foamfe.case import load_case

ROOT = Path(__file__).resolve().parents[1]


def test_spectrum_of_a_pencil_with_known_eigenvalues():
    # K phi = lam M phi with M = diag(4, 1): M^-1/2 K M^-1/2 = [[0.5, 1.5], [0, -1]],
    # eigenvalues 0.5 and -1; its symmetric part [[0.5, 0.75], [0.75, -1]] has
    # eigenvalues -0.25 -+ sqrt(0.75^2 + 0.75^2)
    K = sp.csr_matrix(np.array([[2.0, 3.0], [0.0, -1.0]]))
    s = spectrum(K, np.diag([4.0, 1.0]))
    r = np.hypot(0.75, 0.75)
    assert s["n"] == 2 and s["negative_real"] == 1
    assert s["min_real"] == pytest.approx(-1.0, rel=1e-14) and s["min_real_imag"] == 0.0
    assert s["min_abs"] == pytest.approx(0.5, rel=1e-14)
    assert s["sym_negative"] == 1 and s["sym_min"] == pytest.approx(-0.25 - r, rel=1e-14)
    # a rotation: the pair +-i, shifted left by 0.1
    s = spectrum(np.array([[-0.1, 1.0], [-1.0, -0.1]]), np.eye(2))
    assert s["negative_real"] == 2 and s["min_real"] == pytest.approx(-0.1)
    assert s["min_real_imag"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="too many"):
        spectrum(sp.identity(MAX_DENSE + 1, format="csr"), np.eye(MAX_DENSE + 1))
    with pytest.raises(ValueError, match="not positive definite"):
        spectrum(K, np.diag([1.0, -1.0]))


def test_prune_keeps_the_multiples_and_the_last_steps():
    kept = {}
    for step in range(1, 11):
        kept[step] = step
        prune(kept, step, every=3, last=2)
        assert all(s in kept for s in range(max(1, step - 1), step + 1))  # the last 2
    assert sorted(kept) == [3, 6, 9, 10]


def homogeneous_hencky(method: str):
    case = load_case(ROOT / "cases" / "verify" / "homogeneous_compression.toml",
                     ['material.model="hencky"', "mesh.divisions=[2, 4]", "loading.steps=2",
                      "loading.adaptive=false", "obstacle.0.displacement=[0.0, -1.0]"])
    solver = build_solver(case, method)
    solver.run()
    assert solver.t == 1.0
    return solver


def test_committed_stiffness_is_the_tangent_at_the_converged_state():
    """Elastic (Hencky) compression by a frictionless plate: Newton's tangent at the
    converged iterate (the default) equals the one rebuilt from the committed state
    (after a restart), plate contact included (the active set does not change with the
    last multiplier update); it is positive definite."""
    solver = homogeneous_hencky("fem")
    K = solver.committed_stiffness()
    solver.restore(solver.checkpoint())     # drops Newton's tangent: the rebuilt one
    rebuilt = solver.committed_stiffness()
    assert abs(K - rebuilt).max() <= 1e-12 * abs(K).max()
    # the plate's penalty stiffness is in it (the volume part alone differs)
    volume = solver._free_part(solver.assembly.matrix({"volume": solver.committed_tangent()}))
    assert abs(K - volume).max() > 1e-3 * abs(K).max()
    s = spectrum(K, consistent_mass(solver.problem.disc, solver.free))
    assert s["negative_real"] == 0 and s["sym_negative"] == 0


@pytest.mark.parametrize("method", ["fem", "efg"])
def test_consistent_mass_integrates_the_density(method):
    """u = a (a rigid translation, reproduced by both methods' shape functions):
    aᵀ M a = |a|² ∫ dV = |a|² π R² H, the cylinder's volume."""
    solver = homogeneous_hencky(method)
    disc = solver.problem.disc
    M = consistent_mass(disc, np.arange(disc.ndofs))
    a = np.zeros(disc.ndofs)
    a[0::2], a[1::2] = 0.3, -0.4   # the nodal values (FEM) or MLS parameters (EFG) of u = a
    assert a @ M @ a == pytest.approx(0.25 * np.pi * 10.0 ** 2 * 20.0, rel=1e-10)
    assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0

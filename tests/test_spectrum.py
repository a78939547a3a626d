"""The spectrum of the converged tangent (compare.spectrum) and the matrix it is taken of
(Solver.committed_stiffness)."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from compare.run import build_solver
from compare.spectrum import MAX_DENSE, spectrum
from foamfe.case import load_case

ROOT = Path(__file__).resolve().parents[1]


def test_spectrum_of_a_matrix_with_known_eigenvalues():
    # upper triangular: eigenvalues 2 and -1; symmetric part [[2, 1.5], [1.5, -1]] has
    # eigenvalues 0.5 -+ sqrt(1.5^2 + 1.5^2); scale = mean |K_ii| = 1.5
    K = sp.csr_matrix(np.array([[2.0, 3.0], [0.0, -1.0]]))
    s = spectrum(K)
    r = np.hypot(1.5, 1.5)
    assert s["n"] == 2 and s["scale"] == 1.5
    assert s["negative_real"] == 1 and s["min_real"] == pytest.approx(-1 / 1.5, rel=1e-14)
    assert s["min_abs"] == pytest.approx(1 / 1.5, rel=1e-14)
    assert s["sym_negative"] == 1 and s["sym_min"] == pytest.approx((0.5 - r) / 1.5, rel=1e-14)
    with pytest.raises(ValueError, match="too large"):
        spectrum(sp.identity(MAX_DENSE + 1, format="csr"))


def test_committed_stiffness_is_the_newton_tangent_at_the_converged_state():
    """Elastic (Hencky) compression by a plate: the material tangent of the converged
    state is that of any update at its F, so the committed stiffness must equal the
    solver's own tangent there, plate contact included; it is positive definite."""
    case = load_case(ROOT / "cases" / "verify" / "homogeneous_compression.toml",
                     ['material.model="hencky"', "mesh.divisions=[2, 4]", "loading.steps=2",
                      "loading.adaptive=false", "obstacle.0.displacement=[0.0, -1.0]"])
    solver = build_solver(case, "fem")
    solver.run()
    assert solver.t == 1.0
    K = solver.committed_stiffness()
    newton = solver._free_part(solver._evaluate(solver.u, solver.t)[1]())
    assert abs(K - newton).max() <= 1e-12 * abs(newton).max()
    # the plate's penalty stiffness is in it (the volume part alone differs)
    volume = solver._free_part(solver.assembly.matrix({"volume": solver.committed_tangent()}))
    assert abs(K - volume).max() > 1e-3 * abs(newton).max()
    s = spectrum(K)
    assert s["negative_real"] == 0 and s["sym_negative"] == 0

"""Consistent tangent A = dP/dF against central finite differences of P(F), and the
closed-form 2x2 logarithm against an eigen-decomposition."""

import numpy as np
import pytest

from foamfe.material import CrushableFoam, FoamParameters, Hencky, analytic_hardening, table_hardening
from foamfe.material.tensors import exp2_sym2, log_sym2

I5 = np.array([1.0, 0.0, 0.0, 1.0, 1.0])


def fd_tangent(mat, F, state, h=1e-6):
    """Central differences of P(F), step h per component of F."""
    A = np.empty((F.shape[0], 5, 5))
    for c in range(5):
        Fp, Fm = F.copy(), F.copy()
        Fp[:, c] += h
        Fm[:, c] -= h
        A[:, :, c] = (mat.update(Fp, state, tangent=False).P - mat.update(Fm, state, tangent=False).P) / (2 * h)
    return A


def rel_err(A, B):
    return np.linalg.norm(A - B, axis=(1, 2)) / np.linalg.norm(B, axis=(1, 2))


def check(mat, F, state, expect_plastic=None, tol=1e-6):
    upd = mat.update(F, state, tangent=True)
    assert not upd.failed.any()
    if expect_plastic is not None:
        assert np.all(upd.plastic == expect_plastic)
    err = rel_err(upd.A, fd_tangent(mat, F, state))
    assert err.max() <= tol, err.max()
    return upd, err


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def apply_rotation(Q, F):
    """F -> Q F acting on the R-Z block (RR, RZ, ZR, ZZ)."""
    F2 = F[:, :4].reshape(-1, 2, 2)
    out = F.copy()
    out[:, :4] = np.einsum("ij,njk->nik", Q, F2).reshape(-1, 4)
    return out


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


MAT = CrushableFoam(FoamParameters(), analytic_hardening(FoamParameters()))


def test_elastic_small_strain(rng):
    F = I5 * 0.999 + 0.0005 * rng.standard_normal((20, 5))   # (weak in tension: p_t = 0.004 MPa)
    check(MAT, F, MAT.initial_state(20), expect_plastic=False)


def test_plastic_first_step(rng):
    n = 20
    F = I5 + 0.05 * rng.standard_normal((n, 5))
    F[:, 3] -= 0.15
    check(MAT, F, MAT.initial_state(n), expect_plastic=True)


def test_plastic_from_committed_random_states(rng):
    n = 30
    state = MAT.initial_state(n)
    F = np.tile(I5, (n, 1))
    for _ in range(3):
        F = F + 0.04 * rng.standard_normal((n, 5))
        F[:, 3] -= 0.05
        upd = MAT.update(F, state, tangent=False)
        assert not upd.failed.any()
        state = upd.state
    F = F + 0.02 * rng.standard_normal((n, 5))
    F[:, 3] -= 0.03
    upd, err = check(MAT, F, state)
    assert upd.plastic.mean() > 0.8


def test_tension_and_dilatancy(rng):
    """Plastic in hydrostatic tension (cap at -p_t, eps_v_p decreasing) and with nu_p < 0."""
    prm = FoamParameters(nu_p=-0.3, k_t=0.5)
    mat = CrushableFoam(prm, analytic_hardening(prm))
    n = 10
    F = I5 * 1.02 + 0.005 * rng.standard_normal((n, 5))
    upd, _ = check(mat, F, mat.initial_state(n), expect_plastic=True)
    assert np.all(upd.state.eps_v_p < 0)


def test_nearly_repeated_eigenvalues(rng):
    """b^e_tr with (nearly) equal in-plane eigenvalues: the series branch of ln b."""
    n = 16
    F = np.zeros((n, 5))
    for i, delta in enumerate(np.geomspace(1e-12, 1e-2, n)):
        Q = rotation(rng.uniform(0, np.pi))
        U = np.diag([0.9, 0.9 * (1 + delta)])
        F[i, :4] = (Q @ U).reshape(-1)
        F[i, 4] = 0.92
    state = MAT.initial_state(n)
    check(MAT, F, state, expect_plastic=True)
    # elastic as well
    Fe = F.copy()
    for i, delta in enumerate(np.geomspace(1e-12, 1e-3, n)):
        Fe[i, :4] = (rotation(rng.uniform(0, np.pi)) @ np.diag([0.999, 0.999 * (1 + delta)])).reshape(-1)
    Fe[:, 4] = 0.999
    check(MAT, Fe, state, expect_plastic=False)
    # exactly repeated (pure rotation times a dilatation)
    Fr = apply_rotation(rotation(0.3), np.tile(I5 * 0.995, (1, 1)))
    check(Hencky(FoamParameters()), Fr, MAT.initial_state(1))


def test_large_strains(rng):
    """ln lam down to -1.5, simple shear gamma = 1.5, large rotations."""
    n = 12
    F = np.zeros((n, 5))
    for i in range(n):
        lz = np.exp(rng.uniform(-1.5, -0.5))
        lr = np.exp(rng.uniform(-0.3, 0.3))
        U = np.array([[lr, rng.uniform(-1.5, 1.5)], [0.0, lz]])
        F[i, :4] = (rotation(rng.uniform(0, 2 * np.pi)) @ U).reshape(-1)
        F[i, 4] = lr
    upd, _ = check(MAT, F, MAT.initial_state(n), expect_plastic=True)
    # second large step from those states
    F2 = F.copy()
    F2[:, 3] *= 0.8
    check(MAT, F2, upd.state)


def test_full_density_clamp(rng):
    """rho0/J > 1: the moduli stop depending on J (rho* = 1)."""
    prm = FoamParameters(rho_rel=0.6)
    mat = CrushableFoam(prm, analytic_hardening(prm))
    n = 6
    F = np.tile([0.8, 0.0, 0.0, 0.5, 0.8], (n, 1)) + 0.01 * rng.standard_normal((n, 5))
    upd, _ = check(mat, F, mat.initial_state(n))
    assert np.all(upd.state.rho_rel == 1.0)


def test_hencky_tangent(rng):
    mat = Hencky(FoamParameters())
    n = 20
    F = I5 + 0.3 * rng.uniform(-1, 1, (n, 5))
    F[:, [0, 3, 4]] = np.abs(F[:, [0, 3, 4]]) + 0.3
    upd, _ = check(mat, F, mat.initial_state(n), expect_plastic=False)
    # from a deformed committed state
    check(mat, F + 0.05 * rng.standard_normal((n, 5)), upd.state)


def test_table_hardening_and_nu_p_half(rng):
    prm = FoamParameters(nu_p=0.5)
    tab = table_hardening(prm, eps_a_p=[0.0, 0.5, 1.0], sigma_c=[prm.sigma_c0, 0.1, 0.2])
    mat = CrushableFoam(prm, tab)
    n = 10
    F = I5 * 0.999 + 0.0003 * rng.standard_normal((n, 5))   # -p_t < p_tr < p_c0 ...
    F[:, 1] += 0.1                                         # deviatoric: admissible for beta = 0
    check(mat, F, mat.initial_state(n), expect_plastic=True)
    prm = FoamParameters(nu_p=0.2)
    tab = table_hardening(prm, eps_v_p=[0.0, 0.2, 0.5, 1.0], p_c=[prm.p_c0, 0.05, 0.07, 0.2])
    mat = CrushableFoam(prm, tab)
    F = I5 + 0.02 * rng.standard_normal((n, 5))
    F[:, 3] -= 0.3
    check(mat, F, mat.initial_state(n), expect_plastic=True)


def test_log_sym2_against_eigh(rng):
    n = 200
    lam = np.exp(rng.uniform(-3, 3, (n, 2)))
    lam[:50, 1] = lam[:50, 0] * (1 + np.geomspace(1e-14, 1e-1, 50))   # nearly repeated
    lam[50, 1] = lam[50, 0]                                              # repeated
    th = rng.uniform(0, np.pi, n)
    c, s = np.cos(th), np.sin(th)
    b11 = c * c * lam[:, 0] + s * s * lam[:, 1]
    b22 = s * s * lam[:, 0] + c * c * lam[:, 1]
    b12 = c * s * (lam[:, 0] - lam[:, 1])
    e11, e12, e22, L = log_sym2(b11, b12, b22, derivative=True)
    ref = np.empty((n, 3))
    for i in range(n):
        w, v = np.linalg.eigh(np.array([[b11[i], b12[i]], [b12[i], b22[i]]]))
        E = 0.5 * v @ np.diag(np.log(w)) @ v.T
        ref[i] = E[0, 0], E[0, 1], E[1, 1]
    got = np.stack([e11, e12, e22], axis=1)
    assert np.max(np.abs(got - ref)) < 1e-13 * 3
    # exp(2 eps) recovers b
    x11, x12, x22 = exp2_sym2(e11, e12, e22)
    assert np.allclose(np.stack([x11, x12, x22], 1), np.stack([b11, b12, b22], 1), rtol=1e-12, atol=0)
    # derivative against central differences in b
    h = 1e-7 * np.maximum(b11, b22)
    for jcol, (db11, db12, db22) in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1)]):
        p = log_sym2(b11 + h * db11, b12 + h * db12, b22 + h * db22)
        m = log_sym2(b11 - h * db11, b12 - h * db12, b22 - h * db22)
        fd = np.stack([(p[k] - m[k]) / (2 * h) for k in range(3)], axis=0)
        assert np.allclose(L[:, jcol], fd, rtol=1e-6, atol=1e-7 * np.abs(L).max())

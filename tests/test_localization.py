"""Rice's localization criterion: the acoustic tensor of dP/dF and its indicator."""

import numpy as np
import pytest

from foamfe.material import FoamParameters, Hencky, acoustic_quartic, ellipticity

IDX = {(0, 0): 0, (0, 1): 1, (1, 0): 2, (1, 1): 3}


def isotropic_tangent(lam: float, mu: float) -> np.ndarray:
    """(1, 5, 5) small-strain tangent lambda d_iJ d_kL + mu (d_ik d_JL + d_iL d_Jk)."""
    A = np.zeros((1, 5, 5))
    d = np.eye(2)
    for (i, J), a in IDX.items():
        for (k, L), b in IDX.items():
            A[0, a, b] = lam * d[i, J] * d[k, L] + mu * (d[i, k] * d[J, L] + d[i, L] * d[J, k])
    return A


def brute_force_det(A: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """det Q(theta) with Q_ik = A_iJkL N_J N_L formed entry by entry."""
    N = np.stack([np.cos(theta), np.sin(theta)])
    Q = np.zeros((len(A), len(theta), 2, 2))
    for (i, J), a in IDX.items():
        for (k, L), b in IDX.items():
            Q[:, :, i, k] += A[:, a, b, None] * N[J] * N[L]
    return np.linalg.det(Q)


def test_isotropic_elastic_acoustic_tensor_is_mu_times_the_p_wave_modulus():
    # Q = mu I + (lambda + mu) N N: det Q = mu (lambda + 2 mu) for every N
    lam, mu = 3.0, 1.7
    A = isotropic_tangent(lam, mu)
    theta = np.linspace(0, np.pi, 37)
    c, s = np.cos(theta), np.sin(theta)
    a = acoustic_quartic(A)[0]
    quartic = sum(a[j] * c ** (4 - j) * s ** j for j in range(5))
    np.testing.assert_allclose(quartic, mu * (lam + 2 * mu), rtol=1e-14)
    assert ellipticity(A)[0] == pytest.approx(1.0, abs=1e-14)


def test_hencky_tangent_at_rest_is_the_isotropic_one():
    prm = FoamParameters()
    mat = Hencky(prm)
    upd = mat.update(np.array([[1.0, 0.0, 0.0, 1.0, 1.0]]), mat.initial_state(1))
    E = mat.youngs_modulus(np.array([prm.rho_rel]))[0]
    mu, lam = E / (2 * (1 + prm.nu)), E * prm.nu / ((1 + prm.nu) * (1 - 2 * prm.nu))
    theta = np.linspace(0, np.pi, 19)
    np.testing.assert_allclose(brute_force_det(upd.A, theta), mu * (lam + 2 * mu), rtol=1e-9)
    assert ellipticity(upd.A)[0] == pytest.approx(1.0, abs=1e-9)


def test_quartic_coefficients_match_the_determinant_of_random_tangents():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((50, 5, 5))
    theta = rng.uniform(0, 2 * np.pi, 23)
    c, s = np.cos(theta), np.sin(theta)
    a = acoustic_quartic(A)
    quartic = sum(a[:, j, None] * c ** (4 - j) * s ** j for j in range(5))
    np.testing.assert_allclose(quartic, brute_force_det(A, theta), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("k, lost", [(-2.0, False), (-6.5, True)])
def test_softened_axial_stiffness_loses_ellipticity_at_the_critical_value(k, lost):
    # A_RRRR + k: det Q(N = e_R) = mu (lambda + 2 mu + k), negative below k = -(lambda + 2 mu)
    lam, mu = 3.0, 1.7
    A = isotropic_tangent(lam, mu)
    A[0, 0, 0] += k
    d0 = brute_force_det(A, np.zeros(1))[0]
    assert d0 == pytest.approx(mu * (lam + 2 * mu + k), rel=1e-13)
    e = ellipticity(A)[0]
    assert (e <= 0) == lost
    # against a brute-force scan every 0.01 degree (the scale is the sampled maximum)
    fine = brute_force_det(A, np.linspace(0, np.pi, 18001))[0]
    scale = np.abs(brute_force_det(A, np.arange(36) * np.pi / 36)).max()
    assert e == pytest.approx(fine.min() / scale, abs=1e-6)


def test_refined_minimum_of_random_tangents_against_a_fine_scan():
    rng = np.random.default_rng(11)
    A = rng.standard_normal((200, 5, 5))
    fine = brute_force_det(A, np.linspace(0, np.pi, 7201))
    coarse = brute_force_det(A, np.arange(36) * np.pi / 36)
    low = fine.min(axis=1)
    exact = low / np.maximum(np.abs(coarse).max(axis=1), -low)
    e = ellipticity(A)
    err = np.abs(e - exact)
    assert np.median(err) < 1e-5 and err.max() < 1e-3, (np.median(err), err.max())
    assert e.min() >= -1.0  # the documented range, where det Q < 0 almost everywhere


def test_zero_tangent_is_reported_as_elliptic_not_nan():
    assert ellipticity(np.zeros((2, 5, 5))).tolist() == [1.0, 1.0]

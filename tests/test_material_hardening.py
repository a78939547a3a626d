"""Parameters and hardening laws: validation, conversion identities, PCHIP tables."""

import numpy as np
import pytest

from foamfe.material import (FoamParameters, analytic_hardening, pc_from_sigma, sigma_from_pc,
                             table_hardening)

PRM = FoamParameters()


def test_default_parameters_and_derived_values():
    k = 0.082034 / 0.040470
    assert PRM.k == pytest.approx(k, rel=1e-15)
    assert PRM.alpha == pytest.approx(3 * k / np.sqrt((3 * 0.1 + k) * (3 - k)), rel=1e-15)
    assert PRM.beta == pytest.approx(3 / np.sqrt(2), rel=1e-15)          # nu_p = 0
    assert PRM.p_t == pytest.approx(0.1 * 0.040470, rel=1e-15)
    assert PRM.E0 == pytest.approx(928.092 * 0.049 ** 1.54, rel=1e-15)
    assert 8.8 < PRM.E0 < 9.0                                          # SPEC: E ~ 8.9 MPa
    assert FoamParameters(nu_p=0.5).beta == 0.0


@pytest.mark.parametrize("field, value", [
    ("E_matrix", 0.0), ("c", -1.0), ("rho_rel", 0.0), ("rho_rel", 1.5), ("nu", 0.5),
    ("nu", -0.1), ("nu_p", -1.0), ("nu_p", 0.6), ("k_t", -0.1), ("p_c_min_fraction", 0.0),
    ("sigma_c0", 0.0), ("p_c0", -1.0), ("gamma", float("nan")),
])
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FoamParameters(**{field: value})


@pytest.mark.parametrize("sigma_c0", [3.0 * 0.040470, 3.5 * 0.040470])
def test_k_outside_the_ellipse_range_is_rejected(sigma_c0):
    with pytest.raises(ValueError, match="k"):
        FoamParameters(sigma_c0=sigma_c0)


def test_conversion_passes_through_the_initial_strengths():
    # alpha is defined so that the ellipse of p_c0 goes through (sigma_c0/3, sigma_c0)
    for kt in (0.0, 0.1, 0.5):
        prm = FoamParameters(k_t=kt)
        assert pc_from_sigma(prm, prm.sigma_c0)[0] == pytest.approx(prm.p_c0, rel=1e-14)
        assert sigma_from_pc(prm, prm.p_c0) == pytest.approx(prm.sigma_c0, rel=1e-14)


def test_conversion_inverse_derivative_and_yield_identity():
    prm = FoamParameters(k_t=0.3)
    s = np.linspace(0.01, 5.0, 200)
    pc, dpc = pc_from_sigma(prm, s)
    assert np.allclose(sigma_from_pc(prm, pc), s, rtol=1e-13)
    h = 1e-6
    fd = (pc_from_sigma(prm, s + h)[0] - pc_from_sigma(prm, s - h)[0]) / (2 * h)
    assert np.allclose(dpc, fd, rtol=1e-8)
    for tension in (False, True):
        sig = sigma_from_pc(prm, pc, tension=tension)
        p = -sig / 3 if tension else sig / 3
        phi = sig ** 2 / prm.alpha ** 2 + (p + prm.p_t) * (p - pc)
        assert np.max(np.abs(phi) / pc ** 2) < 1e-13


def test_analytic_hardening_values_slope_and_clamp():
    hard = analytic_hardening(PRM)
    assert hard.p_c(0.0) == pytest.approx(PRM.p_c0, rel=1e-14)
    e = np.linspace(-0.5, 2.0, 301)
    pc, dpc = hard.p_c_and_slope(e)
    assert np.all(pc >= PRM.p_c_min)
    eps_a = e  # nu_p = 0: eps_v_p = eps_a_p
    sig = PRM.sigma_c0 + 0.05 * eps_a + 0.002 * (np.exp(eps_a / 0.25) - 1.0)
    free = pc_from_sigma(PRM, np.maximum(sig, 1e-12))[0] > PRM.p_c_min
    assert np.allclose(pc[free], pc_from_sigma(PRM, sig[free])[0], rtol=1e-14)
    h = 1e-7
    fd = (hard.p_c(e + h) - hard.p_c(e - h)) / (2 * h)
    inner = free & (np.abs(pc - PRM.p_c_min) > 1e-4)
    assert np.allclose(dpc[inner], fd[inner], rtol=1e-6)
    # strong dilatancy: clamped, zero slope
    assert hard.p_c(-5.0) == PRM.p_c_min and hard.dp_c(-5.0) == 0.0
    # absurd compaction stays finite
    assert np.isfinite(hard.p_c(1e4)) and np.isfinite(hard.dp_c(1e4))


def test_analytic_hardening_scales_with_nu_p():
    prm = FoamParameters(nu_p=0.2)
    hard = analytic_hardening(prm)
    ea = np.array([0.1, 0.5, 1.0])
    assert np.allclose(hard.p_c(0.6 * ea), pc_from_sigma(prm, hard.sigma_c(ea))[0], rtol=1e-14)
    prm5 = FoamParameters(nu_p=0.5)
    h5 = analytic_hardening(prm5)
    assert np.allclose(h5.p_c(np.array([-1.0, 0.0, 1.0])), prm5.p_c0, rtol=1e-14)


def test_table_pchip_monotone_and_linear_extrapolation():
    x = np.array([0.0, 0.1, 0.3, 0.6, 1.0, 1.5])
    y = np.array([0.04, 0.05, 0.052, 0.06, 0.12, 0.5])
    hard = table_hardening(PRM, eps_v_p=x, p_c=y)
    assert np.allclose(hard.p_c(x), y, rtol=1e-15)
    xx = np.linspace(0.0, 1.5, 2001)
    assert np.all(np.diff(hard.p_c(xx)) >= 0.0)            # monotone data, monotone curve
    # beyond the table: the last slope, exactly linear
    slope = hard.dp_c(1.5)
    far = np.array([1.6, 2.0, 3.0])
    assert np.allclose(hard.p_c(far), 0.5 + slope * (far - 1.5), rtol=1e-14)
    assert np.allclose(hard.dp_c(far), slope, rtol=1e-14)
    # below the table (dilatancy): first slope, then the clamp with zero slope
    s0 = hard.dp_c(0.0)
    assert hard.p_c(-0.01) == pytest.approx(0.04 - 0.01 * s0, rel=1e-14)
    assert hard.p_c(-10.0) == PRM.p_c_min and hard.dp_c(-10.0) == 0.0


def test_uniaxial_table_conversion_reproduces_analytic_hardening():
    for nu_p in (0.0, 0.2, 0.45):
        prm = FoamParameters(nu_p=nu_p)
        ana = analytic_hardening(prm)
        ea = np.linspace(0.0, 1.8, 37)
        tab = table_hardening(prm, eps_a_p=ea, sigma_c=ana.sigma_c(ea))
        ev = (1 - 2 * nu_p) * ea
        assert np.allclose(tab.p_c(ev), ana.p_c(ev), rtol=1e-14)
        assert np.allclose(tab.sigma_c(ea), ana.sigma_c(ea), rtol=1e-13)
        mid = 0.5 * (ev[1:] + ev[:-1])                      # interpolation error between points
        assert np.max(np.abs(tab.p_c(mid) / ana.p_c(mid) - 1)) < 2e-3


def test_uniaxial_table_with_nu_p_half_is_constant():
    prm = FoamParameters(nu_p=0.5)
    tab = table_hardening(prm, eps_a_p=[0.0, 0.5, 1.0], sigma_c=[prm.sigma_c0, 0.1, 0.2])
    assert np.allclose(tab.p_c(np.array([-1.0, 0.0, 2.0])), prm.p_c0, rtol=1e-14)


@pytest.mark.parametrize("kwargs, match", [
    (dict(eps_v_p=[0.0, 0.1]), "either"),
    (dict(eps_v_p=[0.0, 0.1], p_c=[0.04, 0.05], sigma_c=[1, 2]), "either"),
    (dict(eps_v_p=[0.0], p_c=[0.04]), "length"),
    (dict(eps_v_p=[0.0, 0.0], p_c=[0.04, 0.05]), "increasing"),
    (dict(eps_a_p=[0.0, 0.1], sigma_c=[0.08, -0.1]), "sigma_c"),
])
def test_table_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        table_hardening(PRM, **kwargs)

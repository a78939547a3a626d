"""Homogeneous paths through the return mapping vs the semi-analytic solutions (SPEC §7)."""

import numpy as np
import pytest
from scipy.linalg import logm

from foamfe.material import CrushableFoam, FoamParameters, Hencky, analytic_hardening, table_hardening
from foamfe.material.analytic import hydrostatic_solution, uniaxial_stress_solution
from foamfe.material.bench import throughput
from foamfe.material.paths import run_path

KEYS = ("stress", "p", "q", "eps_v_p", "rho_rel")


def max_rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("nu_p", [0.0, 0.2, 0.45])
def test_uniaxial_stress_matches_semi_analytic(nu_p):
    prm = FoamParameters(nu_p=nu_p)
    hard = analytic_hardening(prm)
    num = run_path(CrushableFoam(prm, hard), "uniaxial", -1.0, steps=60)
    ana = uniaxial_stress_solution(prm, hard, num["strain"])
    for key in KEYS:
        assert max_rel(num[key], ana[key]) <= 1e-8, key
    assert max_rel(np.log(num["lam_r"]), ana["lateral_strain"]) <= 1e-8
    assert ana["eps_a_p"][-1] > 0.9                      # deep into the plastic range
    assert np.all(np.diff(ana["eps_v_p"]) >= 0)


def test_uniaxial_nu_p_zero_stays_uniaxial():
    """tau_zz = -sigma_c(eps_a_p) and the lateral strain is elastic only; sigma_c is SPEC
    §1's curve written out here, independent of the hardening code."""
    prm = FoamParameters(nu_p=0.0)
    h, s_d, eps_d = 0.05, 0.002, 0.25
    hard = analytic_hardening(prm, h=h, s_d=s_d, eps_d=eps_d)
    num = run_path(CrushableFoam(prm, hard), "uniaxial", -1.0, steps=50)
    ana = uniaxial_stress_solution(prm, hard, num["strain"])
    pl = ana["eps_a_p"] > 0
    assert pl.sum() > 40
    # with nu_p = 0, eps_a_p = eps_v_p: the axial stress is the defining curve itself
    e = num["eps_v_p"][pl]
    sigma_c = prm.sigma_c0 + h * e + s_d * (np.exp(e / eps_d) - 1.0)
    assert np.allclose(num["stress"][pl], -sigma_c, rtol=1e-9)
    E = prm.youngs_modulus(num["rho_rel"])
    lateral_elastic = -prm.nu * num["stress"] / E
    assert np.allclose(np.log(num["lam_r"]), lateral_elastic, rtol=1e-8, atol=1e-14)


def test_uniaxial_nu_p_half_is_perfectly_plastic():
    prm = FoamParameters(nu_p=0.5)
    hard = analytic_hardening(prm)
    num = run_path(CrushableFoam(prm, hard), "uniaxial", -0.5, steps=25)
    ana = uniaxial_stress_solution(prm, hard, num["strain"])
    for key in ("stress", "p", "q", "rho_rel"):
        assert max_rel(num[key], ana[key]) <= 1e-8, key
    assert np.allclose(num["stress"][-5:], -prm.sigma_c0, rtol=1e-12)
    assert np.all(num["eps_v_p"] == 0.0)


def test_uniaxial_with_a_table():
    prm = FoamParameters(nu_p=0.1)
    hard = table_hardening(prm, eps_a_p=[0.0, 0.2, 0.5, 0.8, 1.2],
                           sigma_c=[prm.sigma_c0, 0.09, 0.1, 0.15, 0.4])
    num = run_path(CrushableFoam(prm, hard), "uniaxial", -1.2, steps=40)
    ana = uniaxial_stress_solution(prm, hard, num["strain"])
    for key in KEYS:
        assert max_rel(num[key], ana[key]) <= 1e-8, key


@pytest.mark.parametrize("nu_p", [0.0, 0.3])
def test_hydrostatic_compression_matches_semi_analytic(nu_p):
    prm = FoamParameters(nu_p=nu_p)
    hard = analytic_hardening(prm)
    num = run_path(CrushableFoam(prm, hard), "hydrostatic", -0.5, steps=50)   # ln J = -1.5
    ana = hydrostatic_solution(prm, hard, num["strain"])
    for key in ("stress", "p", "eps_v_p", "rho_rel"):
        assert max_rel(num[key], ana[key]) <= 1e-8, key
    assert np.max(num["q"]) <= 1e-12 * np.max(np.abs(num["p"]))
    # -ln J = p_c(eps_v_p)/K + eps_v_p on the plastic branch
    pl = ana["eps_v_p"] > 0
    E = prm.youngs_modulus(num["rho_rel"][pl])
    K = E / (3 * (1 - 2 * prm.nu))
    assert np.allclose(-3 * num["strain"][pl], hard.p_c(num["eps_v_p"][pl]) / K + num["eps_v_p"][pl], rtol=1e-10)


def test_hydrostatic_tension_caps_at_p_t():
    prm = FoamParameters()
    hard = analytic_hardening(prm)
    num = run_path(CrushableFoam(prm, hard), "hydrostatic", 0.05, steps=20)
    ana = hydrostatic_solution(prm, hard, num["strain"])
    for key in ("stress", "eps_v_p"):
        assert max_rel(num[key], ana[key]) <= 1e-8, key
    assert num["stress"][-1] == pytest.approx(prm.p_t, rel=1e-12)
    assert num["eps_v_p"][-1] < 0                          # dilatant


def test_simple_shear_hencky_against_logm():
    """Hencky simple shear: J = 1, tau = G ln b (ln b traceless); b from F = I + gamma e_r e_z."""
    prm = FoamParameters()
    mat = Hencky(prm)
    num = run_path(mat, "shear", 1.5, steps=15)
    G = prm.E0 / (2 * (1 + prm.nu))
    for g, tau in zip(num["strain"], num["stress"]):
        F = np.array([[1.0, g], [0.0, 1.0]])
        ref = G * logm(F @ F.T).real[0, 1]
        assert tau == pytest.approx(ref, rel=1e-12, abs=1e-15)
    assert np.allclose(num["rho_rel"], prm.rho_rel, rtol=1e-15)


def test_shear_through_the_foam_runs():
    prm = FoamParameters()
    num = run_path(CrushableFoam(prm), "shear", 0.5, steps=20)
    assert np.all(np.isfinite(num["stress"])) and num["eps_v_p"][-1] != 0.0


def test_run_path_errors():
    prm = FoamParameters(nu_p=0.5)
    mat = CrushableFoam(prm)
    with pytest.raises(ValueError, match="path"):
        run_path(mat, "torsion", 0.1)
    with pytest.raises(ValueError, match="steps"):
        run_path(mat, "shear", 0.1, steps=0)
    # nu_p = 0.5: no volumetric flow, hydrostatic compression beyond p_c fails
    with pytest.raises(RuntimeError, match="increment"):
        run_path(mat, "hydrostatic", -0.1, steps=10)
    with pytest.raises(ValueError, match="nu_p"):
        hydrostatic_solution(prm, analytic_hardening(prm), [-0.1])


def test_throughput_runs():
    assert throughput(n=2000, plastic=False, repeats=1) > 0
    assert throughput(n=2000, plastic=True, repeats=1) > 0


def test_uniaxial_path_of_any_material_the_neo_hookean():
    """run_path uses only the material contract: the Neo-Hookean solid (no foam
    parameters) in uniaxial stress to lam_z = 0.8 gives the nominal stress of the
    peer bench's independent solution (brentq on P_RR = 0), P_ZZ = tau_zz / lam_z."""
    from compare.bench_felupe import PROBLEM, uniaxial_exact
    from foamfe.material import NeoHooke

    num = run_path(NeoHooke(PROBLEM["mu"], PROBLEM["bulk"]), "uniaxial", np.log(0.8), steps=20)
    exact = -uniaxial_exact(0.2 * PROBLEM["height"]) / (np.pi * PROBLEM["radius"] ** 2)
    assert num["stress"][-1] / 0.8 == pytest.approx(exact, rel=1e-10)

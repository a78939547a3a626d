"""The optional Duvaut–Lions regularization of the foam (``relaxation_time`` η > 0).

Known answers: its two limits (r = dt/η → 0 is the elastic trial, r → ∞ the
rate-independent return), the backward-Euler relaxation of the overstress under a held
deformation, (1 + r)^-k after k steps, and the consistent tangent against central
differences.
"""

import numpy as np
import pytest

from foamfe.material import CrushableFoam, FoamParameters, Hencky, analytic_hardening

I5 = np.array([1.0, 0.0, 0.0, 1.0, 1.0])
PRM = FoamParameters()


def foam(eta: float, prm: FoamParameters = PRM, **hardening) -> CrushableFoam:
    return CrushableFoam(prm, analytic_hardening(prm, **hardening), relaxation_time=eta)


def loaded(n: int, rng) -> tuple[np.ndarray, object, np.ndarray]:
    """(F0, state at F0 from the rate-independent model, F1 loaded further)."""
    F0 = np.tile(I5, (n, 1))
    F0[:, 3] -= 0.10 + 0.05 * rng.random(n)
    F0[:, :4] += 0.02 * rng.standard_normal((n, 4))
    mat = foam(0.0)
    state = mat.update(F0, mat.initial_state(n), tangent=False).state
    F1 = F0.copy()
    F1[:, 3] -= 0.02
    F1[:, :4] += 0.005 * rng.standard_normal((n, 4))
    return F0, state, F1


def test_the_limits_are_the_trial_and_the_rate_independent_return():
    rng = np.random.default_rng(5)
    _, state, F1 = loaded(30, rng)
    inviscid = foam(0.0).update(F1, state, tangent=False)
    assert inviscid.plastic.all()
    elastic = Hencky(PRM).update(F1, state, tangent=False)  # the trial from the same state
    mat = foam(0.1)
    np.testing.assert_allclose(mat.update(F1, state, dt=None).P, inviscid.P, rtol=1e-14)
    np.testing.assert_allclose(mat.update(F1, state, dt=1e9).P, inviscid.P, rtol=1e-7,
                               atol=1e-9)
    np.testing.assert_allclose(mat.update(F1, state, dt=0.0).P, elastic.P, rtol=1e-13)
    # in between: (trial + r return) / (1 + r), the state too
    r = 0.7
    mid = mat.update(F1, state, dt=r * 0.1)
    np.testing.assert_allclose(mid.P, (elastic.P + r * inviscid.P) / (1 + r), rtol=1e-12)
    np.testing.assert_allclose(mid.state.eps_v_p, (state.eps_v_p + r * inviscid.state.eps_v_p)
                               / (1 + r), rtol=1e-12)


@pytest.mark.parametrize("eta, dt", [(0.1, 0.05), (0.01, 0.05), (1.0, 0.01)])
def test_consistent_tangent_against_central_differences(eta, dt):
    rng = np.random.default_rng(3)
    _, state, F1 = loaded(40, rng)
    mat = foam(eta)
    upd = mat.update(F1, state, tangent=True, dt=dt)
    assert upd.plastic.all()
    A = np.empty_like(upd.A)
    h = 1e-6
    for c in range(5):
        Fp, Fm = F1.copy(), F1.copy()
        Fp[:, c] += h
        Fm[:, c] -= h
        A[:, :, c] = (mat.update(Fp, state, False, dt).P - mat.update(Fm, state, False, dt).P) / (2 * h)
    err = np.linalg.norm(upd.A - A, axis=(1, 2)) / np.linalg.norm(A, axis=(1, 2))
    assert err.max() <= 1e-6, err.max()


def test_overstress_relaxes_geometrically_under_a_held_deformation():
    """A plateau (h = s_d = 0: p_c fixed) makes the return of any state between the
    trial and its return the same point, so holding F the overstress falls by 1/(1 + r)
    per step: after k steps (1 + r)^-k, i.e. exp(-t/η) as the steps shrink."""
    rng = np.random.default_rng(8)
    n, eta, dt = 12, 0.2, 0.05
    r = dt / eta
    F0 = np.tile(I5, (n, 1))
    F0[:, 3] -= 0.08 + 0.04 * rng.random(n)
    F0[:, :4] += 0.01 * rng.standard_normal((n, 4))
    mat = foam(eta, h=0.0, s_d=0.0)
    state = mat.update(F0, mat.initial_state(n), dt=dt).state
    limit = foam(0.0, h=0.0, s_d=0.0).update(F0, state).state.tau  # where it relaxes to
    over0 = state.tau - limit
    assert np.abs(over0).max() > 1e-3  # a real overstress (MPa)
    for k in range(1, 8):
        state = mat.update(F0, state, dt=dt).state
        np.testing.assert_allclose(state.tau - limit, over0 / (1 + r) ** k,
                                   atol=1e-12, rtol=1e-8)


def test_negative_relaxation_time_is_rejected():
    with pytest.raises(ValueError, match="relaxation_time"):
        foam(-1.0)


def test_the_case_key_reaches_the_material():
    from pathlib import Path

    from foamfe.case import build_material, load_case

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "indentation.toml",
                     overrides=["material.relaxation_time=1e-4"])
    assert build_material(case).relaxation_time == 1e-4

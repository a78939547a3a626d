"""Return mapping: consistency of the plastic state, objectivity, failure flags, fuzzing."""

import logging

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from foamfe.material import CrushableFoam, FoamParameters, Hencky, analytic_hardening

I5 = np.array([1.0, 0.0, 0.0, 1.0, 1.0])
PRM = FoamParameters()
MAT = CrushableFoam(PRM, analytic_hardening(PRM))
log = logging.getLogger(__name__)


def hencky_tau(prm, be, rho):
    """tau from b^e by an eigen-decomposition (independent of the closed-form code)."""
    E = prm.youngs_modulus(rho)
    K, G = E / (3 * (1 - 2 * prm.nu)), E / (2 * (1 + prm.nu))
    out = np.empty((be.shape[0], 4))
    for i, b in enumerate(be):
        w, v = np.linalg.eigh(np.array([[b[0], b[1]], [b[1], b[2]]]))
        e2 = 0.5 * v @ np.diag(np.log(w)) @ v.T
        e33 = 0.5 * np.log(b[3])
        tr = e2[0, 0] + e2[1, 1] + e33
        m = tr / 3
        k, g = K[i], G[i]
        out[i] = (k * tr + 2 * g * (e2[0, 0] - m), 2 * g * e2[0, 1], k * tr + 2 * g * (e2[1, 1] - m),
                  k * tr + 2 * g * (e33 - m))
    return out


def check_state(mat, F, upd, tol=1e-10):
    """Invariants of every non-failed point of an update."""
    prm = mat.params
    ok = ~upd.failed
    s = upd.state
    assert np.all(np.isfinite(upd.P))
    assert upd.A is None or np.all(np.isfinite(upd.A))
    for arr in (s.F, s.be, s.eps_v_p, s.tau, s.rho_rel):
        assert np.all(np.isfinite(arr))
    assert np.all((s.rho_rel[ok] > 0) & (s.rho_rel[ok] <= 1))
    pc = mat.hardening.p_c(s.eps_v_p)
    assert np.all(pc >= prm.p_c_min)
    phi = mat.yield_function(s.tau, s.eps_v_p) / prm.p_c0 ** 2
    # |Phi| <= tol p_c0^2 at ordinary stress levels; relative to the size of its terms
    # where the stresses are far above p_c0 (round-off of the squares)
    scale = np.maximum(1.0, (s.q ** 2 / prm.alpha ** 2 + (np.abs(s.p) + prm.p_t) * (np.abs(s.p) + pc)) / prm.p_c0 ** 2)
    assert np.all(phi[ok] <= tol * scale[ok])
    pl = ok & upd.plastic
    assert np.all(np.abs(phi[pl]) <= tol * scale[pl])
    # stored b^e and stress agree (Hencky law at the stored density)
    assert np.allclose(hencky_tau(prm, s.be[ok], s.rho_rel[ok]), s.tau[ok], rtol=1e-9, atol=1e-12)
    # F = F^e F^p: ln J = ln J^e + ln J^p = 1/2 ln det b^e - eps_v_p
    J = (s.F[:, 0] * s.F[:, 3] - s.F[:, 1] * s.F[:, 2]) * s.F[:, 4]
    lnJe = 0.5 * np.log((s.be[:, 0] * s.be[:, 2] - s.be[:, 1] ** 2) * s.be[:, 3])
    assert np.allclose(np.log(J[ok]), lnJe[ok] - s.eps_v_p[ok], rtol=1e-10, atol=1e-13)
    # P = tau F^-T
    Fm = s.F[:, :4].reshape(-1, 2, 2)
    tau2 = np.stack([s.tau[:, 0], s.tau[:, 1], s.tau[:, 1], s.tau[:, 2]], 1).reshape(-1, 2, 2)
    P2 = tau2 @ np.linalg.inv(Fm).transpose(0, 2, 1)
    assert np.allclose(upd.P[ok, :4], P2[ok].reshape(-1, 4), rtol=1e-12, atol=1e-15)
    return phi


def test_plastic_updates_satisfy_the_yield_condition():
    rng = np.random.default_rng(3)
    n = 400
    state = MAT.initial_state(n)
    F = np.tile(I5, (n, 1))
    seen = 0
    for _ in range(5):
        F = F + 0.05 * rng.standard_normal((n, 5))
        F[:, 3] -= 0.08
        upd = MAT.update(F, state)
        assert not upd.failed.any()
        check_state(MAT, F, upd)
        seen += upd.plastic.sum()
        state = upd.state
    assert seen > 1000


def test_update_is_pure():
    state = MAT.initial_state(5)
    copy = state.copy()
    F = np.tile(I5, (5, 1)) * 0.8
    MAT.update(F, state)
    for name in ("F", "be", "eps_v_p", "tau", "rho_rel"):
        assert np.array_equal(getattr(state, name), getattr(copy, name))


def test_elastic_unloading_stays_elastic():
    F = np.tile([1.0, 0.0, 0.0, 0.8, 1.0], (1, 1))
    up = MAT.update(F, MAT.initial_state(1))
    assert up.plastic[0]
    F2 = F.copy()
    F2[0, 3] = 0.8005         # a little unloading (0.005 re-yields in tension: weak foam)
    un = MAT.update(F2, up.state)
    assert not un.plastic[0]
    assert un.state.eps_v_p[0] == up.state.eps_v_p[0]
    assert abs(un.state.tau[0, 2]) < abs(up.state.tau[0, 2])
    check_state(MAT, F2, un)


def test_objectivity_superposed_rotation():
    rng = np.random.default_rng(5)
    n = 50
    F1 = I5 + 0.05 * rng.standard_normal((n, 5))
    F1[:, 3] -= 0.2
    F2 = F1 + 0.05 * rng.standard_normal((n, 5))
    F2[:, 3] -= 0.1
    ref1 = MAT.update(F1, MAT.initial_state(n))
    ref2 = MAT.update(F2, ref1.state)
    for theta in (0.3, 2.0):
        c, s = np.cos(theta), np.sin(theta)
        Q = np.array([[c, -s], [s, c]])

        def rot(F):
            out = F.copy()
            out[:, :4] = (Q @ F[:, :4].reshape(-1, 2, 2)).reshape(-1, 4)
            return out
        r1 = MAT.update(rot(F1), MAT.initial_state(n))
        r2 = MAT.update(rot(F2), r1.state)
        for a, b in ((ref1, r1), (ref2, r2)):
            assert np.array_equal(a.plastic, b.plastic)
            assert np.allclose(a.state.p, b.state.p, rtol=1e-12, atol=1e-15)
            assert np.allclose(a.state.q, b.state.q, rtol=1e-12, atol=1e-15)
            assert np.allclose(a.state.eps_v_p, b.state.eps_v_p, rtol=1e-12, atol=1e-15)
            t = a.state.tau
            tau2 = np.stack([t[:, 0], t[:, 1], t[:, 1], t[:, 2]], 1).reshape(-1, 2, 2)
            rt = (Q @ tau2 @ Q.T).reshape(-1, 4)
            assert np.allclose(b.state.tau[:, [0, 1, 2]], rt[:, [0, 1, 3]], rtol=1e-11, atol=1e-14)


def test_inadmissible_kinematics_is_flagged():
    F = np.array([[1.0, 0.0, 0.0, -0.5, 1.0],      # det F < 0
                  [1.0, 0.0, 0.0, 1.0, 0.0],       # F_TT = 0
                  [np.nan, 0.0, 0.0, 1.0, 1.0],
                  [np.inf, 0.0, 0.0, 1.0, 1.0],
                  [0.9, 0.0, 0.0, 0.9, 0.9]])
    state = MAT.initial_state(5)
    upd = MAT.update(F, state)
    assert upd.failed.tolist() == [True, True, True, True, False]
    assert np.all(np.isfinite(upd.P)) and np.all(np.isfinite(upd.A))
    assert np.array_equal(upd.state.F[:4], state.F[:4])     # committed state kept


def test_states_without_a_return_are_flagged():
    # nu_p = 0.5: no volumetric flow, hydrostatic compression beyond p_c has no return
    prm = FoamParameters(nu_p=0.5)
    mat = CrushableFoam(prm, analytic_hardening(prm))
    upd = mat.update(np.tile(I5 * 0.98, (2, 1)), mat.initial_state(2))
    assert upd.failed.all() and np.all(np.isfinite(upd.P)) and np.all(np.isfinite(upd.A))
    # k_t = 0: no tensile strength, hydrostatic tension has no return
    prm = FoamParameters(k_t=0.0)
    mat = CrushableFoam(prm, analytic_hardening(prm))
    upd = mat.update(np.tile(I5 * 1.01, (1, 1)), mat.initial_state(1))
    assert upd.failed.all()
    # ... but compression works with k_t = 0
    upd = mat.update(np.tile(I5 * 0.9, (1, 1)), mat.initial_state(1))
    assert not upd.failed.any() and upd.plastic.all()
    check_state(mat, None, upd)


def test_substepping_recovers_local_failures():
    """With a crippled local solver the single step fails; substeps recover it (a 70 %
    compression step: 3 local iterations are too few for it, enough for its substeps)."""
    weak = CrushableFoam(PRM, analytic_hardening(PRM), max_iter=3, substeps=(4, 16))
    F = np.tile([1.0, 0.1, 0.0, 0.3, 1.0], (3, 1))
    F[:, 1] += [0.0, 0.05, 0.1]
    single = weak.update_nosub(F, weak.initial_state(3))
    assert single.failed.all()
    upd = weak.update(F, weak.initial_state(3))
    assert not upd.failed.any() and upd.plastic.all()
    check_state(weak, F, upd)
    # tangent at recovered points: central differences of the substepped map
    ref = CrushableFoam(PRM, analytic_hardening(PRM), max_iter=3, substeps=(4, 16))
    h = 1e-6
    for c in range(5):
        Fp, Fm = F.copy(), F.copy()
        Fp[:, c] += h
        Fm[:, c] -= h
        fd = (ref.update(Fp, ref.initial_state(3), False).P - ref.update(Fm, ref.initial_state(3), False).P) / (2 * h)
        assert np.allclose(upd.A[:, :, c], fd, rtol=1e-5, atol=1e-6 * np.abs(upd.A).max())


def test_hencky_never_yields():
    mat = Hencky(PRM)
    upd = mat.update(np.tile(I5 * 0.5, (2, 1)), mat.initial_state(2))
    assert not upd.plastic.any() and not upd.failed.any()
    assert upd.state.eps_v_p.tolist() == [0.0, 0.0]


# -- fuzzing ------------------------------------------------------------------------------------

params_strategy = st.builds(
    FoamParameters,
    nu=st.floats(0.0, 0.45), nu_p=st.floats(-0.5, 0.5), k_t=st.floats(0.0, 1.0),
    sigma_c0=st.floats(0.03, 0.11), gamma=st.floats(1.0, 2.0), rho_rel=st.floats(0.03, 0.5),
)


@settings(max_examples=40, deadline=None)
@given(prm=params_strategy, seed=st.integers(0, 2 ** 31 - 1), size=st.floats(0.01, 0.2))
def test_fuzz_random_increments(prm, seed, size):
    """Random increments up to 20 % strain per step from random previous states: every
    point converges or is flagged; never NaN, never an unflagged state off the surface."""
    rng = np.random.default_rng(seed)
    mat = CrushableFoam(prm, analytic_hardening(prm))
    n = 64
    state = mat.initial_state(n)
    F = np.tile(I5, (n, 1))
    for _ in range(4):
        Fn = F + size * rng.uniform(-1, 1, (n, 5)) * np.maximum(1.0, np.abs(F))
        upd = mat.update(Fn, state)
        check_state(mat, Fn, upd)
        ok = ~upd.failed
        # commit the points that converged, keep the others where they were
        state.put(np.flatnonzero(ok), upd.state.take(ok))
        F = np.where(ok[:, None], Fn, F)


# -- step-size accuracy -------------------------------------------------------------------------

def test_step_size_accuracy_non_proportional(record_property):
    """One large increment vs 1000 substeps along compression followed by shear."""
    n = 1
    F0 = np.array([[1.0, 0.0, 0.0, 0.75, 1.0]])
    base = MAT.update(F0, MAT.initial_state(n)).state
    F1 = np.array([[1.05, 0.4, 0.0, 0.6, 1.05]])   # more compression, shear, lateral growth
    one = MAT.update(F1, base)
    st_ = base
    for k in range(1, 1001):
        upd = MAT.update(F0 + (F1 - F0) * k / 1000, st_, tangent=False)
        assert not upd.failed.any()
        st_ = upd.state
    fine = upd
    check_state(MAT, F1, fine)
    check_state(MAT, F1, one)
    err_tau = np.linalg.norm(one.state.tau - fine.state.tau) / np.linalg.norm(fine.state.tau)
    err_eps = abs(one.state.eps_v_p[0] - fine.state.eps_v_p[0]) / abs(fine.state.eps_v_p[0])
    log.info("one increment vs 1000 substeps: tau rel. error %.3e, eps_v_p rel. error %.3e",
             err_tau, err_eps)
    record_property("step_error_tau", err_tau)
    record_property("step_error_eps_v_p", err_eps)
    assert np.isfinite(err_tau) and np.isfinite(err_eps)
    # backward Euler along the path is first order: doubling the substeps halves the
    # error (measured against 4000 substeps: 0.0352, 0.0177, 0.0088, 0.0044 for 10, 20,
    # 40, 80; one increment 0.31)
    errors = []
    for n_sub in (10, 20, 40):
        st_ = base
        for k in range(1, n_sub + 1):
            st_ = MAT.update(F0 + (F1 - F0) * k / n_sub, st_, tangent=False).state
        errors.append(np.linalg.norm(st_.tau - fine.state.tau) / np.linalg.norm(fine.state.tau))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((rates > 0.9) & (rates < 1.1)), (errors, rates)
    assert 0.2 < err_tau < 0.4  # one increment: the measured 0.31, far outside the rate


def test_local_newton_ends_below_its_tolerance():
    """The last Newton step, taken once |r| <= STEP_TOL (no evaluation after it),
    leaves the residual at the tolerance 1e-13 of the loop, not at the acceptance 1e-10:
    quadratic convergence. Trial states spread over the ellipse's p range, beyond the
    cap and far outside it, on the compaction plateau and on the hardening branch."""
    from foamfe.material.returnmap import _scale, solve_local

    rng = np.random.default_rng(11)
    n = 20_000
    E = PRM.youngs_modulus(np.full(n, PRM.rho_rel))
    K, G = E / (3 * (1 - 2 * PRM.nu)), E / (2 * (1 + PRM.nu))
    p_tr = PRM.p_c0 * rng.uniform(-PRM.k_t, 20.0, n)
    q_tr = PRM.p_c0 * rng.uniform(0.0, 20.0, n) ** 2 / 4
    eps_n = rng.uniform(-0.2, 1.5, n)
    hard = analytic_hardening(PRM)
    trial = q_tr ** 2 / PRM.alpha ** 2 + (p_tr + PRM.p_t) * (p_tr - hard.p_c(eps_n)) > 0
    assert trial.mean() > 0.8
    sol = solve_local(*(v[trial] for v in (p_tr, q_tr, K, G, eps_n)), PRM, hard)
    ok = sol.converged
    assert ok.all()
    r = np.abs(sol.residual[ok]) / _scale(sol.p, sol.q, sol.p_c, PRM)[ok]
    assert r.max() <= 1e-13

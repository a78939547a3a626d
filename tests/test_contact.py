"""Rigid obstacles, contact and friction laws (foamfe.contact).

Known answers: hand-computed gaps/normals; consistent tangents against central finite
differences; Coulomb limits; Uzawa convergence on a problem with a closed-form answer.
"""

import numpy as np
import pytest

import foamfe.contact.laws as laws
from foamfe.contact import (ContactPair, Plate, Polyline, Punch, SlipHistory, Sphere,
                            auto_penalty, contact_response, facet_size)
from foamfe.geometry import cylinder
from foamfe.points import PointSet

S2 = np.sqrt(2.0)


# --------------------------------------------------------------------------- gaps
def check(proj, i, g, n, xbar, kappa):
    assert proj.g[i] == pytest.approx(g, abs=1e-12)
    np.testing.assert_allclose(proj.n[i], n, atol=1e-12)
    np.testing.assert_allclose(proj.xbar[i], xbar, atol=1e-12)
    assert proj.kappa[i] == kappa


def test_plate_gap_normal_and_motion():
    pl = Plate([0.0, 0.0], [0.0, 2.0], displacement=[1.0, 2.0])
    p = pl.project(np.array([[3.0, 2.0], [0.5, 1.0], [4.0, 0.5]]), t=0.5)  # plate at Z = 1
    check(p, 0, 1.0, [0, 1], [3, 1], 0.0)
    check(p, 1, 0.0, [0, 1], [0.5, 1], 0.0)
    check(p, 2, -0.5, [0, 1], [4, 1], 0.0)
    tilted = Plate([1.0, 1.0], [1.0, 1.0])
    p = tilted.project(np.array([[3.0, 3.0]]))
    check(p, 0, 2 * S2, [1 / S2, 1 / S2], [1, 1], 0.0)


def test_punch_face_fillet_side():
    pu = Punch(10.0, 2.0, [0.0, 50.0])
    th = -np.pi / 3
    e = np.array([np.cos(th), np.sin(th)])
    c = np.array([8.0, 52.0])
    x = np.array([[5.0, 48.0],       # below the flat face
                  [5.0, 50.5],       # penetrating the face
                  c + 3.0 * e,       # near the fillet, 1 mm away
                  c + 1.5 * e,       # inside the fillet
                  [12.0, 60.0],      # beside the side
                  [0.0, 49.0]])      # on the axis
    p = pu.project(x)
    check(p, 0, 2.0, [0, -1], [5, 50], 0.0)
    check(p, 1, -0.5, [0, -1], [5, 50], 0.0)
    check(p, 2, 1.0, e, c + 2 * e, 0.5)
    check(p, 3, -0.5, e, c + 2 * e, 0.5)
    check(p, 4, 2.0, [1, 0], [10, 60], 0.0)
    check(p, 5, 1.0, [0, -1], [0, 50], 0.0)
    # xi is continuous along the profile: side end, fillet, face start (xi = -R there)
    q = pu.project(np.array([[10.5, 52.0], [8.0 + 2.5 / S2, 52.0 - 2.5 / S2],
                             [8.0, 49.5], [3.0, 49.0]]))
    np.testing.assert_allclose(q.xi, [-8 - np.pi, -8 - np.pi / 2, -8, -3], atol=1e-12)
    # moved punch: tip at Z = 50 - 15 t
    check(Punch(10.0, 2.0, [0.0, 50.0], displacement=[0, -15]).project(
        np.array([[5.0, 40.0]]), t=0.5), 0, 2.5, [0, -1], [5, 42.5], 0.0)


def test_sharp_punch_corner():
    pu = Punch(10.0, 0.0, [0.0, 50.0])
    p = pu.project(np.array([[13.0, 46.0], [11.0, 55.0], [9.5, 50.1], [9.9, 49.0]]))
    check(p, 0, 5.0, [0.6, -0.8], [10, 50], np.inf)  # corner: n = (x - v)/|x - v|
    check(p, 1, 1.0, [1, 0], [10, 55], 0.0)
    check(p, 2, -0.1, [0, -1], [9.5, 50], 0.0)      # inside: nearest face wins
    check(p, 3, 1.0, [0, -1], [9.9, 50], 0.0)       # below the face, not the corner


def test_sphere_inside_outside():
    sp_ = Sphere([0.0, 60.0], 10.0, displacement=[0.0, -4.0])
    p = sp_.project(np.array([[6.0, 58.0], [0.0, 45.0], [8.0, 66.0]]), t=0.0)
    r40 = np.sqrt(40.0)
    e = np.array([6.0, -2.0]) / r40
    check(p, 0, r40 - 10, e, np.array([0, 60]) + 10 * e, 0.1)
    check(p, 1, 5.0, [0, -1], [0, 50], 0.1)
    check(p, 2, 0.0, [0.8, 0.6], [8, 66], 0.1)
    p = sp_.project(np.array([[0.0, 45.0]]), t=0.5)  # centre at Z = 58
    check(p, 0, 3.0, [0, -1], [0, 48], 0.1)


def test_polyline_corners_rays_and_sides():
    convex = Polyline([[0.0, 10.0], [10.0, 10.0], [10.0, 0.0]])  # body above / right
    p = convex.project(np.array([[13.0, 14.0], [5.0, 12.0], [12.0, 5.0], [9.0, 8.0],
                                 [-5.0, 11.0], [11.0, -7.0]]))
    check(p, 0, 5.0, [0.6, 0.8], [10, 10], np.inf)
    check(p, 1, 2.0, [0, 1], [5, 10], 0.0)
    check(p, 2, 2.0, [1, 0], [10, 5], 0.0)
    check(p, 3, -1.0, [1, 0], [10, 8], 0.0)
    check(p, 4, 1.0, [0, 1], [-5, 10], 0.0)    # first segment continued as a ray
    check(p, 5, 1.0, [1, 0], [10, -7], 0.0)    # last segment continued as a ray
    np.testing.assert_allclose(p.xi[:3], [10, 5, 15])
    concave = Polyline([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # body in the corner
    p = concave.project(np.array([[8.0, 1.0], [9.0, 4.0], [11.0, -1.0]]))
    check(p, 0, 1.0, [0, 1], [8, 0], 0.0)
    check(p, 1, 1.0, [-1, 0], [10, 4], 0.0)
    check(p, 2, -S2, [-1 / S2, 1 / S2], [10, 0], -np.inf)  # inside, nearest = corner
    # the same profile listed backwards with the body on its right
    right = Polyline([[10.0, 10.0], [10.0, 0.0], [0.0, 0.0]], side="right")
    q = right.project(np.array([[8.0, 1.0], [9.0, 4.0], [11.0, -1.0]]))
    np.testing.assert_allclose(q.g, p.g, atol=1e-12)
    np.testing.assert_allclose(q.n, p.n, atol=1e-12)


@pytest.mark.parametrize("bad", [
    lambda: Plate([0, 0], [0, 0]), lambda: Sphere([1.0, 0], 1.0),
    lambda: Sphere([0, 0], 0.0), lambda: Punch(2.0, 2.0, [0, 0]),
    lambda: Punch(2.0, 0.5, [1.0, 0]), lambda: Polyline([[0, 0]]),
    lambda: Polyline([[0, 0], [0, 0], [1, 0]]), lambda: Polyline([[0, 0], [1, 0]], "up"),
    lambda: Plate([0, 0], [0, 1], friction=-0.1)])
def test_invalid_obstacles_rejected(bad):
    with pytest.raises(ValueError):
        bad()


# ------------------------------------------------------------ consistent tangent
def fd_tangent(fun, x, h=1e-6):
    """Central differences of f(x) (n, 2) point by point: K[p, a, b] = df_a/dx_b."""
    K = np.zeros((len(x), 2, 2))
    for b in range(2):
        dx = np.zeros_like(x)
        dx[:, b] = h
        K[:, :, b] = (fun(x + dx) - fun(x - dx)) / (2 * h)
    return K


def rel_err(K, Kfd):
    return np.linalg.norm(K - Kfd, axis=(1, 2)) / np.linalg.norm(Kfd, axis=(1, 2))


def obstacle_cases():
    """(obstacle, t, points near it) away from the kinks of the projection."""
    rng = np.random.default_rng(3)
    th = rng.uniform(0.15, 1.4, 6)  # angle from the top of the sphere
    sph = Sphere([0.0, 60.0], 10.0, displacement=[0.0, -2.0], friction=0.3)
    sph_x = np.column_stack([np.sin(th), np.cos(th)]) * rng.uniform(9.7, 10.4, 6)[:, None]
    fil = rng.uniform(-1.45, -0.12, 4)
    fil_x = np.array([8.0, 51.0]) + rng.uniform(1.6, 2.5, 4)[:, None] * np.column_stack(
        [np.cos(fil), np.sin(fil)])
    punch_x = np.vstack([fil_x, [[3.0, 48.8], [5.0, 49.3], [10.4, 56.0], [9.8, 55.0]]])
    corner = np.array([10.0, 49.0]) + 0.7 * np.array([[0.8, -0.6], [0.3, -0.95]])
    return [
        (Plate([0.0, 0.0], [0.6, 0.8], displacement=[0.3, -0.4], friction=0.3), 0.5,
         rng.uniform(-1, 1, (5, 2))),
        (sph, 0.5, sph_x + [0.0, 59.0]),
        (Punch(10.0, 2.0, [0.0, 49.0], friction=0.3), 0.0, punch_x),
        (Punch(10.0, 0.0, [0.0, 49.0], friction=0.3), 0.0,
         np.vstack([corner, [[5.0, 48.5], [10.6, 53.0]]])),
        (Polyline([[0.0, 10.0], [10.0, 10.0], [14.0, 2.0], [20.0, 4.0]], friction=0.3),
         0.0, np.array([[5.0, 10.4], [11.5, 11.2], [12.0, 5.0], [13.5, 2.0], [14.3, 2.2],
                        [17.0, 3.5], [14.0, 1.5]])),
    ]


@pytest.mark.parametrize("regime", ["normal", "stick", "slip"])
@pytest.mark.parametrize("case", range(5))
def test_tangent_matches_finite_differences(case, regime):
    obs, t, x = obstacle_cases()[case]
    n = len(x)
    proj = obs.project(x, t)
    eps_N, eps_T = 10.0, 5.0
    lam = eps_N * (proj.g + 2.0) + 20.0  # t_N = 40 MPa, large: curvature terms matter
    if regime == "normal":
        obs.friction, hist = 0.0, None
    else:
        xi0 = proj.xi - np.where(np.arange(n) % 2, 0.4, -0.4)
        tT0 = np.where(regime == "stick", 3.0, 20.0) * np.where(np.arange(n) % 3, 1, -1)
        hist = SlipHistory(xi0, tT0.astype(float))

    def response(y):
        return contact_response(obs, y, t, lam, eps_N, eps_T, hist)

    r = response(x)
    assert r.active.all()
    if regime != "normal":
        assert (r.slip == (regime == "slip")).all()
    Kfd = fd_tangent(lambda y: response(y).f, x)
    err = rel_err(r.K, Kfd)
    assert err.max() <= 1e-6, err
    if regime == "slip":
        assert not np.allclose(r.K, np.transpose(r.K, (0, 2, 1)))  # non-symmetric


def test_finite_difference_check_detects_a_missing_geometric_term(monkeypatch):
    """The tangent test is not vacuous: dropping the normal's rotation fails it."""
    monkeypatch.setenv("FOAMFE_KERNELS", "numpy")   # patches the numpy implementation
    obs, t, x = obstacle_cases()[1]
    obs.friction = 0.0
    lam = 10.0 * (obs.project(x, t).g + 2.0) + 20.0
    Kfd = fd_tangent(lambda y: contact_response(obs, y, t, lam, 10.0).f, x)
    monkeypatch.setattr(laws, "normal_rate", lambda k, g: np.zeros_like(g))
    K = contact_response(obs, x, t, lam, 10.0).K
    assert rel_err(K, Kfd).min() > 1e-2


# ---------------------------------------------------------------------- Coulomb
def test_coulomb_slip_limit_stick_and_frictionless():
    pl = Plate([0.0, 0.0], [0.0, -1.0], friction=0.2)  # body below, tau = (-1, 0)
    x = np.array([[1.0, 0.01], [2.0, 0.01], [3.0, 0.01]])
    proj = pl.project(x)
    hist = SlipHistory(proj.xi - np.array([0.01, 1.0, -1.0]), np.zeros(3))
    r = contact_response(pl, x, 0.0, 0.0, 1000.0, 100.0, hist)
    t_N = 1000.0 * 0.01
    np.testing.assert_allclose(r.t_N, t_N)
    # point 0 sticks: t_T = eps_T * dxi = 1 < mu t_N = 2; points 1, 2 slide
    np.testing.assert_array_equal(r.slip, [False, True, True])
    np.testing.assert_allclose(r.t_T, [1.0, 2.0, -2.0])
    tangential = r.f @ np.array([-1.0, 0.0])  # component along tau
    np.testing.assert_allclose(np.abs(tangential), [1.0, 0.2 * t_N, 0.2 * t_N])
    np.testing.assert_allclose(r.f[:, 1], -t_N)
    # force opposes the slip of the body: xi grew (body moved along +tau) -> f.tau < 0
    assert tangential[1] < 0 < tangential[2]
    # frictionless: no tangential force, no friction work (history ignored)
    pl.friction = 0.0
    r0 = contact_response(pl, x, 0.0, 0.0, 1000.0, 100.0, hist)
    np.testing.assert_allclose(r0.f[:, 0], 0.0, atol=0)
    assert not r0.slip.any() and not r0.t_T.any()
    np.testing.assert_allclose(r0.K[:, 0, :], 0.0, atol=0)


def test_sliding_history_over_steps():
    """A point pressed on a plate and dragged along it: t_T grows by eps_T * slip
    while sticking, then stays at mu t_N; it resets after separation."""
    pl = Plate([0.0, 0.0], [0.0, 1.0], friction=0.25)  # tau = (1, 0)
    eps_N, eps_T, mu = 100.0, 10.0, 0.25
    hist = SlipHistory.initial(1)
    t_T = []
    for k in range(8):
        x = np.array([[0.01 * k, -0.02]])  # penetration 0.02 -> t_N = 2, limit 0.5
        r = contact_response(pl, x, 0.0, 0.0, eps_N, eps_T, hist)
        hist = r.history
        t_T.append(r.t_T[0])
    cap = mu * eps_N * 0.02   # mu t_N = 0.5
    # first contact at k = 0 starts at zero; then +eps_T * 0.01 = 0.1 per step, capped
    np.testing.assert_allclose(t_T, [0, 0.1, 0.2, 0.3, 0.4, cap, cap, cap])
    r = contact_response(pl, np.array([[-0.05, -0.02]]), 0.0, 0.0, eps_N, eps_T, hist)
    assert r.t_T[0] == pytest.approx(-cap) and r.slip[0]  # 0.12 mm back: slides
    r = contact_response(pl, np.array([[0.066, -0.02]]), 0.0, 0.0, eps_N, eps_T, hist)
    assert r.t_T[0] == pytest.approx(cap - eps_T * 0.004) and not r.slip[0]  # stick
    apart = contact_response(pl, np.array([[0.7, 0.5]]), 0.0, 0.0, eps_N, eps_T, hist)
    assert np.isnan(apart.history.xi[0]) and apart.history.t_T[0] == 0


def test_far_points_inactive_and_skipped(monkeypatch):
    monkeypatch.setenv("FOAMFE_KERNELS", "numpy")   # spies on the numpy implementation
    seen = []
    real = laws._law
    monkeypatch.setattr(laws, "_law", lambda p, *a: seen.append(len(p.g)) or real(p, *a))
    pu = Punch(10.0, 2.0, [0.0, 50.0], friction=0.1)
    x = np.array([[5.0, 50.1], [5.0, 40.0], [30.0, 10.0], [9.0, 50.5]])
    r = contact_response(pu, x, 0.0, 0.0, 100.0, 10.0, SlipHistory.initial(4),
                         np.ones(4))
    np.testing.assert_array_equal(r.active, [True, False, False, True])
    assert seen == [2]  # the law only ran on the two touching points
    assert not r.f[1:3].any() and not r.K[1:3].any()
    seen.clear()
    r = contact_response(pu, x[1:3], 0.0, 0.0, 100.0, 10.0, weight=np.ones(2))
    assert seen == [] and r.load == 0.0  # nobody touches: no law evaluation at all
    # a positive multiplier keeps a point active while apart (augmented Lagrangian)
    r = contact_response(pu, x[[1]], 0.0, 1500.0, 100.0)
    assert r.active[0] and r.t_N[0] == pytest.approx(500.0)


# ----------------------------------------------------- reaction, ALM, assembly
def test_reaction_and_load_sign():
    top = Plate([0.0, 10.0], [0.0, -1.0], displacement=[0.0, -3.0])
    x = np.array([[1.0, 9.9], [2.0, 9.8], [3.0, 9.0]])  # plate at Z = 9.7 at t = 0.1
    w = np.array([2.0, 3.0, 4.0])
    r = contact_response(top, x, 0.1, 0.0, 50.0, 0.0, weight=w)
    P = 50.0 * (0.2 * 2.0 + 0.1 * 3.0)  # the third point is apart
    np.testing.assert_allclose(r.reaction, [0.0, P])  # the body pushes the plate up
    assert r.load == pytest.approx(P)  # the plate pushes down along its motion: > 0
    bottom = Plate([0.0, 0.0], [0.0, 1.0])  # fixed: load along its normal
    r = contact_response(bottom, np.array([[1.0, -0.1]]), 0.0, 0.0, 50.0, weight=[2.0])
    assert r.load == pytest.approx(10.0)


def test_augmented_lagrangian_removes_penetration():
    """A point pushed by a spring of stiffness k with force P onto a plate: the exact
    answer is g = 0 and t_N w = P; Uzawa with any penalty converges to it."""
    k, P, w, eps = 40.0, 60.0, 0.5, 100.0  # free end would sink to z = -0.5
    pl = Plate([0.0, 0.0], [0.0, 1.0])
    lam, z = 0.0, 1.0
    for it in range(200):
        for _ in range(20):  # Newton on k (z - 1) + P - t_N w = 0 for the height z
            r = contact_response(pl, np.array([[0.0, z]]), 0.0, lam, eps, weight=[w])
            res = k * (z - 1.0) + P - r.f[0, 1] * w
            z -= res / (k - r.K[0, 1, 1] * w)
        if laws.augmentation_converged(r, lam, eps, tol_gap=1e-10):
            break
        lam = laws.update_multipliers(r)
    assert it < 200 and abs(z) < 1e-10
    assert r.t_N[0] * w == pytest.approx(P - k, rel=1e-9)  # plate carries P - k * 1
    assert r.load == pytest.approx(P - k, rel=1e-9)


def boundary_points():
    """Gauss points on the top edge of a small TRI6 mesh with quadratic edge shape
    functions (an honest point set; any N works for the assembly identity)."""
    mesh = cylinder(3.0, 2.0, 3, 2)
    e = mesh.edges["top"]
    s = np.array([0.2, 0.5, 0.8])
    N1 = np.column_stack([(1 - s) * (1 - 2 * s), s * (2 * s - 1), 4 * s * (1 - s)])
    a, b = mesh.nodes[e[:, 0]], mesh.nodes[e[:, 1]]
    X = (a[:, None] * (1 - s)[None, :, None] + b[:, None] * s[None, :, None]).reshape(-1, 2)
    nodes = np.repeat(e, 3, axis=0)
    N = np.tile(N1, (len(e), 1))
    w = 2 * np.pi * X[:, 0] * np.repeat(facet_size(mesh, "top"), 3) / 3
    zero = np.zeros_like(N)
    return mesh, PointSet(X[:, 0], X[:, 1], w, nodes, N, zero, zero,
                          np.repeat(np.arange(len(e)), 3), 3)


def test_assembled_tangent_matches_finite_differences():
    mesh, pts = boundary_points()
    ndofs = mesh.ndofs
    sph = Sphere([0.0, 4.3], 2.0, displacement=[0.0, -0.5], friction=0.2)
    rng = np.random.default_rng(0)
    u = 0.01 * rng.standard_normal(ndofs)
    pair = ContactPair(sph, pts, *auto_penalty(8.9, facet_size(mesh, "top")[pts.cell]))
    x = pts.X + pts.interpolate(u)
    prj = sph.project(x, 1.0)
    pair.history = SlipHistory(prj.xi - np.where(x[:, 0] > 0.6, 0.3, 0.001),
                               np.zeros(pts.size))
    r = pair.evaluate(u, 1.0)
    assert 0 < r.active.sum() < pts.size and r.slip.any() and (r.active & ~r.slip).any()
    f, K = pair.assemble(r, ndofs)
    dofs = np.unique(2 * pts.nodes[r.active][:, :, None] + np.arange(2))
    h = 1e-7
    for j in dofs:
        du = np.zeros(ndofs)
        du[j] = h
        col = (pair.assemble(pair.evaluate(u + du, 1.0), ndofs)[0]
               - pair.assemble(pair.evaluate(u - du, 1.0), ndofs)[0]) / (2 * h)
        assert np.linalg.norm(K[:, j].toarray().ravel() - col) <= 1e-6 * np.linalg.norm(col)
    # the nodal forces add up to the load on the curve
    assert -f[1::2].sum() == pytest.approx(r.load, rel=1e-12)
    assert r.load > 0


def test_pair_commit_and_rollback():
    mesh, pts = boundary_points()
    pair = ContactPair(Plate([0.0, 2.0], [0.0, -1.0], friction=0.1), pts, 100.0, 10.0)
    u = np.zeros(mesh.ndofs)
    u[1::2] = 0.01  # push everything 0.01 into the plate
    r = pair.evaluate(u, 0.0)
    assert r.active.all() and not pair.augment(r, tol_gap=1e-3)
    np.testing.assert_allclose(pair.lam, 1.0)
    pair.rollback()
    assert not pair.lam.any() and np.isnan(pair.history.xi).all()
    pair.commit(r)
    np.testing.assert_allclose(pair.lam, 1.0)
    assert np.isfinite(pair.history.xi).all()
    saved = pair.checkpoint()
    other = ContactPair(pair.obstacle, pts, 100.0, 10.0)
    other.restore(saved)
    np.testing.assert_array_equal(other.lam, pair.lam)
    np.testing.assert_array_equal(other.history.xi, pair.history.xi)
    np.testing.assert_array_equal(other.evaluate(u, 0.0).f, pair.evaluate(u, 0.0).f)


def test_auto_penalty():
    eN, eT = auto_penalty(np.array([8.9, 2.0]), np.array([2.5, 0.5]))
    np.testing.assert_allclose(eN, [10 * 8.9 / 2.5, 40.0])
    np.testing.assert_allclose(eT, 0.1 * eN)
    with pytest.raises(ValueError):
        auto_penalty(0.0, 1.0)


def test_term_rollback_restores_the_converged_response():
    """After a failed trial the term reports the last converged step again: its load
    and contact pressure are what a stopped run's curve and last snapshot show."""
    from foamfe.contact.term import ContactTerm

    mesh, pts = boundary_points()
    term = ContactTerm("top", Plate([0.0, 2.0], [0.0, -1.0]), pts, 100.0, 10.0, 1e-3)
    y = np.zeros((pts.size, 2))
    y[:, 1] = 0.01
    term.evaluate(y, 0.0)
    term.commit()
    load, t_N = term.load(), term.response.t_N.copy()
    assert load > 0
    term.evaluate(3 * y, 0.0)  # a trial that fails
    assert term.load() > 2 * load
    term.rollback()
    assert term.load() == load
    np.testing.assert_array_equal(term.response.t_N, t_N)



def test_the_augmentation_and_commit_belong_to_the_accepted_iterate():
    """Newton may accept another iterate than the last one evaluated (a rejected
    line-search trial, the best of a stagnating solve): the term's augmentation test,
    multipliers and committed history are then those of the accepted (y, t)."""
    from foamfe.contact.term import ContactTerm

    mesh, pts = boundary_points()

    def term():
        return ContactTerm("top", Plate([0.0, 2.0], [0.0, -1.0]), pts, 100.0, 10.0, 1e-3)

    y = np.zeros((pts.size, 2))
    y[:, 1] = 0.01
    accepted, other = term(), term()
    accepted.evaluate(y, 0.0)
    other.evaluate(3 * y, 0.0)     # the last evaluation was a trial elsewhere
    assert other.augment(y, 0.0) == accepted.augment(y, 0.0)
    np.testing.assert_array_equal(other.pair.lam, accepted.pair.lam)
    other.commit()
    accepted.commit()
    assert other.load() == accepted.load() > 0
    np.testing.assert_array_equal(other.pair.lam, accepted.pair.lam)

# ------------------------------------------------------------- compiled kernel
def _both(monkeypatch, *args, **kw):
    """contact_response compiled and with numpy, on the same arguments."""
    monkeypatch.delenv("FOAMFE_KERNELS", raising=False)
    compiled = contact_response(*args, **kw)
    monkeypatch.setenv("FOAMFE_KERNELS", "numpy")
    reference = contact_response(*args, **kw)
    monkeypatch.delenv("FOAMFE_KERNELS")
    return compiled, reference


@pytest.mark.parametrize("case", range(5))
def test_compiled_contact_equals_numpy(monkeypatch, case):
    """Every field of the response, on points around each obstacle (apart, touching
    with a multiplier, penetrating; on segments, arcs, corners and at a vertex), with
    a history that sticks, slips and starts fresh; and the same errors."""
    pytest.importorskip("numba")
    obs, t, x = obstacle_cases()[case]
    rng = np.random.default_rng(case)
    x = np.vstack([x, x + rng.normal(0.0, 1.5, x.shape), obs.project(x[:1], t).xbar])
    n = len(x)
    proj = obs.project(x, t)
    eps_N, eps_T = rng.uniform(5.0, 20.0, n), rng.uniform(1.0, 5.0, n)
    lam = np.where(np.arange(n) % 4 == 0, 30.0, 0.0)
    xi0 = np.where(np.arange(n) % 5 == 0, np.nan, proj.xi - rng.normal(0.0, 0.5, n))
    big = np.where(np.arange(n) % 2, 60.0, -60.0)   # beyond mu t_N: these slip
    hist = SlipHistory(xi0, np.where(np.arange(n) % 3 == 1, big, rng.normal(0.0, 0.5, n)))
    w = rng.uniform(0.1, 1.0, n)
    for mu in (0.3, 0.0):
        obs.friction = mu
        got, ref = _both(monkeypatch, obs, x, t, lam, eps_N, eps_T, hist, w)
        assert 0 < ref.active.sum() < n and (mu == 0 or 0 < ref.slip.sum())
        for name in ("f", "K", "t_N", "t_T", "g", "normal", "xi", "reaction"):
            np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-13,
                                       atol=1e-13 * np.abs(getattr(ref, name)).max(),
                                       err_msg=name)
        for name in ("active", "slip"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
        np.testing.assert_allclose(got.history.xi, ref.history.xi, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(got.history.t_T, ref.history.t_T, rtol=1e-13, atol=1e-13)
        assert got.load == pytest.approx(ref.load, rel=1e-13)
    # scalars, no history, no weights
    got, ref = _both(monkeypatch, obs, x, t, 1.0, 10.0)
    np.testing.assert_allclose(got.f, ref.f, rtol=1e-13, atol=1e-13 * np.abs(ref.f).max())
    assert got.reaction is None and got.load is None
    for bad in (dict(lam_N=-1.0, eps_N=1.0), dict(lam_N=0.0, eps_N=np.nan)):
        with pytest.raises(ValueError, match="must be finite and >= 0"):
            contact_response(obs, x, t, **bad)
    with pytest.raises(ValueError, match="non-finite point positions"):
        contact_response(obs, np.full((2, 2), np.nan), t, 0.0, 1.0)


def test_auto_tangential_penalty_follows_a_given_normal_one():
    """penalty_tangential = 'auto' is 0.1 eps_N also when eps_N is given (README); it
    was 0.1 of the 'auto' eps_N."""
    from pathlib import Path

    from foamfe.case import build_material, build_mesh, load_case
    from foamfe.contact.term import contact_terms
    from foamfe.fem import fem_discretization

    src = Path(__file__).resolve().parents[1] / "cases" / "uniaxial_compression.toml"

    def penalties(*sets):
        case = load_case(src, ["mesh.size=12.5", *sets])
        disc = fem_discretization(build_mesh(case))
        pair = contact_terms(case, disc, build_material(case), 8.0)[0].pair
        return np.asarray(pair.eps_N), np.asarray(pair.eps_T)

    eps_N, eps_T = penalties()
    np.testing.assert_allclose(eps_T, 0.1 * eps_N, rtol=1e-15)
    assert np.all(eps_N != 357.0)
    eps_N, eps_T = penalties("contact.penalty_normal=357")
    np.testing.assert_allclose(eps_N, 357.0)
    np.testing.assert_allclose(eps_T, 35.7, rtol=1e-15)
    assert np.all(penalties("contact.penalty_normal=357",
                            "contact.penalty_tangential=2")[1] == 2.0)

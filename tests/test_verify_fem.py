"""The FEM solver against known answers (SPEC.md §7).

Each test compares a computed quantity with an answer obtained independently of the
solver: the semi-analytic uniaxial-stress curve of the material, an imposed linear
displacement field, the Lamé solution, Hertz' formula, Coulomb's law, and the order of
Newton's method.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from foamfe.assembly import PointOperator
from foamfe.case import build_hardening, build_material, build_mesh, foam_parameters, load_case
from foamfe.fem import fem_discretization
from foamfe.geometry import Mesh6, cylinder, tube
from foamfe.material.analytic import uniaxial_stress_solution
from foamfe.problem import build_problem, solver_settings
from foamfe.solver import Problem, Solver, SolverSettings
from foamfe.terms import PressureTerm

VERIFY = Path(__file__).resolve().parents[1] / "cases" / "verify"
IDENTITY_F = np.array([1.0, 0.0, 0.0, 1.0, 1.0])


def solve(case, callback=None) -> Solver:
    """Run ``case`` with FEM to t = 1 (the run must finish)."""
    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    status, reason = solver.run(callback)
    assert status == "finished", reason
    return solver


def youngs(case) -> float:
    """E(rho*_0) of the case's material (MPa)."""
    mat = build_material(case)
    return float(mat.youngs_modulus(np.array([case.material.rho_rel]))[0])


# ------------------------------------------------------------------ 1. uniaxial stress
@pytest.fixture(scope="module")
def uniaxial():
    """Frictionless plate compression, 50 % nominal strain; 80 initial steps so that the
    first step is still elastic (yield at ~0.9 % strain)."""
    case = load_case(VERIFY / "homogeneous_compression.toml",
                     overrides=["contact.tol_gap=1e-7", "loading.steps=80"])
    steps = []
    solver = None

    def record(rec):
        st = solver.state
        steps.append(dict(t=rec.t, force=rec.force, q=st.q.copy(), p=st.p.copy(),
                          eps_v_p=st.eps_v_p.copy(), F=st.F.copy()))

    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    status, reason = solver.run(record)
    assert status == "finished", reason
    return case, steps


def test_uniaxial_force_follows_semi_analytic_solution(uniaxial):
    case, steps = uniaxial
    prm = foam_parameters(case)
    hard = build_hardening(case, prm)
    R0, H = case.geometry.radius, case.geometry.height
    travel = -case.obstacle[0].displacement[1]
    t = np.array([s["t"] for s in steps])
    force = np.array([s["force"] for s in steps])
    lam_z = 1.0 - t * travel / H
    sol = uniaxial_stress_solution(prm, hard, np.log(lam_z))
    lam_r = np.exp(sol["lateral_strain"])
    # sigma_zz = tau_zz / J on the current area pi (R0 lam_r)^2, J = lam_r^2 lam_z
    expected = -sol["stress"] / (lam_r**2 * lam_z) * np.pi * (R0 * lam_r) ** 2
    rel = np.abs(force / expected - 1.0)
    assert rel.max() <= 1e-4, f"max relative force error {rel.max():.3g}"
    # the curve covers the elastic start and the plastic plateau
    assert steps[0]["eps_v_p"].max() == 0.0
    assert steps[-1]["eps_v_p"].min() > 0.3


def test_uniaxial_field_is_homogeneous(uniaxial):
    _, steps = uniaxial
    for s in steps:
        scale = max(np.abs(s["q"]).max(), 1e-300)
        assert np.ptp(s["q"]) <= 1e-9 * scale
        assert np.ptp(s["p"]) <= 1e-9 * scale
        assert np.ptp(s["F"], axis=0).max() <= 1e-9


# ------------------------------------------------------------------ 2. patch test
def perturbed(mesh: Mesh6, amount: float = 0.25, seed: int = 3) -> Mesh6:
    """The mesh with its interior vertices moved randomly (mid-edge nodes kept at the
    midpoints of the now distorted straight edges)."""
    rng = np.random.default_rng(seed)
    nodes = mesh.nodes.copy()
    boundary = np.unique(np.concatenate([e.ravel() for e in mesh.edges.values()]))
    inner = np.setdiff1d(np.arange(mesh.nvertices), boundary)
    h = mesh.cell_size().min()
    nodes[inner] += amount * h * rng.uniform(-1.0, 1.0, (len(inner), 2))
    c = mesh.cells
    for a, b, m in ((0, 1, 3), (1, 2, 4), (0, 2, 5)):
        nodes[c[:, m]] = 0.5 * (nodes[c[:, a]] + nodes[c[:, b]])
    return Mesh6(nodes, mesh.cells, mesh.edges, mesh.nvertices)


PATCH = {
    # name: (mesh, case with the material, stretches lam_r, lam_z, steps)
    "hencky_small_cylinder": (lambda: cylinder(10.0, 12.0, 3, 4), "lame_tube", 1 - 1e-4, 1 + 2e-4, 1),
    "hencky_finite_tube": (lambda: tube(5.0, 15.0, 10.0, 3, 3), "lame_tube", 0.8, 1.35, 4),
    "hencky_finite_cylinder": (lambda: cylinder(10.0, 12.0, 3, 4), "lame_tube", 1.15, 0.7, 4),
    "foam_plastic_cylinder": (lambda: cylinder(10.0, 12.0, 3, 4), "homogeneous_compression",
                              0.99, 0.7, 10),
}


@pytest.mark.parametrize("name", list(PATCH))
def test_patch_homogeneous_deformation_reproduced(name):
    make, case_name, lam_r, lam_z, nsteps = PATCH[name]
    mesh = perturbed(make())
    disc = fem_discretization(mesh)
    material = build_material(load_case(VERIFY / f"{case_name}.toml"))
    X = mesh.nodes
    exact = np.column_stack([(lam_r - 1.0) * X[:, 0], (lam_z - 1.0) * X[:, 1]]).ravel()
    bnodes = np.unique(np.concatenate([e.ravel() for e in mesh.edges.values()]))
    fixed = np.sort(np.concatenate([2 * bnodes, 2 * bnodes + 1]))
    problem = Problem(disc, material, fixed, exact[fixed])
    solver = Solver(problem, SolverSettings(steps=nsteps, outputs=1, tol=1e-10))
    status, reason = solver.run()
    assert status == "finished", reason
    free = np.setdiff1d(np.arange(disc.ndofs), fixed)
    assert len(free) > 0
    scale = np.abs(exact).max()
    assert np.abs(solver.u[free] - exact[free]).max() <= 1e-11 * scale
    F = PointOperator.deformation_gradient(disc.volume).apply(solver.u)
    F_exact = np.array([lam_r, 0.0, 0.0, lam_z, lam_r])
    assert np.abs(F - F_exact).max() <= 1e-11
    assert np.ptp(solver.state.q) <= 1e-9 * max(solver.state.q.max(), 1e-300)
    if "foam" in name:
        assert solver.state.eps_v_p.min() > 0.05  # genuinely plastic


# ------------------------------------------------------------------ 3. Lamé tube
def lame_errors(divisions):
    """(wall error, L2 error, energy error), relative, for the Lamé tube at p = 1e-7 E."""
    base = load_case(VERIFY / "lame_tube.toml")
    E, nu = youngs(base), base.material.nu
    p = 1e-7 * E
    bcs = tuple(dataclasses.replace(b, pressure=p) if b.pressure is not None else b
                for b in base.boundary)
    case = dataclasses.replace(base, boundary=bcs,
                               mesh=dataclasses.replace(base.mesh, divisions=divisions))
    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    status, reason = solver.run()
    assert status == "finished", reason
    a, b = case.geometry.inner_radius, case.geometry.outer_radius
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    # plane strain: u_r = A R + B / R with sigma_rr(a) = -p, sigma_rr(b) = 0
    A = p * a**2 / (b**2 - a**2) / (2 * (lam + mu))
    B = p * a**2 * b**2 / (b**2 - a**2) / (2 * mu)
    X, u = mesh.nodes, solver.u.reshape(-1, 2)
    walls = np.isclose(X[:, 0], a) | np.isclose(X[:, 0], b)
    ur_exact = A * X[walls, 0] + B / X[walls, 0]
    wall = np.abs(u[walls, 0] / ur_exact - 1.0).max()

    pts = disc.volume
    R, w = pts.R, pts.weight
    uh = pts.interpolate(solver.u)
    ue = A * R + B / R
    l2 = np.sqrt(np.sum(w * ((uh[:, 0] - ue) ** 2 + uh[:, 1] ** 2)) / np.sum(w * ue**2))
    Hh = PointOperator.deformation_gradient(pts).apply(solver.u) - IDENTITY_F
    e_rr, e_tt = A - B / R**2, A + B / R**2
    d = np.column_stack([Hh[:, 0] - e_rr, Hh[:, 3], Hh[:, 4] - e_tt])  # rr, zz, tt
    d_rz = 0.5 * (Hh[:, 1] + Hh[:, 2])

    def energy(rr, zz, tt, rz):
        return np.sum(w * (lam * (rr + zz + tt) ** 2
                           + 2 * mu * (rr**2 + zz**2 + tt**2 + 2 * rz**2)))

    en = np.sqrt(energy(d[:, 0], d[:, 1], d[:, 2], d_rz) / energy(e_rr, 0 * R, e_tt, 0 * R))
    return wall, l2, en


@pytest.fixture(scope="module")
def lame_sequence():
    """h, h/2, h/4 (cells 2.5 x 5, 1.25 x 2.5, 0.625 x 1.25 mm)."""
    return [lame_errors(d) for d in ((4, 1), (8, 2), (16, 4))]


def test_lame_wall_displacement_on_coarse_mesh(lame_sequence):
    wall, _, _ = lame_sequence[0]
    assert wall <= 2e-3, f"u_r at the walls off by {wall:.3g}"


def test_the_curve_of_a_pressure_is_its_edges_motion_and_resultant():
    """curve.csv's displacement of a pressure-loaded case is the loaded edge's motion
    along the pressure (mm, INTERFACE.md), here the inner wall's uniform u_r, and the
    force the pressure's resultant p 2 pi r H on the current wall (it was t, not mm)."""
    case = load_case(VERIFY / "lame_tube.toml")
    mesh = build_mesh(case)
    solver = Solver(build_problem(case, fem_discretization(mesh), build_material(case)),
                    solver_settings(case))
    assert solver.run()[0] == "finished"
    a, H = case.geometry.inner_radius, case.geometry.height
    p = next(b.pressure for b in case.boundary if b.pressure is not None)
    u_r = solver.u.reshape(-1, 2)[np.isclose(mesh.nodes[:, 0], a), 0]
    assert np.ptp(u_r) <= 2e-4 * u_r.mean()                  # plane strain: uniform
    last = solver.history[-1]
    assert u_r.min() <= last.displacement <= u_r.max()
    assert last.force == pytest.approx(p * 2 * np.pi * (a + u_r.mean()) * H, rel=1e-9)


def test_lame_convergence_rates(lame_sequence):
    err = np.array(lame_sequence)
    rates = np.log2(err[:-1] / err[1:])  # columns: wall, L2, energy
    assert np.all(rates[:, 1] >= 2.8), f"L2 rates {rates[:, 1]}"
    assert np.all(rates[:, 2] >= 1.8), f"energy rates {rates[:, 2]}"


# ------------------------------------------------------------------ 4. Hertz
def test_hertz_sphere_force():
    case = load_case(VERIFY / "hertz_small_strain.toml")
    E, nu = youngs(case), case.material.nu
    Es, Rs = E / (1 - nu**2), case.obstacle[0].radius
    solver = solve(case)
    d = np.array([r.displacement for r in solver.history])
    force = np.array([r.force for r in solver.history])
    hertz = 4.0 / 3.0 * Es * np.sqrt(Rs) * d**1.5
    rel = np.abs(force / hertz - 1.0)
    assert len(d) >= 3 and d[-1] == pytest.approx(0.08)
    assert rel.max() <= 0.03, f"force vs Hertz: {rel}"


# ------------------------------------------------------------------ 5. friction
def friction_run(displacement):
    """(mu, reaction, last response, solver, u after each step) of the sleeve case."""
    case = load_case(VERIFY / "friction_sleeve.toml")
    obstacle = dataclasses.replace(case.obstacle[0], displacement=displacement)
    case = dataclasses.replace(case, obstacle=(obstacle,))
    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    problem = build_problem(case, disc, build_material(case))
    solver = Solver(problem, solver_settings(case))
    steps = []
    status, reason = solver.run(lambda rec: steps.append((rec.t, solver.u.copy())))
    assert status == "finished", reason
    term = problem.terms[0]
    return case.obstacle[0].friction, term.reaction(), term.response, solver, steps


def test_friction_slip_tangential_equals_mu_normal():
    mu, force, resp, _, _ = friction_run((-0.1, -1.0))
    normal, tangential = -force[0], -force[1]  # the sleeve pushes in -R and drags in -Z
    assert normal > 0 and tangential > 0
    assert resp.active.sum() > 0 and np.all(resp.slip[resp.active])
    assert abs(tangential / (mu * normal) - 1.0) <= 1e-6


def test_friction_stick_below_coulomb_limit():
    """In stick the regularised law is an elastic spring: each point's drag is eps_T
    times its axial slip relative to the sleeve since its first converged step in
    contact (the law's reference, :mod:`foamfe.contact.laws`); every point touches from
    the first step, so the axial force is sum_p w_p eps_T (s_p(1) - s_p(t_1)) with
    s = u_z - t d_z the point's position relative to the sleeve."""
    d_z = -0.001
    mu, force, resp, solver, steps = friction_run((-0.1, d_z))
    normal, tangential = -force[0], -force[1]
    assert normal > 0 and tangential > 0
    assert not resp.slip.any()
    assert tangential < mu * normal
    pair, on = solver.problem.terms[0].pair, resp.active  # the outer face's points
    assert on.sum() == 3 * solver.problem.disc.mesh.edges["outer"].shape[0]

    def relative(t, u):
        return pair.points.interpolate(u)[on, 1] - t * d_z

    slip = relative(*steps[-1]) - relative(*steps[0])
    spring = np.sum(pair.points.weight[on] * pair.eps_T[on] * slip)
    assert tangential == pytest.approx(spring, rel=1e-9)


# ------------------------------------------------------------------ 6. Newton
def newton_solves(residuals):
    """Split a step's residual history into its Newton solves (a new solve starts
    where the residual jumps up: an augmentation restarted Newton)."""
    solves = [[residuals[0]]]
    for a, b in zip(residuals[:-1], residuals[1:]):
        (solves.append([b]) if b > a else solves[-1].append(b))
    return [np.array(s) for s in solves]


FLOOR = 1e-11  # about 50x the round-off floor of |R|/ref observed on this case (2e-13)


SUBSTEPS = [[], ["material.substep_size=0.004"]]   # one return per step; 3-32 substeps


@pytest.mark.parametrize("substeps", SUBSTEPS, ids=["one-return", "substepped"])
def test_newton_converges_quadratically(substeps):
    """Observed order log(r_{k+1}/r_k)/log(r_k/r_{k-1}) in the final iterations of
    every Newton solve with >= 3 iterations, residuals above the round-off floor.

    The estimate equals the order p only when r_{k+1} = C r_k^p with a constant C;
    before the asymptotic range C still changes, so the best of the last two
    estimates is required to reach 1.8, and none may fall to linear convergence.
    """
    case = load_case(VERIFY / "homogeneous_compression.toml",
                     overrides=["contact.tol_gap=1e-7"] + substeps)
    solver = solve(case)
    final = []
    for rec in solver.history:
        for r in newton_solves(rec.residuals):
            r = r[r >= FLOOR]
            if len(r) >= 4:
                p = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
                final.append(p[-2:])
    assert final, "no Newton solve needed >= 3 iterations"
    for p in final:
        assert p.max() >= 1.8, f"observed orders {final}"
        assert p.min() >= 1.5, f"observed orders {final}"


@pytest.mark.parametrize("substeps", SUBSTEPS, ids=["one-return", "substepped"])
def test_global_tangent_matches_finite_differences(substeps):
    """dR/du of the whole problem (plastic foam + frictionless plate contact) against
    central differences along a random direction: the reason Newton is quadratic."""
    case = load_case(VERIFY / "homogeneous_compression.toml",
                     overrides=["contact.tol_gap=1e-7"] + substeps)
    mesh = build_mesh(case)
    disc = fem_discretization(mesh)
    settings = dataclasses.replace(solver_settings(case), max_steps=6)
    solver = Solver(build_problem(case, disc, build_material(case)), settings)
    status, _ = solver.run()
    assert status == "stopped" and solver.state.eps_v_p.max() > 0  # plastic, mid-run
    rng = np.random.default_rng(0)
    t = solver.t + 0.5 * solver.dt_last
    u = solver.u + 0.5 * solver.du_last + 1e-4 * rng.standard_normal(disc.ndofs)
    free = solver.free
    v = np.zeros(disc.ndofs)
    v[free] = rng.standard_normal(len(free))
    if substeps:
        assert solver.problem.material.substep_count(t - solver.t) > 1
    R0, tangent, *_ = solver._evaluate(u, t)
    K = tangent()
    h = 1e-6
    Rp = solver._evaluate(u + h * v, t)[0]
    Rm = solver._evaluate(u - h * v, t)[0]
    fd = (Rp - Rm)[free] / (2 * h)
    Kv = (K @ v)[free]
    assert np.linalg.norm(fd - Kv) <= 1e-6 * np.linalg.norm(Kv)


def test_follower_pressure_stiffness_matches_finite_differences():
    """The pressure term alone, assembled (its residual and its non-symmetric follower
    stiffness), against central differences along a random direction at a deformed
    state: the part of the tangent that the whole-problem check above does not have."""
    case = load_case(VERIFY / "lame_tube.toml")
    disc = fem_discretization(build_mesh(case))
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    term = next(t for t in solver.problem.terms if isinstance(t, PressureTerm))
    rng = np.random.default_rng(1)
    u, v = 0.05 * rng.standard_normal(disc.ndofs), rng.standard_normal(disc.ndofs)

    def residual(w):
        return solver.assembly.vector({term.name: term.evaluate(term.operator.apply(w), 1.0)[0]})

    K = solver.assembly.matrix({term.name: term.evaluate(term.operator.apply(u), 1.0)[1]})
    h = 1e-6
    fd = (residual(u + h * v) - residual(u - h * v)) / (2 * h)
    Kv = K @ v
    assert np.linalg.norm(Kv) > 0 and abs(K - K.T).max() > 1e-3 * abs(K).max()
    assert np.linalg.norm(fd - Kv) <= 1e-8 * np.linalg.norm(Kv)


def test_nodal_contact_traction_is_uniform_under_a_frictionless_plate():
    """Homogeneous compression: t_N is the same at every top node, the corner too (which
    the free outer wall shares: averaging it with that wall's t_N = 0 halved it), and
    the tractions' resultant is the plate force: t_N is nominal, per reference area, as
    the Total Lagrangian contact terms integrate it (2 pi R0 dS0)."""
    from foamfe.contact.term import normal_traction_at_nodes

    case = load_case(VERIFY / "homogeneous_compression.toml", overrides=["contact.tol_gap=1e-7"])
    solver = solve(case)
    t_N = normal_traction_at_nodes(solver.problem.terms, solver.problem.disc.nnodes)
    top = np.unique(solver.problem.disc.mesh.edges["top"])
    assert t_N[top].min() > 0
    assert np.ptp(t_N[top]) <= 1e-6 * t_N[top].max()
    outer = np.setdiff1d(np.unique(solver.problem.disc.mesh.edges["outer"]), top)
    assert np.all(t_N[outer] == 0)
    force = solver.history[-1].force
    assert np.pi * case.geometry.radius ** 2 * t_N[top].mean() == pytest.approx(force, rel=1e-9)

"""EFG verification against known answers (SPEC.md §4, §7).

Every test solves a problem whose answer is known independently of the code: a
homogeneous deformation (patch test), the semi-analytic uniaxial-stress solution, the
Lamé cylinder and Hertz contact. Measured errors are logged (``pytest -o log_cli=true
--log-cli-level=INFO``). Where EFG with the shared 7-point background rule misses the
target, the test keeps the target and is marked ``xfail(strict=True)`` with the
measured number, so it turns into a failure the day the target is met; the companion
tests that pass show *why* it is missed (the integration error of the MLS functions on
the background cells and edges: the divergence identity behind the patch test holds
only to a few per cent on the TRI6 cells) and that finer integration
(``efg.quadrature``, ``efg.edge_quadrature``) meets it.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from compare.bench_precision import lame_solution
from efg import NodeSearch, efg_discretization, group_rows, mls_shape
from efg.weights import weight_function
from foamfe.case import build_material, build_mesh, load_case
from foamfe.case.build import build_hardening, foam_parameters
from foamfe.discretization import Discretization
from foamfe.geometry import Mesh6, cylinder
from foamfe.material import uniaxial_stress_solution
from foamfe.points import PointSet
from foamfe.problem import build_problem, solver_settings
from foamfe.quadrature import volume_points
from foamfe.solver import Problem, Solver, SolverSettings
from foamfe.terms import ConstraintTerm, edge_lengths

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
VERIFY = ROOT / "cases" / "verify"
DEGREE = {"linear": 1, "quadratic": 2}


def _solve(case, method: str = "efg", disc: Discretization | None = None):
    """Build and run ``case``; returns (disc, solver) after asserting it finished."""
    mesh = build_mesh(case) if disc is None else disc.mesh
    if disc is None:
        from compare.run import build_discretization
        disc = build_discretization(case, mesh, method)
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    status, reason = solver.run()
    assert status == "finished", reason
    return disc, solver


def _refined_volume(mesh: Mesh6, fine: Mesh6, basis: str, factor: float = 1.5) -> PointSet:
    """EFG volume points of ``mesh``'s nodes integrated with the 7-point rule on the
    cells of ``fine`` (a finer tiling of the same body), through the public MLS API."""
    _, info = efg_discretization(mesh, basis, factor, return_info=True)
    X, w, cell, _ = volume_points(fine.nodes, fine.cells)
    rows, valid = group_rows(X, 7, mesh.nodes, info.radii, NodeSearch(mesh.nodes, info.radii))
    G, k = rows.shape
    sv = mls_shape(X.reshape(G, 7, 2), mesh.nodes[rows], info.radii[rows], valid,
                   DEGREE[basis], weight_function("quartic"))
    rows = np.repeat(rows, 7, axis=0)
    return PointSet(X[:, 0].copy(), X[:, 1].copy(), w, rows, sv.N.reshape(-1, k),
                    sv.dN_dR.reshape(-1, k), sv.dN_dZ.reshape(-1, k), cell, group=7)


# ------------------------------------------------------------------- 1. patch test

#: homogeneous axisymmetric deformations u = (a R, d Z): F = diag(1+a, 1+d, 1+a) is
#: the only homogeneous F whose constant stress is in equilibrium (P_RR = P_TT, P_ZR = 0)
PATCH = {"small": (1e-4, -2e-4, 1), "finite": (0.15, -0.3, 4)}  # a, d, load steps
PATCH_MESH = (2.0, 3.0, 4, 6)  # radius, height, nr, nz


def _patch(basis: str, a: float, d: float, steps: int, sub: int = 1):
    """Impose u = (a R, d Z) by the augmented Lagrangian on all edges (Hencky material).

    Returns the relative errors (max|u_h(x_I) - u(x_I)| / max|u|,
    max|F_h - F| / max(|a|, |d|)) over all nodes and all volume points.
    """
    case = load_case(VERIFY / "lame_tube.toml")  # its Hencky material
    material = build_material(case)
    E0 = float(material.youngs_modulus(np.array([case.material.rho_rel]))[0])
    mesh = cylinder(*PATCH_MESH)
    disc = efg_discretization(mesh, basis, 1.5)
    if sub > 1:
        fine = cylinder(PATCH_MESH[0], PATCH_MESH[1], sub * PATCH_MESH[2], sub * PATCH_MESH[3])
        disc = Discretization("efg", mesh, _refined_volume(mesh, fine, basis), disc.boundary,
                              False, disc.node_values)
    h = float(np.median(mesh.cell_size()))
    umax = max(abs(a) * PATCH_MESH[0], abs(d) * PATCH_MESH[1])
    terms = [ConstraintTerm(f"bc_{name}", pts, np.ones((pts.size, 2), bool),
                            np.column_stack([a * pts.R, d * pts.Z]), 1e4 * E0 / h,
                            edge_lengths(mesh, name), h, 1e-7 * umax)
             for name, pts in disc.boundary.items()]
    solver = Solver(Problem(disc, material, terms=terms),
                    SolverSettings(steps=steps, adaptive=False, outputs=1, tol=1e-10,
                                   max_augmentations=300))
    status, reason = solver.run()
    assert status == "finished", reason
    X = mesh.nodes
    eu = np.abs(disc.displacement_at_nodes(solver.u)
                - np.column_stack([a * X[:, 0], d * X[:, 1]])).max() / umax
    F = solver.volume.apply(solver.u)
    eF = np.abs(F - [1 + a, 0, 0, 1 + d, 1 + a]).max() / max(abs(a), abs(d))
    log.info("patch %s %s (sub %d): |u_h - u|/|u| = %.3e, |F_h - F|/|H| = %.3e",
             basis, (a, d), sub, eu, eF)
    return eu, eF


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "EFG with the plain 7-point rule (integration = 'gauss'; the case default 'vci' passes, "
    "see test_patch_with_variationally_consistent_integration) fails the homogeneous patch "
    "test by the background integration error: measured |u_h-u|/|u| = 6.1e-3 / 5.0e-3 "
    "(linear, small / finite), 3.3e-3 / 2.4e-3 (quadratic); |F_h-F|/|H| = 0.12 / 0.12 (linear), 0.092 / 0.075 "
    "(quadratic); target 1e-4"))
@pytest.mark.parametrize("basis", ["linear", "quadratic"])
@pytest.mark.parametrize("load", ["small", "finite"])
def test_patch_homogeneous_stretch(basis, load):
    a, d, steps = PATCH[load]
    eu, eF = _patch(basis, a, d, steps)
    assert eu <= 1e-4 and eF <= 1e-4, f"u error {eu:.3e}, F error {eF:.3e}"


@pytest.mark.parametrize("basis", ["linear", "quadratic"])
def test_patch_error_is_the_background_integration_error(basis):
    """The same patch test integrated with 16 times the points (the 7-point rule on
    each quarter of a quarter of every cell) is an order of magnitude more accurate
    (measured: linear 6.1e-3 -> 1.7e-4, quadratic 3.3e-3 -> 2.7e-4 in u; in F 0.12 -> 4.1e-3
    and 0.092 -> 1.4e-2), so the
    shape functions, the constraints and the solver are consistent and the patch test
    error of the default discretization is integration error."""
    a, d, steps = PATCH["small"]
    eu1, eF1 = _patch(basis, a, d, steps)
    eu4, eF4 = _patch(basis, a, d, steps, sub=4)
    assert eu4 <= 0.1 * eu1 and eF4 <= 0.25 * eF1, (eu1, eu4, eF1, eF4)


def test_divergence_identity_defect_of_the_background_rule():
    """Integration constraint of the Galerkin patch test, for every node I:

    .. math:: \\int_\\Omega (\\Phi_{I,R} + \\Phi_I / R)\\, dV = \\int_\\Gamma \\Phi_I n_R\\, dS

    (and the Z version). It holds to round-off for the sum over I (partition of unity)
    and is violated node by node by the 7-point rule; this pins the measured defect
    (quadratic basis ~3 %, linear ~0.5 % of the largest boundary term) so that a change
    of the integration shows up here.
    """
    mesh = cylinder(*PATCH_MESH)
    for basis, lo, hi in (("linear", 1e-3, 2e-2), ("quadratic", 1e-2, 6e-2)):
        disc = efg_discretization(mesh, basis, 1.5)
        v = disc.volume
        vol = np.zeros((2, disc.nnodes))
        bnd = np.zeros((2, disc.nnodes))
        np.add.at(vol[0], v.nodes, v.weight[:, None] * (v.dN_dR + v.N / v.R[:, None]))
        np.add.at(vol[1], v.nodes, v.weight[:, None] * v.dN_dZ)
        for b in disc.boundary.values():
            for c in (0, 1):
                np.add.at(bnd[c], b.nodes, (b.weight * b.normal[:, c])[:, None] * b.N)
        np.testing.assert_allclose(vol.sum(axis=1), bnd.sum(axis=1), rtol=1e-12, atol=1e-12)
        defect = np.abs(vol - bnd).max() / np.abs(bnd).max()
        log.info("divergence identity defect, %s basis: %.3e", basis, defect)
        assert lo < defect < hi, defect


# ------------------------------------------------ 2. homogeneous uniaxial compression

@pytest.fixture(scope="module")
def compression():
    """EFG run of verify_homogeneous_compression and the semi-analytic forces, at
    increments of at most 5 % of the stroke (2.5 % strain), so that the plateau is
    sampled at 19 steps whatever the step control does."""
    case = load_case(VERIFY / "homogeneous_compression.toml", ["loading.max_increment=0.05"])
    _, solver = _solve(case)
    params = foam_parameters(case)
    d = np.array([r.displacement for r in solver.history])
    f = np.array([r.force for r in solver.history])
    H, R0 = case.geometry.height, case.geometry.radius
    lam_z = 1.0 - d / H
    sol = uniaxial_stress_solution(params, build_hardening(case, params), np.log(lam_z))
    lam_r = np.exp(sol["lateral_strain"])
    # force = -sigma_zz * current area, sigma_zz = tau_zz / J, J = lam_r^2 lam_z
    ref = -sol["stress"] / (lam_r**2 * lam_z) * np.pi * (R0 * lam_r) ** 2
    err = f / ref - 1.0
    for di, fi, ri, ei in zip(d, f, ref, err):
        log.info("compression d = %7.3f  F = %9.4f  analytic %9.4f  %+.3f %%", di, fi, ri,
                 100 * ei)
    return d / H, err


def test_compression_force_on_the_plateau(compression):
    """0.5 % at every converged step with nominal strain >= 2.5 % (well past the
    yield strain ~0.9 %; measured max 0.36 %, typically 0.1 %)."""
    strain, err = compression
    on = strain >= 0.025
    assert on.sum() >= 10
    assert np.abs(err[on]).max() <= 5e-3, err


def test_compression_force_at_every_step(compression):
    """0.5 % at every step, the first (just past yield) included. With the plain 7-point
    rule the first step was -0.86 % off (F_ZZ spread over 0.977..0.992 by integration
    error); with the default integration = "vci" it passes."""
    _, err = compression
    assert np.abs(err).max() <= 5e-3, err


# ------------------------------------------------------------------- 3. Lamé tube

def _lame_solution(case, method: str = "efg", disc: Discretization | None = None,
                   overrides: tuple[str, ...] = ()):
    """The odd part in the load of the Lamé response, (u(p) - u(-p)) / 2.

    The reference u_r = a R + b / R is the small-strain solution; the finite-strain
    response (Hencky, follower pressure) deviates from it at O(p) relative -- the old
    error floor of FEM, 4.6e-5 at p = 1e-4 MPa and 4.6e-6 at 1e-5 (geometric
    nonlinearity). The odd part cancels the O(p^2) term of u, leaving O(p^3), about 1e-9
    relative, so the discretization error shows down to that level on both signs of
    the load with the same discrete operator. Returns (disc, u, E).
    """
    disc, plus = _solve(case, method, disc)
    p = case.boundary[2].pressure
    flipped = load_case(VERIFY / "efg_lame_tube.toml",
                        [f"mesh.divisions={list(case.mesh.divisions)}",
                         f"efg.basis={case.efg.basis}", f"boundary.2.pressure={-p}",
                         *overrides])
    _, minus = _solve(flipped, method, disc)
    E = float(plus.problem.material.youngs_modulus(np.array([case.material.rho_rel]))[0])
    return disc, 0.5 * (plus.u - minus.u), E


def _lame(nr: int, nz: int, basis: str = "quadratic", method: str = "efg",
          vci_order: int | None = None, overrides: tuple[str, ...] = ()):
    """Relative wall errors of u_h(x_I) and the relative L2 error of u_h on the
    volume points, ||u_h - u||_L2 / ||u||_L2 with dV = 2 pi R dA, of the odd part
    of the response (:func:`_lame_solution`)."""
    case = load_case(VERIFY / "efg_lame_tube.toml",
                     [f"mesh.divisions=[{nr},{nz}]", f"efg.basis={basis}", *overrides])
    disc = None
    if vci_order is not None:
        disc = efg_discretization(build_mesh(case), basis, case.efg.support_factor,
                                  integration="vci", vci_order=vci_order)
    disc, u, _ = _lame_solution(case, method, disc, overrides)

    def ur(R):
        return lame_solution(case, R)[0]

    mesh = disc.mesh
    U = disc.displacement_at_nodes(u)
    walls = {w: np.abs(U[n, 0] / ur(mesh.nodes[n, 0]) - 1).max()
             for w, n in (("inner", mesh.edge_nodes("inner")),
                          ("outer", mesh.edge_nodes("outer")))}
    v = disc.volume
    e = v.interpolate(u) - np.column_stack([ur(v.R), 0 * v.R])
    L2 = np.sqrt((v.weight * (e**2).sum(1)).sum() / (v.weight * ur(v.R) ** 2).sum())
    log.info("Lame %s %s %dx%d (VCI order %s, %s): inner %.2e outer %.2e L2 %.3e", method,
             basis, nr, nz, vci_order, overrides, walls["inner"], walls["outer"], L2)
    return walls, L2


def test_uzawa_raises_a_slow_penalty():
    """The tight EBC tolerance of the work-precision study (1e-12 relative) on the
    8 x 2 Lame tube with the linear basis and s = 2.0: with the fixed 'auto' penalty
    Uzawa contracted by 0.998 per update and stopped after 400 updates at 2.1e-11 mm
    (the tolerance 1e-11 mm); raising the penalty where an update gains less than a
    factor 4 (tenfold, up to 100 times) satisfies it in 14 Newton iterations in all."""
    case = load_case(VERIFY / "lame_tube.toml",
                     ["mesh.divisions=[8, 2]", "efg.basis=\"linear\"", "efg.support_factor=2.0",
                      "solver.tol=1e-10", "efg.tol_constraint=1e-12",
                      "contact.max_augmentations=400"])
    _, solver = _solve(case)
    assert solver.total_iterations <= 30, solver.total_iterations
    for term in solver.problem.terms:
        if isinstance(term, ConstraintTerm):
            assert term.penalty <= term.penalty_limit


def test_a_failed_attempts_penalty_raise_is_rolled_back():
    """Bertsekas' raise of the EBC penalty is kept once its step converges; a failed
    attempt's raise goes back with its multipliers (else a restart from the checkpoint,
    which holds the committed penalty, would take another path)."""
    from foamfe.terms import edge_lengths

    mesh = cylinder(1.0, 2.0, 2, 2)
    pts = efg_discretization(mesh, "linear", 1.5).boundary["bottom"]
    term = ConstraintTerm("bc", pts, np.ones((pts.size, 2), bool), np.zeros((pts.size, 2)),
                          10.0, edge_lengths(mesh, "bottom", pts.group), 0.5, 1e-9)
    y = np.full((pts.size, 2), 1e-3)          # a violation no update reduces: y is fixed
    assert not term.augment(y, 1.0) and not term.augment(y, 1.0)
    assert term.penalty == 100.0 and term.checkpoint()["penalty"] == 10.0
    term.rollback()                            # the attempt failed
    assert term.penalty == 10.0 and np.all(term.lam == 0.0)
    term.augment(y, 1.0), term.augment(y, 1.0)
    term.commit()                              # the step converged with the raise
    term.rollback()
    assert term.penalty == 100.0 and term.checkpoint()["penalty"] == 100.0


def test_lame_wall_displacement_coarse():
    """u_r at both walls within 1 % on the coarse 8 x 2 mesh (measured 0.05 % inner,
    0.07 % outer)."""
    walls, _ = _lame(8, 2)
    assert max(walls.values()) <= 1e-2, walls


def test_lame_reference_has_no_floor():
    """The error measure itself: FEM (TRI6 on the same meshes) converges at its optimal
    L2 rate 3 against the odd part of the response (measured 1.80e-4, 2.47e-5, 3.25e-6:
    rates 2.87, 2.93; against the plain response it stalled at the 4.6e-5 floor of the
    geometric nonlinearity: rates 1.83, 0.14)."""
    L2 = np.array([_lame(4 * 2**i, 2**i, method="fem")[1] for i in range(3)])
    rates = np.log2(L2[:-1] / L2[1:])
    log.info("Lame FEM L2 errors %s, rates %s", L2, rates)
    assert np.all(rates >= 2.7), (L2, rates)


@pytest.fixture(scope="module")
def lame_rates():
    L2 = np.array([_lame(4 * 2**i, 2**i)[1] for i in range(3)])
    rates = np.log2(L2[:-1] / L2[1:])
    log.info("Lame quadratic L2 errors %s, rates %s", L2, rates)
    return L2, rates


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "EFG (quadratic) with the default integration (the FEM's 7 points per cell, 3 Gauss "
    "points per edge) does not reach the optimal L2 rate on the Lame tube: the "
    "quadrature error of MLS shape functions, whose supports end inside cells and "
    "edges, does not shrink with h. Odd part of the response, 4x1, 8x2, 16x4, 32x8: "
    "default VCI (order 1) L2 = 2.83e-4, 3.34e-4, 2.72e-4, 1.06e-4 (rates -0.24, 0.29, "
    "1.37); VCI order 2: 1.78e-4, 4.99e-5, 2.47e-5, 1.18e-5; plain rule: no "
    "convergence. Both rules matter, the edge rule of the pressure load most: in the "
    "discretization alone (u_z dropped, linear elasticity), 64 times the volume points "
    "with 3 per edge do not converge (4.3e-4 on 16x4), 7 per cell with 12 per edge "
    "reach 2.0e-5 on 32x8, 63 per cell with 12 per edge the optimal rate (tests "
    "below: the full solver 2.49, 2.35, 2.96, within 1.13 times FEM's error). "
    "Prescribing u_r at the inner wall instead of the pressure, which removes the "
    "edge integral, gave rates 2.08, 1.54, 2.28 with VCI order 2. The default keeps "
    "the FEM's points: the comparison on identical points, at a ninth of the cost"))
def test_lame_quadratic_l2_rate(lame_rates):
    _, rates = lame_rates
    assert rates[-1] >= 2.5, rates


def test_lame_l2_error_level(lame_rates):
    """What EFG does reach: the L2 error stays below 5e-4 on every mesh (measured
    2.83e-4, 3.34e-4, 2.72e-4)."""
    L2, _ = lame_rates
    assert np.all(L2 <= 5e-4), L2


def test_lame_linear_basis_reaches_its_optimal_l2_rate():
    """The linear basis with VCI order 1 (opt-in) converges at the optimal L2 rate 2 on
    the Lamé tube (measured 9.79e-5, 2.61e-5, 6.49e-6 on 8 x 2, 16 x 4, 32 x 8: rates
    1.91, 2.01; with the default order 0, the patch test's minimum: 0.99, 0.85)."""
    L2 = np.array([_lame(4 * 2**i, 2**i, basis="linear", vci_order=1)[1] for i in (1, 2, 3)])
    rates = np.log2(L2[:-1] / L2[1:])
    log.info("Lame linear L2 errors %s, rates %s", L2, rates)
    assert np.all(rates >= 1.8), (L2, rates)


def test_lame_quadratic_vci_correction(lame_rates):
    """VCI with quadratic correction monomials (order 2) against the default linear
    ones (order 1, the least that passes the quadratic patch test) on the 16 x 4 mesh:
    at most a fifth of the error (measured 2.47e-5 against 2.72e-4)."""
    L2, _ = lame_rates
    _, L2_quadratic = _lame(16, 4, vci_order=2)
    assert L2_quadratic <= 0.2 * L2[-1], (L2_quadratic, L2[-1])


#: refined integration for smooth problems: the 7-point rule on 9 sub-triangles per cell
#: and 12 Gauss points per boundary edge (case keys efg.quadrature, efg.edge_quadrature),
#: and a constraint tolerance of 2e-11 mm (1e-7 of u_r; the case's 2e-9 mm would floor
#: the error at 1.4e-6 on 32x8; the default rule's Uzawa loop does not get that far)
REFINED = ("efg.quadrature=63", "efg.edge_quadrature=12", "efg.tol_constraint=1e-12")


def _small_strain_lame(nr: int, nz: int, cell_points: int, edge_points: int) -> float:
    r"""Relative L2 error of u_r of the EFG *discretization* alone on the Lamé tube.

    Plane strain with u_z = 0 everywhere is exactly representable (partition of unity),
    so the u_z parameters are dropped and no essential condition is needed: linear
    elasticity with the R equations only,
    :math:`\sum_v w\,[\tilde\Phi_{I,R}\sigma_{RR} + \Phi_I\sigma_{\theta\theta}/R
    + \tilde\Phi_{I,Z}\sigma_{RZ}] = \sum_b w\,\Phi_I\,p` on the inner wall.
    This separates the integration of the shape functions from the solver and the
    augmented Lagrangian (the full solver is tested below).
    """
    case = load_case(VERIFY / "efg_lame_tube.toml", [f"mesh.divisions=[{nr},{nz}]"])
    mesh = build_mesh(case)
    disc = efg_discretization(mesh, "quadratic", 1.5, integration="vci",
                              cell_points=cell_points, edge_points=edge_points)
    E = float(build_material(case).youngs_modulus(np.array([case.material.rho_rel]))[0])
    nu, p = case.material.nu, case.boundary[2].pressure
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    v = disc.volume
    ng, k = v.group, v.nodes.shape[1]

    def cells(a):  # (points, k) -> (cells, points of the cell, k): one row per cell
        return a.reshape(-1, ng, k)

    w = v.weight.reshape(-1, ng, 1)
    NR, dR, dZ = cells(v.N / v.R[:, None]), cells(v.dN_dR), cells(v.dN_dZ)
    tR, tZ = cells(v.dN_dR_test), cells(v.dN_dZ_test)
    Kc = (np.einsum("cpi,cpj->cij", w * tR, (lam + 2 * mu) * dR + lam * NR)
          + np.einsum("cpi,cpj->cij", w * NR, lam * dR + (lam + 2 * mu) * NR)
          + np.einsum("cpi,cpj->cij", w * tZ, mu * dZ))
    rows = v.nodes[::ng]
    K = sp.csr_matrix((Kc.ravel(), (np.repeat(rows, k, axis=1).ravel(),
                                    np.tile(rows, (1, k)).ravel())),
                      shape=(disc.nnodes, disc.nnodes))
    inner = disc.boundary["inner"]
    f = np.zeros(disc.nnodes)
    np.add.at(f, inner.nodes, (inner.weight * p)[:, None] * inner.N)
    u = spla.spsolve(K.tocsc(), f)
    exact = lame_solution(case, v.R)[0]
    err = (v.N * u[v.nodes]).sum(1) - exact
    L2 = np.sqrt((v.weight * err**2).sum() / (v.weight * exact**2).sum())
    log.info("Lame discretization %dx%d (%d points per cell, %d per edge): L2 %.3e",
             nr, nz, cell_points, edge_points, L2)
    return L2


def test_lame_discretization_reaches_the_optimal_l2_rate_with_refined_integration():
    """The quadratic MLS space itself converges at the optimal L2 rate 3 once the
    shape functions are integrated accurately enough: 63 points per cell and 12 per
    boundary edge give L2 = 1.04e-4, 1.86e-5, 3.23e-6, 4.10e-7 on 4x1 ... 32x8 (rates
    2.49, 2.52, 2.98; FEM on the same meshes 4.2e-7 on 32x8, the L2-best approximation
    from the MLS space 2.9e-7). The default 7 / 3 points give 2.8e-4, 3.3e-4, 2.7e-4,
    1.1e-4: both rules matter, the edge rule of the pressure load most (64 times the
    volume points with 3 per edge: no convergence, 4.3e-4 on 16x4)."""
    L2 = np.array([_small_strain_lame(4 * 2**i, 2**i, 63, 12) for i in range(4)])
    rates = np.log2(L2[:-1] / L2[1:])
    log.info("Lame discretization, refined integration: L2 %s, rates %s", L2, rates)
    assert rates[-1] >= 2.5 and np.all(rates >= 2.3), (L2, rates)
    default = _small_strain_lame(32, 8, 7, 3)
    assert default >= 50 * L2[-1], (default, L2[-1])


def test_lame_full_solver_with_refined_integration_reaches_the_optimal_rate():
    """The whole EFG solver (finite strain, odd part in the load, u_z = 0 on top and
    bottom by the augmented Lagrangian) with the refined integration: L2 = 1.06e-4,
    1.88e-5, 3.67e-6, 4.71e-7 on 4x1 ... 32x8 (rates 2.49, 2.35, 2.96; 5.89e-8 on
    64x16: rate 3.00), as accurate as FEM on the same nodes (3.25e-6 on 16x4, 4.16e-7
    on 32x8: EFG/FEM 1.13 on both; the default integration: 84 on 16x4). Asserted:
    the last rate >= 2.5 (issue #4's target) and EFG within 1.3 times FEM's error."""
    L2 = np.array([_lame(4 * 2**i, 2**i, overrides=REFINED)[1] for i in range(4)])
    rates = np.log2(L2[:-1] / L2[1:])
    log.info("Lame quadratic, refined integration: L2 %s, rates %s", L2, rates)
    assert rates[-1] >= 2.5, (L2, rates)
    for i in (2, 3):
        fem = _lame(4 * 2**i, 2**i, method="fem")[1]
        assert L2[i] <= 1.3 * fem, (i, L2[i], fem)


# ------------------------------------------------------------------------- 4. Hertz

def _hertz(overrides):
    case = load_case(VERIFY / "efg_hertz_sphere.toml", overrides)
    _, solver = _solve(case)
    E = float(solver.problem.material.youngs_modulus(np.array([case.material.rho_rel]))[0])
    Es = E / (1 - case.material.nu**2)
    Rs = case.obstacle[0].radius
    rec = solver.history[-1]
    P = 4 / 3 * Es * np.sqrt(Rs) * rec.displacement**1.5
    log.info("Hertz %s: d = %.4f F = %.5f Hertz %.5f (%+.2f %%)", overrides, rec.displacement,
             rec.force, P, 100 * (rec.force / P - 1))
    return rec.force / P - 1


def test_hertz_force():
    """P within 5 % of Hertz at d = 0.05 mm, penetration tolerance 1e-4 mm (coarse
    graded 12 x 12 mesh, one step; measured +1.34 % in 3.5 s on 2026-12-18, -0.09 % in
    66 s with the code of an earlier session, when it was marked slow; FEM on a 40 x 40
    mesh: +2.3 %, the finite body and the finite strain)."""
    assert abs(_hertz([])) <= 0.05


def test_hertz_force_coarse_gap_tolerance():
    """Default-suite variant: the same mesh with the default penetration tolerance
    1e-2 mm (fewer augmentations; the gap may bias d by up to 20 %, P by up to 30 %).
    Tolerance 5 %; measured -1.66 % in 0.6 s (-2.4 % earlier)."""
    assert abs(_hertz(["contact.tol_gap=1e-2"])) <= 0.05


def test_hertz_linear_basis_default_vci():
    """The linear basis with its default VCI order 0 carries the contact case (one step);
    with order 1 it stalls in Newton (|R|/ref ~3e-5 at t = 0.031 here, 0.016 with the
    case's tight gap tolerance), the reason that order is opt-in.
    Tolerance 5 % of Hertz, as above; measured -1.75 % in 0.7 s."""
    assert abs(_hertz(["contact.tol_gap=1e-2", "efg.basis=linear"])) <= 0.05


# ----------------------------------------------------- 5. too small a support, CLI

def test_too_small_support_fails_cleanly(tmp_path):
    cmd = [sys.executable, "-m", "compare", "run",
           str(VERIFY / "homogeneous_compression.toml"), "--method", "efg", "--quiet",
           "--set", "efg.support_factor=0.6", "--out", str(tmp_path / "out")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("error:")
    assert "point" in line and "(R, Z)" in line                 # names the point
    assert "sees 3 node(s)" in line and "at least 6" in line    # the coverage
    assert "support_factor" in line and "basis='linear'" in line  # what to change


# ------------------------------------------- 1b. patch test with consistent integration

@pytest.mark.parametrize("basis", ["linear", "quadratic"])
@pytest.mark.parametrize("load", ["small", "finite"])
def test_patch_with_variationally_consistent_integration(basis, load, monkeypatch):
    """The same patch test with the case default integration = "vci" (efg/vci.py: the
    7-point rule with corrected test gradients). Measured: |u_h - u|/|u| = 9.8e-6 /
    7.8e-6 (linear, small / finite), 6.4e-6 / 8.4e-6 (quadratic); |F_h - F| = 2.4e-4,
    1.8e-4, 2.2e-4, 2.9e-4 times |H| (the plain rule: 6e-3 and 0.12). The remainder
    comes from the point-wise multipliers of the boundary constraints."""
    import efg.discretization as ed
    monkeypatch.setattr(sys.modules[__name__], "efg_discretization",
                        lambda mesh, b, s: ed.efg_discretization(mesh, b, s, integration="vci"))
    a, d, steps = PATCH[load]
    eu, eF = _patch(basis, a, d, steps)
    assert eu <= 1e-4, f"u error {eu:.3e}"
    # |F_h - F| against the imposed |H| (measured <= 2.9e-4; the plain rule 0.12)
    assert eF <= 1e-3, f"F error {eF:.3e} times |H|"

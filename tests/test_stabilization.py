"""Viscous stabilization (``solver.stabilization``): the lumped volume matrix, and the
extra force it costs on homogeneous compression against the bar solution."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foamfe.case import build_material, build_mesh, load_case
from foamfe.fem import fem_discretization
from foamfe.problem import body_size, build_problem, solver_settings, stabilization_damping
from foamfe.solver import Solver

VERIFY = Path(__file__).resolve().parents[1] / "cases" / "verify"
CASE = VERIFY / "homogeneous_compression.toml"  # R = 10, H = 20, plate moves -10


@pytest.mark.parametrize("method", ["fem", "efg"])
def test_damping_is_a_positive_lumped_volume_matrix(method):
    """c_i > 0, sum_I m_I = V, and the first moment sum_I m_I Z_I = V H / 2 (HRZ
    lumping reproduces it on a structured mesh of a cylinder)."""
    from compare.run import build_discretization

    case = load_case(CASE)
    mesh = build_mesh(case)
    disc = build_discretization(case, mesh, method)
    zeta, E0 = 1e-3, 7.0
    c = stabilization_damping(disc, zeta, E0)
    assert c.shape == (disc.ndofs,) and np.all(c > 0)
    assert np.array_equal(c[0::2], c[1::2])
    m = c[1::2] / (zeta * E0 / body_size(disc) ** 2)
    V = disc.volume.weight.sum()
    assert m.sum() == pytest.approx(V, rel=1e-12)
    assert m @ mesh.nodes[:, 1] == pytest.approx(V * 20.0 / 2, rel=1e-2)


def test_damping_lumping_is_hrz_on_six_node_triangles():
    """The diagonal of the consistent volume matrix of a TRI6 cell is A/30 at each corner
    and 8A/45 at each mid-edge node (exact integrals of N_i^2); HRZ scales it to the
    volume. On a thin ring far from the axis (2 pi R constant to 1e-4) the lumped m must
    be those weights times 2 pi R, summed over the cells of each node."""
    from foamfe.geometry import tube

    mesh = tube(1e4, 1e4 + 2.0, 3.0, 2, 3)
    disc = fem_discretization(mesh)
    zeta, E0 = 1e-3, 7.0
    m = stabilization_damping(disc, zeta, E0)[1::2] / (zeta * E0 / body_size(disc) ** 2)
    v = mesh.nodes[mesh.cells]
    area = 0.5 * np.abs((v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1])
                        - (v[:, 2, 0] - v[:, 0, 0]) * (v[:, 1, 1] - v[:, 0, 1]))
    diag = np.zeros(len(mesh.nodes))
    np.add.at(diag, mesh.cells[:, :3], (area / 30.0)[:, None])
    np.add.at(diag, mesh.cells[:, 3:], (8.0 * area / 45.0)[:, None])
    expected = diag * disc.volume.weight.sum() / diag.sum()
    np.testing.assert_allclose(m, expected, rtol=3e-4)


def _forces(zeta: float):
    case = load_case(CASE, overrides=["contact.tol_gap=1e-7", "loading.adaptive=false",
                                      "loading.steps=40", f"solver.stabilization={zeta}",
                                      "solver.stabilization_adaptive=false"])
    mesh = build_mesh(case)
    problem = build_problem(case, fem_discretization(mesh), build_material(case))
    solver = Solver(problem, solver_settings(case))
    status, reason = solver.run()
    assert status == "finished", reason
    return np.array([r.force for r in solver.history]), problem, mesh, solver


def test_viscous_force_on_homogeneous_compression_matches_the_bar_solution():
    """Plate speed d = 10 mm per unit t over H = 20: v_z = -d Z / H at every node, so the
    viscous body force is b_z = c v_z, linear in Z. With ends held by the plate and the
    base and uniform (plastic, nu_p = 0: axial) stiffness, the plate carries the share
    Z/H of it: dF = sum_I c_I (d Z_I / H) (Z_I / H) (the 1-D bar with a body force)."""
    f0, *_ = _forces(0.0)
    f1, problem, mesh, solver = _forces(1e-3)
    Z = mesh.nodes[:, 1]
    predicted = problem.damping[1::2] @ (10.0 * Z / 20.0 * Z / 20.0)
    plastic = slice(5, None)  # after the first, elastic-plastic steps
    np.testing.assert_allclose((f1 - f0)[plastic], predicted, rtol=0.02)
    assert (f1 - f0)[-1] / f0[-1] < 0.01  # zeta = 1e-3 costs < 1 % of the force here
    assert 0 < solver.history[-1].viscous < 0.01 and solver.viscous_work > 0


def test_adaptive_stabilization_stays_off_while_steps_converge():
    """Adaptive (the default) applies the damping only after a failed step: on a run that
    never fails the answer is exactly the unstabilized one."""
    case = load_case(CASE, overrides=["solver.stabilization=0.05"])
    problem = build_problem(case, fem_discretization(build_mesh(case)), build_material(case))
    solver = Solver(problem, solver_settings(case))
    assert solver.run()[0] == "finished"
    plain = Solver(build_problem(load_case(CASE), fem_discretization(build_mesh(case)),
                                 build_material(case)), solver_settings(case))
    assert plain.run()[0] == "finished"
    assert [r.force for r in solver.history] == [r.force for r in plain.history]
    assert solver.viscous_work == 0.0 and solver.damping_scale == 0.0

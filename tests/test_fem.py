"""The scikit-fem TRI6 discretization against exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from foamfe.assembly import Assembler
from foamfe.fem import cell_basis, dof_permutation, fem_discretization, skfem_mesh
from foamfe.geometry import cylinder, frustum, tube
from foamfe.quadrature import edge_points, volume_points

MESHES = {
    "cylinder": lambda: cylinder(25.0, 50.0, 4, 6),
    "graded_cylinder": lambda: cylinder(60.0, 50.0, 5, 4, grading_r=0.4, grading_z=2.0),
    "frustum": lambda: frustum(60.0, 30.0, 120.0, 3, 5, grading_z=0.6),
    "tube": lambda: tube(10.0, 20.0, 30.0, 3, 4),
}


@pytest.fixture(scope="module", params=list(MESHES))
def case(request):
    mesh = MESHES[request.param]()
    return request.param, mesh, fem_discretization(mesh)


def quadratic(X):
    """A full quadratic in (R, Z), its value and gradient."""
    R, Z = X[..., 0], X[..., 1]
    f = 0.3 - 1.7 * R + 0.9 * Z + 0.21 * R**2 - 0.13 * R * Z + 0.07 * Z**2
    return f, -1.7 + 0.42 * R - 0.13 * Z, 0.9 - 0.13 * R + 0.14 * Z


def point_sets(disc):
    yield "volume", disc.volume
    yield from disc.boundary.items()


def test_partition_of_unity_and_gradients(case):
    _, _, disc = case
    for name, ps in point_sets(disc):
        assert np.abs(ps.N.sum(axis=1) - 1).max() < 1e-13, name
        scale = 1 / disc.mesh.cell_size().min()
        assert np.abs(ps.dN_dR.sum(axis=1)).max() < 1e-12 * scale, name
        assert np.abs(ps.dN_dZ.sum(axis=1)).max() < 1e-12 * scale, name


def test_quadratic_fields_reproduced_exactly(case):
    _, mesh, disc = case
    fn, _, _ = quadratic(mesh.nodes)
    for name, ps in point_sets(disc):
        f, fR, fZ = quadratic(ps.X)
        fi = fn[ps.nodes]
        scale = np.abs(f).max()
        assert np.abs((ps.N * fi).sum(axis=1) - f).max() < 1e-12 * scale, name
        assert np.abs((ps.dN_dR * fi).sum(axis=1) - fR).max() < 1e-11 * scale, name
        assert np.abs((ps.dN_dZ * fi).sum(axis=1) - fZ).max() < 1e-11 * scale, name


def test_volume_points_are_the_shared_rule(case):
    _, mesh, disc = case
    X, w, cell, _ = volume_points(mesh.nodes, mesh.cells)
    v = disc.volume
    assert v.group == 7 and v.size == 7 * len(mesh.cells)
    assert np.abs(v.X - X).max() < 1e-13 * np.abs(mesh.nodes).max()
    assert np.allclose(v.weight, w, rtol=1e-13, atol=0)
    assert np.array_equal(v.cell, cell)
    # each cell's 7 points see exactly that cell's 6 nodes, in Mesh6 order
    assert np.array_equal(v.nodes[::7], mesh.cells)
    assert np.all(v.nodes.reshape(-1, 7, 6) == mesh.cells[:, None, :])


def test_boundary_points_are_edge_points(case):
    _, mesh, disc = case
    assert set(disc.boundary) == set(mesh.edges)
    for name, ps in disc.boundary.items():
        e = mesh.edges[name]
        X, w, edge, _, normal = edge_points(mesh.nodes, e)
        assert ps.group == 3 and ps.size == 3 * len(e)
        assert np.abs(ps.X - X).max() < 1e-13 * np.abs(mesh.nodes).max(), name
        assert np.allclose(ps.weight, w, rtol=1e-13, atol=0), name
        assert np.array_equal(ps.cell, edge)
        assert np.allclose(ps.normal, normal, rtol=0, atol=1e-15)
        # the owning cell holds the edge; off-edge functions vanish on it
        on_edge = (ps.nodes[:, :, None] == np.repeat(e, 3, axis=0)[:, None, :]).any(axis=2)
        assert np.all(on_edge.sum(axis=1) == 3)
        assert np.abs(ps.N[~on_edge]).max() < 1e-14
        rows = ps.nodes[::3]
        owner = [np.flatnonzero((np.sort(mesh.cells, axis=1) == np.sort(r)).all(axis=1))
                 for r in rows]
        assert all(len(o) == 1 for o in owner)


def test_normals_point_outwards():
    mesh = frustum(60.0, 30.0, 120.0, 3, 4)
    b = fem_discretization(mesh).boundary
    assert np.allclose(b["bottom"].normal, [0, -1])
    assert np.allclose(b["top"].normal, [0, 1])
    assert np.allclose(b["axis"].normal, [-1, 0])
    slant = np.array([120.0, 30.0]) / np.hypot(120.0, 30.0)
    assert np.allclose(b["outer"].normal, slant)


def test_cylinder_volume_and_areas():
    Rc, H = 25.0, 50.0
    disc = fem_discretization(cylinder(Rc, H, 5, 7, grading_r=0.5, grading_z=1.7))
    assert disc.volume.weight.sum() == pytest.approx(np.pi * Rc**2 * H, rel=1e-13)
    b = disc.boundary
    assert b["outer"].weight.sum() == pytest.approx(2 * np.pi * Rc * H, rel=1e-13)
    assert b["top"].weight.sum() == pytest.approx(np.pi * Rc**2, rel=1e-13)
    assert b["bottom"].weight.sum() == pytest.approx(np.pi * Rc**2, rel=1e-13)
    assert np.all(b["axis"].weight == 0)  # 2 pi R ds with R = 0


def test_frustum_and_tube_volume_and_areas():
    r1, r2, H = 60.0, 30.0, 120.0
    disc = fem_discretization(frustum(r1, r2, H, 4, 6, grading_r=0.7))
    exact = np.pi * H / 3 * (r1**2 + r1 * r2 + r2**2)
    assert disc.volume.weight.sum() == pytest.approx(exact, rel=1e-13)
    lateral = np.pi * (r1 + r2) * np.hypot(H, r1 - r2)
    assert disc.boundary["outer"].weight.sum() == pytest.approx(lateral, rel=1e-13)
    assert disc.boundary["top"].weight.sum() == pytest.approx(np.pi * r2**2, rel=1e-13)

    a, c, h = 10.0, 20.0, 30.0
    disc = fem_discretization(tube(a, c, h, 3, 4))
    assert disc.volume.weight.sum() == pytest.approx(np.pi * (c**2 - a**2) * h, rel=1e-13)
    assert disc.boundary["inner"].weight.sum() == pytest.approx(2 * np.pi * a * h, rel=1e-13)
    assert disc.boundary["outer"].weight.sum() == pytest.approx(2 * np.pi * c * h, rel=1e-13)


def test_dof_permutation_is_a_bijection_onto_nodes():
    mesh = frustum(60.0, 30.0, 120.0, 3, 4)
    basis = cell_basis(mesh)
    perm = dof_permutation(basis, mesh)
    assert np.array_equal(np.sort(perm), np.arange(len(mesh.nodes)))
    assert np.allclose(basis.doflocs.T, mesh.nodes[perm], rtol=0, atol=1e-12)
    disc = fem_discretization(mesh)
    assert disc.interpolating and disc.node_values is None and disc.method == "fem"


def _skfem_tangent(mesh, A):
    """Reference: skfem BilinearForm of  int dF(v) : A : dF(u) 2 pi r dA  in skfem order."""
    from skfem import BilinearForm, ElementTriP2, ElementVector, asm
    from skfem.helpers import grad
    from skfem.assembly import CellBasis

    from foamfe.quadrature import triangle_rule

    xi, w = triangle_rule()
    m = skfem_mesh(mesh)
    vb = CellBasis(m, ElementVector(ElementTriP2()), quadrature=(xi.T.copy(), w))

    @BilinearForm
    def form(u, v, wp):
        r = wp.x[0]
        gu, gv = grad(u), grad(v)
        Fu = [gu[0, 0], gu[0, 1], gu[1, 0], gu[1, 1], u[0] / r]
        Fv = [gv[0, 0], gv[0, 1], gv[1, 0], gv[1, 1], v[0] / r]
        return 2 * np.pi * r * sum(Fv[i] * A[i, j] * Fu[j]
                                   for i in range(5) for j in range(5))

    K = asm(form, vb).toarray()
    # skfem vector DOF (component c of scalar DOF s) -> our DOF 2 * node + c
    sb = cell_basis(mesh, m)
    perm = dof_permutation(sb, mesh)
    ours = np.empty(vb.N, dtype=int)
    for c in range(2):
        ours[vb.nodal_dofs[c]] = 2 * perm[sb.nodal_dofs[0]] + c
        ours[vb.facet_dofs[c]] = 2 * perm[sb.facet_dofs[0]] + c
    assert np.array_equal(np.sort(ours), np.arange(vb.N))
    return K, ours


def _elastic_A(E=8.9, nu=0.25):
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    A = np.zeros((5, 5))
    for i in (0, 3, 4):
        for j in (0, 3, 4):
            A[i, j] = lam + (2 * mu if i == j else 0)
    A[1:3, 1:3] = mu  # sym(grad): shear enters as (u_r,Z + u_z,R)
    return A


@pytest.mark.parametrize("kind", ["elastic", "random_nonsymmetric"])
def test_tangent_matches_skfem_bilinear_form(kind):
    mesh = frustum(6.0, 3.0, 8.0, 3, 3)
    disc = fem_discretization(mesh)
    A = _elastic_A() if kind == "elastic" else np.random.default_rng(3).normal(size=(5, 5))
    K_ref, ours = _skfem_tangent(mesh, A)
    n = disc.volume.size
    K = Assembler(disc.volume, disc.ndofs).tangent(np.broadcast_to(A, (n, 5, 5)).copy())
    K = K.toarray()[np.ix_(ours, ours)]
    err = np.abs(K - K_ref).max() / np.abs(K_ref).max()
    assert err < 1e-13, err


@pytest.mark.parametrize("s", [1, 2, 3, 4])
def test_composite_triangle_rule_is_exact_to_degree_five(s):
    """int x^a y^b over the reference triangle = a! b! / (a + b + 2)! for a + b <= 5,
    with 7 s^2 points, all inside; s = 1 is the 7-point rule itself."""
    from math import factorial

    from foamfe.quadrature import composite_triangle_rule, triangle_rule

    xi, w = composite_triangle_rule(s)
    assert xi.shape == (7 * s * s, 2) and (xi > 0).all() and (xi.sum(1) < 1).all()
    for a in range(6):
        for b in range(6 - a):
            exact = factorial(a) * factorial(b) / factorial(a + b + 2)
            assert (w * xi[:, 0]**a * xi[:, 1]**b).sum() == pytest.approx(exact, rel=1e-13)
    if s == 1:
        np.testing.assert_array_equal(xi, triangle_rule()[0])


def test_composite_triangle_rule_converges_on_a_kink():
    """A function with a kink inside the cell (as MLS functions have where a support
    ends): the error of the 7-point rule does not depend on h, but falls with the
    number of sub-triangles (measured 5.8e-3, 5.8e-4, 3.0e-4, 1.4e-4 relative)."""
    from foamfe.quadrature import composite_triangle_rule

    def f(x):
        return np.maximum(0.0, x[:, 0] + 2 * x[:, 1] - 0.7) ** 2

    xf, wf = composite_triangle_rule(64)   # reference: 28672 points
    exact = (wf * f(xf)).sum()
    err = [abs((w * f(x)).sum() / exact - 1) for x, w in map(composite_triangle_rule, (1, 2, 3, 4))]
    assert err[3] < 0.05 * err[0], err

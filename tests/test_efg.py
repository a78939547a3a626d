"""EFG discretization: weights, supports, neighbours, MLS consistency, stability."""

import re

import numpy as np
import pytest

from efg import (EFGStabilityError, efg_discretization, group_rows, mls_shape,
                 support_radii, support_statistics)
from efg.mls import exponents, spd_inverse
from efg.weights import cubic, quartic, weight_function
from foamfe.geometry import cylinder, frustum, tube
from foamfe.quadrature import edge_points, volume_points

MESHES = {
    "cylinder": lambda: cylinder(2.0, 3.0, 4, 6),
    # strongly graded: exercises the per-node-radius neighbour query
    "graded-cylinder": lambda: cylinder(10.0, 10.0, 8, 8, grading_r=0.15, grading_z=0.15),
    "tube": lambda: tube(1.0, 3.0, 2.0, 6, 6, grading_r=0.2),
    "frustum": lambda: frustum(3.0, 1.5, 4.0, 4, 6, grading_z=0.5),
    # micrometre scale: nothing may depend on absolute lengths
    "micro": lambda: cylinder(0.02, 0.03, 4, 6),
}


# ---------------------------------------------------------------- weight functions

@pytest.mark.parametrize("name", ["quartic", "cubic"])
def test_weight_derivative_matches_finite_differences(name):
    w = weight_function(name)
    r = np.linspace(0.01, 1.2, 237)
    h = 1e-6
    fd = (w(r + h)[0] - w(r - h)[0]) / (2 * h)
    np.testing.assert_allclose(w(r)[1] * r, fd, atol=1e-8)


def test_quartic_values():
    r = np.array([0.0, 0.25, 0.5, 1.0, 1.5])
    w, g = quartic(r)
    np.testing.assert_allclose(w, [1.0, 1 - 6 / 16 + 8 / 64 - 3 / 256, 0.3125, 0.0, 0.0],
                               atol=1e-15)
    np.testing.assert_allclose(g[:2], [-12.0, -12 * 0.75**2])
    assert g[-1] == 0.0


def test_cubic_values_and_continuity():
    w, _ = cubic(np.array([0.0, 0.5 - 1e-12, 0.5 + 1e-12, 1.0]))
    np.testing.assert_allclose(w, [2 / 3, 1 / 6, 1 / 6, 0.0], atol=1e-10)
    with pytest.raises(ValueError, match="quartic"):
        weight_function("gaussian")


def test_weight_gradient_in_x_matches_finite_differences():
    """grad_x w = (w'/r) (x - x_I) / r_I^2, checked in 2D by central differences."""
    xI, rI = np.array([0.3, -0.2]), 0.7
    x = np.array([[0.5, 0.1], [0.3, -0.2 + 1e-3], [0.9, -0.1], [0.0, 0.2]])

    def w_at(y):
        return quartic(np.linalg.norm(y - xI, axis=-1) / rI)[0]

    g = quartic(np.linalg.norm(x - xI, axis=-1) / rI)[1]
    grad = g[:, None] * (x - xI) / rI**2
    h = 1e-6
    for c in range(2):
        e = np.zeros(2)
        e[c] = h
        np.testing.assert_allclose(grad[:, c], (w_at(x + e) - w_at(x - e)) / (2 * h),
                                   atol=1e-8)


# ---------------------------------------------------------------- supports, neighbours

def test_support_radii_brute_force():
    mesh = MESHES["tube"]()
    r = support_radii(mesh.nodes, mesh.cells, 1.5)
    ref = np.zeros(len(mesh.nodes))
    for cell in mesh.cells:
        for i in cell:
            for j in cell:
                ref[i] = max(ref[i], np.linalg.norm(mesh.nodes[i] - mesh.nodes[j]))
    np.testing.assert_allclose(r, 1.5 * ref, rtol=1e-14)


@pytest.mark.parametrize("kernels", ["numpy", "compiled"])
@pytest.mark.parametrize("name", ["cylinder", "graded-cylinder", "frustum"])
@pytest.mark.parametrize("factor", [0.8, 1.5, 2.5])
def test_group_rows_brute_force(monkeypatch, kernels, name, factor):
    """The rows of the cells' points, and of single points at the nodes (where node
    distances tie with the radii on regular meshes), against all pairs."""
    if kernels == "compiled":
        pytest.importorskip("numba")
        monkeypatch.delenv("FOAMFE_KERNELS", raising=False)
    else:
        monkeypatch.setenv("FOAMFE_KERNELS", "numpy")
    mesh = MESHES[name]()
    radii = support_radii(mesh.nodes, mesh.cells, factor)
    for X, group in ((volume_points(mesh.nodes, mesh.cells)[0], 7), (mesh.nodes, 1)):
        rows, valid = group_rows(X, group, mesh.nodes, radii)
        d2 = ((X[:, None] - mesh.nodes[None]) ** 2).sum(axis=-1)  # (n, nn)
        inside = (d2 < radii[None] ** 2).reshape(-1, group, len(mesh.nodes)).any(axis=1)
        for g in range(len(rows)):
            assert list(rows[g][valid[g]]) == list(np.flatnonzero(inside[g]))
        assert rows.shape[1] == inside.sum(axis=1).max()
        # padding repeats the first id of the row
        np.testing.assert_array_equal(np.where(valid, rows, rows[:, :1]), rows)


@pytest.mark.parametrize("kernels", ["numpy", "compiled"])
def test_group_rows_of_no_points_and_of_uncovered_points(monkeypatch, kernels):
    if kernels == "compiled":
        pytest.importorskip("numba")
        monkeypatch.delenv("FOAMFE_KERNELS", raising=False)
    else:
        monkeypatch.setenv("FOAMFE_KERNELS", "numpy")
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    radii = np.array([0.5, 0.5, 0.0])  # the last node supports nothing
    rows, valid = group_rows(np.zeros((0, 2)), 3, nodes, radii)
    assert rows.shape == valid.shape == (0, 1)
    rows, valid = group_rows(np.array([[5.0, 5.0], [0.1, 0.0], [0.9, 0.1]]), 1, nodes, radii)
    np.testing.assert_array_equal(rows[:, 0], [0, 0, 1])
    np.testing.assert_array_equal(valid[:, 0], [False, True, True])


# ---------------------------------------------------------------- MLS against a reference

def _reference_mls(x, nodes, radii, degree, origin=np.array([2.5, 1.5])):
    """Textbook MLS, one point, np.linalg.solve; the basis in coordinates relative to
    a fixed origin (Phi does not depend on it; without it the unscaled quadratic basis
    at R ~ 3 loses 6 digits to round-off, too many for finite differences)."""
    e = exponents(degree)
    x, nodes = x - origin, nodes - origin
    P = np.prod(nodes[:, None, :] ** e[None], axis=-1)  # (nn, m)
    w = quartic(np.linalg.norm(nodes - x, axis=-1) / radii)[0]
    A = (w[:, None, None] * P[:, :, None] * P[:, None, :]).sum(0)
    p = np.prod(x[None] ** e, axis=-1)
    return w * (P @ np.linalg.solve(A, p))


@pytest.mark.parametrize("degree", [1, 2])
def test_mls_shape_matches_reference_and_finite_differences(degree):
    rng = np.random.default_rng(1)
    nodes = rng.uniform(0, 1, (40, 2)) + [2.0, 1.0]
    radii = rng.uniform(0.45, 0.6, 40)
    xp = np.array([[[2.5, 1.5], [2.45, 1.6], [2.6, 1.4]]])
    sv = mls_shape(xp, nodes[None], radii[None], np.ones((1, 40), bool), degree, quartic)
    h = 1e-6
    for j, x in enumerate(xp[0]):
        np.testing.assert_allclose(sv.N[0, j], _reference_mls(x, nodes, radii, degree),
                                   atol=1e-10)
        for c, dN in enumerate((sv.dN_dR, sv.dN_dZ)):
            e = np.zeros(2)
            e[c] = h
            fd = (_reference_mls(x + e, nodes, radii, degree)
                  - _reference_mls(x - e, nodes, radii, degree)) / (2 * h)
            np.testing.assert_allclose(dN[0, j], fd, atol=1e-7)
    assert (sv.count == (np.linalg.norm(xp[0][:, None] - nodes, axis=-1) < radii).sum(1)).all()


def test_spd_inverse_and_condition_number():
    rng = np.random.default_rng(2)
    B = rng.standard_normal((50, 6, 9))
    A = B @ B.transpose(0, 2, 1)
    A[0] = np.diag([1.0, 1e-3, 1e3, 2.0, 5.0, 1e-6])
    Ainv, ok = spd_inverse(np.moveaxis(A, 0, -1))
    assert ok.all()
    np.testing.assert_allclose(Ainv, np.linalg.inv(A), rtol=1e-9,
                               atol=1e-12 * np.abs(np.linalg.inv(A)).max())
    singular = A[1].copy()
    singular[:, 0] = singular[0, :] = 0.0
    assert not spd_inverse(singular[..., None])[1][0]


def test_mls_condition_number_is_the_1_norm_one():
    """cond reported by mls_shape equals np.linalg.cond(A, 1) of the scaled basis."""
    rng = np.random.default_rng(3)
    nodes = rng.uniform(0, 1, (30, 2))
    radii = np.full(30, 0.6)
    xp = np.array([[[0.5, 0.5], [0.4, 0.55]]])
    sv = mls_shape(xp, nodes[None], radii[None], np.ones((1, 30), bool), 2, quartic)
    centre, h = xp[0].mean(0), radii.mean()
    e = exponents(2)
    P = np.prod(((nodes - centre) / h)[:, None, :] ** e[None], axis=-1)
    for j, x in enumerate(xp[0]):
        w = quartic(np.linalg.norm(nodes - x, axis=-1) / radii)[0]
        A = (w[:, None, None] * P[:, :, None] * P[:, None, :]).sum(0)
        assert sv.cond[0, j] == pytest.approx(np.linalg.cond(A, 1), rel=1e-8)


# ---------------------------------------------------------------- discretization

def _point_sets(disc):
    yield "volume", disc.volume
    yield from disc.boundary.items()


@pytest.fixture(scope="module", params=[(n, b, w) for n in MESHES
                                        for b, w in [("quadratic", "quartic"),
                                                     ("linear", "quartic"),
                                                     ("quadratic", "cubic")]],
                ids=lambda p: "-".join(p))
def built(request):
    name, basis, weight = request.param
    mesh = MESHES[name]()
    disc, info = efg_discretization(mesh, basis=basis, weight=weight, return_info=True)
    return mesh, basis, disc, info


def test_reproduction_of_the_basis_and_its_derivatives(built):
    """sum Phi_I q(x_I) = q(x), sum dPhi_I q(x_I) = dq(x) at every point.

    q runs over the monomials of the basis in coordinates shifted to the point and
    scaled by the mesh size h, ((x_I - x)/h)^a ((z_I - z)/h)^b, so that the exact values
    are 1 for a = b = 0 and 0 otherwise; derivatives are multiplied by h.
    """
    mesh, basis, disc, _ = built
    h = mesh.cell_size().max()
    for label, ps in _point_sets(disc):
        X = mesh.nodes[ps.nodes]  # (n, k, 2)
        xi = (X[..., 0] - ps.R[:, None]) / h
        eta = (X[..., 1] - ps.Z[:, None]) / h
        for a, b in exponents(2 if basis == "quadratic" else 1):
            q = xi**a * eta**b
            err0 = np.abs((ps.N * q).sum(1) - float(a == 0 and b == 0)).max()
            errR = np.abs(h * (ps.dN_dR * q).sum(1) - float(a == 1 and b == 0)).max()
            errZ = np.abs(h * (ps.dN_dZ * q).sum(1) - float(a == 0 and b == 1)).max()
            assert max(err0, errR, errZ) <= 1e-10, (label, a, b, err0, errR, errZ)


def test_reproduction_in_global_coordinates(built):
    """Sum Phi_I R_I = R, sum dPhi_I/dR R_I^2 = 2R, ... relative to the field scale."""
    mesh, basis, disc, _ = built
    L = np.abs(mesh.nodes).max()
    for label, ps in _point_sets(disc):
        X = mesh.nodes[ps.nodes]
        R, Z = X[..., 0], X[..., 1]
        assert np.abs((ps.N * R).sum(1) - ps.R).max() <= 1e-10 * L
        assert np.abs((ps.dN_dZ * Z).sum(1) - 1.0).max() <= 1e-10
        assert np.abs((ps.dN_dR * Z).sum(1)).max() <= 1e-10
        if basis == "quadratic":
            assert np.abs((ps.N * R * Z).sum(1) - ps.R * ps.Z).max() <= 1e-10 * L**2
            assert np.abs((ps.dN_dR * R**2).sum(1) - 2 * ps.R).max() <= 1e-10 * L
            assert np.abs((ps.dN_dZ * R * Z).sum(1) - ps.R).max() <= 1e-10 * L


def test_points_and_weights_identical_to_the_shared_quadrature(built):
    mesh, _, disc, _ = built
    X, w, cell, _ = volume_points(mesh.nodes, mesh.cells)
    v = disc.volume
    np.testing.assert_array_equal(v.R, X[:, 0])
    np.testing.assert_array_equal(v.Z, X[:, 1])
    np.testing.assert_array_equal(v.weight, w)
    np.testing.assert_array_equal(v.cell, cell)
    assert v.group == 7 and disc.method == "efg" and not disc.interpolating
    assert set(disc.boundary) == set(mesh.edges)
    for name, edges in mesh.edges.items():
        Xe, we, edge, _, normal = edge_points(mesh.nodes, edges)
        b = disc.boundary[name]
        np.testing.assert_array_equal(b.X, Xe)
        np.testing.assert_array_equal(b.weight, we)
        np.testing.assert_array_equal(b.cell, edge)
        np.testing.assert_array_equal(b.normal, normal)
        assert b.group == 3


def test_rows_are_shared_by_groups_and_padding_is_inert(built):
    mesh, basis, disc, info = built
    m = len(exponents(2 if basis == "quadratic" else 1))
    for label, ps in _point_sets(disc):
        n, k = ps.nodes.shape
        rows = ps.nodes.reshape(-1, ps.group, k)
        assert (rows == rows[:, :1]).all(), label
        assert ps.nodes.min() >= 0 and ps.nodes.max() < len(mesh.nodes)
        # a node id appears once per row with nonzero values; repeats are padding
        for r, N in zip(ps.nodes[:: ps.group], ps.N[:: ps.group]):
            ids, first = np.unique(r, return_index=True)
            pad = np.setdiff1d(np.arange(k), first)
            assert np.all(N[pad] == 0)
        assert ((ps.N != 0).sum(1) >= m).all(), label
    assert (info.volume.count >= m).all() and np.isfinite(info.volume.cond).all()
    assert info.volume.width == disc.volume.nodes.shape[1]


def test_node_values_reproduce_the_basis_at_the_nodes(built):
    mesh, basis, disc, _ = built
    Phi = disc.node_values
    assert Phi.shape == (len(mesh.nodes),) * 2
    R, Z = mesh.nodes.T
    fields = [np.ones_like(R), R, Z] + ([R**2, R * Z, Z**2] if basis == "quadratic" else [])
    L = np.abs(mesh.nodes).max()
    for f in fields:
        assert np.abs(Phi @ f - f).max() <= 1e-10 * max(1.0, np.abs(f).max()), f
    # u_h at the nodes of a linear displacement field
    rng = np.random.default_rng(0)
    a, B = rng.standard_normal(2), rng.standard_normal((2, 2))
    u = a + mesh.nodes @ B.T
    np.testing.assert_allclose(disc.displacement_at_nodes(u.ravel()), u, atol=1e-10 * L)
    # and MLS does not interpolate: node_values is not the identity
    assert np.abs(Phi.diagonal() - 1).max() > 1e-3


def test_small_support_raises_a_helpful_error():
    mesh = MESHES["cylinder"]()
    with pytest.raises(EFGStabilityError) as exc:
        efg_discretization(mesh, basis="quadratic", support_factor=0.6)
    msg = str(exc.value)
    assert isinstance(exc.value, ValueError)
    assert re.search(r"point \d+ \(R, Z\) = \([-\d.e]+, [-\d.e]+\)", msg), msg
    assert re.search(r"sees \d+ node\(s\).*needs at least 6", msg), msg
    assert "cond(A)" in msg and "basis='linear'" in msg, msg
    s_req = float(re.search(r"support_factor to at least ([\d.]+)", msg).group(1))
    assert 0.6 < s_req <= 1.05, msg
    assert re.search(r"of \d+ nodal points", msg), msg   # every point set was checked
    efg_discretization(mesh, basis="quadratic", support_factor=s_req)  # the fix is enough


@pytest.mark.parametrize("name", list(MESHES))
def test_any_support_factor_above_one_is_stable(name):
    """Every point then sees the 6 unisolvent nodes of its own cell."""
    disc = efg_discretization(MESHES[name](), basis="quadratic", support_factor=1.01)
    assert ((disc.volume.N != 0).sum(1) >= 6).all()


def test_ill_conditioning_is_rejected():
    with pytest.raises(EFGStabilityError, match="max_condition"):
        efg_discretization(MESHES["cylinder"](), max_condition=10.0)


def test_bad_settings_are_rejected():
    mesh = MESHES["cylinder"]()
    with pytest.raises(ValueError, match="basis"):
        efg_discretization(mesh, basis="cubic")
    with pytest.raises(ValueError, match="support_factor"):
        efg_discretization(mesh, support_factor=0.0)
    with pytest.raises(ValueError, match="weight"):
        efg_discretization(mesh, weight="gauss")


def test_support_statistics_brute_force():
    mesh = MESHES["frustum"]()
    disc = efg_discretization(mesh)
    st = support_statistics(disc)
    v = disc.volume
    pairs = set()
    for r, N in zip(v.nodes[::7], v.N.reshape(-1, 7, v.nodes.shape[1])):
        ids = r[(N != 0).any(axis=0)]
        pairs.update((i, j) for i in ids for j in ids)
    assert st["matrix_nnz"] == 4 * len(pairs)
    assert st["row_width"] == v.nodes.shape[1]
    assert st["mean_neighbours"] == pytest.approx((v.N != 0).sum(1).mean())
    assert st["points"] == v.size


def test_bench_runs():
    from efg.bench import setup_report, setup_throughput
    mesh = MESHES["cylinder"]()
    assert setup_throughput(mesh, repeat=1) > 0
    rep = setup_report(mesh, repeat=1)
    assert rep["points"] == 7 * len(mesh.cells) + 3 * sum(map(len, mesh.edges.values()))
    assert rep["row_width"] >= rep["max_neighbours"] >= rep["mean_neighbours"] >= 6


def test_efg_never_imports_scikit_fem():
    import subprocess
    import sys
    from pathlib import Path
    code = "import sys, efg, efg.bench; sys.exit('skfem' in sys.modules)"
    root = Path(__file__).resolve().parents[1]
    assert subprocess.run([sys.executable, "-c", code], cwd=root).returncode == 0


def test_node_values_do_not_depend_on_the_evaluation_grouping():
    from efg.discretization import _node_values
    from efg.support import NodeSearch
    mesh = MESHES["frustum"]()
    r = support_radii(mesh.nodes, mesh.cells, 1.5)
    search = NodeSearch(mesh.nodes, r)
    one = _node_values(mesh.nodes, r, 2, quartic, search, group=1)
    four = _node_values(mesh.nodes, r, 2, quartic, search, group=4)
    assert abs(one[0] - four[0]).max() <= 1e-13
    assert one[0].nnz == four[0].nnz
    np.testing.assert_array_equal(one[1], four[1])


def test_refined_integration_points():
    """cell_points = 7 s^2 puts the 7-point rule on s^2 sub-triangles of each cell, one
    row per cell; edge_points sets the Gauss points per edge. The rules integrate the
    body's volume and its boundary's areas as the default ones do, and the shape
    functions still reproduce the basis there."""
    mesh = MESHES["cylinder"]()
    base = efg_discretization(mesh)
    disc = efg_discretization(mesh, cell_points=28, edge_points=5)
    v = disc.volume
    assert v.group == 28 and v.size == 28 * len(mesh.cells)
    np.testing.assert_array_equal(v.cell, np.repeat(np.arange(len(mesh.cells)), 28))
    assert v.weight.sum() == pytest.approx(base.volume.weight.sum(), rel=1e-13)
    rows = v.nodes.reshape(-1, 28, v.nodes.shape[1])
    assert (rows == rows[:, :1]).all()
    for fine, coarse in zip(v.nodes[::28], base.volume.nodes[::7]):   # more points see more
        assert set(coarse) <= set(fine)
    for name, b in disc.boundary.items():
        assert b.group == 5 and b.size == 5 * len(mesh.edges[name])
        assert b.weight.sum() == pytest.approx(base.boundary[name].weight.sum(), rel=1e-13)
    for ps in (v, *disc.boundary.values()):
        X = mesh.nodes[ps.nodes]
        assert np.abs((ps.N * X[..., 0]).sum(1) - ps.R).max() <= 1e-10
        assert np.abs((ps.dN_dR * X[..., 0] * X[..., 1]).sum(1) - ps.Z).max() <= 1e-10
    with pytest.raises(ValueError, match="7 s"):
        efg_discretization(mesh, cell_points=30)

"""Results writers: curve, fields, summary, checkpoints, nodal projection."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import scipy.sparse as sp

from foamfe.discretization import Discretization
from foamfe.fem import fem_discretization
from foamfe.geometry import cylinder, frustum
from foamfe.output import RunWriter, project_to_nodes, write_case_toml


@pytest.fixture(scope="module")
def disc():
    return fem_discretization(frustum(6.0, 3.0, 8.0, 3, 4, grading_r=0.7))


def row(t, **extra):
    return {"t": t, "displacement": -3.0 * t, "force": 12.5 * t, "newton_iters": 4,
            "wall_time": 0.1 + t, **extra}


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


# ---------------------------------------------------------------- curve.csv

def test_curve_columns_and_rows(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    w.write_step(row(0.1, alm_iters=2, gap=1e-3))
    w.write_step({"gap": 2e-3, **row(0.2, alm_iters=1)})  # key order does not matter
    lines = read_csv(tmp_path / "fem" / "curve.csv")
    assert lines[0] == ["t", "displacement", "force", "newton_iters", "wall_time",
                        "alm_iters", "gap"]
    assert len(lines) == 3
    assert [float(x) for x in lines[2]] == [0.2, -0.6000000000000001, 2.5, 4, 0.30000000000000004,
                                            1, 2e-3]
    # floats round-trip exactly
    assert float(lines[1][1]) == -3.0 * 0.1


def test_curve_refuses_nan_inf_and_bad_rows(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    w.write_step(row(0.1))
    for bad in (row(0.2, ) | {"force": math.nan}, row(0.2) | {"wall_time": np.inf},
                row(0.2) | {"displacement": np.float64("nan")}):
        with pytest.raises(ValueError):
            w.write_step(bad)
    with pytest.raises(ValueError):
        w.write_step({"t": 0.3, "force": 1.0})  # required columns missing
    with pytest.raises(ValueError):
        w.write_step(row(0.3, surprise=1.0))  # columns are fixed by the first row
    assert len(read_csv(tmp_path / "fem" / "curve.csv")) == 2  # nothing bad written


# ---------------------------------------------------------------- fields

def fields_at(disc, t):
    X = disc.volume.X
    return {"q": t * (1 + X[:, 0]), "p": t * (2 - 0.5 * X[:, 1]),
            "eps_v_p": np.full(disc.volume.size, t), "rho_rel": 0.049 + 0 * X[:, 0]}


def test_fields_read_back_with_meshio_and_pyvista(tmp_path, disc):
    import meshio
    import pyvista as pv

    w = RunWriter(tmp_path, disc, "fem")
    times = [0.0, 0.25, 1.0]
    rng = np.random.default_rng(0)
    us = [t * rng.normal(size=disc.ndofs) for t in times]
    for t, u in zip(times, us):
        w.write_fields(t, u, fields_at(disc, t))
    d = tmp_path / "fem"
    assert [t for t, _ in w.snapshots()] == times

    nodes = disc.mesh.nodes
    for (t, rel), u in zip(w.snapshots(), us):
        m = meshio.read(d / rel)
        assert np.array_equal(m.points[:, :2], nodes) and np.all(m.points[:, 2] == 0)
        assert m.cells[0].type == "triangle6"
        assert np.array_equal(m.cells[0].data, disc.mesh.cells)
        assert np.array_equal(m.point_data["u"][:, :2], u.reshape(-1, 2))
        # linear and constant fields are projected exactly
        assert np.allclose(m.point_data["q"], t * (1 + nodes[:, 0]), rtol=1e-12, atol=1e-12)
        assert np.allclose(m.point_data["p"], t * (2 - 0.5 * nodes[:, 1]), rtol=1e-12,
                           atol=1e-12)
        assert np.allclose(m.point_data["rho_rel"], 0.049, rtol=1e-13)

    reader = pv.get_reader(str(d / "fields.pvd"))
    assert np.allclose(reader.time_values, times)
    reader.set_active_time_value(0.25)
    grid = reader.read()[0]
    assert grid.n_points == len(nodes) and grid.n_cells == len(disc.mesh.cells)
    assert np.allclose(grid["u"][:, :2], us[1].reshape(-1, 2))
    assert np.allclose(grid["eps_v_p"], 0.25)
    assert grid.volume == 0  # planar cells; area of the R-Z section:
    area = 0.5 * (6.0 + 3.0) * 8.0
    assert grid.area == pytest.approx(area, rel=1e-12)


def test_fields_use_displacement_at_nodes(tmp_path, disc):
    """For a non-interpolating method the written u is u_h(x_I) = Phi u."""
    nn = disc.nnodes
    Phi = sp.random(nn, nn, density=0.05, random_state=1, format="csr") + sp.eye(nn)
    efg = Discretization("efg", disc.mesh, disc.volume, disc.boundary, False, Phi)
    u = np.arange(disc.ndofs, dtype=float)
    w = RunWriter(tmp_path, efg, "efg")
    path = w.write_fields(0.5, u, {}, node_data={"marker": np.arange(nn)})
    import meshio
    m = meshio.read(path)
    assert np.allclose(m.point_data["u"][:, :2], Phi @ u.reshape(-1, 2), rtol=1e-14)
    assert np.array_equal(m.point_data["marker"], np.arange(nn))


def test_fields_refuse_nan(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    u = np.zeros(disc.ndofs)
    u[3] = np.nan
    with pytest.raises(ValueError):
        w.write_fields(0.1, u, {})
    with pytest.raises(ValueError):
        w.write_fields(0.1, np.zeros(disc.ndofs), {"q": np.full(disc.volume.size, np.inf)})
    assert w.snapshots() == []


# ---------------------------------------------------------------- run.json

def test_summary_keys_and_nan(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    w.write_summary({"status": "finished", "reason": "t = 1 reached", "steps": 20,
                     "newton_iterations": np.int64(87), "wall_time": np.float64(3.5),
                     "cutbacks": 1})
    s = json.loads((tmp_path / "fem" / "run.json").read_text())
    assert list(s)[:7] == ["method", "status", "reason", "steps", "newton_iterations",
                           "wall_time", "dofs"]
    assert s["method"] == "fem" and s["dofs"] == disc.ndofs and s["cutbacks"] == 1
    assert s["newton_iterations"] == 87 and s["wall_time"] == 3.5
    with pytest.raises(ValueError):
        w.write_summary({"status": "finished", "steps": 1, "newton_iterations": 1,
                         "wall_time": float("nan")})
    with pytest.raises(ValueError):
        w.write_summary({"status": "done", "steps": 1, "newton_iterations": 1,
                         "wall_time": 1.0})
    with pytest.raises(ValueError):
        w.write_summary({"status": "running"})
    assert json.loads((tmp_path / "fem" / "run.json").read_text()) == s  # untouched


# ---------------------------------------------------------------- checkpoints, restart

def test_checkpoint_round_trip(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    assert w.load_checkpoint() is None
    rng = np.random.default_rng(2)
    payload = {"t": 0.35, "step": 7, "u": rng.normal(size=disc.ndofs),
               "be": rng.normal(size=(disc.volume.size, 4)),
               "eps_v_p": rng.random(disc.volume.size)}
    w.save_checkpoint(payload)
    back = w.load_checkpoint()
    assert set(back) == set(payload)
    assert back["t"] == 0.35 and isinstance(back["t"], float)
    assert back["step"] == 7 and isinstance(back["step"], int)
    for k in ("u", "be", "eps_v_p"):
        assert np.array_equal(back[k], payload[k])
    assert not list((tmp_path / "fem").glob(".*tmp"))  # no temporary left behind


def test_restart_trims_after_checkpoint(tmp_path, disc):
    w = RunWriter(tmp_path, disc, "fem")
    for t in (0.1, 0.2, 0.3):
        w.write_step(row(t))
        w.write_fields(t, np.full(disc.ndofs, t), fields_at(disc, t))
        if t == 0.2:
            w.save_checkpoint({"t": t, "u": np.full(disc.ndofs, t)})
    # a kill in the middle of an append leaves a torn last line
    with open(tmp_path / "fem" / "curve.csv", "a") as f:
        f.write("0.4,-1.2,5")

    w2 = RunWriter(tmp_path, disc, "fem", restart=True)
    lines = read_csv(tmp_path / "fem" / "curve.csv")
    assert [float(r[0]) for r in lines[1:]] == [0.1, 0.2]
    assert [t for t, _ in w2.snapshots()] == [0.1, 0.2]
    assert not (tmp_path / "fem" / "fields" / "fields_00002.vtu").exists()
    w2.write_step(row(0.3))
    w2.write_fields(0.3, np.zeros(disc.ndofs), fields_at(disc, 0.3))
    assert [float(r[0]) for r in read_csv(tmp_path / "fem" / "curve.csv")[1:]] == [0.1, 0.2, 0.3]
    assert [t for t, _ in w2.snapshots()] == [0.1, 0.2, 0.3]

    # a fresh (non-restart) writer clears the previous run
    RunWriter(tmp_path, disc, "fem")
    d = tmp_path / "fem"
    assert not (d / "curve.csv").exists() and not (d / "checkpoint.npz").exists()
    assert not list((d / "fields").glob("*.vtu"))


# ---------------------------------------------------------------- projection

@pytest.mark.parametrize("mesh", [cylinder(25.0, 50.0, 4, 5, grading_r=0.5),
                                  frustum(60.0, 30.0, 120.0, 3, 5)], ids=["cyl", "frustum"])
def test_project_to_nodes_constant_and_linear(mesh):
    disc = fem_discretization(mesh)
    X, Xn = disc.volume.X, mesh.nodes
    assert np.allclose(project_to_nodes(disc, np.full(len(X), 3.25)), 3.25, rtol=1e-14)
    f = lambda x: 0.7 - 0.03 * x[:, 0] + 0.011 * x[:, 1]  # noqa: E731
    got = project_to_nodes(disc, f(X))
    assert np.abs(got - f(Xn)).max() < 1e-13 * np.abs(f(Xn)).max()
    # several components at once
    V = np.column_stack([f(X), 2 * X[:, 0]])
    got2 = project_to_nodes(disc, V)
    assert got2.shape == (len(Xn), 2)
    assert np.allclose(got2, np.column_stack([f(Xn), 2 * Xn[:, 0]]), rtol=1e-12, atol=1e-12)
    # cell means stay within the range of the point values, exact for constants
    g = np.sin(X[:, 0]) * X[:, 1]
    g0 = project_to_nodes(disc, g, order=0)
    assert g0.min() >= g.min() and g0.max() <= g.max()
    assert np.allclose(project_to_nodes(disc, np.full(len(X), -2.0), order=0), -2.0)


def test_project_to_nodes_is_not_exact_for_quadratics(disc):
    """The linear fit must not be mistaken for more than it is (guards the test above)."""
    X, Xn = disc.volume.X, disc.mesh.nodes
    got = project_to_nodes(disc, X[:, 0] ** 2)
    assert np.abs(got - Xn[:, 0] ** 2).max() > 1e-6


def test_results_files_are_readable_by_others(tmp_path):
    """Atomic writes go through mkstemp (mode 0600); the file gets the mode that
    open() would give it (0666 less the umask), like the files written directly."""
    from foamfe.output import atomic_write

    atomic_write(tmp_path / "a.txt", lambda f: f.write("x"))
    (tmp_path / "b.txt").write_text("x")
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == (tmp_path / "b.txt").stat().st_mode & 0o777


def test_write_case_toml(tmp_path):
    text = '[case]\nname = "uniaxial"\n'
    p = write_case_toml(tmp_path, text)
    assert p == tmp_path / "case.toml" and p.read_text() == text
    q = write_case_toml(tmp_path / "other.toml", text)
    assert q.read_text() == text
    with pytest.raises(ValueError):
        write_case_toml(tmp_path, "[case\nname=")
    assert p.read_text() == text

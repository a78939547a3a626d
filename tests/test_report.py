"""Figures, metrics and report of a run directory (compare.plots / metrics / report).

Run directories are synthetic: written with foamfe.output.RunWriter from a known
homogeneous uniaxial deformation, with EFG results that differ from FEM by known
factors, so every metric has a known answer. No solver runs.
"""

from __future__ import annotations

import json
import logging
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from compare import metrics as M
from compare.plots import color_range, contact_profile, plot_run, select_stages
from compare.report import render_html, render_markdown
from foamfe.case import build_mesh, case_to_toml, load_case, parse_case
from foamfe.fem import fem_discretization
from foamfe.output import RunWriter, write_case_toml

ROOT = Path(__file__).resolve().parents[1]
HOMOGENEOUS = ROOT / "cases" / "verify" / "homogeneous_compression.toml"
NU = 0.25

# known differences of the synthetic EFG run
F_FACTOR = 1.02   # EFG force = 1.02 FEM force
U_FACTOR = 1.01   # EFG displacement field = 1.01 FEM
Q_FACTOR = 1.03   # EFG q = 1.03 FEM q


@pytest.fixture(scope="module")
def case():
    return load_case(HOMOGENEOUS)


@pytest.fixture(scope="module")
def disc(case):
    return fem_discretization(build_mesh(case))


def homogeneous_u(disc, t, H=20.0, d_total=10.0, factor=1.0):
    """DOF vector of u_r = (lam_r - 1) R, u_z = (lam_z - 1) Z (nodal values, FEM)."""
    lam_z = 1.0 - d_total * t / H
    lam_r = lam_z ** -NU
    X = disc.mesh.nodes
    U = np.column_stack([(lam_r - 1.0) * X[:, 0], (lam_z - 1.0) * X[:, 1]])
    return factor * U.ravel()


def point_fields(disc, t, q_factor=1.0):
    n = disc.volume.size
    c = np.ones(n)
    return {"q": q_factor * (0.08 + 0.1 * t) * c, "p": (0.03 + 0.04 * t) * c,
            "eps_v_p": 0.3 * t * c, "rho_rel": 0.049 / (1.0 - 0.5 * t) * c,
            "ellipticity": np.linspace(-0.5, 1.0, n)}


def write_method(out, case, disc, method, times, force_factor=1.0, u_factor=1.0,
                 q_factor=1.0, status="finished", node_data=None):
    """A run of ``method`` whose force is force_factor x the semi-analytic curve."""
    w = RunWriter(out, disc, method)
    d = 10.0 * np.asarray(times)
    f = force_factor * M.analytic_force(case, d)
    w.write_fields(0.0, np.zeros(disc.ndofs), point_fields(disc, 0.0, q_factor))
    for k, (t, di, fi) in enumerate(zip(times, d, f), start=1):
        w.write_step({"t": t, "displacement": di, "force": fi, "newton_iters": 3,
                      "wall_time": 0.1 * k, "step": k, "dt": 0.1})
        if k % 2 == 0 or k == len(times):
            nd = None if node_data is None else node_data(t)
            w.write_fields(t, homogeneous_u(disc, t, factor=u_factor),
                           point_fields(disc, t, q_factor), node_data=nd)
    w.write_summary({"status": status, "reason": "reached t = 1" if status == "finished"
                     else "Newton failed at the minimum step", "steps": len(times),
                     "newton_iterations": 3 * len(times), "wall_time": 0.1 * len(times),
                     "cells": len(disc.mesh.cells), "points": disc.volume.size})


TIMES = [0.1 * k for k in range(1, 11)]


@pytest.fixture
def both_dir(tmp_path, case, disc):
    write_case_toml(tmp_path, case_to_toml(case))
    write_method(tmp_path, case, disc, "fem", TIMES)
    write_method(tmp_path, case, disc, "efg", TIMES, F_FACTOR, U_FACTOR, Q_FACTOR)
    return tmp_path


# ---------------------------------------------------------------- semi-analytic curve

def test_uniaxial_setup_detects_only_homogeneous_cases():
    cases = {p.stem: load_case(p) for p in [*(ROOT / "cases").glob("*.toml"),
                                            *(ROOT / "cases" / "verify").glob("*.toml")]}
    found = {k for k, c in cases.items() if M.uniaxial_setup(c) is not None}
    assert found == {"uniaxial_compression", "homogeneous_compression", "table_hardening"}
    s = M.uniaxial_setup(cases["uniaxial_compression"])
    assert s == dict(R0=25.0, H=50.0, s=-1.0)
    # friction on the plate, or a radial condition on the bottom, break homogeneity
    assert M.uniaxial_setup(load_case(HOMOGENEOUS, ["obstacle.0.friction=0.1"])) is None
    assert M.uniaxial_setup(load_case(HOMOGENEOUS, ["boundary.1.ur=0.0"])) is None
    assert M.uniaxial_setup(load_case(HOMOGENEOUS, ["obstacle.0.normal=[0.1, -1.0]"])) is None


def test_uniaxial_setup_with_prescribed_top_displacement():
    text = """
[case]
name = "pulled"
[geometry]
kind = "cylinder"
radius = 5
height = 10
[mesh]
size = 5
[material]
model = "hencky"
[[boundary]]
where = "axis"
ur = 0.0
[[boundary]]
where = "bottom"
uz = 0.0
[[boundary]]
where = "top"
uz = 0.5
"""
    c = parse_case(text)
    assert M.uniaxial_setup(c) == dict(R0=5.0, H=10.0, s=1.0)
    # small strain: F -> E0 pi R0^2 d / H; the reaction on the body points along the
    # motion (+Z) in tension as well, so the force is positive (as the solver's monitor)
    d = np.array([1e-5, 2e-5])
    E0 = 928.092 * 0.049 ** 1.54
    f = M.analytic_force(c, d)
    np.testing.assert_allclose(f, E0 * math.pi * 25.0 * d / 10.0, rtol=1e-4)


def test_analytic_force_equals_cauchy_stress_times_current_area(case):
    """F = tau_zz pi R0^2 / lam_z equals sigma_zz * pi (R0 lam_r)^2 with J = lam_r^2 lam_z,
    lam_r and J taken from the lateral strain of the uniaxial solution."""
    from foamfe.case import build_hardening, foam_parameters
    from foamfe.material.analytic import uniaxial_stress_solution

    d = np.linspace(0.2, 9.5, 12)
    lam_z = 1.0 - d / 20.0
    sol = uniaxial_stress_solution(foam_parameters(case), build_hardening(case),
                                   np.log(lam_z))
    lam_r = np.exp(sol["lateral_strain"])
    J = lam_r ** 2 * lam_z
    # the density of the solution is consistent with that J (rho* < 1 here)
    np.testing.assert_allclose(sol["rho_rel"], 0.049 / J, rtol=1e-10)
    expected = -(sol["stress"] / J) * math.pi * (10.0 * lam_r) ** 2
    np.testing.assert_allclose(M.analytic_force(case, d), expected, rtol=1e-12)
    assert np.all(M.analytic_force(case, d) > 0)  # compression pushes on the body


def test_analytic_force_hencky_large_strain_by_area():
    c = load_case(HOMOGENEOUS, ['material.model="hencky"'])
    d = np.array([1.0, 5.0, 10.0])
    lam_z = 1 - d / 20.0
    lam_r = lam_z ** -NU        # Hencky uniaxial stress: ln lam_r = -nu ln lam_z
    J = lam_r ** 2 * lam_z
    E = 928.092 * np.minimum(0.049 / J, 1.0) ** 1.54
    sigma = E * np.log(lam_z) / J
    np.testing.assert_allclose(M.analytic_force(c, d), -sigma * math.pi * (10 * lam_r) ** 2,
                               rtol=1e-12)


# ---------------------------------------------------------------- metric primitives

def test_curve_difference_known_answers():
    d = np.linspace(0.0, 4.0, 9)
    f = 3.0 + 2.0 * d
    diff = M.curve_difference(d, f, d, 1.05 * f)
    assert diff["reference_peak"] == pytest.approx(11.0)
    assert diff["max"] == pytest.approx(0.05, rel=1e-12)
    assert diff["rms"] == pytest.approx(0.05 * np.sqrt(np.mean(f ** 2)) / 11.0, rel=1e-12)
    # a linear curve sampled elsewhere interpolates exactly; only the common range counts
    d2 = np.linspace(1.3, 6.0, 5)
    diff = M.curve_difference(d, f, d2, 3.0 + 2.0 * d2)
    assert diff["max"] < 1e-14
    assert diff["range"] == [1.3, 4.0]
    assert M.curve_difference(d, f, np.array([5.0, 6.0]), np.array([1.0, 2.0])) is None


def test_split_and_nodal_volumes_exact_for_a_cylinder(disc):
    from compare.metrics import nodal_volumes, split_tri6

    X, cells = disc.mesh.nodes, disc.mesh.cells
    tri = split_tri6(cells)
    P = X[tri]
    area = 0.5 * ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
                  - (P[:, 2, 0] - P[:, 0, 0]) * (P[:, 1, 1] - P[:, 0, 1]))
    assert np.all(area > 0)  # counter-clockwise, like the TRI6
    assert area.sum() == pytest.approx(10.0 * 20.0, rel=1e-13)
    w = nodal_volumes(X, cells)
    assert np.all(w >= 0)
    assert w.sum() == pytest.approx(math.pi * 10.0 ** 2 * 20.0, rel=1e-13)  # Pappus


def test_field_difference_known_answers():
    rng = np.random.default_rng(1)
    b = rng.normal(size=(50, 2))
    w = rng.uniform(0.5, 2.0, 50)
    r = M.field_difference(b, 1.1 * b, w)
    assert r["rel_l2"] == pytest.approx(0.1, rel=1e-12)
    assert r["max"] == pytest.approx(0.1 * np.linalg.norm(b, axis=1).max(), rel=1e-12)
    z = M.field_difference(np.zeros(50), np.full(50, 2.0), w)
    assert z["rel_l2"] is None and z["max"] == pytest.approx(2.0)


def test_color_range():
    assert color_range([np.array([1.0, 3.0]), np.array([2.0, 5.0])]) == (1.0, 5.0)
    lo, hi = color_range([np.full(4, 0.2) + 1e-15 * np.arange(4)])
    assert lo == pytest.approx(0.19) and hi == pytest.approx(0.21)
    assert color_range([np.zeros(3)]) == (0.0, 1.0)


# ---------------------------------------------------------------- run directories

def test_metrics_of_two_methods(both_dir):
    M.write_metrics(both_dir)
    m = json.loads((both_dir / "metrics.json").read_text())
    assert set(m["methods"]) == {"fem", "efg"} and m["stopped_early"] == []
    fem = m["methods"]["fem"]
    assert fem["steps"] == 10 and fem["newton_iterations"] == 30 and fem["dofs"] > 0
    assert fem["final_displacement"] == pytest.approx(10.0)
    c = m["comparison"]
    assert c["curve"]["max"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    assert c["peak_force"]["relative"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    assert c["final_force"]["relative"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    assert c["final_force"]["same_displacement"] is True
    f = c["fields"]
    assert f["t"] == pytest.approx(1.0)
    assert f["u"]["rel_l2"] == pytest.approx(U_FACTOR - 1.0, rel=1e-9)
    assert f["q"]["rel_l2"] == pytest.approx(Q_FACTOR - 1.0, rel=1e-9)
    for name in ("p", "eps_v_p", "rho_rel"):
        assert f[name]["max"] < 1e-12 and f[name]["rel_l2"] < 1e-12
    # FEM here *is* the semi-analytic curve; EFG is 2 % above it
    assert m["analytic"]["fem"]["max"] < 1e-14
    assert m["analytic"]["efg"]["max"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)


def test_plot_run_writes_every_figure_and_the_report(both_dir):
    written = plot_run(both_dir)
    names = {p.name for p in written}
    expected = {"curve.png", "deformed.png", "deformed_p.png", "deformed_eps_v_p.png",
                "deformed_rho_rel.png", "deformed_ellipticity.png", "revolved.png",
                "contact_pressure.png",
                "metrics.json", "report.md", "report.html"}
    assert expected <= names, expected - names
    for p in written:
        assert p.exists() and p.stat().st_size > 0
    png = both_dir / "figures" / "curve.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (both_dir / "report.md").read_text()
    page = (both_dir / "report.html").read_text()
    # every figure is embedded by a relative link that resolves
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert set(links) == set(re.findall(r'<img src="([^"]+)"', page))
    assert {Path(x).name for x in links} >= {"curve.png", "deformed.png", "revolved.png"}
    for x in links:
        assert not Path(x).is_absolute() and (both_dir / x).exists()
    assert "http" not in page  # self-contained: no external resources
    # the metrics table and the case parameters are in both
    assert "2 %" in md and "2 %" in page         # force difference (EFG - FEM) / FEM
    assert "| material.E_matrix | 928.092 |" in md and "<td>material.E_matrix</td>" in page
    for pkg in ("python", "numpy", "scipy", "scikit-fem", "foamfe"):
        assert f"| {pkg} |" in md


def test_deformed_stages(both_dir):
    runs = M.load_runs(both_dir)
    # snapshots at 0, 0.2, 0.4, 0.6, 0.8, 1.0: the last and about a third, two thirds
    assert select_stages(runs) == pytest.approx([0.4, 0.6, 1.0])


def test_contact_profile_on_the_top(both_dir, case):
    runs = M.load_runs(both_dir)
    snap = runs["fem"].snapshot(-1)
    mesh = build_mesh(case)
    prof = contact_profile(snap, case, mesh.edges)
    assert set(prof["edges"]) == {"top", "outer"} and prof["key"] == "p"  # outer: corner node
    np.testing.assert_array_equal(prof["nodes"], mesh.edge_nodes("top")[
        np.argsort(mesh.nodes[mesh.edge_nodes("top"), 0])])
    np.testing.assert_allclose(prof["gap"], 0.0, atol=1e-12)  # top at the plate
    assert prof["coord"] == "R" and np.all(np.diff(prof["s"]) > 0)
    np.testing.assert_allclose(prof["value"], 0.03 + 0.04, rtol=1e-12)


def test_contact_figure_uses_t_N_when_written(tmp_path, case, disc):
    write_case_toml(tmp_path, case_to_toml(case))
    nn = len(disc.mesh.nodes)
    write_method(tmp_path, case, disc, "fem", TIMES,
                 node_data=lambda t: {"t_N": np.full(nn, 0.1 * t)})
    runs = M.load_runs(tmp_path)
    prof = contact_profile(runs["fem"].snapshot(-1), case, build_mesh(case).edges)
    assert prof["key"] == "t_N"
    np.testing.assert_allclose(prof["value"], 0.1)


def test_one_method_only(tmp_path, case, disc):
    write_case_toml(tmp_path, case_to_toml(case))
    write_method(tmp_path, case, disc, "fem", TIMES)
    written = {p.name for p in plot_run(tmp_path, fields=("q", "p"))}
    assert {"curve.png", "deformed.png", "deformed_p.png", "metrics.json",
            "report.md"} <= written
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["comparison"] is None and list(m["methods"]) == ["fem"]
    assert "Only FEM is present" in (tmp_path / "report.md").read_text()


def test_stopped_early_run(tmp_path, case, disc):
    write_case_toml(tmp_path, case_to_toml(case))
    write_method(tmp_path, case, disc, "fem", TIMES)
    write_method(tmp_path, case, disc, "efg", TIMES[:6], F_FACTOR, status="stopped")
    written = {p.name for p in plot_run(tmp_path, fields=("q",))}
    assert {"curve.png", "deformed.png", "revolved.png", "report.html"} <= written
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["stopped_early"] == ["efg"]
    c = m["comparison"]
    assert c["curve"]["range"] == pytest.approx([1.0, 6.0])
    # the max is relative to the FEM peak over the common range (at d = 6)
    f6 = M.analytic_force(case, np.array([6.0]))[0]
    assert c["curve"]["reference_peak"] == pytest.approx(f6, rel=1e-12)
    assert c["curve"]["max"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    assert c["final_force"]["same_displacement"] is False
    assert c["final_force"]["difference"] is None
    # peaks and forces compared where both runs are: up to d = 6, not FEM's peak at 10
    assert c["peak_force"]["up_to"] == pytest.approx(6.0)
    assert c["peak_force"]["fem"] == pytest.approx(f6, rel=1e-12)
    assert c["peak_force"]["relative"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    end = c["force_at_common_end"]
    assert end["displacement"] == pytest.approx(6.0)
    assert end["fem"] == pytest.approx(f6, rel=1e-12)
    assert end["relative"] == pytest.approx(F_FACTOR - 1.0, rel=1e-9)
    assert c["fields"]["t"] == pytest.approx(0.6)   # last common snapshot
    md = (tmp_path / "report.md").read_text()
    assert "EFG stopped early" in md and "Newton failed" in md
    assert "peak force up to 6 mm" in md and "force at 6 mm (both reached)" in md


def test_revolved_view_failure_does_not_fail_the_run(both_dir, monkeypatch, caplog):
    """...and leaves no older figure behind that the report would embed (a figure of
    another case, or this one's from before)."""
    (both_dir / "figures").mkdir(exist_ok=True)
    for name in ("revolved.png", "of_another_case.png"):
        (both_dir / "figures" / name).write_bytes(b"\x89PNG stale")
    monkeypatch.setitem(sys.modules, "pyvista", None)  # import pyvista -> ImportError
    with caplog.at_level(logging.WARNING):
        written = {p.name for p in plot_run(both_dir, fields=("q",))}
    assert "revolved.png" not in written and "curve.png" in written
    assert "report.html" in written
    assert sorted(p.name for p in (both_dir / "figures").glob("*.png")) == sorted(
        n for n in written if n.endswith(".png"))
    assert "revolved.png" not in (both_dir / "report.md").read_text()
    assert any("revolved view skipped" in r.getMessage() for r in caplog.records)


def test_empty_directory(tmp_path):
    assert {p.name for p in plot_run(tmp_path)} == {"metrics.json", "report.md",
                                                    "report.html"}
    assert "No results of any method" in (tmp_path / "report.md").read_text()


def test_renderers_escape_and_agree():
    blocks = [("h", 1, "A <b> & c"), ("p", "**bold** text"),
              ("table", ["k", "v"], [["a|b", "<x>"]]), ("img", "figures/x.png", "cap")]
    md = render_markdown(blocks)
    page = render_html(blocks, "t")
    assert "# A <b> & c" in md and "a\\|b" in md and "![cap](figures/x.png)" in md
    assert "A &lt;b&gt; &amp; c" in page and "<strong>bold</strong>" in page
    assert "&lt;x&gt;" in page and '<img src="figures/x.png"' in page


def test_report_flags_a_regularized_model():
    from compare.report import regularization, report_blocks

    assert regularization({"material": {"relaxation_time": 0.0},
                           "solver": {"stabilization": 0.0}}) == []
    data = {"material": {"relaxation_time": 1e-4}, "solver": {"stabilization": 0.05}}
    phrases = regularization(data)
    assert len(phrases) == 2 and "η = 0.0001" in phrases[0] and "ζ = 0.05" in phrases[1]
    blocks = report_blocks(Path("."), {"case": "x", "methods": {}}, data)
    assert any(b[0] == "p" and b[1].startswith("**Regularized model**") for b in blocks)


def test_report_says_what_ran_and_when_it_compiled(tmp_path, case, disc):
    """The report names the linear solver, the kernels, the Krylov counts where there
    were any, and says when a method's times include compiling numba kernels."""
    import json

    from compare.report import write_report

    write_case_toml(tmp_path, case_to_toml(case))
    write_method(tmp_path, case, disc, "fem", TIMES)
    write_method(tmp_path, case, disc, "efg", TIMES, F_FACTOR, U_FACTOR, Q_FACTOR)
    extra = {"fem": dict(linear_solver="pardiso", kernels="numba", kernels_compiled=27,
                         krylov_solves=17, krylov_iterations=42),
             "efg": dict(linear_solver="superlu", kernels="numpy", kernels_compiled=0)}
    for method, more in extra.items():
        path = tmp_path / method / "run.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), **more}))
    text = (tmp_path / "report.md").read_text() if write_report(tmp_path) else ""
    assert "| linear solver | pardiso | superlu |" in text
    assert "| kernels | numba | numpy |" in text
    assert "| Krylov solves | 17 | – |" in text
    assert "FEM compiled numba kernels in this run" in text and "EFG compiled" not in text
    assert "numba" in text.split("## Software")[1]


def test_an_obstacle_kind_without_a_drawing_is_left_out_with_one_warning(caplog):
    """A new obstacle kind that neither compare/plots.py nor make_obstacle knows is
    named once, not silently dropped from every figure."""
    from types import SimpleNamespace

    from compare.plots import _obstacle_patches

    cone = SimpleNamespace(kind="cone_for_this_test", displacement=[0.0, -1.0])
    with caplog.at_level(logging.WARNING, logger="compare.plots"):
        for t in (0.5, 1.0):
            assert _obstacle_patches(cone, t, (0.0, 1.0, 0.0, 1.0)) == []
    assert [r.getMessage() for r in caplog.records].count(
        "figures: obstacle kind 'cone_for_this_test' has no drawing (compare/plots.py); "
        "left out") == 1


def test_outline_lies_on_the_contact_profile_in_order():
    """foamfe.contact.primitives.outline, the figures' drawing of any obstacle: every
    point projects onto the profile with g = 0 (to round-off), in increasing xi, and the
    punch's outline runs down its side, round the fillet and along its face."""
    from foamfe.contact.obstacles import Plate, Polyline, Punch, Sphere
    from foamfe.contact.primitives import nearest, outline

    for obs in (Punch(10.0, 2.0, (0.0, 50.0)), Sphere((0.0, 70.0), 20.0),
                Polyline([[0.0, 60.0], [10.0, 55.0], [20.0, 58.0], [30.0, 50.0]]),
                Plate((0.0, 50.0), (0.0, -1.0))):
        pts = outline(obs.pieces, 30.0)
        proj = nearest(obs.pieces, pts)
        assert np.abs(proj.g).max() <= 1e-12 * 100.0, type(obs).__name__
        xi = proj.xi[:-1] if isinstance(obs, Sphere) else proj.xi  # a circle ends on its cut
        assert np.all(np.diff(xi) >= -1e-9), type(obs).__name__
    punch = outline(Punch(10.0, 2.0, (0.0, 50.0)).pieces, 30.0)
    assert punch[0].tolist() == [10.0, 82.0] and punch[-1].tolist() == [-22.0, 50.0]
    fillet = punch[(punch[:, 0] > 8.0) & (punch[:, 0] < 10.0)]
    np.testing.assert_allclose(np.hypot(fillet[:, 0] - 8.0, fillet[:, 1] - 52.0), 2.0)


def test_an_obstacle_kind_make_obstacle_knows_is_drawn_from_its_profile(monkeypatch):
    """A kind without its own drawing but with a contact profile is drawn as the line
    of that profile, moved with the obstacle."""
    from types import SimpleNamespace

    import foamfe.contact.term as term
    from compare.plots import _obstacle_patches
    from foamfe.contact.obstacles import Punch

    monkeypatch.setattr(term, "make_obstacle", lambda cfg: Punch(10.0, 2.0, (0.0, 50.0)))
    new = SimpleNamespace(kind="new_kind_for_this_test", displacement=[0.0, -4.0])
    (line,) = _obstacle_patches(new, 0.5, (0.0, 60.0, 0.0, 50.0))
    x, z = line.get_data()
    assert min(z) == pytest.approx(48.0) and max(x) == pytest.approx(10.0)

"""The presentation's three cases, run by both methods on identical DOFs (examples are
tests).

Coarse-mesh variants run in the default suite through ``compare.run.run_method`` (so the
results files are exercised too); each asserts that the run reaches the end, that FEM
and EFG agree within a tolerance justified by the mesh-convergence study
(CONVERGENCE.md) and that the final forces equal stored regression values. The default
meshes of the long cases are ``slow``.

Regression values: the final forces below were computed by this code (pypardiso and
SuperLU give the same to ~1e-9); ``REGRESSION_RTOL`` = 1e-5 is ten times the effect of
the Newton tolerance (1e-6 relative residual) on the force and far below any change of
the discrete problem (a different quadrature, penalty or step sequence moves these
coarse results by 1e-4 or more). When a deliberate change of the method moves them,
update the values in the same commit and say why.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from compare.run import run_method
from foamfe.case import build_mesh, load_case
from foamfe.linsolve import pardiso_available
from foamfe.solver import TIMED_PARTS

CASES = Path(__file__).resolve().parents[1] / "cases"

#: coarse meshes (mm): uniaxial 2 x 4 cells, cone slice 3 x 6, indentation 6 x 5.
#: Indentation with k_t = 0.5: with the default k_t = 0.10 the quasi-static path loses
#: stability next to the punch edge (README, "indentation"), EFG stops at t = 0.68 on this
#: mesh and FEM at t = 0.07 on the default one.
COARSE = {"uniaxial_compression": ["mesh.size=12.5"], "cone_slice": ["mesh.size=20"],
          "indentation": ["mesh.size=10", "material.k_t=0.5"]}

#: FEM-EFG agreement on the coarse meshes: (fraction of the stroke, relative tolerance).
#: uniaxial: homogeneous, FEM and EFG within 5e-6 of each other (measured; each against the
#: semi-analytic curve: tests/test_verify_fem.py, tests/test_verify_efg.py);
#: cone slice: up to half the stroke (measured 0.50 % at 3 x 6 cells, falling to 0.03 %
#: on the default mesh, CONVERGENCE.md); beyond it the wall folds and the coarse
#: meshes differ by 8 %.
#: indentation: the punch (radius 10) spans one 10 mm cell; FEM's final force falls by
#: 8 % from this mesh to the default one (160.6 -> 147.4 N), so a FEM-EFG gap of that
#: order is discretization error (measured: -5.05 %; tolerance 6 %).
AGREEMENT = {"uniaxial_compression": (1.0, 1e-4), "cone_slice": (0.5, 0.01),
             "indentation": (1.0, 0.06)}

#: final force (N) of each coarse run. Last moved by the stepping change that resumes
#: the planned increment after an output and caps it (``loading.max_increment = 0.02``
#: in the cone and indentation cases): a different step sequence, so FEM moved by +0.12,
#: +1.9 and +0.9 % (the coarse uniaxial FEM now 1e-5 from its 1000-step value 991.44,
#: the cone's from -5.5 % to -3.6 % of its 2157.8).
REGRESSION = {("uniaxial_compression", "fem"): 991.4528706101817,
              ("uniaxial_compression", "efg"): 991.4475327856833,
              ("cone_slice", "fem"): 2079.618998357545,
              ("cone_slice", "efg"): 1847.3646981168254,
              ("indentation", "fem"): 160.5533323370769,
              ("indentation", "efg"): 152.4460585971105}
REGRESSION_RTOL = 1e-5


def run(name: str, method: str, out: Path, overrides=()) -> tuple[dict, dict[str, np.ndarray]]:
    """Run a presentation case with one method; (run.json, curve.csv columns)."""
    case = load_case(CASES / f"{name}.toml", overrides=list(overrides))
    summary = run_method(case, method, build_mesh(case), out, quiet=True)
    method_dir = out / method
    on_disk = json.loads((method_dir / "run.json").read_text())
    with open(method_dir / "curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    curve = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}
    assert on_disk["status"] == summary["status"]
    split = on_disk["time_split"]   # where the wall time went, none of it counted twice
    assert set(split) == {"setup", "output", *TIMED_PARTS, "other"}
    assert min(split.values()) >= 0.0
    assert sum(split.values()) == pytest.approx(on_disk["wall_time"], rel=1e-9)
    return summary, curve


def check_finished(summary: dict, curve: dict[str, np.ndarray]) -> None:
    assert summary["status"] == "finished", summary["reason"]
    assert curve["t"][-1] == pytest.approx(1.0)
    force = curve["force"][-1]
    assert np.isfinite(force) and force > 0, f"final force {force}"
    assert np.all(np.isfinite(curve["force"]))


@pytest.fixture(scope="module", params=list(COARSE))
def coarse(request, tmp_path_factory):
    """One coarse presentation case run by both methods: (name, {method: curve})."""
    name = request.param
    out = tmp_path_factory.mktemp(name)
    curves = {}
    for method in ("fem", "efg"):
        summary, curve = run(name, method, out, COARSE[name])
        check_finished(summary, curve)
        curves[method] = curve
    return name, curves


def test_coarse_case_both_methods_agree(coarse):
    name, curves = coarse
    fraction, rtol = AGREEMENT[name]
    fem, efg = curves["fem"], curves["efg"]
    d = fraction * fem["displacement"][-1]
    f_fem = np.interp(d, fem["displacement"], fem["force"])
    f_efg = np.interp(d, efg["displacement"], efg["force"])
    assert abs(f_efg - f_fem) <= rtol * abs(f_fem), (d, f_fem, f_efg)


@pytest.mark.parametrize("method", ["fem", "efg"])
def test_coarse_case_final_force_regression(coarse, method):
    name, curves = coarse
    expected = REGRESSION[name, method]
    assert curves[method]["force"][-1] == pytest.approx(expected, rel=REGRESSION_RTOL)


@pytest.mark.skipif(not pardiso_available(), reason="pypardiso not installed")
@pytest.mark.parametrize("method", ["fem", "efg"])
def test_superlu_and_pardiso_give_the_same_run(method, tmp_path):
    """The regression values hold for either linear solver: they differ by round-off
    only (coarse uniaxial case: same steps and iterations, final force to 1e-9)."""
    runs = {kind: run("uniaxial_compression", method, tmp_path / kind,
                      COARSE["uniaxial_compression"] + [f"solver.linear_solver={kind}"])
            for kind in ("superlu", "pardiso")}
    (a, fa), (b, fb) = runs["superlu"], runs["pardiso"]
    check_finished(a, fa)
    assert (a["steps"], a["newton_iterations"]) == (b["steps"], b["newton_iterations"])
    assert fb["force"][-1] == pytest.approx(fa["force"][-1], rel=1e-9)


def test_uniaxial_default_mesh_runs_to_the_end(tmp_path):
    """About 6 s (10 x 20 cells, 1722 DOFs)."""
    summary, curve = run("uniaxial_compression", "fem", tmp_path)
    check_finished(summary, curve)


def test_indentation_default_stop_is_diagnosed_as_localization(tmp_path):
    """FEM on the default indentation (k_t = 0.10) stops at 1.04 mm (README); the stop
    reason places the largest residual next to points whose tangent has lost
    ellipticity (measured: 48 points, the nearest 0.12 mm away). About 20 s."""
    import re

    summary, curve = run("indentation", "fem", tmp_path)
    assert summary["status"] == "stopped"
    m = re.search(r"; (\d+) points of the last converged state have lost ellipticity, the "
                  r"nearest (\S+) mm from there \(localization", summary["reason"])
    assert m, summary["reason"]
    assert int(m[1]) == summary["lost_ellipticity_points"] > 0
    assert float(m[2]) < 1.0  # the cells there are about 1.2 mm


def test_coarse_indentation_at_the_default_k_t_runs_through_with_relaxation(tmp_path):
    """With k_t = 0.10 EFG stops at t = 0.68 on the 10 mm mesh (see COARSE); with the
    Duvaut-Lions regularization (relaxation_time 1e-4) both methods reach the end
    (measured FEM 124.9 N in 41 steps, EFG 138.5 N in 58; about 20 s)."""
    for method in ("fem", "efg"):
        summary, curve = run("indentation", method, tmp_path / method,
                             ["mesh.size=10", "material.relaxation_time=1e-4"])
        check_finished(summary, curve)


@pytest.mark.slow
def test_cone_slice_default_k_t_agreement_with_relaxation(tmp_path):
    """The cone slice at the default k_t = 0.10 on the default mesh with
    relaxation_time 1e-4: both methods run the 80 mm and their final (= peak) forces
    agree within 3 % (measured 1937.0 / 1962.7 N, +1.33 %; FEM 33 s, EFG 150 s)."""
    forces = {}
    for method in ("fem", "efg"):
        summary, curve = run("cone_slice", method, tmp_path / method,
                             ["material.relaxation_time=1e-4"])
        check_finished(summary, curve)
        forces[method] = (curve["force"][-1], curve["force"].max())
    (f_fem, p_fem), (f_efg, p_efg) = forces["fem"], forces["efg"]
    assert abs(f_efg / f_fem - 1) <= 0.03 and abs(p_efg / p_fem - 1) <= 0.03, forces


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fem", "efg"])
@pytest.mark.parametrize("name", ["cone_slice", "indentation"])
def test_default_mesh_runs_to_the_end(name, method, tmp_path):
    """The default meshes: cone slice 12 x 24 cells (2450 DOFs), indentation 24 x 20
    graded (4018 DOFs); minutes each."""
    summary, curve = run(name, method, tmp_path)
    check_finished(summary, curve)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cone_slice", "indentation"])
def test_default_mesh_agreement_with_the_stronger_tension_tip(name, tmp_path):
    """Issue #5's goal on the default meshes: FEM and EFG final (= peak) forces within
    3 %, with k_t = 0.5, where FEM runs to the end (with the default k_t = 0.10 it stops
    by localization, README). Measured (69705fc): cone slice 2134.3 / 2176.5 N (+1.98 %),
    indentation 147.17 / 149.65 N (+1.68 %); the test took 54 s for both."""
    forces = {}
    for method in ("fem", "efg"):
        summary, curve = run(name, method, tmp_path / method, ["material.k_t=0.5"])
        check_finished(summary, curve)
        forces[method] = (curve["force"][-1], curve["force"].max())
    (f_fem, p_fem), (f_efg, p_efg) = forces["fem"], forces["efg"]
    assert abs(f_efg / f_fem - 1) <= 0.03 and abs(p_efg / p_fem - 1) <= 0.03, forces

"""The presentation's three cases run to the end with FEM.

Coarse-mesh variants run in the default suite through ``compare.run.run_method`` (so the
results files are exercised too); the default meshes of the long cases are ``slow``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from compare.run import run_method
from foamfe.case import build_mesh, load_case

CASES = Path(__file__).resolve().parents[1] / "cases"

#: coarse meshes (mm): uniaxial 2 x 4 cells, cone slice 3 x 6, indentation 6 x 5
COARSE = {"uniaxial_compression": "mesh.size=12.5", "cone_slice": "mesh.size=20",
          "indentation": "mesh.size=10"}


def run_fem(name: str, out: Path, overrides=()) -> tuple[dict, dict[str, np.ndarray]]:
    """Run a presentation case with FEM; (run.json, curve.csv columns)."""
    case = load_case(CASES / f"{name}.toml", overrides=list(overrides))
    summary = run_method(case, "fem", build_mesh(case), out, quiet=True)
    method_dir = out / "fem"
    on_disk = json.loads((method_dir / "run.json").read_text())
    with open(method_dir / "curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    curve = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}
    assert on_disk["status"] == summary["status"]
    return summary, curve


def check_finished(summary: dict, curve: dict[str, np.ndarray]) -> None:
    assert summary["status"] == "finished", summary["reason"]
    assert curve["t"][-1] == pytest.approx(1.0)
    force = curve["force"][-1]
    assert np.isfinite(force) and force > 0, f"final force {force}"
    assert np.all(np.isfinite(curve["force"]))


@pytest.mark.parametrize("name", list(COARSE))
def test_coarse_case_runs_to_the_end(name, tmp_path):
    summary, curve = run_fem(name, tmp_path, [COARSE[name]])
    check_finished(summary, curve)


def test_uniaxial_default_mesh_runs_to_the_end(tmp_path):
    """About 6 s (10 x 20 cells, 1722 DOFs)."""
    summary, curve = run_fem("uniaxial_compression", tmp_path)
    check_finished(summary, curve)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cone_slice", "indentation"])
def test_default_mesh_runs_to_the_end(name, tmp_path):
    """The default meshes: cone slice 12 x 24 cells (2450 DOFs), indentation 24 x 20
    graded (4018 DOFs); minutes each."""
    summary, curve = run_fem(name, tmp_path)
    check_finished(summary, curve)

"""Smoke test of ``python -m compare bench`` and checks of its Neo-Hookean material."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compare.bench_common import cylinder_divisions, power_fit
from compare.bench_felupe import uniaxial_exact
from foamfe.material import NeoHooke


def test_neo_hooke_tangent_matches_central_differences():
    mat = NeoHooke(mu=1.0, bulk=5.0)
    rng = np.random.default_rng(1)
    F = np.array([1.0, 0.0, 0.0, 1.0, 1.0]) + 0.2 * rng.standard_normal((50, 5))
    A = mat.update(F, mat.initial_state(50)).A
    h = 1e-6
    for b in range(5):
        Fp, Fm = F.copy(), F.copy()
        Fp[:, b] += h
        Fm[:, b] -= h
        fd = (mat.update(Fp, None, False).P - mat.update(Fm, None, False).P) / (2 * h)
        assert np.max(np.abs(fd - A[:, :, b])) <= 1e-6 * np.max(np.abs(A))


def test_neo_hooke_stress_free_and_small_strain_modulus():
    mat = NeoHooke(mu=1.0, bulk=5.0)
    upd = mat.update(np.array([[1.0, 0.0, 0.0, 1.0, 1.0]]), mat.initial_state(1))
    assert np.allclose(upd.P, 0.0, atol=1e-14)
    # uniaxial stress at 1e-6 strain: force / area / strain -> E = 9 K mu / (3 K + mu)
    E = float(mat.youngs_modulus(np.ones(1))[0])
    f = uniaxial_exact(50.0 * 1e-6)
    assert f / (np.pi * 25.0 ** 2) / 1e-6 == pytest.approx(E, rel=1e-5)


def test_helpers():
    nr, nz = cylinder_divisions(26082)
    assert 2 * (2 * nr + 1) * (2 * nz + 1) == pytest.approx(26082, rel=0.05)
    k, c = power_fit([1, 10, 100], [3.0, 3.0 * 10 ** 1.5, 3.0 * 100 ** 1.5])
    assert k == pytest.approx(1.5) and c == pytest.approx(3.0)


def test_bench_smoke(tmp_path):
    pytest.importorskip("felupe")
    from compare.bench import main

    assert main(out=tmp_path, mode="smoke") == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    for key in ("fem_speedup_vs_felupe", "fem_iteration_speedup_vs_felupe",
                "fem_overhead_to_solve", "efg_to_fem_time", "efg_linear_to_fem_time",
                "efg_to_fem_time_best_lever",
                "adaptive_steps",
                "adaptive_error_vs_fine", "material_points_per_s_elastic",
                "material_points_per_s_plastic", "efg_shape_points_per_s"):
        assert key in res
    assert not any(isinstance(v, dict) and "error" in v for v in res.values())
    # the patch test: our TRI6 reproduces the homogeneous state to round-off
    assert abs(res["felupe"]["patch_test"]["foamfe_tri6"]) < 1e-9
    # FEM on the Lamé tube converges: the error falls under refinement
    fem = [r for r in res["precision"]["lame"]["rows"] if r["variant"] == "FEM"]
    assert fem[1]["error"] < fem[0]["error"] / 4
    text = (tmp_path / "BENCHMARKS.md").read_text()
    assert "Headline numbers" in text and (tmp_path / "scaling.png").exists()


def test_bench_parts_and_update(tmp_path):
    """--parts runs only the named parts; --update replaces them in an earlier bench.json
    and keeps the rest. The levers part runs EFG variants on the FEM's DOFs."""
    from compare.bench import main

    assert main(out=tmp_path, mode="smoke", parts=["levers"]) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert "throughput" not in res and "scaling" not in res
    quad, lin = (res["levers"]["variants"][k] for k in ("quadratic s=1.5", "linear s=1.0"))
    assert quad["status"] == lin["status"] == "finished"
    # homogeneous compression: every variant reproduces the FEM force closely
    assert abs(quad["force_difference"]) < 1e-3 and abs(lin["force_difference"]) < 1e-3
    assert lin["mean_neighbours"] < 0.6 * quad["mean_neighbours"]  # (1/1.5)^2 inside
    # a lever of the load stepping: FEM ran with the same stepping, the ratio is to that
    steps = res["levers"]["variants"]["quadratic s=1.5, steps=2"]
    assert steps["fem_same_loading"]["status"] == "finished"
    assert steps["efg_to_fem_time_same_loading"] == pytest.approx(
        steps["wall"] / steps["fem_same_loading"]["wall"])
    assert "changes the load stepping, so FEM ran with it too" in (
        tmp_path / "BENCHMARKS.md").read_text()
    assert res["efg_to_fem_time_best_lever"] == min(
        quad["efg_to_fem_time"], lin["efg_to_fem_time"],
        steps["efg_to_fem_time_same_loading"])
    assert main(out=tmp_path, mode="smoke", parts=["throughput"], update=True) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert res["levers"]["variants"]["linear s=1.0"] == lin
    assert res["efg_shape_points_per_s"] > 0 and res["updates"][0]["parts"] == ["throughput"]
    assert "run later by" in (tmp_path / "BENCHMARKS.md").read_text()
    # a part re-run again is credited to the latest run only
    assert main(out=tmp_path, mode="smoke", parts=["levers", "throughput"], update=True) == 0
    res = json.loads((tmp_path / "bench.json").read_text())
    assert [u["parts"] for u in res["updates"]] == [["levers", "throughput"]]


def test_work_precision_plot_skips_missing_errors(tmp_path):
    """A stopped run's error is NaN, stored as null in bench.json: the figure re-drawn
    from bench.json (``--update`` of another part) skips it instead of failing."""
    from compare.bench_precision import plot_study

    rows = [{"variant": "FEM", "error": e, "wall": w}
            for e, w in ((1e-3, 0.1), (None, 0.2), (float("nan"), 0.3), (1e-4, 0.4))]
    plot_study({"problem": "lame", "case": "verify/lame_tube", "rows": rows},
               tmp_path / "wp.png")
    assert (tmp_path / "wp.png").stat().st_size > 0


def test_fem_time_at_equal_error_interpolates_within_the_fem_runs():
    """log-log interpolation between the bracketing FEM runs, no extrapolation; the
    first bracket (least time) where FEM's errors are not monotone."""
    from compare.bench_precision import equal_error_ratios, fem_time_at_error

    rows = [{"variant": "FEM", "error": e, "wall": w}
            for e, w in ((1e-1, 1.0), (1e-2, 10.0), (1e-3, 100.0), (5e-3, 1000.0))]
    assert fem_time_at_error(rows, 1e-2) == pytest.approx(10.0)
    assert fem_time_at_error(rows, np.sqrt(1e-1 * 1e-2)) == pytest.approx(np.sqrt(10.0))
    assert fem_time_at_error(rows, 3e-3) < 100.0           # the first bracket
    assert np.isnan(fem_time_at_error(rows, 1e-4))         # beyond FEM's range
    efg = [{"variant": "EFG", "mesh": ["m"], "error": 1e-2, "wall": 5.0},
           {"variant": "EFG", "mesh": ["n"], "error": None, "wall": 7.0}]
    (only,) = equal_error_ratios({"rows": rows + efg})
    assert only["ratio"] == pytest.approx(0.5)


def test_the_linear_floor_is_efg_linear_time_over_fem_wall():
    """efg_linear_to_fem_time: EFG/FEM were all but EFG's linear solves free (the
    indentation of the cases part); NaN for a bench.json from before the time split."""
    from compare.bench import headline

    ind = {"fem": {"wall": 2.0}, "efg": {"wall": 30.0, "time_split": {"linear": 17.0}},
           "efg_to_fem_time": 15.0}
    h = headline({"cases": {"indentation": ind}})
    assert h["efg_linear_to_fem_time"] == pytest.approx(8.5)
    del ind["efg"]["time_split"]
    assert np.isnan(headline({"cases": {"indentation": ind}})["efg_linear_to_fem_time"])

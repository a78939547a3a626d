"""Robustness of a run: divergence, SIGTERM/SIGINT, restart (INTERFACE.md contract).

Every check reads the files a real ``python -m compare run`` subprocess left on disk:
the partial results of a stopped or interrupted run must be consistent (one curve row
per converged step, snapshots only of converged steps, the checkpoint at the last row,
no NaN/Inf anywhere) and a restart must reproduce the uninterrupted run.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "verify" / "homogeneous_compression.toml"
#: adaptive steps growing from 0.001 to 0.04 (the first ten grow), a small checkpoint
#: interval: long enough to be interrupted mid-run, where a restart must take the same
#: grown increment as the run without the interruption
RESTART_SET = ["loading.steps=1000", "loading.max_increment=0.04", "loading.outputs=5",
               "output.checkpoint_every=2"]


def compare_cmd(*args: str, sets=()) -> list[str]:
    cmd = [sys.executable, "-m", "compare", *args, "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    return cmd


def read_curve(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


def strict_json(path: Path) -> dict:
    def refuse(name):
        raise ValueError(f"{path}: {name} in JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def check_consistent(d: Path, status: str) -> tuple[dict, np.ndarray]:
    """The files of one method directory agree with each other and are finite."""
    import meshio

    summary = strict_json(d / "run.json")
    assert summary["status"] == status, summary
    split = summary["time_split"]  # restarted runs too: no part negative, none twice
    assert min(split.values()) >= 0.0, split
    assert sum(split.values()) == pytest.approx(summary["wall_time"], rel=1e-9)
    if (d / "curve.csv").exists():
        header, rows = read_curve(d / "curve.csv")
        assert header[:5] == ["t", "displacement", "force", "newton_iters", "wall_time"]
    else:
        rows = np.zeros((0, 5))
    assert np.all(np.isfinite(rows))
    assert len(rows) == summary["steps"]
    t_last = rows[-1, 0] if len(rows) else 0.0
    if len(rows):
        assert np.all(np.diff(rows[:, 0]) > 0)
    ck = np.load(d / "checkpoint.npz")
    assert float(ck["t"]) == pytest.approx(t_last, abs=1e-14)
    assert int(ck["step"]) == len(rows)
    for k in ck.files:
        assert np.all(np.isfinite(ck[k])), k  # no NaN marker either (contact: .touching)
    snaps = re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', (d / "fields.pvd").read_text())
    assert snaps and float(snaps[0][0]) == 0.0
    listed = set()
    for t, f in snaps:
        assert float(t) <= t_last + 1e-12
        m = meshio.read(d / f)
        for name, arr in m.point_data.items():
            assert np.all(np.isfinite(arr)), (f, name)
        listed.add(Path(f).name)
    assert {p.name for p in (d / "fields").glob("*.vtu")} == listed  # no orphans
    return summary, rows


# ----------------------------------------------------------------- divergence

MIN_STEP = 2e-2  # few cutbacks: the test stays short

def test_divergence_stops_after_cutback_with_partial_results(tmp_path):
    """19.9 mm on a 20 mm cylinder (a case may not travel through the whole body): the
    densifying foam stiffens without bound, so the
    increments are cut back to min_step and the run stops; exit 1, partial results."""
    out = tmp_path / "div"
    r = subprocess.run(compare_cmd("run", str(CASE), "--out", str(out),
                                   sets=["obstacle.0.displacement=[0.0, -19.9]",
                                         f"loading.min_step={MIN_STEP}"]),
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    for method in ("fem", "efg"):
        summary, rows = check_consistent(out / method, "stopped")
        m = re.match(r"step (\d+) at t = (\S+) \(dt = (\S+)\) failed: (.+)", summary["reason"])
        assert m, summary["reason"]
        assert int(m[1]) == summary["steps"] + 1
        assert float(m[3]) * 0.5 < MIN_STEP <= float(m[3])  # cut back down to min_step
        t_fail = float(m[2])
        assert t_fail < 1.0 and (len(rows) == 0 or t_fail > rows[-1, 0])
        assert summary["lost_ellipticity_points"] == 0
    assert (out / "report.md").exists()  # the figures/report of a stopped run


def test_a_stopped_run_keeps_its_last_converged_state_as_a_snapshot(tmp_path):
    """19.9 mm on a 20 mm cylinder in steps of 1/25 with one output (t = 1): FEM converges
    10 steps, then stops at the densification; that last state is in fields.pvd too."""
    import meshio

    out = tmp_path / "late_stop"
    r = subprocess.run(compare_cmd("run", str(CASE), "--out", str(out), "--method", "fem",
                                   sets=["obstacle.0.displacement=[0.0, -19.9]",
                                         "loading.min_step=1e-2", "loading.steps=25",
                                         "loading.outputs=1"]),
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    summary, rows = check_consistent(out / "fem", "stopped")
    assert len(rows) > 0
    snaps = re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"',
                       (out / "fem" / "fields.pvd").read_text())
    assert [float(t) for t, _ in snaps] == pytest.approx([0.0, rows[-1, 0]], abs=1e-14)
    e = meshio.read(out / "fem" / snaps[-1][1]).point_data["ellipticity"]
    assert np.all((e > -1 - 1e-12) & (e <= 1 + 1e-12))
    assert summary["lost_ellipticity_points"] == 0  # homogeneous hardening compression


def test_no_converged_step_exit_1_and_clean_files(tmp_path):
    """max_iter = 1 without adaptivity: not even the first step converges."""
    out = tmp_path / "none"
    r = subprocess.run(compare_cmd("run", str(CASE), "--out", str(out), "--method", "fem",
                                   sets=["solver.max_iter=1", "loading.adaptive=false"]),
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    summary, rows = check_consistent(out / "fem", "stopped")
    assert len(rows) == 0
    assert "step 1 at t = 0.05" in summary["reason"]
    assert "Newton did not converge in 1 iterations" in summary["reason"]
    assert re.search(r"largest residual \S+ N in u_[rz] of node \d+ \(R = ", summary["reason"])


@pytest.mark.parametrize("where,steps", [("solver", 3), ("writer", 3), ("fields", 13)])
def test_an_internal_error_keeps_the_results_and_says_failed(tmp_path, monkeypatch, where,
                                                             steps):
    """A defect that raises in the 4th step (in the solver's commit, or in writing its
    curve row), or in every field snapshot after the first (the one at t = 0; the next
    is due at step 13, t = 0.2), ends the run as "failed" with the error named; the converged
    steps written stay on disk, consistent, and the run resumes from them."""
    from foamfe.output import RunWriter
    from foamfe.solver import Solver

    from compare.cli import main

    target, name, first = {"solver": (Solver, "_commit", 4),
                           "writer": (RunWriter, "write_step", 4),
                           "fields": (RunWriter, "write_fields", 2)}[where]
    original = getattr(target, name)
    calls = {"n": 0}

    def broken(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] >= first:
            raise RuntimeError("a planted defect")
        return original(self, *args, **kw)

    monkeypatch.setattr(target, name, broken)
    out = tmp_path / "failed"
    sets = [a for s in RESTART_SET for a in ("--set", s)]
    assert main(["run", str(CASE), "--out", str(out), "--method", "fem", "--quiet", *sets]) == 1
    summary, rows = check_consistent(out / "fem", "failed")
    assert len(rows) == steps and summary["steps"] == steps
    assert "RuntimeError: a planted defect" in summary["reason"]
    assert f"after step {steps}" in summary["reason"]
    monkeypatch.setattr(target, name, original)
    assert main(["run", str(CASE), "--restart", str(out), "--method", "fem", "--quiet",
                 *sets]) == 0
    check_consistent(out / "fem", "finished")


# ----------------------------------------------------------------- interruption

@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run of the restart case (both methods, in this process)."""
    from foamfe.case import build_mesh, load_case

    from compare.run import run_method

    out = tmp_path_factory.mktemp("reference")
    case = load_case(CASE, RESTART_SET)
    mesh = build_mesh(case)
    curves = {}
    for method in ("fem", "efg"):
        assert run_method(case, method, mesh, out, quiet=True)["status"] == "finished"
        curves[method] = read_curve(out / method / "curve.csv")[1]
    return curves


def interrupt(out: Path, method: str, rows: int, signum: int) -> subprocess.CompletedProcess:
    """Start a run and send ``signum`` once ``method`` has written ``rows`` curve rows."""
    p = subprocess.Popen(compare_cmd("run", str(CASE), "--out", str(out), sets=RESTART_SET),
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    curve = out / method / "curve.csv"
    t0 = time.monotonic()
    try:
        while not (curve.exists() and curve.read_text().count("\n") > rows):
            assert p.poll() is None, "the run ended before it could be interrupted"
            assert time.monotonic() - t0 < 300
            time.sleep(0.01)
        p.send_signal(signum)
        stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)


def restart(out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(compare_cmd("run", str(CASE), "--restart", str(out),
                                      sets=RESTART_SET),
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def assert_same_curve(rows: np.ndarray, ref: np.ndarray) -> None:
    """Same t, displacement and force to 1e-10 relative, same iteration counts."""
    assert rows.shape == ref.shape
    for j in range(3):
        scale = max(np.abs(ref[:, j]).max(), 1e-300)
        assert np.abs(rows[:, j] - ref[:, j]).max() <= 1e-10 * scale, j
    assert np.array_equal(rows[:, 3], ref[:, 3])


def test_sigterm_during_efg_then_restart_reproduces(tmp_path, reference):
    out = tmp_path / "term"
    r = interrupt(out, "efg", 8, signal.SIGTERM)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    check_consistent(out / "fem", "finished")
    summary, rows = check_consistent(out / "efg", "interrupted")
    assert "SIGTERM" in summary["reason"] and 8 <= len(rows) < len(reference["efg"])
    fem_before = (out / "fem" / "curve.csv").read_text()

    r = restart(out)
    assert r.returncode == 0, r.stderr
    assert (out / "fem" / "curve.csv").read_text() == fem_before  # finished: kept
    for method in ("fem", "efg"):
        summary, rows = check_consistent(out / method, "finished")
        assert_same_curve(rows, reference[method])


def test_sigint_during_fem_then_restart_reproduces(tmp_path, reference):
    """Interrupted in FEM: the restart resumes FEM and starts EFG (no checkpoint yet)."""
    out = tmp_path / "int"
    r = interrupt(out, "fem", 5, signal.SIGINT)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert f"resume with: python -m compare run {out / 'case.toml'} --restart {out}\n" \
        in r.stderr, r.stderr
    summary, rows = check_consistent(out / "fem", "interrupted")
    assert "SIGINT" in summary["reason"] and 5 <= len(rows) < len(reference["fem"])
    assert not (out / "efg").exists()

    r = restart(out)
    assert r.returncode == 0, r.stderr
    for method in ("fem", "efg"):
        _, rows = check_consistent(out / method, "finished")
        assert_same_curve(rows, reference[method])


def test_restart_with_another_case_is_invalid_input(tmp_path):
    """A checkpoint belongs to one problem: other geometry/mesh/material -> exit 2."""
    from foamfe.case import case_to_toml, load_case

    from compare import cli

    (tmp_path / "case.toml").write_text(case_to_toml(load_case(CASE, ["mesh.divisions=[2, 4]"])))
    code = cli.main(["run", str(CASE), "--restart", str(tmp_path), "--quiet"])
    assert code == 2
    assert not (tmp_path / "fem").exists()
    # numerical controls may change (e.g. a smaller min_step to get past a stop)
    from compare.run import check_restart_case

    check_restart_case(tmp_path, case_to_toml(load_case(CASE, ["mesh.divisions=[2, 4]",
                                                               "loading.min_step=1e-8"])))


def test_results_directories_are_checked_before_use(tmp_path, capsys):
    """What is not a run's directory, or is damaged, is invalid input (exit 2, one line
    naming the file); a fresh run never leaves another case's results beside its own."""
    from compare import cli

    def run(*args):
        code = cli.main(["run", str(CASE), "--quiet", "--set", "mesh.divisions=[2, 4]", *args])
        return code, capsys.readouterr().err

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    code, err = run("--restart", str(foreign))
    assert code == 2 and "no case.toml" in err and not (foreign / "fem").exists()
    out = tmp_path / "r"
    assert run("--out", str(out))[0] == 0
    code, err = run("--restart", str(out), "--out", str(tmp_path / "elsewhere"))
    assert code == 2 and "--out" in err and not (tmp_path / "elsewhere").exists()
    assert cli.main(["plot", str(foreign)]) == 2
    assert "holds no results" in capsys.readouterr().err

    # FEM again with another material: EFG's results of the old case are removed
    code, err = run("--out", str(out), "--method", "fem", "--set", "material.sigma_c0=0.06")
    assert code == 0 and "removing" in err and not (out / "efg").exists()
    # ...but not for a change of [efg] alone, which FEM's results do not depend on
    assert run("--out", str(out), "--method", "efg", "--set", "material.sigma_c0=0.06",
               "--set", "efg.support_factor=2.0")[0] == 0
    assert (out / "fem" / "run.json").exists() and (out / "efg" / "run.json").exists()
    # a case that EFG's set-up rejects changes nothing, in the old case's directory or
    # in a new one, also where FEM would have run first
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    code, err = run("--out", str(out), "--method", "efg", "--set", "efg.support_factor=0.6")
    assert code == 2 and "efg.support_factor" in err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    code, err = run("--out", str(tmp_path / "new"), "--set", "efg.support_factor=0.6")
    assert code == 2 and not any((tmp_path / "new").iterdir())   # made by the --out check
    assert run("--out", str(out), "--set", "material.sigma_c0=0.06",
               "--set", "efg.support_factor=2.0")[0] == 0

    summary = json.loads((out / "efg" / "run.json").read_text())
    (out / "efg" / "run.json").write_text(json.dumps({**summary, "status": "interrupted"}))
    (out / "efg" / "checkpoint.npz").write_bytes(b"not a zip file")
    code, err = run("--restart", str(out), "--method", "efg", "--set", "material.sigma_c0=0.06",
                    "--set", "efg.support_factor=2.0")
    assert code == 2 and "checkpoint.npz" in err and "Traceback" not in err, err
    vtu = sorted((out / "efg" / "fields").glob("*.vtu"))[-1]
    vtu.write_bytes(vtu.read_bytes()[:200])   # meshio calls sys.exit on this one
    code, err = cli.main(["plot", str(out)]), capsys.readouterr().err
    assert code == 2 and vtu.name in err and "Traceback" not in err, err
    (out / "fem" / "run.json").write_text('{"method": "fem", "sta')   # torn
    code, err = cli.main(["plot", str(out)]), capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "fem/run.json" in err, err


def test_no_fields_means_no_snapshot_at_all(tmp_path):
    """``[output] fields = false`` writes no snapshot, not even the one at t = 0."""
    from compare import cli

    out = tmp_path / "r"
    assert cli.main(["run", str(CASE), "--quiet", "--method", "fem", "--out", str(out),
                     "--set", "mesh.divisions=[2, 4]", "--set", "output.fields=false"]) == 0
    assert (out / "fem" / "curve.csv").exists()
    assert not (out / "fem" / "fields.pvd").exists() and not (out / "fem" / "fields").exists()


def test_the_up_front_efg_set_up_counts_and_can_be_interrupted(tmp_path, monkeypatch):
    """EFG's discretization, built before any method runs, counts in EFG's set-up time
    and compiled kernels; a signal during it ends the run (exit 1) with nothing written.
    A finished run with checkpoint_every = 0 writes no checkpoint."""
    import compare.run as run
    from foamfe.case import build_mesh, load_case

    case = load_case(CASE, ["mesh.divisions=[2, 4]", "output.checkpoint_every=0"])
    mesh = build_mesh(case)
    disc, seconds, compiled = run.prebuild(case, mesh, "efg")
    summary = run.run_method(case, "efg", mesh, tmp_path / "a", quiet=True,
                             prebuilt=(disc, seconds + 100.0, compiled + 7))
    assert summary["status"] == "finished" and summary["kernels_compiled"] >= 7
    assert summary["time_split"]["setup"] >= 100.0 and summary["wall_time"] >= 100.0
    assert not (tmp_path / "a" / "efg" / "checkpoint.npz").exists()

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(run, "build_discretization", interrupted)
    assert run.run_case(case, out=tmp_path / "b", quiet=True) == 1
    assert not (tmp_path / "b").exists()


def test_each_obstacle_has_its_load_in_the_curve(tmp_path):
    """With several obstacles curve.csv has force_<name> of each (SPEC.md 5: the
    reaction on each obstacle); ``force`` is the first one's."""
    from compare import cli

    case = tmp_path / "two.toml"
    case.write_text(CASE.read_text() + """
[[obstacle]]
kind = "plate"
name = "far_wall"
point = [100.0, 0.0]
normal = [-1.0, 0.0]
""")
    out = tmp_path / "r"
    assert cli.main(["run", str(case), "--quiet", "--method", "fem", "--out", str(out),
                     "--set", "mesh.divisions=[2, 4]", "--set", "output.fields=false"]) == 0
    header, rows = read_curve(out / "fem" / "curve.csv")
    top, far = header.index("force_top_plate"), header.index("force_far_wall")
    np.testing.assert_array_equal(rows[:, top], rows[:, header.index("force")])
    assert rows[-1, top] > 0 and np.all(rows[:, far] == 0.0)


def test_a_linear_solver_this_machine_lacks_is_invalid_input(tmp_path, capsys, monkeypatch):
    import foamfe.linsolve
    from compare import cli

    monkeypatch.setattr(foamfe.linsolve, "pardiso_available", lambda: False)
    out = tmp_path / "r"
    code = cli.main(["run", str(CASE), "--quiet", "--out", str(out), "--set",
                     'solver.linear_solver="pardiso"'])
    err = capsys.readouterr().err
    assert code == 2 and "solver.linear_solver" in err and "Traceback" not in err, err
    assert not any(out.iterdir())


def test_signal_guard_defers_inside_a_section():
    from compare.run import SignalGuard, _Terminated

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with SignalGuard() as guard:
        reached = False
        with pytest.raises(_Terminated):
            with guard.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                reached = True  # the section ran to its end
        assert reached
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
    assert {s: signal.getsignal(s) for s in before} == before  # handlers restored


# ----------------------------------------------------------------- stability study

def test_stability_smoke(tmp_path):
    """The stability command end to end on a tiny configuration: every study produces
    rows, the report and figures exist, and the recorded numbers check out."""
    from compare.stability import StabilityConfig, main

    cfg = StabilityConfig.smoke()
    cfg = type(cfg)(**{**cfg.__dict__, "step_counts": (1,), "penalty_factors": (0.1,),
                       "extreme_depths": (4.0,), "fuzz_sizes": (1.0,)})
    assert main(tmp_path, cfg) == 0
    text = (tmp_path / "STABILITY.md").read_text()
    for heading in ("Load-step size", "Penalty sensitivity", "support factor", "Plateau",
                    "Extreme compression", "random large increments", "spectrum of the"):
        assert heading in text
    for fig in ("steps", "penalty", "support", "compression", "material", "spectrum"):
        assert (tmp_path / f"{fig}.png").stat().st_size > 1000
    res = json.loads((tmp_path / "stability.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"{c} in stability.json"))
    # one step of 4 mm on a 20 mm foam cylinder, far past the yield limit, converges from
    # the tangent predictor (from u = 0 the plate's whole increment penetrated the outer
    # wall's top as well, and the step stopped)
    assert [r["status"] for r in res["steps"]] == ["finished", "finished"]
    # s = 1 leaves corner points with 3 < 6 neighbours: refused with a message naming them
    s1, s2 = res["support"]
    assert not s1["accepted"] and "needs at least 6" in s1["message"]
    assert s2["accepted"] and s2["status"] == "finished" and s2["force_error"] < 0.01
    # the plateau: the FEM force follows the semi-analytic one (homogeneous state)
    fem = next(r for r in res["plateau"] if r["method"] == "fem")
    assert fem["status"] == "finished" and fem["force_error"] < 1e-3
    # penalties: the 'auto' reference has zero change by definition, others are measured
    auto = [r for r in res["penalty"] if r["key"] == "auto"]
    assert len(auto) == 2 and all(r["change"] == 0.0 for r in auto)
    assert all(r["status"] == "finished" for r in res["penalty"])
    assert all(r["points"] == cfg.fuzz_points for r in res["material"])
    # spectra at the sampled steps (every 2nd, and the last); homogeneous compression
    # with hardening stays a stable equilibrium for both methods
    assert [r["method"] for r in res["spectrum"]] == ["fem", "efg"]
    for r in res["spectrum"]:
        n = r["steps"]
        assert r["status"] == "finished" and n >= 3
        assert [x["step"] for x in r["rows"]] == sorted({*range(2, n + 1, 2), n})
        assert all(x["negative_real"] == 0 and x["min_abs"] > 0 for x in r["rows"])
        assert r["rows"][0]["min_abs_ratio"] == 1.0


def test_stability_figures_when_every_penalty_comparison_failed(tmp_path):
    """A penalty study whose 'auto' reference stopped has no change to plot on a log
    scale: the figures are still drawn (they crashed the command once)."""
    from compare.stability import _figures

    res = json.loads((ROOT / "docs" / "stability" / "stability.json").read_text())
    for r in res["penalty"]:
        r["change"], r["status"] = None, "stopped"
    figs = _figures(tmp_path, res)
    assert (tmp_path / figs["penalty"]).stat().st_size > 1000

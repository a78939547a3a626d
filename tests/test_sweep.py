"""Parameter sweeps: combinations, the executor, equality with single runs, resume,
local failures, the Dask back end and the command line."""

from __future__ import annotations

import csv
import json
import logging
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from compare import cli
from compare.executor import THREAD_VARIABLES, open_executor
from compare.sweep import (COLUMNS, case_from_text, combinations, parse_vary, read_run,
                           run_sweep, split_values)
from foamfe.case import CaseError, load_case

ROOT = Path(__file__).resolve().parents[1]
HOMOGENEOUS = ROOT / "cases" / "verify" / "homogeneous_compression.toml"
VARY = {"mesh.size": ["5", "10"], "efg.support_factor": ["1.5", "2.0"]}
#: the columns a run must reproduce exactly (wall_time and linear_time are measurements)
COMPARED = ("status", "reason", "dofs", "steps", "newton_iterations", "factorizations",
            "final_force", "peak_force", "run")
MEASURED = ("wall_time", "linear_time")


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def without_timings(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in MEASURED} for r in rows]


# ---------------------------------------------------------------- combinations

def test_values_split_on_top_level_commas_only():
    assert split_values("5, 10") == ["5", "10"]
    assert split_values("[2,4],[3,6]") == ["[2,4]", "[3,6]"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]


def test_parse_vary_and_run_names():
    vary = parse_vary(["mesh.size=5,10", "efg.support_factor=1.5,2"])
    assert vary == {"mesh.size": ["5", "10"], "efg.support_factor": ["1.5", "2"]}
    combos = combinations(vary)
    assert [c.name for c in combos] == [
        "mesh.size=5__efg.support_factor=1.5", "mesh.size=5__efg.support_factor=2",
        "mesh.size=10__efg.support_factor=1.5", "mesh.size=10__efg.support_factor=2"]
    assert combos[1].overrides == ["mesh.size=5", "efg.support_factor=2"]
    assert combinations({"mesh.divisions": ["[2, 4]"]})[0].name == "mesh.divisions=2x4"
    for bad in (["mesh.size"], ["size=5"], ["mesh.size=5,,10"], ["mesh.size=5,5"],
                ["mesh.size=5", "mesh.size=10"], []):
        with pytest.raises(CaseError) as e:
            parse_vary(bad)
        assert e.value.field == "--vary"


def test_mesh_size_override_replaces_divisions():
    text = HOMOGENEOUS.read_text()
    case = case_from_text(text, ["mesh.size=5"], str(HOMOGENEOUS))
    assert case.mesh.divisions is None and case.mesh.size == 5.0
    assert case.mesh.resolve(case.geometry) == (2, 4)  # radius 10, height 20
    back = case_from_text(text.replace("divisions = [3, 6]", "size = 5.0"), [], "x")
    assert case == back
    assert load_case(HOMOGENEOUS, ["mesh.size=5"]).mesh == case.mesh  # the same rule
    with pytest.raises(CaseError) as e:
        case_from_text(text, ["mesh.size=-1"], "x")
    assert e.value.field == "mesh.size"


# ---------------------------------------------------------------- executor

def _thread_settings() -> tuple[str, ...]:
    return tuple(os.environ.get(v, "") for v in THREAD_VARIABLES)


def test_local_pool_limits_numeric_threads_and_task_count():
    with open_executor(workers=4, tasks=2) as ex:
        assert ex.kind == "process" and ex.workers == 2
        got = [f.result(timeout=120) for f in [ex.submit(_thread_settings) for _ in range(2)]]
    assert got == [("1",) * len(THREAD_VARIABLES)] * 2
    assert "NUMBA_NUM_THREADS" in THREAD_VARIABLES   # two workers, two numba threads each:
    # on two cores that made each run six times slower
    with pytest.raises(ValueError):
        open_executor(workers=0)


# ---------------------------------------------------------------- the sweep

def run_alone(tmp: Path, combo_values: dict) -> dict:
    """Run one combination by itself, without the sweep code: the case file with the
    mesh size written in, the support factor by --set, run_method in a fresh process
    with the workers' thread limit. (The same process would not do: the threaded
    libraries, pardiso's LU for one, round differently once another runtime, such as
    numba's OpenMP layer after a compiled kernel ran, is loaded: 1e-14 in the force.)"""
    size, factor = combo_values["mesh.size"], combo_values["efg.support_factor"]
    path = tmp / f"case_{size}.toml"
    path.write_text(HOMOGENEOUS.read_text().replace("divisions = [3, 6]", f"size = {size}"))
    name = f"mesh.size={size}__efg.support_factor={factor}"
    script = ("import sys; from pathlib import Path; from foamfe.case import load_case, "
              "build_mesh; from compare.run import run_method; "
              "case = load_case(sys.argv[1], [sys.argv[2]]); "
              "run_method(case, 'efg', build_mesh(case), Path(sys.argv[3]), quiet=True)")
    env = {**os.environ, **{v: "1" for v in THREAD_VARIABLES}}
    subprocess.run([sys.executable, "-c", script, str(path), f"efg.support_factor={factor}",
                    str(tmp / "alone" / name)], env=env, check=True, timeout=600)
    return read_run(tmp / "alone" / name, "efg")


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    rows = run_sweep(HOMOGENEOUS, VARY, methods=["efg"], out=out, workers=2, quiet=True)
    return out, rows


def test_local_sweep_equals_single_runs(local_sweep, tmp_path):
    out, rows = local_sweep
    table = read_csv(out / "sweep.csv")
    assert list(table[0]) == [*VARY, *COLUMNS]
    assert [(r["mesh.size"], r["efg.support_factor"]) for r in table] == [
        ("5", "1.5"), ("5", "2.0"), ("10", "1.5"), ("10", "2.0")]
    assert all(r["status"] == "finished" and r["method"] == "efg" for r in table)
    assert {r["dofs"] for r in table} == {"90", "30"}  # (2, 4) and (1, 2) TRI6 cells
    assert (out / "sweep.png").stat().st_size > 0
    for r in table:
        alone = run_alone(tmp_path, r)
        for k in COMPARED:
            assert r[k] == ("" if alone[k] is None else
                            repr(alone[k]) if isinstance(alone[k], float) else str(alone[k])), k
        assert float(r["wall_time"]) > float(r["linear_time"]) > 0
        run_dir = out / r["run"]
        assert (run_dir / "case.toml").is_file() and (run_dir / "efg" / "curve.csv").is_file()
    # the row dicts returned are those of the file
    assert [r["run"] for r in rows] == [r["run"] for r in table]


def test_resume_runs_only_the_missing_combinations(local_sweep, tmp_path, caplog):
    src, _ = local_sweep
    out = tmp_path / "resumed"
    shutil.copytree(src, out)
    before = read_csv(out / "sweep.csv")
    runs = sorted(p for p in out.iterdir() if p.is_dir())
    stamps = {p.name: (p / "efg" / "run.json").stat().st_mtime_ns for p in runs}
    lost = out / "mesh.size=10__efg.support_factor=1.5" / "efg" / "run.json"
    lost.unlink()  # as if the sweep had been killed during this run
    stopped = out / "mesh.size=5__efg.support_factor=2.0" / "efg" / "run.json"
    summary = json.loads(stopped.read_text())
    stopped.write_text(json.dumps({**summary, "status": "interrupted"}))
    stamps[stopped.parent.parent.name] = stopped.stat().st_mtime_ns

    caplog.set_level(logging.INFO, logger="compare.sweep")
    run_sweep(HOMOGENEOUS, VARY, methods=["efg"], out=out, workers=2, quiet=True)
    assert "2 already finished, 0 rejected, 2 to run" in caplog.text
    done = re.findall(r"sweep \d/\d: (\S+) EFG finished", caplog.text)
    assert sorted(done) == sorted([lost.parent.parent.name, stopped.parent.parent.name])
    for p in runs:
        changed = (p / "efg" / "run.json").stat().st_mtime_ns != stamps[p.name]
        assert changed == (p.name in done), p.name
    after = {r["run"]: r for r in without_timings(read_csv(out / "sweep.csv"))}
    assert after == {r["run"]: r for r in without_timings(before)}

    # nothing left to do: no executor, same table
    caplog.clear()
    run_sweep(HOMOGENEOUS, VARY, methods=["efg"], out=out, workers=2, quiet=True)
    assert "4 already finished, 0 rejected, 0 to run" in caplog.text
    # a changed base case is not "already finished"
    caplog.clear()
    run_sweep(HOMOGENEOUS, {"mesh.size": ["10"], "efg.support_factor": ["2.0"]},
              methods=["efg"], out=out, sets=["solver.tol=1e-7"], workers=1, quiet=True)
    assert "0 already finished, 0 rejected, 1 to run" in caplog.text


def test_failures_and_rejections_stay_local(tmp_path):
    out = tmp_path / "bad"
    vary = {"mesh.size": ["10", "-1"], "efg.support_factor": ["0.5", "2.0"],
            "solver.max_iter": ["1", "25"]}
    rows = run_sweep(HOMOGENEOUS, vary, methods=["efg"], out=out, workers=2, quiet=True)
    table = {tuple(r[k] for k in vary): r for r in read_csv(out / "sweep.csv")}
    assert len(rows) == len(table) == 8
    assert table["10", "2.0", "25"]["status"] == "finished"
    stopped = table["10", "2.0", "1"]  # Newton cannot converge in one iteration
    assert stopped["status"] == "stopped" and "Newton" in stopped["reason"]
    for it in ("1", "25"):
        # an unstable EFG support is invalid input, found by the worker
        unstable = table["10", "0.5", it]
        assert unstable["status"] == "rejected" and "efg.support_factor" in unstable["reason"]
        for factor in ("0.5", "2.0"):  # found before any run
            r = table["-1", factor, it]
            assert r["status"] == "rejected" and "mesh.size" in r["reason"]
            assert not (out / r["run"]).exists()


def test_a_failing_run_records_its_exception(monkeypatch, tmp_path):
    import foamfe.case
    from compare.sweep import run_task

    def broken(case):
        raise RuntimeError("mesher broke")
    monkeypatch.setattr(foamfe.case, "build_mesh", broken)
    row = run_task(HOMOGENEOUS.read_text(), ["mesh.size=10"], "efg", str(tmp_path / "r"))
    assert row["status"] == "failed" and row["reason"] == "RuntimeError: mesher broke"
    assert "Traceback" in (tmp_path / "r" / "efg" / "error.txt").read_text()
    assert (tmp_path / "r" / "case.toml").is_file()


def test_dask_local_cluster_gives_the_same_table(local_sweep, tmp_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    src, _ = local_sweep
    # worker processes, as the local pool's: threads of this one round as its loaded
    # runtimes do (see run_alone)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        rows = run_sweep(HOMOGENEOUS, VARY, methods=["efg"], out=tmp_path / "dask",
                         scheduler=cluster.scheduler_address, quiet=True)
    assert all(r["status"] == "finished" for r in rows)
    assert without_timings(read_csv(tmp_path / "dask" / "sweep.csv")) == \
        without_timings(read_csv(src / "sweep.csv"))


# ---------------------------------------------------------------- command line

def test_cli_sweep_arguments_and_exit_codes(monkeypatch, tmp_path, capsys):
    calls = []
    status = {"value": "finished"}

    def fake_run_sweep(case, vary, **kw):
        calls.append((case, vary, kw))
        return [{"status": status["value"]}]

    import compare.sweep
    monkeypatch.setattr(compare.sweep, "run_sweep", fake_run_sweep)
    argv = ["sweep", str(HOMOGENEOUS), "--vary", "mesh.size=5,10", "--vary",
            "efg.support_factor=1.5,2", "--method", "efg", "--out", str(tmp_path),
            "--workers", "2", "--set", "solver.tol=1e-7", "--quiet"]
    assert cli.main(argv) == 0
    case, vary, kw = calls[-1]
    assert case == str(HOMOGENEOUS)
    assert vary == {"mesh.size": ["5", "10"], "efg.support_factor": ["1.5", "2"]}
    assert kw == {"methods": ["efg"], "out": str(tmp_path), "sets": ["solver.tol=1e-7"],
                  "workers": 2, "scheduler": None, "quiet": True}
    status["value"] = "stopped"
    assert cli.main(argv[:4]) == 1
    assert calls[-1][2]["methods"] == ["fem", "efg"] and calls[-1][2]["workers"] is None
    n = len(calls)
    capsys.readouterr()
    for bad in (["--workers", "0"], ["--vary", "mesh.size"], ["--set", "mesh.size=2"]):
        assert cli.main(["sweep", str(HOMOGENEOUS), "--vary", "mesh.size=5", *bad]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), err
    assert len(calls) == n

    from compare.executor import ExecutorError

    def no_scheduler(*a, **kw):
        raise ExecutorError("no Dask scheduler at 'tcp://nowhere:1'")
    monkeypatch.setattr(compare.sweep, "run_sweep", no_scheduler)
    assert cli.main(argv[:4] + ["--scheduler", "tcp://nowhere:1"]) == 2
    assert "--scheduler" in capsys.readouterr().err


def test_cli_sweep_invalid_base_case_exits_2(tmp_path, capsys):
    assert cli.main(["sweep", str(HOMOGENEOUS), "--vary", "mesh.size=5", "--set",
                     "efg.support_factor=-1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "efg.support_factor" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_cli_sweep_with_no_valid_combination_exits_2(tmp_path, capsys):
    """A misspelt --vary key rejects every combination: invalid input, one line, and
    nothing written (an earlier sweep.csv in the directory is kept)."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "sweep.csv").write_text("earlier\n")
    assert cli.main(["sweep", str(HOMOGENEOUS), "--vary", "mesh.sise=5,10", "--out",
                     str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mesh.sise" in err and "did you mean 'size'" in err
    assert (out / "sweep.csv").read_text() == "earlier\n"


def test_scheduler_without_dask_or_server_is_an_executor_error(monkeypatch):
    from compare.executor import ExecutorError

    monkeypatch.setitem(sys.modules, "distributed", None)  # not installed
    with pytest.raises(ExecutorError, match="not installed"):
        open_executor(scheduler="tcp://127.0.0.1:1")


def test_ctrl_c_stops_the_sweep_and_a_rerun_resumes_it(tmp_path, caplog):
    """A real SIGINT to the whole process group (as Ctrl-C on a terminal) once the
    fast run has finished: exit 1 (stopped early, as an interrupted run), the slow run
    recorded as interrupted; running
    the same sweep again runs only that one."""
    import signal
    import subprocess
    import time

    out = tmp_path / "ctrl_c"
    # the slow run: 4.6 s of solve here (2.5 mm took 1.1 s since the tangent predictor,
    # too close to the fast one's 0.9 s for the interrupt to find it running)
    vary = ["--vary", "mesh.size=0.625,10", "--vary", "efg.support_factor=2.0"]
    proc = subprocess.Popen([sys.executable, "-m", "compare", "sweep", str(HOMOGENEOUS), *vary,
                             "--method", "efg", "--out", str(out), "--workers", "2"],
                            cwd=ROOT, start_new_session=True, stderr=subprocess.PIPE, text=True)
    fast = out / "mesh.size=10__efg.support_factor=2.0" / "efg" / "run.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if fast.exists() and json.loads(fast.read_text())["status"] == "finished":
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 1, err
    table = {r["mesh.size"]: r for r in read_csv(out / "sweep.csv")}
    assert table["10"]["status"] == "finished"
    assert table["0.625"]["status"] == "interrupted" and "SIGINT" in table["0.625"]["reason"], err
    assert "Traceback" not in err
    stamp = fast.stat().st_mtime_ns

    caplog.set_level(logging.INFO, logger="compare.sweep")
    rows = run_sweep(HOMOGENEOUS, parse_vary(vary[1::2]), methods=["efg"], out=out,
                     workers=2, quiet=True)
    assert "1 already finished, 0 rejected, 1 to run" in caplog.text
    assert [r["status"] for r in rows] == ["finished", "finished"]
    assert fast.stat().st_mtime_ns == stamp


def test_ctrl_c_while_a_finished_run_is_recorded_loses_no_row():
    """The race CI once hit: SIGINT arriving while the parent records a finished run
    (here: inside save()) must neither drop that row nor start the queued runs."""
    import concurrent.futures as cf
    import signal

    from compare.sweep import _collect, _Progress

    combos = combinations({"mesh.size": ["10", "5", "2.5"]})
    submitted, rows, saves = [], {}, []

    def submit(combo, method):
        submitted.append(combo.name)
        fut = cf.Future()
        fut.set_result({"method": method, "status": "finished", "run": combo.name})
        return fut

    def save():
        saves.append(len(rows))
        if len(saves) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    interrupted = _collect(submit, [(c, "fem") for c in combos], 1, rows, _Progress(3), save,
                           lambda combo: Path("/nonexistent") / combo.name)
    assert interrupted
    assert submitted == [combos[0].name]  # nothing new started after the Ctrl-C
    assert rows[combos[0].name, "fem"]["status"] == "finished" and saves == [1]


def test_a_worker_interrupted_outside_its_run_loses_no_row(tmp_path):
    """A future that raises KeyboardInterrupt or CancelledError (BaseExceptions: a
    worker hit by the SIGINT after run_task returned, a cancelled cluster task) still
    gives a row: its run.json's where that says finished, else "interrupted"."""
    import asyncio
    import concurrent.futures as cf

    from compare.sweep import _collect, _Progress

    combos = combinations({"mesh.size": ["10", "5"]})
    done = tmp_path / combos[0].name / "fem"
    done.mkdir(parents=True)
    (done / "run.json").write_text(json.dumps({"status": "finished", "steps": 3}))
    errors = {combos[0].name: KeyboardInterrupt(), combos[1].name: asyncio.CancelledError()}

    def submit(combo, method):
        fut = cf.Future()
        fut.set_exception(errors[combo.name])
        return fut

    rows = {}
    _collect(submit, [(c, "fem") for c in combos], 1, rows, _Progress(2), lambda: None,
             lambda combo: tmp_path / combo.name)
    assert rows[combos[0].name, "fem"]["status"] == "finished"
    assert rows[combos[0].name, "fem"]["steps"] == 3
    assert rows[combos[1].name, "fem"]["status"] == "interrupted"
    assert "CancelledError" in rows[combos[1].name, "fem"]["reason"]


def test_an_interrupted_run_resumes_from_its_checkpoint(tmp_path, monkeypatch, caplog):
    """A run interrupted mid-solve (here: SIGINT in its 4th commit) is resumed by the
    next sweep from its last converged step, not run again from the start, and ends
    where an uninterrupted run does."""
    from foamfe.solver import Solver

    from compare.sweep import run_task

    text = HOMOGENEOUS.read_text()
    overrides = ["loading.adaptive=false", "loading.steps=12", "output.checkpoint_every=1"]
    whole = run_task(text, overrides, "fem", str(tmp_path / "whole"))
    assert whole["status"] == "finished"
    commit, calls = Solver._commit, {"n": 0}

    def interrupted(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return commit(self, *args, **kw)

    monkeypatch.setattr(Solver, "_commit", interrupted)
    first = run_task(text, overrides, "fem", str(tmp_path / "run"))
    assert first["status"] == "interrupted" and "resumes it" in first["reason"]
    assert first["steps"] == 3
    monkeypatch.setattr(Solver, "_commit", commit)
    caplog.set_level(logging.INFO, logger="compare.run")
    again = run_task(text, overrides, "fem", str(tmp_path / "run"))
    assert again["status"] == "finished" and "FEM: restarting at step 3" in caplog.text
    assert float(again["final_force"]) == pytest.approx(float(whole["final_force"]), rel=1e-10)
    assert again["steps"] == whole["steps"]

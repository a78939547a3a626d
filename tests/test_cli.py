"""The command line: help, argument passing to the handlers, exit codes, one-line errors."""

from __future__ import annotations

import logging
import subprocess
import sys
import time
import types
from pathlib import Path


from compare import cli

ROOT = Path(__file__).resolve().parents[1]
UNIAXIAL = ROOT / "cases" / "uniaxial_compression.toml"


def fake_module(monkeypatch, name: str, attr: str, result=0):
    calls = []
    mod = types.ModuleType(name)
    setattr(mod, attr, lambda *a, **kw: calls.append((a, kw)) or result)
    monkeypatch.setitem(sys.modules, name, mod)
    return calls


def test_help_is_fast_and_every_subcommand_has_help():
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "compare", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "run" in r.stdout and "material" in r.stdout
    assert time.perf_counter() - t0 < 10.0
    for sub in ("run", "sweep", "plot", "bench", "stability", "material"):
        r = subprocess.run([sys.executable, "-m", "compare", sub, "--help"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "usage" in r.stdout, sub


def test_help_does_not_import_heavy_modules():
    code = ("import sys; from compare import cli; cli.build_parser(); "
            "print(any(m in sys.modules for m in ('numpy', 'skfem', 'matplotlib')))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.stdout.strip() == "False"


def test_in_process_help_returns_zero(capsys):
    assert cli.main(["--help"]) == 0
    assert cli.main(["material", "--help"]) == 0


def test_run_passes_case_methods_out_quiet_restart(monkeypatch, tmp_path):
    calls = fake_module(monkeypatch, "compare.run", "run_case")
    assert cli.main(["run", str(UNIAXIAL), "--method", "fem", "--set", "mesh.size=5",
                     "--out", str(tmp_path / "o")]) == 0
    (case,), kw = calls[-1]
    assert case.mesh.size == 5.0 and case.case.name == "uniaxial_compression"
    assert kw == {"methods": ["fem"], "out": tmp_path / "o", "quiet": False, "restart": None}
    monkeypatch.chdir(tmp_path)
    (tmp_path / "prev").mkdir()
    (tmp_path / "prev" / "case.toml").write_text("")   # what makes it a run's directory
    assert cli.main(["run", str(UNIAXIAL), "--quiet", "--restart", "prev"]) == 0
    (case,), kw = calls[-1]
    assert kw["methods"] == ["fem", "efg"] and kw["out"] is None   # resumes in prev/
    assert not (tmp_path / "results").exists()
    assert kw["quiet"] is True and kw["restart"] == Path("prev")
    assert logging.getLogger().level == logging.WARNING


def test_run_exit_status_is_the_run_status(monkeypatch):
    fake_module(monkeypatch, "compare.run", "run_case", result=1)
    assert cli.main(["run", str(UNIAXIAL)]) == 1


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def test_invalid_inputs_exit_2_with_one_line(monkeypatch, capsys, tmp_path):
    calls = fake_module(monkeypatch, "compare.run", "run_case")
    capsys.readouterr()
    assert cli.main(["run", str(UNIAXIAL), "--restart", str(tmp_path / "none")]) == 2
    assert "--restart" in one_error_line(capsys)
    assert cli.main(["run", str(UNIAXIAL), "--set", "mesh.size=-1"]) == 2
    line = one_error_line(capsys)
    assert str(UNIAXIAL) in line and "mesh.size" in line and "--set" in line
    assert cli.main(["run", str(UNIAXIAL), "--method", "xfem"]) == 2
    assert "--method" in one_error_line(capsys)
    assert cli.main(["frobnicate"]) == 2
    one_error_line(capsys)
    assert cli.main(["plot", str(tmp_path / "none")]) == 2
    assert "DIR" in one_error_line(capsys)
    assert cli.main(["material", str(UNIAXIAL), "--path", "uniaxial", "--strain", "nan"]) == 2
    assert "--strain" in one_error_line(capsys)
    assert cli.main(["material", str(UNIAXIAL), "--path", "uniaxial", "--strain", "-0.5",
                     "--steps", "0"]) == 2
    assert "--steps" in one_error_line(capsys)
    (tmp_path / "afile").write_text("")
    for cmd in (["run", str(UNIAXIAL)], ["sweep", str(UNIAXIAL), "--vary", "mesh.size=5"],
                ["bench", "--quick"], ["stability"]):
        assert cli.main([*cmd, "--out", str(tmp_path / "afile")]) == 2, cmd
        assert "is a file" in one_error_line(capsys)
    assert cli.main(["run", str(UNIAXIAL), "--out", "/proc/no/such"]) == 2
    assert "cannot create" in one_error_line(capsys)
    assert calls == []


def test_plot_bench_stability_dispatch(monkeypatch, tmp_path):
    plot = fake_module(monkeypatch, "compare.plots", "plot_run", result=None)
    bench = fake_module(monkeypatch, "compare.bench", "main", result=None)
    stab = fake_module(monkeypatch, "compare.stability", "main", result=1)
    assert cli.main(["plot", str(tmp_path)]) == 2 and not plot   # not a run's directory
    (tmp_path / "fem").mkdir()
    (tmp_path / "fem" / "run.json").write_text("{}")
    assert cli.main(["plot", str(tmp_path)]) == 0 and plot[-1][0] == (tmp_path,)
    assert cli.main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    assert bench[-1][0] == (True, tmp_path)
    assert cli.main(["bench"]) == 0 and bench[-1][0] == (False, None)
    assert cli.main(["stability"]) == 1 and stab[-1][0] == (None,)


def test_bench_part_selection_errors(tmp_path, capsys):
    """--parts names only known parts; --update needs --parts and an earlier bench.json:
    otherwise exit 2 with one line naming the option."""
    assert cli.main(["bench", "--parts", "scaling,nonsense"]) == 2
    assert "--parts" in capsys.readouterr().err
    assert cli.main(["bench", "--update", "--out", str(tmp_path)]) == 2
    assert "needs --parts" in capsys.readouterr().err
    assert cli.main(["bench", "--parts", "levers", "--update", "--out", str(tmp_path)]) == 2
    assert "bench.json" in capsys.readouterr().err
    (tmp_path / "bench.json").write_text('{"mode": "quick"}')
    assert cli.main(["bench", "--parts", "levers", "--update", "--out", str(tmp_path)]) == 2
    assert "quick run" in capsys.readouterr().err


def test_a_negative_number_in_e_notation_is_the_strain_value():
    assert cli._attach_number(["material", "c.toml", "--strain", "-5e-2", "--steps", "3"]) == \
        ["material", "c.toml", "--strain=-5e-2", "--steps", "3"]
    assert cli._attach_number(["--stra", "-1E-1"]) == ["--strain=-1E-1"]  # a prefix, too
    assert cli._attach_number(["--strain", "-q"]) == ["--strain", "-q"]  # not a number
    assert cli._attach_number(["--steps", "-1e1"]) == ["--steps", "-1e1"]

"""Fuzz the case-file validation through the command line entry point.

Hundreds of mutated case files (wrong types, out-of-range values, missing and unknown
keys, bad enumerations, broken tables, malformed TOML) go through
``compare.cli.main(["run", file])`` with the solver replaced by a recorder: every
mutation must be accepted (the recorder is called with a valid Case) or rejected with
exit status 2 and exactly one stderr line ``error: <file>: <field>: ...; allowed: ...``,
never a traceback. A handful go through a real ``python -m compare`` subprocess.
"""

from __future__ import annotations

import copy
import logging
import math
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

from foamfe.compat import tomllib
from compare import cli
from foamfe.case import case_to_toml, parse_case

ROOT = Path(__file__).resolve().parents[1]
BASE_FILE = ROOT / "cases" / "verify" / "table_hardening.toml"
TABLE = (ROOT / "cases" / "data" / "hardening_example.csv").read_text()
LINE = re.compile(r"^error: (?P<file>.+?): (?P<field>[^:]+): (?P<msg>.+); allowed: (?P<allowed>.+)$")
WRONG_TYPES = ("text", True, [1, 2], {"x": 1})
NUMBERS = (-1.0, 0, 0.5, 3, 1e300, math.nan, math.inf, -math.inf)


def base_dict() -> dict:
    raw = tomllib.loads(BASE_FILE.read_text())
    raw["material"]["hardening"]["file"] = "hardening.csv"  # next to the mutated file
    raw.update(loading={"steps": 10, "adaptive": True, "outputs": 5, "max_steps": 100,
                        "min_step": 1e-4, "growth": 1.5, "cutback": 0.5},
               solver={"tol": 1e-6, "max_iter": 25, "linear_solver": "auto", "line_search": True},
               contact={"penalty_normal": "auto", "penalty_tangential": 1000.0, "tol_gap": 0.01,
                        "max_augmentations": 20},
               efg={"basis": "quadratic", "weight": "quartic", "support_factor": 1.5,
                    "quadrature": 7, "penalty": "auto", "tol_constraint": 1e-6},
               output={"checkpoint_every": 5, "fields": True})
    raw["mesh"]["grading"] = [1.0, 1.0]
    return raw


# ---------------------------------------------------------------- a raw TOML writer
def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                           "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dump(raw: dict) -> str:
    """Any dict of the case shape -> TOML (nested tables one level, arrays of tables)."""
    out = []
    for name, sec in raw.items():
        if isinstance(sec, list) and sec and all(isinstance(t, dict) for t in sec):
            for t in sec:
                out += [f"[[{name}]]"] + [f"{k} = {_value(v)}" for k, v in t.items()]
        elif isinstance(sec, dict):
            out.append(f"[{name}]")
            subs = {k: v for k, v in sec.items() if isinstance(v, dict) and k == "hardening"}
            out += [f"{k} = {_value(v)}" for k, v in sec.items() if k not in subs]
            for k, v in subs.items():
                out += [f"[{name}.{k}]"] + [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
        else:
            out.insert(0, f"{name} = {_value(sec)}")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------- mutations
def leaves(raw: dict, prefix=()):
    """(path tuple, value) for every key of every table, list indices included."""
    for k, v in raw.items():
        if isinstance(v, dict) and k == "hardening":
            yield from leaves(v, prefix + (k,))
        elif isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
            for i, t in enumerate(v):
                yield from leaves(t, prefix + (k, i))
        elif isinstance(v, dict):
            yield from leaves(v, prefix + (k,))
        else:
            yield prefix + (k,), v


def _get_parent(raw, path):
    node = raw
    for p in path[:-1]:
        node = node[p]
    return node


def mutations():
    """(label, kind, path, text or dict, table text) for every mutation."""
    base = base_dict()
    out = []

    def add(label, kind, path, raw, table=TABLE):
        out.append((label, kind, path, raw, table))

    for path, value in list(leaves(base)):
        dotted = ".".join(map(str, path))
        raw = copy.deepcopy(base)
        del _get_parent(raw, path)[path[-1]]
        add(f"delete {dotted}", "delete", dotted, raw)
        for wrong in WRONG_TYPES:
            if type(wrong) is type(value):
                continue
            raw = copy.deepcopy(base)
            _get_parent(raw, path)[path[-1]] = wrong
            add(f"{dotted}={wrong!r}", "type", dotted, raw)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            for number in NUMBERS:
                raw = copy.deepcopy(base)
                _get_parent(raw, path)[path[-1]] = number
                add(f"{dotted}={number!r}", "number", dotted, raw)
        if isinstance(value, str):
            raw = copy.deepcopy(base)
            _get_parent(raw, path)[path[-1]] = value + "_bogus"
            add(f"{dotted}=bogus", "enum", dotted, raw)
        if isinstance(value, list):
            for bad in ([], [1.0], [1.0, 2.0, 3.0], ["a", "b"]):
                raw = copy.deepcopy(base)
                _get_parent(raw, path)[path[-1]] = bad
                add(f"{dotted}={bad!r}", "array", dotted, raw)
    # unknown keys and sections, missing sections
    for path, _ in list(leaves(base)):
        parent = ".".join(map(str, path[:-1]))
        raw = copy.deepcopy(base)
        _get_parent(raw, path)[path[-1] + "x"] = 1.0
        add(f"typo {parent}.{path[-1]}x", "unknown", f"{parent}.{path[-1]}x", raw)
    for name in list(base):
        raw = copy.deepcopy(base)
        del raw[name]
        add(f"no [{name}]", "section", name, raw)
    raw = copy.deepcopy(base)
    raw["solvr"] = {"tol": 1.0}
    add("unknown section", "unknown", "solvr", raw)
    raw = copy.deepcopy(base)
    raw["boundary"] = {"where": "axis", "ur": 0.0}  # a single table is tolerated
    add("boundary as a table", "ok", "boundary", raw)
    # hardening tables
    for label, table in [("missing file", None), ("one row", "eps_a_p,sigma_c\n0,0.08\n"),
                         ("decreasing", "eps_a_p,sigma_c\n0.1,0.08\n0,0.09\n"),
                         ("negative", "eps_a_p,sigma_c\n0,0.08\n0.1,-0.1\n"),
                         ("text", "eps_a_p,sigma_c\n0,0.08\n0.1,x\n"),
                         ("no header", "0,0.08\n0.1,0.09\n"),
                         ("wrong header", "eps_v_p,p_c\n0,0.04\n0.1,0.05\n"),
                         ("short row", "eps_a_p,sigma_c\n0,0.08\n0.1\n"),
                         ("empty", ""), ("binary", "\x00\xff\xfe")]:
        add(f"table {label}", "table", "material.hardening.file", copy.deepcopy(base), table)
    # malformed TOML
    text = dump(base)
    broken = [text.replace("[mesh]", "[mesh", 1), text.replace("radius = ", "radius == ", 1),
              text.replace('name = "', 'name = ', 1), text + "[case]\nname = \"again\"\n",
              text.replace("height = 20.0", "height = 20.0\nheight = 30.0", 1),
              text.replace("[[boundary]]", "[[boundary]", 1), text + "= 3\n", "\x00" + text,
              text + "key = [1, 2\n", text.replace("true", "True", 1)]
    for i, t in enumerate(broken):
        add(f"malformed {i}", "syntax", None, t)
    # truncated files: invalid TOML or a missing section/key, or (cut at a section end) valid
    for n in range(len(text) // 9, len(text), len(text) // 9):
        add(f"truncated at {n}", "truncated", None, text[:n])
    return out


MUTATIONS = mutations()


@pytest.fixture
def recorder(monkeypatch):
    """Replace compare.run by a module whose run_case only records its arguments."""
    calls = []
    fake = types.ModuleType("compare.run")
    fake.run_case = lambda case, **kw: calls.append((case, kw)) or 0
    monkeypatch.setitem(sys.modules, "compare.run", fake)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield calls
    root.handlers[:] = handlers
    root.setLevel(level)


def check_rejection(stderr: str, file: Path) -> re.Match:
    lines = stderr.splitlines()
    assert "Traceback" not in stderr
    assert len(lines) == 1, stderr
    m = LINE.match(lines[0])
    assert m is not None, lines[0]
    assert m["file"] == str(file)
    return m


def test_enough_mutations():
    assert len(MUTATIONS) >= 200


def test_fuzz_in_process(tmp_path, capsys, recorder):
    """All mutations through compare.cli.main in-process."""
    counts = {"accepted": 0, "rejected": 0}
    for i, (label, kind, path, content, table) in enumerate(MUTATIONS):
        d = tmp_path / f"m{i}"
        d.mkdir()
        if table is not None:
            (d / "hardening.csv").write_text(table, encoding="latin-1")
        file = d / "case.toml"
        file.write_text(content if isinstance(content, str) else dump(content),
                        encoding="latin-1" if isinstance(content, str) else "utf-8")
        capsys.readouterr()
        n_calls = len(recorder)
        rc = cli.main(["run", str(file), "--out", str(d / "out"), "--quiet"])
        err = capsys.readouterr().err
        assert rc in (0, 2), (label, rc, err)
        if rc == 0:
            counts["accepted"] += 1
            assert err == "" and len(recorder) == n_calls + 1, label
            case, kw = recorder[-1]
            assert parse_case(case_to_toml(case)) == case
            assert kw["methods"] == ["fem", "efg"] and kw["out"] == d / "out"
            assert kind not in ("section", "unknown", "syntax", "table") or \
                path in ("loading", "solver", "contact", "efg", "output", "material", "boundary",
                         "obstacle"), label
        else:
            counts["rejected"] += 1
            m = check_rejection(err, file)
            if kind in ("type", "unknown", "table"):
                assert m["field"] == path, (label, err)
            if kind == "syntax":
                assert "TOML" in m["msg"], err
            assert len(recorder) == n_calls
    # the mix is meaningful: most mutations are rejected, some are legitimately accepted
    assert counts["rejected"] >= 200 and counts["accepted"] >= 20, counts


def test_fuzz_subprocess(tmp_path):
    """A handful of rejections through a real ``python -m compare`` process."""
    picks = [m for m in MUTATIONS if m[0] in (
        "geometry.radius='text'", "material.sigma_c0=-1.0", "typo mesh.divisionsx",
        "table missing file", "malformed 0", "obstacle.0.kind=bogus")]
    assert len(picks) == 6
    for i, (label, kind, path, content, table) in enumerate(picks):
        d = tmp_path / f"s{i}"
        d.mkdir()
        if table is not None:
            (d / "hardening.csv").write_text(table)
        file = d / "case.toml"
        file.write_text(content if isinstance(content, str) else dump(content))
        r = subprocess.run([sys.executable, "-m", "compare", "run", str(file)], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (label, r.stderr)
        assert r.stdout == ""
        check_rejection(r.stderr, file)
    r = subprocess.run([sys.executable, "-m", "compare", "run", str(tmp_path / "none.toml")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and check_rejection(r.stderr, tmp_path / "none.toml")["field"] == "file"

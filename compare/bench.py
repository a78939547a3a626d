"""``python -m compare bench [--quick] [--out DIR] [--parts P1,P2 [--update]]``: throughput,
scaling, work-precision, peer comparison with FElupe, load stepping and EFG cost levers.

Writes DIR/bench.json (all numbers; the headline keys at the top level),
DIR/BENCHMARKS.md (tables) and DIR/*.png (figures). Default DIR: results/bench.
Parts (see each module): material and EFG set-up throughput; the split of one Newton
iteration and its scaling with the DOFs (:mod:`compare.bench_timing`); EFG/FEM wall
time per case, load stepping and the EFG cost levers (:mod:`compare.bench_runs`); work-precision
(:mod:`compare.bench_precision`); FElupe (:mod:`compare.bench_felupe`).
Timings are wall-clock on a shared machine: compare ratios within one run; the load
average is recorded.
"""

from __future__ import annotations

import json
import logging
import platform
import time
from pathlib import Path

import numpy as np

from .bench_common import loadavg, quiet_logs
from .bench_precision import equal_error_ratios, study

log = logging.getLogger(__name__)

KT = ["material.k_t=0.5"]
SHORT_STROKE = ["obstacle.0.displacement=[0.0, -0.75]"]   # the quick plan's indentation
#: the quick plan's EFG/FEM case: the default mesh (4018 DOFs, as efg_to_fem_time is
#: defined) over the first fifth of the stroke (the full stroke: 90-130 s of EFG here)
QUICK_CASE_STROKE = ["obstacle.0.displacement=[0.0, -3.0]"]

#: what each mode runs (quick: within 10 minutes on a loaded 2-core machine)
PLANS = {
    "quick": dict(
        material_points=100_000, efg_shape_mesh=(20, 40),
        scaling={"fem": [3000, 8000, 25000], "efg": [2000, 6000, 25000]},
        cases={"uniaxial_compression": [], "indentation": [*KT, *QUICK_CASE_STROKE]},
        precision={
            "lame": dict(meshes=[["mesh.divisions=[4, 1]"], ["mesh.divisions=[8, 2]"],
                                 ["mesh.divisions=[16, 4]"]], variants=None),
            "homogeneous": dict(meshes=[["mesh.divisions=[2, 4]"], ["mesh.divisions=[3, 6]"]],
                                variants=["FEM", "EFG quadratic s=1.5", "EFG linear s=2.0"]),
            "indentation": dict(meshes=[["mesh.size=20", *SHORT_STROKE],
                                        ["mesh.size=10", *SHORT_STROKE]],
                                variants=["FEM", "EFG quadratic s=1.5"],
                                reference=["mesh.size=5", *SHORT_STROKE]),
        },
        felupe=[25000],
        stepping={"uniaxial_compression": ["mesh.size=5"],
                  "indentation": ["mesh.size=10", *SHORT_STROKE, *KT]},
        fine_steps=200,
        levers=dict(case="indentation", overrides=["mesh.size=10", *SHORT_STROKE, *KT])),
    "full": dict(
        material_points=100_000, efg_shape_mesh=(40, 80),
        scaling={"fem": [6000, 12000, 25000, 50000, 100000], "efg": [3000, 6000, 12000, 25000, 50000]},
        # indentation with k_t = 0.5: the default k_t = 0.10 loses the quasi-static path
        # next to the punch edge on fine meshes (README), so its runs would not finish
        cases={"uniaxial_compression": [], "cone_slice": [], "indentation": KT},
        precision={
            "lame": dict(meshes=[[f"mesh.divisions=[{4 * k}, {k}]"] for k in (1, 2, 4, 8, 16)],
                         variants=None),
            "homogeneous": dict(meshes=[["mesh.divisions=[2, 4]"], ["mesh.divisions=[3, 6]"],
                                        ["mesh.divisions=[6, 12]"]], variants=None),
            "indentation": dict(meshes=[["mesh.size=10", *KT], ["mesh.size=5", *KT],
                                        ["mesh.size=2.5", *KT]],
                                variants=["FEM", "EFG quadratic s=1.5", "EFG quadratic s=2.0",
                                          "EFG linear s=2.0"],
                                reference=["mesh.size=1.25", *KT]),
        },
        felupe=[25000, 100000],
        stepping={"uniaxial_compression": [], "indentation": KT},
        fine_steps=1000,
        levers=dict(case="indentation", overrides=KT)),
    # tiny: for the smoke test of the whole pipeline (seconds, not a measurement)
    "smoke": dict(
        material_points=2000, efg_shape_mesh=(3, 6),
        scaling={"fem": [300, 600], "efg": [300]},
        cases={"uniaxial_compression": ["mesh.size=12.5", "loading.steps=3",
                                        "obstacle.0.displacement=[0.0, -1.0]"]},
        precision={"lame": dict(meshes=[["mesh.divisions=[2, 1]"], ["mesh.divisions=[4, 1]"]],
                                variants=["FEM", "EFG quadratic s=2.0"])},
        felupe=[300],
        stepping={"uniaxial_compression": ["mesh.size=12.5", "obstacle.0.displacement=[0.0, -1.0]"]},
        fine_steps=10,
        levers=dict(case="uniaxial_compression",
                    overrides=["mesh.size=12.5", "loading.steps=3",
                               "obstacle.0.displacement=[0.0, -1.0]"],
                    variants={"quadratic s=1.5": [],
                              "linear s=1.0": ["efg.basis=linear", "efg.support_factor=1.0"],
                              "quadratic s=1.5, steps=2": ["loading.steps=2"]})),
}


#: EFG cost levers (issue: smallest stable support, basis, factorization reuse, larger
#: load steps) at the FEM's DOFs; quadratic s = 1.0 is refused (3 of 6 neighbours at
#: some points)
LEVERS = {"quadratic s=1.5 (default)": [],
          "quadratic s=1.5, tangent_every=3": ["solver.tangent_every=3"],
          "quadratic s=1.5, krylov_reuse=6": ["solver.krylov_reuse=6"],
          "quadratic s=1.25": ["efg.support_factor=1.25"],
          "linear s=1.5": ["efg.basis=linear"],
          "linear s=1.0": ["efg.basis=linear", "efg.support_factor=1.0"],
          # the presentation found EFG tolerating larger load steps than FEM
          "quadratic s=1.5, max_increment=0.05": ["loading.max_increment=0.05"],
          "quadratic s=1.5, max_increment=0.1": ["loading.max_increment=0.1"]}


# ------------------------------------------------------------------------------ parts
def part_throughput(plan: dict) -> dict:
    """Material update with tangent (elastic, plastic) and EFG shape-function set-up."""
    from efg.bench import setup_report
    from foamfe.geometry import cylinder
    from foamfe.material.bench import throughput

    n = plan["material_points"]
    out = {"material_points": n,
           "material_points_per_s_elastic": throughput(n, plastic=False),
           "material_points_per_s_plastic": throughput(n, plastic=True)}
    nr, nz = plan["efg_shape_mesh"]
    rep = setup_report(cylinder(25.0, 50.0, nr, nz), repeat=5)  # best of 5: a shared machine
    out["efg_shape"] = {k: v for k, v in rep.items() if isinstance(v, (int, float))}
    out["efg_shape_points_per_s"] = rep["points_per_second"]
    log.info("  material %.3g (elastic) / %.3g (plastic) points/s; EFG set-up %.3g points/s",
             out["material_points_per_s_elastic"], out["material_points_per_s_plastic"],
             out["efg_shape_points_per_s"])
    return out


def part_scaling(plan: dict) -> dict:
    from .bench_timing import scaling
    return scaling(plan["scaling"])


def part_cases(plan: dict) -> dict:
    from .bench_runs import case_ratios
    return case_ratios(plan["cases"])


def part_precision(plan: dict) -> dict:
    return {name: study(name, p["meshes"], p.get("variants"), p.get("reference"))
            for name, p in plan["precision"].items()}


def part_felupe(plan: dict) -> dict:
    from .bench_felupe import compare_peer, patch_test
    out = compare_peer(plan["felupe"])
    out["patch_test"] = patch_test()
    return out


def part_stepping(plan: dict) -> dict:
    from .bench_runs import load_stepping
    return load_stepping(plan["stepping"], plan["fine_steps"])


def part_levers(plan: dict) -> dict:
    from .bench_runs import efg_levers
    lv = plan["levers"]
    return efg_levers(lv["case"], lv["overrides"], lv.get("variants", LEVERS))


PARTS = [("throughput", part_throughput), ("scaling", part_scaling), ("cases", part_cases),
         ("precision", part_precision), ("felupe", part_felupe), ("stepping", part_stepping),
         ("levers", part_levers)]


# ---------------------------------------------------------------------------- summary
def headline(res: dict) -> dict:
    """The top-level numbers of bench.json (NaN where a part did not run)."""
    nan = float("nan")
    thr, sc, cases = res.get("throughput", {}), res.get("scaling", {}), res.get("cases", {})
    fe, st = res.get("felupe", {}), res.get("stepping", {})
    fem_rows = sc.get("fem", {}).get("rows", [])
    split = max(fem_rows, key=lambda r: r["dofs"]) if fem_rows else {}
    big = max(fe.get("sizes", []), key=lambda r: r["dofs"]) if fe.get("sizes") else {}
    ind = cases.get("indentation", {})
    sti = st.get("indentation", {})
    # a lever of the load stepping counts against FEM with the same stepping
    lever = [v.get("efg_to_fem_time_same_loading", v["efg_to_fem_time"])
             for v in res.get("levers", {}).get("variants", {}).values()
             if v.get("status") == "finished"]
    # indentation work-precision: the EFG run closest to FEM at equal error
    ind_wp = res.get("precision", {}).get("indentation", {})
    eq = [e for e in (equal_error_ratios(ind_wp) if "rows" in ind_wp else [])
          if np.isfinite(e["ratio"])]
    best_eq = min(eq, key=lambda e: e["ratio"], default={})
    return {
        "fem_speedup_vs_felupe": big.get("speedup", nan),
        "fem_iteration_speedup_vs_felupe": big.get("iteration_speedup", nan),
        "fem_overhead_to_solve": split.get("fem_overhead_to_solve", nan),
        "efg_to_fem_time": ind.get("efg_to_fem_time", nan),
        # EFG/FEM if all but EFG's linear solves cost nothing: the floor the LU sets
        "efg_linear_to_fem_time": (ind["efg"]["time_split"]["linear"] / ind["fem"]["wall"]
                                   if "time_split" in ind.get("efg", {}) else nan),
        "efg_to_fem_time_best_lever": min(lever, default=nan),
        "efg_to_fem_time_at_equal_error": best_eq.get("ratio", nan),
        "efg_to_fem_equal_error": best_eq.get("error", nan),
        "adaptive_steps": sti.get("adaptive_steps", nan),
        "adaptive_error_vs_fine": sti.get("adaptive_error_vs_fine", nan),
        "material_points_per_s_elastic": thr.get("material_points_per_s_elastic", nan),
        "material_points_per_s_plastic": thr.get("material_points_per_s_plastic", nan),
        "efg_shape_points_per_s": thr.get("efg_shape_points_per_s", nan),
    }


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _check_request(out: Path, mode: str, parts: list[str] | None, update: bool) -> dict | None:
    """Validate --parts / --update before any work; returns the earlier bench.json of an
    update (None otherwise). Raises :class:`foamfe.case.CaseError` (the command line's
    exit 2), naming the option."""
    from foamfe.case import CaseError

    def bad(field: str, message: str, allowed: str) -> CaseError:
        return CaseError("<command line>", field, message, allowed)

    known = [name for name, _ in PARTS]
    if parts and not set(parts) <= set(known):
        raise bad("--parts", f"{','.join(parts)!r} names an unknown part",
                  f"a comma-separated subset of {', '.join(known)}")
    if not update:
        return None
    if not parts:
        raise bad("--update", "needs --parts", "the parts to re-run")
    base = out / "bench.json"
    earlier = "the --out directory of an earlier bench run"
    if not base.is_file():
        raise bad("--update", f"{str(base)!r} does not exist", earlier)
    try:
        res = json.loads(base.read_text())
        found = res.get("mode")
    except (ValueError, AttributeError):
        raise bad("--update", f"{str(base)!r} is not a bench.json", earlier) from None
    if found != mode:
        raise bad("--update", f"{str(base)!r} holds a {found} run",
                  "the same mode (--quick or not) as that run")
    return res


def main(quick: bool = False, out: Path | None = None, parts: list[str] | None = None,
         mode: str | None = None, update: bool = False) -> int:
    """Run the benchmark parts, write bench.json, BENCHMARKS.md and figures; exit 0.

    ``mode`` (quick | full | smoke) overrides ``quick``; ``parts`` selects parts by name.
    ``update`` (with ``parts``) starts from DIR/bench.json of an earlier run of the same
    mode and replaces only those parts; the report lists the updates and their commands.
    Raises CaseError (before any work) for unknown parts or an impossible update.
    """
    from .bench_report import write_figures, write_markdown

    out = Path(out or Path("results") / "bench")
    mode = mode or ("quick" if quick else "full")
    base = _check_request(out, mode, parts, update)
    out.mkdir(parents=True, exist_ok=True)
    quiet_logs()
    plan = PLANS[mode]
    command = (f"python -m compare bench{' --quick' if quick else ''} --out {out}"
               + (f" --parts {','.join(parts)}" if parts else "") + (" --update" if update else ""))
    machine = {"python": platform.python_version(), "cpus": __import__("os").cpu_count(),
               "loadavg_start": loadavg()}
    if update:
        res = base
        # each part is credited to the run that made it: earlier updates lose these parts
        earlier = [dict(up, parts=[q for q in up["parts"] if q not in parts])
                   for up in res.get("updates", [])]
        res["updates"] = [up for up in earlier if up["parts"]] + [
            {"command": command, "parts": parts, "machine": machine}]
    else:
        res = {"mode": mode, "command": command, "machine": machine, "part_seconds": {}}
    t_all = time.perf_counter()
    for name, fn in PARTS:
        if parts and name not in parts:
            continue
        log.info("bench: %s", name)
        t0 = time.perf_counter()
        try:
            res[name] = fn(plan)
        except Exception as err:  # a failing part is reported, the others still run
            log.exception("bench: part %s failed", name)
            res[name] = {"error": f"{type(err).__name__}: {err}"}
        res["part_seconds"][name] = time.perf_counter() - t0
        machine[f"loadavg_after_{name}"] = loadavg()  # of this run (or update)
    if not update:
        res["total_seconds"] = time.perf_counter() - t_all
    top = headline(res)  # first in bench.json; recomputed after an update
    res = {**top, **{k: v for k, v in res.items() if k not in top}}
    (out / "bench.json").write_text(json.dumps(_jsonable(res), indent=1))
    write_figures(res, out)
    write_markdown(res, out / "BENCHMARKS.md")
    log.info("bench: wrote %s (%.0f s)", out / "BENCHMARKS.md", time.perf_counter() - t_all)
    return 0

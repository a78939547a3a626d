"""BENCHMARKS.md and the figures of ``python -m compare bench`` from its result dict."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .bench_precision import equal_error_ratios, plot_study
from .markdown import cell, table
from .report import ASSEMBLY_PARTS

log = logging.getLogger(__name__)

PIECES = ("kinematics", "material", "contact", "constraints", "assembly", "gather", "linear")


def _f(x, spec: str = ".3g") -> str:
    """A cell of the bench's tables: three significant digits unless told."""
    return cell(x, spec)


def _table(header: list[str], rows: list[list]) -> list[str]:
    return table(header, rows, ".3g")


def write_figures(res: dict, out: Path) -> list[Path]:
    """scaling.png, split.png, wp_<problem>.png, felupe.png (those with data)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    sc = res.get("scaling", {})
    if sc and "error" not in sc:
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for method, part in sc.items():
            rows = part["rows"]
            x = [r["dofs"] for r in rows]
            for key, style in (("iteration", "o-"), ("linear", "s--"), ("assembly", "^:")):
                k = part["exponent"].get(key, float("nan"))
                ax.loglog(x, [r[key] for r in rows], style,
                          label=f"{method.upper()} {key} (~DOFs^{k:.2f})")
        ax.set_xlabel("DOFs")
        ax.set_ylabel("seconds per Newton iteration")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "scaling.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(6, 3.2))
        labels, left = [], None
        rows = [max(p["rows"], key=lambda r: r["dofs"]) for p in sc.values()]
        labels = [f"{r['method'].upper()} {r['dofs']} DOFs" for r in rows]
        left = np.zeros(len(rows))
        for piece in PIECES:
            v = np.array([r[piece] for r in rows])
            ax.barh(labels, v, left=left, label=piece)
            left += v
        ax.set_xscale("log") if left.max() / max(left.min(), 1e-12) > 20 else None
        ax.set_xlabel("seconds (one Newton iteration)")
        ax.legend(fontsize=7, ncol=4)
        fig.tight_layout()
        paths.append(out / "split.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)

    for name, study in res.get("precision", {}).items():
        if isinstance(study, dict) and "rows" in study:
            paths.append(out / f"wp_{name}.png")
            plot_study(study, paths[-1])

    fe = res.get("felupe", {})
    if fe.get("rows"):
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for r in fe["rows"]:
            ax.plot(r["displacement"], r["force"], "o-" if r["code"] == "foamfe" else "x--",
                    label=f"{r['code']} {r['linear_solver']} {r['dofs']} DOFs")
        ax.set_xlabel("platen displacement (mm)")
        ax.set_ylabel("reaction force (N, over 2π)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "felupe.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return paths


#: what "error" means in each work-precision table (compare/bench_precision.py)
PRECISION_ERRORS = {
    "lame": "Error: relative L2 norm of u against the linear Lamé solution, of the odd part "
            "in the load (u(p) - u(-p))/2 at p = 1e-4 MPa (no geometric-nonlinearity floor); "
            "the wall time is the +p run's. Newton tol 1e-10 and EBC tolerance 2e-11 mm "
            "(1e-7 of u_r) keep the solvers' own errors below the discretization's; EFG's "
            "iterations include the Uzawa updates that tolerance takes (at most 14 with the "
            "penalty raised where Uzawa is slow; up to 361 with the fixed 'auto' penalty, "
            "which was most of the coarse meshes' time).",
    "homogeneous": "Error: relative difference of the final force from the semi-analytic "
                   "uniaxial-stress force at the top face's actual displacement.",
}


def _case_time_split(cases: dict) -> list[str]:
    """§3's second table: where each whole run's time went (runs of bench.json files
    from before the split existed are left out)."""
    rows = []
    for name, c in cases.items():
        for m in ("fem", "efg"):
            sp = c[m].get("time_split")
            if not sp:
                continue
            asm = sum(sp[p] for p in ASSEMBLY_PARTS)
            rows.append([name, m.upper(), c[m]["wall"], sp["setup"], sp["material"], asm,
                         sp["boundary"], sp["linear"], sp["other"], c[m]["factorizations"],
                         (sp["material"] + asm) / sp["linear"]])
    if not rows:
        return []
    return ["Where the time of each run went (s; `assembly` is F at the points, the "
            "residual and the tangent with its free block; `rest` the stepping and "
            "commits):", ""] + _table(
        ["case", "method", "wall", "set-up", "material", "assembly", "contact and EBC",
         "linear", "rest", "factorizations", "(mat+asm)/lin"], rows)


def write_markdown(res: dict, path: Path) -> Path:
    """The benchmark report as Markdown tables (numbers as measured in this run)."""
    L = [f"# Benchmarks ({res['mode']})", "",
         f"Produced by `{res['command']}` in {res.get('total_seconds', 0):.0f} s on "
         f"{res['machine']['cpus']} cores, Python {res['machine']['python']}. The machine was "
         f"shared: load average at start {res['machine']['loadavg_start']} "
         "(1, 5, 15 min), and after each part as listed in bench.json. Wall-clock "
         "timings: compare ratios within this run, not absolute numbers across runs.", ""]
    for up in res.get("updates", []):
        L += [f"Part(s) {', '.join(up['parts'])} run later by `{up['command']}` (load "
              f"average at its start {up['machine']['loadavg_start']}); their sections "
              "replace (or add to) those of the first run.", ""]
    L += ["## Headline numbers", ""]
    keys = ["fem_speedup_vs_felupe", "fem_iteration_speedup_vs_felupe", "fem_overhead_to_solve",
            "efg_to_fem_time", "efg_linear_to_fem_time", "efg_to_fem_time_best_lever",
            "efg_to_fem_time_at_equal_error",
            "efg_to_fem_equal_error", "adaptive_steps", "adaptive_error_vs_fine",
            "material_points_per_s_elastic", "material_points_per_s_plastic",
            "efg_shape_points_per_s"]
    L += _table(["key", "value"], [[k, res.get(k)] for k in keys])

    thr = res.get("throughput", {})
    if "material_points" in thr:
        L += ["## 1. Throughput", "",
              f"Material update with consistent tangent, {thr['material_points']} points "
              "(goals 1e6 elastic, 2e5 plastic points/s); EFG shape-function set-up "
              f"(supports, neighbour search, MLS at volume and boundary points and, for "
              f"output, at the nodes, checks; best of 5; "
              f"{thr['efg_shape'].get('dofs')} DOFs, {thr['efg_shape'].get('points')} points; "
              "goal 2e5 points/s; the last row adds the variationally consistent test "
              "gradients, the cases' default integration).", ""]
        L += _table(["quantity", "points/s"],
                    [["material, all elastic", thr["material_points_per_s_elastic"]],
                     ["material, all plastic", thr["material_points_per_s_plastic"]],
                     ["EFG set-up (wall)", thr["efg_shape_points_per_s"]],
                     ["EFG set-up (CPU)", thr["efg_shape"]["points"] / thr["efg_shape"]["cpu_seconds"]],
                     ["EFG set-up with the VCI test gradients (the case default; wall)",
                      thr["efg_shape"].get("vci_points_per_second", float("nan"))]])

    sc = res.get("scaling", {})
    if sc and "error" not in sc:
        repeats = {r.get("repeat") for part in sc.values() for r in part["rows"]}
        best = f"best of {repeats.pop()}" if len(repeats) == 1 and None not in repeats \
            else "best of several runs"
        L += ["## 2. One Newton iteration: where the time goes", "",
              "Uniaxial case (cylinder R 25, H 50, top plate) compressed homogeneously to 3 % "
              f"(every point plastic, the plate in contact); each piece timed alone, {best}. "
              "`linear` is the numeric factorization + solve of the free block (pardiso's "
              "symbolic analysis, done once per pattern, is `first solve`). "
              "fem_overhead_to_solve = (material + assembly) / linear.", ""]
        rows = []
        for method, part in sc.items():
            for r in part["rows"]:
                rows.append([method.upper(), r["dofs"], r["nnz"]] + [r[p] for p in PIECES]
                            + [r["linear_first"], r["iteration"], r["fem_overhead_to_solve"],
                               r["setup"]])
        L += _table(["method", "DOFs", "nnz"] + list(PIECES) +
                    ["first solve", "iteration", "(mat+asm)/lin", "set-up s"], rows)
        L += ["Fitted exponent k of time ~ DOFs^k:", ""]
        L += _table(["method", "iteration", "material", "assembly", "linear"],
                    [[m.upper()] + [p["exponent"].get(k) for k in
                                    ("iteration", "material", "assembly", "linear")]
                     for m, p in sc.items()])
        L += ["![scaling](scaling.png) ![split](split.png)", ""]

    cases = res.get("cases", {})
    if cases and "error" not in cases:
        L += ["## 3. EFG/FEM wall time per presentation case", "",
              "Whole runs in memory (set-up + solve, no field output), the case's own "
              "adaptive stepping; overrides as listed.", ""]
        rows = []
        for name, c in cases.items():
            rows.append([name, " ".join(c["overrides"]) or "(defaults)", c["fem"]["dofs"],
                         f"{c['fem']['status']} ({c['fem']['steps']} st, {c['fem']['iterations']} it)",
                         c["fem"]["wall"],
                         f"{c['efg']['status']} ({c['efg']['steps']} st, {c['efg']['iterations']} it)",
                         c["efg"]["wall"], c["efg_to_fem_time"], c["force_difference"]])
        L += _table(["case", "overrides", "DOFs", "FEM", "FEM s", "EFG", "EFG s", "EFG/FEM",
                     "final force diff"], rows)
        stopped = [(n, m, c[m]["reason"]) for n, c in cases.items() for m in ("fem", "efg")
                   if c[m]["status"] != "finished"]
        for n, m, why in stopped:
            L += [f"- **{n} {m.upper()} stopped**: {why}"]
        L += [""] if stopped else []
        L += _case_time_split(cases)

    prec = res.get("precision", {})
    if prec:
        L += ["## 4. Work–precision", ""]
        for name, st in prec.items():
            if "rows" not in st:
                L += [f"- {name}: failed: {st.get('error')}", ""]
                continue
            ref = st.get("reference")
            L += [f"### {st['case']}", ""]
            if name in PRECISION_ERRORS:
                L += [PRECISION_ERRORS[name], ""]
            if ref:
                L += [f"Reference: FEM with {' '.join(ref['overrides'])} ({ref['dofs']} DOFs, "
                      f"{ref['status']}, final force {_f(ref['final_force'], '.6g')} N) — the "
                      "finest FEM run afforded here, not an exact solution.", ""]
                if ref.get("fallback"):
                    fb = ref["fallback"]
                    L += [f"The reference run stopped ({ref['status']}), so the errors are "
                          f"against the finest finished FEM run of the table instead "
                          f"({' '.join(fb['mesh'])}, {fb['dofs']} DOFs, "
                          f"{_f(fb['final_force'], '.6g')} N); its own error is 0 by "
                          "construction.", ""]
            L += _table(["variant", "mesh", "DOFs", "status", "error", "wall s", "iterations"],
                        [[r["variant"], " ".join(r["mesh"]), r.get("dofs"), r["status"],
                          r["error"], r["wall"], r.get("iterations")] for r in st["rows"]])
            stopped = [r for r in st["rows"] if r["status"] != "finished"]
            for r in stopped:
                L += [f"- **{r['variant']}, {' '.join(r['mesh'])} {r['status']}**: "
                      f"{r.get('reason')}"]
            L += [""] if stopped else []
            L += [f"![work-precision](wp_{name}.png)", ""]
            eq = [e for e in equal_error_ratios(st) if np.isfinite(e["ratio"])]
            if eq:
                L += ["EFG against FEM at equal error (FEM's time interpolated log-log "
                      "between its runs that bracket the EFG error; EFG errors outside "
                      "FEM's range are left out): ratio < 1 means EFG is faster there.", ""]
                L += _table(["variant", "mesh", "error", "EFG s", "FEM s at that error",
                             "EFG/FEM"],
                            [[e["variant"], " ".join(e["mesh"]), e["error"], e["wall"],
                              e["fem_wall"], e["ratio"]] for e in eq])

    fe = res.get("felupe", {})
    if fe.get("rows"):
        p = fe["problem"]
        L += ["## 5. Peer comparison with FElupe", "",
              f"Neo-Hookean cylinder R {p['radius']}, H {p['height']} (mu {p['mu']}, K "
              f"{p['bulk']} MPa), clamped bottom, top platen clamped and moved {p['move']} mm in "
              f"{p['increments']} increments, axis u_r = 0; same TRI6 mesh, same 7-point rule, "
              f"relative tolerance {fe['tol']:g} in both. FElupe used as a black box. Our side "
              "runs with adaptive stepping allowed (it lands on the same five curve points; "
              "the steps column shows whether it needed cutbacks).", ""]
        L += _table(["code", "linear solver", "DOFs", "steps", "iterations", "set-up s",
                     "solve s", "total s", "s / iteration", "final force N"],
                    [[r["code"], r["linear_solver"], r["dofs"], r["steps"], r["iterations"],
                      r["setup"], r["solve"], r["total"], r["per_iteration"], r["force"][-1]]
                     for r in fe["rows"]])
        L += _table(["DOFs", "ours (fastest)", "FElupe (fastest)", "total speed-up",
                     "per-iteration speed-up (same solver)", "solve-phase speed-up", "max force-curve diff"],
                    [[s["dofs"], s["ours"], s["felupe"], s["speedup"], s["iteration_speedup"],
                      s["solve_speedup"], s["force_difference"]] for s in fe["sizes"]])
        for f in fe.get("failures", []):
            L += [f"- **{f['code']} ({f['linear_solver']}, ~{f['dofs']} DOFs) did not finish**: "
                  f"{f['reason']}"]
        if fe.get("failures"):
            L += [""]
        pt = fe.get("patch_test")
        if pt:
            L += ["Homogeneous patch test (frictionless platens, 0.01 mm, relative error of "
                  "the reaction against the exact uniaxial-stress force "
                  f"{_f(pt['exact'], '.10g')} N): ours TRI6 {_f(pt['foamfe_tri6'], '.1e')}, "
                  f"FElupe TRI6 {_f(pt['felupe_tri6'], '.1e')}, FElupe TRI3 "
                  f"{_f(pt['felupe_tri3'], '.1e')}. FElupe's axisymmetric quadratic triangle "
                  "does not reproduce the homogeneous state here (its TRI3 and its "
                  "plane-strain TRI6 do), which accounts for the force-curve difference above.",
                  "", "![felupe](felupe.png)", ""]

    st = res.get("stepping", {})
    if st and "error" not in st:
        L += ["## 6. Load stepping: adaptive against fixed fine steps (FEM)", ""]
        L += _table(["case", "overrides", "adaptive steps", "iterations", "wall s", "fixed steps",
                     "iterations", "wall s", "force diff", "at t"],
                    [[n, " ".join(s["overrides"]) or "(defaults)", s["adaptive_steps"],
                      s["adaptive_iterations"], s["adaptive_wall"], s["fine_steps"],
                      s["fine_iterations"], s["fine_wall"], s["adaptive_error_vs_fine"],
                      s["compared_at_t"]]
                     for n, s in st.items()])
        for n, s in st.items():
            for which in ("adaptive", "fine"):
                if s[f"{which}_status"] != "finished":
                    L += [f"- **{n} {which} run stopped**: {s[f'{which}_reason']}"]
        L += [""]
    lv = res.get("levers", {})
    if lv.get("variants"):
        fem = lv["fem"]
        L += ["## 7. EFG cost levers at the FEM's DOFs", "",
              f"Case {lv['case']} ({' '.join(lv['overrides']) or 'defaults'}), {fem['dofs']} "
              f"DOFs; FEM {fem['status']}: {fem['steps']} steps, {fem['iterations']} "
              f"iterations, {_f(fem['wall'])} s, final force {_f(fem['final_force'], '.6g')} N. "
              "Neighbours: mean entries with N != 0 per volume point; row: the padded "
              "width of a cell's row; nnz/DOF: non-zeros per row of the tangent "
              "(FEM: about 22 on TRI6).", ""]
        rows = []
        for label, v in lv["variants"].items():
            if v.get("status") == "rejected":
                rows.append([label, "rejected"] + [""] * 11)
                continue
            sp = v.get("time_split", {})  # (not in a bench.json from before the split)
            rows.append([label, v["status"], v["mean_neighbours"], v["row_width"],
                         v["nnz_per_dof"], v["steps"], v["iterations"],
                         v.get("factorizations", "–"), v["wall"], sp.get("linear", "–"),
                         v["efg_to_fem_time"], _f(v["final_force"], ".5g"),
                         _f(v["force_difference"], "+.2%")])
        L += _table(["EFG variant", "status", "neighbours", "row", "nnz/DOF", "steps",
                     "iterations", "factorizations", "wall s", "linear s", "EFG/FEM",
                     "final force N", "vs FEM"], rows)
        for label, v in lv["variants"].items():
            same = v.get("fem_same_loading")
            if same:
                L += [f"- **{label}** changes the load stepping, so FEM ran with it too: "
                      f"{same['status']}, {same['steps']} steps, {same['iterations']} "
                      f"iterations, {_f(same['wall'])} s, final force "
                      f"{_f(same['final_force'], '.5g')} N; EFG/FEM at the same stepping "
                      f"{_f(v['efg_to_fem_time_same_loading'])}, EFG {v['steps']} steps "
                      f"against FEM's {same['steps']}."]
        failed = [f"- **{k}**: {v['reason']}" for k, v in lv["variants"].items()
                  if v.get("status") != "finished"]
        L += failed + [""] if failed else []
    errors = [(k, v["error"]) for k, v in res.items() if isinstance(v, dict) and "error" in v
              and isinstance(v["error"], str)]
    if errors:
        L += ["## Parts that failed", ""] + [f"- {k}: {e}" for k, e in errors] + [""]
    path.write_text("\n".join(L) + "\n", encoding="utf-8")
    return path

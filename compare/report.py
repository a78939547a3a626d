"""The run report: ``DIR/report.md`` and ``DIR/report.html`` with the same content.

The report is built once as a list of blocks (heading, paragraph, table, image) and
rendered twice, to Markdown and to a self-contained HTML page (inline CSS, images by
relative links ``figures/*.png``, so the directory can be moved or zipped as a whole).
"""

from __future__ import annotations

import html
import json
import logging
import platform
from pathlib import Path

from compare.markdown import cell
from foamfe.compat import tomllib

log = logging.getLogger(__name__)

FIGURES = [("curve.png", "Load–displacement curves (lower panel: difference)"),
           ("deformed.png", "Deformed shapes coloured by q"),
           ("deformed_p.png", "Deformed shapes coloured by p"),
           ("deformed_eps_v_p.png", "Deformed shapes coloured by the volumetric plastic strain"),
           ("deformed_rho_rel.png", "Deformed shapes coloured by the relative density"),
           ("deformed_ellipticity.png", "Deformed shapes coloured by the ellipticity "
            "indicator of the tangent (≤ 0, red: lost; there the model localizes and the "
            "answer depends on the mesh)"),
           ("revolved.png", "Final deformed bodies revolved about the axis (270°)"),
           ("contact_pressure.png", "Along the contact boundary at the final state")]


#: the parts of run.json's time_split that assemble: F at the points, residual, tangent
ASSEMBLY_PARTS = ("kinematics", "residual", "tangent")
#: run.json's time_split, grouped for the report: (label, parts)
TIME_GROUPS = [("set-up (s)", ("setup",)), ("material update (s)", ("material",)),
               ("assembly: F, residual, tangent (s)", ASSEMBLY_PARTS),
               ("contact and boundary terms (s)", ("boundary",)),
               ("linear solves (s)", ("linear",)), ("writing results (s)", ("output",)),
               ("the rest (s)", ("other",))]


def _time_rows(runs: list[dict]) -> list[list[str]]:
    """Rows of the cost table: factorizations and where the wall time went, each part
    with its share (runs without a time split, from before it existed, get dashes)."""
    rows = [["factorizations"] + [fmt(r.get("factorizations")) for r in runs]]
    for label, parts in TIME_GROUPS:
        cells = []
        for r in runs:
            split, wall = r.get("time_split"), r.get("wall_time")
            if not split or not wall:
                cells.append("–")
                continue
            x = sum(split.get(p, 0.0) for p in parts)
            cells.append(f"{x:.3g} ({100 * x / wall:.0f} %)")
        rows.append([label] + cells)
    return rows


def software_versions() -> dict[str, str]:
    """Versions of python, numpy, scipy, scikit-fem, meshio, matplotlib, numba,
    pypardiso and foamfe (with its git commit when it runs from a checkout)."""
    import importlib.metadata
    import subprocess

    out = {"python": platform.python_version()}
    for label in ("numpy", "scipy", "scikit-fem", "meshio", "matplotlib", "numba",
                  "pypardiso", "foamfe"):
        try:
            out[label] = importlib.metadata.version(label)
        except importlib.metadata.PackageNotFoundError:  # optional ones are reported
            out[label] = "not installed"
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        if commit.returncode == 0 and commit.stdout.strip():
            out["foamfe"] += f" (commit {commit.stdout.strip()})"
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def fmt(v, digits: int = 4) -> str:
    """A compact string for a table cell (numbers to ``digits`` significant digits)."""
    return cell(v, f".{digits}g")


def pct(v) -> str:
    """A fraction as a percentage, or "–"."""
    return "–" if v is None else f"{100.0 * v:.3g} %"


def flatten_case(data: dict, prefix: str = "") -> list[tuple[str, str]]:
    """(section.key, value) rows of a parsed case.toml; arrays of tables get an index."""
    rows = []
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += flatten_case(v, key + ".")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, item in enumerate(v):
                rows += flatten_case(item, f"{key}.{i}.")
        else:
            rows.append((key, fmt(v, 6)))
    return rows


def regularization(case_data: dict) -> list[str]:
    """What in a parsed case.toml departs from the rate-independent quasi-static model:
    Duvaut-Lions viscoplasticity and pseudo-viscous stabilization, one phrase each."""
    out = []
    eta = case_data.get("material", {}).get("relaxation_time", 0.0)
    zeta = case_data.get("solver", {}).get("stabilization", 0.0)
    if eta:
        out.append(f"Duvaut–Lions viscoplasticity, relaxation time η = {fmt(eta)} "
                   "(material.relaxation_time)")
    if zeta:
        out.append(f"pseudo-viscous stabilization ζ = {fmt(zeta)} (solver.stabilization)")
    return out


# ---------------------------------------------------------------- content

def report_blocks(out: Path, metrics: dict, case_data: dict | None) -> list[tuple]:
    """The report as blocks: ("h", level, text), ("p", text), ("table", header, rows),
    ("img", file, caption)."""
    out = Path(out)
    name = metrics.get("case", out.name)
    b: list[tuple] = [("h", 1, f"Run report: {name}")]
    desc = (case_data or {}).get("case", {}).get("description", "")
    if desc:
        b.append(("p", desc))
    regularized = regularization(case_data or {})
    if regularized:
        b.append(("p", "**Regularized model**: " + "; ".join(regularized) + ". This changes "
                       "the answer; measure its bias by lowering the value (README)."))
    methods = metrics.get("methods", {})
    if not methods:
        b.append(("p", "No results of any method were found in this directory."))
    stopped = metrics.get("stopped_early", [])
    for m in stopped:
        mm = methods[m]
        reached = ("no step converged" if mm.get("t_final") is None
                   else f"last converged t = {fmt(mm.get('t_final'))}")
        b.append(("p", f"**{m.upper()} stopped early**: status {mm['status']}"
                       f" ({mm.get('reason') or 'no reason given'}), {reached}. Its "
                       "results and every comparison below cover only the range it "
                       "reached."))
    if len(methods) == 1:
        b.append(("p", f"Only {next(iter(methods)).upper()} is present: no FEM–EFG "
                       "differences."))

    b.append(("h", 2, "Cost and load"))
    keys = [("status", "status"), ("reason", "reason"), ("dofs", "DOFs"),
            ("cells", "cells"), ("points", "volume points"),
            ("lost_ellipticity_points", "points that lost ellipticity (last state)"),
            ("steps", "steps"),
            ("newton_iterations", "Newton iterations"), ("wall_time", "wall time (s)"),
            ("t_final", "last t"), ("final_displacement", "final displacement (mm)"),
            ("final_force", "final force (N)"), ("peak_force", "peak force (N)"),
            ("peak_displacement", "at displacement (mm)"), ("snapshots", "field snapshots")]
    order = list(methods)
    rows = [[label] + [fmt(methods[m].get(k)) for m in order] for k, label in keys]
    rows += _time_rows([methods[m] for m in order])
    extra = [("krylov_solves", "Krylov solves"), ("krylov_iterations", "Krylov iterations"),
             ("viscous_max", "viscous / internal force, max"),
             ("viscous_work_fraction", "viscous work / external work")]
    rows += [[label] + [fmt(methods[m].get(k)) for m in order] for k, label in extra
             if any(methods[m].get(k) for m in order)]
    rows += [[label] + [fmt(methods[m].get(k)) for m in order]
             for k, label in (("linear_solver", "linear solver"), ("kernels", "kernels"))]
    b.append(("table", ["quantity"] + [m.upper() for m in order], rows))
    compiled = [m.upper() for m in order if methods[m].get("kernels_compiled")]
    if compiled:
        b.append(("p", f"{' and '.join(compiled)} compiled numba kernels in this run (the "
                       "first run after an install, or after a kernel's source changed): "
                       "their times include the compilation, mostly in set-up and "
                       "output. Run again for the solver's own times."))

    cmp = metrics.get("comparison")
    if cmp:
        b.append(("h", 2, "EFG against FEM"))
        rows = []
        c = cmp.get("curve")
        if c:
            rows.append(["force difference, max / FEM peak", pct(c["max"])])
            rows.append(["force difference, RMS / FEM peak", pct(c["rms"])])
            rows.append(["compared displacement range (mm)", fmt(c["range"])])
        else:
            rows.append(["force difference", "– (no common displacement range)"])
        labels = [("peak_force", "peak force"), ("final_force", "final force")]
        end = cmp.get("force_at_common_end")
        if end:  # the runs ended apart: peaks up to, and forces at, the shorter one's end
            labels[0] = ("peak_force", f"peak force up to {fmt(end['displacement'])} mm")
            labels.append(("force_at_common_end",
                           f"force at {fmt(end['displacement'])} mm (both reached)"))
        for key, label in labels:
            f = cmp.get(key)
            if f:
                rel = f.get("relative")
                note = "" if f.get("same_displacement", True) else \
                    " (not at the same displacement: not compared)"
                rows.append([f"{label}: FEM / EFG (N)", f"{fmt(f['fem'])} / {fmt(f['efg'])}"])
                rows.append([f"{label}: (EFG − FEM) / FEM", pct(rel) + note])
        b.append(("table", ["curve metric", "value"], rows))
        fields = cmp.get("fields")
        if fields:
            b.append(("p", f"Nodal fields at t = {fmt(fields['t'])} (the last snapshot both "
                           "methods wrote), on the shared nodes. Relative L2 = "
                           "√(Σ w_I |EFG − FEM|² / Σ w_I |FEM|²) with lumped nodal "
                           "volumes w_I; max = largest nodal |EFG − FEM|."))
            frows = [[n, fmt(v["max"]), pct(v["rel_l2"]), fmt(v["ref_max"])]
                     for n, v in fields.items() if n != "t"]
            b.append(("table", ["field", "max |EFG − FEM|", "relative L2", "max |FEM|"],
                      frows))
        else:
            b.append(("p", "No common field snapshot after t = 0: fields not compared."))

    an = metrics.get("analytic")
    if an:
        b.append(("h", 2, "Against the semi-analytic solution"))
        b.append(("p", "Homogeneous uniaxial stress (frictionless plates on a cylinder): "
                       "F = τ_zz π R₀² / λ_z from the scalar uniaxial solution of the "
                       "material model."))
        b.append(("table", ["method", "max |F − F_a| / peak", "RMS / peak", "range (mm)"],
                  [[m.upper(), pct(v["max"]), pct(v["rms"]), fmt(v["range"])]
                   for m, v in an.items() if v]))

    b.append(("h", 2, "Figures"))
    figs = [(f, cap) for f, cap in FIGURES if (out / "figures" / f).exists()]
    if not figs:
        b.append(("p", "No figures were produced."))
    for f, cap in figs:
        b.append(("img", f"figures/{f}", cap))

    if case_data:
        b.append(("h", 2, "Case parameters (case.toml as run)"))
        b.append(("table", ["key", "value"],
                  [[k, v] for k, v in flatten_case(case_data) if k != "case.description"]))
    b.append(("h", 2, "Software"))
    b.append(("table", ["package", "version"], [[k, v] for k, v in software_versions().items()]))
    return b


# ---------------------------------------------------------------- renderers

def _md_cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: list[tuple]) -> str:
    """Markdown text of the blocks."""
    lines: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h":
            lines += ["#" * blk[1] + " " + blk[2], ""]
        elif kind == "p":
            lines += [blk[1], ""]
        elif kind == "table":
            header, rows = blk[1], blk[2]
            lines.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            lines.append("|" + "|".join("---" for _ in header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
            lines.append("")
        elif kind == "img":
            lines += [f"![{blk[2]}]({blk[1]})", "", f"*{blk[2]}*", ""]
    return "\n".join(lines).rstrip() + "\n"


_CSS = """body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;
color:#222;line-height:1.45}table{border-collapse:collapse;margin:.6rem 0 1.2rem}
th,td{border:1px solid #ccc;padding:.25rem .6rem;text-align:left;font-size:.9rem}
th{background:#f0f0f0}figure{margin:1rem 0}img{max-width:100%}
figcaption{font-style:italic;color:#555;font-size:.9rem}"""


def _inline(text: str) -> str:
    """Escape, then turn **bold** into <strong> (the only inline markup used)."""
    parts = html.escape(text).split("**")
    return "".join(f"<strong>{p}</strong>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks: list[tuple], title: str) -> str:
    """A self-contained HTML page of the blocks (inline CSS, relative image links)."""
    body: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h":
            body.append(f"<h{blk[1]}>{html.escape(blk[2])}</h{blk[1]}>")
        elif kind == "p":
            body.append(f"<p>{_inline(blk[1])}</p>")
        elif kind == "table":
            head = "".join(f"<th>{html.escape(str(h))}</th>" for h in blk[1])
            rows = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r)
                           + "</tr>" for r in blk[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            src, cap = html.escape(blk[1], quote=True), html.escape(blk[2])
            body.append(f'<figure><img src="{src}" alt="{cap}"><figcaption>{cap}'
                        "</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_report(out: Path, metrics: dict | None = None, runs=None, case=None) -> list[Path]:
    """Write ``out/report.md`` and ``out/report.html``; returns both paths.

    ``metrics`` defaults to ``out/metrics.json`` (computed if absent).
    """
    from compare.metrics import compute_metrics

    out = Path(out)
    if metrics is None:
        mp = out / "metrics.json"
        metrics = json.loads(mp.read_text()) if mp.exists() else compute_metrics(out, runs,
                                                                                 case)
    case_path = out / "case.toml"
    case_data = None
    if case_path.exists():
        try:
            case_data = tomllib.loads(case_path.read_text())
        except tomllib.TOMLDecodeError as e:
            log.warning("%s: unreadable (%s); report without case parameters", case_path, e)
    blocks = report_blocks(out, metrics, case_data)
    md, page = out / "report.md", out / "report.html"
    md.write_text(render_markdown(blocks))
    page.write_text(render_html(blocks, f"Run report: {metrics.get('case', out.name)}"))
    log.info("wrote %s and %s", md, page)
    return [md, page]

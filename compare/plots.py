"""Comparison figures of a run directory (INTERFACE.md "Results layout").

:func:`plot_run` is called at the end of every ``python -m compare run`` and by
``python -m compare plot DIR``. It writes, in ``DIR/figures/``:

- ``curve.png``: load-displacement curves of the methods present (and the
  semi-analytic curve of homogeneous uniaxial cases), the EFG-FEM difference below;
- ``deformed.png`` (q) and ``deformed_p.png``, ``deformed_eps_v_p.png``,
  ``deformed_rho_rel.png``, ``deformed_ellipticity.png``: deformed shapes at three
  stages, methods in rows, each TRI6 drawn as four TRI3, the obstacles in place, one
  colour scale per stage (the ellipticity indicator: a fixed one, red where ≤ 0);
- ``revolved.png``: the final deformed bodies revolved over 270 degrees (pyvista;
  skipped with a warning if it cannot render);
- ``contact_pressure.png`` for cases with obstacles;

then ``DIR/metrics.json`` and ``DIR/report.md`` / ``DIR/report.html``.
matplotlib and pyvista are imported inside the functions.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from compare.metrics import (FIELDS, MethodRun, Snapshot, analytic_force, curve_difference,
                             load_run_case, load_runs, split_tri6, uniaxial_setup)

log = logging.getLogger(__name__)
_UNDRAWN: set[str] = set()  # obstacle kinds already warned about (once per process)

#: label and unit of each plotted field
FIELD_LABELS = {"q": ("von Mises stress q", "MPa"), "p": ("pressure p", "MPa"),
                "eps_v_p": ("volumetric plastic strain $\\varepsilon_v^p$", "–"),
                "rho_rel": ("relative density $\\rho^*$", "–"),
                "ellipticity": ("ellipticity indicator e (≤ 0: lost)", "–")}
#: file name of the deformed-shape figure of each field
DEFORMED_FILES = {"q": "deformed.png", "p": "deformed_p.png",
                  "eps_v_p": "deformed_eps_v_p.png", "rho_rel": "deformed_rho_rel.png",
                  "ellipticity": "deformed_ellipticity.png"}
#: fields drawn on the deformed shapes: those compared between the methods, and the
#: ellipticity indicator (where the model localizes)
PLOT_FIELDS = FIELDS + ("ellipticity",)
#: colour map and fixed range of a field (default: viridis over the column's values);
#: the indicator's sign matters, so it gets a diverging map centred on 0
FIELD_COLORS = {"ellipticity": ("RdBu", (-1.0, 1.0))}
OBSTACLE_STYLE = dict(facecolor="0.72", edgecolor="0.25", linewidth=1.0, zorder=5)
OBSTACLE_LINE = dict(color="0.25", linewidth=2.5, zorder=5)  # profiles drawn as lines


#: relative spread below which a field is drawn as uniform (:func:`color_range`)
UNIFORM = 1e-4


def tick_format(lo: float, hi: float, nticks: int = 3) -> str:
    """A printf format with the significant digits that tell ``nticks`` ticks over
    [lo, hi] apart (at least 3, at most 8), so that close ticks never print alike."""
    step = abs(hi - lo) / max(nticks - 1, 1)
    big = max(abs(lo), abs(hi))
    if step == 0.0 or big == 0.0:
        return "%.3g"
    return f"%.{int(np.clip(np.ceil(np.log10(big / step)) + 1, 3, 8))}g"


def color_range(values) -> tuple[float, float]:
    """(lo, hi) of the values for a colour or axis scale.

    A field that is uniform up to the methods' own errors (spread <= 1e-4 of its
    magnitude: EFG's integration error on a homogeneous state is ~1e-5) gets
    c +- 5 % |c| (0..1 if it is zero), so that such noise never shows as structure.
    """
    lo = min(float(np.min(v)) for v in values)
    hi = max(float(np.max(v)) for v in values)
    scale = max(abs(lo), abs(hi))
    if hi - lo <= UNIFORM * scale or scale == 0.0:
        c = 0.5 * (lo + hi)
        return (c - 0.05 * abs(c), c + 0.05 * abs(c)) if c != 0.0 else (0.0, 1.0)
    return lo, hi


def method_label(run: MethodRun) -> str:
    """"FEM (TRI6)" / "EFG", with the status if the run did not finish."""
    from compare.plotting import STYLE

    label = STYLE[run.method]["label"]
    return label if run.finished else f"{label} — {run.status}"


# ---------------------------------------------------------------- load curve

def plot_curve(out: Path, runs: dict[str, MethodRun], case=None) -> Path | None:
    """``figures/curve.png``: force against displacement, the difference below.

    The lower panel shows (F_EFG - F_FEM) / max|F_FEM| on the common displacements
    (:func:`compare.metrics.curve_difference`); with one method only and a
    semi-analytic curve it shows that method against the semi-analytic one.
    """
    from compare.plotting import STYLE, new_figure, note, save

    have = {m: r for m, r in runs.items() if r.has_curve}
    if not have:
        log.warning("%s: no converged step of any method; no curve figure", out)
        return None
    d_max = max(float(r.curve["displacement"].max()) for r in have.values())
    d_min = min(0.0, min(float(r.curve["displacement"].min()) for r in have.values()))
    analytic = None
    if case is not None and uniaxial_setup(case) is not None:
        d_a = np.linspace(d_min, d_max, 80)
        try:
            analytic = (d_a, analytic_force(case, d_a))
        except Exception as e:
            log.warning("semi-analytic curve failed: %s", e)

    diff, diff_label = None, ""
    if "fem" in have and "efg" in have:
        cf, ce = have["fem"].curve, have["efg"].curve
        diff = curve_difference(cf["displacement"], cf["force"], ce["displacement"], ce["force"])
        diff_label = "EFG − FEM"
    elif analytic is not None:
        m, r = next(iter(have.items()))
        d = r.curve["displacement"]
        diff = curve_difference(d, analytic_force(case, d), d, r.curve["force"])
        diff_label = f"{m.upper()} − semi-analytic"

    if diff is not None:
        fig, (ax, axd) = new_figure(nrows=2, width=5.6, height=2.4, sharex=True,
                                    gridspec_kw=dict(height_ratios=[2.2, 1.0]))
    else:  # nothing to compare: one panel
        fig, ax = new_figure(width=5.6, height=4.0)
        axd = None
    for m, r in have.items():
        c = r.curve
        style = dict(STYLE[m], label=method_label(r))
        marks = dict(marker="o", markersize=2.5) if len(c["force"]) <= 60 else {}
        ax.plot(c["displacement"], c["force"], **marks, **style)
    for m, r in runs.items():
        if m not in have:
            ax.plot([], [], **dict(STYLE[m], label=f"{method_label(r)} (no converged step)"))
    if analytic is not None:
        ax.plot(*analytic, **STYLE["analytic"])
    ax.set_ylabel("force on the obstacle (N, total over 2π)")
    name = case.case.name if case is not None else Path(out).name
    ax.set_title(f"{name}: load–displacement")
    ax.legend(loc="best")
    if diff is not None:
        axd.plot(diff["displacement"], 100.0 * diff["difference"], color="0.2")
        axd.axhline(0.0, color="0.6", linewidth=0.8)
        axd.set_ylabel("difference (% of peak)", fontsize=8.5)
        axd.set_title(f"{diff_label}: max {100 * diff['max']:.2g} %, "
                      f"RMS {100 * diff['rms']:.2g} % of the peak force", fontsize=8.5)
    f_min = min(float(r.curve["force"].min()) for r in have.values())
    ax.set_ylim(bottom=min(0.0, f_min))
    ax.set_xlim(left=d_min)
    (axd if axd is not None else ax).set_xlabel(
        "displacement of the obstacle along its motion (mm)")
    if case is not None and case.material.model == "crushable_foam" \
            and case.material.hardening.kind == "analytic":
        from compare.plotting import ILLUSTRATIVE

        note(fig, ILLUSTRATIVE)
    return save(fig, Path(out) / "figures" / "curve.png")


# ---------------------------------------------------------------- obstacles

def _obstacle_patches(o, t: float, box: tuple[float, float, float, float]):
    """Matplotlib artists of the case obstacle ``o`` at time t inside box (x0, x1, z0, z1).

    Plates are bands on their far side, spheres half discs (R >= 0), punches their
    profile, polylines their line; any other kind the line of its contact profile
    (:func:`foamfe.contact.primitives.outline`).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon, Wedge

    x0, x1, z0, z1 = box
    span = max(x1 - x0, z1 - z0)
    off = np.asarray(o.displacement, dtype=float) * t
    if o.kind == "plate":
        p = np.asarray(o.point, dtype=float) + off
        n = np.asarray(o.normal, dtype=float) / np.hypot(*o.normal)
        d = np.array([n[1], -n[0]])
        L, th = 2.0 * span, 0.04 * span
        a, b = p - L * d, p + L * d
        return [Polygon([a, b, b - th * n, a - th * n], closed=True, **OBSTACLE_STYLE)]
    if o.kind == "sphere":
        c = np.asarray(o.center, dtype=float) + off
        return [Wedge(c, o.radius, -90.0, 90.0, **OBSTACLE_STYLE)]
    if o.kind == "punch":
        a, f = o.radius, o.fillet or 0.0
        zt = o.tip[1] + off[1]
        top = zt + max(0.15 * span, 2.0 * f)
        ang = np.linspace(-np.pi / 2, 0.0, 12)
        arc = np.column_stack([a - f + f * np.cos(ang), zt + f + f * np.sin(ang)])
        pts = np.vstack([[0.0, zt], arc, [a, top], [0.0, top]])
        return [Polygon(pts, closed=True, **OBSTACLE_STYLE)]
    if o.kind == "polyline":
        p = np.asarray(o.points, dtype=float) + off
        return [Line2D(p[:, 0], p[:, 1], **OBSTACLE_LINE)]
    from foamfe.contact.primitives import outline
    from foamfe.contact.term import make_obstacle

    try:  # any other kind: its contact profile as a line
        pieces = make_obstacle(o).pieces
    except (AttributeError, TypeError, ValueError):
        pieces = None
    if not pieces:
        if o.kind not in _UNDRAWN:  # once per kind, not once per figure
            _UNDRAWN.add(o.kind)
            log.warning("figures: obstacle kind %r has no drawing (compare/plots.py); "
                        "left out", o.kind)
        return []
    p = outline(pieces, 2.0 * span) + off
    return [Line2D(p[:, 0], p[:, 1], **OBSTACLE_LINE)]


def _obstacle_extent(o, t: float, span: float) -> np.ndarray:
    """Points the axes must contain for the obstacle at t (the part near the body)."""
    off = np.asarray(o.displacement, dtype=float) * t
    if o.kind == "plate":
        p = np.asarray(o.point, dtype=float) + off
        n = np.asarray(o.normal, dtype=float) / np.hypot(*o.normal)
        return np.array([p, p - 0.05 * span * n])
    if o.kind == "sphere":
        c = np.asarray(o.center, dtype=float) + off
        r = o.radius
        return np.array([c + [0, -r], c + [r, 0], c + [0, r]])
    if o.kind == "punch":
        zt = o.tip[1] + off[1]
        return np.array([[0.0, zt], [o.radius, zt + max(0.15 * span, 2 * (o.fillet or 0))]])
    return np.empty((0, 2))


# ---------------------------------------------------------------- deformed shapes

def select_stages(runs: dict[str, MethodRun], n: int = 3) -> list[float]:
    """Up to ``n`` snapshot times: the last one reached and about 1/n, 2/n, ... of it."""
    times = sorted({t for r in runs.values() for t, _ in r.snapshots if t > 0})
    if not times:
        times = sorted({t for r in runs.values() for t, _ in r.snapshots})
    if not times:
        return []
    t_end = times[-1]
    picked = []
    for k in range(1, n + 1):
        target = t_end * k / n
        t = min(times, key=lambda s: abs(s - target))
        if t not in picked:
            picked.append(t)
    return picked


def stage_snapshots(run: MethodRun, times: list[float]) -> list[Snapshot | None]:
    """The snapshot of ``run`` nearest to each stage time; None where it would repeat
    one already shown for an earlier stage at another time (a run that stopped)."""
    out: list[Snapshot | None] = []
    used: set[int] = set()
    for t in times:
        i = int(np.argmin([abs(s - t) for s, _ in run.snapshots]))
        exact = abs(run.snapshots[i][0] - t) <= 1e-9
        out.append(run.snapshot(i) if exact or i not in used else None)
        used.add(i)
    return out


def _limits(snaps: list[Snapshot], case, times: list[float]) -> tuple[float, ...]:
    pts = np.vstack([s.x for s in snaps] + [np.zeros((1, 2))])
    x0, x1 = min(0.0, pts[:, 0].min()), pts[:, 0].max()
    z0, z1 = pts[:, 1].min(), pts[:, 1].max()
    span = max(x1 - x0, z1 - z0)
    if case is not None:
        extra = [_obstacle_extent(o, t, span) for o in case.obstacle for t in times]
        extra = [e for e in extra if len(e)]
        if extra:
            e = np.vstack(extra)
            z0, z1 = min(z0, e[:, 1].min()), max(z1, e[:, 1].max())
            x1 = max(x1, e[:, 0].max())
    m = 0.03 * max(x1 - x0, z1 - z0)
    return x0 - m, x1 + m, z0 - m, z1 + m


def plot_deformed(out: Path, runs: dict[str, MethodRun], case=None,
                  fields=PLOT_FIELDS, stages: int = 3) -> list[Path]:
    """Deformed shapes coloured by each field: one figure per field.

    Rows: methods; columns: the stages of :func:`select_stages` (each panel states its
    own t). One colour scale per column, shared between the methods; the cells are the
    four TRI3 of each TRI6 (:func:`compare.metrics.split_tri6`) on the current
    positions x = X + u, shaded linearly between the nodal values.
    """
    import matplotlib.tri as mtri
    from matplotlib.ticker import MaxNLocator
    from compare.plotting import new_figure, save

    with_snaps = {m: r for m, r in runs.items() if r.snapshots}
    times = select_stages(with_snaps, stages)
    if not times:
        log.warning("%s: no field snapshots; no deformed-shape figures", out)
        return []
    grid = {m: stage_snapshots(r, times) for m, r in with_snaps.items()}
    all_snaps = [s for row in grid.values() for s in row if s is not None]
    box = _limits(all_snaps, case, times)
    width, height = box[1] - box[0], box[3] - box[2]
    panel_w = float(np.clip(2.6 * width / height, 1.7, 4.2))
    panel_w = max(panel_w, 4.0 / len(times))  # room for the title with few columns
    panel_h = min(panel_w, 2.6 * width / height) * height / width + 0.55
    written = []
    for name in fields:
        if not all(name in s.data for s in all_snaps):
            log.warning("deformed shapes: field %r missing in some snapshot; skipped", name)
            continue
        label, unit = FIELD_LABELS.get(name, (name, ""))
        cmap, fixed = FIELD_COLORS.get(name, ("viridis", None))
        nrows, ncols = len(grid), len(times)
        fig, axes = new_figure(ncols=ncols, nrows=nrows, width=panel_w, height=panel_h)
        axes = np.asarray(axes).reshape(nrows, ncols)
        for j in range(ncols):
            col = [grid[m][j] for m in grid]
            lo, hi = fixed or color_range([s.data[name] for s in col if s is not None])
            for i, (m, snap) in enumerate(zip(grid, col)):
                ax = axes[i, j]
                if snap is None:  # the run stopped before this stage
                    last = runs[m].snapshots[-1][0]
                    ax.text(0.5, 0.5, f"no snapshot\nnear t = {times[j]:.3g}\n(last: "
                            f"t = {last:.3g})", ha="center", va="center",
                            transform=ax.transAxes, fontsize=7.5, color="0.35")
                    ax.set_xlim(box[0], box[1])
                    ax.set_ylim(box[2], box[3])
                    ax.set_aspect("equal")
                    ax.grid(False)
                    if i == nrows - 1:
                        ax.set_xlabel("r (mm)")
                    continue
                x = snap.x
                tri = mtri.Triangulation(x[:, 0], x[:, 1], split_tri6(snap.cells))
                ax.tripcolor(tri, snap.data[name], shading="gouraud", cmap=cmap,
                                  vmin=lo, vmax=hi, rasterized=True)
                if len(snap.cells) <= 1500:
                    ax.triplot(tri, color="white", linewidth=0.15, alpha=0.5)
                if case is not None:
                    for o in case.obstacle:
                        for patch in _obstacle_patches(o, snap.t, box):
                            ax.add_artist(patch)
                ax.set_xlim(box[0], box[1])
                ax.set_ylim(box[2], box[3])
                ax.set_aspect("equal")
                ax.grid(False)
                ax.set_title(f"t = {snap.t:.3g}", fontsize=8.5)
                if i == nrows - 1:
                    ax.set_xlabel("r (mm)")
                if j == 0:
                    ax.set_ylabel(f"{method_label(runs[m])}\nz (mm)", fontsize=8.5)
            from matplotlib.cm import ScalarMappable
            from matplotlib.ticker import FormatStrFormatter
            from matplotlib.colors import Normalize

            sm = ScalarMappable(Normalize(lo, hi), cmap=cmap)
            cb = fig.colorbar(sm, ax=list(axes[:, j]), orientation="horizontal",
                              fraction=0.06, pad=0.02, aspect=25)
            cb.set_label(f"{name} ({unit})" if unit != "–" else f"{name} (–)", fontsize=8)
            cb.set_ticks(MaxNLocator(nbins=3).tick_values(lo, hi))
            cb.ax.xaxis.set_major_formatter(FormatStrFormatter(tick_format(lo, hi)))
            cb.ax.set_xlim(lo, hi)
            cb.ax.tick_params(labelsize=7)
        scale = "fixed colour scale" if fixed else "one colour scale per column"
        fig.suptitle(f"{label} on the deformed shape\n({scale})", fontsize=9.5)
        written.append(save(fig, Path(out) / "figures" / DEFORMED_FILES.get(
            name, f"deformed_{name}.png")))
    return written


# ---------------------------------------------------------------- revolved 3D view

def revolved_polydata(snap: Snapshot, name: str = "q", angle: float = 270.0,
                      resolution: int = 54):
    """The deformed R-Z mesh (four TRI3 per TRI6, in the x-z plane) revolved about z
    over ``angle`` degrees, capped (the cut faces show the inside), carrying ``name``."""
    import pyvista as pv

    x = snap.x
    pts = np.column_stack([x[:, 0], np.zeros(len(x)), x[:, 1]])
    tri = split_tri6(snap.cells)
    faces = np.column_stack([np.full(len(tri), 3), tri]).ravel()
    mesh = pv.PolyData(pts, faces=faces)
    mesh.point_data[name] = snap.data[name]
    return mesh.extrude_rotate(resolution=resolution, angle=angle, capping=True)


def _quiet_vtk():
    """Silence VTK's own stderr warnings (e.g. "bad X server connection" before it
    falls back to off-screen rendering) until the returned function is called."""
    try:
        from vtkmodules.vtkCommonCore import vtkLogger
    except ImportError:
        return lambda: None
    before = vtkLogger.GetCurrentVerbosityCutoff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    return lambda: vtkLogger.SetStderrVerbosity(before)


def plot_revolved(out: Path, runs: dict[str, MethodRun], name: str = "q") -> Path | None:
    """``figures/revolved.png``: the final deformed bodies in 3D, side by side.

    Any failure (no pyvista, no off-screen rendering) logs a warning and returns None.
    """
    with_snaps = {m: r for m, r in runs.items() if r.snapshots}
    if not with_snaps:
        return None
    path = Path(out) / "figures" / "revolved.png"
    quiet = _quiet_vtk()
    try:
        import pyvista as pv

        snaps = {m: r.snapshot(-1) for m, r in with_snaps.items()}
        if not all(name in s.data for s in snaps.values()):
            log.warning("revolved view: no field %r; skipped", name)
            return None
        lo, hi = color_range([s.data[name] for s in snaps.values()])
        n = len(snaps)
        pl = pv.Plotter(off_screen=True, shape=(1, n), window_size=(460 * n, 460),
                        border=False)
        label, unit = FIELD_LABELS.get(name, (name, ""))
        for j, (m, s) in enumerate(snaps.items()):
            pl.subplot(0, j)
            body = revolved_polydata(s, name)
            pl.add_mesh(body, scalars=name, clim=(lo, hi), cmap="viridis",
                        show_scalar_bar=(j == n - 1),
                        scalar_bar_args=dict(title=f"{name} ({unit})", n_labels=2,
                                             fmt=tick_format(lo, hi, 2), vertical=False,
                                             position_x=0.2, position_y=0.03, width=0.6,
                                             height=0.07, title_font_size=14,
                                             label_font_size=12, color="black"))
            pl.add_text(f"{method_label(runs[m])}, t = {s.t:.3g}", position="upper_edge",
                        font_size=10, color="black")
            b = body.bounds
            size = max(b[1] - b[0], b[5] - b[4])
            zc = 0.5 * (b[4] + b[5])
            pl.camera_position = [(1.6 * size, -1.6 * size, zc + 1.1 * size), (0, 0, zc),
                                  (0, 0, 1)]
        pl.set_background("white")
        path.parent.mkdir(parents=True, exist_ok=True)
        pl.screenshot(str(path))
        pl.close()
    except Exception as e:  # rendering is optional: never fail a run for it
        log.warning("revolved view skipped: %s", e)
        return None
    finally:
        quiet()
    log.info("wrote %s", path)
    return path


# ---------------------------------------------------------------- contact boundary

def contact_tolerance(case, snap: Snapshot) -> float:
    """Gap (mm) below which a boundary node counts as in contact:
    max(2 tol_gap, 0.02 h) with h the median TRI6 vertex-edge length."""
    v = snap.X[snap.cells[:, :3]]
    h = float(np.median(np.hypot(*(v - np.roll(v, -1, axis=1)).transpose(2, 0, 1))))
    return max(2.0 * case.contact.tol_gap, 0.02 * h)


def contact_profile(snap: Snapshot, case, edges: dict[str, np.ndarray]) -> dict | None:
    """The boundary nodes in contact with the case's first obstacle at ``snap.t``.

    Contact nodes are the nodes of every edge except the axis whose gap to the
    obstacle is <= :func:`contact_tolerance` (negative = the penalty's penetration;
    the tolerance allows for EFG, where contact holds at the boundary points and a
    node between them may float a little). They are ordered
    by the reference radius R (or the reference height Z where the contact spans more in
    Z than in R, e.g. a lateral wall). Values are the nodal ``t_N`` if the snapshot has
    that array, else the pressure ``p``.

    Returns
    -------
    dict: nodes, x (current positions), gap, coord ("R" or "Z"), s (that reference
    coordinate),
    edges (names of the edges touched), key ("t_N" or "p"), value; None if no node
    is in contact.
    """
    from foamfe.contact.term import make_obstacle

    if not case.obstacle:
        return None
    ob = make_obstacle(case.obstacle[0])
    tol = contact_tolerance(case, snap)
    names = [n for n in edges if n != "axis"]
    if not names:
        return None
    on_edge = {n: np.unique(edges[n]) for n in names}
    nodes = np.unique(np.concatenate(list(on_edge.values())))
    g = ob.project(snap.x[nodes], snap.t).g
    hit = g <= tol
    if not np.any(hit):
        return None
    nodes, g = nodes[hit], g[hit]
    # ordered along the boundary by the reference coordinate that varies along it: the
    # current one would bunch the nodes of a face that has wrapped round the obstacle
    # (the punch face and its side after a deep indentation)
    X = snap.X[nodes]
    coord = 1 if np.ptp(X[:, 1]) > np.ptp(X[:, 0]) else 0
    order = np.argsort(X[:, coord], kind="stable")
    nodes, g = nodes[order], g[order]
    touched = [n for n in names if np.isin(on_edge[n], nodes).any()]
    key = "t_N" if "t_N" in snap.data else "p"
    return dict(nodes=nodes, x=snap.x[nodes], gap=g, coord="RZ"[coord],
                s=snap.X[nodes, coord], edges=touched, key=key, value=snap.data[key][nodes])


def plot_contact_pressure(out: Path, runs: dict[str, MethodRun], case) -> Path | None:
    """``figures/contact_pressure.png``: along the contact boundary at the final state.

    If the snapshots carry a nodal normal traction ``t_N`` it is plotted; otherwise the
    nodal pressure p = -tr(tau)/3 at the contact nodes, a proxy (the contact traction
    itself is not in the results) — the axis label says which.
    """
    from compare.plotting import STYLE, new_figure, save
    from foamfe.case import build_mesh

    if case is None or not case.obstacle:
        return None
    with_snaps = {m: r for m, r in runs.items() if r.snapshots}
    if not with_snaps:
        return None
    mesh = build_mesh(case)
    profiles = {}
    for m, r in with_snaps.items():
        s = r.snapshot(-1)
        if s.X.shape != mesh.nodes.shape or not np.allclose(s.X, mesh.nodes, atol=1e-9):
            log.warning("contact figure: %s nodes differ from the case mesh; skipped", m)
            continue
        prof = contact_profile(s, case, mesh.edges)
        if prof is not None:
            profiles[m] = (s, prof)
    if not profiles:
        log.warning("contact figure: no boundary node in contact at the final state")
        return None
    fig, ax = new_figure(width=5.6, height=3.6)
    first = next(iter(profiles.values()))[1]
    for m, (s, prof) in profiles.items():
        ax.plot(prof["s"], prof["value"], marker="o", markersize=3,
                **dict(STYLE[m], label=f"{method_label(runs[m])}, t = {s.t:.3g}"))
    lo, hi = color_range([prof["value"] for _, prof in profiles.values()])
    pad = 0.05 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)
    ax.ticklabel_format(axis="y", useOffset=False)
    where = ", ".join(sorted({e for _, p in profiles.values() for e in p["edges"]}))
    ax.set_xlabel(("reference radius R" if first["coord"] == "R" else "reference height Z")
                  + f" of the contact nodes (mm); edges: {where}")
    name = case.obstacle[0].name
    if first["key"] == "t_N":
        ax.set_ylabel("nominal contact traction $t_N$ (MPa)")
        ax.set_title(f"contact traction against '{name}' (final state)")
    else:
        ax.set_ylabel("pressure p at the contact nodes (MPa)")
        tol = contact_tolerance(case, next(iter(profiles.values()))[0])
        ax.set_title(f"pressure p at the nodes touching '{name}' (gap ≤ {tol:.2g} mm)\n"
                     "proxy: the contact traction is not in the results", fontsize=9)
    ax.legend(loc="best")
    return save(fig, Path(out) / "figures" / "contact_pressure.png")


# ---------------------------------------------------------------- everything

def plot_run(out: Path, fields: tuple[str, ...] = PLOT_FIELDS) -> list[Path]:
    """All figures of the run directory ``out``, then metrics.json and the report.

    Each figure is independent: one that fails is logged (warning) and skipped (and an
    older file of it removed), so a finished run is never lost to a plotting problem; a
    damaged results file is invalid input (:class:`foamfe.case.CaseError`, raised).
    ``fields`` selects the deformed-shape figures (default: :data:`PLOT_FIELDS`).
    Returns the paths written.
    """
    out = Path(out)
    runs = load_runs(out)
    case = load_run_case(out)
    if not runs:
        log.warning("%s: no method results found; nothing to plot", out)
    written: list[Path] = []
    jobs = [("load curve", lambda: plot_curve(out, runs, case)),
            ("deformed shapes", lambda: plot_deformed(out, runs, case, fields)),
            ("revolved view", lambda: plot_revolved(out, runs)),
            ("contact pressure", lambda: plot_contact_pressure(out, runs, case))]
    from foamfe.case import CaseError

    for what, job in jobs:
        try:
            res = job()
        except CaseError:      # a damaged results file: invalid input, not a figure problem
            raise
        except Exception as e:
            log.warning("%s figure failed: %s: %s", what, type(e).__name__, e)
            log.debug("traceback", exc_info=True)
            continue
        written += [p for p in (res if isinstance(res, list) else [res]) if p is not None]
    # a figure this pass did not draw (another case's, or one that failed now) would be
    # stale, and the report embeds every figure it finds
    drawn = {Path(p).name for p in written}
    for old in sorted((out / "figures").glob("*.png")):
        if old.name not in drawn:
            log.info("removing %s: not drawn for these results", old)
            old.unlink()
    try:
        from compare.metrics import write_metrics
        from compare.report import write_report

        metrics_path = write_metrics(out, runs, case)
        written.append(metrics_path)
        written += write_report(out, runs=runs, case=case)
    except Exception as e:
        log.warning("metrics/report failed: %s: %s", type(e).__name__, e)
        log.debug("traceback", exc_info=True)
    return written

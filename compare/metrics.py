"""Reading a run directory and the FEM-vs-EFG comparison metrics (``DIR/metrics.json``).

The run layout is the one of INTERFACE.md ("Results layout"): ``DIR/case.toml`` and,
per method, ``curve.csv``, ``run.json`` and ``fields.pvd`` + ``fields/*.vtu``.
Everything here works with one method only (no differences then) and with runs that
stopped early (their summaries say so; curves are compared on their common range,
and where the runs end at different displacements the peaks up to, and the forces at,
the shorter run's end: ``comparison.peak_force.up_to``, ``comparison.force_at_common_end``).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

METHODS = ("fem", "efg")
FIELDS = ("q", "p", "eps_v_p", "rho_rel")
#: two snapshot times closer than this are the same time
T_TOL = 1e-9
#: two runs whose final displacements differ by less than this (relative) end together
SAME_END = 1e-9


# ---------------------------------------------------------------- reading a run

def read_curve(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``curve.csv`` as float arrays (``{}`` if the file has no header).

    Rows that do not parse as one number per column (a torn last line of a killed run)
    are skipped.
    """
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header = rows[0]
    body = []
    for r in rows[1:]:
        try:
            if len(r) == len(header):
                body.append([float(v) for v in r])
        except ValueError:
            continue
    data = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name: data[:, j] for j, name in enumerate(header)}


def read_pvd(path: Path) -> list[tuple[float, Path]]:
    """(t, absolute .vtu path) of each snapshot listed in a ``fields.pvd``, sorted by t."""
    if not Path(path).exists():
        return []
    root = ET.parse(path).getroot()
    snaps = [(float(d.get("timestep")), Path(path).parent / d.get("file"))
             for d in root.iter("DataSet")]
    missing = [s[1].name for s in snaps if not s[1].exists()]
    if missing:
        log.warning("%s: %d of the %d snapshots it lists are missing (%s); left out", path,
                    len(missing), len(snaps), ", ".join(missing[:3]))
    return sorted((s for s in snaps if s[1].exists()), key=lambda s: s[0])


@dataclass
class Snapshot:
    """One field snapshot: reference nodes X (nn, 2), TRI6 cells (nc, 6), nodal data.

    ``data["u"]`` is (nn, 2) (the zero third component of the file is dropped).
    """

    t: float
    X: np.ndarray
    cells: np.ndarray
    data: dict[str, np.ndarray]

    @property
    def x(self) -> np.ndarray:
        """(nn, 2) current node positions x = X + u."""
        return self.X + self.data["u"]


def read_snapshot(path: Path, t: float) -> Snapshot:
    """A ``.vtu`` snapshot written by :class:`foamfe.output.RunWriter`; a damaged one is
    invalid input (:class:`foamfe.case.CaseError` naming it)."""
    import meshio

    from foamfe.case import CaseError

    try:
        m = meshio.read(path)
        cells = m.cells_dict["triangle6"].astype(np.int64)
    except (Exception, SystemExit) as err:   # meshio exits on some damaged files
        raise CaseError(path, "DIR", f"unreadable field snapshot ({type(err).__name__}: "
                        f"{err})", "the files a run writes: re-run the method") from None
    data = {k: np.asarray(v, dtype=float) for k, v in m.point_data.items()}
    if "u" in data:
        data["u"] = data["u"][:, :2]
    return Snapshot(float(t), np.asarray(m.points[:, :2], dtype=float), cells, data)


@dataclass
class MethodRun:
    """What one method left in ``DIR/<method>/``."""

    method: str
    dir: Path
    curve: dict[str, np.ndarray] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    snapshots: list[tuple[float, Path]] = field(default_factory=list)

    @property
    def status(self) -> str:
        return str(self.summary.get("status", "unknown"))

    @property
    def finished(self) -> bool:
        return self.status == "finished"

    @property
    def has_curve(self) -> bool:
        return bool(self.curve) and len(self.curve.get("t", ())) > 0

    def snapshot(self, i: int = -1) -> Snapshot:
        t, path = self.snapshots[i]
        return read_snapshot(path, t)


def has_results(method_dir: Path) -> bool:
    """Whether ``DIR/<method>/`` holds a run's results (a run.json or a curve.csv)."""
    return (Path(method_dir) / "run.json").exists() or (Path(method_dir) / "curve.csv").exists()


def load_runs(out: Path) -> dict[str, MethodRun]:
    """The methods present in ``out`` (a subdirectory with curve.csv or run.json).

    Raises :class:`foamfe.case.CaseError` (invalid input) naming a results file that
    cannot be read.
    """
    from foamfe.case import CaseError

    runs = {}
    for m in METHODS:
        d = Path(out) / m
        if not has_results(d):
            continue
        r = MethodRun(m, d)
        path = d
        try:
            if (path := d / "curve.csv").exists():
                r.curve = read_curve(path)
            if (path := d / "run.json").exists():
                r.summary = json.loads(path.read_text())
                if not isinstance(r.summary, dict):
                    raise ValueError(f"a JSON {type(r.summary).__name__}, not a run's summary")
            r.snapshots = read_pvd(path := d / "fields.pvd")
        except (OSError, ValueError, ET.ParseError) as err:
            raise CaseError(path, "DIR", f"unreadable results file ({type(err).__name__}: "
                            f"{err})", f"the files a run writes: re-run {m.upper()} or "
                            f"remove {d}") from None
        runs[m] = r
    return runs


def load_run_case(out: Path):
    """The validated case of ``out/case.toml``, or None (with a warning) if unreadable."""
    path = Path(out) / "case.toml"
    if not path.exists():
        return None
    try:
        from foamfe.case import load_case

        return load_case(path)
    except Exception as e:  # a report is still useful without the case
        log.warning("%s: cannot load the case (%s); figures without obstacles", path, e)
        return None


# ---------------------------------------------------------------- semi-analytic curve

def uniaxial_setup(case) -> dict | None:
    """The homogeneous uniaxial set-up of a case, or None if the case is not one.

    Homogeneous uniaxial stress holds for a cylinder with ``ur = 0`` on the axis, the
    bottom held axially (``uz = 0`` or a fixed frictionless plate at Z = 0) and the
    top moved axially either by a frictionless plate at Z = H (the first obstacle,
    normal along Z, moving along Z) or, without obstacles, by a prescribed ``uz``
    alone; no other condition on any edge.

    Returns
    -------
    dict with R0, H (mm) and s = the sign of the top's axial motion (-1 compression).
    """
    if case is None or case.geometry.kind != "cylinder":
        return None
    R0, H = float(case.geometry.radius), float(case.geometry.height)
    tol = 1e-9 * H
    bnd = {}
    for b in case.boundary:
        if b.pressure not in (None, 0.0) or b.where in bnd:
            return None
        bnd[b.where] = b
    if set(bnd) - {"axis", "bottom", "top"}:
        return None
    if "axis" in bnd and not (bnd["axis"].ur == 0.0 and bnd["axis"].uz is None):
        return None
    if "axis" not in bnd:
        return None
    obstacles = list(case.obstacle)
    bottom_held = "bottom" in bnd and bnd["bottom"].uz == 0.0 and bnd["bottom"].ur is None
    if "bottom" in bnd and not bottom_held:
        return None

    def axial_plate(o, z, nz):
        return (o.kind == "plate" and o.friction == 0.0 and abs(o.point[1] - z) <= tol
                and o.normal[0] == 0.0 and np.sign(o.normal[1]) == nz
                and o.displacement[0] == 0.0)

    if obstacles:
        top = obstacles[0]
        if "top" in bnd or not axial_plate(top, H, -1.0) or top.displacement[1] >= 0.0:
            return None
        for o in obstacles[1:]:
            if not (axial_plate(o, 0.0, 1.0) and o.displacement[1] == 0.0):
                return None
            bottom_held = True
        return dict(R0=R0, H=H, s=-1.0) if bottom_held else None
    if not bottom_held or "top" not in bnd:
        return None
    top = bnd["top"]
    if top.ur is not None or top.uz in (None, 0.0):
        return None
    return dict(R0=R0, H=H, s=float(np.sign(top.uz)))


def analytic_force(case, displacement) -> np.ndarray | None:
    """Semi-analytic reaction of a homogeneous uniaxial case at the given displacements.

    With lambda_z = 1 + s d / H (d the displacement of the top along its motion, s its
    sign along Z), the axial Kirchhoff stress tau_zz(ln lambda_z) of uniaxial stress
    (:func:`foamfe.material.analytic.uniaxial_stress_solution`; for the elastic
    Hencky model tau_zz = E(rho*) ln lambda_z with ln J = (1 - 2 nu) ln lambda_z) gives
    the total force over 2 pi along the motion

    .. math:: F = s\\,\\sigma_{zz}\\, \\pi (R_0 \\lambda_r)^2
              = s\\, \\frac{\\tau_{zz}}{J}\\, \\pi R_0^2 \\lambda_r^2
              = s\\, \\tau_{zz}\\, \\frac{\\pi R_0^2}{\\lambda_z},
              \\qquad J = \\lambda_r^2 \\lambda_z .

    Returns None if the case is not homogeneous uniaxial (:func:`uniaxial_setup`) or its
    model has no semi-analytic curve here.
    """
    setup = uniaxial_setup(case)
    if setup is None or case.material.model not in ("hencky", "crushable_foam"):
        return None  # not homogeneous uniaxial, or a model without a curve here
    from foamfe.case import build_hardening, foam_parameters

    d = np.asarray(displacement, dtype=float)
    lam_z = 1.0 + setup["s"] * d / setup["H"]
    if np.any(lam_z <= 0.0):
        raise ValueError("analytic_force: displacement beyond the height of the cylinder")
    strain = np.log(lam_z)
    params = foam_parameters(case)
    if case.material.model == "hencky":
        lnJ = (1.0 - 2.0 * params.nu) * strain
        rho = np.minimum(params.rho_rel * np.exp(-lnJ), 1.0)
        tau = params.youngs_modulus(rho) * strain
    else:
        from foamfe.material.analytic import uniaxial_stress_solution

        tau = uniaxial_stress_solution(params, build_hardening(case, params), strain)["stress"]
    return setup["s"] * tau * math.pi * setup["R0"] ** 2 / lam_z


# ---------------------------------------------------------------- curve differences

def common_displacements(d_a: np.ndarray, d_b: np.ndarray) -> np.ndarray:
    """Sorted union of two displacement samples restricted to their common range."""
    lo, hi = max(d_a.min(), d_b.min()), min(d_a.max(), d_b.max())
    d = np.union1d(d_a, d_b)
    return d[(d >= lo) & (d <= hi)]


def curve_difference(d_ref, f_ref, d, f) -> dict | None:
    """Difference of a load curve (d, f) against a reference (d_ref, f_ref).

    Both are interpolated linearly onto their common displacements
    (:func:`common_displacements`); with F* = max |f_ref| the peak reference force on
    that range (where one run stopped early, not a force the other never reached),

    .. math:: e_{max} = \\max_i |f(d_i) - f_{ref}(d_i)| / F^*, \\quad
              e_{rms} = \\sqrt{\\tfrac1n \\sum_i (f(d_i) - f_{ref}(d_i))^2} / F^* .

    Returns
    -------
    dict (displacement, difference (f - f_ref)/F*, max, rms, range) or None if the
    curves share fewer than two displacements or F* = 0.
    """
    d_ref, f_ref, d, f = (np.asarray(a, dtype=float) for a in (d_ref, f_ref, d, f))
    if len(d_ref) < 2 or len(d) < 2:
        return None
    ir, i = np.argsort(d_ref), np.argsort(d)
    dc = common_displacements(d_ref, d)
    if len(dc) < 2:
        return None
    ref = np.interp(dc, d_ref[ir], f_ref[ir])
    peak = float(np.max(np.abs(ref)))
    if peak == 0.0:
        return None
    diff = (np.interp(dc, d[i], f[i]) - ref) / peak
    return dict(displacement=dc, difference=diff, max=float(np.max(np.abs(diff))),
                rms=float(np.sqrt(np.mean(diff ** 2))), range=[float(dc[0]), float(dc[-1])],
                reference_peak=peak)


# ---------------------------------------------------------------- field differences

def split_tri6(cells: np.ndarray) -> np.ndarray:
    """The four TRI3 of each TRI6 (v0 v1 v2 m01 m12 m02): (v0, m01, m02),
    (m01, v1, m12), (m02, m12, v2), (m01, m12, m02); returns (4 nc, 3)."""
    c = np.asarray(cells)
    return np.concatenate([c[:, [0, 3, 5]], c[:, [3, 1, 4]], c[:, [5, 4, 2]],
                           c[:, [3, 4, 5]]])


def nodal_volumes(X: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Lumped reference volume of each node on the 4-way TRI3 split.

    .. math:: w_I = \\sum_{T \\ni I} \\tfrac13 \\, 2\\pi \\bar R_T A_T

    (a positive weight, exact for the total volume of the split).
    """
    tri = split_tri6(cells)
    P = X[tri]  # (nt, 3, 2)
    a = 0.5 * np.abs((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
                     - (P[:, 2, 0] - P[:, 0, 0]) * (P[:, 1, 1] - P[:, 0, 1]))
    v = 2.0 * np.pi * P[:, :, 0].mean(axis=1) * a
    return np.bincount(tri.ravel(), np.repeat(v / 3.0, 3), len(X))


def field_difference(ref: np.ndarray, other: np.ndarray, w: np.ndarray) -> dict:
    """Max and relative L2 difference of two nodal fields (scalar (nn,) or vector (nn, k)).

    .. math:: e_{max} = \\max_I |a_I - b_I|, \\quad
              e_{L2} = \\sqrt{\\sum_I w_I |a_I - b_I|^2 / \\sum_I w_I |b_I|^2}

    with b the reference and w the nodal volumes (:func:`nodal_volumes`); e_L2 is None
    where the reference vanishes identically.
    """
    a = np.asarray(other, dtype=float).reshape(len(w), -1)
    b = np.asarray(ref, dtype=float).reshape(len(w), -1)
    e = np.sum((a - b) ** 2, axis=1)
    nb = float(np.sum(w * np.sum(b ** 2, axis=1)))
    return dict(max=float(np.sqrt(e.max())) if len(e) else 0.0,
                rel_l2=float(np.sqrt(np.sum(w * e) / nb)) if nb > 0.0 else None,
                ref_max=float(np.sqrt(np.sum(b ** 2, axis=1)).max()))


def common_time(a: MethodRun, b: MethodRun) -> float | None:
    """The latest snapshot time t > 0 both runs wrote (None if there is none)."""
    ta = [t for t, _ in a.snapshots if t > 0.0]
    tb = np.array([t for t, _ in b.snapshots])
    common = [t for t in ta if len(tb) and np.min(np.abs(tb - t)) <= T_TOL]
    return max(common) if common else None


def snapshot_at(run: MethodRun, t: float) -> Snapshot:
    """The snapshot of ``run`` closest to time ``t``."""
    i = int(np.argmin([abs(s - t) for s, _ in run.snapshots]))
    return run.snapshot(i)


def compare_fields(ref: Snapshot, other: Snapshot) -> dict | None:
    """:func:`field_difference` of u and each common field of :data:`FIELDS`.

    None if the snapshots are not on the same nodes (so nothing can be compared).
    """
    if ref.X.shape != other.X.shape or not np.allclose(ref.X, other.X, rtol=0, atol=1e-9 *
                                                       max(1.0, np.abs(ref.X).max())):
        log.warning("field comparison skipped: the methods' snapshots have different nodes")
        return None
    w = nodal_volumes(ref.X, ref.cells)
    names = ["u"] + [f for f in FIELDS if f in ref.data and f in other.data]
    return {n: field_difference(ref.data[n], other.data[n], w) for n in names
            if n in ref.data and n in other.data}


# ---------------------------------------------------------------- all metrics

def method_metrics(run: MethodRun) -> dict:
    """Cost and load figures of one method (from run.json and curve.csv)."""
    s = run.summary
    m = {k: s.get(k) for k in ("status", "reason", "steps", "newton_iterations", "wall_time",
                               "dofs", "cells", "points", "lost_ellipticity_points",
                               "factorizations", "krylov_solves", "krylov_iterations",
                               "time_split", "linear_solver", "kernels", "kernels_compiled")}
    if run.has_curve:
        f, d = run.curve["force"], run.curve["displacement"]
        k = int(np.argmax(np.abs(f)))
        m.update(t_final=float(run.curve["t"][-1]), final_displacement=float(d[-1]),
                 final_force=float(f[-1]), peak_force=float(f[k]),
                 peak_displacement=float(d[k]), curve_rows=int(len(f)))
        if "viscous" in run.curve:  # stabilized run: how much the viscous forces did
            work = np.trapezoid(np.r_[0.0, f], np.r_[0.0, d])
            m.update(viscous_max=float(np.max(run.curve["viscous"])),
                     viscous_work_fraction=float(run.curve["viscous_work"][-1] / abs(work))
                     if work else None)
    else:
        m.update(t_final=None, final_displacement=None, final_force=None, peak_force=None,
                 peak_displacement=None, curve_rows=0)
    m["snapshots"] = len(run.snapshots)
    return m


def _force_at(d: np.ndarray, f: np.ndarray, at: float) -> float:
    """The load curve's force at displacement ``at`` (linear interpolation)."""
    i = np.argsort(d)
    return float(np.interp(at, d[i], f[i]))


def _peak_up_to(d: np.ndarray, f: np.ndarray, end: float) -> float:
    """The force of largest magnitude on the curve up to displacement ``end``."""
    candidates = np.r_[f[d <= end], _force_at(d, f, end)]
    return float(candidates[np.argmax(np.abs(candidates))])


def _strip(diff: dict | None) -> dict | None:
    """A curve difference without its arrays (for JSON)."""
    if diff is None:
        return None
    return {k: v for k, v in diff.items() if k not in ("displacement", "difference")}


def compute_metrics(out: Path, runs: dict[str, MethodRun] | None = None, case=None) -> dict:
    """All metrics of the run directory ``out`` (see :func:`write_metrics`)."""
    out = Path(out)
    runs = load_runs(out) if runs is None else runs
    case = load_run_case(out) if case is None else case
    res = {"case": case.case.name if case is not None else out.name,
           "methods": {m: method_metrics(r) for m, r in runs.items()},
           "stopped_early": [m for m, r in runs.items() if not r.finished],
           "analytic": None, "comparison": None}

    # against the semi-analytic curve
    if case is not None and uniaxial_setup(case) is not None:
        res["analytic"] = {}
        for m, r in runs.items():
            if not r.has_curve:
                continue
            d = r.curve["displacement"]
            try:
                fa = analytic_force(case, d)
            except Exception as e:  # the solution may not exist beyond some strain
                log.warning("semi-analytic curve failed for %s: %s", m, e)
                continue
            res["analytic"][m] = _strip(curve_difference(d, fa, d, r.curve["force"]))

    fem, efg = runs.get("fem"), runs.get("efg")
    if fem is None or efg is None:
        return res
    cmp: dict = {"reference": "fem"}
    if fem.has_curve and efg.has_curve:
        cf, ce = fem.curve, efg.curve
        cmp["curve"] = _strip(curve_difference(cf["displacement"], cf["force"],
                                               ce["displacement"], ce["force"]))
        mf, me = res["methods"]["fem"], res["methods"]["efg"]
        same_end = abs(mf["final_displacement"] - me["final_displacement"]) <= SAME_END * max(
            1.0, abs(mf["final_displacement"]))
        if same_end:
            pf, pe = mf["peak_force"], me["peak_force"]
        else:  # the peaks over the range both reached, not beyond the shorter run's end
            end = min(mf["final_displacement"], me["final_displacement"])
            pf, pe = (_peak_up_to(c["displacement"], c["force"], end) for c in (cf, ce))
            ends = [_force_at(c["displacement"], c["force"], end) for c in (cf, ce)]
            cmp["force_at_common_end"] = dict(displacement=end, fem=ends[0], efg=ends[1],
                                              relative=(ends[1] - ends[0]) / abs(ends[0])
                                              if ends[0] else None)
        cmp["peak_force"] = dict(fem=pf, efg=pe, difference=pe - pf,
                                 relative=(pe - pf) / abs(pf) if pf else None,
                                 up_to=None if same_end else end)
        ff, fe = mf["final_force"], me["final_force"]
        cmp["final_force"] = dict(fem=ff, efg=fe, difference=fe - ff if same_end else None,
                                  relative=(fe - ff) / abs(ff) if same_end and ff else None,
                                  same_displacement=bool(same_end))
    t = common_time(fem, efg)
    if t is not None:
        fields = compare_fields(snapshot_at(fem, t), snapshot_at(efg, t))
        cmp["fields"] = None if fields is None else {"t": t, **fields}
    else:
        cmp["fields"] = None
    res["comparison"] = cmp
    return res


def write_metrics(out: Path, runs: dict[str, MethodRun] | None = None, case=None) -> Path:
    """Write ``out/metrics.json`` (:func:`compute_metrics`); returns its path.

    Keys: case; methods -> {status, reason, steps, newton_iterations, wall_time, dofs,
    cells, points, lost_ellipticity_points, factorizations (and the other linear-solver
    counts), time_split, t_final, final_displacement, final_force, peak_force,
    peak_displacement, curve_rows, snapshots, and with stabilization viscous_max and
    viscous_work_fraction}; stopped_early (methods not finished); analytic -> {method:
    {max, rms, range, reference_peak}} or None; comparison -> {reference: "fem", curve:
    {max, rms, range, reference_peak}, force_at_common_end (when the runs end at
    different displacements), peak_force (with up_to), final_force, fields: {t,
    u|q|p|eps_v_p|rho_rel: {max, rel_l2, ref_max}}} or None.
    """
    metrics = compute_metrics(out, runs, case)
    path = Path(out) / "metrics.json"
    path.write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    log.info("wrote %s", path)
    return path

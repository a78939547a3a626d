"""``python -m compare material``: drive the case's material along a homogeneous path.

Writes ``DIR/material.csv`` (columns ``strain, stress, p, q, eps_v_p, rho_rel``, one
row per increment from zero to the requested strain; INTERFACE.md) and
``DIR/material.png``: the stress-strain curve (with the semi-analytic solution for the
uniaxial and hydrostatic paths) and the p-q stress path over the initial and final
yield ellipses q^2/alpha^2 + (p + p_t)(p - p_c) = 0.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

COLUMNS = ("strain", "stress", "p", "q", "eps_v_p", "rho_rel")

LABELS = {  # path -> (strain label, stress label)
    "uniaxial": ("axial log strain ln λ_z (–)", "axial Kirchhoff stress τ_zz (MPa)"),
    "hydrostatic": ("log stretch ln λ = ln J / 3 (–)", "mean Kirchhoff stress tr τ / 3 (MPa)"),
    "shear": ("shear γ (–)", "shear Kirchhoff stress τ_rz (MPa)"),
}


def write_csv(path: Path, result: dict[str, np.ndarray]) -> Path:
    """Write the path result with exactly the columns :data:`COLUMNS` (full precision)."""
    data = np.column_stack([np.asarray(result[c], dtype=float) for c in COLUMNS])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")
    return path


def semi_analytic(path: str, params, hard, strain: np.ndarray) -> np.ndarray | None:
    """Stress of the semi-analytic solution along the path, or None if there is none.

    Uses ``foamfe.material.analytic.uniaxial_stress_solution`` /
    ``hydrostatic_solution`` (scalar equations, independent of the return mapping).
    """
    if path not in ("uniaxial", "hydrostatic") or hard is None:
        return None
    try:
        from foamfe.material import analytic
    except ImportError:
        return None
    fn = getattr(analytic, f"{'uniaxial_stress' if path == 'uniaxial' else 'hydrostatic'}"
                           "_solution", None)
    if fn is None:
        return None
    try:
        sol = fn(params, hard, np.asarray(strain, dtype=float))
    except (ValueError, RuntimeError, ArithmeticError) as e:  # the overlay is optional
        log.warning("semi-analytic %s solution failed (%s); plotted without it", path, e)
        return None
    return np.asarray(sol["stress"] if isinstance(sol, dict) else sol, dtype=float)


def yield_ellipse(alpha: float, p_t: float, p_c: float, n: int = 200):
    """(p, q) on q^2/alpha^2 + (p + p_t)(p - p_c) = 0, q >= 0.

    Parametrised as p = p_0 + A cos(theta), q = alpha A sin(theta), theta in [0, pi],
    with p_0 = (p_c - p_t)/2, A = (p_c + p_t)/2 (smooth at the vertical ends).
    """
    theta = np.linspace(0.0, np.pi, n)
    p0, a = 0.5 * (p_c - p_t), 0.5 * (p_c + p_t)
    return p0 + a * np.cos(theta), alpha * a * np.sin(theta)


def plot_material(result: dict, path: str, case, params, hard, analytic_stress, out: Path):
    """The two-panel figure: stress-strain (+ semi-analytic) and the p-q path."""
    from compare.plotting import ILLUSTRATIVE, STYLE, new_figure, note, save

    fig, (ax1, ax2) = new_figure(ncols=2, width=4.8, height=4.0)
    strain, stress = result["strain"], result["stress"]
    label = "return mapping" if hard is not None else "elastic (Hencky)"
    ax1.plot(strain, stress, **{**STYLE["material"], "linewidth": 3.0, "alpha": 0.8,
                                "label": label})
    if analytic_stress is not None:
        ax1.plot(strain, analytic_stress, **{**STYLE["analytic"], "linewidth": 1.4})
    xl, yl = LABELS[path]
    ax1.set(xlabel=xl, ylabel=yl, title=f"{path} path — {case.material.model}")
    ax1.legend(loc="best")

    p, q = result["p"], result["q"]
    if hard is not None:
        pc0 = float(hard.p_c(np.array([0.0]))[0])
        pc1 = float(hard.p_c(np.array([result["eps_v_p"][-1]]))[0])
        if abs(pc1 - pc0) <= 1e-9 * pc0:
            ax2.plot(*yield_ellipse(params.alpha, params.p_t, pc0), **STYLE["final"],
                     label=f"yield surface (unchanged), p_c = {pc0:.4g} MPa")
        else:
            ax2.plot(*yield_ellipse(params.alpha, params.p_t, pc0), **STYLE["initial"],
                     label=f"initial yield surface, p_c = {pc0:.4g} MPa")
            ax2.plot(*yield_ellipse(params.alpha, params.p_t, pc1), **STYLE["final"],
                     label=f"final yield surface, p_c = {pc1:.4g} MPa")
    ax2.plot(p, q, **{**STYLE["material"], "label": f"stress path: {label}"})
    ax2.plot(p[-1:], q[-1:], "o", color=STYLE["material"]["color"], ms=4)
    ax2.set(xlabel="pressure p = −tr τ / 3 (MPa)", ylabel="Mises stress q (MPa)",
            title="stress path in the p–q plane")
    top = ax2.get_ylim()[1]
    ax2.set_ylim(-0.03 * top, 1.4 * top)  # q = 0 paths stay visible; legend head room
    lo, hi = ax2.get_xlim()
    span = 0.1 * max(np.max(np.abs(p)), np.max(q), 1e-12)
    if hi - lo < span:  # p is constant (e.g. elastic shear): no round-off zoom
        mid = 0.5 * (lo + hi)
        ax2.set_xlim(mid - span, mid + span)
    ax2.legend(loc="upper center", ncol=1)
    if hard is None:
        note(fig, "elastic (hencky) material: no yield surface")
    elif case.material.hardening.kind == "analytic":
        note(fig, ILLUSTRATIVE)
    else:
        note(fig, f"hardening table {Path(case.material.hardening.file).name}")
    return save(fig, out / "material.png")


def run_material(case, path: str, strain: float, steps: int = 100,
                 out: Path | None = None) -> dict[str, np.ndarray]:
    """Run ``foamfe.material.run_path`` for the case's material; write CSV and PNG.

    Parameters
    ----------
    case : a validated :class:`foamfe.case.Case` (only [material] is used).
    path : "uniaxial" | "hydrostatic" | "shear" (see INTERFACE.md for the meaning of
        strain and stress on each path).
    strain : final ln λ_z, ln λ or γ.
    steps : number of increments.
    out : output directory (default results/<case name>).
    """
    from foamfe.case import build_hardening, build_material, foam_parameters
    from foamfe.material import run_path

    out = Path("results") / case.case.name if out is None else Path(out)
    params = foam_parameters(case)
    hard = build_hardening(case, params) if case.material.model == "crushable_foam" else None
    mat = build_material(case)
    if case.material.relaxation_time > 0:
        log.warning("material.relaxation_time = %g is not used here: the paths have no "
                    "time scale, so the rate-independent model is driven",
                    case.material.relaxation_time)
    if case.material.substep_size > 0:
        log.warning("material.substep_size = %g is not used here: each of the path's "
                    "--steps increments takes one return (refine the path with --steps)",
                    case.material.substep_size)
    try:
        result = run_path(mat, path, float(strain), steps)
    except RuntimeError as err:   # keep the increments that converged
        partial = getattr(err, "partial", None)
        if partial is not None and len(partial["strain"]) > 1:
            csv = write_csv(out / "material.csv", partial)
            log.warning("wrote %s (%d rows, up to the failed increment)", csv,
                        len(partial["strain"]))
        raise
    csv = write_csv(out / "material.csv", result)
    log.info("wrote %s (%d rows)", csv, len(result["strain"]))
    analytic_stress = semi_analytic(path, params, hard, result["strain"])
    if analytic_stress is not None:
        scale = max(np.max(np.abs(analytic_stress)), 1e-300)
        log.info("max |stress - semi-analytic| / max |stress| = %.3g",
                 np.max(np.abs(result["stress"] - analytic_stress)) / scale)
    plot_material(result, path, case, params, hard, analytic_stress, out)
    return result

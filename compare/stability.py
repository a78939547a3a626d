"""``python -m compare stability``: numerical stress tests of both methods.

Six studies on coarse meshes (all in this process, no result directories), each
recorded as rows of a table, a figure and a section of ``DIR/STABILITY.md``:

1. load-step size: the fewest fixed increments (``adaptive = false``) that carry each
   presentation case to t = 1, FEM vs EFG;
2. penalty sensitivity: ``contact.penalty_normal``, ``contact.penalty_tangential`` and
   ``efg.penalty`` from 1e-2 to 1e2 times their 'auto' value: change of the final force
   and Newton iterations;
3. EFG support factor s and basis: cond(A) of the moment matrices, force error of
   homogeneous compression against the semi-analytic solution, wall time;
4. a plateau material (h = 0, s_d = 0) under displacement control;
5. extreme compression of the cone slice (80 mm and beyond): where each method stops;
6. the material point under random large increments: failure rate of the return
   mapping without and with substepping;
7. the spectrum of the converged tangent along the default cone slice and indentation,
   which localize: a limit point or lost stability where they stop
   (:mod:`compare.spectrum`).

Every run that fails or is rejected is a result, not an error: the study records the
reason and goes on.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from compare.markdown import table
from compare.metrics import METHODS

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


# ----------------------------------------------------------------- configuration

@dataclass(frozen=True)
class StabilityConfig:
    """What the studies run. Case entries are (file relative to ``cases/``, overrides)."""

    step_cases: tuple = (("uniaxial_compression.toml", ("mesh.size=5",)),
                         ("cone_slice.toml", ("mesh.size=10",)),
                         ("indentation.toml", ("mesh.size=5",)))
    step_counts: tuple = (1, 2, 5, 10, 20, 50, 100, 200)
    # k_t = 0.5: with the documented 0.10 the all-'auto' reference itself stops at
    # t = 0.51 (the localization under the punch edge), leaving nothing to compare with
    penalty_case: tuple = ("indentation.toml", ("mesh.size=5", "material.k_t=0.5",
                                                "obstacle.0.displacement=[0.0, -5.0]"))
    penalty_factors: tuple = (1e-2, 1e-1, 1.0, 1e1, 1e2)
    support_case: tuple = ("verify/homogeneous_compression.toml", ("mesh.divisions=[4, 8]",))
    support_factors: tuple = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
    bases: tuple = ("linear", "quadratic")
    plateau_case: tuple = ("uniaxial_compression.toml",
                           ("mesh.size=5", "material.hardening.h=0.0",
                            "material.hardening.s_d=0.0"))
    extreme_case: tuple = ("cone_slice.toml", ("mesh.size=10", "loading.max_steps=400",
                                               "loading.min_step=1e-4"))
    extreme_depths: tuple = (80.0, 90.0, 100.0)
    fuzz_case: str = "uniaxial_compression.toml"
    fuzz_points: int = 2000
    fuzz_sizes: tuple = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
    fuzz_substeps: tuple = ((), (4,), (4, 16), (4, 16, 64))
    # the default meshes, where the runs stop (coarser ones carry them to the end)
    spectrum_runs: tuple = ((("cone_slice.toml", ()), ("fem", "efg")),
                            (("indentation.toml", ()), ("fem", "efg")),
                            # where FEM runs to the end: is its tangent stable there?
                            (("cone_slice.toml", ("material.k_t=0.5",)), ("fem",)),
                            (("indentation.toml", ("material.k_t=0.5",)), ("fem",)))
    spectrum_every: int = 10      # a spectrum at every 10th converged step
    spectrum_last: int = 6        # and at each of the last 6
    methods: tuple = METHODS
    seed: int = 20060101

    @classmethod
    def smoke(cls) -> "StabilityConfig":
        """A tiny configuration (seconds) that exercises every study."""
        small = ("verify/homogeneous_compression.toml",
                 ("mesh.divisions=[2, 4]", "loading.steps=5", "loading.outputs=1",
                  "obstacle.0.displacement=[0.0, -4.0]"))
        return cls(step_cases=(small,), step_counts=(1, 10), penalty_case=small,
                   penalty_factors=(1e-1, 1.0), support_case=small,
                   support_factors=(1.0, 2.0), bases=("quadratic",),
                   plateau_case=(small[0], small[1] + ("material.hardening.h=0.0",
                                                       "material.hardening.s_d=0.0")),
                   extreme_case=(small[0], small[1] + ("loading.max_steps=60",
                                                       "loading.min_step=1e-2")),
                   extreme_depths=(4.0, 16.0), fuzz_case=small[0], fuzz_points=40,
                   fuzz_sizes=(0.1, 1.0), fuzz_substeps=((), (4, 16)),
                   spectrum_runs=((small, ("fem", "efg")),), spectrum_every=2,
                   spectrum_last=1)


# ----------------------------------------------------------------- one run

@dataclass
class Outcome:
    """The result of one solver run (or of its rejection)."""

    status: str                  # finished | stopped | rejected | error
    reason: str = ""
    steps: int = 0
    iterations: int = 0
    t: float = 0.0
    displacement: float = 0.0
    force: float = float("nan")
    wall: float = 0.0
    setup: float = 0.0
    curve: list = field(default_factory=list)  # [(displacement, force), ...]

    @property
    def ok(self) -> bool:
        return self.status == "finished"


def load(entry, extra=()):
    """The case of a (file, overrides) entry with ``extra`` overrides."""
    from foamfe.case import load_case

    path, overrides = entry
    return load_case(CASES / path, list(overrides) + list(extra))


def solve(case, method: str, disc=None) -> Outcome:
    """Run ``case`` with ``method`` to the end (or the stop); never raises."""
    from foamfe.case import CaseError

    from compare.run import build_solver

    t0 = time.perf_counter()
    try:
        solver = build_solver(case, method, disc=disc)
    except (ValueError, CaseError) as e:  # an unstable EFG support, other set-up refusals
        return Outcome("rejected", _first_line(e), wall=time.perf_counter() - t0)
    t1 = time.perf_counter()
    try:
        status, reason = solver.run()
    except Exception as e:  # a study records failures instead of stopping
        log.exception("%s run raised", method)
        status, reason = "error", f"{type(e).__name__}: {_first_line(e)}"
    h = solver.history
    return Outcome(status, reason, solver.step, solver.total_iterations, solver.t,
                   h[-1].displacement if h else 0.0, h[-1].force if h else float("nan"),
                   time.perf_counter() - t0, t1 - t0,
                   [(r.displacement, r.force) for r in h])


def _first_line(e) -> str:
    return str(e).strip().split("\n")[0]


def _short(reason: str, n: int = 90) -> str:
    reason = reason.replace("|", "/")
    return reason if len(reason) <= n else reason[: n - 1] + "…"


# ----------------------------------------------------------------- 1 load-step size

def study_steps(cfg: StabilityConfig) -> list[dict]:
    """Fewest fixed increments that converge, per case and method (ascending counts,
    stopping at the first success)."""
    rows = []
    for entry in cfg.step_cases:
        name = load(entry).case.name
        for method in cfg.methods:
            for n in cfg.step_counts:
                case = load(entry, ["loading.adaptive=false", f"loading.steps={n}",
                                    "loading.outputs=1", f"loading.max_steps={max(n, 1)}"])
                o = solve(case, method)
                log.info("  steps: %s %s n=%d -> %s (t=%.3g, %d it, %.1f s)", name, method, n,
                         o.status, o.t, o.iterations, o.wall)
                rows.append(dict(case=name, method=method, steps=n, status=o.status,
                                 t_reached=o.t, iterations=o.iterations, wall=o.wall,
                                 force=o.force, reason=o.reason))
                if o.ok:
                    break
    return rows


def steps_summary(rows: list[dict]) -> list[dict]:
    """Per (case, method): the fewest steps that converged (None if none did)."""
    out = {}
    for r in rows:
        key = (r["case"], r["method"])
        best = out.setdefault(key, dict(case=r["case"], method=r["method"], fewest=None,
                                        tried=[], t_max=0.0))
        best["tried"].append(r["steps"])
        best["t_max"] = max(best["t_max"], r["t_reached"])
        if r["status"] == "finished" and best["fewest"] is None:
            best["fewest"] = r["steps"]
    return list(out.values())


# ----------------------------------------------------------------- 2 penalties

def auto_penalties(case) -> dict[str, float]:
    """Median 'auto' values of eps_N, eps_T (contact points) and eps_u (EFG EBC)."""
    from foamfe.case import build_material, build_mesh
    from foamfe.problem import EPS_U_FACTOR

    mesh = build_mesh(case)
    E0 = float(build_material(case).youngs_modulus(np.array([case.material.rho_rel]))[0])
    out = {"efg.penalty": EPS_U_FACTOR * E0 / float(np.median(mesh.cell_size()))}
    if case.obstacle:
        from foamfe.contact.assembly import facet_size
        from foamfe.contact.laws import auto_penalty

        h = np.concatenate([facet_size(mesh, n) for n in mesh.edges if n != "axis"])
        eN, eT = auto_penalty(E0, h)
        out["contact.penalty_normal"] = float(np.median(eN))
        out["contact.penalty_tangential"] = float(np.median(eT))
    return out


def study_penalties(cfg: StabilityConfig) -> list[dict]:
    """Each penalty at factor x its median 'auto' value (the others 'auto')."""
    base_case = load(cfg.penalty_case)
    autos = auto_penalties(base_case)
    rows = []
    for method in cfg.methods:
        ref = solve(base_case, method)
        log.info("  penalty: %s auto -> %s F=%.6g (%d it)", method, ref.status, ref.force,
                 ref.iterations)
        rows.append(dict(method=method, key="auto", factor=None, value=None, status=ref.status,
                         force=ref.force, change=0.0, iterations=ref.iterations,
                         steps=ref.steps, wall=ref.wall, reason=ref.reason))
        for key, auto in autos.items():
            if key == "efg.penalty" and method != "efg":
                continue
            for f in cfg.penalty_factors:
                o = solve(load(cfg.penalty_case, [f"{key}={f * auto!r}"]), method)
                change = (o.force - ref.force) / abs(ref.force) if ref.ok and o.ok else None
                log.info("  penalty: %s %s x%g -> %s F=%.6g (%d it)", method, key, f,
                         o.status, o.force, o.iterations)
                rows.append(dict(method=method, key=key, factor=f, value=f * auto,
                                 status=o.status, force=o.force, change=change,
                                 iterations=o.iterations, steps=o.steps, wall=o.wall,
                                 reason=o.reason))
    return rows


# ----------------------------------------------------------------- 3 support factor

def study_support(cfg: StabilityConfig) -> list[dict]:
    """cond(A), accuracy and cost of EFG against s and the basis (homogeneous case)."""
    from efg import EFGStabilityError, efg_discretization
    from foamfe.case import build_mesh

    from compare.metrics import analytic_force

    rows = []
    for basis in cfg.bases:
        for s in cfg.support_factors:
            case = load(cfg.support_case, [f'efg.basis="{basis}"',
                                           f"efg.support_factor={s!r}"])
            mesh = build_mesh(case)
            row = dict(basis=basis, s=s, accepted=True, message="")
            t0 = time.perf_counter()
            try:
                disc, info = efg_discretization(mesh, basis, s, return_info=True)
            except EFGStabilityError as e:
                row.update(accepted=False, message=_first_line(e))
                try:  # the condition numbers even where the default check refuses
                    disc, info = efg_discretization(mesh, basis, s, max_condition=np.inf,
                                                    return_info=True)
                except (EFGStabilityError, FloatingPointError, np.linalg.LinAlgError):
                    disc = info = None
            setup = time.perf_counter() - t0
            if info is not None:
                c = info.volume.cond
                row.update(cond_max=float(np.max(c)), cond_median=float(np.median(c)),
                           count_min=int(np.min(info.volume.count)),
                           count_mean=float(np.mean(info.volume.count)))
            row["setup"] = setup
            if row["accepted"]:
                o = solve(case, "efg", disc)
                row.update(status=o.status, iterations=o.iterations, steps=o.steps,
                           wall=o.wall + setup, solve=o.wall)
                if o.curve:
                    d, f = np.array(o.curve).T
                    fa = analytic_force(case, d)
                    row["force_error"] = float(np.max(np.abs(f - fa)) / np.max(np.abs(fa)))
            log.info("  support: %s s=%g -> %s", basis, s,
                     {k: row.get(k) for k in ("accepted", "cond_max", "force_error", "wall")})
            rows.append(row)
    return rows


# ----------------------------------------------------------------- 4 plateau, 5 extreme

def study_plateau(cfg: StabilityConfig) -> list[dict]:
    """A perfectly plastic plateau (h = 0, s_d = 0) in displacement control."""
    from compare.metrics import analytic_force

    rows = []
    case = load(cfg.plateau_case)
    for method in cfg.methods:
        o = solve(case, method)
        row = dict(method=method, status=o.status, steps=o.steps, iterations=o.iterations,
                   t=o.t, force=o.force, wall=o.wall, reason=o.reason, curve=o.curve)
        if o.curve:
            d, f = np.array(o.curve).T
            fa = analytic_force(case, d)
            if fa is not None:
                row["force_error"] = float(np.max(np.abs(f - fa)) / np.max(np.abs(fa)))
                row["analytic"] = list(zip(d.tolist(), fa.tolist()))
        log.info("  plateau: %s -> %s (%d steps, %d it)", method, o.status, o.steps,
                 o.iterations)
        rows.append(row)
    return rows


def study_extreme(cfg: StabilityConfig) -> list[dict]:
    """The first obstacle driven to each depth: how far each method gets."""
    rows = []
    for depth in cfg.extreme_depths:
        case = load(cfg.extreme_case, [f"obstacle.0.displacement=[0.0, {-depth!r}]"])
        for method in cfg.methods:
            o = solve(case, method)
            log.info("  extreme: %s %g mm -> %s at %.4g mm (%d steps, %.1f s)", method, depth,
                     o.status, o.displacement, o.steps, o.wall)
            rows.append(dict(depth=depth, method=method, status=o.status,
                             reached=o.displacement, steps=o.steps, iterations=o.iterations,
                             force=o.force, wall=o.wall, reason=o.reason, curve=o.curve))
    return rows


# ----------------------------------------------------------------- 6 material fuzz

def random_increments(n: int, size: float, rng: np.random.Generator):
    """Random deformation gradients (n, 5) = (RR, RZ, ZR, ZZ, TT): principal log
    stretches and shears of magnitude ~size (uniform in [-size, size])."""
    e = rng.uniform(-size, size, (n, 3))
    g = rng.uniform(-size, size, (n, 2)) * 0.5
    return np.column_stack([np.exp(e[:, 0]), g[:, 0], g[:, 1], np.exp(e[:, 1]),
                            np.exp(e[:, 2])])


def drive(mat, F: np.ndarray, state, m: int):
    """m equal substeps F_n + (k/m)(F - F_n), k = 1..m, without tangent.

    Returns the last update and the mask of points that succeeded in every substep.
    """
    Fn, ok, upd = state.F, np.ones(F.shape[0], bool), None
    for k in range(1, m + 1):
        upd = mat.update(Fn + (k / m) * (F - Fn), state, tangent=False)
        ok &= ~upd.failed
        state = upd.state
    return upd, ok


def study_material(cfg: StabilityConfig) -> list[dict]:
    """Random large increments from random plastic states, with and without substepping.

    The prior states come from a random compaction (|ln stretch| <= 0.5, reached in
    64 substeps); then one increment of each size is applied in a single update. The
    failure rate counts admissible increments (det F > 0) whose return mapping failed;
    the error of the recovered points is the relative difference of the Kirchhoff
    stress to 256 substeps of the same increment.
    """
    from foamfe.case import build_hardening, foam_parameters
    from foamfe.material import CrushableFoam

    case = load((cfg.fuzz_case, ()))
    params = foam_parameters(case)
    hard = build_hardening(case, params)
    rng = np.random.default_rng(cfg.seed)
    n = cfg.fuzz_points
    base = CrushableFoam(params, hard, substeps=())
    F0 = random_increments(n, 0.5, rng)
    F0[:, 1:3] *= 0.2
    prior, ok = drive(base, F0, base.initial_state(n), 64)
    state = prior.state.take(np.flatnonzero(ok))
    m = state.F.shape[0]
    rows = []
    for size in cfg.fuzz_sizes:
        inc = random_increments(m, size, rng)
        Fn = state.F
        # F_{n+1} = f F_n with f the increment, in the (RR, RZ, ZR, ZZ, TT) layout
        F = np.column_stack([inc[:, 0] * Fn[:, 0] + inc[:, 1] * Fn[:, 2],
                             inc[:, 0] * Fn[:, 1] + inc[:, 1] * Fn[:, 3],
                             inc[:, 2] * Fn[:, 0] + inc[:, 3] * Fn[:, 2],
                             inc[:, 2] * Fn[:, 1] + inc[:, 3] * Fn[:, 3],
                             inc[:, 4] * Fn[:, 4]])
        J = (F[:, 0] * F[:, 3] - F[:, 1] * F[:, 2]) * F[:, 4]
        adm = J > 0
        ref, ref_ok = drive(base, F, state, 256)
        for sub in cfg.fuzz_substeps:
            mat = CrushableFoam(params, hard, substeps=sub)
            t0 = time.perf_counter()
            upd = mat.update(F, state, tangent=False)
            wall = time.perf_counter() - t0
            failed = upd.failed & adm
            good = ~upd.failed & adm & ref_ok
            scale = np.maximum(np.linalg.norm(ref.state.tau, axis=1), params.p_c0)
            err = np.linalg.norm(upd.state.tau - ref.state.tau, axis=1) / scale
            rows.append(dict(size=size, substeps=list(sub), points=int(adm.sum()),
                             failed=int(failed.sum()),
                             rate=float(failed.sum() / max(adm.sum(), 1)),
                             plastic=float(np.mean(upd.plastic[adm])),
                             err_median=float(np.median(err[good])) if good.any() else None,
                             err_max=float(np.max(err[good])) if good.any() else None,
                             wall=wall))
            log.info("  material: size %g substeps %s -> %d/%d failed", size, sub,
                     failed.sum(), adm.sum())
    return rows


# ----------------------------------------------------------------- 7 spectrum

def study_spectrum(cfg: StabilityConfig) -> list[dict]:
    """Spectra of the converged tangent along each run (:func:`compare.spectrum.run_spectra`)."""
    from compare.spectrum import run_spectra

    rows = []
    for entry, methods in cfg.spectrum_runs:
        case = load(entry)
        for method in methods:
            t0 = time.perf_counter()
            try:
                r = run_spectra(case, method, cfg.spectrum_every, cfg.spectrum_last)
            except Exception as e:  # a study records failures instead of stopping
                log.exception("spectrum: %s run raised", method)
                r = dict(method=method, status="error", reason=_first_line(e), rows=[],
                         wall=time.perf_counter() - t0)
            rows.append(dict(case=entry[0], overrides=list(entry[1]), **r))
    return rows


def _run_name(r: dict) -> str:
    """'case.toml override ...' of a spectrum run."""
    return " ".join([r["case"], *r["overrides"]])


# ----------------------------------------------------------------- figures

def _figures(out: Path, res: dict) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    colors = {"fem": "C0", "efg": "C3"}

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figs[name.split(".")[0]] = name

    # 1 steps
    summ = steps_summary(res["steps"])
    cases = list(dict.fromkeys(r["case"] for r in summ))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    width = 0.8 / max(len(METHODS), 1)
    for j, method in enumerate(METHODS):
        vals = [next((r["fewest"] for r in summ if r["case"] == c and r["method"] == method),
                     None) for c in cases]
        x = np.arange(len(cases)) + (j - 0.5) * width
        ax.bar(x, [v or 0 for v in vals], width, color=colors[method], label=method.upper())
        for xi, v in zip(x, vals):
            ax.text(xi, (v or 0), "none" if v is None else str(v), ha="center", va="bottom")
    ax.set_xticks(np.arange(len(cases)), cases)
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylabel("fewest fixed steps to t = 1")
    ax.legend()
    save(fig, "steps.png")

    # 2 penalties
    varied = [r for r in res["penalty"] if r["factor"] is not None]   # not the 'auto' runs
    keys = list(dict.fromkeys(r["key"] for r in varied))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for key, ls in zip(keys, ("-", "--", ":")):
        for method in METHODS:
            rs = [r for r in varied if r["key"] == key and r["method"] == method]
            if not rs:
                continue
            f = [r["factor"] for r in rs]
            ch = [abs(r["change"]) * 100 if r["change"] is not None else np.nan for r in rs]
            it = [r["iterations"] if r["status"] == "finished" else np.nan for r in rs]
            lab = f"{method.upper()} {key.split('.')[-1]}"
            axes[0].plot(f, np.maximum(ch, 1e-8), ls, marker="o", color=colors[method],
                         label=lab)
            axes[1].plot(f, it, ls, marker="o", color=colors[method], label=lab)
    axes[0].axhline(0.5, color="k", lw=0.8)
    axes[0].set(xscale="log", xlabel="penalty / median auto value",
                ylabel="|final force change| vs auto (%)")
    factors = [r["factor"] for r in varied]
    for ax in axes:   # the limits even where no run gave a number (log of (0, 1) fails)
        ax.set_xlim(min(factors) / 2, max(factors) * 2)
    if any(r["change"] is not None for r in varied):
        axes[0].set_yscale("log")     # nothing to scale where every comparison failed
    axes[1].set(xscale="log", xlabel="penalty / median auto value",
                ylabel="Newton iterations (finished runs)")
    axes[1].legend(fontsize=7)
    save(fig, "penalty.png")

    # 3 support
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for basis, mk in zip(("linear", "quadratic"), ("s", "o")):
        rs = [r for r in res["support"] if r["basis"] == basis]
        if not rs:
            continue
        s = np.array([r["s"] for r in rs])
        axes[0].semilogy(s, [r.get("cond_max", np.nan) for r in rs], marker=mk,
                         label=f"{basis} max")
        axes[0].semilogy(s, [r.get("cond_median", np.nan) for r in rs], marker=mk, ls="--",
                         label=f"{basis} median")
        axes[1].semilogy(s, [r.get("force_error", np.nan) for r in rs], marker=mk, label=basis)
        axes[2].plot(s, [r.get("wall", np.nan) for r in rs], marker=mk, label=basis)
    axes[0].set(xlabel="support factor s", ylabel="cond(A) at volume points")
    axes[1].set(xlabel="support factor s", ylabel="max force error vs semi-analytic")
    axes[2].set(xlabel="support factor s", ylabel="wall time (s)")
    for a in axes:
        a.legend(fontsize=7)
    save(fig, "support.png")

    # 4 plateau, 5 extreme
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for r in res["plateau"]:
        if r["curve"]:
            d, f = np.array(r["curve"]).T
            axes[0].plot(d, f, color=colors[r["method"]], label=f"{r['method'].upper()} "
                         f"({r['status']})")
    an = next((r["analytic"] for r in res["plateau"] if r.get("analytic")), None)
    if an:
        d, f = np.array(an).T
        axes[0].plot(d, f, "k:", label="semi-analytic")
    axes[0].set(xlabel="plate displacement (mm)", ylabel="force (N)",
                title="plateau material (h = 0, s_d = 0)")
    axes[0].legend(fontsize=7)
    for r in res["extreme"]:
        if r["curve"]:
            d, f = np.array(r["curve"]).T
            axes[1].semilogy(d, np.maximum(f, 1e-3), color=colors[r["method"]],
                             alpha=0.4 + 0.6 * (r["depth"] == max(x["depth"] for x in
                                                                  res["extreme"])),
                             label=f"{r['method'].upper()} to {r['depth']:g} mm")
            axes[1].plot(d[-1], max(f[-1], 1e-3), "x" if r["status"] != "finished" else "o",
                         color=colors[r["method"]])
    axes[1].set(xlabel="plate displacement (mm)", ylabel="force (N)",
                title="extreme compression (x = stopped)")
    axes[1].legend(fontsize=7)
    save(fig, "compression.png")

    # 6 material
    fig, ax = plt.subplots(figsize=(6, 3.8))
    subs = list(dict.fromkeys(tuple(r["substeps"]) for r in res["material"]))
    for sub in subs:
        rs = [r for r in res["material"] if tuple(r["substeps"]) == sub]
        ax.plot([r["size"] for r in rs], [max(r["rate"], 1e-5) * 100 for r in rs], marker="o",
                label=f"substeps {list(sub) or 'none'}")
    ax.set(xscale="log", yscale="log", xlabel="increment size (max |ln stretch|)",
           ylabel="failed return mappings (%)")
    ax.legend(fontsize=7)
    save(fig, "material.png")

    # 7 spectrum
    runs = [r for r in res.get("spectrum", []) if r["rows"]]
    if runs:
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        for r, mk in zip(runs, itertools.cycle("osd^v<>")):
            t = [x["t"] for x in r["rows"]]
            lab = f"{_run_name(r).replace('.toml', '')} {r['method'].upper()} ({r['status']})"
            axes[0].semilogy(t, [x["min_abs_ratio"] for x in r["rows"]], marker=mk, label=lab)
            axes[1].plot(t, [x["negative_real"] for x in r["rows"]], marker=mk, label=lab)
            axes[2].plot(t, [x["sym_negative"] for x in r["rows"]], marker=mk, label=lab)
        axes[0].set(xlabel="t", ylabel="min |λ| / that of the first sample",
                    title="a limit point drives this to 0")
        axes[1].set(xlabel="t", ylabel="eigenvalues with Re λ < 0",
                    title="stability of the equilibrium")
        axes[2].set(xlabel="t", ylabel="negative eigenvalues of (K + Kᵀ)/2",
                    title="Hill's uniqueness condition")
        axes[2].legend(fontsize=7)
        save(fig, "spectrum.png")
    return figs


# ----------------------------------------------------------------- report

def write_report(out: Path, res: dict, figs: dict, cfg: StabilityConfig, wall: float,
                 version: str = "") -> Path:
    """``DIR/STABILITY.md`` from the study results."""
    L = ["# Stability study", "",
         f"Produced by `python -m compare stability --out {out}` "
         f"({wall / 60:.1f} min on this machine, shared with other jobs; times are "
         "comparable only within one table). Coarse meshes; the hardening curve is the "
         "illustrative analytic default of SPEC.md, **not** experimental data.", "",
         f"Code: {version or _code_version()}.", ""]

    L += ["## 1. Load-step size (fixed steps, `adaptive = false`)", "",
          "Step counts tried in ascending order until the first that reaches t = 1; "
          "'none' means no count tried converged.", ""]
    summ = steps_summary(res["steps"])
    L += table(["case", "method", "fewest steps", "counts tried", "furthest t reached"],
                [[r["case"], r["method"].upper(), r["fewest"] or "none",
                  ", ".join(map(str, r["tried"])), r["t_max"]] for r in summ])
    L += ["Every attempt:", ""]
    L += table(["case", "method", "steps", "status", "t reached", "iterations", "wall (s)",
                 "reason"],
                [[r["case"], r["method"].upper(), r["steps"], r["status"], r["t_reached"],
                  r["iterations"], r["wall"], _short(r["reason"])] for r in res["steps"]])
    L += [f"![steps]({figs['steps']})", ""]

    L += ["## 2. Penalty sensitivity", "",
          f"Case `{cfg.penalty_case[0]}` with {', '.join(cfg.penalty_case[1])}: each penalty "
          "set to factor × its median 'auto' value (contact: 10 E/h per facet, tangential "
          "0.1 of it; EFG EBC: 1e4 E/h), the others left 'auto'. Change = final force "
          "relative to the all-'auto' run of the same method (goal ≤ 0.5 %).", ""]
    L += table(["method", "penalty", "factor", "value (N/mm³)", "status", "final force (N)",
                 "change (%)", "iterations", "steps", "reason"],
                [[r["method"].upper(), r["key"], r["factor"], r["value"], r["status"],
                  r["force"], None if r["change"] is None else 100 * r["change"],
                  r["iterations"], r["steps"], "" if r["status"] == "finished"
                  else _short(r["reason"])] for r in res["penalty"]])
    L += [f"![penalty]({figs['penalty']})", ""]

    L += ["## 3. EFG support factor and basis", "",
          f"Case `{cfg.support_case[0]}` with {', '.join(cfg.support_case[1])}. cond(A): "
          "1-norm condition number of the scaled moment matrix at the volume points "
          "(the set-up refuses > 1e12 or fewer than m neighbours); force error: max over "
          "the curve of |F − F_semi-analytic| / max |F_semi-analytic|; wall = set-up + solve.",
          ""]
    L += table(["basis", "s", "accepted", "min neighbours", "cond max", "cond median",
                 "status", "force error", "iterations", "wall (s)", "message"],
                [[r["basis"], r["s"], "yes" if r["accepted"] else "no", r.get("count_min"),
                  r.get("cond_max"), r.get("cond_median"), r.get("status"),
                  r.get("force_error"), r.get("iterations"), r.get("wall"),
                  _short(r["message"], 120)] for r in res["support"]])
    L += [f"![support]({figs['support']})", ""]

    L += ["## 4. Plateau material (h = 0, s_d = 0)", "",
          f"Case `{cfg.plateau_case[0]}` with {', '.join(cfg.plateau_case[1])}; adaptive "
          "stepping, displacement control.", ""]
    L += table(["method", "status", "steps", "iterations", "t", "final force (N)",
                 "force error", "wall (s)", "reason"],
                [[r["method"].upper(), r["status"], r["steps"], r["iterations"], r["t"],
                  r["force"], r.get("force_error"), r["wall"], _short(r["reason"])]
                 for r in res["plateau"]])

    L += ["## 5. Extreme compression", "",
          f"Case `{cfg.extreme_case[0]}` with {', '.join(cfg.extreme_case[1])}, the plate "
          "driven to each depth with adaptive stepping.", ""]
    L += table(["depth (mm)", "method", "status", "reached (mm)", "steps", "iterations",
                 "force (N)", "wall (s)", "reason"],
                [[r["depth"], r["method"].upper(), r["status"], r["reached"], r["steps"],
                  r["iterations"], r["force"], r["wall"], _short(r["reason"], 120)]
                 for r in res["extreme"]])
    L += [f"![compression]({figs['compression']})", ""]

    L += ["## 6. Material point under random large increments", "",
          f"{cfg.fuzz_points} random compacted states (seed {cfg.seed}), then one random "
          "increment per size (principal log stretches uniform in ±size, shears ±size/2) "
          "in a single update. Rate = failed / admissible (det F > 0); error = |τ − τ_ref| / "
          "max(|τ_ref|, p_c0) against 256 substeps, at the points that succeeded.", ""]
    L += table(["size", "substeps", "admissible", "plastic", "failed", "rate (%)",
                 "error median", "error max", "wall (s)"],
                [[r["size"], str(r["substeps"] or "none"), r["points"], r["plastic"],
                  r["failed"], 100 * r["rate"], r["err_median"], r["err_max"], r["wall"]]
                 for r in res["material"]])
    L += [f"![material]({figs['material']})", ""]

    L += ["## 7. The spectrum of the converged tangent", "",
          "Dense eigenvalues λ of K φ = λ M φ, with K_ff Newton's tangent at the converged "
          "iterate (`Solver.committed_stiffness`) and M the consistent mass of unit "
          "density on the same DOFs, at the steps that are multiples of "
          f"{cfg.spectrum_every} and at each of the last {cfg.spectrum_last} "
          "(`compare/spectrum.py`). λ in MPa/mm² (ω² for a density of 1); min |λ| also "
          "relative to the first sampled step's. A limit point of the path in t drives "
          "min |λ| to 0 (a path-following method would pass it); eigenvalues with "
          "Re λ < 0 mean an unstable equilibrium (a real one: divergence; a complex pair: "
          "flutter), and negative eigenvalues of the symmetric part a failed uniqueness "
          "(Hill) condition. The smallest |λ| may belong to a global mode that the "
          "localizing zone does not move, so the counts are the indicators to compare.", ""]
    runs = res.get("spectrum", [])
    L += table(["case", "method", "status", "t reached", "steps", "run (s)", "spectra (s)",
                 "reason"],
                [[_run_name(r), r["method"].upper(),
                  r["status"], r.get("t"), r.get("steps"), r.get("wall"),
                  r.get("spectra_wall"), _short(r["reason"], 120)] for r in runs])
    L += table(["case", "method", "step", "t", "force (N)", "lost ellipticity", "n",
                 "min abs λ", "/ first", "Re λ < 0", "min Re λ", "its abs Im λ", "sym < 0",
                 "min sym"],
                [[_run_name(r), r["method"].upper(),
                  x["step"], x["t"], x["force"], x["lost_ellipticity"], x["n"], x["min_abs"],
                  x["min_abs_ratio"], x["negative_real"], x["min_real"], x["min_real_imag"],
                  x["sym_negative"], x["sym_min"]] for r in runs for x in r["rows"]])
    if "spectrum" in figs:
        L += [f"![spectrum]({figs['spectrum']})", ""]
    path = out / "STABILITY.md"
    path.write_text("\n".join(L))
    return path


def _code_version() -> str:
    """The git commit of the code and the core files changed since (best effort)."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "foamfe", "efg",
                                "compare"], cwd=ROOT, text=True, capture_output=True,
                               timeout=10).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git)"
    changed = [line[3:] for line in dirty if line.strip()]  # modified, added, untracked
    return f"commit {head or 'unknown'}" + (f", with uncommitted changes in "
                                            f"{', '.join(changed)}" if changed else "")


# ----------------------------------------------------------------- entry point

STUDIES = (("steps", study_steps), ("penalty", study_penalties), ("support", study_support),
           ("plateau", study_plateau), ("extreme", study_extreme),
           ("material", study_material), ("spectrum", study_spectrum))


def main(out: Path | None = None, config: StabilityConfig | None = None) -> int:
    """Run every study, write DIR/stability.json, the figures and DIR/STABILITY.md.

    Returns 0 (the studies record failures as results).
    """
    cfg = config or StabilityConfig()
    out = Path(out or Path("results") / "stability")
    out.mkdir(parents=True, exist_ok=True)
    quiet = {name: logging.getLogger(name) for name in ("foamfe", "efg", "skfem", "compare.run")}
    levels = {name: lg.level for name, lg in quiet.items()}
    for lg in quiet.values():  # per-step and set-up logs would drown the progress
        lg.setLevel(logging.WARNING)
    try:
        return _run_all(cfg, out)
    finally:
        for name, lg in quiet.items():
            lg.setLevel(levels[name])


def _run_all(cfg: StabilityConfig, out: Path) -> int:
    t0 = time.perf_counter()
    version = _code_version()  # at the start: the modules imported are those of now
    res = {}
    for i, (name, fn) in enumerate(STUDIES, 1):
        t1 = time.perf_counter()
        log.info("stability %d/%d: %s", i, len(STUDIES), name)
        res[name] = fn(cfg)
        log.info("stability %d/%d: %s done in %.1f s", i, len(STUDIES), name,
                 time.perf_counter() - t1)
        (out / "stability.json").write_text(json.dumps(
            _finite({"config": asdict(cfg), **res}), indent=1, allow_nan=False,
            default=_json_default))
    figs = _figures(out, res)
    path = write_report(out, res, figs, cfg, time.perf_counter() - t0, version)
    log.info("wrote %s (%.1f min)", path, (time.perf_counter() - t0) / 60)
    return 0


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _finite(o):
    """NaN/Inf -> None, recursively (the JSON file stays strict)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    return o

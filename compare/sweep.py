"""Parameter sweeps: one run per combination of ``--vary`` values, on a worker pool.

``python -m compare sweep CASE.toml --vary mesh.size=5,10 --vary efg.support_factor=1.5,2``
runs the Cartesian product of the values, one run directory per combination,

    DIR/<key>=<value>__<key>=<value>/   case.toml, <method>/curve.csv, run.json, fields...
    DIR/sweep.csv                       one row per (combination, method)
    DIR/sweep.png                       final force against each varied key

through :mod:`compare.executor` (a local process pool, or a Dask cluster). A task
gets the case as TOML text plus its overrides and writes only its own
``<run>/<method>/`` directory (and, atomically, the run's ``case.toml``), so nothing
is shared but files. A run that fails or is rejected (:class:`~foamfe.case.CaseError`)
becomes a row with its status and reason; the sweep goes on. Running the same sweep
again skips every run whose ``run.json`` says finished and whose ``case.toml`` is the
case it would run now (resume).

``sweep.csv`` columns: the varied keys (values as given), then :data:`COLUMNS`;
``final_force`` is the force of the last converged step, ``peak_force`` the force of
largest magnitude over the run (signed, N, total over 2π), ``linear_time`` the seconds
of the linear solves (run.json's ``time_split``: what the support costs EFG).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import itertools
import json
import logging
import re
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from foamfe.compat import tomllib

log = logging.getLogger(__name__)

#: columns of sweep.csv after the varied keys
COLUMNS = ("method", "status", "reason", "dofs", "steps", "newton_iterations", "wall_time",
           "factorizations", "linear_time", "final_force", "peak_force", "run")
#: the one status that counts as done. A row's status is a run.json one (finished,
#: stopped, interrupted), "failed" (an exception) or "rejected" (an invalid case).
FINISHED = "finished"


# ---------------------------------------------------------------- the combinations

def split_values(text: str) -> list[str]:
    """``"5,10"`` -> ``["5", "10"]``: commas split, except inside brackets or quotes.

    So array values stay whole: ``"[2,4],[3,6]"`` -> ``["[2,4]", "[3,6]"]``.
    """
    values, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            values.append(text[start:i].strip())
            start = i + 1
    values.append(text[start:].strip())
    return values


def parse_vary(items: list[str] | tuple[str, ...]) -> dict[str, list[str]]:
    """``["mesh.size=5,10", ...]`` -> ``{"mesh.size": ["5", "10"], ...}`` (order kept).

    Raises
    ------
    CaseError : not ``KEY=V1,V2,...``, an empty value, a key given twice, or a value
        repeated.
    """
    from foamfe.case import CaseError

    allowed = "KEY=V1,V2,... with KEY as in --set, e.g. mesh.size=5,10"
    vary: dict[str, list[str]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or "." not in key or not all(p.strip() for p in key.split(".")):
            raise CaseError("<command line>", "--vary", f"{item!r} is not KEY=V1,V2,...",
                            allowed)
        if key in vary:
            raise CaseError("<command line>", "--vary", f"{key} is varied twice",
                            "each key once, all its values in one --vary")
        values = split_values(text)
        if not all(values):
            raise CaseError("<command line>", "--vary", f"{item!r}: an empty value", allowed)
        if len(set(values)) != len(values):
            raise CaseError("<command line>", "--vary", f"{item!r}: a value repeated",
                            "distinct values")
        vary[key] = values
    if not vary:
        raise CaseError("<command line>", "--vary", "nothing to vary", allowed)
    return vary


def _name_part(text: str) -> str:
    """A value as a file-name part: ``[2, 4]`` -> ``2x4``, unsafe characters -> ``_``."""
    text = re.sub(r"[\[\]{}\"'\s]", "", text).replace(",", "x")
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", text) or "_"


@dataclass(frozen=True)
class Combination:
    """One point of the sweep: ``values`` are (key, value text) in --vary order."""

    values: tuple[tuple[str, str], ...]

    @property
    def name(self) -> str:
        """The run directory name, e.g. ``mesh.size=5__efg.support_factor=2``."""
        return "__".join(f"{k}={_name_part(v)}" for k, v in self.values)

    @property
    def overrides(self) -> list[str]:
        """The ``section.key=value`` overrides of this combination."""
        return [f"{k}={v}" for k, v in self.values]


def combinations(vary: dict[str, list[str]]) -> list[Combination]:
    """The Cartesian product of the values, the last key varying fastest.

    Raises ValueError if two combinations would share a run directory name.
    """
    keys = list(vary)
    combos = [Combination(tuple(zip(keys, vals))) for vals in itertools.product(*vary.values())]
    names = [c.name for c in combos]
    if len(set(names)) != len(names):
        raise ValueError("two --vary values give the same run directory name: "
                         + ", ".join(sorted({n for n in names if names.count(n) > 1})))
    return combos


# ---------------------------------------------------------------- cases and runs on disk

def case_from_text(text: str, overrides: list[str] | tuple[str, ...] = (),
                   source: str = "<string>", base_dir: str | Path | None = None):
    """Parse TOML ``text``, apply ``section.key=value`` overrides, validate.

    As :func:`foamfe.case.load_case` (setting ``mesh.size`` drops the case's
    ``mesh.divisions`` and vice versa, so a mesh-size sweep works on a case written with
    divisions). Raises :class:`~foamfe.case.CaseError`.
    """
    from foamfe.case import CaseError, apply_overrides, parse_case

    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(source, "syntax", f"invalid TOML: {e}", "TOML 1.0 syntax") from None
    done = apply_overrides(raw, overrides, source)
    return parse_case(raw, source=source, base_dir=base_dir, _overridden=done)


def _read_curve_forces(path: Path) -> tuple[float | None, float | None]:
    """(final, peak) force of a curve.csv; peak = the value of largest magnitude."""
    try:
        with open(path, newline="") as f:
            forces = [float(r["force"]) for r in csv.DictReader(f) if r.get("force")]
    except (OSError, KeyError, ValueError):
        return None, None
    if not forces:
        return None, None
    return forces[-1], max(forces, key=abs)


def read_run(run_dir: str | Path, method: str) -> dict | None:
    """The sweep row of ``run_dir/method`` from its run.json and curve.csv (None if
    there is no readable run.json)."""
    d = Path(run_dir) / method
    try:
        summary = json.loads((d / "run.json").read_text())
    except (OSError, ValueError):
        return None
    final, peak = _read_curve_forces(d / "curve.csv")
    row = {k: summary.get(k) for k in COLUMNS if k in summary}
    row["linear_time"] = summary.get("time_split", {}).get("linear")
    row.update(method=method, final_force=final, peak_force=peak, run=Path(run_dir).name)
    return row


def run_task(case_text: str, overrides: list[str], method: str, run_dir: str,
             source: str = "<string>") -> dict:
    """One run of a sweep, in a worker: parse, write ``run_dir``, solve, summarise.

    Parameters
    ----------
    case_text : the base case as TOML text (table files as absolute paths).
    overrides : this combination's ``section.key=value`` overrides.
    method : "fem" or "efg".
    run_dir : the run directory (``case.toml`` and ``<method>/`` are written there).
    source : the case file name used in error messages.

    Returns
    -------
    The sweep row (without the varied keys). Never raises for a bad case or a failed
    run: status "rejected" (CaseError) or "failed" (any other exception: one in the
    solve is recorded by ``run_method`` in run.json with its results kept, one outside
    it leaves its traceback in ``run_dir/<method>/error.txt``).
    """
    from foamfe.case import CaseError, build_mesh, case_to_toml
    from foamfe.output import write_case_toml

    run_dir = Path(run_dir)
    base = {"method": method, "run": run_dir.name}
    error_file = run_dir / method / "error.txt"
    # an interrupted run of this very case resumes from its checkpoint
    prior = read_run(run_dir, method)
    resumable = (prior is not None and prior.get("status") == "interrupted"
                 and (run_dir / method / "checkpoint.npz").exists())
    # an old result is void from here on, even if this run never gets to replace it
    (run_dir / method / "run.json").unlink(missing_ok=True)
    try:
        case = case_from_text(case_text, overrides, source)
        text = case_to_toml(case)
        try:
            resumable = resumable and (run_dir / "case.toml").read_text(encoding="utf-8") == text
        except OSError:
            resumable = False
        write_case_toml(run_dir, text)
        mesh = build_mesh(case)
        from compare.run import run_method

        summary = run_method(case, method, mesh, run_dir, quiet=True,
                             restart=run_dir if resumable else None)
    except CaseError as e:
        return {**base, "status": "rejected", "reason": str(e)}
    except KeyboardInterrupt:  # before or after the solver loop (run_method handles its own)
        row = read_run(run_dir, method)
        if row is not None and row.get("status") == FINISHED:
            return row  # the signal came after the run's last write: nothing was lost
        return {**(row or base), "status": "interrupted",
                "reason": "SIGINT before the run completed"}
    except Exception as e:
        error_file.parent.mkdir(parents=True, exist_ok=True)
        error_file.write_text(traceback.format_exc())
        row = read_run(run_dir, method) or base
        return {**row, "status": "failed", "reason": f"{type(e).__name__}: {e}"}
    error_file.unlink(missing_ok=True)
    # run.json is absent when set-up was interrupted (run_method writes nothing then)
    row = read_run(run_dir, method) or {**base, **{k: v for k, v in summary.items()
                                                    if k in COLUMNS}}
    if row.get("status") == "interrupted":   # the sweep, not --restart, resumes it
        row["reason"] = (f"{row.get('reason', '').split(';')[0]}; running the sweep again "
                         "resumes it from its last converged step")
    return row


# ---------------------------------------------------------------- sweep.csv and figure

def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # exact round trip
    return " ".join(str(v).split())


def write_sweep_csv(path: str | Path, rows: list[dict], keys: list[str]) -> Path:
    """Write ``sweep.csv`` atomically: the varied ``keys`` then :data:`COLUMNS`."""
    from foamfe.output import atomic_write

    def write(f):
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*keys, *COLUMNS])
        for r in rows:
            w.writerow([_csv_value(r.get(k)) for k in (*keys, *COLUMNS)])
    atomic_write(Path(path), write)
    return Path(path)


def _number(text: str) -> float | None:
    from foamfe.case import parse_value

    v = parse_value(text)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def plot_sweep(path: str | Path, rows: list[dict], vary: dict[str, list[str]]) -> Path | None:
    """Final force against each varied key (one panel per key; a line per method and
    per combination of the other keys; finished runs only). None if none finished."""
    done = [r for r in rows if r.get("status") == FINISHED and r.get("final_force") is not None]
    if not done:
        log.warning("sweep: no finished run, no figure")
        return None
    from compare.plotting import STYLE, new_figure, save

    keys = list(vary)
    fig, axes = new_figure(ncols=len(keys), width=4.6, height=3.6)
    axes = [axes] if len(keys) == 1 else list(axes)
    markers = "osD^v<>ph*"
    for ax, key in zip(axes, keys):
        nums = [_number(v) for v in vary[key]]
        numeric = all(n is not None for n in nums)
        xpos = dict(zip(vary[key], nums if numeric else range(len(nums))))
        others = [k for k in keys if k != key]
        groups: dict[tuple, list[dict]] = {}
        for r in done:
            groups.setdefault((r["method"], *(r[k] for k in others)), []).append(r)
        order = {k: {v: i for i, v in enumerate(vary[k])} for k in others}
        ranked = sorted(groups.items(), key=lambda g: (g[0][0], *(
            order[k][v] for k, v in zip(others, g[0][1:]))))
        for i, ((method, *rest), rs) in enumerate(ranked):
            rs = sorted(rs, key=lambda r: xpos[r[key]])
            style = dict(STYLE.get(method, {}))
            label = style.pop("label", method.upper())
            if others:
                label += ", " + ", ".join(f"{k}={v}" for k, v in zip(others, rest))
            ax.plot([xpos[r[key]] for r in rs], [r["final_force"] for r in rs],
                    marker=markers[i % len(markers)], label=label, **style)
        if not numeric:
            ax.set_xticks(range(len(nums)), vary[key])
        ax.set_xlabel(key)
        ax.set_ylabel("final force (N)")
        ax.legend()
    return save(fig, path)


# ---------------------------------------------------------------- the sweep

@dataclass
class _Progress:
    """Counts for the progress display: logging always, tqdm on a terminal."""

    total: int
    done: int = 0
    failed: int = 0
    bar: object = None

    def update(self, row: dict, running: int, queued: int) -> None:
        """One more run done; ``running`` and ``queued`` are the counts after it."""
        self.done += 1
        self.failed += row.get("status") != FINISHED
        what = row.get("status", "?")
        if row.get("status") == FINISHED:
            what += f" ({row.get('steps')} steps, {row.get('newton_iterations')} Newton " \
                    f"iterations, {row.get('wall_time', 0.0) or 0.0:.2f} s)"
        else:
            what += f": {row.get('reason', '')}"
        (log.info if row.get("status") == FINISHED else log.warning)(
            "sweep %d/%d: %s %s %s — %d running, %d queued, %d not finished", self.done,
            self.total, row.get("run"), row.get("method", "").upper(), what, running,
            queued, self.failed)
        if self.bar is not None:
            self.bar.set_postfix(running=running, failed=self.failed, refresh=False)
            self.bar.update(1)


@contextlib.contextmanager
def _progress_bar(total: int, quiet: bool):
    """A tqdm bar (log lines printed above it) on a terminal, else None."""
    if quiet or total == 0 or not sys.stderr.isatty():
        yield None
        return
    try:
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm
    except ImportError:
        yield None
        return
    with logging_redirect_tqdm(), tqdm(total=total, unit="run", desc="sweep") as bar:
        yield bar


def _collect(submit, tasks: list, workers: int, rows: dict, progress: _Progress,
             save, run_dir_of) -> bool:
    """Run ``tasks`` ((combination, method) pairs) with at most ``workers`` in flight,
    recording each row (``save()`` after each); returns whether it was interrupted.
    ``run_dir_of(combination)`` is its run directory, read where a worker returned no
    row.

    Tasks are handed out one at a time as workers free up, so that on the first Ctrl-C
    nothing new starts while the running ones stop and record their state (a local
    worker gets the SIGINT inside its run); a second Ctrl-C abandons them.
    """
    from compare.run import SignalGuard

    queue, running, interrupted = list(reversed(tasks)), {}, False

    def fill():
        while queue and len(running) < workers and not interrupted:
            combo, method = item = queue.pop()
            running[submit(combo, method)] = item

    # Ctrl-C is deferred while runs are handed out or recorded, so that no row is lost
    with SignalGuard(signals=(signal.SIGINT,)) as guard:
        while True:
            try:
                with guard.deferred():
                    fill()
                    if not running:
                        break
                done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                with guard.deferred():
                    for fut in done:
                        combo, method = running.pop(fut)
                        try:
                            row = fut.result()
                        except BaseException as e:  # the worker died, was interrupted
                            # outside run_task, or the cluster failed: what its run wrote
                            row = _lost_row(run_dir_of(combo), method, e)
                        row.update(dict(combo.values))
                        rows[combo.name, method] = row
                        save()
                        progress.update(row, len(running), len(queue))
            except KeyboardInterrupt:
                if interrupted:
                    raise
                interrupted = True
                log.warning("sweep: interrupted; waiting for the %d running runs to stop "
                            "(Ctrl-C again to abandon them)", len(running))
    return interrupted


def _lost_row(run_dir: Path, method: str, error: BaseException) -> dict:
    """The row of a run whose worker returned none: its run.json where that says
    finished, else status "failed" ("interrupted" for a signal) with the error."""
    row = read_run(run_dir, method)
    if row is not None and row.get("status") == FINISHED:
        return row
    status = "failed" if isinstance(error, Exception) else "interrupted"
    return {**(row or {"method": method, "run": run_dir.name}), "status": status,
            "reason": f"{type(error).__name__}: {error}"}


def run_sweep(case_path: str | Path, vary: dict[str, list[str]],
              methods: tuple[str, ...] | list[str] = ("fem", "efg"),
              out: str | Path | None = None, sets: list[str] | tuple[str, ...] = (),
              workers: int | None = None, scheduler: str | None = None,
              quiet: bool = False) -> list[dict]:
    """Run every combination of ``vary`` with every method; write sweep.csv and sweep.png.

    Parameters
    ----------
    case_path : the base case file.
    vary : key -> value texts (as :func:`parse_vary` returns).
    methods : "fem" and/or "efg".
    out : the sweep directory (default ``results/<case name>-sweep``).
    sets : ``--set`` overrides applied to the base case.
    workers, scheduler : see :func:`compare.executor.open_executor`.
    quiet : no progress bar.

    Returns
    -------
    The rows of sweep.csv (dicts; varied keys map to their value texts), in
    combination-then-method order.

    Raises
    ------
    CaseError : the base case (with ``sets``) is invalid, or ``vary`` names clash.
    ExecutorError : no executor could be started.
    """
    from foamfe.case import CaseError, case_to_toml

    from compare.executor import open_executor

    case_path = Path(case_path)
    try:
        text = case_path.read_text(encoding="utf-8")
    except OSError as e:
        raise CaseError(case_path, "file", f"cannot read: {e}", "an existing TOML case file") \
            from None
    source = str(case_path)
    base = case_from_text(text, sets, source, case_path.resolve().parent)
    base_text = case_to_toml(base)  # table files absolute: valid in any worker
    try:
        combos = combinations(vary)
    except ValueError as e:
        raise CaseError("<command line>", "--vary", str(e), "values with distinct names") \
            from None
    out = Path(out) if out else Path("results") / f"{base.case.name}-sweep"
    keys = list(vary)

    rows: dict[tuple[str, str], dict] = {}
    pending: list[tuple[Combination, str]] = []
    rejected: list[tuple[str, CaseError]] = []
    for combo in combos:
        run_dir = out / combo.name
        try:
            expected = case_to_toml(case_from_text(base_text, combo.overrides, source))
        except CaseError as e:
            rejected.append((combo.name, e))
            if len(rejected) == len(combos):  # no valid combination: the input is wrong
                raise
            for method in methods:
                rows[combo.name, method] = {"method": method, "status": "rejected",
                                            "reason": str(e), "run": combo.name}
            continue
        try:
            same_case = (run_dir / "case.toml").read_text(encoding="utf-8") == expected
        except OSError:
            same_case = False
        for method in methods:
            old = read_run(run_dir, method) if same_case else None
            if old is not None and old.get("status") == FINISHED:
                rows[combo.name, method] = old
            else:
                pending.append((combo, method))
    for name, e in rejected:
        log.warning("sweep: %s rejected: %s", name, e)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CaseError("<command line>", "--out", f"cannot create {str(out)!r} "
                        f"({err.strerror or err})", "a directory this user may write") from None
    for (name, _), row in rows.items():
        row.update(dict(next(c for c in combos if c.name == name).values))
    skipped = sum(r.get("status") == FINISHED for r in rows.values())
    log.info("sweep: %d combinations x %d methods = %d runs in %s; %d already finished, "
             "%d rejected, %d to run", len(combos), len(methods), len(combos) * len(methods),
             out, skipped, len(rows) - skipped, len(pending))

    def ordered() -> list[dict]:
        return [rows[c.name, m] for c in combos for m in methods if (c.name, m) in rows]

    csv_path = out / "sweep.csv"
    t0 = time.perf_counter()
    if not pending:
        write_sweep_csv(csv_path, ordered(), keys)
    else:
        with open_executor(workers, scheduler, tasks=len(pending)) as ex:
            write_sweep_csv(csv_path, ordered(), keys)  # once the runs can start
            log.info("sweep: %s executor, %d workers", ex.kind, ex.workers)
            progress = _Progress(len(pending))

            def submit(combo: Combination, method: str) -> cf.Future:
                return ex.submit(run_task, base_text, combo.overrides, method,
                                 str(out / combo.name), source)
            with _progress_bar(len(pending), quiet) as bar:
                progress.bar = bar
                interrupted = _collect(submit, pending, ex.workers, rows, progress,
                                       lambda: write_sweep_csv(csv_path, ordered(), keys),
                                       lambda combo: out / combo.name)
        if interrupted:
            log.warning("sweep interrupted: %d of %d runs recorded in %s; run the same sweep "
                        "again to finish the others (interrupted runs resume from their "
                        "checkpoints)", progress.done, len(pending), csv_path)
            raise KeyboardInterrupt
    result = ordered()
    not_finished = sum(r.get("status") != FINISHED for r in result)
    log.info("sweep: %d runs in %.1f s, %d finished, %d not finished; %s", len(pending),
             time.perf_counter() - t0, len(result) - not_finished, not_finished, csv_path)
    try:
        plot_sweep(out / "sweep.png", result, vary)
    except Exception as e:  # a figure never loses the sweep
        log.warning("sweep figure failed: %s: %s", type(e).__name__, e)
    return result


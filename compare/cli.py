"""The command line: ``python -m compare run|sweep|plot|bench|stability|material``.

Exit status: 0 ok, 1 the run stopped early (partial results stay on disk), 2 invalid
input — reported as one line ``error: <file>: <field>: <what>; allowed: <what>`` on
stderr, never a traceback. Heavy modules are imported inside the handlers so that
``--help`` is fast.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

log = logging.getLogger("compare")

EXIT_OK, EXIT_STOPPED, EXIT_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


class _StderrHandler(logging.StreamHandler):
    """Writes to the *current* sys.stderr (so redirection and capture keep working)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


class _Format(logging.Formatter):
    """Plain messages; warnings and errors prefixed ``warning:`` / ``error:``."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if record.levelno >= logging.WARNING:
            text = f"{record.levelname.lower()}: {text}"
        return text


def configure_logging(quiet: bool = False) -> None:
    """INFO (WARNING with ``--quiet``) to stderr; idempotent."""
    root = logging.getLogger()
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        handler = _StderrHandler()
        handler.setFormatter(_Format("%(message)s"))
        root.addHandler(handler)
    root.setLevel(logging.WARNING if quiet else logging.INFO)
    logging.getLogger("skfem").setLevel(logging.WARNING)  # its per-basis INFO lines


#: the most increments of a material path (1e5 take about 20 s)
MATERIAL_MAX_STEPS = 100_000


def _input_error(field: str, message: str, allowed: str = ""):
    from foamfe.case import CaseError

    return CaseError("<command line>", field, message, allowed)


def _out_dir(args, case, suffix: str = "") -> Path:
    """``--out``, or ``results/<case name><suffix>``, created."""
    return _writable(Path(args.out) if args.out
                     else Path("results") / f"{case.case.name}{suffix}")


def _writable(out: Path | None, create: bool = True) -> Path | None:
    """``out``, created if need be; invalid input if it is a file or cannot be made."""
    if out is None:
        return None
    if out.exists() and not out.is_dir():
        raise _input_error("--out", f"{str(out)!r} is a file", "a directory (new or existing)")
    if not create:
        return out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise _input_error("--out", f"cannot create {str(out)!r} ({err.strerror or err})",
                           "a directory this user may write") from None
    return out


def cmd_run(args) -> int:
    """Validate the case (with --set overrides), then ``compare.run.run_case``."""
    from foamfe.case import load_case

    case = load_case(args.case, args.set or [])
    restart = None
    if args.restart is not None:
        restart = Path(args.restart)
        if not (restart / "case.toml").is_file():
            raise _input_error("--restart", f"{str(restart)!r} is not the results directory "
                               "of a run (it has no case.toml)",
                               "the results directory of an earlier run")
        if args.out is not None and Path(args.out).resolve() != restart.resolve():
            raise _input_error("--out", f"{args.out!r} with --restart {str(restart)!r}",
                               "no --out with --restart: a run resumes in its own directory")
    from compare.run import run_case

    methods = ["fem", "efg"] if args.method == "both" else [args.method]
    out = None if restart is not None else _out_dir(args, case)
    return int(run_case(case, methods=methods, out=out, quiet=args.quiet,
                        restart=restart))


def cmd_sweep(args) -> int:
    """Parameter sweep: ``compare.sweep.run_sweep``; 0 if every run finished, else 1."""
    from compare.sweep import parse_vary

    vary = parse_vary(args.vary or [])
    if args.workers is not None and args.workers < 1:
        raise _input_error("--workers", f"{args.workers}", "an integer >= 1")
    from compare.executor import ExecutorError
    from compare.sweep import FINISHED, run_sweep

    methods = ["fem", "efg"] if args.method == "both" else [args.method]
    both = sorted(set(vary) & {s.partition("=")[0].strip() for s in args.set or []})
    if both:
        raise _input_error("--vary", f"{', '.join(both)} also given by --set",
                           "each key in either --set or --vary")
    try:
        if args.out:   # created once the base case is valid
            _writable(Path(args.out), create=False)
        rows = run_sweep(args.case, vary, methods=methods, out=args.out, sets=args.set or [],
                         workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    except ExecutorError as e:
        raise _input_error("--scheduler", str(e), "the address of a running dask.distributed "
                           "scheduler, with dask installed") from None
    except KeyboardInterrupt:   # stopped early, its rows kept: the exit status of a run
        return EXIT_STOPPED
    return EXIT_OK if all(r.get("status") == FINISHED for r in rows) else EXIT_STOPPED


def cmd_plot(args) -> int:
    """Figures of a finished run: ``compare.plots.plot_run(DIR)``."""
    out = Path(args.dir)
    if not out.is_dir():
        raise _input_error("DIR", f"{str(out)!r} is not a directory", "a results directory")
    from compare.metrics import METHODS, has_results

    if not any(has_results(out / m) for m in METHODS):
        raise _input_error("DIR", f"{str(out)!r} holds no results (no fem/ or efg/ with "
                           "run.json or curve.csv)", "the results directory of a run")
    from compare.plots import plot_run

    result = plot_run(out)
    return result if isinstance(result, int) else EXIT_OK


def cmd_bench(args) -> int:
    """Work-precision and timing studies: ``compare.bench.main(quick, out)``."""
    out = _writable(Path(args.out)) if args.out else None
    from compare.bench import main as bench_main

    parts = [p.strip() for p in args.parts.split(",")] if args.parts else None
    result = bench_main(args.quick, out, parts=parts,
                        update=args.update)  # a bad --parts/--update: CaseError, exit 2
    return result if isinstance(result, int) else EXIT_OK


def cmd_stability(args) -> int:
    """Numerical stress tests: ``compare.stability.main(out)``."""
    out = _writable(Path(args.out)) if args.out else None
    from compare.stability import main as stability_main

    result = stability_main(out)
    return result if isinstance(result, int) else EXIT_OK


def cmd_material(args) -> int:
    """Single-point material path: ``compare.material_cmd.run_material``."""
    import math

    from foamfe.case import load_case

    case = load_case(args.case, args.set or [])
    if not math.isfinite(args.strain) or args.strain == 0.0:
        raise _input_error("--strain", f"{args.strain!r}", "a finite nonzero number "
                           "(negative = compression for uniaxial and hydrostatic)")
    if not 1 <= args.steps <= MATERIAL_MAX_STEPS:
        raise _input_error("--steps", f"{args.steps}", f"an integer in 1 .. {MATERIAL_MAX_STEPS}")
    from compare.material_cmd import run_material

    try:
        run_material(case, args.path, args.strain, steps=args.steps,
                     out=_out_dir(args, case, "-material"))
    except RuntimeError as e:  # the material point failed along the path
        log.error("material path stopped: %s", e)
        return EXIT_STOPPED
    return EXIT_OK


def build_parser(prog: str = "python -m compare") -> argparse.ArgumentParser:
    """The argparse parser of ``python -m compare`` (or of the ``foamfe`` script)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", help="log warnings only")
    sets = argparse.ArgumentParser(add_help=False)
    sets.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                      help="override a case value (TOML value; repeatable), e.g. "
                           "--set mesh.size=1.25 --set boundary.1.uz=-2")

    parser = _Parser(prog=prog,
                     description="FEM and EFG on identical DOFs for crushable polymeric foams.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("run", parents=[common, sets], help="run a case file",
                       description="Run CASE with FEM, EFG or both; results in --out.")
    p.add_argument("case", metavar="CASE", help="TOML case file")
    p.add_argument("--method", choices=("fem", "efg", "both"), default="both")
    p.add_argument("--out", metavar="DIR", help="results directory (default results/<name>)")
    p.add_argument("--restart", metavar="DIR", help="continue from the checkpoint in DIR")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", parents=[common, sets], help="parameter sweep over a case",
                       description="Run CASE for every combination of the --vary values "
                                   "(one run directory each) on a local process pool or a "
                                   "Dask cluster; writes DIR/sweep.csv and DIR/sweep.png. "
                                   "Runs already finished are skipped (resume).")
    p.add_argument("case", metavar="CASE", help="TOML case file")
    p.add_argument("--vary", action="append", metavar="KEY=V1,V2,...",
                   help="values of one case key (keys as in --set; repeatable: the "
                        "Cartesian product is run), e.g. --vary mesh.size=5,10")
    p.add_argument("--method", choices=("fem", "efg", "both"), default="both")
    p.add_argument("--out", metavar="DIR", help="sweep directory (default "
                                                "results/<name>-sweep)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a dask.distributed scheduler, e.g. tcp://host:8786")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("plot", parents=[common], help="figures from a finished run")
    p.add_argument("dir", metavar="DIR", help="results directory of a run")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("bench", parents=[common], help="work-precision and timing studies")
    p.add_argument("--quick", action="store_true", help="small meshes only")
    p.add_argument("--out", metavar="DIR", help="output directory")
    p.add_argument("--parts", metavar="P1,P2", help="run only these parts (throughput, "
                   "scaling, cases, precision, felupe, stepping, levers)")
    p.add_argument("--update", action="store_true", help="with --parts: replace those "
                   "parts in DIR/bench.json and rewrite the report from it")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("stability", parents=[common], help="numerical stress tests")
    p.add_argument("--out", metavar="DIR", help="output directory")
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser("material", parents=[common, sets], help="single-point material path",
                       description="Drive the material of CASE along a homogeneous path; "
                                   "writes DIR/material.csv and DIR/material.png.")
    p.add_argument("case", metavar="CASE", help="TOML case file (its [material] is used)")
    p.add_argument("--path", choices=("uniaxial", "hydrostatic", "shear"), required=True,
                   help="uniaxial stress, F = lambda I, or simple shear")
    p.add_argument("--strain", type=float, required=True,
                   help="final ln(lambda_z), ln(lambda) or shear gamma (negative = compression)")
    p.add_argument("--steps", type=int, default=100, help="increments (default 100)")
    p.add_argument("--out", metavar="DIR", help="output directory (default "
                                                "results/<name>-material)")
    p.set_defaults(func=cmd_material)
    return parser


def _attach_number(argv: list[str], option: str = "--strain") -> list[str]:
    """``--strain -5e-2`` as ``--strain=-5e-2``: argparse reads a value after an option
    as a number only in the forms -5 and -0.05, and takes -5e-2 for an option."""
    out = []
    for arg in argv:
        # argparse also takes an unambiguous prefix, e.g. --stra
        if out and len(out[-1]) > 4 and option.startswith(out[-1]) and arg.startswith("-"):
            try:
                float(arg)
            except ValueError:
                pass
            else:
                out[-1] = f"{option}={arg}"
                continue
        out.append(arg)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (never raises for invalid input)."""
    try:
        script = argv is None and Path(sys.argv[0]).name == "foamfe"
        parser = build_parser("foamfe" if script else "python -m compare")
        args = parser.parse_args(_attach_number(sys.argv[1:] if argv is None else list(argv)))
    except SystemExit as e:  # --help (0) or a usage error (2)
        return int(e.code or 0) if not isinstance(e.code, str) else EXIT_INPUT
    configure_logging(getattr(args, "quiet", False))
    from foamfe.case import CaseError
    from foamfe.memory import recycle_freed_memory

    recycle_freed_memory()   # each iteration's large arrays without fresh page faults

    try:
        return args.func(args)
    except CaseError as e:
        log.error("%s", e)
        return EXIT_INPUT
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

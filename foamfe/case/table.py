"""Reading a hardening table (CSV with a header row; '#' starts a comment line)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .checks import Context

PAIRS = (("eps_a_p", "sigma_c"), ("eps_v_p", "p_c"))
FIELD = "material.hardening.file"


def read_hardening_table(ctx: Context, path: Path, columns: tuple[str, str] | None
                         ) -> tuple[tuple[str, str], tuple[float, ...], tuple[float, ...]]:
    """Columns and values (strain, stress) of a hardening table.

    Checks: the file exists and is readable, the header names the requested pair of
    columns (or exactly one of ``PAIRS`` when ``columns`` is None), at least two rows,
    values finite, strain strictly increasing, stress > 0.
    """
    allowed = ('a CSV file with a header "eps_a_p,sigma_c" or "eps_v_p,p_c", >= 2 rows, '
               "finite values, strictly increasing strain, stress > 0")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ctx.fail(FIELD, f"cannot read {str(path)!r}: {getattr(e, 'strerror', e) or e}",
                       allowed) from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ctx.fail(FIELD, f"{path.name} has no header row", allowed)
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    if columns is None:
        found = [p for p in PAIRS if set(p) <= set(header)]
        if len(found) != 1:
            raise ctx.fail(FIELD, f"{path.name}: header {header} does not name exactly one "
                                  "pair of columns", allowed)
        columns = found[0]
    missing = [c for c in columns if c not in header]
    if missing:
        raise ctx.fail(FIELD, f"{path.name}: header {header} lacks {missing}", allowed)
    ia, ib = header.index(columns[0]), header.index(columns[1])
    strain, stress = [], []
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        try:
            a, b = float(row[ia]), float(row[ib])
        except (IndexError, ValueError):
            raise ctx.fail(FIELD, f"{path.name} line {lineno}: expected two numbers in "
                                  f"columns {list(columns)}, got {row}", allowed) from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ctx.fail(FIELD, f"{path.name} line {lineno}: value not finite", allowed)
        if strain and not a > strain[-1]:
            raise ctx.fail(FIELD, f"{path.name} line {lineno}: {columns[0]} = {a:g} is not "
                                  "greater than the previous row", allowed)
        if not b > 0.0:
            raise ctx.fail(FIELD, f"{path.name} line {lineno}: {columns[1]} = {b:g} "
                                  "is not > 0", allowed)
        strain.append(a)
        stress.append(b)
    if len(strain) < 2:
        raise ctx.fail(FIELD, f"{path.name}: {len(strain)} data row(s)", allowed)
    return tuple(columns), tuple(strain), tuple(stress)

"""Markdown table cells and tables, shared by the reports (report.md, BENCHMARKS.md,
STABILITY.md)."""

from __future__ import annotations

import math
import numbers

import numpy as np

#: what a table shows for a missing value (None or NaN)
MISSING = "–"


def cell(value, spec: str = ".4g") -> str:
    """A table cell: real numbers by ``spec`` (±inf as "inf": a singular matrix's
    condition number, say), integers as they are, booleans as yes/no, lists element by
    element, None and NaN as :data:`MISSING`."""
    if value is None:
        return MISSING
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        value = float(value)
        if math.isnan(value):
            return MISSING
        return format(value, spec) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(cell(v, spec) for v in value) + "]"
    return str(value)


def table(header: list[str], rows: list[list], spec: str = ".4g") -> list[str]:
    """The lines of a Markdown table (and a blank line after it)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c, spec) for c in row) + " |" for row in rows]
    return lines + [""]

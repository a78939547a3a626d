"""Markdown table cells and tables, shared by the reports (report.md, BENCHMARKS.md,
STABILITY.md)."""

from __future__ import annotations

import math

#: what a table shows for a missing or non-finite value
MISSING = "–"


def cell(value, spec: str = ".4g") -> str:
    """A table cell: floats by ``spec``, integers as they are, booleans as yes/no,
    lists element by element, None and non-finite numbers as :data:`MISSING`."""
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return format(value, spec) if math.isfinite(value) else MISSING
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(cell(v, spec) for v in value) + "]"
    return str(value)


def table(header: list[str], rows: list[list], spec: str = ".4g") -> list[str]:
    """The lines of a Markdown table (and a blank line after it)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c, spec) for c in row) + " |" for row in rows]
    return lines + [""]

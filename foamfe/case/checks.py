"""Value checkers for case-file keys and a reader for one TOML table.

A checker is a callable ``value -> normalised value`` that raises
:class:`~foamfe.case.errors.Invalid`; its ``allowed`` attribute describes the
accepted values for the error message. Numbers accept TOML integers and floats
(never booleans) and are returned as ``float``; integers accept only TOML integers.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from typing import Any, Callable

from .errors import CaseError, Invalid

REQUIRED = object()  # sentinel: the key has no default


def show(value: Any) -> str:
    """Short description of a TOML value for error messages."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return f"array of length {len(value)}"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


class Number:
    """A finite real number with optional bounds (gt, ge, lt, le)."""

    def __init__(self, gt=None, ge=None, lt=None, le=None) -> None:
        self.gt, self.ge, self.lt, self.le = gt, ge, lt, le
        parts = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
                 f"< {lt:g}" if lt is not None else "", f"<= {le:g}" if le is not None else ""]
        bounds = " and ".join(p for p in parts if p)
        self.allowed = "a finite number" + (f" {bounds}" if bounds else "")

    def __call__(self, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise Invalid(f"expected a number, got {show(value)}", self.allowed)
        x = float(value)
        if not math.isfinite(x):
            raise Invalid(f"{value!r} is not finite", self.allowed)
        if ((self.gt is not None and not x > self.gt) or (self.ge is not None and not x >= self.ge)
                or (self.lt is not None and not x < self.lt)
                or (self.le is not None and not x <= self.le)):
            raise Invalid(f"{x:g} is out of range", self.allowed)
        return x


class Integer:
    """A TOML integer with optional bounds ge, le (floats such as 2.0 are rejected)."""

    def __init__(self, ge=None, le=None) -> None:
        self.ge, self.le = ge, le
        parts = [f">= {ge}" if ge is not None else "", f"<= {le}" if le is not None else ""]
        bounds = " and ".join(p for p in parts if p)
        self.allowed = "an integer" + (f" {bounds}" if bounds else "")

    def __call__(self, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise Invalid(f"expected an integer, got {show(value)}", self.allowed)
        if (self.ge is not None and value < self.ge) or (self.le is not None and value > self.le):
            raise Invalid(f"{value} is out of range", self.allowed)
        return int(value)


class Boolean:
    """A TOML boolean (true/false)."""

    allowed = "true or false"

    def __call__(self, value: Any) -> bool:
        if not isinstance(value, bool):
            raise Invalid(f"expected a boolean, got {show(value)}", self.allowed)
        return value


class Choice:
    """One string out of a fixed set."""

    def __init__(self, *options: str) -> None:
        self.options = options
        self.allowed = " | ".join(f'"{o}"' for o in options)

    def __call__(self, value: Any) -> str:
        if not isinstance(value, str):
            raise Invalid(f"expected a string, got {show(value)}", self.allowed)
        if value not in self.options:
            close = difflib.get_close_matches(value, self.options, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise Invalid(f"{value!r} is not a valid choice{hint}", self.allowed)
        return value


class Text:
    """A string, optionally matching a regular expression."""

    def __init__(self, pattern: str | None = None, allowed: str = "a string") -> None:
        self.pattern = re.compile(pattern) if pattern else None
        self.allowed = allowed

    def __call__(self, value: Any) -> str:
        if not isinstance(value, str):
            raise Invalid(f"expected a string, got {show(value)}", self.allowed)
        if self.pattern is not None and not self.pattern.fullmatch(value):
            raise Invalid(f"{value!r} is not accepted", self.allowed)
        return value


class AutoOr:
    """The string "auto" or a number accepted by ``number``."""

    def __init__(self, number: Number) -> None:
        self.number = number
        self.allowed = f'"auto" or {number.allowed}'

    def __call__(self, value: Any) -> str | float:
        if value == "auto" and isinstance(value, str):
            return "auto"
        if isinstance(value, str):
            raise Invalid(f"{value!r} is neither \"auto\" nor a number", self.allowed)
        try:
            return self.number(value)
        except Invalid as e:
            raise Invalid(e.message, self.allowed) from None


class Pair:
    """An array of exactly two values, each accepted by ``item``; returns a tuple."""

    def __init__(self, item: Callable[[Any], Any], what: str = "[a, b]") -> None:
        self.item = item
        self.allowed = f"an array {what} of two values, each {item.allowed}"

    def __call__(self, value: Any) -> tuple:
        if not isinstance(value, list) or len(value) != 2:
            raise Invalid(f"expected an array of two values, got {show(value)}", self.allowed)
        try:
            return tuple(self.item(v) for v in value)
        except Invalid as e:
            raise Invalid(e.message, self.allowed) from None


class PairList:
    """An array of at least ``min_len`` pairs of finite numbers; returns a tuple of tuples."""

    def __init__(self, min_len: int = 2) -> None:
        self.min_len = min_len
        self.pair = Pair(Number())
        self.allowed = f"an array of at least {min_len} [R, Z] pairs of finite numbers"

    def __call__(self, value: Any) -> tuple:
        if not isinstance(value, list) or len(value) < self.min_len:
            raise Invalid(f"expected at least {self.min_len} points, got {show(value)}",
                          self.allowed)
        try:
            return tuple(self.pair(v) for v in value)
        except Invalid as e:
            raise Invalid(e.message, self.allowed) from None


class StringPair:
    """An array of exactly two strings out of the given alternatives."""

    def __init__(self, *alternatives: tuple[str, str]) -> None:
        self.alternatives = alternatives
        self.allowed = " or ".join(f'["{a}", "{b}"]' for a, b in alternatives)

    def __call__(self, value: Any) -> tuple[str, str]:
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, str) for v in value)):
            raise Invalid(f"expected an array of two column names, got {show(value)}",
                          self.allowed)
        if tuple(value) not in self.alternatives:
            raise Invalid(f"{value!r} is not a supported pair of columns", self.allowed)
        return tuple(value)


@dataclass(frozen=True)
class Key:
    """One key of a section: its checker, default and documentation."""

    check: Callable[[Any], Any]
    default: Any = REQUIRED
    doc: str = ""


@dataclass
class Context:
    """Where values come from, for error messages.

    Attributes
    ----------
    file : the case file name used in messages.
    overridden : dotted fields set by ``--set`` (the message says so).
    """

    file: str
    overridden: frozenset = frozenset()

    def fail(self, field: str, message: str, allowed: str = "") -> CaseError:
        """The :class:`CaseError` for ``field`` (raise it at the call site)."""
        if field in self.overridden or any(f.startswith(field + ".") for f in self.overridden):
            message += " (set by --set or --vary)"
        return CaseError(self.file, field, message, allowed)


def read_table(ctx: Context, raw: Any, where: str, keys: dict[str, Key]) -> dict[str, Any]:
    """Check one TOML table against ``keys``; fill defaults; reject unknown keys.

    Returns a dict ``name -> normalised value`` for every key of ``keys``.
    """
    if not isinstance(raw, dict):
        raise ctx.fail(where, f"expected a table, got {show(raw)}", f"a TOML table [{where}]")
    for name in raw:
        if name not in keys:
            close = difflib.get_close_matches(name, list(keys), n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ctx.fail(f"{where}.{name}", f"unknown key{hint}",
                           "keys " + ", ".join(keys) if keys else "no keys")
    out = {}
    for name, key in keys.items():
        field = f"{where}.{name}"
        if name not in raw:
            if key.default is REQUIRED:
                raise ctx.fail(field, "missing required key", key.check.allowed)
            out[name] = key.default
            continue
        try:
            out[name] = key.check(raw[name])
        except Invalid as e:
            raise ctx.fail(field, e.message, e.allowed) from None
    return out

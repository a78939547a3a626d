"""Case -> TOML text that parses back to an equal Case."""

from __future__ import annotations

from dataclasses import fields, is_dataclass

from . import model as m


def toml_string(text: str) -> str:
    """A TOML basic string: backslash, quote and control characters escaped."""
    out = []
    for ch in text:
        if ch in ('"', "\\"):
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    """One TOML value: floats by repr (exact round trip), strings escaped."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _body(obj) -> list[str]:
    """``key = value`` lines of a section dataclass (None and non-TOML fields skipped)."""
    lines = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is None or is_dataclass(v) or not f.metadata.get("toml", True):
            continue
        lines.append(f"{f.name} = {toml_value(v)}")
    return lines


def case_to_toml(case: m.Case) -> str:
    """The full case, all defaults made explicit; ``parse_case(case_to_toml(c)) == c``.

    Table files are written as absolute paths, so the text is valid anywhere on this
    machine (e.g. as ``DIR/case.toml`` of a run).
    """
    out = []
    for name in ("case", "geometry", "mesh", "material"):
        out += [f"[{name}]", *_body(getattr(case, name)), ""]
    out += ["[material.hardening]", *_body(case.material.hardening), ""]
    for name in ("boundary", "obstacle"):
        for item in getattr(case, name):
            out += [f"[[{name}]]", *_body(item), ""]
    for name in ("loading", "solver", "contact", "efg", "output"):
        out += [f"[{name}]", *_body(getattr(case, name)), ""]
    return "\n".join(out)

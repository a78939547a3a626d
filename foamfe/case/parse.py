"""TOML text (or a dict) -> validated :class:`~foamfe.case.model.Case`.

Order: syntax, unknown sections and keys, types and ranges key by key, then the
cross-field checks (geometry vs boundaries and obstacles, k range, DOF limit, table
file). Nothing is computed before all of them pass.
"""

from __future__ import annotations

import copy
import difflib
import logging
import math
import re
from pathlib import Path
from typing import Any

from ..compat import tomllib
from . import model as m
from .checks import Context, read_table, show
from .errors import CaseError, Invalid
from .table import read_hardening_table

log = logging.getLogger(__name__)
_TOL = 1e-9  # relative tolerance of the initial-penetration checks


def load_case(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> m.Case:
    """Read, override and validate a case file.

    Parameters
    ----------
    path : the TOML case file; relative table files are resolved against its folder.
    overrides : ``"section.key=value"`` strings (``--set``); the value is a TOML value
        (``1.25``, ``true``, ``"auto"``, ``[1, 2]``), a bare word that is not valid TOML
        is a string; arrays of tables are indexed from 0 (``boundary.1.uz=-2``).

    Raises
    ------
    CaseError : the file is missing or unreadable, not valid TOML, or any value is
        invalid.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError(path, "file", "no such file", "an existing TOML case file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaseError(path, "file", f"cannot read: {e}", "a readable UTF-8 TOML file") from None
    raw = _loads(text, str(path))
    done = apply_overrides(raw, overrides, str(path))
    return parse_case(raw, source=str(path), base_dir=path.resolve().parent, _overridden=done)


def _loads(text: str, source: str) -> dict:
    """tomllib.loads with syntax errors turned into a CaseError naming line and column."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        where = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        field = f"line {where[1]}, column {where[2]}" if where else "syntax"
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg) or "syntax error"
        raise CaseError(source, field, f"invalid TOML: {msg}", "TOML 1.0 syntax") from None


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value, or the bare text as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: keys of which a case gives exactly one: an override of one replaces the file's other
EXCLUSIVE = {"mesh.size": "mesh.divisions", "mesh.divisions": "mesh.size"}


def apply_overrides(raw: dict, overrides, source: str = "<command line>") -> frozenset[str]:
    """Apply ``section.key=value`` overrides in order (:func:`apply_override`); one key
    of an :data:`EXCLUSIVE` pair drops the case's other one, unless that is overridden
    too (then the validation rejects the pair). Returns the dotted fields set."""
    done: set[str] = set()
    for item in overrides:
        field = apply_override(raw, item, source)
        other = EXCLUSIVE.get(field)
        if other is not None and other not in done:
            section, _, name = other.partition(".")
            raw[section].pop(name, None)   # a table: the override just set a key in it
        done.add(field)
    return frozenset(done)


def apply_override(raw: dict, item: str, source: str = "<command line>") -> str:
    """Apply one ``section.key=value`` override to the raw TOML dict in place.

    Returns the dotted field it set. Missing tables on the way are created (the
    validation then rejects unknown sections and keys); array indices must exist.
    """
    key, sep, value = item.partition("=")
    parts = [p.strip() for p in key.strip().split(".")]
    allowed = "section.key=value, e.g. mesh.size=1.25 or boundary.1.uz=-2"
    if not sep or len(parts) < 2 or not all(parts):
        raise CaseError(source, "--set", f"{item!r} is not of the form section.key=value",
                        allowed)
    node: Any = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(parts[:depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise CaseError(source, here, f"--set {item!r}: no entry {part!r} in an array "
                                f"of {len(node)} tables", f"an index 0..{len(node) - 1}")
            part = int(part)
        elif not isinstance(node, dict):
            raise CaseError(source, here, f"--set {item!r}: {'.'.join(parts[:depth])} is "
                            "not a table", allowed)
        if last:
            text = value.strip()
            node[part] = parse_value(text)
            if (not text or text[0] in "[{\"'") and node[part] == text:  # not TOML
                raise CaseError(source, here, f"--set {item!r}: {text!r} is not a TOML "
                                "value", "a TOML value: 1.25, true, \"auto\", [1, 2]")
        else:
            if isinstance(node, dict) and part not in node:
                node[part] = {}
            node = node[part]
    return ".".join(parts)


def parse_case(text_or_dict: str | dict, source: str = "<string>", *,
               base_dir: str | Path | None = None,
               _overridden: frozenset = frozenset()) -> m.Case:
    """Validate a case given as TOML text or as the dict tomllib makes of it.

    ``base_dir`` resolves relative table files (default: the folder of ``source`` if
    it is a file, else the working directory). Raises :class:`CaseError`.
    """
    raw = _loads(text_or_dict, source) if isinstance(text_or_dict, str) \
        else copy.deepcopy(text_or_dict)
    if base_dir is None:
        src = Path(source)
        base_dir = src.resolve().parent if src.is_file() else Path.cwd()
    ctx = Context(source, _overridden)
    for name in raw:
        if name not in m.SECTIONS:
            close = difflib.get_close_matches(name, m.SECTIONS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ctx.fail(name, f"unknown section{hint}", "sections " + ", ".join(m.SECTIONS))
    for required in ("case", "geometry", "mesh"):
        if required not in raw:
            raise ctx.fail(required, "missing required section", f"a [{required}] table")

    info = m.CaseInfo(**read_table(ctx, raw["case"], "case", m.CASE_KEYS))
    geometry = _geometry(ctx, raw["geometry"])
    mesh = _mesh(ctx, raw["mesh"], geometry)
    material = _material(ctx, raw.get("material", {}), Path(base_dir))
    boundary = _boundaries(ctx, raw.get("boundary", []), geometry)
    obstacle = _obstacles(ctx, raw.get("obstacle", []), geometry)
    if not boundary and not obstacle:
        raise ctx.fail("boundary", "the case has neither [[boundary]] nor [[obstacle]] "
                       "entries", "at least one boundary condition or obstacle")
    if not any(any(o.displacement) and _touches(o, geometry) for o in obstacle) and not any(
            b.ur or b.uz or b.pressure for b in boundary):
        raise ctx.fail("boundary", "the case applies no load (every prescribed "
                       "displacement and pressure is zero, and no obstacle reaches the "
                       "body)", "a non-zero ur, uz or pressure, or an obstacle that moves "
                       "onto the body")
    loading = m.Loading(**read_table(ctx, raw.get("loading", {}), "loading", m.LOADING_KEYS))
    if loading.max_steps < loading.steps:
        raise ctx.fail("loading.max_steps", f"{loading.max_steps} < steps = {loading.steps}",
                       "max_steps >= steps")
    if loading.outputs > loading.max_steps:   # each output time ends a step
        raise ctx.fail("loading.outputs", f"{loading.outputs} > max_steps = "
                       f"{loading.max_steps}", "outputs <= max_steps")
    if loading.min_step > 1.0 / loading.steps:
        raise ctx.fail("loading.min_step", f"{loading.min_step:g} > 1/steps = "
                       f"{1.0 / loading.steps:g}", "min_step <= 1/steps")
    if loading.min_step > loading.max_increment:
        raise ctx.fail("loading.min_step", f"{loading.min_step:g} > max_increment = "
                       f"{loading.max_increment:g}", "min_step <= max_increment")
    return m.Case(
        case=info, geometry=geometry, mesh=mesh, material=material, boundary=boundary,
        obstacle=obstacle, loading=loading,
        solver=m.Solver(**read_table(ctx, raw.get("solver", {}), "solver", m.SOLVER_KEYS)),
        contact=m.Contact(**read_table(ctx, raw.get("contact", {}), "contact",
                                       m.CONTACT_KEYS)),
        efg=m.Efg(**read_table(ctx, raw.get("efg", {}), "efg", m.EFG_KEYS)),
        output=m.Output(**read_table(ctx, raw.get("output", {}), "output", m.OUTPUT_KEYS)),
        source=source)


def _kind(ctx: Context, raw: Any, where: str, key: m.Key) -> str:
    """Read the ``kind`` key of a kind-dependent table first."""
    if not isinstance(raw, dict):
        raise ctx.fail(where, f"expected a table, got {show(raw)}", f"a TOML table {where}")
    if "kind" not in raw:
        if key.default is m.REQUIRED:
            raise ctx.fail(f"{where}.kind", "missing required key", key.check.allowed)
        return key.default
    try:
        return key.check(raw["kind"])
    except Invalid as e:
        raise ctx.fail(f"{where}.kind", e.message, e.allowed) from None


def _geometry(ctx: Context, raw: Any) -> m.Geometry:
    kind = _kind(ctx, raw, "geometry", m.GEOMETRY_KIND)
    values = read_table(ctx, raw, "geometry", {"kind": m.GEOMETRY_KIND, **m.GEOMETRY_KINDS[kind]})
    g = m.Geometry(**values)
    if kind == "tube" and not g.inner_radius < g.outer_radius:
        raise ctx.fail("geometry.inner_radius", f"{g.inner_radius:g} is not < outer_radius "
                       f"= {g.outer_radius:g}", "0 < inner_radius < outer_radius")
    return g


def _mesh(ctx: Context, raw: Any, geometry: m.Geometry) -> m.MeshSpec:
    spec = m.MeshSpec(**read_table(ctx, raw, "mesh", m.MESH_KEYS))
    if (spec.size is None) == (spec.divisions is None):
        what = "both size and divisions given" if spec.size is not None else \
            "neither size nor divisions given"
        raise ctx.fail("mesh.size", what, "exactly one of size (mm > 0) or divisions [nr, nz]")
    dofs = spec.estimated_dofs(geometry)
    if dofs > spec.max_dofs:
        field = "mesh.size" if spec.size is not None else "mesh.divisions"
        nr, nz = spec.resolve(geometry)
        raise ctx.fail(field, f"the mesh would have {dofs} DOFs ({nr} x {nz} cells) > "
                       f"max_dofs = {spec.max_dofs}",
                       "a coarser mesh, or a larger mesh.max_dofs")
    return spec


def _material(ctx: Context, raw: Any, base_dir: Path) -> m.MaterialSpec:
    keys = {**m.MATERIAL_KEYS, "hardening": m.Key(lambda v: v, {}, "hardening table")}
    values = read_table(ctx, raw, "material", keys)
    hard_raw = values.pop("hardening")
    kind = _kind(ctx, hard_raw, "material.hardening", m.HARDENING_KIND)
    hk = {"kind": m.HARDENING_KIND, **m.HARDENING_KINDS[kind]}
    h = read_table(ctx, hard_raw, "material.hardening", hk)
    if kind == "table":
        path = Path(h["file"])
        path = (path if path.is_absolute() else base_dir / path).resolve()
        columns, strain, stress = read_hardening_table(ctx, path, h["columns"])
        hard = m.Hardening(kind="table", h=None, s_d=None, eps_d=None, file=str(path),
                           columns=columns, strain=strain, stress=stress)
    else:
        hard = m.Hardening(**h)
    mat = m.MaterialSpec(**values, hardening=hard)
    if not 0.0 < mat.k < 3.0:  # also for hencky: its parameters are the foam's
        raise ctx.fail("material.sigma_c0", f"k = sigma_c0/p_c0 = {mat.k:.4g} is out of "
                       "range", "0 < sigma_c0/p_c0 < 3")
    if mat.model == "hencky":  # elastic: the foam's flow and rate keys do not apply
        for key in ("relaxation_time", "substep_size"):
            if getattr(mat, key) > 0.0:
                raise ctx.fail(f"material.{key}", f"{key} = {getattr(mat, key):g} is a key "
                               "of the crushable foam's plastic flow, but model = 'hencky' "
                               "is elastic", f"{key} = 0, or model = 'crushable_foam'")
        return mat
    if mat.substep_size > 0.0 and mat.relaxation_time > 0.0:
        raise ctx.fail("material.substep_size", "substepping is for the rate-independent "
                       "model, but relaxation_time > 0", "substep_size = 0 where "
                       "relaxation_time > 0")
    if kind == "table" and strain[0] <= 0.0 <= strain[-1]:
        ref = mat.sigma_c0 if columns[0] == "eps_a_p" else mat.p_c0
        at0 = float(_interp(0.0, strain, stress))
        if abs(at0 - ref) > 0.01 * ref:
            log.warning("%s: material.hardening: the table gives %s = %.6g at zero strain, "
                        "but the material section says %.6g", ctx.file, columns[1], at0, ref)
    return mat


def _interp(x: float, xs: tuple, ys: tuple) -> float:
    """Piecewise linear value at x inside the table (for the consistency warning only)."""
    for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
        if x0 <= x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return ys[0]


def _array_of_tables(ctx: Context, raw: Any, where: str) -> list:
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise ctx.fail(where, f"expected an array of tables [[{where}]], got {show(raw)}",
                       f"[[{where}]] tables")
    return raw


def _boundaries(ctx: Context, raw: Any, geometry: m.Geometry) -> tuple[m.Boundary, ...]:
    out, seen = [], {}
    for i, t in enumerate(_array_of_tables(ctx, raw, "boundary")):
        where = f"boundary.{i}"
        b = m.Boundary(**read_table(ctx, t, where, m.BOUNDARY_KEYS))
        if b.where not in geometry.edges:
            raise ctx.fail(f"{where}.where", f"edge {b.where!r} does not exist on a "
                           f"{geometry.kind}", " | ".join(f'"{e}"' for e in geometry.edges))
        if b.ur is None and b.uz is None and b.pressure is None:
            raise ctx.fail(where, "nothing prescribed", "at least one of ur, uz, pressure")
        if b.where == "axis" and b.ur not in (None, 0.0):
            raise ctx.fail(f"{where}.ur", f"{b.ur:g} on the axis", "ur = 0 on the axis")
        if b.where == "axis" and b.pressure is not None:
            raise ctx.fail(f"{where}.pressure", "a pressure on the axis", "no pressure on "
                           "the axis (it has no area)")
        for comp in ("ur", "uz", "pressure"):
            if getattr(b, comp) is not None:
                if (b.where, comp) in seen:
                    raise ctx.fail(f"{where}.{comp}", f"{comp} on {b.where!r} is already set "
                                   f"by boundary.{seen[b.where, comp]}",
                                   "each component once per edge")
                seen[b.where, comp] = i
        out.append(b)
    for edge in sorted({e for e, comp in seen if comp == "pressure"}):  # over all entries
        vertical = edge == "inner" or edge == "outer" and (
            geometry.kind != "frustum" or geometry.radius_bottom == geometry.radius_top)
        fixed = {comp for e, comp in seen if e == edge and comp != "pressure"}
        if fixed == {"ur", "uz"} or edge in ("top", "bottom") and "uz" in fixed \
                or vertical and "ur" in fixed:
            raise ctx.fail(f"boundary.{seen[edge, 'pressure']}.pressure", f"a pressure on "
                           f"{edge!r}, whose normal displacement is prescribed too (it "
                           "would do no work)", "a pressure on an edge free to move along "
                           "its normal")
    return tuple(out)


def _obstacles(ctx: Context, raw: Any, geometry: m.Geometry) -> tuple[m.Obstacle, ...]:
    out = []
    for i, t in enumerate(_array_of_tables(ctx, raw, "obstacle")):
        where = f"obstacle.{i}"
        kind = _kind(ctx, t, where, m.OBSTACLE_KIND)
        keys = {"kind": m.OBSTACLE_KIND, **m.OBSTACLE_COMMON, **m.OBSTACLE_KINDS[kind]}
        values = read_table(ctx, t, where, keys)
        if values["name"] is None:
            values["name"] = f"{kind}{i}"
        if kind == "plate":
            values["normal"] = _unit(ctx, f"{where}.normal", values["normal"])
        o = m.Obstacle(**values)
        _check_obstacle(ctx, where, o, geometry)
        if o.name in {p.name for p in out}:
            raise ctx.fail(f"{where}.name", f"name {o.name!r} is used twice", "unique names")
        out.append(o)
    return tuple(out)


def _unit(ctx: Context, field: str, n: tuple[float, float]) -> tuple[float, float]:
    """Normalised normal; a vector already of unit length is kept bit for bit."""
    length = math.hypot(*n)
    if length == 0.0:
        raise ctx.fail(field, "zero normal", "a nonzero [nR, nZ]")
    if abs(length - 1.0) < 1e-14:
        return n
    return (n[0] / length, n[1] / length)


def _check_obstacle(ctx: Context, where: str, o: m.Obstacle, g: m.Geometry) -> None:
    """Axisymmetry and no initial penetration of the (convex) body outline."""
    corners = g.outline()
    scale = max(g.width, g.height)
    if o.kind in ("sphere", "punch"):
        centre_key = "center" if o.kind == "sphere" else "tip"
        if getattr(o, centre_key)[0] != 0.0:
            raise ctx.fail(f"{where}.{centre_key}", f"R = {getattr(o, centre_key)[0]:g}, "
                           "off the axis", "[0, Z] (axisymmetric obstacles sit on the axis)")
        if o.displacement[0] != 0.0:
            raise ctx.fail(f"{where}.displacement", f"radial motion {o.displacement[0]:g} "
                           f"of a {o.kind} on the axis", "[0, dZ]")
    if o.kind == "plate":
        (pr, pz), (nr, nz) = o.point, o.normal
        worst = min((cr - pr) * nr + (cz - pz) * nz for cr, cz in corners)
        if worst < -_TOL * scale:
            raise ctx.fail(f"{where}.point", f"the plate penetrates the body by {-worst:.4g} "
                           "mm at t = 0 (or its normal points away from the body)",
                           "a plate outside the body with the normal towards it")
    elif o.kind == "sphere":
        d = _outside_distance((0.0, o.center[1]), corners)
        if d < o.radius - _TOL * scale:
            raise ctx.fail(f"{where}.center", f"the sphere penetrates the body at t = 0 "
                           f"(centre {d:.4g} mm from the body, radius {o.radius:g})",
                           "a centre at least one radius away from the body")
    elif o.kind == "punch":
        if not o.fillet < o.radius:
            raise ctx.fail(f"{where}.fillet", f"{o.fillet:g} is not < radius = {o.radius:g}",
                           "0 <= fillet < radius")
        inner = g.inner_radius or 0.0
        if o.radius > inner and o.tip[1] < g.height - _TOL * scale:
            raise ctx.fail(f"{where}.tip", f"the punch face Z = {o.tip[1]:g} is below the top "
                           f"of the body Z = {g.height:g} at t = 0",
                           "a tip at or above the top face")
    elif o.kind == "polyline":
        pts = o.points
        if any(a == b for a, b in zip(pts, pts[1:])):
            raise ctx.fail(f"{where}.points", "two consecutive points coincide",
                           "distinct consecutive points")
    else:  # a kind added to OBSTACLE_KINDS needs its checks here (README, "Extending")
        raise NotImplementedError(f"_check_obstacle: no input checks for kind {o.kind!r}")
    approach = _approach(o, g)
    if approach is not None and approach[0] > 0 and approach[0] >= approach[2] - _TOL * scale:
        raise ctx.fail(f"{where}.displacement", f"a travel of {approach[0]:.4g} mm towards "
                       f"the body, whose far side is {approach[2]:.4g} mm from the "
                       f"{o.kind}'s leading point: it would pass through all of it",
                       "an obstacle that stops inside the body (J -> 0 everywhere long "
                       "before the far side)")


def _approach(o: m.Obstacle, g: m.Geometry) -> tuple[float, float, float] | None:
    """(travel towards the body, the travel at which the obstacle's leading point first
    touches it, the travel at which that point would reach the body's far side) of a
    plate (along its normal, which points at the body) or a sphere or punch (along the
    axis; travel < 0: moving away); None for a polyline and for an axial obstacle
    narrower than a tube's hole, whose approach is not a straight measure."""
    H = g.height
    if o.kind == "plate":
        (pr, pz), (nr, nz) = o.point, o.normal
        depth = [cr * nr + cz * nz - (pr * nr + pz * nz) for cr, cz in g.outline()]
        return o.displacement[0] * nr + o.displacement[1] * nz, min(depth), max(depth)
    if o.kind not in ("sphere", "punch") or o.radius <= (g.inner_radius or 0.0):
        return None
    dz = o.displacement[1]
    if o.kind == "punch":        # it sits above the top face and pushes down
        return -dz, o.tip[1] - H, o.tip[1]
    zc = o.center[1]
    if zc > 0.5 * H:             # from above: its lowest point towards Z = 0
        return -dz, zc - o.radius - H, zc - o.radius
    return dz, -(zc + o.radius), H - (zc + o.radius)    # from below, towards Z = H


def _touches(o: m.Obstacle, g: m.Geometry) -> bool:
    """Whether the obstacle's travel reaches the body (True where that is unknown)."""
    approach = _approach(o, g)
    return approach is None or approach[0] > approach[1]


def _outside_distance(x: tuple[float, float], poly: tuple) -> float:
    """Distance from x to a convex counter-clockwise polygon; negative inside."""
    best, inside = math.inf, True
    for (ar, az), (br, bz) in zip(poly, poly[1:] + poly[:1]):
        er, ez = br - ar, bz - az
        if er * (x[1] - az) - ez * (x[0] - ar) < 0.0:
            inside = False
        s = min(1.0, max(0.0, ((x[0] - ar) * er + (x[1] - az) * ez) / (er * er + ez * ez)))
        best = min(best, math.hypot(x[0] - ar - s * er, x[1] - az - s * ez))
    return -best if inside else best

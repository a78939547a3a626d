"""Typed, frozen description of a case: one dataclass per section of the case file.

Each section has a ``KEYS`` table (key -> checker, default, meaning) that is the
reference for the case-file format; :func:`foamfe.case.parse_case` reads the TOML
against it and then runs the cross-field checks. All lengths are in mm, stresses in
MPa, displacements are the totals reached at pseudo-time t = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .checks import (REQUIRED, AutoOr, Boolean, Choice, Integer, Invalid, Key, Number, Pair,
                     PairList, StringPair, Text)

POS = Number(gt=0.0)
NUM = Number()

# ---------------------------------------------------------------- [case]
CASE_KEYS = {
    "name": Key(Text(r"[A-Za-z0-9][A-Za-z0-9_.-]*", "letters, digits, '_', '.', '-' "
                     "(it names the results directory)"), REQUIRED,
                "case name; the default output directory is results/<name>"),
    "description": Key(Text(), "", "free text: what the case is and how it was chosen"),
}


@dataclass(frozen=True)
class CaseInfo:
    """``[case]``: name (required) and description (default "")."""

    name: str
    description: str = ""


# ---------------------------------------------------------------- [geometry]
GEOMETRY_KINDS = {
    "cylinder": {"radius": Key(POS, doc="outer radius (mm)"),
                 "height": Key(POS, doc="height (mm)")},
    "frustum": {"radius_bottom": Key(POS, doc="radius at Z = 0 (mm)"),
                "radius_top": Key(POS, doc="radius at Z = height (mm)"),
                "height": Key(POS, doc="height (mm)")},
    "tube": {"inner_radius": Key(POS, doc="inner radius (mm), < outer_radius"),
             "outer_radius": Key(POS, doc="outer radius (mm)"),
             "height": Key(POS, doc="height (mm)")},
}
GEOMETRY_KIND = Key(Choice(*GEOMETRY_KINDS), REQUIRED, "body shape in the R-Z half plane")
GEOMETRY_EDGES = {"cylinder": ("axis", "bottom", "top", "outer"),
                  "frustum": ("axis", "bottom", "top", "outer"),
                  "tube": ("inner", "bottom", "top", "outer")}


@dataclass(frozen=True)
class Geometry:
    """``[geometry]``: the body, 0 <= Z <= height; all dimensions required, in mm.

    kind "cylinder" (radius, height) | "frustum" (radius_bottom, radius_top, height) |
    "tube" (inner_radius < outer_radius, height). Keys of other kinds are None.
    """

    kind: str
    height: float
    radius: float | None = None
    radius_bottom: float | None = None
    radius_top: float | None = None
    inner_radius: float | None = None
    outer_radius: float | None = None

    @property
    def edges(self) -> tuple[str, ...]:
        """Names of the boundary edges this body has."""
        return GEOMETRY_EDGES[self.kind]

    @property
    def width(self) -> float:
        """Largest radial extent of the body (mm), used to turn mesh.size into nr."""
        if self.kind == "cylinder":
            return self.radius
        if self.kind == "frustum":
            return max(self.radius_bottom, self.radius_top)
        return self.outer_radius - self.inner_radius

    def outline(self) -> tuple[tuple[float, float], ...]:
        """Corners (R, Z) of the (convex) body outline, counter-clockwise."""
        h = self.height
        if self.kind == "cylinder":
            return ((0.0, 0.0), (self.radius, 0.0), (self.radius, h), (0.0, h))
        if self.kind == "frustum":
            return ((0.0, 0.0), (self.radius_bottom, 0.0), (self.radius_top, h), (0.0, h))
        return ((self.inner_radius, 0.0), (self.outer_radius, 0.0),
                (self.outer_radius, h), (self.inner_radius, h))


# ---------------------------------------------------------------- [mesh]
MESH_KEYS = {
    "size": Key(POS, None, "target TRI6 cell size (mm); nr = ceil(width/size), "
                           "nz = ceil(height/size); give size or divisions, not both"),
    "divisions": Key(Pair(Integer(ge=1), "[nr, nz]"), None,
                     "cells across (radially) and along (axially) the body"),
    "grading": Key(Pair(POS, "[gr, gz]"), (1.0, 1.0),
                   "geometric ratio last/first interval as in foamfe.geometry.graded: "
                   "< 1 refines towards the outer wall / the top, > 1 towards the axis "
                   "(inner wall) / the bottom"),
    "max_dofs": Key(Integer(ge=1), 400000, "reject meshes with more DOFs, "
                                           "2 (2 nr + 1)(2 nz + 1)"),
}


@dataclass(frozen=True)
class MeshSpec:
    """``[mesh]``: size (mm) or divisions [nr, nz] (exactly one), grading [1, 1],
    max_dofs 400000."""

    size: float | None = None
    divisions: tuple[int, int] | None = None
    grading: tuple[float, float] = (1.0, 1.0)
    max_dofs: int = 400000

    def resolve(self, geometry: Geometry) -> tuple[int, int]:
        """Cell counts (nr, nz): the divisions, or ceil(extent / size)."""
        if self.divisions is not None:
            return self.divisions
        # the small allowance keeps 25/2.5 at 10 despite round-off
        nr = max(1, math.ceil(geometry.width / self.size - 1e-9))
        nz = max(1, math.ceil(geometry.height / self.size - 1e-9))
        return nr, nz

    def estimated_dofs(self, geometry: Geometry) -> int:
        """DOFs of the structured TRI6 mesh: 2 (2 nr + 1)(2 nz + 1)."""
        nr, nz = self.resolve(geometry)
        return 2 * (2 * nr + 1) * (2 * nz + 1)


# ---------------------------------------------------------------- [material]
MATERIAL_KEYS = {
    "model": Key(Choice("crushable_foam", "hencky"), "crushable_foam",
                 "crushable_foam (elastoplastic) or hencky (elastic only)"),
    "E_matrix": Key(POS, 928.092, "Young's modulus of the solid matrix E_M (MPa)"),
    "c": Key(POS, 1.0, "prefactor in E = c E_M (rho*)^gamma"),
    "gamma": Key(Number(ge=0.0), 1.54, "density exponent in E = c E_M (rho*)^gamma"),
    "rho_rel": Key(Number(gt=0.0, le=1.0), 0.049, "initial relative density rho*_0"),
    "nu": Key(Number(ge=0.0, lt=0.5), 0.25, "elastic Poisson ratio"),
    "nu_p": Key(Number(gt=-1.0, le=0.5), 0.0, "plastic Poisson ratio (flow potential)"),
    "sigma_c0": Key(POS, 0.082034, "initial uniaxial compressive yield stress (MPa)"),
    "p_c0": Key(POS, 0.040470, "initial hydrostatic compressive yield stress (MPa); "
                               "0 < k = sigma_c0/p_c0 < 3"),
    "k_t": Key(Number(ge=0.0), 0.10, "p_t / p_c0, hydrostatic tensile strength ratio "
                                     "(any k_t >= 0, SPEC.md; with 0 a plastic trial "
                                     "state at p <= 0 has no return, the apex tau = 0 "
                                     "is not implemented, and fails the step)"),
    "p_c_min_fraction": Key(Number(gt=0.0, lt=1.0), 0.05, "floor p_c >= fraction * p_c0"),
    "relaxation_time": Key(Number(ge=0.0), 0.0,
                           "Duvaut-Lions relaxation time eta, in units of the load history "
                           "(t in [0, 1]); 0 = rate-independent, as in SPEC.md"),
    "substep_size": Key(Number(ge=0.0), 0.0,
                        "largest increment of t in one return: plastic points of a step "
                        "dt return in ceil(dt / substep_size) equal substeps of F, with "
                        "the chained consistent tangent; 0 = one return per step; "
                        "rate-independent only"),
    "max_substeps": Key(Integer(ge=1), 32, "the most substeps of one return"),
}
HARDENING_KIND = Key(Choice("analytic", "table"), "analytic", "hardening law")
HARDENING_KINDS = {
    "analytic": {"h": Key(Number(ge=0.0), 0.05, "plateau slope h (MPa)"),
                 "s_d": Key(Number(ge=0.0), 0.002, "densification stress s_d (MPa)"),
                 "eps_d": Key(POS, 0.25, "densification strain scale eps_d")},
    "table": {"file": Key(Text(r".+", "a CSV file name (relative to the case file)"),
                          REQUIRED, "CSV table with a header row, '#' comments allowed"),
              "columns": Key(StringPair(("eps_a_p", "sigma_c"), ("eps_v_p", "p_c")), None,
                             "the two columns to read; default: the pair in the header")},
}


@dataclass(frozen=True)
class Hardening:
    """``[material.hardening]``: the hardening law of p_c.

    kind "analytic": sigma_c(eps) = sigma_c0 + h eps + s_d (exp(eps/eps_d) - 1), defaults
    h = 0.05 MPa, s_d = 0.002 MPa, eps_d = 0.25 (illustrative, not experimental data).
    kind "table": ``file`` (resolved to an absolute path), ``columns`` (eps_a_p, sigma_c)
    (uniaxial curve) or (eps_v_p, p_c); ``strain`` and ``stress`` hold the table values.
    """

    kind: str = "analytic"
    h: float | None = 0.05
    s_d: float | None = 0.002
    eps_d: float | None = 0.25
    file: str | None = None
    columns: tuple[str, str] | None = None
    strain: tuple[float, ...] = field(default=(), metadata={"toml": False})
    stress: tuple[float, ...] = field(default=(), metadata={"toml": False})


@dataclass(frozen=True)
class MaterialSpec:
    """``[material]``: every key defaults to the documented reading of SPEC.md (the
    defaults live once, in ``MATERIAL_KEYS``)."""

    model: str = MATERIAL_KEYS["model"].default
    E_matrix: float = MATERIAL_KEYS["E_matrix"].default
    c: float = MATERIAL_KEYS["c"].default
    gamma: float = MATERIAL_KEYS["gamma"].default
    rho_rel: float = MATERIAL_KEYS["rho_rel"].default
    nu: float = MATERIAL_KEYS["nu"].default
    nu_p: float = MATERIAL_KEYS["nu_p"].default
    sigma_c0: float = MATERIAL_KEYS["sigma_c0"].default
    p_c0: float = MATERIAL_KEYS["p_c0"].default
    k_t: float = MATERIAL_KEYS["k_t"].default
    p_c_min_fraction: float = MATERIAL_KEYS["p_c_min_fraction"].default
    relaxation_time: float = MATERIAL_KEYS["relaxation_time"].default
    substep_size: float = MATERIAL_KEYS["substep_size"].default
    max_substeps: int = MATERIAL_KEYS["max_substeps"].default
    hardening: Hardening = Hardening()

    @property
    def k(self) -> float:
        """Shape ratio k = sigma_c0 / p_c0."""
        return self.sigma_c0 / self.p_c0

    @property
    def p_t(self) -> float:
        """Hydrostatic tensile strength p_t = k_t p_c0 (MPa)."""
        return self.k_t * self.p_c0

    @property
    def alpha(self) -> float:
        """Ellipse aspect alpha = 3k / sqrt((3 k_t + k)(3 - k))."""
        k = self.k
        return 3.0 * k / math.sqrt((3.0 * self.k_t + k) * (3.0 - k))


# ---------------------------------------------------------------- [[boundary]]
BOUNDARY_KEYS = {
    "where": Key(Choice("axis", "bottom", "top", "outer", "inner"), REQUIRED,
                 "named edge (must exist for the geometry)"),
    "ur": Key(NUM, None, "prescribed radial displacement at t = 1 (mm), scaled by t"),
    "uz": Key(NUM, None, "prescribed axial displacement at t = 1 (mm), scaled by t"),
    "pressure": Key(NUM, None, "follower pressure at t = 1 (MPa, positive pushes on "
                               "the body), scaled by t"),
}


@dataclass(frozen=True)
class Boundary:
    """``[[boundary]]``: conditions on one edge; at least one of ur, uz, pressure."""

    where: str
    ur: float | None = None
    uz: float | None = None
    pressure: float | None = None


# ---------------------------------------------------------------- [[obstacle]]
OBSTACLE_COMMON = {
    "displacement": Key(Pair(NUM, "[dR, dZ]"), (0.0, 0.0),
                        "rigid motion reached at t = 1 (mm)"),
    "friction": Key(Number(ge=0.0), 0.0, "Coulomb friction coefficient"),
    "name": Key(Text(r"[A-Za-z0-9_.-]+", "letters, digits, '_', '.', '-'"), None,
                "label in outputs; default kind + index, e.g. plate0"),
}
OBSTACLE_KINDS = {
    "plate": {"point": Key(Pair(NUM, "[R, Z]"), doc="a point of the plate (mm)"),
              "normal": Key(Pair(NUM, "[nR, nZ]"), doc="nonzero normal pointing towards "
                                                       "the body (normalised on reading)")},
    "sphere": {"center": Key(Pair(NUM, "[0, Z]"), doc="centre on the axis (mm)"),
               "radius": Key(POS, doc="sphere radius (mm)")},
    "punch": {"radius": Key(POS, doc="punch radius (mm)"),
              "fillet": Key(Number(ge=0.0), 0.0, "edge fillet radius (mm), < radius"),
              "tip": Key(Pair(NUM, "[0, Z]"), doc="centre of the flat face, on the axis")},
    "polyline": {"points": Key(PairList(2), doc="vertices [[R, Z], ...] (mm)"),
                 "side": Key(Choice("left", "right"), "left",
                             "side of the direction of travel the body lies on")},
}
OBSTACLE_KIND = Key(Choice(*OBSTACLE_KINDS), REQUIRED, "rigid obstacle shape")


@dataclass(frozen=True)
class Obstacle:
    """``[[obstacle]]``: a rigid obstacle; keys of other kinds are None."""

    kind: str
    name: str
    displacement: tuple[float, float] = (0.0, 0.0)
    friction: float = 0.0
    point: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None
    center: tuple[float, float] | None = None
    radius: float | None = None
    fillet: float | None = None
    tip: tuple[float, float] | None = None
    points: tuple[tuple[float, float], ...] | None = None
    side: str | None = None


# ---------------------------------------------------------------- solution controls
LOADING_KEYS = {
    "steps": Key(Integer(ge=1), 20, "initial number of increments"),
    "adaptive": Key(Boolean(), True, "grow/cut back the increment"),
    "outputs": Key(Integer(ge=1), 10, "number of field snapshots"),
    "max_steps": Key(Integer(ge=1), 2000, "give up after this many increments; >= steps"),
    "min_step": Key(Number(gt=0.0, le=1.0), 1e-6, "smallest increment of t; "
                                                  "<= 1/steps"),
    "growth": Key(Number(ge=1.0), 1.5, "increment growth factor after easy convergence"),
    "cutback": Key(Number(gt=0.0, lt=1.0), 0.5, "increment factor after a failure"),
    "max_increment": Key(Number(gt=0.0, le=1.0), 1.0, "largest increment of t (1: no "
                         "limit); bounds the step-size error of the path-dependent "
                         "plasticity and friction"),
}


@dataclass(frozen=True)
class Loading:
    """``[loading]``: pseudo-time stepping controls."""

    steps: int = 20
    adaptive: bool = True
    outputs: int = 10
    max_steps: int = 2000
    min_step: float = 1e-6
    growth: float = 1.5
    cutback: float = 0.5
    max_increment: float = 1.0


SOLVER_KEYS = {
    "tol": Key(POS, 1e-6, "residual norm relative to the reaction norm"),
    "max_iter": Key(Integer(ge=1), 25, "Newton iterations per increment"),
    "linear_solver": Key(Choice("auto", "superlu", "pardiso"), "auto",
                         "sparse LU solver (the tangent is non-symmetric)"),
    "line_search": Key(Boolean(), True, "backtracking line search in Newton"),
    "stabilization": Key(Number(ge=0.0), 0.0, "viscous stabilization factor zeta "
                         "(0: off): pseudo-viscous force zeta (E0/L^2) M du/dt for cases "
                         "that lose stability locally; changes the answer, reported"),
    "tangent_every": Key(Integer(ge=1), 1, "assemble and factorize a new tangent every k "
                         "Newton iterations, reusing the factors in between while they halve "
                         "the residual (modified Newton; 1: full Newton)"),
    "krylov_reuse": Key(Integer(ge=0), 0, "keep the LU factors as the preconditioner of a "
                        "Krylov solve (pardiso's CGS, else GMRES) of later tangents, "
                        "factorizing anew after a solve that needed more than this many "
                        "iterations (0: factorize every tangent)"),
    "stabilization_adaptive": Key(Boolean(), True, "apply the stabilization only after "
                                  "three failed attempts of a step, halving it after each "
                                  "easy step"),
}


@dataclass(frozen=True)
class Solver:
    """``[solver]``: global Newton controls."""

    tol: float = 1e-6
    max_iter: int = 25
    linear_solver: str = "auto"
    line_search: bool = True
    stabilization: float = 0.0
    stabilization_adaptive: bool = True
    tangent_every: int = 1
    krylov_reuse: int = 0


CONTACT_KEYS = {
    "penalty_normal": Key(AutoOr(POS), "auto", "normal penalty eps_N (N/mm^3) or auto"),
    "penalty_tangential": Key(AutoOr(POS), "auto", "tangential penalty eps_T (N/mm^3) "
                                                   "or auto"),
    "tol_gap": Key(POS, 1e-2, "penetration tolerance of the augmentations (mm)"),
    "max_augmentations": Key(Integer(ge=1), 20, "augmented Lagrangian updates per step"),
}


@dataclass(frozen=True)
class Contact:
    """``[contact]``: augmented Lagrangian contact controls."""

    penalty_normal: str | float = "auto"
    penalty_tangential: str | float = "auto"
    tol_gap: float = 1e-2
    max_augmentations: int = 20


class _CellRule(Integer):
    """7 s^2 points per cell: the 7-point rule on s^2 sub-triangles, s = 1..4."""

    def __init__(self) -> None:
        super().__init__(ge=7, le=112)
        self.allowed = "7, 28, 63 or 112 (the 7-point rule on 1, 4, 9 or 16 sub-triangles)"

    def __call__(self, value: Any) -> int:
        value = super().__call__(value)
        if value not in (7, 28, 63, 112):
            raise Invalid(f"{value} is not 7 s^2 for s = 1..4", self.allowed)
        return value


EFG_KEYS = {
    "basis": Key(Choice("linear", "quadratic"), "quadratic", "MLS basis (m = 3 or 6)"),
    "weight": Key(Choice("quartic"), "quartic", "MLS weight function"),
    "support_factor": Key(POS, 1.5, "influence factor s in r_I = s max|x_I - x_i|"),
    "quadrature": Key(_CellRule(), 7, "points per background cell (7: the FEM's rule; 28, 63, "
                      "112 on sub-triangles, for accuracy on smooth problems)"),
    "edge_quadrature": Key(Integer(ge=1, le=16), 3, "Gauss points per boundary edge (loads, "
                           "constraints, contact, VCI boundary terms)"),
    "penalty": Key(AutoOr(POS), "auto", "EBC penalty eps_u or auto"),
    "tol_constraint": Key(POS, 1e-6, "relative EBC violation tolerance"),
    "integration": Key(Choice("vci", "gauss"), "vci",
                       "background integration: the 7-point rule with variationally "
                       "consistent test gradients (vci, passes the patch test) or plain"),
    "vci_order": Key(AutoOr(Integer(ge=0, le=3)), "auto",
                     "order of the VCI correction monomials: auto (the basis order - 1) "
                     "or 0..3; one more gives the linear basis its optimal Lame rate and "
                     "cuts the quadratic basis' Lame L2 error tenfold, but slows Newton in "
                     "contact"),
}


@dataclass(frozen=True)
class Efg:
    """``[efg]``: Element-Free Galerkin settings."""

    basis: str = "quadratic"
    weight: str = "quartic"
    support_factor: float = 1.5
    quadrature: int = 7
    edge_quadrature: int = 3
    penalty: str | float = "auto"
    tol_constraint: float = 1e-6
    integration: str = "vci"
    vci_order: str | int = "auto"


OUTPUT_KEYS = {
    "checkpoint_every": Key(Integer(ge=0), 5, "write a restart checkpoint every N "
                                              "converged steps (0: never)"),
    "fields": Key(Boolean(), True, "write field snapshots (fields.xdmf / .pvd)"),
}


@dataclass(frozen=True)
class Output:
    """``[output]``: what is written besides the curves."""

    checkpoint_every: int = 5
    fields: bool = True


SECTIONS = ("case", "geometry", "mesh", "material", "boundary", "obstacle", "loading",
            "solver", "contact", "efg", "output")


@dataclass(frozen=True)
class Case:
    """A validated case. ``source`` (the file it came from) is not compared."""

    case: CaseInfo
    geometry: Geometry
    mesh: MeshSpec
    material: MaterialSpec = MaterialSpec()
    boundary: tuple[Boundary, ...] = ()
    obstacle: tuple[Obstacle, ...] = ()
    loading: Loading = Loading()
    solver: Solver = Solver()
    contact: Contact = Contact()
    efg: Efg = Efg()
    output: Output = Output()
    source: str = field(default="<string>", compare=False)

    @property
    def name(self) -> str:
        return self.case.name

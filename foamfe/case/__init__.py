"""Case files: TOML -> validated frozen dataclasses, and the objects built from them.

>>> from foamfe.case import parse_case
>>> c = parse_case('''
... [case]
... name = "demo"
... [geometry]
... kind = "cylinder"
... radius = 25
... height = 50
... [mesh]
... size = 5
... [[boundary]]
... where = "bottom"
... uz = 0
... [[boundary]]
... where = "top"
... uz = -2
... ''')
>>> c.mesh.resolve(c.geometry), c.geometry.radius
((5, 10), 25.0)
"""

from .build import build_hardening, build_material, build_mesh, foam_parameters
from .errors import CaseError
from .model import (Boundary, Case, CaseInfo, Contact, Efg, Geometry, Hardening, Loading,
                    MaterialSpec, MeshSpec, Obstacle, Output, Solver)
from .parse import apply_override, apply_overrides, load_case, parse_case, parse_value
from .writer import case_to_toml

__all__ = [
    "CaseError", "load_case", "parse_case", "case_to_toml", "build_material", "build_mesh",
    "build_hardening", "foam_parameters", "apply_override", "apply_overrides", "parse_value",
    "Case", "CaseInfo", "Geometry", "MeshSpec", "MaterialSpec", "Hardening", "Boundary",
    "Obstacle", "Loading", "Solver", "Contact", "Efg", "Output",
]

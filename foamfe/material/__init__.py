"""The constitutive package: crushable foam with volumetric hardening at finite strain.

Pure numpy, vectorised over points, no knowledge of meshes. See SPEC.md §1.
"""

from .base import F_COMPONENTS, SYM_COMPONENTS, Material, MaterialState, MaterialUpdate
from .foam import CrushableFoam, Hencky
from .hardening import (AnalyticHardening, Hardening, TableHardening, analytic_hardening,
                        pc_from_sigma, sigma_from_pc, table_hardening)
from .parameters import FoamParameters
from .analytic import hydrostatic_solution, uniaxial_stress_solution
from .paths import PATHS, run_path
from .localization import acoustic_quartic, ellipticity
from .neohooke import NeoHooke

__all__ = [
    "F_COMPONENTS", "SYM_COMPONENTS", "Material", "MaterialState", "MaterialUpdate",
    "CrushableFoam", "Hencky", "FoamParameters", "Hardening", "AnalyticHardening",
    "TableHardening", "analytic_hardening", "table_hardening", "pc_from_sigma", "sigma_from_pc",
    "run_path", "PATHS", "uniaxial_stress_solution", "hydrostatic_solution",
    "acoustic_quartic", "ellipticity", "NeoHooke",
]

"""foamfe — the shared mechanics core and the scikit-fem TRI6 solver.

Finite-strain crushable-foam plasticity (:mod:`foamfe.material`), the point-set
contract shared by FEM and EFG (:mod:`foamfe.points`), assembly, contact and the
Newton solver. Import direction: ``compare -> efg -> foamfe``, never back.
"""

__version__ = "0.1.0"

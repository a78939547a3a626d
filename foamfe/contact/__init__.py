"""Rigid obstacles, unilateral contact (augmented Lagrangian) and Coulomb friction.

Typical use by a solver, per obstacle and boundary point set::

    pair = ContactPair(obstacle, points, *auto_penalty(E, h))
    resp = pair.evaluate(u, t)            # tractions f and tangent K = df/dx
    r_c, K_c = pair.assemble(resp, ndofs)  # residual -= r_c, tangent -= K_c
    ...                                    # after Newton converged:
    if pair.augment(resp, tol_gap): pair.commit(resp)  # else re-solve the step
    resp.load                              # the load on the curve (N, over 2 pi)
"""

from .assembly import ContactPair, assemble, current_positions, facet_size
from .laws import (ContactResponse, SlipHistory, augmentation_converged, auto_penalty,
                   contact_response, normal_rate, update_multipliers)
from .obstacles import Obstacle, Plate, Polyline, Projection, Punch, Sphere

__all__ = [
    "ContactPair", "ContactResponse", "Obstacle", "Plate", "Polyline", "Projection",
    "Punch", "SlipHistory", "Sphere", "assemble", "augmentation_converged",
    "auto_penalty", "contact_response", "current_positions", "facet_size",
    "normal_rate", "update_multipliers",
]

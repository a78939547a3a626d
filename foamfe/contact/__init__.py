"""Rigid obstacles, unilateral contact (augmented Lagrangian) and Coulomb friction.

The solver sees each obstacle as one boundary term, :class:`foamfe.contact.term.ContactTerm`
(built by :func:`~foamfe.contact.term.contact_terms` from a case): ``evaluate`` gives
the tractions and their tangent at the boundary points, the shared assembly scatters
them, ``augment`` runs the Uzawa updates after a converged Newton solve, and
``commit`` / ``rollback`` keep the multipliers and the friction history of the last
converged step. The laws (:mod:`.laws`), the obstacles' projections (:mod:`.obstacles`)
and a compiled response (:mod:`.kernel`) are below it; :class:`ContactPair` holds a
term's state, and with :func:`assemble` (a plain COO assembly) it is the reference the
tests check the tangent with.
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

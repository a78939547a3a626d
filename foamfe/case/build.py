"""Objects of the core built from a validated case: the mesh and the material."""

from __future__ import annotations

import numpy as np

from .model import Case


def build_mesh(case: Case):
    """The structured TRI6 mesh (:class:`foamfe.geometry.Mesh6`) of the case.

    nr, nz from ``mesh.divisions`` or ceil(width / size), ceil(height / size);
    grading as in :func:`foamfe.geometry.graded`.
    """
    from foamfe import geometry as geo

    g = case.geometry
    nr, nz = case.mesh.resolve(g)
    gr, gz = case.mesh.grading
    if g.kind == "cylinder":
        return geo.cylinder(g.radius, g.height, nr, nz, gr, gz)
    if g.kind == "frustum":
        return geo.frustum(g.radius_bottom, g.radius_top, g.height, nr, nz, gr, gz)
    return geo.tube(g.inner_radius, g.outer_radius, g.height, nr, nz, gr, gz)


def foam_parameters(case: Case):
    """:class:`foamfe.material.FoamParameters` of the case's material section."""
    from foamfe.material import FoamParameters

    s = case.material
    return FoamParameters(E_matrix=s.E_matrix, c=s.c, gamma=s.gamma, rho_rel=s.rho_rel,
                          nu=s.nu, nu_p=s.nu_p, sigma_c0=s.sigma_c0, p_c0=s.p_c0,
                          k_t=s.k_t, p_c_min_fraction=s.p_c_min_fraction)


def build_hardening(case: Case, params=None):
    """The hardening law: analytic (h, s_d, eps_d) or the table, as in the case."""
    from foamfe.material import analytic_hardening, table_hardening

    params = foam_parameters(case) if params is None else params
    h = case.material.hardening
    if h.kind == "analytic":
        return analytic_hardening(params, h=h.h, s_d=h.s_d, eps_d=h.eps_d)
    a, b = np.asarray(h.strain), np.asarray(h.stress)
    if h.columns == ("eps_v_p", "p_c"):
        return table_hardening(params, eps_v_p=a, p_c=b)
    return table_hardening(params, eps_a_p=a, sigma_c=b)


def build_material(case: Case):
    """The material of the case: ``CrushableFoam(params, hardening)`` or ``Hencky(params)``."""
    from foamfe.material import CrushableFoam, Hencky

    params = foam_parameters(case)
    if case.material.model == "hencky":
        return Hencky(params)
    return CrushableFoam(params, build_hardening(case, params),
                         relaxation_time=case.material.relaxation_time,
                         substep_size=case.material.substep_size,
                         max_substeps=case.material.max_substeps)

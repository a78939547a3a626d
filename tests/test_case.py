"""Case files: loading, defaults, types, cross checks, overrides, round trip, builders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foamfe.case import (CaseError, apply_override, build_mesh, case_to_toml, load_case,
                         parse_case, parse_value)

ROOT = Path(__file__).resolve().parents[1]
CASE_FILES = sorted((ROOT / "cases").rglob("*.toml"))

MINIMAL = """
[case]
name = "mini"
[geometry]
kind = "cylinder"
radius = 25
height = 50
[mesh]
size = 2.5
[[boundary]]
where = "bottom"
uz = 0
[[boundary]]
where = "top"
uz = -1
"""


def error_of(text: str, source: str = "case.toml", **kw) -> CaseError:
    with pytest.raises(CaseError) as info:
        parse_case(text, source=source, **kw)
    return info.value


def test_there_are_case_files():
    names = {p.name for p in CASE_FILES}
    assert {"uniaxial_compression.toml", "cone_slice.toml", "indentation.toml",
            "homogeneous_compression.toml", "lame_tube.toml", "hertz_sphere.toml",
            "table_hardening.toml", "hydrostatic_compression.toml"} <= names


@pytest.mark.parametrize("path", CASE_FILES, ids=lambda p: p.name)
def test_every_case_file_loads_round_trips_and_meshes(path):
    case = load_case(path)
    text = case_to_toml(case)
    again = parse_case(text)
    assert again == case
    assert case_to_toml(again) == text  # the writer is a fixed point
    mesh = build_mesh(case)
    assert mesh.ndofs == case.mesh.estimated_dofs(case.geometry) <= case.mesh.max_dofs
    # the mesh spans the body: 0 <= Z <= H, R up to the largest radius
    R, Z = mesh.nodes.T
    g = case.geometry
    assert Z.min() == pytest.approx(0.0, abs=1e-12) and Z.max() == pytest.approx(g.height)
    assert R.max() == pytest.approx(max(r for r, _ in g.outline()))
    assert R.min() == pytest.approx(min(r for r, _ in g.outline()), abs=1e-12)


def test_presentation_cases_use_the_documented_material_reading():
    for name in ("uniaxial_compression", "cone_slice", "indentation"):
        m = load_case(ROOT / "cases" / f"{name}.toml").material
        assert (m.E_matrix, m.rho_rel, m.gamma, m.nu, m.nu_p, m.sigma_c0, m.p_c0, m.k_t) == \
            (928.092, 0.049, 1.54, 0.25, 0.0, 0.082034, 0.040470, 0.10)
        assert m.k == pytest.approx(0.082034 / 0.040470)


def test_uniaxial_default_mesh_is_moderate():
    case = load_case(ROOT / "cases" / "uniaxial_compression.toml")
    assert case.mesh.resolve(case.geometry) == (10, 20)  # 25/2.5 and 50/2.5 exactly


def test_defaults_of_a_minimal_case():
    c = parse_case(MINIMAL)
    assert c.geometry.radius == 25.0 and isinstance(c.geometry.radius, float)
    assert c.mesh.grading == (1.0, 1.0) and c.mesh.max_dofs == 400000
    assert c.material.model == "crushable_foam" and c.material.hardening.kind == "analytic"
    assert (c.material.hardening.h, c.material.hardening.s_d, c.material.hardening.eps_d) == \
        (0.05, 0.002, 0.25)
    assert c.material.p_c_min_fraction == 0.05
    assert c.material.relaxation_time == 0.0  # rate-independent, as in SPEC.md
    assert (c.loading.steps, c.loading.adaptive, c.loading.outputs, c.loading.max_steps,
            c.loading.min_step, c.loading.growth, c.loading.cutback,
            c.loading.max_increment) == (20, True, 10, 2000, 1e-6, 1.5, 0.5, 1.0)
    assert (c.solver.tol, c.solver.max_iter, c.solver.linear_solver, c.solver.line_search) == \
        (1e-6, 25, "auto", True)
    assert (c.contact.penalty_normal, c.contact.penalty_tangential, c.contact.tol_gap,
            c.contact.max_augmentations) == ("auto", "auto", 1e-2, 20)
    assert (c.efg.basis, c.efg.weight, c.efg.support_factor, c.efg.quadrature,
            c.efg.penalty, c.efg.tol_constraint) == ("quadratic", "quartic", 1.5, 7, "auto", 1e-6)
    assert (c.output.checkpoint_every, c.output.fields) == (5, True)


def test_error_message_format_names_file_field_and_allowed():
    e = error_of(MINIMAL.replace("size = 2.5", "size = -1"))
    assert (e.file, e.field) == ("case.toml", "mesh.size")
    assert str(e) == "case.toml: mesh.size: -1 is out of range; allowed: a finite number > 0"


@pytest.mark.parametrize("old,new,field", [
    ("radius = 25", "radius = true", "geometry.radius"),        # bool is not a number
    ("radius = 25", 'radius = "25"', "geometry.radius"),
    ("size = 2.5", "sise = 2.5", "mesh.sise"),                  # typo
    ('kind = "cylinder"', 'kind = "cylindre"', "geometry.kind"),
    ("radius = 25\n", "", "geometry.radius"),                   # missing required
    ('where = "bottom"', 'where = "inner"', "boundary.0.where"),  # no inner on a cylinder
    ("uz = 0", "", "boundary.0"),                                # nothing prescribed
    ("size = 2.5", "size = 2.5\ndivisions = [2, 2]", "mesh.size"),
    ("size = 2.5", "divisions = [2.0, 2]", "mesh.divisions"),    # float where int expected
    ("size = 2.5", "size = 0.01", "mesh.size"),                  # > max_dofs
    ("size = 2.5", "size = nan", "mesh.size"),
])
def test_rejections_name_the_field(old, new, field):
    assert old in MINIMAL
    e = error_of(MINIMAL.replace(old, new, 1))
    assert e.field == field, str(e)


def test_a_case_without_a_load_is_rejected():
    e = error_of(MINIMAL.replace("uz = -1", "uz = 0.0"))
    assert e.field == "boundary" and "no load" in e.message
    moving = '[[obstacle]]\nkind = "plate"\npoint = [0, 50]\nnormal = [0, -1]\n'
    assert error_of(MINIMAL.replace("uz = -1", "uz = 0") + moving
                    + "displacement = [0, 0]\n").field == "boundary"
    assert parse_case(MINIMAL.replace("uz = -1", "uz = 0") + moving
                      + "displacement = [0, -1]\n").obstacle[0].displacement == (0.0, -1.0)
    assert parse_case(MINIMAL.replace("uz = -1", "pressure = 0.01")).boundary[1].pressure == 0.01


def test_a_pressure_that_can_do_no_work_is_rejected():
    both = MINIMAL.replace("uz = -1", "uz = -1\npressure = 0.01")   # top: uz and pressure
    assert error_of(both).field == "boundary.1.pressure"
    side = MINIMAL + '[[boundary]]\nwhere = "outer"\nur = 0\npressure = 0.01\n'
    assert error_of(side).field == "boundary.2.pressure"
    split = MINIMAL + '[[boundary]]\nwhere = "top"\npressure = 0.01\n'   # in two entries
    assert error_of(split).field == "boundary.2.pressure"
    # on a cone's inclined wall ur alone leaves the pressure work to do
    cone = MINIMAL.replace('kind = "cylinder"\nradius = 25', 'kind = "frustum"\n'
                           'radius_bottom = 25\nradius_top = 15')
    ok = parse_case(cone + '[[boundary]]\nwhere = "outer"\nur = 0\npressure = 0.01\n')
    assert ok.boundary[2].pressure == 0.01


def test_an_obstacle_travel_through_the_whole_body_is_rejected():
    base = MINIMAL.replace("uz = -1", "ur = 0")   # a 50 mm high cylinder

    def through(obstacle: str, d: str) -> bool:
        text = base + obstacle + f"displacement = {d}\n"
        try:
            parse_case(text)
        except CaseError as e:
            assert e.field == "obstacle.0.displacement", str(e)
            return True
        return False

    plate = '[[obstacle]]\nkind = "plate"\npoint = [0, 52]\nnormal = [0, -1]\n'  # 2 mm gap
    assert through(plate, "[0, -52]") and not through(plate, "[0, -51.5]")
    assert not through(plate, "[-100, -3]")     # sliding along the plate
    # an obstacle that never reaches the body applies no load (the only "load" here)
    for d in ("[0, 100]", "[-100, -1]"):        # moving away; sliding 1 mm short of it
        assert error_of(base + plate + f"displacement = {d}\n").field == "boundary"
    sphere = '[[obstacle]]\nkind = "sphere"\ncenter = [0, 61]\nradius = 10\n'  # 1 mm gap
    assert through(sphere, "[0, -51]") and not through(sphere, "[0, -50.5]")
    assert error_of(base + sphere + "displacement = [0, 100]\n").field == "boundary"
    below = '[[obstacle]]\nkind = "sphere"\ncenter = [0, -10]\nradius = 10\n'
    assert through(below, "[0, 50]") and not through(below, "[0, 49]")
    punch = '[[obstacle]]\nkind = "punch"\ntip = [0, 50]\nradius = 5\n'
    assert through(punch, "[0, -50]") and not through(punch, "[0, -49]")


def test_typo_gets_a_suggestion():
    e = error_of(MINIMAL.replace("size = 2.5", "sise = 2.5"))
    assert "did you mean 'size'" in str(e)
    e = error_of(MINIMAL + "[solvr]\ntol = 1e-8\n")
    assert e.field == "solvr" and "did you mean 'solver'" in str(e)


def test_int_accepted_as_float_float_rejected_as_int_bool_rejected():
    c = parse_case(MINIMAL + "[loading]\ngrowth = 2\n")
    assert c.loading.growth == 2.0 and type(c.loading.growth) is float
    e = error_of(MINIMAL + "[loading]\nsteps = 20.0\n")
    assert e.field == "loading.steps" and "integer" in e.message
    e = error_of(MINIMAL + "[solver]\ntol = false\n")
    assert e.field == "solver.tol" and "boolean" in e.message
    e = error_of(MINIMAL + "[solver]\nmax_iter = true\n")
    assert e.field == "solver.max_iter"


def test_material_ranges_and_k():
    base = MINIMAL + "[material]\n"
    for line, field in [("sigma_c0 = 0.13", "material.sigma_c0"),   # k = 3.2
                        ("nu = 0.5", "material.nu"), ("nu_p = -1", "material.nu_p"),
                        ("rho_rel = 1.2", "material.rho_rel"), ("k_t = -0.1", "material.k_t"),
                        ("p_c_min_fraction = 0", "material.p_c_min_fraction"),
                        ("relaxation_time = -1e-3", "material.relaxation_time"),
                        ("substep_size = -0.01", "material.substep_size"),
                        ("max_substeps = 0", "material.max_substeps"),
                        ("relaxation_time = 1e-3\nsubstep_size = 0.01", "material.substep_size"),
                        ('model = "elastic"', "material.model"), ("gamma = -1", "material.gamma")]:
        assert error_of(base + line + "\n").field == field, line
    assert parse_case(base + "nu_p = 0.5\nsigma_c0 = 0.12\n").material.k == pytest.approx(0.12 / 0.04047)
    assert parse_case(base + "k_t = 1.5\n").material.k_t == 1.5   # SPEC: any k_t >= 0


def test_elastic_model_rejects_plastic_keys():
    """model = 'hencky' is elastic: a relaxation time or substeps would be silently
    ignored (and the report would claim a regularized model), so they are errors. Its
    parameters are the foam's, so k = sigma_c0/p_c0 is checked as for the foam (the
    material could not be built otherwise), and a valid case builds."""
    from foamfe.case import build_material

    base = MINIMAL + '[material]\nmodel = "hencky"\n'
    for key in ("relaxation_time = 1e-3", "substep_size = 0.01"):
        e = error_of(base + key + "\n")
        assert e.field == "material." + key.split()[0] and "hencky" in e.message, key
    assert error_of(base + "sigma_c0 = 0.13\n").field == "material.sigma_c0"
    assert type(build_material(parse_case(base))).__name__ == "Hencky"


def test_geometry_kinds_and_edges():
    tube = MINIMAL.replace('kind = "cylinder"\nradius = 25', 'kind = "tube"\ninner_radius = 5\n'
                           'outer_radius = 25')
    c = parse_case(tube)
    assert c.geometry.edges == ("inner", "bottom", "top", "outer") and c.geometry.width == 20.0
    assert c.mesh.resolve(c.geometry) == (8, 20)
    assert error_of(tube.replace("inner_radius = 5", "inner_radius = 30")).field == \
        "geometry.inner_radius"
    assert error_of(tube.replace('where = "bottom"', 'where = "axis"')).field == "boundary.0.where"
    assert error_of(tube.replace("inner_radius = 5", "radius = 5")).field == "geometry.radius"
    fr = MINIMAL.replace('kind = "cylinder"\nradius = 25', 'kind = "frustum"\nradius_bottom = 60\n'
                         'radius_top = 30').replace("height = 50", "height = 120")
    c = parse_case(fr)
    assert c.geometry.width == 60.0 and c.mesh.resolve(c.geometry) == (24, 48)


def test_boundary_rules():
    two = MINIMAL + '[[boundary]]\nwhere = "bottom"\nuz = 1\n'
    e = error_of(two)
    assert e.field == "boundary.2.uz" and "boundary.0" in e.message
    assert error_of(MINIMAL + '[[boundary]]\nwhere = "axis"\nur = 0.5\n').field == "boundary.2.ur"
    ok = parse_case(MINIMAL.replace("uz = -1", "pressure = 0.01\nur = 0"))
    assert ok.boundary[1].pressure == 0.01 and ok.boundary[1].uz is None


def test_needs_a_boundary_or_obstacle():
    text = MINIMAL.split("[[boundary]]")[0]
    assert error_of(text).field == "boundary"


PLATE = '[[obstacle]]\nkind = "plate"\npoint = [0, 50]\nnormal = [0, -2]\ndisplacement = [0, -5]\n'


def test_plate_normal_is_normalised_and_penetration_rejected():
    c = parse_case(MINIMAL + PLATE)
    o = c.obstacle[0]
    assert o.normal == (0.0, -1.0) and o.name == "plate0" and o.friction == 0.0
    assert error_of(MINIMAL + PLATE.replace("[0, -2]", "[0, 2]")).field == "obstacle.0.point"
    assert error_of(MINIMAL + PLATE.replace("[0, 50]", "[0, 49]")).field == "obstacle.0.point"
    assert error_of(MINIMAL + PLATE.replace("[0, -2]", "[0, 0]")).field == "obstacle.0.normal"
    slanted = parse_case(MINIMAL + PLATE.replace("[0, -2]", "[-3, -4]").replace("[0, 50]", "[25, 50]"))
    assert slanted.obstacle[0].normal == (-0.6, -0.8)  # touches the corner (25, 50)
    e = error_of(MINIMAL + PLATE.replace("[0, -2]", "[3, -4]").replace("[0, 50]", "[25, 50]"))
    assert e.field == "obstacle.0.point" and "15 mm" in e.message  # corner (0, 50) is 15 mm in
    assert error_of(MINIMAL + PLATE + PLATE.replace("[0, 50]", "[0, 60]").replace(
        'kind = "plate"', 'kind = "plate"\nname = "plate0"')).field == "obstacle.1.name"


def test_sphere_and_punch_rules():
    sphere = '[[obstacle]]\nkind = "sphere"\ncenter = [0, 60]\nradius = 10\n'
    assert parse_case(MINIMAL + sphere).obstacle[0].radius == 10.0  # touching is fine
    assert error_of(MINIMAL + sphere.replace("[0, 60]", "[0, 59]")).field == "obstacle.0.center"
    assert error_of(MINIMAL + sphere.replace("[0, 60]", "[1, 60]")).field == "obstacle.0.center"
    assert error_of(MINIMAL + sphere + "displacement = [1, -1]\n").field == \
        "obstacle.0.displacement"
    punch = '[[obstacle]]\nkind = "punch"\nradius = 10\nfillet = 2\ntip = [0, 50]\n'
    assert parse_case(MINIMAL + punch).obstacle[0].fillet == 2.0
    assert error_of(MINIMAL + punch.replace("fillet = 2", "fillet = 10")).field == "obstacle.0.fillet"
    assert error_of(MINIMAL + punch.replace("[0, 50]", "[0, 40]")).field == "obstacle.0.tip"
    assert error_of(MINIMAL + punch.replace("radius = 10", "center = [0, 1]")).field == \
        "obstacle.0.center"  # a key of another kind is unknown here
    poly = '[[obstacle]]\nkind = "polyline"\npoints = [[0, 51], [30, 51]]\n'
    assert parse_case(MINIMAL + poly).obstacle[0].side == "left"
    assert error_of(MINIMAL + poly.replace("[[0, 51], [30, 51]]", "[[0, 51]]")).field == \
        "obstacle.0.points"
    assert error_of(MINIMAL + poly + 'side = "up"\n').field == "obstacle.0.side"


def test_loading_cross_checks():
    assert error_of(MINIMAL + "[loading]\nsteps = 50\nmax_steps = 10\n").field == "loading.max_steps"
    assert error_of(MINIMAL + "[loading]\nsteps = 50\nmin_step = 0.1\n").field == "loading.min_step"
    assert error_of(MINIMAL + "[loading]\ncutback = 1\n").field == "loading.cutback"
    assert error_of(MINIMAL + "[loading]\nmax_increment = 0\n").field == "loading.max_increment"
    assert error_of(MINIMAL + "[loading]\nmax_increment = 1e-7\n").field == "loading.min_step"
    assert error_of(MINIMAL + "[loading]\nsteps = 5\nmax_steps = 10\noutputs = 11\n"
                    ).field == "loading.outputs"


def test_auto_or_number():
    c = parse_case(MINIMAL + "[contact]\npenalty_normal = 1e4\npenalty_tangential = 1000\n"
                   '[efg]\npenalty = "auto"\n')
    assert (c.contact.penalty_normal, c.contact.penalty_tangential, c.efg.penalty) == \
        (1e4, 1000.0, "auto")
    assert error_of(MINIMAL + '[contact]\npenalty_normal = "big"\n').field == "contact.penalty_normal"
    assert error_of(MINIMAL + "[contact]\npenalty_normal = 0\n").field == "contact.penalty_normal"
    assert error_of(MINIMAL + "[efg]\nquadrature = 3\n").field == "efg.quadrature"
    assert error_of(MINIMAL + "[efg]\nquadrature = 30\n").field == "efg.quadrature"
    assert error_of(MINIMAL + "[efg]\nedge_quadrature = 0\n").field == "efg.edge_quadrature"
    c = parse_case(MINIMAL + "[efg]\nquadrature = 63\nedge_quadrature = 12\n")
    assert (c.efg.quadrature, c.efg.edge_quadrature) == (63, 12)


def test_syntax_error_names_line_and_column():
    e = error_of(MINIMAL + "[mesh\n")
    assert e.field.startswith("line ") and "column" in e.field and "invalid TOML" in e.message


def test_mesh_divisions_and_grading_reach_the_mesh():
    c = parse_case(MINIMAL.replace("size = 2.5", "divisions = [4, 6]\ngrading = [3.0, 0.5]"))
    mesh = build_mesh(c)
    R = np.unique(np.round(mesh.nodes[: mesh.nvertices, 0], 12))
    Z = np.unique(np.round(mesh.nodes[: mesh.nvertices, 1], 12))
    hr, hz = np.diff(R), np.diff(Z)
    assert (len(hr), len(hz)) == (4, 6) and R[-1] == 25.0 and Z[-1] == 50.0
    # foamfe.geometry.graded: last interval / first interval = ratio
    assert hr[-1] / hr[0] == pytest.approx(3.0) and hz[-1] / hz[0] == pytest.approx(0.5)


# ---------------------------------------------------------------- overrides
def test_overrides(tmp_path):
    src = ROOT / "cases" / "uniaxial_compression.toml"
    c = load_case(src, ["mesh.size=1.25", "efg.support_factor=2", "boundary.1.uz=-2",
                        "obstacle.0.friction=0.2", "efg.penalty=auto", "mesh.grading=[1, 2]",
                        "material.hardening.h=0.1", 'case.description="x y"'])
    assert c.mesh.size == 1.25 and c.efg.support_factor == 2.0
    assert c.boundary[1].uz == -2.0 and c.obstacle[0].friction == 0.2
    assert c.efg.penalty == "auto" and c.mesh.grading == (1.0, 2.0)
    assert c.material.hardening.h == 0.1 and c.case.description == "x y"
    with pytest.raises(CaseError) as e:
        load_case(src, ["boundary.7.uz=1"])
    assert e.value.field == "boundary.7"
    with pytest.raises(CaseError) as e:
        load_case(src, ["mesh.size"])
    assert e.value.field == "--set"
    with pytest.raises(CaseError) as e:
        load_case(src, ["mesh.size=fine"])
    assert e.value.field == "mesh.size" and "--set" in str(e.value)
    for bad in ("material.k_t=[1,", 'case.description="x', "mesh.size="):
        with pytest.raises(CaseError) as e:
            load_case(src, [bad])
        assert "is not a TOML value" in str(e.value), bad
    with pytest.raises(CaseError) as e:            # a section only --set names
        load_case(src, ["foo.bar=1"])
    assert e.value.field == "foo" and "set by --set" in str(e.value)


def test_a_mesh_override_replaces_the_other_mesh_key():
    src = ROOT / "cases" / "verify" / "lame_tube.toml"      # gives divisions
    assert load_case(src, ["mesh.size=2"]).mesh.divisions is None
    assert load_case(src, ["mesh.size=2"]).mesh.size == 2.0
    sized = ROOT / "cases" / "uniaxial_compression.toml"    # gives size
    assert load_case(sized, ["mesh.divisions=[2, 4]"]).mesh.size is None
    with pytest.raises(CaseError) as e:                     # both from the command line
        load_case(src, ["mesh.size=2", "mesh.divisions=[2, 4]"])
    assert e.value.field == "mesh.size" and "--set" in str(e.value)


def test_parse_value():
    assert parse_value("1.25") == 1.25 and parse_value("3") == 3 and parse_value("true") is True
    assert parse_value('"auto"') == "auto" and parse_value("auto") == "auto"
    assert parse_value("[1, 2]") == [1, 2] and parse_value("superlu") == "superlu"
    raw = {"boundary": [{"where": "axis"}]}
    assert apply_override(raw, "boundary.0.ur=0") == "boundary.0.ur" and raw["boundary"][0]["ur"] == 0


# ---------------------------------------------------------------- tables
def test_table_hardening_case_reads_the_csv():
    c = load_case(ROOT / "cases" / "verify" / "table_hardening.toml")
    h = c.material.hardening
    assert h.kind == "table" and h.columns == ("eps_a_p", "sigma_c") and Path(h.file).is_absolute()
    eps, sig = np.array(h.strain), np.array(h.stress)
    # the example table samples the analytic default curve (6 decimals)
    ref = 0.082034 + 0.05 * eps + 0.002 * (np.exp(eps / 0.25) - 1.0)
    assert np.max(np.abs(sig - ref)) <= 5e-7 and len(eps) >= 20


@pytest.mark.parametrize("content,what", [
    ("eps_a_p,sigma_c\n0,0.08\n", "row"),
    ("eps_a_p,sigma_c\n0,0.08\n0,0.09\n", "greater"),
    ("eps_a_p,sigma_c\n0,0.08\n0.1,-0.09\n", "> 0"),
    ("eps_a_p,sigma_c\n0,0.08\n0.1,abc\n", "numbers"),
    ("eps_a_p,sigma_c\n0,0.08\n0.1,inf\n", "finite"),
    ("strain,stress\n0,0.08\n0.1,0.09\n", "pair"),
    ("# only a comment\n", "header"),
])
def test_bad_tables(tmp_path, content, what):
    (tmp_path / "h.csv").write_text(content)
    text = MINIMAL + '[material.hardening]\nkind = "table"\nfile = "h.csv"\n'
    e = error_of(text, source=str(tmp_path / "c.toml"), base_dir=tmp_path)
    assert e.field == "material.hardening.file" and what in e.message, str(e)


def test_table_columns_inferred_and_missing_file(tmp_path):
    (tmp_path / "h.csv").write_text("# p_c table\neps_v_p, p_c\n0, 0.04047\n0.5, 0.06\n")
    text = MINIMAL + '[material.hardening]\nkind = "table"\nfile = "h.csv"\n'
    c = parse_case(text, base_dir=tmp_path)
    assert c.material.hardening.columns == ("eps_v_p", "p_c")
    assert c.material.hardening.stress == (0.04047, 0.06)
    e = error_of(text.replace("h.csv", "nope.csv"), base_dir=tmp_path)
    assert e.field == "material.hardening.file" and "cannot read" in e.message
    e = error_of(text + 'h = 0.1\n', base_dir=tmp_path)
    assert e.field == "material.hardening.h"  # analytic keys do not belong to a table
    assert parse_case(case_to_toml(c)) == c


# ---------------------------------------------------------------- material builder
def test_build_material_matches_the_case():
    from foamfe.case import build_hardening, build_material, foam_parameters

    c = load_case(ROOT / "cases" / "uniaxial_compression.toml")
    params = foam_parameters(c)
    assert params.k == pytest.approx(c.material.k) and params.alpha == pytest.approx(c.material.alpha)
    mat = build_material(c)
    assert type(mat).__name__ == "CrushableFoam"
    E = mat.youngs_modulus(np.array([0.049]))
    assert E[0] == pytest.approx(928.092 * 0.049 ** 1.54)
    hard = build_hardening(c)
    assert float(hard.p_c(np.array([0.0]))[0]) == pytest.approx(0.040470, rel=1e-9)
    # the table case reproduces the analytic curve at the table points (6-digit table)
    t = load_case(ROOT / "cases" / "verify" / "table_hardening.toml")
    ht = build_hardening(t)
    e = np.array(t.material.hardening.strain)
    assert np.allclose(ht.sigma_c(e), hard.sigma_c(e), rtol=1e-5)
    lame = build_material(load_case(ROOT / "cases" / "verify" / "lame_tube.toml"))
    assert type(lame).__name__ == "Hencky"


# ---------------------------------------------------------------- property-based round trip
from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=150, deadline=None)
@given(description=st.text(max_size=40),
       nu=st.floats(0.0, 0.5, exclude_max=True),
       growth=st.floats(1.0, 1e3),
       friction=st.floats(0.0, 10.0),
       steps=st.integers(1, 500),
       slope=st.floats(-1.0, 1.0), nz=st.floats(-10.0, -0.1),
       penalty=st.one_of(st.just("auto"), st.floats(1e-3, 1e9)))
def test_round_trip_property(description, nu, growth, friction, steps, slope, nz, penalty):
    """Valid inputs survive the round trip exactly; a tilted plate above the top face
    (|nR| <= |nZ|, so it clears the corner (25, 50)) is accepted and normalised."""
    normal = (slope * abs(nz), nz)
    raw = {"case": {"name": "p", "description": description},
           "geometry": {"kind": "cylinder", "radius": 25.0, "height": 50.0},
           "mesh": {"size": 5.0},
           "material": {"nu": nu},
           "boundary": [{"where": "bottom", "uz": 0.0}],
           "obstacle": [{"kind": "plate", "point": [0.0, 50.0 + 25.0], "normal": list(normal),
                         "friction": friction, "displacement": [0.0, -30.0]}],  # reaches
           "loading": {"growth": growth, "steps": steps, "min_step": 1e-7},
           "contact": {"penalty_normal": penalty}}
    c = parse_case(raw)
    assert math_isclose(sum(x * x for x in c.obstacle[0].normal), 1.0)
    assert parse_case(case_to_toml(c)) == c


def math_isclose(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-12


def test_efg_vci_order_reaches_the_discretization():
    """efg.vci_order = 2 is passed on: the test gradients differ from the default
    (order 1) ones, and "auto" gives the default."""
    from compare.run import build_discretization

    base = ROOT / "cases" / "verify" / "efg_lame_tube.toml"
    grads = {}
    for order in ("auto", "1", "2"):
        case = load_case(base, overrides=[f"efg.vci_order={order}" if order != "auto"
                                          else 'efg.vci_order="auto"'])
        disc = build_discretization(case, build_mesh(case), "efg")
        grads[order] = disc.volume.dN_dR_test
    np.testing.assert_array_equal(grads["auto"], grads["1"])
    assert np.abs(grads["2"] - grads["1"]).max() > 1e-6


def test_efg_quadrature_keys_reach_the_discretization():
    """efg.quadrature = 28 and efg.edge_quadrature = 5 give 28 volume points per cell
    and 5 boundary points per edge (the defaults 7 and 3 are the FEM's points)."""
    from compare.run import build_discretization

    base = ROOT / "cases" / "verify" / "efg_lame_tube.toml"
    for overrides, (nv, nb) in (([], (7, 3)),
                                (["efg.quadrature=28", "efg.edge_quadrature=5"], (28, 5))):
        case = load_case(base, overrides=overrides)
        mesh = build_mesh(case)
        disc = build_discretization(case, mesh, "efg")
        assert disc.volume.group == nv and disc.volume.size == nv * len(mesh.cells)
        assert all(b.group == nb and b.size == nb * len(mesh.edges[name])
                   for name, b in disc.boundary.items())


def test_an_obstacle_kind_without_input_checks_fails_loudly():
    """A kind added to OBSTACLE_KINDS but not to _check_obstacle would run unchecked
    (a start inside the body, a travel through it): the parser refuses it instead."""
    from types import SimpleNamespace

    from foamfe.case.parse import _check_obstacle

    geometry = parse_case(MINIMAL).geometry
    cone = SimpleNamespace(kind="cone", displacement=(0.0, -1.0))
    with pytest.raises(NotImplementedError, match="no input checks for kind 'cone'"):
        _check_obstacle(None, "obstacle.0", cone, geometry)

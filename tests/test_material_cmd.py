"""``python -m compare material``: CSV columns, agreement with known answers, figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compare import cli
from compare.material_cmd import write_csv, yield_ellipse
from foamfe.case import build_hardening, load_case

ROOT = Path(__file__).resolve().parents[1]
UNIAXIAL = ROOT / "cases" / "uniaxial_compression.toml"
LAME = ROOT / "cases" / "verify" / "lame_tube.toml"
COLUMNS = "strain,stress,p,q,eps_v_p,rho_rel"


def test_yield_ellipse_lies_on_the_surface():
    alpha, p_t, p_c = 1.3, 0.004, 0.05
    p, q = yield_ellipse(alpha, p_t, p_c, n=101)
    assert np.max(np.abs(q ** 2 / alpha ** 2 + (p + p_t) * (p - p_c))) <= 1e-15
    assert p.min() == pytest.approx(-p_t) and p.max() == pytest.approx(p_c) and q.min() >= 0
    # the apex is at p_0 = (p_c - p_t)/2 with q = alpha (p_c + p_t)/2
    assert q.max() == pytest.approx(alpha * (p_c + p_t) / 2)


def test_write_csv_exact_columns_full_precision(tmp_path):
    x = np.array([0.0, -1 / 3, -2 / 3])
    res = {c: x * (i + 1) for i, c in enumerate(COLUMNS.split(","))}
    res["extra"] = x  # not written: the columns are exactly the contract
    write_csv(tmp_path / "material.csv", res)
    d = read(tmp_path)
    assert list(d) == COLUMNS.split(",")
    assert all(np.array_equal(d[c], res[c]) for c in d)


def read(out: Path) -> dict[str, np.ndarray]:
    lines = (out / "material.csv").read_text().splitlines()
    assert lines[0] == COLUMNS  # exactly these columns, in this order, no comment prefix
    data = np.loadtxt(out / "material.csv", delimiter=",", skiprows=1, ndmin=2)
    return dict(zip(COLUMNS.split(","), data.T))


@pytest.fixture(scope="module")
def uniaxial(tmp_path_factory):
    out = tmp_path_factory.mktemp("uniaxial")
    rc = cli.main(["material", str(UNIAXIAL), "--path", "uniaxial", "--strain", "-1.0",
                   "--steps", "100", "--out", str(out), "--quiet"])
    assert rc == 0
    return out, read(out)


def test_csv_columns_and_rows(uniaxial):
    out, d = uniaxial
    assert d["strain"][0] == 0.0 and d["strain"][-1] == pytest.approx(-1.0, rel=1e-12)
    assert np.all(np.diff(d["strain"]) < 0)  # monotone compression, one row per increment
    assert (out / "material.png").stat().st_size > 10_000


def test_uniaxial_agrees_with_the_semi_analytic_solution(uniaxial):
    from foamfe.material import analytic
    from foamfe.case import foam_parameters

    _, d = uniaxial
    case = load_case(UNIAXIAL)
    params = foam_parameters(case)
    sol = analytic.uniaxial_stress_solution(params, build_hardening(case), d["strain"])
    ref = np.asarray(sol["stress"], dtype=float)
    err = np.max(np.abs(d["stress"] - ref)) / np.max(np.abs(ref))
    assert err <= 1e-8, err


def test_uniaxial_nu_p_zero_stress_is_the_hardening_curve(uniaxial):
    """SPEC 7: with nu_p = 0 the axial Kirchhoff stress equals sigma_c(eps_a_p), and
    eps_v_p = eps_a_p; the state stays uniaxial (p = -stress/3, q = |stress|)."""
    _, d = uniaxial
    hard = build_hardening(load_case(UNIAXIAL))
    plastic = d["eps_v_p"] > 1e-6
    assert plastic.sum() > 50
    sig = hard.sigma_c(d["eps_v_p"][plastic])
    assert np.allclose(-d["stress"][plastic], sig, rtol=1e-8, atol=0)
    assert np.allclose(d["p"], -d["stress"] / 3, rtol=1e-10, atol=1e-14)
    assert np.allclose(d["q"], np.abs(d["stress"]), rtol=1e-10, atol=1e-14)
    # rho* = rho0 / J grows under compaction
    assert d["rho_rel"][0] == pytest.approx(0.049) and d["rho_rel"][-1] > 0.049


def test_hydrostatic_and_elastic_shear(tmp_path):
    out = tmp_path / "hyd"
    assert cli.main(["material", str(UNIAXIAL), "--path", "hydrostatic", "--strain", "-3e-1",
                     "--steps", "60", "--out", str(out), "--quiet"]) == 0   # -3e-1: a number
    d = read(out)
    assert np.allclose(d["stress"], -d["p"], rtol=1e-10, atol=1e-14)
    assert np.max(np.abs(d["q"])) <= 1e-9 * np.max(np.abs(d["p"]))
    out = tmp_path / "shear"
    assert cli.main(["material", str(LAME), "--path", "shear", "--strain", "0.01",
                     "--steps", "5", "--out", str(out), "--quiet"]) == 0
    d = read(out)
    E = 928.092 * 0.049 ** 1.54
    G = E / 2.5
    # small simple shear of the elastic Hencky solid: tau_rz ~ G gamma
    assert d["stress"][-1] == pytest.approx(G * 0.01, rel=1e-3)
    assert np.all(d["eps_v_p"] == 0.0)


def test_a_failed_path_keeps_the_increments_that_converged(tmp_path):
    """Uniaxial stress to ln 50: the lateral equilibrium fails near full density; the
    command exits 1 (stopped early) and material.csv holds the converged increments."""
    import csv

    out = tmp_path / "m"
    assert cli.main(["material", str(UNIAXIAL), "--path", "uniaxial", "--strain", "-50",
                     "--out", str(out), "--quiet"]) == 1
    with open(out / "material.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert 2 <= len(rows) < 101
    strain = [float(r["strain"]) for r in rows]
    assert strain[0] == 0.0 and all(b < a for a, b in zip(strain, strain[1:]))
    assert all(np.isfinite(float(r["stress"])) for r in rows)

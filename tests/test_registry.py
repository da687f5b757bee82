"""Bad input in case files: one clear error per problem, all at once, nothing run."""

import math

import pytest

from vtxo_validate.cases.registry import load_registry, select
from vtxo_validate.cases.schema import TEMPLATE
from vtxo_validate.cli import main
from vtxo_validate.errors import RegistryError


def _write(d, name, text):
    p = d / name
    p.write_text(text)
    return p


def _problems(d):
    with pytest.raises(RegistryError) as ei:
        load_registry(d)
    return ei.value.problems


def test_template_is_valid(tmp_path):
    _write(tmp_path, "a.toml", TEMPLATE)
    (c,) = load_registry(tmp_path)
    assert c.case_id == "my-family-gto"
    assert c.elements["ecc"] == pytest.approx(35386 / 48942)


@pytest.mark.parametrize("old,new,key,fix", [
    ("inc_deg = 0.0", "inc_deg = 0.0\ninc_dge = 1.0", "inc_dge", "did you mean `inc_deg`?"),
    ('perigee_radius_km = 6778.0        # or sma_km + ecc\napogee_radius_km = 42164.0',
     "sma_km = 24000.0\necc = 1.2", "ecc", "0 <= ecc < 1"),
    ("perigee_radius_km = 6778.0", "perigee_radius_km = 6000.0", "perigee_radius_km", "inside the Earth"),
    ("separation_km = [0.1, 0.0, 0.0]", "separation_km = [0.0, 0.0, 0.0]", "separation_km", "nonzero"),
    ("sample_step_s = 60.0", "sample_step_s = nan", "sample_step_s", "finite"),
    ("orbits = 4\n", "", "run.orbits", "add `orbits"),
    ("max_error_percent = 2.5", "max_error_percent = -1.0", "max_error_percent", "positive"),
    ('separation_km = [0.1, 0.0, 0.0]', 'separation_km = [0.1, 0.0]', "separation_km", "[x, y, z]"),
    ("[run]", '[truth]\nperturbations = ["j3"]\n[run]', "truth.perturbations", "['j2']"),
    ("[run]", '[truth]\nperturbation = ["j2"]\n[run]', "truth.perturbation", "did you mean `perturbations`?"),
    ("max_error_percent = 2.5", "max_error_percent = 2.5\n[[gate.at]]\nt_s = 1e9\nmax_error_percent = 1.0",
     "gate.at[0]", "within run.orbits"),
])
def test_each_bad_input_names_file_key_and_fix(tmp_path, old, new, key, fix):
    assert old in TEMPLATE
    p = _write(tmp_path, "bad.toml", TEMPLATE.replace(old, new))
    probs = _problems(tmp_path)
    assert len(probs) == 1, probs
    assert str(p) in probs[0] and key in probs[0] and fix in probs[0]


def test_all_problems_of_a_file_are_reported_at_once(tmp_path):
    text = (TEMPLATE.replace("inc_deg = 0.0", "inc_deg = 0.0\ncolour = 1")
            .replace("sample_step_s = 60.0", "sample_step_s = -5")
            .replace("separation_km = [0.1, 0.0, 0.0]", "separation_km = [0, 0, 0]"))
    _write(tmp_path, "x.toml", text)
    probs = _problems(tmp_path)
    assert len(probs) == 3
    assert any("colour" in p for p in probs)
    assert any("sample_step_s" in p for p in probs)
    assert any("separation_km" in p for p in probs)


def test_duplicate_case_id_across_files(tmp_path):
    _write(tmp_path, "a.toml", TEMPLATE)
    _write(tmp_path, "b.toml", TEMPLATE)
    (p,) = _problems(tmp_path)
    assert "duplicate case id 'my-family-gto'" in p and "a.toml" in p and "b.toml" in p


def test_invalid_toml_shows_the_template(tmp_path):
    _write(tmp_path, "a.toml", "family = \n")
    (p,) = _problems(tmp_path)
    assert "not valid TOML" in p and "[[orbit]]" in p


def test_unknown_case_id_suggests_the_nearest():
    with pytest.raises(RegistryError, match="did you mean 'drift-100m-gto'"):
        select(load_registry(), ["drift-100m-gt0"])


def test_cli_bad_input_exits_2_and_runs_nothing(tmp_path, capsys):
    d = tmp_path / "cases"
    d.mkdir()
    _write(d, "bad.toml", TEMPLATE.replace("apogee_radius_km = 42164.0",
                                                                  "apogee_radius_km = 4000.0"))
    out = tmp_path / "out"
    assert main(["run", "--cases", str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "apogee_radius_km" in err
    assert not out.exists()


def test_shipped_registry_is_valid_and_complete():
    cases = load_registry()
    ids = {c.case_id for c in cases}
    assert {"drift-100m-gto", "drift-1000m-gto"} <= ids
    for fam in ("drift-100m", "drift-1000m"):
        assert sum(c.family == fam for c in cases) >= 7
    for c in cases:
        assert c.orbits == 4 and math.isfinite(c.max_error_percent)


def test_j2_perturbation_is_recorded_in_the_case(tmp_path):
    _write(tmp_path, "a.toml", TEMPLATE.replace("[run]", '[truth]\nperturbations = ["j2"]\n[run]'))
    (c,) = load_registry(tmp_path)
    assert c.perturbations == ("j2",)
    assert c.to_json()["truth"] == {"backend": "encke", "force_model": "point-mass Earth + J2",
                                    "perturbations": ["j2"], "mu_km3_s2": 398600.4418}

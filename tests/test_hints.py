"""Hints where a result rests on an assumption (issue 31, item 9): a
J2-aware model on a point-mass truth, or the paper's model on a J2 truth,
gets a note beside its result naming the option or the truth that matches."""

from vtxo_validate.cli import main
from vtxo_validate.verdicts.hints import hint

from .campaign_cases import PAIR, write_cases

MODELS = '[model]\nnames = ["calhoun-shah", "koenig-j2"]\n'


def _run(tmp_path, extra, name="o"):
    d = write_cases(tmp_path / f"c-{name}", pair=PAIR.replace("[gate]\n", extra + "[gate]\n", 1))
    out = tmp_path / name
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    return out


def test_a_j2_model_on_a_point_mass_truth_is_told_its_option(tmp_path, capsys):
    out = _run(tmp_path, MODELS)
    said = " ".join(capsys.readouterr().out.split())
    assert "hint: pair: koenig-j2 models J2 and this truth has none: give [model.koenig-j2] j2 = false" in said
    assert "calhoun-shah flies a Keplerian leader" not in said        # matched: no hint
    main(["gate", str(out)])
    assert "[model.koenig-j2] j2 = false" in " ".join(capsys.readouterr().out.split())
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "<div id='hints'" in page and "[model.koenig-j2] j2 = false" in page and "class=hint" in page


def test_the_papers_model_on_a_j2_truth_is_told_the_model_or_truth_that_matches(tmp_path, capsys):
    _run(tmp_path, MODELS + '[truth]\nperturbations = ["j2"]\n')
    said = " ".join(capsys.readouterr().out.split())
    assert "hint: pair: calhoun-shah flies a Keplerian leader and this truth has J2: a J2-aware model " \
           "(koenig-j2) matches it, or a point-mass truth" in said
    assert "koenig-j2 models J2 and this truth has none" not in said


def test_no_hint_where_the_assumption_holds(tmp_path, capsys):
    _run(tmp_path, MODELS + "[model.koenig-j2]\nj2 = false\n")
    assert "hint:" not in capsys.readouterr().out
    _run(tmp_path, "", name="plain")
    assert "hint:" not in capsys.readouterr().out


def test_the_real_environments_field_decides():
    sat = {"backend": "satkit", "forces": {"gravity_degree": 2}}
    assert "Keplerian" in hint({"family": "f", "truth": sat, "model": {"name": "hcw", "options": {}}})
    sat0 = {"backend": "satkit", "forces": {"gravity_degree": 0}}
    assert "j2 = false" in hint({"family": "f", "truth": sat0, "model": {"name": "gim-alfriend",
                                                                            "options": {"j2": True}}})
    assert hint({"family": "f", "truth": sat0, "model": {"name": "my_pkg:Model", "options": {}}}) == ""


def test_a_case_under_10_cm_is_told_the_truths_absolute_floor(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR.replace("separation_km = [0.3, -0.2, 0.4]",
                                                      "separation_km = [3e-5, -2e-5, 4e-5]"))
    main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress", "--no-figures"])
    said = " ".join(capsys.readouterr().out.split())
    assert "hint: 2 cases (pair-meo, pair-gto-tight) start under 10 cm apart: the truth's absolute floor" in said
    main(["run", "--cases", str(write_cases(tmp_path / "far", pair=PAIR)), "--out", str(tmp_path / "o2"),
          "--no-progress", "--no-figures"])
    assert "absolute floor" not in capsys.readouterr().out

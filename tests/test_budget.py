"""The error budget: three parts that add up to the model's error vector at
every sample, each the difference of two real propagations."""

import csv

import pytest

from truth import satkit_backend
from vtxo_validate.cli import main

from .campaign_cases import write_cases


def _rows(path):
    with open(path, newline="") as fh:
        return {(r["case_id"], r["part"]): r for r in csv.DictReader(fh)}


def test_on_a_two_body_truth_the_error_is_all_linearization(tmp_path, capsys):
    assert main(["run", "drift-100m-gto", "drift-1000m-leo", "--out", str(tmp_path / "r"), "--no-figures"]) == 0
    assert main(["budget", str(tmp_path / "r"), "--out", str(tmp_path / "b")]) == 0
    rows = _rows(tmp_path / "b" / "budget.csv")
    for cid in ("drift-100m-gto", "drift-1000m-leo"):
        # The two-body truth is the run's own truth: the same integrator on
        # the same inputs, so the reference-orbit part is exactly zero.
        assert float(rows[(cid, "reference_orbit")]["max_percent"]) == 0.0
        assert float(rows[(cid, "differential_forces")]["max_percent"]) == 0.0
        assert rows[(cid, "linearization")]["max_percent"] == rows[(cid, "total")]["max_percent"]
    assert (tmp_path / "b" / "budget-drift-100m-gto.png").is_file()


@pytest.mark.skipif(not satkit_backend.available(), reason="satkit not installed")
def test_on_the_real_environment_the_parts_add_up(tmp_path, capsys):
    """The parts' vector sum is the total to round-off (1e-12 % of the
    separation; measured 1e-14). Under J2 the reference orbit dominates
    (measured 66.6 % at 100 m); the dissimilar craft's drag and SRP make
    the differential part (0.71 %), which identical craft do not have."""
    assert main(["run", "env-gto-6-drag-gto-separation_km0", "--out", str(tmp_path / "r"), "--no-figures"]) == 0
    assert main(["budget", str(tmp_path / "r"), "--out", str(tmp_path / "b")]) == 0
    r = _rows(tmp_path / "b" / "budget.csv")
    cid = "env-gto-6-drag-gto-separation_km0"
    assert float(r[(cid, "sum_check")]["max_percent"]) < 1e-12
    assert float(r[(cid, "reference_orbit")]["max_percent"]) > 50.0
    assert 0.1 < float(r[(cid, "differential_forces")]["max_percent"]) < 5.0
    assert float(r[(cid, "linearization")]["max_percent"]) == pytest.approx(1.2, abs=0.1)


def test_a_budget_of_a_run_whose_case_files_changed_is_refused(tmp_path, capsys):
    text = (__import__("pathlib").Path(__file__).resolve().parent.parent / "cases" / "drift-100m.toml").read_text()
    d = write_cases(tmp_path / "c", drift=text)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "r"), "--no-figures"]) == 0
    (d / "drift.toml").write_text(text.replace("max_error_percent = 2.5", "max_error_percent = 3.0"))
    capsys.readouterr()
    assert main(["budget", str(tmp_path / "r"), "--out", str(tmp_path / "b")]) == 2
    assert "has changed (or gone) since the run" in capsys.readouterr().err


def test_budget_and_breakdown_from_python(tmp_path):
    import vtxo_validate as vv
    cases = vv.load_cases(ids=["drift-100m-gto"])
    vv.run(cases, out=tmp_path / "r", figures=False)
    b = vv.budget(tmp_path / "r")
    assert set(b["part"]) == {"total", "linearization", "reference_orbit", "differential_forces", "sum_check"}
    d = vv.breakdown(cases, 1.0, models=["calhoun-shah", "yamanaka-ankersen"])
    s = d.set_index("model")["separation_km"]
    assert s["calhoun-shah"] == pytest.approx(s["yamanaka-ankersen"], rel=1e-3)  # the same theory

"""Statistical gates ([gate] percentile and confidence): the exact
Clopper-Pearson bounds against their closed forms, the family's pass rule,
and the gate, run, JUnit and markdown built on it."""

from pathlib import Path

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.verdicts.statistics import clopper_pearson, family_statistics

from .test_dispersion import DISP, _file


@pytest.mark.parametrize("n", [10, 59, 300, 3000])
def test_clopper_pearson_against_its_closed_forms(n):
    """With every trial a success the one-sided lower bound at level C is
    (1 - C)^(1/n), and with none the two-sided upper bound is 1 - (alpha /
    2)^(1/n): the binomial's own tail, to 1e-12. n = 300 at 95 % is the
    classical rule: all 300 pass, so at least 99.0 % do, with 95 %
    confidence."""
    _, lower = clopper_pearson(n, n, 0.95)
    assert lower == pytest.approx(0.05 ** (1.0 / n), abs=1e-12)
    (lo, hi), lower0 = clopper_pearson(0, n, 0.95)
    assert lo == 0.0 and lower0 == 0.0 and hi == pytest.approx(1.0 - 0.025 ** (1.0 / n), abs=1e-12)
    if n == 300:
        assert lower > 0.99


def test_the_confidence_decides_where_the_fraction_alone_would_pass():
    """299 of 300 pass: 99.67 % >= 99 % passes the percentile, but the
    lower bound at 95 % (98.4 %) does not; 300 of 300 passes both."""
    ids = [f"c{i}" for i in range(300)]
    err = np.linspace(0.1, 1.0, 300)
    one_bad = [True] * 299 + [False]
    assert family_statistics("f", 99.0, None, ids, one_bad, err).passed
    s = family_statistics("f", 99.0, 0.95, ids, one_bad, err)
    assert not s.passed and 0.98 < s.lower_bound < 0.99
    assert family_statistics("f", 99.0, 0.95, ids, [True] * 300, err).passed


def test_percentiles_and_worst_cases_count_a_nan_as_the_worst():
    ids = ["a", "b", "c", "d"]
    s = family_statistics("f", 50.0, None, ids, [True, True, True, False], [1.0, 3.0, 2.0, float("nan")])
    assert s.worst[0][0] == "d" and s.worst[1] == ("b", 3.0)
    assert dict(s.max_error_percentiles)[100] == float("inf") and dict(s.max_error_percentiles)[50] == 2.0
    assert family_statistics("f", 50.0, None, [], [], []).passed is False


def test_a_dispersed_family_is_gated_on_its_statistics(tmp_path, capsys):
    """40 dispersed cases, some above the 0.6 % threshold: at the 10th
    percentile the family passes though cases fail (exit 0), at the 99th it
    fails (exit 1); the gate, the run, JUnit and the step summary agree."""
    base = DISP.replace("samples = 12", "samples = 40")
    for pct, want in ((10, 0), (99, 1)):
        d = _file(tmp_path / f"p{pct}", base)
        text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0",
                                                   f"max_error_percent = 0.6\npercentile = {pct}")
        (d / "mc.toml").write_text(text)
        out = tmp_path / f"o{pct}"
        assert main(["run", "--cases", str(d), "--out", str(out), "--no-figures"]) == want
        capsys.readouterr()
        junit, md = tmp_path / f"j{pct}.xml", tmp_path / f"g{pct}.md"
        assert main(["gate", str(out), "--junit", str(junit), "--summary-md", str(md)]) == want
        said = capsys.readouterr().out
        v = vv.open_run(out).gate()
        fam = v.families[0]
        assert fam.cases == 40 and 0 < fam.passing < 40, fam       # some pass, some fail: the rule decides
        assert v.passed is (want == 0) and not v.failed_cases
        assert f"family mc-gto, gated at the {pct}th percentile" in said
        assert f"{fam.passing} of 40 cases pass" in said
        assert ('type="PercentileGate"' in junit.read_text()) is (want == 1)
        assert "| `mc-gto` |" in md.read_text()


@pytest.mark.parametrize("gate,expect", [
    ("percentile = 101", "gate.percentile: must be at most 100"),
    ("percentile = 0", "gate.percentile: must be > 0"),
    ("percentile = 99\nconfidence = 1.0", "gate.confidence: must be below 1"),
    ("confidence = 0.9", "gate.confidence: a confidence needs a percentile"),
])
def test_bad_statistical_gates_name_the_key(tmp_path, capsys, gate, expect):
    d = _file(tmp_path, DISP)
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", f"max_error_percent = 50.0\n{gate}")
    (d / "mc.toml").write_text(text)
    assert main(["cases", "--cases", str(d)]) == 2
    assert expect in capsys.readouterr().err


def test_the_report_draws_each_statistical_familys_cdf(tmp_path):
    """The page says the family's verdict, draws its pass fraction against
    the required share and its ECDF and tail (interactive figures), and lists
    its failing cases with the command that reruns each alone."""
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 20"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0",
                                               "max_error_percent = 0.6\npercentile = 90\nconfidence = 0.9")
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-figures"])
    assert main(["report", str(out)]) == 0          # a report is written whatever the verdict
    page = (out / "report.html").read_text()
    assert "<h2>Statistical families</h2>" in page
    assert "mc-gto: FAIL at the 90th percentile with 90 % confidence" in page
    assert "0 of 1 statistical family pass" in page
    assert "class='bar'" in page and 'data-root-id' in page       # the bar and the Bokeh figures
    v = vv.open_run(out).gate()
    n_bad = v.families[0].cases - v.families[0].passing
    assert f"<b>{n_bad:,} failing cases</b>" in page
    assert f"vtxo-validate run mc-gto-gto-mc0 --cases {d}" in page or "mc-gto-gto-mc" in page


def test_the_dispersed_inputs_are_the_draws_the_cases_flew(tmp_path):
    """The report's scatter of max error against each dispersed input
    recomputes each case's drawn values from its case file and draw index;
    they are, bit for bit, the values its case.json records."""
    import json

    from vtxo_validate.verdicts.page import dispersed_inputs
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 8"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 0.6\npercentile = 50")
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-figures"])
    r = vv.open_run(out)
    s = r.summary
    got = dispersed_inputs(r.manifest, "mc-gto", s["case_id"].tolist(), s["max_error_percent"].to_numpy(),
                           s["passed"].to_numpy())
    assert set(got) == {"orbit.inc_deg", "|formation.separation_km|", "run.orbits"}
    want = {}
    for cid in s["case_id"]:
        vals = json.loads((out / "cases" / cid / "case.json").read_text())["dispersion"]["values"]
        want[cid] = vals
    failing_first = list(s.loc[~s.passed, "case_id"]) + list(s.loc[s.passed, "case_id"])
    xs, ys, ok = got["orbit.inc_deg"]
    assert list(xs) == [want[c]["orbit.inc_deg"] for c in failing_first]
    assert list(got["|formation.separation_km|"][0]) == [float(np.linalg.norm(want[c]["formation.separation_km"]))
                                                         for c in failing_first]
    assert main(["report", str(out)]) == 0
    assert "scatter|mc-gto|orbit.inc_deg" in (out / "report.html").read_text()


def test_a_run_given_relative_case_files_is_reported_from_any_directory(tmp_path, monkeypatch):
    """`run --cases c` in one directory, `report` from another: the manifest
    records its case files' absolute paths, so the report still redraws the
    dispersed inputs (it once found nothing to draw and left the scatters
    out silently)."""
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 6"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 0.6\npercentile = 50")
    (d / "mc.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    main(["run", "--cases", d.name, "--out", "o", "--no-figures", "--summary-only", "--no-progress"])
    man = vv.open_run(tmp_path / "o").manifest
    assert [Path(cf["path"]) for cf in man["case_files"]] == [(d / "mc.toml").resolve()]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["report", str(tmp_path / "o")]) == 0
    page = (tmp_path / "o" / "report.html").read_text()
    assert "scatter|mc-gto|orbit.inc_deg" in page
    # A summary-only run keeps no case.json: the provenance block names the
    # truth and the model from the manifest's record of what flew.
    assert "<dt>truth</dt><dd>encke: point-mass Earth</dd>" in page, page[:3000]
    assert "<dt>models</dt><dd>calhoun-shah</dd>" in page


def test_the_dispersed_scatter_keeps_at_most_its_points_whatever_the_pass_share(tmp_path, monkeypatch):
    """Most cases failing (more than half the scatter's points) once asked
    for more passing samples than there were (ValueError, exit 3)."""
    from vtxo_validate.verdicts import charts
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 12"))
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-figures", "--summary-only"])
    r = vv.open_run(out)
    s = r.summary
    monkeypatch.setattr(charts, "SCATTER_POINTS", 4)
    for passed in (np.zeros(len(s), bool), np.r_[np.ones(2, bool), np.zeros(len(s) - 2, bool)],
                   np.ones(len(s), bool)):
        got = charts.dispersed_inputs(r.manifest, "mc-gto", s["case_id"].tolist(), s["max_error_percent"], passed)
        xs, _, ok = got["orbit.inc_deg"]
        n_fail, n_pass = int((~passed).sum()), int(passed.sum())
        assert len(xs) == 4 and int((~ok).sum()) == min(n_fail, max(2, 4 - n_pass))

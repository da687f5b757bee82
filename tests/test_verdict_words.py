"""What a verdict says (issue 24, items 1 and 5): a regression ceiling
([gate] kind = "regression") never reads as a plain pass, in `run`'s
table, `gate`, JUnit, the step summary, the report, the pytest plugin and
`vv.Verdict`; the terminal's table fits 80 columns in a pipe, colours only a
terminal, ends with the next commands; a mistyped command or flag gets the
nearest one."""

import re
import subprocess
import sys
from xml.etree import ElementTree as ET

import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases

CEILING = PAIR.replace("[gate]\n", '[gate]\nkind = "regression"\n', 1)


def _ceiling_run(tmp_path, text=CEILING):
    d = write_cases(tmp_path / "cases", pair=text)
    out = tmp_path / "o"
    code = main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    return d, out, code


def test_a_regression_ceiling_never_reads_as_a_plain_pass(tmp_path, capsys):
    d, out, code = _ceiling_run(tmp_path)
    said = capsys.readouterr().out
    assert code == 1                                     # the tight orbit is over its ceiling
    assert re.search(r"^ceiling\s+\S+\s+\S+\s+calhoun-shah\s+pair-meo$", said, re.M), said
    assert re.search(r"^REGRESSED\s+\S+\s+\S+\s+calhoun-shah\s+pair-gto-tight$", said, re.M), said
    assert "FAILED: 0 of 2 cases pass, 1 within a regression ceiling (no claim of validity), 1 fails" in \
        " ".join(said.split())
    junit, md = tmp_path / "j.xml", tmp_path / "g.md"
    assert main(["gate", str(out), "--junit", str(junit), "--summary-md", str(md), "--verbose"]) == 1
    said = capsys.readouterr().out
    assert re.search(r"^ceiling\s+pair-meo", said, re.M) and re.search(r"^REGRESSED\s+pair-gto-tight", said, re.M)
    assert "gate: FAILED: 0 of 2 cases pass, 1 within a regression ceiling (no claim of validity), 1 fails" in \
        " ".join(said.split())
    tcs = {t.get("name"): t for t in ET.parse(junit).getroot().iter("testcase")}
    for t in tcs.values():
        assert t.find("properties/property[@name='kind']").get("value") == "regression"
    assert "regression ceiling" in tcs["pair-meo"].find("system-out").text
    assert tcs["pair-gto-tight"].find("failure").get("type") == "RegressionCeilingExceeded"
    text = md.read_text()
    assert "| `pair-meo` | ceiling (regression ceiling, no claim of validity) |" in text
    assert "### vtxo-validate gate: FAILED (0 of 2 cases pass, 1 within a regression ceiling" in text
    v = vv.open_run(out).gate()
    assert v.ceilings == ["pair-meo", "pair-gto-tight"] and v.failed_cases == ["pair-gto-tight"]
    assert "0 of 2 cases pass, 1 within a regression ceiling" in repr(v)
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "class='ceiling' data-fail='0'" in page and "<td class='l'>ceiling</td>" in page and "c-ceil" in page
    assert "FAILED: 0 of 2 cases pass, 1 within a regression ceiling (no claim of validity), 1 fails" in page
    # Every case held by a ceiling, none failing: the page's verdict claims nothing, in its ceiling style.
    held = tmp_path / "held"
    main(["run", "pair-meo", "--cases", str(d), "--out", str(held), "--no-progress", "--no-figures"])
    assert main(["report", str(held)]) == 0
    page = (held / "report.html").read_text()
    assert "<p id='verdict' class='c-ceil'>NO CLAIM: 0 of 1 case pass, 1 within a regression ceiling" in page
    assert "PASSED" not in page.split("<p id='verdict'")[1].split("</p>")[0]
    r = subprocess.run([sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(d)], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert "pair.toml::pair-meo CEILING" in r.stdout and "pair-gto-tight: over its regression ceiling" in r.stdout


def test_a_model_can_carry_its_own_kind_and_a_bad_kind_names_the_key(tmp_path, capsys):
    text = PAIR.replace("[gate]\n", '[model]\nnames = ["calhoun-shah", "hcw"]\n[gate.model.hcw]\nkind = '
                        '"regression"\nmax_error_percent = 1000.0\n[gate]\n', 1)
    d, out, _ = _ceiling_run(tmp_path, text)
    capsys.readouterr()
    v = vv.open_run(out).gate()
    assert v.ceilings == ["pair-meo@hcw", "pair-gto-tight@hcw"]
    bad = write_cases(tmp_path / "bad", pair=PAIR.replace("[gate]\n", '[gate]\nkind = "ceiling"\n', 1))
    assert main(["cases", "--cases", str(bad)]) == 2
    assert "gate.kind: must be one of 'requirement', 'regression', got 'ceiling'" in capsys.readouterr().err


def test_the_shipped_j2_families_are_regression_ceilings():
    """docs/models.md: the paper's model does not hold under J2; its 70 %
    gates there are ceilings, and say so."""
    kinds = {c.family: c.gate_kind for c in vv.load_cases() if c.model == "calhoun-shah"}
    assert {f for f, k in kinds.items() if k == "regression"} == {
        "env-gto-2-j2", "env-gto-3-8x8", "env-gto-4-sunmoon", "env-gto-5-srp", "env-gto-6-drag"}


def test_runs_table_fits_80_columns_in_a_pipe_and_ends_with_the_next_commands(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("FORCE_COLOR", raising=False)
    out = tmp_path / "o"
    assert main(["run", "--out", str(out), "--no-progress", "--no-figures"]) == 0
    said = capsys.readouterr().out
    lines = said.splitlines()
    assert lines[0].split()[:4] == ["result", "max", "err", "%"] and max(len(x) for x in lines[:37]) <= 80
    assert "\x1b[" not in said                           # a pipe: no colour
    assert f"next: vtxo-validate gate {out}" in said and (out / "report.html").resolve().as_uri() in said


def test_colour_on_a_terminal_only(monkeypatch):
    from vtxo_validate import terminal

    class Tty:
        def isatty(self):
            return True
    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.delenv("FORCE_COLOR", raising=False)
    monkeypatch.setenv("TERM", "xterm")
    assert terminal.colour_enabled(Tty()) and terminal.word("FAIL", True).startswith("\x1b[31")
    monkeypatch.setenv("NO_COLOR", "")
    assert not terminal.colour_enabled(Tty())
    assert terminal.word("FAIL", False, 6) == "FAIL  "
    assert terminal.clip("env-gto-2-j2-gto-separation_km0@koenig-j2", 20) == "env-gto-2…@koenig-j2"


@pytest.mark.parametrize("argv,hint", [(["rnu"], "did you mean 'run'?"),
                                       (["run", "--jbos", "2"], "did you mean --jobs (for --jbos)?"),
                                       (["analyze", "acel"], "did you mean 'accel'?")])
def test_a_mistyped_command_or_flag_suggests_the_nearest(capsys, argv, hint):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and hint in capsys.readouterr().err


def test_the_error_in_the_leaders_rtn_frame(tmp_path):
    """The RTN components against an independent frame: on an inclined,
    eccentric orbit with a skew offset, the components rebuilt from the
    truth leader's position and velocity by hand (R = r/|r|, N = h/|h|,
    T = N x R) equal the stored ones to 1e-12 km, their norm is error_km
    (a rotation keeps lengths), and the summary's RTN figures are the time
    series' own max |component| and final value (issue 24, item 2)."""
    import numpy as np
    d = write_cases(tmp_path / "cases", pair=PAIR)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    r = vv.open_run(out)
    for _, row in r.summary.iterrows():
        ts = r.timeseries(row["case_id"])
        rr = ts[["leader_x_km", "leader_y_km", "leader_z_km"]].to_numpy()
        vv_ = ts[["leader_vx_km_s", "leader_vy_km_s", "leader_vz_km_s"]].to_numpy()
        e = ts[[f"rho_linear_{a}_km" for a in "xyz"]].to_numpy() - ts[[f"rho_truth_{a}_km" for a in "xyz"]].to_numpy()
        R = rr / np.linalg.norm(rr, axis=1)[:, None]
        h = np.cross(rr, vv_)
        N = h / np.linalg.norm(h, axis=1)[:, None]
        T = np.cross(N, R)
        want = np.stack([np.einsum("ij,ij->i", e, X) for X in (R, T, N)], axis=1)
        got = ts[["error_radial_km", "error_along_km", "error_cross_km"]].to_numpy()
        assert np.max(np.abs(got - want)) < 1e-12
        assert np.allclose(np.linalg.norm(got, axis=1), ts["error_km"], rtol=1e-12, atol=1e-15)
        assert np.all(np.abs(got).max(axis=0) > 0)       # a skew offset on an inclined orbit: every axis errs
        for k, a in enumerate(("radial", "along", "cross")):
            assert row[f"max_error_{a}_km"] == np.abs(got[:, k]).max()
            assert row[f"final_error_{a}_km"] == got[-1, k]


def test_the_pages_tables_are_capped_failures_first(tmp_path, monkeypatch):
    """A large sweep's page stays readable: the scoreboard and the cases
    table keep their first rows, the failing ones first, and say so."""
    from vtxo_validate.verdicts import page as pg
    d = write_cases(tmp_path / "cases", pair=PAIR)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    monkeypatch.setattr(pg, "MAX_BOARD_ROWS", 1)
    monkeypatch.setattr(pg, "MAX_TABLE_ROWS", 1)
    html_, _ = pg.render(out)
    assert "The first 1 of 2 rows" in html_ and "The first 1 of 2 cases, failures first." in html_
    board = html_[html_.index("id='scoreboard'"):html_.index("</table>", html_.index("id='scoreboard'"))]
    assert "pair-gto-tight" in board and "pair-meo" not in board   # the failing case is the one kept


def test_a_statistical_family_under_a_ceiling_reads_ceiling_in_the_plugin(tmp_path):
    """gate says `ceiling` for a regression family that holds; so does the
    plugin (it said PASSED)."""
    from .test_dispersion import DISP, _file
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 6"), extra='percentile = 10\nkind = "regression"')
    r = subprocess.run([sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(d)], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0 and "mc-gto (10th percentile) CEILING" in r.stdout, r.stdout


# --- issue 31, item 1: families under a regression ceiling, on every surface ------------------------------

def _family_ceiling_run(tmp_path, threshold):
    """A dispersed family gated at its 90th percentile under ``kind =
    "regression"`` (12 draws; max errors 0.24-1.2 %)."""
    from .test_dispersion import DISP, _file
    d = _file(tmp_path, DISP, extra='kind = "regression"\npercentile = 90')
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", f"max_error_percent = {threshold}")
    (d / "mc.toml").write_text(text)
    out = tmp_path / f"o{threshold}"
    code = main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    return d, out, code


def test_a_family_under_a_regression_ceiling_claims_nothing_on_every_surface(tmp_path, capsys):
    """It read PASSED in the step summary, the report's headline and
    Verdict, and "12 passed" on run's line: a family within a ceiling is
    counted like a plain ceiling, and the one word is NO CLAIM."""
    d, out, code = _family_ceiling_run(tmp_path, 50.0)
    said = " ".join(capsys.readouterr().out.split())
    assert code == 0
    assert "NO CLAIM: 0 of 1 statistical family pass (12 of 12 of their cases), 1 within a regression ceiling " \
           "(no claim of validity)" in said, said
    assert "ceiling family mc-gto, gated at the 90th percentile (a regression ceiling, no claim of validity)" in said
    junit, md = tmp_path / "j.xml", tmp_path / "g.md"
    assert main(["gate", str(out), "--junit", str(junit), "--summary-md", str(md)]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "gate: NO CLAIM: 0 of 1 statistical family pass" in said and "PASSED" not in said
    head = md.read_text().splitlines()[0]
    assert head.startswith("### vtxo-validate gate: NO CLAIM (") and "PASSED" not in head
    assert "| `mc-gto` | 90th percentile | ceiling (regression ceiling, no claim of validity) |" in md.read_text()
    (tc,) = [t for t in ET.parse(junit).getroot().iter("testcase") if t.get("name") == "mc-gto (90th percentile)"]
    assert tc.find("properties/property[@name='kind']").get("value") == "regression"
    assert tc.find("system-out").text.startswith("regression ceiling")
    v = vv.open_run(out).gate()
    assert v.word == "NO CLAIM" and v.family_ceilings == ["mc-gto"] == v.ceilings and v.passed
    assert repr(v).startswith("<Verdict NO CLAIM: 0 of 1 statistical family pass")
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "<p id='verdict' class='c-ceil'>NO CLAIM: 0 of 1 statistical family pass" in page
    r = subprocess.run([sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(d)], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert "mc.toml::mc-gto (90th percentile) CEILING" in r.stdout, r.stdout
    assert "1 within a regression ceiling (no claim of validity)" in r.stdout, r.stdout


def test_a_family_over_its_regression_ceiling_reads_regressed(tmp_path, capsys):
    d, out, code = _family_ceiling_run(tmp_path, 0.5)
    said = " ".join(capsys.readouterr().out.split())
    assert code == 1 and "REGRESSED family mc-gto" in said and "FAILED: 0 of 1 statistical family pass" in said
    junit = tmp_path / "j.xml"
    assert main(["gate", str(out), "--junit", str(junit)]) == 1
    (tc,) = [t for t in ET.parse(junit).getroot().iter("testcase") if t.get("name") == "mc-gto (90th percentile)"]
    assert tc.find("failure").get("type") == "RegressionCeilingExceeded"
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", str(d)], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 1 and "mc-gto: over its regression ceiling:" in r.stdout, r.stdout


def test_a_covariance_group_under_a_regression_ceiling_claims_nothing(tmp_path, capsys):
    from .test_covariance import _bounded, _run
    text = _bounded(samples=40).replace("[gate]\n", '[gate]\nkind = "regression"\n', 1)
    code, run, out = _run(tmp_path, text, "--summary-only")
    (c,) = run.gate().covariance
    assert code == 0 and c.passed and c.kind == "regression"
    v = run.gate()
    assert v.family_ceilings == ["cov-gto@calhoun-shah"]
    assert "0 of 1 covariance group consistent, 1 within a regression ceiling" in v.text
    assert main(["gate", str(out)]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "ceiling covariance cov-gto@calhoun-shah" in said


def test_the_registrys_j2_families_hold_koenig_j2_to_a_requirement():
    """The README's "under J2, fly koenig-j2" is a claim the gate makes:
    each J2 family gates koenig-j2 as a requirement and keeps the paper's
    model under its regression ceiling."""
    cases = [c for c in vv.load_cases() if c.family.startswith("env-gto-") and c.family != "env-gto-1-pm"]
    assert len(cases) == 20
    for c in cases:
        want = ("requirement", 2.0) if c.model == "koenig-j2" else ("regression", 70.0)
        assert (c.gate_kind, c.max_error_percent) == want, c.case_id

"""The pytest plugin: case files collected as tests, in a real pytest run."""

import subprocess
import sys
from xml.etree import ElementTree as ET

import pytest

from .campaign_cases import PAIR, write_cases


def _pytest(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


@pytest.mark.slow
def test_pytest_collects_case_files_and_fails_with_the_threshold(tmp_path):
    cases = write_cases(tmp_path / "cases", pair=PAIR)
    (cases / "pyproject.toml").write_text('[tool.x]\nname = "a tool config, not a case file"\n')
    junit = tmp_path / "j.xml"
    r = _pytest(str(cases), "-v", f"--junitxml={junit}", cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "pair.toml::pair-meo PASSED" in r.stdout
    assert "pair.toml::pair-gto-tight FAILED" in r.stdout
    assert "pair-gto-tight: max error" in r.stdout and "> threshold 0.01 %" in r.stdout
    root = ET.parse(junit).getroot()
    tcs = root.findall(".//testcase")
    assert sorted(t.get("name") for t in tcs) == ["pair-gto-tight", "pair-meo"]
    fail = [t for t in tcs if t.find("failure") is not None]
    assert len(fail) == 1 and "margin -" in fail[0].find("failure").get("message")


@pytest.mark.slow
def test_vtxo_cases_option_and_bad_case_file(tmp_path):
    good = write_cases(tmp_path / "good", pair=PAIR.replace("max_error_percent = 0.01", "max_error_percent = 20"))
    r = _pytest(f"--vtxo-cases={good}", "-q", cwd=tmp_path / "good")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 passed" in r.stdout
    bad = write_cases(tmp_path / "bad", pair=PAIR.replace("ecc = 0.05", "ecc = 1.5"))
    r = _pytest(str(bad), "-q", cwd=tmp_path)
    assert r.returncode == 2  # pytest's exit code for collection errors
    assert "orbit[0] (meo).ecc: ecc = 1.5 is not an ellipse" in r.stdout


@pytest.mark.slow
def test_a_malformed_case_file_is_a_collection_error_not_skipped(tmp_path):
    """A *.toml without [[orbit]] was silently skipped (pytest exit 0 while
    `run` said exit 2): now every *.toml is collected or an error."""
    cases = write_cases(tmp_path / "cases", pair=PAIR)
    (cases / "broken.toml").write_text('family = "broken"\n[run]\norbits = 1\n')
    r = _pytest(str(cases), "-q", cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "bad case file" in r.stdout and "broken.toml: orbit: no [[orbit]] table" in r.stdout


@pytest.mark.slow
def test_a_statistical_family_is_one_item_judged_on_its_statistics(tmp_path):
    """A dispersed family with [gate] percentile: one item, which passes at
    the 10th percentile and fails at the 99th, naming the fraction."""
    from .test_dispersion import DISP, _file
    for pct, code in ((10, 0), (99, 1)):
        d = _file(tmp_path / f"p{pct}", DISP.replace("samples = 12", "samples = 20"))
        text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0",
                                                   f"max_error_percent = 0.6\npercentile = {pct}")
        (d / "mc.toml").write_text(text)
        r = _pytest(str(d), "-v", cwd=tmp_path)
        assert r.returncode == code, r.stdout + r.stderr
        assert f"mc.toml::mc-gto ({pct}th percentile)" in r.stdout and "mc-gto-gto-mc0" not in r.stdout
        if code:
            assert "of 20 cases pass" in r.stdout

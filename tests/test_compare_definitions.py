"""compare as a regression tool should be (issue 31, item 4): cases whose
definitions differ are named before any number, with the window compared;
difference curves on a common grid; no blank panel; time in orbits; no
library warning on the terminal."""

import subprocess
import sys

import numpy as np

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases

SHORT = PAIR.replace("orbits = 2", "orbits = 1").replace("sample_step_s = 300.0", "sample_step_s = 200.0")


def _runs(tmp_path, b_text=SHORT):
    a = write_cases(tmp_path / "a", pair=PAIR)
    b = write_cases(tmp_path / "b", pair=b_text)
    for d, o in ((a, "ra"), (b, "rb")):
        assert main(["run", "--cases", str(d), "--out", str(tmp_path / o), "--no-progress"]) in (0, 1)
    return tmp_path / "ra", tmp_path / "rb"


def test_a_shorter_run_is_named_as_defined_differently_and_compared_over_the_common_span(tmp_path, capsys):
    """A shorter B read as an improvement (0.94 % -> 0.47 % on pair-gto-tight):
    now its definition is named first, and both are cut to the one orbit
    both flew."""
    ra, rb = _runs(tmp_path)
    capsys.readouterr()
    assert main(["compare", str(ra), str(rb), "--out", str(tmp_path / "c")]) == 0
    said = capsys.readouterr().out
    r = vv.compare(ra, rb, out=tmp_path / "c2")
    assert said.index("defined differently in A and B") < said.index("max A %")
    flat = " ".join(said.split())
    assert "pair-gto-tight: orbits 2 -> 1; sample step 300 -> 200 s; compared over 0-1 orbits" in flat
    row = r.set_index("case_id").loc["pair-gto-tight"]
    # A's own curve over its first orbit, read independently of compare.
    ts = vv.open_run(ra).timeseries("pair-gto-tight")
    per = float(vv.open_run(ra).summary.set_index("case_id").loc["pair-gto-tight", "duration_s"]) / 2.0
    first = ts["error_percent"].to_numpy()[ts["t_s"].to_numpy() <= per * (1 + 1e-12)]
    assert row["max_error_percent_a"] == float(np.max(first)) and row["window_orbits"] == 1.0
    assert row["max_error_diff"] > 0     # over the same orbit B is no improvement
    assert "orbits 2 -> 1" in row["differs"]
    csv = (tmp_path / "c" / "compare.csv").read_text()
    assert csv.splitlines()[0].endswith("window_orbits,differs")
    page = (tmp_path / "c" / "compare.html").read_text()
    assert page.index("Defined differently in A and B") < page.index("<table id='moved'>")


def test_difference_curves_lie_on_a_common_grid_in_orbits_with_no_blank_panel(tmp_path):
    """Grids of 300 s and 200 s: the difference panel was left blank (and
    Bokeh warned of it on the terminal); B is now interpolated onto A's
    samples, and said to be."""
    ra, rb = _runs(tmp_path)
    r = subprocess.run([sys.executable, "-m", "vtxo_validate", "compare", str(ra), str(rb), "--out",
                        str(tmp_path / "c")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "WARNING" not in r.stderr and "Warning" not in r.stderr and not r.stderr.strip(), r.stderr
    page = (tmp_path / "c" / "compare.html").read_text()
    assert "grids differ: B interpolated linearly onto A&#x27;s samples" in page
    assert page.count('"name":"diff|pair-') + page.count("diff|pair-") >= 2
    assert "t (orbits)" in page and "t (s)" not in page
    assert '"$x{' not in page and '"$y{' not in page    # the hover shows the samples' own values
    assert max(len(x) for x in r.stdout.splitlines() if "file://" not in x) <= 80


def test_the_same_definitions_are_not_flagged(tmp_path, capsys):
    ra, rb = _runs(tmp_path, b_text=PAIR)
    capsys.readouterr()
    assert main(["compare", str(ra), str(rb), "--out", str(tmp_path / "c")]) == 0
    assert "defined differently" not in capsys.readouterr().out
    assert (vv.compare(ra, rb, out=tmp_path / "c2")["differs"] == "").all()

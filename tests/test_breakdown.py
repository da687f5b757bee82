"""The breakdown separation: bracketing and bisection against the model's
own error at the found separation, the first-order model's known scaling,
a non-monotone error reported as such, and bad input."""

import csv

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.verdicts.breakdown import directions, max_errors


class Wobbly:
    """A test model whose error is not monotone in the separation: the
    paper's model, scaled by 1 + 0.5 sin(2 pi log10(s / 1 m))."""
    name = "wobbly"
    description = "calhoun-shah with a separation-dependent scale"
    source = "tests/test_breakdown.py"
    supports_control = False
    options = {}

    def propagate(self, batch):
        from vtxo_validate.models.calhoun_shah import CalhounShah
        rho = CalhounShah().propagate(batch)
        s = np.linalg.norm(batch.sep0, axis=1) * 1000.0
        scale = 1.0 + 0.5 * np.sin(2 * np.pi * np.log10(s))
        return batch.sep0[:, None] + (rho - batch.sep0[:, None]) * scale[:, None, None]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_breakdown_brackets_the_threshold_to_a_thousandth(tmp_path, capsys):
    assert main(["breakdown", "drift-100m-gto", "drift-100m-leo", "--threshold-percent", "1", "--out",
                 str(tmp_path)]) == 0
    rows = {r["case_id"]: r for r in _rows(tmp_path / "breakdown.csv")}
    reg = {c.case_id: c for c in vv.load_cases()}
    for cid, r in rows.items():
        c, s = reg[cid], float(r["separation_km"])
        (label, d), = directions(c, "case")
        lo, hi = max_errors([(c, "calhoun-shah", d, s), (c, "calhoun-shah", d, s * 1.0011)], 4.0)
        assert lo <= 1.0 < hi, (cid, lo, hi)
        # The first-order model's error percent is linear in the separation
        # (its error is second order): the crossing is 0.1 km x 1 % / E(0.1 km),
        # to the third-order term (0.5 % on the GTO, measured 0.2 %).
        e100 = max_errors([(c, "calhoun-shah", d, 0.1)], 4.0)[0]
        assert s == pytest.approx(0.1 / e100, rel=5e-3)
        assert r["monotone"] == "True"
    assert (tmp_path / "breakdown.png").stat().st_size > 0


def test_a_non_monotone_error_is_reported_not_hidden(tmp_path, monkeypatch):
    assert main(["breakdown", "drift-100m-leo", "--threshold-percent", "0.05", "--model",
                 f"{__name__}:Wobbly", "--out", str(tmp_path)]) == 0
    (r,) = _rows(tmp_path / "breakdown.csv")
    assert r["monotone"] == "False" and "non-monotone" in r["note"]


def test_a_threshold_met_everywhere_or_nowhere_says_so(tmp_path):
    assert main(["breakdown", "drift-100m-geo", "--threshold-percent", "1e6", "--out", str(tmp_path / "a")]) == 0
    (r,) = _rows(tmp_path / "a" / "breakdown.csv")
    assert r["separation_km"] == "nan" and "up to 1000 km" in r["note"]
    assert main(["breakdown", "drift-100m-gto", "--model", "hcw", "--threshold-percent", "1",
                 "--out", str(tmp_path / "b")]) == 0
    (r,) = _rows(tmp_path / "b" / "breakdown.csv")
    assert "above the threshold already at 0.001 km" in r["note"]


@pytest.mark.parametrize("extra,message", [
    (["--threshold-percent", "0"], "--threshold-percent 0.0: give a positive number"),
    (["--threshold-percent", "1", "--direction", "up"], "--direction 'up': give case, a named axis"),
    (["--threshold-percent", "1", "--direction", "sphere:0"], "give sphere:K with 1 <= K <= 1000"),
    (["--threshold-percent", "1", "--orbits", "1e6"], "--orbits 1000000.0: give a number of orbits in (0, 100]"),
    (["--threshold-percent", "1", "--model", "nope"], "unknown model 'nope'"),
])
def test_bad_breakdown_input_exits_2(tmp_path, capsys, extra, message):
    assert main(["breakdown", "drift-100m-gto", "--out", str(tmp_path)] + extra) == 2
    assert message in capsys.readouterr().err

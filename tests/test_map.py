"""The validity map: one campaign over eccentricity x inclination x
separation, every model on one truth per point, its breakdown separations
against `breakdown`'s own, the first-order scaling of the paper's model,
resume and batch invariance, and bad input."""

import csv
import math

import numpy as np
import pytest

from vtxo_validate.cli import main
from vtxo_validate.maps.validity_map import parse_separations, validity_map


def _rows(p):
    with open(p, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "m"
    rows, brk = validity_map(["calhoun-shah", "calhoun-shah-j2"], out, truth="j2", ecc=(0.0, 0.5), inc=(0.0, 30.0),
                             separation_km=(0.01, 0.1, 1.0, 10.0), orbits=1.0, thresholds=(1.0, 2.0), jobs=1)
    return out, rows, brk


@pytest.mark.slow
def test_the_map_holds_every_point_and_model_once(small_map):
    out, rows, brk = small_map
    assert len(rows) == 2 * 2 * 4 * 2 and len(_rows(out / "map.csv")) == len(rows)
    assert {(r["ecc"], r["inc_deg"], r["separation_km"], r["model"]) for r in rows} == {
        (e, i, s, m) for e in (0.0, 0.5) for i in (0.0, 30.0) for s in (0.01, 0.1, 1.0, 10.0)
        for m in ("calhoun-shah", "calhoun-shah-j2")}
    assert len(brk) == 2 * 2 * 2 * 2
    for f in ("calhoun-shah-map.png", "calhoun-shah-j2-map.png", "best-model.png"):
        assert (out / "figures" / f).stat().st_size > 10_000


def test_the_map_is_the_campaigns_numbers_and_first_order(small_map):
    """Under J2 the self-contained J2 model's error is first order in the
    separation (x10 per decade, to 15 %: the linearization), where the
    Keplerian model's is the reference orbit's, the same at every
    separation up to 1 km (within 20 %; at 10 km its linearization error,
    of the other sign, takes a part of it away)."""
    _, rows, _ = small_map
    e = {(r["ecc"], r["inc_deg"], r["model"], r["separation_km"]): r["max_error_percent"] for r in rows}
    for ecc in (0.0, 0.5):
        for inc in (0.0, 30.0):
            j2 = [e[(ecc, inc, "calhoun-shah-j2", s)] for s in (0.01, 0.1, 1.0)]
            assert j2[1] / j2[0] == pytest.approx(10.0, rel=0.15) and j2[2] / j2[1] == pytest.approx(10.0, rel=0.15)
            kep = [e[(ecc, inc, "calhoun-shah", s)] for s in (0.01, 0.1, 1.0)]
            assert max(kep) / min(kep) < 1.2


@pytest.mark.slow
def test_its_breakdown_is_breakdowns_own(small_map, tmp_path, capsys):
    """The map's breakdown separation at one point equals `breakdown`'s on
    the same case, model and threshold, to the bisection's 0.1 %."""
    out, _, brk = small_map
    row = next(r for r in brk if r["ecc"] == 0.5 and r["inc_deg"] == 30.0 and r["model"] == "calhoun-shah-j2"
               and r["threshold_percent"] == 1.0)
    assert math.isfinite(row["separation_km"]) and row["bracket_high_km"] / row["bracket_low_km"] - 1 <= 1e-3
    assert main(["breakdown", "map-e0.5-i30-separation_km0", "--cases", str(out / "cases"), "--model",
                 "calhoun-shah-j2", "--threshold-percent", "1", "--orbits", "1", "--out", str(tmp_path / "b")]) == 0
    (b,) = _rows(tmp_path / "b" / "breakdown.csv")
    assert float(b["separation_km"]) == pytest.approx(row["separation_km"], rel=2e-3)


@pytest.mark.slow
def test_the_map_resumes_and_is_batch_invariant(small_map, tmp_path, capsys):
    out, rows, _ = small_map
    again, _ = validity_map(["calhoun-shah", "calhoun-shah-j2"], out, truth="j2", ecc=(0.0, 0.5), inc=(0.0, 30.0),
                            separation_km=(0.01, 0.1, 1.0, 10.0), orbits=1.0, thresholds=(1.0, 2.0), jobs=1)
    assert again == rows  # the same command: every batch reused
    one, _ = validity_map(["calhoun-shah", "calhoun-shah-j2"], tmp_path / "one", truth="j2", ecc=(0.0, 0.5),
                          inc=(0.0, 30.0), separation_km=(0.01, 0.1, 1.0, 10.0), orbits=1.0, thresholds=(1.0, 2.0),
                          jobs=1, batch_size=3)
    assert one == rows  # bit for bit in batches of 3


def test_separation_ranges():
    assert parse_separations("0.001..10", 5) == pytest.approx([0.001, 0.01, 0.1, 1.0, 10.0])
    assert parse_separations("1,0.1,1") == [0.1, 1.0]


@pytest.mark.parametrize("argv,message", [
    (["--ecc", "1.0"], "give eccentricities in [0, 1)"),
    (["--inc", "200"], "give inclinations in [0, 180]"),
    (["--separation", "10..1"], "give A..B"),
    (["--separation", "0,1"], "give positive, finite separations"),
    (["--truth", "nowhere.toml"], "give two-body, j2, or a case file"),
    (["--threshold-percent", "x"], "give comma-separated numbers"),
    (["--model", "nope"], "unknown model 'nope'"),
])
def test_bad_map_input_exits_2(tmp_path, capsys, argv, message):
    assert main(["map", *argv, "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err


def test_a_case_files_truth_table_is_the_maps_truth(tmp_path):
    """--truth FILE takes the file's [truth] (satkit with an epoch here): the
    generated cases carry it, and the J2 model's `auto` pole is the epoch's."""
    f = tmp_path / "t.toml"
    f.write_text('[truth]\nbackend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\ngravity_degree = 2\n')
    rows, _ = validity_map(["calhoun-shah-j2"], tmp_path / "m", truth=str(f), ecc=(0.3,), inc=(10.0,),
                           separation_km=(0.1,), orbits=0.5, thresholds=(1.0,), jobs=1)
    import vtxo_validate as vv
    (c,) = vv.load_cases(tmp_path / "m" / "cases")
    assert c.truth_backend == "satkit" and c.epoch_utc == "2026-03-20T00:00:00Z"
    assert rows[0]["max_error_percent"] < 0.5 and np.isfinite(rows[0]["max_error_percent"])


@pytest.mark.slow
def test_two_workers_give_the_same_map(small_map, tmp_path):
    """The campaign and the bisections on two workers: the same rows and
    breakdown separations, bit for bit."""
    _, rows, brk = small_map
    two, brk2 = validity_map(["calhoun-shah", "calhoun-shah-j2"], tmp_path / "two", truth="j2", ecc=(0.0, 0.5),
                             inc=(0.0, 30.0), separation_km=(0.01, 0.1, 1.0, 10.0), orbits=1.0,
                             thresholds=(1.0, 2.0), jobs=2, batch_size=4)
    assert two == rows
    assert [(r["separation_km"], r["note"]) for r in brk2] == [(r["separation_km"], r["note"]) for r in brk]


@pytest.mark.slow
def test_the_map_writes_its_page(small_map):
    """map.html: a heat map per model and inclination, the best-model map,
    the breakdown table in words a reader takes at once ("> 10 km" past the
    grid, "< 10 m" above the threshold at its start, never "10000.00 m"),
    and a mark on each cell where even the best model fails."""
    from vtxo_validate.maps.page import breakdown_text
    out, rows, brk = small_map
    page = (out / "map.html").read_text()
    assert page.count("data-root-id") == 2 * 2 + 2        # 2 models x 2 inclinations, and 2 best-model maps
    assert "id='breakdown'" in page and "10000.00 m" not in page and len(page) < 2_000_000
    seps = sorted({r["separation_km"] for r in rows})
    texts = [breakdown_text(r, seps) for r in brk]
    for r, t in zip(brk, texts):
        if "the grid's end" in r["note"]:
            assert t == "> 10 km (holds past the grid)"
        elif math.isnan(r["separation_km"]):
            assert t.startswith("< 10 m")
        assert e_(t) in page
    assert any(t.startswith(">") for t in texts) or any(t.startswith("<") for t in texts)


def e_(t):
    import html
    return html.escape(t, quote=True)

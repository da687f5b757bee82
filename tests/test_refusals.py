"""A refusal belongs to its model (issue 31, item 2): a dispersed draw that
one model refuses (its ``case_problems``) leaves that model's statistics
only; the other models keep it. The message names the model and its
reason, and every surface gives the counts per model."""

from xml.etree import ElementTree as ET

import vtxo_validate as vv
from vtxo_validate.cli import main

# schweighart-sedwick refuses a leader inclined past 176 deg (its reference's
# mean elements are singular near the retrograde equator); the paper's model
# flies every draw. Draws of inc uniform on [160, 179.9]: 7 of these 20 seeds
# fall past 176 deg.
RETRO = """family = "mc-retro"
description = "dispersed near the retrograde equator"
[formation]
separation_km = [0.1, 0.05, 0.02]
[run]
orbits = 1
sample_step_s = 600.0
[model]
names = ["calhoun-shah", "schweighart-sedwick"]
[gate]
max_error_percent = 50.0
percentile = 50
[dispersion]
samples = 20
seed = 7
[dispersion.keys]
"orbit.inc_deg" = { uniform = [LO, 179.9] }
[[orbit]]
name = "leo"
sma_km = 7000.0
ecc = 0.01
inc_deg = 170.0
raan_deg = 10.0
aop_deg = 20.0
ta_deg = 30.0
"""


def _run(tmp_path, lo=160.0):
    d = tmp_path / "cases"
    d.mkdir()
    (d / "mc.toml").write_text(RETRO.replace("LO", repr(lo)))
    out = tmp_path / "o"
    code = main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    return code, out


def test_a_draw_one_model_refuses_leaves_that_models_statistics_only(tmp_path, capsys):
    code, out = _run(tmp_path)
    said = capsys.readouterr()
    assert code == 0
    st = {f.model: f for f in vv.open_run(out).gate().families}
    # Before: the refused draws were rejected for both models (13 and 13).
    assert (st["calhoun-shah"].cases, st["schweighart-sedwick"].cases) == (20, 13)
    assert len(vv.open_run(out).summary_rows) == 33
    # The message names the model and its reason, on stderr at run time.
    assert ("mc-retro@schweighart-sedwick: 7 of 20 draws refused by model schweighart-sedwick (left out of its "
            "statistics only; the other models keep them)") in said.err
    assert "inclined more than 176 deg" in said.err
    flat = " ".join(said.out.split())
    assert "7 of 20 draws refused by model schweighart-sedwick (left out of its statistics only)" in flat
    man = vv.open_run(out).manifest["families"]["mc-retro"]
    assert man["rejected"] == 0 and man["refused"]["schweighart-sedwick"]["count"] == 7
    # gate, JUnit, the step summary and the page: the counts per model, on the refusing model only.
    junit, md = tmp_path / "j.xml", tmp_path / "g.md"
    assert main(["gate", str(out), "--junit", str(junit), "--summary-md", str(md)]) == 0
    flat = " ".join(capsys.readouterr().out.split())
    assert flat.count("refused by model schweighart-sedwick") == 1
    tcs = {t.get("name"): t for t in ET.parse(junit).getroot().iter("testcase")}
    assert "refused by model" in tcs["mc-retro@schweighart-sedwick (50th percentile)"].find("system-out").text
    assert "refused by model" not in tcs["mc-retro@calhoun-shah (50th percentile)"].find("system-out").text
    rows = [x for x in md.read_text().splitlines() if x.startswith("| `mc-retro@")]
    assert ["refused by model" in x for x in rows] == [False, True]
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert page.count("draws refused by model schweighart-sedwick") == 1


def test_a_model_that_refuses_every_draw_is_an_input_error_naming_it(tmp_path, capsys):
    """Its statistics would be over zero cases: exit 2, naming the model
    and its reason (here the family's median case is refused at load)."""
    code, out = _run(tmp_path, lo=177.0)
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert "model.schweighart-sedwick: model schweighart-sedwick: case mc-retro-leo@schweighart-sedwick" in err, err
    assert "inclined more than 176 deg" in err


def test_the_api_refuses_a_family_one_model_left_without_a_draw():
    """Past the load, a model that refused every valid draw is exit 2 too
    (a gate over zero cases), naming the family, the model and the first
    reason."""
    import pytest

    from vtxo_validate.api import _all_rejected
    stats = {"families": {"f": {"draws": 5, "rejected": 1, "first_rejection": [0, "bad"],
                                "refused": {"m": {"count": 4, "first": [1, "m says no"]}}}}}
    with pytest.raises(vv.InputError, match="family f, model m: dispersion: every one of its 4 draws .*m says no"):
        _all_rejected(stats)

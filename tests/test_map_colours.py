"""The map's colours and labels (issue 31, item 6): one colour scale for
every model's heat map, anchored on the thresholds, with a colour bar; the
best-model map in categorical colours that read as neither pass nor fail;
labels that tell every grid value apart, or the grid refused."""

import colorsys
import re

import pytest

from vtxo_validate.cli import main
from vtxo_validate.maps import scale


def _hue(c):
    r, g, b = (int(c[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
    h, _, s = colorsys.rgb_to_hls(r, g, b)
    return 360.0 * h, s


def test_the_scale_changes_band_exactly_at_each_threshold():
    lo, hi, ts = 0.01, 300.0, (1.0, 2.0, 10.0)
    band = {}
    for v in (0.5, 0.999, 1.0, 1.001, 1.999, 2.0, 2.001, 9.99, 10.0, 10.01, 250.0):
        band[v] = scale.band_colour(v, lo, hi, ts)
    greens = [band[v] for v in (0.5, 0.999, 1.0)]
    assert all(90 <= _hue(c)[0] <= 160 for c in greens)          # within the tightest threshold: greens
    assert band[1.001] == band[1.999] == band[2.0] != band[1.0]   # 1-2 %: one band, a threshold within it
    assert band[2.001] == band[9.99] == band[10.0] != band[2.0]
    assert all(_hue(band[v])[0] < 15 or _hue(band[v])[0] > 345 for v in (10.01, 250.0))   # above all: reds
    # The palette a log mapper takes agrees with it bin by bin.
    pal = scale.threshold_palette(lo, hi, ts, n=256)
    import numpy as np
    edges = np.geomspace(lo, hi, 257)
    k = int(np.searchsorted(edges, 1.5)) - 1
    assert pal[k] == band[1.5 if 1.5 in band else 1.001]


def test_the_best_model_colours_read_as_neither_pass_nor_fail():
    for c in scale.MODEL_COLOURS:
        h, s = _hue(c)
        assert s < 0.15 or not (h < 20 or h > 340 or 85 <= h <= 160), c   # no red, no green


def test_labels_tell_every_value_apart():
    assert scale.distinct_labels([0.3, 0.3000001, 0.7]) == ["0.3", "0.3000001", "0.7"]
    assert scale.distinct_labels([0.1, 0.5]) == ["0.1", "0.5"]


def test_a_value_given_twice_is_refused_naming_its_flag(tmp_path, capsys):
    assert main(["map", "--out", str(tmp_path / "m"), "--ecc", "0.3,0.3", "--inc", "0", "--separation", "0.1",
                 "--orbits", "1"]) == 2
    assert "--ecc: 0.3 given twice" in capsys.readouterr().err


@pytest.mark.slow
def test_the_map_page_has_one_scale_a_colour_bar_and_distinct_labels(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["map", "--model", "calhoun-shah", "--model", "hcw", "--out", str(out), "--ecc", "0.3,0.3000001",
                 "--inc", "0", "--separation", "0.1,1", "--orbits", "1", "--sample-step-s", "300"]) == 0
    said = capsys.readouterr().out
    assert "e 0.3       i 0" in said and "e 0.3000001 i 0" in said
    page = (out / "map.html").read_text()
    assert "id='colour-bar'" in page and page.count("class='tick'") == 3    # 1, 2 and 10 %
    assert '"e 0.3"' in page and '"e 0.3000001"' in page
    # One LogColorMapper for every heat map.
    assert len(set(re.findall(r'"type":"object","name":"LogColorMapper","id":"([^"]+)"', page))) == 1

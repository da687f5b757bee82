"""Times per case (issue 31, item 12): each case's compute time is a
summary column (``compute_s``) and JUnit's ``time``; a family's testcase
carries its cases' total."""

from xml.etree import ElementTree as ET

import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases
from .test_dispersion import DISP, _file


def test_each_cases_compute_time_is_a_summary_column_and_junits_time(tmp_path):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures", "--batch-size", "1"])
    s = vv.open_run(out).summary
    assert list(s.columns)[-1] == "compute_s" and (s.compute_s > 0).all()
    # One case a batch: each case's time is its batch's, measured, well under the run's wall time.
    total = vv.open_run(out).manifest["settings"]["compute_s"]
    assert s.compute_s.sum() <= total * 1.001
    junit = tmp_path / "j.xml"
    main(["gate", str(out), "--junit", str(junit)])
    times = {t.get("name"): float(t.get("time")) for t in ET.parse(junit).getroot().iter("testcase")}
    for cid, t in zip(s.case_id, s.compute_s):
        assert times[cid] == pytest.approx(t, abs=1e-6)


def test_a_batchs_time_is_shared_by_samples_and_a_family_sums_its_cases(tmp_path):
    d = _file(tmp_path, DISP, extra="percentile = 50")
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    run = vv.open_run(out)
    s = run.summary
    per_sample = s.compute_s / (s.duration_s / 600.0)      # 600 s steps: shares go with the samples
    assert per_sample.max() / per_sample.min() < 1.2
    (f,) = run.gate().families
    assert f.compute_s == pytest.approx(s.compute_s.sum(), rel=1e-9) and f.compute_s > 0
    junit = tmp_path / "j.xml"
    main(["gate", str(out), "--junit", str(junit)])
    (tc,) = [t for t in ET.parse(junit).getroot().iter("testcase") if t.get("name").startswith("mc-gto (")]
    assert float(tc.get("time")) == pytest.approx(f.compute_s, abs=1e-6)

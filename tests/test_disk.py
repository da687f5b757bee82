"""Disk by default (issue 31, item 8): a dispersed family keeps its
summaries, and the time series of its failing draws and of its 10 worst per
model only, unless asked for every draw; a run that will write more than
100 MB says so before it starts."""

import os

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.pipeline import limits

from .test_dispersion import DISP, _file


def _family(tmp_path, samples=40):
    d = _file(tmp_path, DISP.replace("samples = 12", f"samples = {samples}"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 1.0\npercentile = 50") \
        .replace("[gate]", '[model]\nnames = ["calhoun-shah", "hcw"]\n[gate.model.hcw]\nmax_error_percent = 1000.0'
                 "\n[gate]", 1)
    (d / "mc.toml").write_text(text)
    return d


def _size(path):
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def test_a_dispersed_family_keeps_its_failing_and_worst_draws_series_only(tmp_path, capsys):
    d = _family(tmp_path)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    said = " ".join(capsys.readouterr().out.split())
    run = vv.open_run(out)
    s = run.summary
    want = set(s.loc[~s.passed, "case_id"])
    for model in ("calhoun-shah", "hcw"):
        sub = s[s.case_id.str.contains("@hcw") == (model == "hcw")]
        want |= set(sub.sort_values("max_error_percent", ascending=False).case_id[:limits.DRAW_SERIES_WORST])
    on_disk = {p.name for p in (out / "cases").iterdir()}
    assert on_disk == want and len(want) < len(s) == 80, (len(on_disk), len(want))
    assert "time series kept:" in said and "(--every-draw keeps every draw's)" in said
    for i in want:                         # every kept series is vouched for, and read back
        assert len(run.timeseries(i)) > 10
    assert main(["gate", str(out)]) in (0, 1)
    # The same command again resumes every batch and keeps the same files.
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    assert {p.name for p in (out / "cases").iterdir()} == want
    every = tmp_path / "every"
    main(["run", "--cases", str(d), "--out", str(every), "--no-progress", "--no-figures", "--every-draw"])
    assert len(list((every / "cases").iterdir())) == 80
    assert _size(out / "cases") < 0.5 * _size(every / "cases")


def test_a_run_that_will_write_more_than_100_mb_says_so_before_it_starts(tmp_path, capsys, monkeypatch):
    d = _family(tmp_path, samples=20)
    cases = vv.load_cases(d, lazy=True)
    est, what = limits.disk_estimate(cases, every_draw=True)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures", "--every-draw"])
    real = _size(out / "cases")
    assert 0.65 < est / real < 1.35, (est, real)   # the estimate's stated accuracy
    assert limits.disk_estimate(cases, summary_only=True)[0] == 0
    capsys.readouterr()
    monkeypatch.setattr(limits, "DISK_NOTE_BYTES", est / 2)   # this small run, as if it were a large one
    main(["run", "--cases", str(d), "--out", str(tmp_path / "o2"), "--no-progress", "--no-figures", "--every-draw"])
    err = " ".join(capsys.readouterr().err.split())
    assert f"this run will write about {est / 1e6:,.0f} MB" in err and "--summary-only" in err
    assert os.path.isdir(tmp_path / "o2")

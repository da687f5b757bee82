"""The Python API: the manual's example (docs/manual/api.md) runs as written, a library-written
run passes the CLI's gate, in-memory runs equal written ones."""

import re
from pathlib import Path

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, without_time, write_cases

API_PAGE = Path(__file__).resolve().parent.parent / "docs" / "manual" / "api.md"


@pytest.mark.slow
def test_the_readme_example_runs_as_written(tmp_path, monkeypatch, capsys):
    text = API_PAGE.read_text()
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(block, "docs/manual/api.md", "exec"), ns)
    run, again, verdict = ns["run"], ns["again"], ns["verdict"]
    assert list(run.summary.case_id) == ["drift-1000m-gto", "drift-100m-gto"]  # registry order
    assert verdict.passed and not verdict.failing and bool(verdict)
    assert list(ns["ts"].columns)[:2] == ["t_s", "leader_x_km"]
    assert again.summary.equals(run.summary)
    # A library-written run is complete: the CLI's gate accepts it.
    capsys.readouterr()
    assert main(["gate", str(tmp_path / "results" / "x")]) == 0
    assert "gate: PASSED: 2 of 2 cases pass" in capsys.readouterr().out


def test_in_memory_run_equals_the_written_one(tmp_path):
    cases = vv.load_cases(write_cases(tmp_path / "c", pair=PAIR))
    mem = vv.run(cases, jobs=1)
    disk = vv.run(cases, out=tmp_path / "o", jobs=1, figures=False)
    assert mem.path is None and disk.path == tmp_path / "o"
    assert without_time(mem.summary).equals(without_time(disk.summary))
    assert mem.checks.equals(disk.checks)
    for i in mem.case_ids:
        assert np.array_equal(mem.timeseries(i).to_numpy(), disk.timeseries(i).to_numpy())
    v = mem.gate()
    assert not v.passed and v.failed_cases == ["pair-gto-tight"]
    (c,) = v.failing
    assert c.check == "max_error" and c.margin_percent < 0 and "> threshold 0.01 %" in c.description


def test_api_errors(tmp_path):
    with pytest.raises(vv.InputError, match="no cases to run"):
        vv.run([])
    with pytest.raises(vv.RegistryError) as ei:
        vv.load_cases(ids=["drift-100m-gtoo"])
    assert "did you mean 'drift-100m-gto'" in ei.value.problems[0]
    with pytest.raises(vv.RunError, match="no such run directory"):
        vv.open_run(tmp_path / "nowhere")
    r = vv.run(vv.load_cases(ids=["drift-100m-leo"]), jobs=1)
    with pytest.raises(vv.InputError, match="no case 'drift-100m-le' in this run .did you mean 'drift-100m-leo'"):
        r.timeseries("drift-100m-le")
    assert issubclass(vv.RunError, vv.UserError) and issubclass(vv.UserError, ValueError)


def test_figures_survive_a_lost_drawing_process(tmp_path):
    """The spawned drawer killed mid-run: the figures are drawn here instead,
    none is missing and the run still completes."""
    from vtxo_validate.figures_worker import FigureDrawer
    from vtxo_validate.pipeline.engine import run_batch
    cases = vv.load_cases(write_cases(tmp_path / "c", pair=PAIR))
    results = run_batch(cases)
    d = FigureDrawer(tmp_path / "o", {"pair": [c.case_id for c in cases]}, parallel=True)
    d.proc.kill()
    d.proc.join()
    for r in results:
        d.offer(r["case"].case_id, r)
    paths = d.finish(lambda i: pytest.fail("nothing to load"))
    assert paths == ["figures/pair-error.png", "figures/pair-paths.png"]
    assert all((tmp_path / "o" / p).stat().st_size > 10_000 for p in paths)

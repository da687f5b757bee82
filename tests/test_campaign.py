"""Campaigns: executors give bit-identical numbers, a killed run resumes
without recomputing, summary-only mode, sweeps."""

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from vtxo_validate.cases.registry import RegistryError, load_registry
from vtxo_validate.cli import main

from .campaign_cases import PAIR, SWEEP, untimed, write_cases


def _run(cases, out, *extra):
    return main(["run", "--cases", str(cases), "--out", str(out), "--no-progress", *extra])


def _same_results(a, b, ids):
    assert untimed(a / "summary.csv") == untimed(b / "summary.csv")
    assert (a / "checks.csv").read_bytes() == (b / "checks.csv").read_bytes()
    for i in ids:
        ta = pd.read_parquet(a / "cases" / i / "timeseries.parquet")
        tb = pd.read_parquet(b / "cases" / i / "timeseries.parquet")
        assert ta.equals(tb), i  # bit for bit, every column


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    return write_cases(tmp_path_factory.mktemp("c"), sweep=SWEEP)


@pytest.fixture(scope="module")
def reference(sweep_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    assert _run(sweep_dir, out, "--jobs", "1", "--batch-size", "2", "--no-figures") == 0
    return out


def test_sweep_expands_into_named_cases(sweep_dir):
    cases = load_registry(sweep_dir)
    assert [c.case_id for c in cases] == [
        f"sweep-heo-inc_deg{i}-separation_km{k}" for i in (10, 40, 70) for k in (0, 1)]
    c = cases[3]
    assert c.elements["inc_deg"] == 40.0 and c.separation_km == (0.9, -0.4, 0.25)
    assert dict(c.sweep) == {"orbit.inc_deg": 40.0, "formation.separation_km": [0.9, -0.4, 0.25]}
    assert c.error_at[0][0] == pytest.approx(0.5 * c.period_s, rel=1e-15)


def test_bad_sweep_is_reported_with_key_and_fix(tmp_path):
    bad = SWEEP.replace('"orbit.inc_deg" = {start = 10, stop = 70, step = 30}',
                        '"orbit.inclination" = [1, 2]\n"run.orbits" = {start = 1, stop = 2}')
    write_cases(tmp_path, bad=bad)
    with pytest.raises(RegistryError) as ei:
        load_registry(tmp_path)
    text = "\n".join(ei.value.problems)
    assert 'sweep."orbit.inclination": not a sweepable key' in text and "orbit.inc_deg" in text
    assert 'sweep."run.orbits": range table' in text and "step" in text


def test_process_pool_equals_in_process_bit_for_bit(sweep_dir, reference, tmp_path):
    out = tmp_path / "pool"
    assert _run(sweep_dir, out, "--jobs", "2", "--batch-size", "2", "--no-figures") == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["executor"] == "process-pool:2"
    _same_results(reference, out, [c.case_id for c in load_registry(sweep_dir)])


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::ResourceWarning",
                            "ignore::pytest.PytestUnraisableExceptionWarning")
def test_dask_cluster_equals_local_run(sweep_dir, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address="127.0.0.1:0") as cluster:  # a free port: None still binds 8787
        out = tmp_path / "dask"
        assert _run(sweep_dir, out, "--scheduler", cluster.scheduler_address, "--batch-size", "2",
                    "--no-figures") == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["executor"].startswith("dask:tcp://")
    _same_results(reference, out, [c.case_id for c in load_registry(sweep_dir)])


def test_summary_only_keeps_summary_and_checks(sweep_dir, reference, tmp_path):
    out = tmp_path / "s"
    assert _run(sweep_dir, out, "--jobs", "1", "--batch-size", "2", "--summary-only") == 0
    assert not (out / "cases").exists() and not (out / "figures").exists()
    assert untimed(out / "summary.csv") == untimed(reference / "summary.csv")
    assert (out / "checks.csv").read_bytes() == (reference / "checks.csv").read_bytes()


def test_rerun_recomputes_nothing_and_changed_input_recomputes(sweep_dir, reference, tmp_path, capsys):
    out = tmp_path / "again"
    assert _run(sweep_dir, out, "--jobs", "1", "--batch-size", "2", "--no-figures") == 0
    parts = {p.name: p.stat().st_mtime_ns for p in (out / ".campaign").iterdir()}
    capsys.readouterr()
    assert _run(sweep_dir, out, "--jobs", "1", "--batch-size", "2", "--no-figures") == 0
    assert "3 of 3 batches reused" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in (out / ".campaign").iterdir()} == parts
    # A changed threshold changes the inputs of every batch: nothing is reused.
    changed = write_cases(tmp_path / "c2", sweep=SWEEP.replace("max_error_percent = 12.0",
                                                                "max_error_percent = 11.5"))
    assert _run(changed, out, "--jobs", "1", "--batch-size", "2", "--no-figures") == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["computed_batches"] == 3 and man["settings"]["reused_batches"] == 0


@pytest.mark.slow
def test_killed_campaign_resumes_and_equals_an_uninterrupted_run(tmp_path):
    """A real SIGKILL as soon as the first batch is recorded, then the same
    command again. Every assertion holds whenever the kill lands (before,
    during or after any later batch): the rerun reuses exactly the parts
    present at the kill, computes the rest, and equals an uninterrupted run."""
    cases = write_cases(tmp_path / "c", sweep=SWEEP.replace("orbits = 1", "orbits = 3"), pair=PAIR)
    ids = [c.case_id for c in load_registry(cases)]
    cmd = [sys.executable, "-m", "vtxo_validate", "run", "--cases", str(cases), "--jobs", "1",
           "--batch-size", "1", "--no-figures", "--no-progress"]
    whole = tmp_path / "whole"
    subprocess.run(cmd + ["--out", str(whole)], check=False, capture_output=True, timeout=600)

    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parts_dir = out / ".campaign"
    deadline = time.monotonic() + 300
    while not (parts_dir.is_dir() and any(parts_dir.glob("*.json"))):
        assert proc.poll() is None, "the run ended before its first batch was recorded"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts_dir.glob("*.json")}
    assert 0 < len(before) <= len(ids)
    assert not (out / "manifest.json").exists()  # incomplete, and says so
    assert main(["gate", str(out)]) == 2

    r = subprocess.run(cmd + ["--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr  # PAIR has a failing case by design
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["reused_batches"] == len(before)
    assert man["settings"]["computed_batches"] == len(ids) - len(before)
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts_dir.glob("*.json")}
    assert all(after[k] == v for k, v in before.items()), "a finished batch was rewritten"
    _same_results(whole, out, ids)


def test_bad_jobs_is_a_usage_error(sweep_dir, tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:
        main(["run", "--cases", str(sweep_dir), "--jobs", "0"])
    assert ei.value.code == 2
    assert "must be >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_unreachable_scheduler_is_a_usage_error(sweep_dir, tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    from vtxo_validate.pipeline import executors
    monkeypatch.setattr(executors, "SCHEDULER_ANSWER_S", 1.0)
    assert _run(sweep_dir, tmp_path / "o", "--scheduler", "tcp://127.0.0.1:1") == 2
    assert "--scheduler tcp://127.0.0.1:1: no Dask scheduler answered within 1 s" in capsys.readouterr().err


def test_progress_bar_draws_on_a_stream_and_stays_quiet_when_off():
    import io

    from vtxo_validate.pipeline.campaign import progress_bar
    s = io.StringIO()
    p = progress_bar(10, True, s)
    p.update(5)
    p.update(5)
    p.close()
    assert "10/10" in s.getvalue() and "case/s" in s.getvalue() and s.getvalue().endswith("\n")
    q = io.StringIO()
    p = progress_bar(10, False, q)
    p.update(10)
    p.close()
    assert q.getvalue() == ""


def test_stale_temporary_files_of_a_killed_run_are_cleared(sweep_dir, tmp_path):
    out = tmp_path / "o"
    (out / ".campaign").mkdir(parents=True)
    stale = out / ".campaign" / ".batch-000000-0.json.abc.tmp"
    stale.write_text("half a file")
    assert _run(sweep_dir, out, "--jobs", "1", "--no-figures") == 0
    assert not stale.exists() and not list(out.rglob("*.tmp"))

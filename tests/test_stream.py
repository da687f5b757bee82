"""Streamed campaigns: dispersed families built where they run, the Parquet
summary dataset, the column reader past CSV_MAX_ROWS, invariance across
executors, batch sizes and resume, and a real Dask cluster over TCP."""

import dataclasses
import json
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.pipeline import dataset

from .campaign_cases import untimed

CASE = """family = "mc-gto"
description = "the paper's GTO with insertion errors and a separation dispersion"
[formation]
separation_km = [0.1, 0.02, -0.03]
[run]
orbits = 1
sample_step_s = 300.0
[gate]
max_error_percent = {thr}
percentile = 90
confidence = 0.9
[dispersion]
samples = {n}
seed = 3
[dispersion.keys]
"orbit.inc_deg" = {{ truncnorm = [5.0, 1.0, 0.0, 10.0] }}
"orbit.ta_deg" = {{ normal = [10.0, 0.5] }}
"formation.separation_km" = {{ uniform = [[0.05, 0.01, -0.04], [0.5, 0.03, -0.02]] }}
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 5.0
raan_deg = 20.0
aop_deg = 30.0
ta_deg = 10.0
[[orbit]]
name = "heo"
sma_km = 30000.0
ecc = 0.5
inc_deg = 40.0
raan_deg = 60.0
aop_deg = 70.0
ta_deg = 15.0
"""


def _cases(tmp_path, n=20, thr=0.9, name="c"):
    d = tmp_path / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "mc.toml").write_text(CASE.format(n=n, thr=thr))
    return d


def _frame(run):
    df = run.summary.sort_values("case_id").reset_index(drop=True)
    return df[[c for c in df.columns if c not in ("model", "compute_s")]]   # a measured time is no result


def test_draws_build_the_eager_registrys_cases_bit_for_bit(tmp_path):
    """A Draws slice built alone (and after a pickle round trip, as a
    worker receives it) gives the cases the eager registry draws there."""
    d = _cases(tmp_path)
    eager = vv.load_cases(d)
    (lazy,) = vv.load_cases(d, lazy=True)
    assert len(lazy) == 40 and lazy.per_draw == 2
    got = [c for s in lazy.slices(7) for c in pickle.loads(pickle.dumps(s)).build()[0]]
    strip = lambda c: {k: v for k, v in c.to_json().items() if k != "source_file"}  # noqa: E731
    assert [c.case_id for c in got] == [c.case_id for c in eager]
    assert [strip(c) for c in got] == [strip(c) for c in eager]


@pytest.mark.slow
def test_a_streamed_run_equals_the_eager_run_and_is_invariant(tmp_path):
    """The same cases, bit for bit, whether loaded at once or streamed, in
    this process or a pool of 2, in batches of 100 or 3, or resumed from a
    half-deleted run."""
    d = _cases(tmp_path)
    ref = _frame(vv.run(vv.load_cases(d), out=tmp_path / "eager", summary_only=True, jobs=1))
    lazy = vv.load_cases(d, lazy=True)
    a = vv.run(lazy, out=tmp_path / "a", summary_only=True, jobs=1)
    assert a.manifest["layout"] == "stream" and a.manifest["case_count"] == 40
    assert a.manifest["families"]["mc-gto"] == {"draws": 20, "rejected": 0, "first_rejection": None,
                                                 "refused": {}}
    assert _frame(a).equals(ref)
    b = vv.run(lazy, out=tmp_path / "b", summary_only=True, jobs=2, batch_size=3)
    assert _frame(b).equals(ref)
    # Resume: remove half the batches' parts; the rerun recomputes those alone.
    parts = sorted((tmp_path / "b" / ".campaign").glob("batch-*.json"))
    for p in parts[::2]:
        p.unlink()
    c = vv.run(lazy, out=tmp_path / "b", summary_only=True, jobs=1, batch_size=3)
    assert c.manifest["settings"]["reused_batches"] == len(parts) // 2
    assert _frame(c).equals(ref)
    # (their measured compute times aside)
    assert dataclasses.replace(a.gate().families[0], compute_s=0) == dataclasses.replace(c.gate().families[0],
                                                                                        compute_s=0)


def test_past_csv_max_rows_the_run_is_a_dataset_read_by_columns(tmp_path, monkeypatch, capsys):
    """Above CSV_MAX_ROWS the manifest holds no case ids, no summary.csv is
    written (a stale one is removed), and the verdict from the columns is
    the classic reader's, statistics and all."""
    d = _cases(tmp_path, thr=0.45)
    out = tmp_path / "o"
    small = vv.run(vv.load_cases(d, lazy=True), out=out, summary_only=True, jobs=1)
    assert (out / "summary.csv").is_file() and small.manifest["case_ids"]
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 10)
    big = vv.run(vv.load_cases(d, lazy=True), out=out, summary_only=True, jobs=1)
    assert isinstance(big, vv.api.DatasetRun) and big.manifest["case_ids"] is None
    assert not (out / "summary.csv").exists() and not (out / "checks.csv").exists()
    assert _frame(big).equals(_frame(small))
    fs, fb = small.gate().families[0], big.gate().families[0]
    # 0.45 % fails 5 of 40 of these draws: the family is judged on them (its measured time aside)
    assert dataclasses.replace(fs, compute_s=0) == dataclasses.replace(fb, compute_s=0) and not fb.passed
    assert len(big.checks) == 40 and big.case_ids == small.case_ids
    assert main(["gate", str(out)]) == 1
    printed = capsys.readouterr().out
    assert "FAIL          family mc-gto, gated at the 90th percentile with 90 % confidence" in printed
    assert "mc-gto-gto-mc0 " not in printed  # a family past the CSV rows is reported by its statistics
    with pytest.raises(vv.RunError, match="keeps its summary as a Parquet dataset"):
        vv.budget(out)


@pytest.mark.parametrize("damage", ["flip", "delete", "swap"])
def test_a_damaged_dataset_is_refused(tmp_path, monkeypatch, damage):
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 10)
    d = _cases(tmp_path)
    out = tmp_path / "o"
    vv.run(vv.load_cases(d, lazy=True), out=out, summary_only=True, jobs=1, batch_size=10)
    files = sorted((out / "summary").glob("*.parquet"))
    if damage == "flip":
        b = bytearray(files[1].read_bytes())
        b[len(b) // 2] ^= 1
        files[1].write_bytes(bytes(b))
    elif damage == "delete":
        files[1].unlink()
    else:
        a, b = files[0].read_bytes(), files[1].read_bytes()
        files[0].write_bytes(b)
        files[1].write_bytes(a)
    assert main(["gate", str(out)]) == 2
    with pytest.raises(vv.RunError):
        vv.open_run(out)


def test_a_single_dispersed_case_is_selected_by_id(tmp_path):
    d = _cases(tmp_path)
    picked = vv.load_cases(d, ids=["mc-gto-heo-mc7"], lazy=True)
    cases, rejected = picked[0].build()
    assert [c.case_id for c in cases] == ["mc-gto-heo-mc7"] and not rejected
    # Picked by id, streamed or loaded at once, the draw is the same case, judged alone (issue 31, item 7).
    assert cases[0].to_json() == vv.load_cases(d, ids=["mc-gto-heo-mc7"])[0].to_json()
    assert cases[0].gate_percentile is None and cases[0].gate_confidence is None
    whole = [c for c in vv.load_cases(d) if c.case_id == "mc-gto-heo-mc7"][0]
    assert whole.gate_percentile is not None
    import dataclasses
    assert dataclasses.replace(whole, gate_percentile=None, gate_confidence=None).to_json() == cases[0].to_json()


def test_every_draw_rejected_where_they_run_is_exit_2(tmp_path, capsys):
    """A mass of U(-100, 120) kg is valid at its median (10 kg); the one
    sample of seed 3 draws -82.6 kg. Found where the draws are built: exit
    2 naming the fix."""
    text = CASE.format(n=1, thr=1.0).replace('"orbit.ta_deg" = { normal = [10.0, 0.5] }',
                                             '"follower.mass_kg" = { uniform = [-100.0, 120.0] }')
    text = text.replace("[dispersion]", '[truth]\nbackend = "satkit"\nepoch_utc = "2024-03-20T00:00:00Z"\n'
                        '[dispersion]')
    d = tmp_path / "c"
    d.mkdir()
    (d / "mc.toml").write_text(text)
    (draws,) = vv.load_cases(d, lazy=True)
    assert draws.build()[1], "seed 3's one draw should be a negative mass"
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only"]) == 2
    err = capsys.readouterr().err
    assert "every one of its 1 draws gives an invalid case" in err and "follower.mass_kg" in err


@pytest.mark.slow
def test_a_streamed_run_resumes_after_sigkill(tmp_path):
    """A real SIGKILL once the first batch is recorded; the rerun reuses
    the recorded batches and its summary equals an uninterrupted run's."""
    d = _cases(tmp_path, n=60)
    cmd = [sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d), "--jobs", "1", "--batch-size", "4",
           "--summary-only", "--no-progress"]
    whole = tmp_path / "whole"
    subprocess.run(cmd + ["--out", str(whole)], check=False, capture_output=True, timeout=600)
    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not ((out / ".campaign").is_dir() and any((out / ".campaign").glob("*.json"))):
        assert proc.poll() is None, "the run ended before its first batch was recorded"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = len(list((out / ".campaign").glob("*.json")))
    r = subprocess.run(cmd + ["--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["reused_batches"] >= before >= 1
    assert untimed(out / "summary.csv") == untimed(whole / "summary.csv")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_dispersed_campaign_through_a_real_dask_cluster_over_tcp(tmp_path):
    """`dask scheduler` and two `dask worker` processes on TCP, as the
    README starts them; the campaign through them equals the in-process run."""
    pytest.importorskip("distributed")
    dask = shutil.which("dask") or pytest.fail("the dask command is not installed (pip install 'vtxo-validate[dask]')")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "wb")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", ":0", "--no-show"], stdout=log, stderr=log)]
    procs += [subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--no-dashboard", "--memory-limit", "0"],
                               stdout=log, stderr=log) for _ in range(2)]
    try:
        from dask.distributed import Client
        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(addr, timeout=5) as c:
                    if len(c.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, (tmp_path / "dask.log").read_text()[-2000:]
            time.sleep(0.5)
        d = _cases(tmp_path)
        r = subprocess.run([sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d), "--out",
                            str(tmp_path / "dask"), "--scheduler", addr, "--summary-only", "--batch-size", "6",
                            "--no-progress"], capture_output=True, text=True, timeout=600)
        assert r.returncode in (0, 1), r.stderr
        assert "family mc-gto, gated at the 90th percentile" in r.stdout
        man = json.loads((tmp_path / "dask" / "manifest.json").read_text())
        assert man["settings"]["executor"] == f"dask:{addr}" and man["case_count"] == 40
        here = vv.run(vv.load_cases(d, lazy=True), out=tmp_path / "here", summary_only=True, jobs=1)
        assert _frame(vv.open_run(tmp_path / "dask")).equals(_frame(here))
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


def test_the_family_statistics_are_computed_from_the_columns(tmp_path, monkeypatch):
    """The column verdict's pass fraction is the share of cases whose every
    check holds, recomputed from the checks dataset."""
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 10)
    d = _cases(tmp_path, thr=0.45)
    r = vv.run(vv.load_cases(d, lazy=True), out=tmp_path / "o", summary_only=True, jobs=1)
    ch = r.checks
    ok = (ch["value_percent"] <= ch["threshold_percent"]).groupby(ch["case_id"]).all()
    f = r.gate().families[0]
    assert f.cases == 40 and f.passing == int(ok.sum()) and 0 < f.passing < 40
    assert f.max_error_percentiles[-1][1] == pytest.approx(float(np.max(r.summary["max_error_percent"])), abs=0)


def test_a_draw_past_max_steps_is_rejected_where_it_runs(tmp_path, capsys):
    """run.orbits ~ U(1, 150) with --max-steps 40,000 (about 100 orbits):
    the median (75.5 orbits) passes the up-front estimate; each draw past
    the limit is left out and counted where it is built, never run."""
    text = CASE.format(n=12, thr=5.0).replace('"orbit.ta_deg" = { normal = [10.0, 0.5] }',
                                              '"run.orbits" = { uniform = [1.0, 150.0] }')
    text = text[:text.index("[[orbit]]")] + "[[orbit]]\nname = \"leo\"\nsma_km = 7000.0\necc = 0.01\n" \
        "inc_deg = 51.6\nraan_deg = 10.0\naop_deg = 20.0\nta_deg = 30.0\n"
    d = tmp_path / "c"
    d.mkdir()
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--summary-only", "--max-steps", "40000"]) in (0, 1)
    fam = json.loads((out / "manifest.json").read_text())["families"]["mc-gto"]
    r = vv.open_run(out)
    assert 0 < fam["rejected"] < 12 and len(r.case_ids) == 12 - fam["rejected"]
    assert "exceed the limit of 4e+04 per case" in fam["first_rejection"][1]
    assert r.summary["orbits"].max() <= 101.0
    assert f"mc-gto: {fam['rejected']} of 12 draws rejected" in capsys.readouterr().err


def test_a_lost_or_damaged_dataset_file_is_recomputed_on_resume(tmp_path):
    """A batch counts as finished only while the dataset files its part
    lists are whole: delete one and damage another, rerun, and those two
    batches are computed again; the rest are reused."""
    d = _cases(tmp_path)
    out = tmp_path / "o"
    lazy = vv.load_cases(d, lazy=True)
    ref = _frame(vv.run(lazy, out=out, summary_only=True, jobs=1, batch_size=8))
    files = sorted((out / "summary").glob("*.parquet"))
    files[0].unlink()
    (out / "checks" / files[2].name).write_bytes(b"not parquet")
    again = vv.run(lazy, out=out, summary_only=True, jobs=1, batch_size=8)
    assert again.manifest["settings"]["computed_batches"] == 2
    assert again.manifest["settings"]["reused_batches"] == len(files) - 2
    assert _frame(again).equals(ref)


def test_models_on_a_streamed_family_and_in_memory(tmp_path):
    """--model re-expands each draw for every model (ids <case>@<model>,
    the truth once per draw), and a streamed run kept in memory equals the
    written one."""
    d = _cases(tmp_path, n=5)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only", "--no-progress",
                 "--model", "calhoun-shah", "--model", "hcw"]) in (0, 1)
    r = vv.open_run(tmp_path / "o")
    ids = set(r.summary["case_id"])
    assert len(ids) == 20 and "mc-gto-heo-mc3@hcw" in ids and "mc-gto-heo-mc3" in ids
    assert set(r.summary["model"]) == {"calhoun-shah", "hcw"}
    lazy = vv.load_cases(d, lazy=True)
    mem = vv.run(lazy, jobs=1)
    disk = vv.run(lazy, out=tmp_path / "disk", summary_only=True, jobs=1)
    assert mem.path is None and _frame(mem).equals(_frame(disk))


@pytest.mark.parametrize("csv_rows", [10_000, 10])
def test_plain_cases_beside_a_dispersed_family_stream_with_it(tmp_path, monkeypatch, csv_rows):
    """A registry of a plain family and a dispersed one streams as one
    campaign: the plain cases are gated case by case, the family on its
    statistics, in both layouts (a plain case's dataset row once raised
    KeyError, exit 3)."""
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", csv_rows)
    d = _cases(tmp_path, n=6)
    plain = CASE.format(n=1, thr=0.05).replace('family = "mc-gto"', 'family = "plain"').replace(
        "percentile = 90\nconfidence = 0.9\n", "")
    (d / "plain.toml").write_text(plain[:plain.index("[dispersion]")] + plain[plain.index("[[orbit]]"):])
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--summary-only", "--no-progress", "--jobs", "1"]) == 1
    v = vv.open_run(out).gate()
    assert [f.family for f in v.families] == ["mc-gto"] and v.families[0].cases == 12
    assert {c.case_id for c in v.failing} <= {"plain-gto", "plain-heo"} and v.failing


def test_the_dataset_is_verified_file_by_file_and_names_the_file(tmp_path, monkeypatch):
    """dataset.load reads one file at a time and keeps no statistical
    family's check rows; each tampering is refused with the file it is in:
    check rows out of order, a max_error check off its case's summary, a
    case id in two files, a file's case missing. (load is called on the
    files directly, past the manifest's digests, which would refuse any
    tampering first.)"""
    import pyarrow as pa
    import pyarrow.parquet as pq
    d = _cases(tmp_path, thr=0.45)
    out = tmp_path / "o"
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 10)
    run = vv.run(vv.load_cases(d, lazy=True), out=out, summary_only=True, jobs=1, batch_size=7)
    man = run.manifest
    cols = dataset.load(out, man)
    assert len(cols["plain"]["owner"]) == 0 and len(cols["ok"]) == 40 and cols["ok"].sum() == 35
    rels = man["summary_dataset"]
    check_rel = "checks" + rels[1][len("summary"):]

    def tampered(rel, edit):
        t = pq.read_table(out / rel)
        keep = t
        pq.write_table(edit(t), out / rel)
        try:
            with pytest.raises(vv.RunError) as e:
                dataset.load(out, man)
            return str(e.value)
        finally:
            pq.write_table(keep, out / rel)
    msg = tampered(check_rel, lambda t: t.take(pa.array(list(range(1, t.num_rows)) + [0])))
    assert check_rel in msg and "out of order" in msg
    col = "value_percent"
    msg = tampered(check_rel, lambda t: t.set_column(t.schema.get_field_index(col), col,
                                                     pa.array([v + 1.0 for v in t.column(col).to_pylist()])))
    assert check_rel in msg and "max_error check does not match" in msg
    first = pq.read_table(out / rels[0]).column("case_id")[0].as_py()
    msg = tampered(rels[1], lambda t: t.set_column(0, "case_id", pa.array([first] + t.column(0).to_pylist()[1:])))
    # A case id replaced by another batch's: both files name a case the other lacks, so both are named.
    assert rels[1] in msg and "disagree on the cases" in msg
    msg = tampered(rels[1], lambda t: t.slice(1))
    assert rels[1] in msg
    assert dataset.load(out, man)["ok"].sum() == 35          # every file put back: read as before

"""Every defect of the house-in-order review (sections 3-5), reproduced and
now refused: exit 2 with a one-line message naming the file or flag, the key
and the fix; the lock; workers that die with their parent; a case's numbers
independent of its batch-mates.

Real runs throughout, on small real case files (tests/campaign_cases.py).
"""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, SWEEP, write_cases

ANALYSIS_ONLY = """\
family = "an"
[analysis]
focal_m = 1000.0
[control]
kp_s2 = 1.0
kd_s = 1.0
[run]
orbits = 4
sample_step_s = 60.0
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""


def _cli(capsys, *argv):
    capsys.readouterr()
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line(err):
    return len(err.strip().splitlines()) == 1


# --- section 3: input that ended in a traceback --------------------------------------------------

@pytest.mark.parametrize("edit,message", [
    (lambda s: s.replace("[formation]", "orbit = [1, 2]\n[formation]").split("[[orbit]]")[0],
     "orbit[0]: expected a table, got 1"),
    (lambda s: s.replace('family = "pair"', 'family = "pair\\n"'), "family: 'pair\\n' is not a valid name"),
    (lambda s: s.replace('name = "meo"', 'name = "meo\\n"'), "orbit[0].name: 'meo\\n' is not a valid name"),
    (lambda s: s.replace("[0.3, -0.2, 0.4]", "[-26560.0, 0.0, 0.0]"),
     "formation.separation_km: the FollowerSat starts"),
    (lambda s: s.replace("[0.3, -0.2, 0.4]", "[-20000.0, 0.0, 0.0]"),
     "formation.separation_km: the FollowerSat's perigee radius 1101.2 km is inside the Earth on orbit meo"),
])
def test_bad_case_file_exits_2_naming_the_key(tmp_path, capsys, edit, message):
    d = write_cases(tmp_path / "c", pair=edit(PAIR))
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o", "--jobs", "1")
    assert code == 2 and message in err, err
    assert str(d / "pair.toml") in err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_follower_at_the_earths_centre_is_refused_not_nan(tmp_path, capsys):
    # The meo leader starts at radius 26,560 (1 - 0.05^2)/(1 + 0.05 cos 300 deg) km; the follower
    # offset by minus the leader's position sits at the centre.
    import math
    c = vv.load_cases(write_cases(tmp_path / "ok", pair=PAIR))[0]
    r = [-x for x in c.leader_state0_km_kms[:3]]
    d = write_cases(tmp_path / "c", pair=PAIR.replace("[0.3, -0.2, 0.4]", json.dumps(r)))
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o")
    assert code == 2 and "the FollowerSat starts 0.0 km from the Earth's centre, inside the Earth" in err
    assert math.isfinite(c.period_s)


def test_analysis_only_directory(tmp_path, capsys):
    d = write_cases(tmp_path / "c", an=ANALYSIS_ONLY)
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o")
    assert code == 2 and "no validation cases (only analysis families?)" in err and _one_line(err)
    # `cases` lists what is there (the analysis family) instead of a traceback.
    code, out, err = _cli(capsys, "cases", "--cases", d)
    assert code == 0 and "analysis family an" in out and "0 cases in 0 files" in out


def test_out_naming_a_file_or_an_unwritable_place(tmp_path, capsys):
    cases = write_cases(tmp_path / "c", pair=PAIR)
    f = tmp_path / "file"
    f.write_text("keep me")
    code, _, err = _cli(capsys, "run", "--cases", cases, "--out", f)
    assert code == 2 and "--out" in err and "is a file, not a directory" in err and _one_line(err)
    assert f.read_text() == "keep me"
    # /proc refuses new entries even to root: the stand-in for a read-only directory.
    code, _, err = _cli(capsys, "run", "--cases", cases, "--out", "/proc/vtxo-out")
    assert code == 2 and "--out /proc/vtxo-out: cannot write there" in err and _one_line(err)
    # A folder of the user's is not a run directory: a run deletes its stale files, so it is refused.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    code, _, err = _cli(capsys, "run", "--cases", cases, "--out", tmp_path / "mine")
    assert code == 2 and "not empty and not a vtxo-validate run directory (holds thesis.tex)" in err


def test_dangling_symlink_directory_and_fifo_named_toml(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    (d / "gone.toml").symlink_to(tmp_path / "nowhere.toml")
    (d / "dir.toml").mkdir()
    os.mkfifo(d / "pipe.toml")  # opened blocking, this hung the loader
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o")
    assert code == 2
    assert "gone.toml: a dangling symbolic link" in err
    assert "dir.toml: is a directory; a case file must be a regular *.toml file" in err
    assert "pipe.toml: is not a regular file (a FIFO, socket or device)" in err


def test_scheduler_without_dask(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as without the extra
    d = write_cases(tmp_path / "c", pair=PAIR)
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o", "--scheduler", "tcp://x:8786")
    assert code == 2 and "--scheduler tcp://x:8786: needs Dask" in err and "[dask]" in err and _one_line(err)


@pytest.mark.parametrize("edit,message", [
    (lambda s: s.replace("orbits = 2\nsample_step_s = 300.0", "orbits = 1e9\nsample_step_s = 1e15"),
     "an estimated 4e+11 truth integrator steps (1e+09 orbits"),
    (lambda s: s.replace("[run]", "[control]\nkp_s2 = 1e6\nkd_s = 1.0\n[run]"),
     "steps of at most 2/|pole|"),
])
def test_runaway_work_is_refused_before_it_runs(tmp_path, capsys, monkeypatch, edit, message):
    d = write_cases(tmp_path / "c", pair=edit(PAIR))
    from vtxo_validate.pipeline import engine

    def never(cases):
        raise AssertionError("the engine ran a case that should have been refused up front")
    monkeypatch.setattr(engine, "run_batch", never)  # refused before any numerics
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o", "--jobs", "1")
    assert code == 2 and message in err and "raise the limit with --max-steps" in err, err
    assert "pair.toml: case pair-meo" in err
    assert not (tmp_path / "o" / "summary.csv").exists()


def test_runaway_sky_grid_is_refused(tmp_path, capsys):
    code, _, err = _cli(capsys, "analyze", "pointing", "--step-deg", "0.05", "--out", tmp_path / "a")
    assert code == 2 and "--step-deg 0.05: 25,927,200 sky directions" in err and "--max-directions" in err


def test_jobs_capped_at_the_cpus_and_zero_refused(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o", "--jobs", "10000",
                        "--no-figures")
    from vtxo_validate.pipeline.limits import cpu_count
    assert code == 1  # pair-gto-tight fails its gate by design
    assert f"--jobs 10000 capped at the {cpu_count()} CPUs" in err
    man = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert man["settings"]["executor"] in ("in-process", f"process-pool:{min(cpu_count(), 1)}")
    for bad in ("0", "-3", "two"):
        with pytest.raises(SystemExit) as ei:
            main(["run", "--cases", str(d), "--jobs", bad])
        assert ei.value.code == 2
        assert "--jobs" in capsys.readouterr().err
    with pytest.raises(vv.InputError, match="jobs = 0"):
        vv.run(vv.load_cases(d), jobs=0)


def test_analyze_input_errors_are_exit_2_and_bugs_exit_3(tmp_path, capsys, monkeypatch):
    code, _, err = _cli(capsys, "analyze", "window", "--windows-h", "1,40", "--out", tmp_path / "a")
    assert code == 2 and "falls outside the run" in err and _one_line(err)
    from vtxo_validate.deltav import analysis as an

    def broken(*a, **k):
        raise ValueError("operands could not be broadcast together")  # a numpy error: a bug, not input
    monkeypatch.setattr(an, "windows", broken)
    code, _, err = _cli(capsys, "analyze", "window", "--out", tmp_path / "a")
    assert code == 3 and "internal error" in err


def test_lifetime_reports_the_windows_it_skips(tmp_path, capsys):
    # 1.47 orbits (56,003 s), first apogee at 19,048 s: the reconfiguration ends at the next
    # window's start, apogee + period - H/2, past the run's end for H = 0.5 h (56,248 s) only.
    d = write_cases(tmp_path / "c", an=ANALYSIS_ONLY.replace("orbits = 4", "orbits = 1.47")
                    .replace("[analysis]", "[analysis]\napogee = 1\nsearch_h = 0.0"))
    code, out, err = _cli(capsys, "analyze", "lifetime", "--cases", d, "--family", "an",
                          "--out", tmp_path / "a")
    assert code == 0, err
    assert "lifetime: window 0.5 h skipped: the window" in err and "falls outside the run" in err
    assert "window 1 h skipped" not in err and "window 4 h skipped" not in err


def test_compare_report_gate_outputs_that_cannot_be_written(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    run = tmp_path / "r"
    assert main(["run", "--cases", str(d), "--out", str(run), "--jobs", "1", "--no-progress"]) == 1
    f = tmp_path / "f"
    f.write_text("x")
    code, _, err = _cli(capsys, "compare", run, run, "--out", f)
    assert code == 2 and f"--out {f}: is a file, not a directory" in err and _one_line(err)
    code, _, err = _cli(capsys, "report", run, "--out", tmp_path)
    assert code == 2 and f"--out {tmp_path}: is a directory; give a file name" in err and _one_line(err)
    code, _, err = _cli(capsys, "report", run, "--out", "/proc/nowhere/r.html")
    assert code == 2 and "cannot write there" in err
    code, _, err = _cli(capsys, "gate", run, "--junit", "/proc/nowhere/j.xml")
    assert code == 2 and "--junit /proc/nowhere/j.xml: its folder" in err and "cannot write there" in err


def test_case_limit_counts_every_file_and_cases_parses_once(tmp_path, capsys, monkeypatch):
    from vtxo_validate.cases import registry
    d = write_cases(tmp_path / "c", pair=PAIR, other=PAIR.replace('family = "pair"', 'family = "other"'))
    monkeypatch.setattr(registry, "MAX_CASES", 3)  # 2 plain [[orbit]] tables per file, no sweep
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o")
    assert code == 2 and "pair.toml: brings the registry to 4 cases, more than the 3 one run may hold" in err
    monkeypatch.undo()
    calls = []
    real = registry._file_cases
    monkeypatch.setattr(registry, "_file_cases", lambda p, lazy=False: calls.append(p) or real(p, lazy))
    code, out, _ = _cli(capsys, "cases", "--cases", d)
    assert code == 0 and len(calls) == 2  # one parse per file


def test_sweep_labels_never_collide():
    from vtxo_validate.cases.sweep import value_label as _value_label
    vals = [1.0000001, 1.0000002, 1e-7, 1.1e-7, 30.0, 30]
    labels = [_value_label(v, i) for i, v in enumerate(vals)]
    assert len(set(labels[:4])) == 4 and labels[4] == labels[5] == "30"


# --- section 3: interrupts ------------------------------------------------------------------------

def _long_campaign(tmp_path, n_orbits="600"):
    # 62 cases of n_orbits each: at 600, about 30 s of work on 2 CPUs, so a
    # signal sent once the first batch is done finds the run still running
    # (at 60 the Taylor truth finished the whole run in under 3 s, and a
    # slow poll could miss it).
    return write_cases(tmp_path / "c", sweep=SWEEP.replace("orbits = 1\n", f"orbits = {n_orbits}\n")
                       .replace("step = 30}", "step = 2}"))


@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted (Ctrl-C)"),
                                           (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_interrupt_has_its_own_exit_code_and_message(tmp_path, sig, code, word):
    d = _long_campaign(tmp_path)
    # The child gets Ctrl-C's default action whatever this process inherited:
    # a shell runs a background job with SIGINT ignored, and Python keeps an
    # ignored SIGINT ignored (the run would finish, exit 1, and say nothing).
    p = subprocess.Popen([sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d), "--out",
                          str(tmp_path / "o"), "--jobs", "1", "--batch-size", "1", "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    parts = tmp_path / "o" / ".campaign"
    deadline = time.time() + 120
    while time.time() < deadline and not (parts.is_dir() and any(parts.iterdir())):
        time.sleep(0.1)
    assert p.poll() is None, "the campaign ended before it could be interrupted: make it longer"
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert word in err and "the same command resumes" in err and "Traceback" not in err


def _children(pid):
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline") as fh:
            return fh.read()
    except OSError:
        return ""


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_pool_workers_die_with_their_parent(tmp_path, sig):
    d = _long_campaign(tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d), "--out",
                          str(tmp_path / "o"), "--jobs", "2", "--batch-size", "1", "--no-progress"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    kids = []
    while time.time() < deadline and len(kids) < 2:
        time.sleep(0.2)
        kids = [k for k in _children(p.pid) if "spawn_main" in _cmdline(k)]
    assert len(kids) >= 2, "the pool never started"
    time.sleep(1.0)
    p.send_signal(sig)
    p.wait(timeout=60)
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    assert not any(_alive(k) for k in kids), "a pool worker outlived its parent"


# --- section 4: a run directory that cannot be read wrongly ----------------------------------------

def test_summary_only_run_clears_an_older_full_run(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--jobs", "1", "--no-progress"]) == 1
    assert (out / "cases" / "pair-meo" / "timeseries.parquet").is_file() and (out / "figures").is_dir()
    bl = tmp_path / "bl"
    assert main(["compare", "--baseline", str(out), "--baseline-dir", str(bl), "--update-baseline"]) == 0
    assert main(["report", str(out)]) == 0
    assert main(["run", "--cases", str(d), "--out", str(out), "--jobs", "1", "--no-progress",
                 "--summary-only"]) == 1
    left = sorted(p.name for p in out.iterdir())
    assert left == [".campaign", ".lock", "checks.csv", "manifest.json", "summary.csv"], left
    code, _, err = _cli(capsys, "compare", "--baseline", out, "--baseline-dir", bl)
    assert code == 2 and "no time series for 2 cases" in err  # was: passed on the stale curves


def test_a_case_without_a_baseline_is_reported_and_fails(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out, bl = tmp_path / "o", tmp_path / "bl"
    assert main(["run", "--cases", str(d), "--out", str(out), "--jobs", "1", "--no-progress", "--no-figures"]) == 1
    assert main(["compare", "--baseline", str(out), "--baseline-dir", str(bl), "--update-baseline"]) == 0
    (bl / "pair-meo.csv").unlink()
    code, out_, _ = _cli(capsys, "compare", "--baseline", out, "--baseline-dir", bl)
    assert code == 1 and "no baseline  pair-meo" in out_ and "1 without baseline" in out_


def test_a_second_run_on_a_locked_directory_is_refused(tmp_path, capsys):
    from vtxo_validate.store import run_lock
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    out.mkdir()
    with run_lock(out):
        code, _, err = _cli(capsys, "run", "--cases", d, "--out", out, "--jobs", "1")
    assert code == 2 and f"another run is writing this directory (pid {os.getpid()} on" in err and _one_line(err)
    assert main(["run", "--cases", str(d), "--out", str(out), "--jobs", "1", "--no-progress"]) == 1  # free again


def test_two_runs_at_once_one_refused_one_complete(tmp_path):
    d = _long_campaign(tmp_path, "4")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d), "--out", str(out), "--jobs", "1",
           "--no-progress", "--no-figures"]
    a = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = out / ".lock"
    deadline = time.time() + 60
    while time.time() < deadline and not (lock.is_file() and lock.read_text()):
        time.sleep(0.05)
    b = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    a.communicate(timeout=300)
    assert a.returncode == 0
    assert b.returncode == 2 and "another run is writing this directory (pid" in b.stderr
    assert vv.open_run(out).gate().passed


def test_resume_key_includes_the_numerical_libraries():
    from vtxo_validate.provenance import code_fingerprint as _code_fingerprint
    from vtxo_validate.provenance import fingerprint_of, library_versions
    v = library_versions()
    assert {"numpy", "scipy", "truth"} <= set(v)
    assert _code_fingerprint() == fingerprint_of(v)
    keys = {fingerprint_of(v)} | {fingerprint_of({**v, k: "0.0.0"}) for k in v}
    assert len(keys) == len(v) + 1  # each library's version changes the key


def test_truth_reads_no_private_scipy_module():
    import ast
    from pathlib import Path

    import truth
    for f in Path(truth.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                assert not any("._" in n or n.startswith("_") and n != "" for n in names if "scipy" in n), f


# --- section 5: a case's numbers do not depend on its batch-mates -----------------------------------

@pytest.mark.slow
def test_every_registry_case_alone_equals_it_in_a_mixed_batch():
    from vtxo_validate.pipeline.engine import run_batch
    reg = vv.load_cases()
    base = [c for c in reg if c.case_id == "drift-100m-gto"][0]
    ctl = dataclasses.replace(base, case_id="x-controlled", kp_s2=(1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),
                              kd_s=(1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), orbits=0.1, duration_s=0.1 * base.period_s)
    j2 = dataclasses.replace([c for c in reg if c.case_id == "drift-1000m-molniya"][0], case_id="x-j2",
                             perturbations=("j2",))
    mixed = {r["case"].case_id: r for r in run_batch([ctl, reg[0], j2] + reg[1:])}
    for c in reg + [ctl, j2]:
        alone = run_batch([c])[0]
        for k in ("leader_km", "rho_truth_km", "rho_linear_km", "error_percent"):
            assert np.array_equal(alone[k], mixed[c.case_id][k]), (c.case_id, k)


def test_runaway_memory_and_analysis_gains_are_refused(tmp_path, capsys):
    """A batch whose estimated memory exceeds the limit, a PD loop too fast
    for the truth to fly, a list of a thousand runs: refused before any work."""
    many = SWEEP.replace("sample_step_s = 300.0", "sample_step_s = 0.2").replace(
        '"orbit.inc_deg" = {start = 10, stop = 70, step = 30}', '"orbit.inc_deg" = {start = 1, stop = 60, num = 60}')
    d = write_cases(tmp_path / "c", sweep=many)
    code, _, err = _cli(capsys, "run", "--cases", d, "--out", tmp_path / "o")
    assert code == 2 and "--batch-size 100: batches of cases with up to" in err and "GiB" in err
    assert "give --batch-size" in err and not (tmp_path / "o").exists()
    code, _, err = _cli(capsys, "analyze", "window", "--kp", "1e8", "--out", tmp_path / "a")
    assert code == 2 and "--kp/--kd: the fastest PD pole" in err and _one_line(err)
    with pytest.raises(SystemExit) as ei:
        main(["analyze", "focal", "--focal-m", ",".join(str(i + 1) for i in range(1001))])
    assert ei.value.code == 2 and "1,001 values, more than the 1,000" in capsys.readouterr().err


def test_every_package_of_the_source_is_in_the_wheel_list():
    """A subpackage missing from pyproject's packages works in the checkout
    and fails from the wheel (as vtxo_validate.models once did)."""
    import tomllib
    root = Path(__file__).resolve().parent.parent
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for top in ("vtxo_validate", "truth")
             for p in (root / top).rglob("__init__.py")}
    assert found <= listed, sorted(found - listed)

"""Hostile use: the nineteen defects of issue 15, one test (or a few) each.

Each test names its item. Every one of them failed on the code before its
fix; the fuzzer that keeps the next ones out is tests/test_fuzz.py. The
contract under test is the README's: a user error exits 2 with one line
naming the file or flag, the key and the fix; exit 3 is a bug of the
harness; nothing already written is lost or silently changed.
"""

import hashlib
import shutil
import sys
from pathlib import Path

import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases


def _run(cases, out, *extra):
    return main(["run", "--cases", str(cases), "--out", str(out), "--no-progress", "--jobs", "1", *extra])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real run of two cases (one fails its gate by design), with files and figures."""
    base = tmp_path_factory.mktemp("hostile")
    cases = write_cases(base / "c", pair=PAIR)
    assert _run(cases, base / "r") == 1
    return base / "r", cases


def digests(d):
    """{relative path: sha256} of every file under a run directory."""
    d = Path(d)
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _copy(run, tmp_path, name="r"):
    d = tmp_path / name
    shutil.copytree(run, d)
    return d


def _one_line(err):
    lines = [x for x in err.strip().splitlines() if x]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# 1. Outputs aimed at a run's own files ------------------------------------

@pytest.mark.parametrize("argv", [
    ["gate", "R", "--junit", "R/summary.csv"],
    ["gate", "R", "--summary-md", "R/checks.csv"],
    ["gate", "R", "--junit", "R/junit.xml"],                      # not vouched, but inside the run
    ["report", "R", "--out", "R/manifest.json"],
    ["report", "R", "--out", "R/cases/pair-meo/timeseries.parquet"],
    ["report", "R", "--out", "R/figures/pair-error.png"],
    ["compare", "R", "R", "--out", "R"],
    ["compare", "R", "R", "--out", "R/cases"],
    ["budget", "R", "--out", "R/figures"],
    ["breakdown", "pair-meo", "--cases", "C", "--threshold-percent", "5", "--out", "R"],
    ["analyze", "accel", "--out", "R/cases"],
    ["run", "--cases", "C", "--out", "R/cases/nested", "--no-progress"],
    ["gate", "R", "--junit", "C/pair.toml"],                      # the case file the manifest vouches for
])
def test_1_no_output_lands_on_a_run(run_dir, tmp_path, capsys, argv):
    r, cases = run_dir
    d = _copy(r, tmp_path)
    before = digests(d)
    argv = [x.replace("R", str(d), 1) if x.startswith("R") else x for x in argv]
    c = cases  # the case files the run's manifest records
    argv = [x.replace("C", str(c), 1) if x.startswith("C") else x for x in argv]
    case_before = (c / "pair.toml").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert "run directory" in line or "case file" in line, line
    assert digests(d) == before and (c / "pair.toml").read_bytes() == case_before
    vv.open_run(d)  # still a whole run


def test_1_owned_names_stay_writable(run_dir, tmp_path, capsys):
    r, _ = run_dir
    d = _copy(r, tmp_path)
    assert main(["report", str(d), "--out", str(d / "report.html")]) == 0   # its own run's page
    assert main(["gate", str(d), "--junit", str(tmp_path / "j.xml")]) == 1  # outside: fine (a case fails)
    other = _copy(r, tmp_path, "other")
    assert main(["report", str(d), "--out", str(other / "report.html")]) == 2  # another run's page is not its own
    vv.open_run(d), vv.open_run(other)


def test_1_symlink_into_a_run_is_refused(run_dir, tmp_path, capsys):
    r, _ = run_dir
    d = _copy(r, tmp_path)
    before = digests(d)
    link = tmp_path / "innocent.xml"
    link.symlink_to(d / "summary.csv")
    assert main(["gate", str(d), "--junit", str(link)]) == 2
    assert digests(d) == before


# 2. NaN never passes compare --baseline -----------------------------------

def _baseline(d, tmp_path):
    base = tmp_path / "base"
    assert main(["compare", "--baseline", str(d), "--baseline-dir", str(base), "--update-baseline"]) == 0
    return base


def test_2_nan_in_a_baseline_is_an_input_error(run_dir, tmp_path, capsys):
    r, _ = run_dir
    base = _baseline(r, tmp_path)
    p = base / "pair-meo.csv"
    lines = p.read_text().splitlines()
    t, _ = lines[3].split(",")
    lines[3] = f"{t},nan"
    p.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["compare", "--baseline", str(r), "--baseline-dir", str(base)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "pair-meo.csv" in line and "line 4" in line and "non-finite" in line


def test_2_a_nan_curve_regresses(run_dir, tmp_path, capsys):
    """A run whose error curve is all NaN, sealed as the run would seal it,
    against a good baseline: a regression, never `ok`."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    from vtxo_validate.store import read_manifest, write_manifest
    r, _ = run_dir
    base = _baseline(r, tmp_path)
    d = _copy(r, tmp_path)
    rel = "cases/pair-meo/timeseries.parquet"
    tab = pq.read_table(d / rel)
    nan = pa.array([float("nan")] * tab.num_rows)
    tab = tab.set_column(tab.schema.get_field_index("error_percent"), "error_percent", nan)
    buf = io.BytesIO()
    pq.write_table(tab, buf)
    (d / rel).write_bytes(buf.getvalue())
    man = read_manifest(d)
    man["files"][rel] = hashlib.sha256(buf.getvalue()).hexdigest()
    write_manifest(d / "manifest.json", man)
    capsys.readouterr()
    assert main(["compare", "--baseline", str(d), "--baseline-dir", str(base)]) == 1
    out = capsys.readouterr().out
    assert "REGRESSED pair-meo" in out and "not finite at" in out


# 3. Damaged evidence never passes ------------------------------------------

def _flip(p, at=0.5):
    b = bytearray(p.read_bytes())
    b[int(len(b) * at)] ^= 0x01
    p.write_bytes(bytes(b))


@pytest.mark.parametrize("damage", ["delete-case-folder", "flip-timeseries", "flip-case-json", "flip-figure",
                                    "flip-manifest", "truncate-manifest"])
def test_3_every_reader_verifies_every_file(run_dir, tmp_path, capsys, damage):
    r, _ = run_dir
    d = _copy(r, tmp_path)
    if damage == "delete-case-folder":
        shutil.rmtree(d / "cases" / "pair-meo")
    elif damage == "flip-timeseries":
        _flip(d / "cases" / "pair-gto-tight" / "timeseries.parquet")
    elif damage == "flip-case-json":
        _flip(d / "cases" / "pair-meo" / "case.json", 0.3)
    elif damage == "flip-figure":
        _flip(next((d / "figures").glob("*.png")))
    elif damage == "flip-manifest":  # inside a string the readers never parse (the platform)
        m = d / "manifest.json"
        m.write_bytes(m.read_bytes().replace(b'"platform": "', b'"platform": "X', 1))
    elif damage == "truncate-manifest":
        m = d / "manifest.json"
        m.write_bytes(m.read_bytes()[:-40])
    for argv in (["gate", str(d)], ["report", str(d), "--out", str(tmp_path / "x.html")],
                 ["compare", "--baseline", str(d)], ["budget", str(d), "--out", str(tmp_path / "b")],
                 ["compare", str(d), str(r), "--out", str(tmp_path / "c")]):
        capsys.readouterr()
        assert main(argv) == 2, argv
        _one_line(capsys.readouterr().err)
    with pytest.raises(vv.RunError):
        vv.open_run(d).gate()


# 4 and 9. A user's model that exits, raises or returns nonsense -------------

class _Exits:
    name = "exits"
    description = "calls sys.exit(0) from propagate"
    source = "tests"

    def propagate(self, batch):
        sys.exit(0)


class _Raises:
    name = "raises"
    description = "raises from propagate"
    source = "tests"

    def propagate(self, batch):
        return self._inner(batch)

    def _inner(self, batch):
        raise ZeroDivisionError("the model's own bug")


class _Strings:
    name = "strings"
    description = "returns text"
    source = "tests"

    def propagate(self, batch):
        return [["a", "b", "c"]]


@pytest.mark.parametrize("jobs", ["1", "2"])
@pytest.mark.parametrize("model,message", [
    ("_Exits", "propagate called sys.exit(0), which is never a success"),
    ("_Raises", "propagate raised ZeroDivisionError: the model's own bug"),
    ("_Strings", "propagate returned list, which is not an array of numbers"),
])
def test_4_9_a_models_escape_is_its_authors_input_error(tmp_path, capsys, jobs, model, message):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    code = main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures", "--jobs", jobs,
                 "--batch-size", "1", "--model", f"{__name__}:{model}"])
    err = capsys.readouterr().err
    assert code == 2, err
    first = err.strip().splitlines()[0]
    assert message in first and f"{__name__}:{model}" in first and "please report" not in err
    if model == "_Raises":  # the model's own traceback, down to its frame, for its author
        assert "the model's traceback:" in err and "in _inner" in err
    assert not (out / "manifest.json").exists()  # no run that looks finished
    with pytest.raises(vv.ModelError):
        vv.run(vv.load_cases(d), models=[f"{__name__}:{model}"])


# 5. A user's file in a run directory is never deleted ------------------------

@pytest.mark.parametrize("where", ["cases/pair-meo/notes.txt", "figures/mine.png", "figures/notes.txt",
                                   ".campaign/mine.json", "results.xlsx"])
def test_5_a_users_file_in_a_run_is_refused_and_kept(run_dir, tmp_path, capsys, where):
    r, cases = run_dir
    d = _copy(r, tmp_path)
    (d / where).write_text("the user's own notes")
    before = digests(d)
    capsys.readouterr()
    # The next run into the directory (another selection, so pair-meo's folder would be stale).
    assert main(["run", "pair-gto-tight", "--cases", str(cases), "--out", str(d), "--no-progress", "--jobs", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert where in line and "did not write" in line
    assert digests(d) == before
    vv.open_run(d)


def test_5_a_run_still_replaces_its_own_files(run_dir, tmp_path, capsys):
    r, cases = run_dir
    d = _copy(r, tmp_path)
    assert main(["run", "pair-gto-tight", "--cases", str(cases), "--out", str(d), "--no-progress", "--jobs", "1"]) == 1
    assert sorted(p.name for p in (d / "cases").iterdir()) == ["pair-gto-tight"]
    assert vv.open_run(d).case_ids == ["pair-gto-tight"]


# 6. Every command's --help ---------------------------------------------------

def _commands():
    from vtxo_validate.cli import _parser
    p = _parser()
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    out = [[]]
    for name, sp in sub.choices.items():
        out.append([name])
        for a in sp._actions:
            if a.__class__.__name__ == "_SubParsersAction":
                out += [[name, s] for s in a.choices]
    return out


@pytest.mark.parametrize("argv", _commands(), ids=lambda a: " ".join(a) or "top")
def test_6_every_help_answers(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    assert "usage: vtxo-validate" in capsys.readouterr().out


# Case files for items 7-17 ---------------------------------------------------

BASE = """\
family = "hostile"
description = "an eccentric, inclined orbit and a skew separation"
[formation]
separation_km = [0.1, -0.05, 0.03]
[run]
orbits = 1
sample_step_s = 600.0
[gate]
max_error_percent = 1000.0
{extra}
[[orbit]]
name = "gto"
perigee_radius_km = {rp}
apogee_radius_km = 42164.0
inc_deg = 27.0
raan_deg = 35.0
aop_deg = 120.0
ta_deg = 15.0
"""


def _case_file(tmp_path, extra="", rp=6778.0, **replace):
    text = BASE.format(extra=extra, rp=rp)
    for k, v in replace.items():
        text = text.replace(k, v)
    return write_cases(tmp_path / "c", hostile=text)


@pytest.fixture
def no_engine(monkeypatch):
    """The engine patched to fail if called: what must be refused up front is."""
    from vtxo_validate.pipeline import engine

    def never(*a, **k):
        raise AssertionError("the engine ran; the input should have been refused before any numerics")
    monkeypatch.setattr(engine, "run_batch", never)


def _refused(tmp_path, capsys, cases, *keys, argv=None):
    capsys.readouterr()
    code = main(argv or ["run", "--cases", str(cases), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    for k in keys:
        assert k in err, (k, err)
    return err


SATKIT = '[truth]\nbackend = "satkit"\nepoch_utc = "{epoch}"\n{forces}'


# 7. A satkit run whose end falls past DE440 ----------------------------------

def test_7_a_run_past_the_ephemeris_is_refused_up_front(tmp_path, capsys, no_engine):
    cases = _case_file(tmp_path, SATKIT.format(epoch="2649-12-31T00:00:00Z", forces=""),
                       **{"orbits = 1": "orbits = 80"})
    err = _refused(tmp_path, capsys, cases, "hostile.toml: run.orbits", "past the satkit ephemeris's span")
    assert "give an earlier epoch_utc or fewer orbits" in err


# 8. A TOML array nested 500 deep -----------------------------------------------

@pytest.mark.parametrize("depth,what", [(500, "nested too deep for the TOML parser"), (20, "nested more than 8")])
def test_8_deep_nesting_is_an_input_error(tmp_path, capsys, depth, what):
    cases = _case_file(tmp_path, f"[analysis]\nx = {'[' * depth}{']' * depth}")
    _refused(tmp_path, capsys, cases, "hostile.toml", what)
    _refused(tmp_path, capsys, cases, what, argv=["cases", "--cases", str(cases)])


# 10. A broken GMAT installation -------------------------------------------------

@pytest.mark.parametrize("mode,said", [("fails", "GMAT failed (exit 3; it said: GMAT core: bad licence)"),
                                       ("garbage", "GMAT answered what is not JSON"),
                                       ("wrong", "GMAT's answer is not states of the cases asked")])
def test_10_a_broken_gmat_is_exit_2_naming_the_setting(tmp_path, capsys, monkeypatch, mode, said):
    """An interpreter that imports 'gmatpy' for the probe, then fails the run
    (or answers garbage): exit 2 naming VTXO_GMAT_PYTHON and what GMAT said."""
    from truth import gmat_backend
    if gmat_backend._in_process():
        pytest.skip("gmatpy imports in this interpreter: the out-of-process path is not taken")
    exe = tmp_path / f"python-{mode}"
    answer = {"fails": 'echo "GMAT core: bad licence" >&2; exit 3',
              "garbage": 'echo "Welcome to GMAT"; exit 0',
              "wrong": 'echo \'{"gmatpy": "0.2.1", "cases": [], "compute_s": 0}\'; exit 0'}[mode]
    exe.write_text("#!/bin/sh\n"
                   'case "$2" in *"print(gmatpy.__version__"*) echo "0.2.1 (3, 12)"; exit 0;; esac\n'
                   f"cat > /dev/null\n{answer}\n")
    exe.chmod(0o755)
    monkeypatch.setenv("VTXO_GMAT_PYTHON", str(exe))
    cases = _case_file(tmp_path, '[truth]\nbackend = "gmat"\nepoch_utc = "2026-03-20T00:00:00Z"\n')
    _refused(tmp_path, capsys, cases, "VTXO_GMAT_PYTHON=", said, "[truth] backend = 'gmat'")


# 11. A PD law that is not stable ------------------------------------------------

@pytest.mark.parametrize("control,key", [
    ("kp_s2 = -1.0\nkd_s = 1.0", "control.kp_s2: is not positive definite"),
    ("kp_s2 = 1e-6\nkd_s = -1e-4", "control.kd_s: is not positive definite"),
    ("kp_s2 = 1.0", "control.kd_s: is not positive definite"),
    ("kp_s2 = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, -0.5]]\nkd_s = 1.0", "control.kp_s2"),
])
def test_11_an_unstable_pd_law_is_refused_naming_its_key(tmp_path, capsys, no_engine, control, key):
    cases = _case_file(tmp_path, f"[control]\n{control}")
    _refused(tmp_path, capsys, cases, f"hostile.toml: {key}")


def test_11_the_papers_gains_and_free_drift_still_load(tmp_path):
    from vtxo_validate.cases.settings import gain_problems
    eye = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
    assert gain_problems(eye, eye) == [] and gain_problems((0.0,) * 9, (0.0,) * 9) == []
    # Each gain positive definite, yet the loop unstable: a circulatory
    # (skew) stiffness, as a follower force, beats light damping.
    kp = (1.0, 5.0, 0, -5.0, 1.0, 0, 0, 0, 1.0)
    kd = (0.1, 0, 0, 0, 0.1, 0, 0, 0, 0.1)
    (key, problem), = gain_problems(kp, kd)
    assert key == "control" and "not stable" in problem
    # Skew damping with a symmetric positive definite stiffness stays stable (the energy decays).
    assert gain_problems(eye, (0.01, 10.0, 0, -10.0, 0.01, 0, 0, 0, 1.0)) == []
    assert [k for k, _ in gain_problems(eye, (1.0, 0, 0, 0, 1.0, 0, 0, 0, 0.0))] == ["control.kd_s"]


# 12 and 15. Model options range-checked up front, every problem at once ---------

@pytest.mark.parametrize("model,option", [("second-order-truncated", "rel_tol = -1"),
                                          ("second-order-truncated", "rel_tol = 0"),
                                          ("calhoun-shah-ode45", "max_step_s = 0"),
                                          ("calhoun-shah-ode45", "max_step_s = -5"),
                                          ("calhoun-shah-ode45", "rel_tol = nan")])
def test_12_a_model_option_out_of_range_is_refused_before_any_work(tmp_path, capsys, no_engine, model, option):
    cases = _case_file(tmp_path, f'[model]\nnames = ["{model}"]\n[model.{model}]\n{option}')
    key = option.split()[0]
    _refused(tmp_path, capsys, cases, f"hostile.toml: model.{model}.{key}: ", "must be a finite number")


def test_12_a_tiny_max_step_is_refused_with_its_estimate(tmp_path, capsys, no_engine):
    cases = _case_file(tmp_path, '[model]\nnames = ["calhoun-shah-ode45"]\n[model.calhoun-shah-ode45]\n'
                                 "max_step_s = 1e-4")
    _refused(tmp_path, capsys, cases, "would take at least", "--max-steps")


def test_15_five_problems_of_one_file_in_one_run(tmp_path, capsys, no_engine):
    extra = ('[model]\nnames = ["calhoun-shah-ode45", "second-order-truncated"]\n'
             '[model.calhoun-shah-ode45]\nrel_tol = "tight"\nmax_step_s = 0\n'
             '[model.second-order-truncated]\nrel_tol = -1\n'
             '[gate.model.calhoun-shah-ode45]\nmax_error_percent = -3\n')
    cases = _case_file(tmp_path, extra, **{"inc_deg = 27.0": "inc_deg = 270.0"})
    err = _refused(tmp_path, capsys, cases,
                   "model.calhoun-shah-ode45.rel_tol: ", "model.calhoun-shah-ode45.max_step_s: ",
                   "model.second-order-truncated.rel_tol: ", "gate.model.calhoun-shah-ode45.max_error_percent: ",
                   "orbit[0] (gto).inc_deg: ")
    assert "5 problems in the case files" in err


# 13. Drag below the atmosphere's floor; SIGTERM inside a backend call -----------

def test_13_drag_on_a_perigee_12_km_up_is_refused(tmp_path, capsys, no_engine):
    cases = _case_file(tmp_path, SATKIT.format(epoch="2026-03-20T00:00:00Z", forces="drag = true"),
                       rp=6378.1366 + 12.0)
    _refused(tmp_path, capsys, cases, "hostile.toml: truth.drag", "below the 122 km entry interface")


@pytest.mark.slow
def test_13_sigterm_is_handled_while_a_satkit_call_runs(monkeypatch):
    """A satkit call that does not return for a while and does not see
    signals (SIGTERM blocked in its thread, as inside satkit's Rust): the
    handler's exception reaches the caller before the call returns. The
    old code ran the call in the main thread, so the handler waited for it."""
    import os
    import signal
    import threading
    import time

    import numpy as np

    from truth import satkit_backend
    sk = satkit_backend._setup()
    finished = threading.Event()

    class _Traj:
        def interp(self, times):
            return np.zeros((len(times), 6))

    def slow(*a, **k):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        try:
            time.sleep(3.0)
        finally:
            finished.set()
        return _Traj()
    monkeypatch.setattr(sk, "propagate", slow)

    class _Term(BaseException):
        pass

    def handler(signum, frame):
        raise _Term()
    old = signal.signal(signal.SIGTERM, handler)
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGTERM))
    try:
        timer.start()
        s0 = np.array([[7000.0, 100.0, 50.0, 0.1, 7.5, 0.2]])
        with pytest.raises(_Term):
            satkit_backend.propagate(s0, s0 + [[0.1, 0, 0, 0, 0, 0]], np.array([[0.0, 60.0]]), np.array([2]),
                                     ["2026-03-20T00:00:00Z"], [{"gravity_model": "EGM2008", "gravity_degree": 2,
                                                                 "gravity_order": 2, "sun": False, "moon": False,
                                                                 "srp": False, "drag": False}],
                                     [{}], [{}], threads=1)
        assert not finished.is_set()  # handled while the call still ran
    finally:
        timer.cancel()
        signal.signal(signal.SIGTERM, old)
        finished.wait(5.0)


# 14. breakdown: an up-front estimate, and the truth on interrupt ----------------

def test_14_a_runaway_breakdown_is_refused_with_its_estimate(capsys, no_engine):
    capsys.readouterr()
    assert main(["breakdown", "--direction", "sphere:1000", "--orbits", "100", "--threshold-percent", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "an estimated" in line and "truth integrator steps" in line and "--max-steps" in line


def test_14_an_interrupted_breakdown_does_not_claim_to_resume(tmp_path, capsys, monkeypatch):
    from vtxo_validate.verdicts import breakdown

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(breakdown, "max_errors", interrupted)
    capsys.readouterr()
    assert main(["breakdown", "drift-100m-gto", "--threshold-percent", "1", "--out", str(tmp_path / "b")]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "resumes" not in err and "run it again" in err


# 16 and 17. Space weather over the whole span -------------------------------------

@pytest.mark.parametrize("epoch,what", [("1900-01-01T00:00:00Z", "before the space-weather table"),
                                        ("2200-01-01T00:00:00Z", "past the space-weather table")])
def test_16_analyze_environment_refuses_made_up_space_weather(tmp_path, capsys, monkeypatch, epoch, what):
    from vtxo_validate.deltav import analysis

    def never(*a, **k):
        raise AssertionError("the environment ran on made-up space weather")
    monkeypatch.setattr(analysis, "environment_window_dv", never)
    capsys.readouterr()
    assert main(["analyze", "environment", "--epoch", epoch, "--out", str(tmp_path / "a")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"--epoch {epoch}" in line and what in line


def test_17_a_drag_run_ending_past_the_table_is_refused(tmp_path, capsys, no_engine):
    from truth.satkit_backend import space_weather_span
    last = space_weather_span()[1]
    start = f"{int(last[:4])}-{last[5:7]}-01T00:00:00Z"  # the table's last month, and 200 GTO orbits (87 d) on
    cases = _case_file(tmp_path, SATKIT.format(epoch=start, forces="drag = true"), **{"orbits = 1": "orbits = 200"})
    _refused(tmp_path, capsys, cases, "hostile.toml: truth.drag", "past the space-weather table")


# 18 and 19. analyze's messages -----------------------------------------------------

def test_18_a_runaway_window_blames_the_window(tmp_path, capsys):
    capsys.readouterr()
    assert main(["analyze", "lifetime", "--window-h", "1e6", "--out", str(tmp_path / "a")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--window-h" in line and "--kp" not in line


@pytest.mark.parametrize("n", ["0", "-1"])
def test_19_max_directions_must_be_positive(tmp_path, capsys, n):
    with pytest.raises(SystemExit) as exc:
        main(["analyze", "pointing", "--max-directions", n, "--out", str(tmp_path / "a")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "must be a positive whole number" in err and "raise" not in err


def test_a_damaged_campaign_part_is_recomputed_not_trusted(tmp_path, capsys):
    """A part of an interrupted campaign edited to pass (its failing row set
    to pass): the resumed run recomputes that batch instead of sealing the
    edited verdict into a new manifest."""
    cases = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "r"
    assert _run(cases, out, "--batch-size", "1", "--no-figures") == 1
    (out / "manifest.json").unlink()  # as if killed before the end
    part = next(p for p in sorted((out / ".campaign").glob("batch-*.json")) if "pair-gto-tight" in p.read_text())
    part.write_text(part.read_text().replace('"passed": false', '"passed": true'))
    capsys.readouterr()
    assert _run(cases, out, "--batch-size", "1", "--no-figures") == 1
    assert "1 of 2 batches reused" in capsys.readouterr().out
    assert not vv.open_run(out).gate().passed


def test_1_another_tools_manifest_makes_no_run(run_dir, tmp_path, capsys):
    """A web project's manifest.json in a parent folder does not make a run
    of it: outputs there are not refused."""
    r, _ = run_dir
    web = tmp_path / "web"
    web.mkdir()
    (web / "manifest.json").write_text('{"name": "an app", "start_url": "/"}\n')
    assert main(["gate", str(r), "--junit", str(web / "reports" / "j.xml")]) == 1  # the pair's failing case
    assert (web / "reports" / "j.xml").is_file()


# Found by the fuzzer -------------------------------------------------------------

def test_fuzz_an_analysis_grid_that_would_not_fit_is_refused(tmp_path, capsys):
    """analysis.sample_step_s = 0.01 s over four GTO orbits: 15 million
    samples a field, which took 21 GB before it was refused."""
    from vtxo_validate._data import registry_dir
    text = (Path(registry_dir()) / "analysis-gto.toml").read_text()
    text = text.replace("sample_step_s = 10.0", "sample_step_s = 0.01", 1)
    assert "sample_step_s = 0.01" in text
    cases = write_cases(tmp_path / "c", an=text)
    capsys.readouterr()
    assert main(["analyze", "accel", "--cases", str(cases), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "analysis.sample_step_s" in err and "more than 200000" in err


@pytest.mark.parametrize("edit,key", [
    ("kp_s2 = 1.0", "kp_s2 = 1.7976931348623157e+308"),             # overflowed the stability check
    ('gravity_model = "EGM2008"', "gravity_model = []"),              # a TypeError
])
def test_fuzz_registry_mutations_that_were_exit_3(tmp_path, capsys, edit, key):
    from vtxo_validate._data import registry_dir
    text = (Path(registry_dir()) / "analysis-gto-env.toml").read_text()
    assert edit in text
    cases = write_cases(tmp_path / "c", an=text.replace(edit, key, 1))
    capsys.readouterr()
    assert main(["cases", "--cases", str(cases)]) == 2
    _refused_any = capsys.readouterr().err
    assert "Traceback" not in _refused_any and " in the case files" in _refused_any


def test_fuzz_a_separation_at_float_max_is_refused(tmp_path, capsys):
    cases = _case_file(tmp_path, "", **{"[0.1, -0.05, 0.03]": "[1.7976931348623157e+308, 0.0, 0.0]"})
    _refused(tmp_path, capsys, cases, "formation.separation_km: a component is larger than 100000")


def test_fuzz_an_analysis_step_longer_than_its_window_is_refused(tmp_path, capsys):
    """analysis.sample_step_s = 1e7 s: one sample a run, and a division by
    zero in accel's report; and a --window-h too short for the family's step."""
    from vtxo_validate._data import registry_dir
    text = (Path(registry_dir()) / "analysis-gto.toml").read_text().replace("sample_step_s = 10.0",
                                                                             "sample_step_s = 1e7", 1)
    cases = write_cases(tmp_path / "c", an=text)
    capsys.readouterr()
    assert main(["analyze", "accel", "--cases", str(cases), "--out", str(tmp_path / "a")]) == 2
    assert "analysis.sample_step_s" in _one_line(capsys.readouterr().err.split("\n", 1)[1])
    assert main(["analyze", "lifetime", "--window-h", "0.01", "--out", str(tmp_path / "a")]) == 2
    assert "--window-h 0.01" in _one_line(capsys.readouterr().err)


def test_fuzz_a_run_of_no_length_is_refused(tmp_path, capsys, no_engine):
    """orbits = 4e-18 (1.5e-13 s): satkit raised 'No Dense Output in Solution' (exit 3)."""
    cases = _case_file(tmp_path, SATKIT.format(epoch="2026-03-20T00:00:00Z", forces=""),
                       **{"orbits = 1": "orbits = 4e-18"})
    _refused(tmp_path, capsys, cases, "hostile.toml: run.orbits", "less than 1 s")

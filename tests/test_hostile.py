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

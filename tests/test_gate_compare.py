"""gate, compare, baseline regression and report, on real runs; every bad
input with its exit code and message."""

import csv
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.store import write_manifest

from .campaign_cases import PAIR, SWEEP, write_cases


def _run(cases, out, *extra):
    return main(["run", "--cases", str(cases), "--out", str(out), "--no-progress", "--jobs", "1", *extra])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("g")
    a_cases = write_cases(base / "ca", pair=PAIR, sweep=SWEEP)
    # Run B: the same ids with a changed separation on one family, plus a
    # family A does not have; A has one B lacks.
    b_cases = write_cases(base / "cb", pair=PAIR.replace("[0.3, -0.2, 0.4]", "[0.6, -0.4, 0.8]"))
    (b_cases / "extra.toml").write_text(SWEEP.replace('family = "sweep"', 'family = "extra"'))
    a, b = base / "a", base / "b"
    assert _run(a_cases, a) == 1  # pair-gto-tight fails its 0.01 % gate by design
    assert _run(b_cases, b) == 1
    return a, b, base


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_gate_fails_on_the_failing_case_with_junit_and_markdown(runs, tmp_path, capsys):
    a, _, _ = runs
    junit, md = tmp_path / "j.xml", tmp_path / "s.md"
    assert main(["gate", str(a), "--junit", str(junit), "--summary-md", str(md)]) == 1
    out = capsys.readouterr().out
    import re
    assert re.search(r"^FAIL\s+pair-gto-tight", out, re.M) and "gate: FAILED: 7 of 8 cases pass, 1 fails" in out
    assert out.index("pair-gto-tight") < out.index("7 cases within their thresholds")   # failures first
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites" and root.get("tests") == "8" and root.get("failures") == "1"
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == 8 and len({c.get("name") for c in cases}) == 8
    fails = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in fails] == ["pair-gto-tight"]
    msg = fails[0].find("failure").get("message")
    # The figure, the threshold and the margin, all read back from the run.
    row = [r for r in _rows(a / "checks.csv") if r["case_id"] == "pair-gto-tight"][0]
    v, thr = float(row["value_percent"]), float(row["threshold_percent"])
    assert f"max error {v:.4f} % > threshold 0.01 %" in msg
    assert f"margin {thr - v:+.4f} percentage points" in msg
    text = md.read_text()
    assert "FAILED (7 of 8 cases pass, 1 fails)" in text and "| `pair-gto-tight` | **FAIL** |" in text


@pytest.mark.slow
def test_gate_fails_on_the_final_and_timed_thresholds_alone(tmp_path, capsys):
    """The max error passes everywhere; a final-error threshold fails one case
    and a [[gate.at]] threshold fails another: `gate` must exit 1 naming each
    failing check with its figure, and pass the checks that hold."""
    one = SWEEP.replace('"orbit.inc_deg" = {start = 10, stop = 70, step = 30}', '"orbit.inc_deg" = [10]')
    fin = one.replace('family = "sweep"', 'family = "fin"').replace("final_error_percent = 11.0",
                                                                     "final_error_percent = 0.5")
    at = one.replace('family = "sweep"', 'family = "at"').replace(
        "orbits = 0.5\nmax_error_percent = 5.0", "orbits = 0.5\nmax_error_percent = 0.05")
    cases = write_cases(tmp_path / "c", fin=fin, at=at)
    assert _run(cases, tmp_path / "r") == 1
    capsys.readouterr()
    assert main(["gate", str(tmp_path / "r"), "--junit", str(tmp_path / "j.xml"), "--verbose"]) == 1
    out = capsys.readouterr().out
    blocks = []                                  # a case's line and its wrapped continuation, joined
    for ln in out.splitlines():
        if ln.startswith(" ") and blocks:
            blocks[-1] += " " + ln.strip()
        else:
            blocks.append(ln)
    lines = {" ".join(b.split()).split()[1].rstrip(":"): " ".join(b.split()) for b in blocks
             if b.startswith(("pass", "FAIL"))}
    # separation_km0 is 0.37 km, km1 1.05 km: the error scales with it (about 0.21 % and 1.9 % final).
    assert lines["fin-heo-inc_deg10-separation_km0"].startswith("pass")
    f1 = lines["fin-heo-inc_deg10-separation_km1"]
    assert f1.startswith("FAIL") and "final error 1.8680 % > threshold 0.5 %" in f1
    assert "max error 1.8968 % <= threshold 12 %" in f1
    assert lines["at-heo-inc_deg10-separation_km0"].startswith("pass")
    a1 = lines["at-heo-inc_deg10-separation_km1"]
    assert a1.startswith("FAIL") and "error at t = 17926.0 s 0.0631 % > threshold 0.05 %" in a1
    assert "gate: FAILED: 2 of 4 cases pass, 2 fail" in out
    fails = [c.get("name") for c in ET.parse(tmp_path / "j.xml").getroot().iter("testcase")
             if c.find("failure") is not None]
    assert fails == ["at-heo-inc_deg10-separation_km1", "fin-heo-inc_deg10-separation_km1"]
    v = vv.open_run(tmp_path / "r").gate()
    assert not v.passed and sorted((c.case_id, c.check) for c in v.failing) == [
        ("at-heo-inc_deg10-separation_km1", "error_at"), ("fin-heo-inc_deg10-separation_km1", "final_error")]


@pytest.mark.slow
def test_gate_passes_a_clean_run(runs, tmp_path, capsys):
    _, _, base = runs
    cases = write_cases(tmp_path / "c", sweep=SWEEP)
    assert _run(cases, tmp_path / "r") == 0
    capsys.readouterr()
    assert main(["gate", str(tmp_path / "r")]) == 0
    assert "gate: PASSED: 6 of 6 cases pass" in capsys.readouterr().out


def _copy(run, tmp_path, name="r"):
    d = tmp_path / name
    shutil.copytree(run, d)
    return d


def _resign(d):
    """Rewrite the manifest's digests to match the damaged files: what a user
    who edits results by hand and 'fixes' the manifest would do. The gate's
    second line (every check recomputed against the case thresholds and the
    summary) must still refuse."""
    import hashlib
    m = json.loads((d / "manifest.json").read_text())
    for rel in list(m["files"]):
        if (d / rel).is_file():
            m["files"][rel] = hashlib.sha256((d / rel).read_bytes()).hexdigest()
    write_manifest(d / "manifest.json", m)


@pytest.mark.parametrize("damage,resign,message", [
    ("nodir", False, "no such run directory"),
    ("no-manifest", False, "no manifest.json, so the run did not finish"),
    ("no-summary", False, "summary.csv: missing; the run is damaged"),
    ("garbage-summary", False, "summary.csv: altered since the run wrote it"),
    ("garbage-summary", True, "not a summary file (missing columns"),
    ("truncated-summary", True, "is truncated"),
    ("non-number", True, "is not a number"),
    ("empty", True, "zero cases; a gate over zero cases never passes"),
    ("manifest-mismatch", True, "does not match manifest.json"),
    # Section 4 of the house-in-order review: each of these turned a failure into a pass.
    ("edit-value", False, "checks.csv: altered since the run wrote it"),
    ("edit-value", True, "the checks of case pair-gto-tight do not match its thresholds and summary"),
    ("edit-threshold", False, "checks.csv: altered since the run wrote it"),
    ("edit-threshold", True, "the checks of case pair-gto-tight do not match its thresholds and summary"),
    ("delete-row", False, "checks.csv: altered since the run wrote it"),
    ("delete-row", True, "the checks of case pair-gto-tight do not match its thresholds and summary"),
    ("edit-manifest-threshold", False, "the checks of case pair-gto-tight do not match"),
    ("no-threshold", False, "case pair-meo has no positive max_error_percent threshold"),
])
def test_gate_bad_input_exits_2(runs, tmp_path, capsys, damage, resign, message):
    a, _, _ = runs
    d = _copy(a, tmp_path)
    s, c = d / "summary.csv", d / "checks.csv"
    lines = s.read_text().splitlines(keepends=True)
    tight = [x for x in c.read_text().splitlines(keepends=True) if x.startswith("pair-gto-tight,")][0]
    m = json.loads((d / "manifest.json").read_text())
    if damage == "nodir":
        d = tmp_path / "nowhere"
    elif damage == "no-manifest":
        (d / "manifest.json").unlink()
    elif damage == "no-summary":
        s.unlink()
    elif damage == "garbage-summary":
        s.write_bytes(b"\x00\x01 not,a,csv\n")
    elif damage == "truncated-summary":
        s.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 3])
    elif damage == "non-number":  # pair-meo's max_error_percent (column 10)
        f = lines[1].split(",")
        s.write_text(lines[0] + ",".join(f[:9] + ["five"] + f[10:]) + "".join(lines[2:]))
    elif damage == "empty":
        s.write_text(lines[0])
        c.write_text(c.read_text().splitlines(keepends=True)[0])
        m["case_ids"] = []
        write_manifest(d / "manifest.json", m)
    elif damage == "manifest-mismatch":
        s.write_text("".join(lines[:-1]))
    elif damage == "edit-value":  # the failing case's max error set below its threshold
        f = tight.split(",")
        c.write_text(c.read_text().replace(tight, ",".join(f[:4] + ["0.001"] + f[5:6] + ["0.009", "True\n"])))
    elif damage == "edit-threshold":
        f = tight.split(",")
        c.write_text(c.read_text().replace(tight, ",".join(f[:5] + ["100.0", "99.0", "True\n"])))
    elif damage == "delete-row":
        c.write_text(c.read_text().replace(tight, ""))
    elif damage == "edit-manifest-threshold":
        m["thresholds"]["pair-gto-tight"]["max_error_percent"] = 100.0
        write_manifest(d / "manifest.json", m)
    elif damage == "no-threshold":
        m["thresholds"]["pair-meo"]["max_error_percent"] = None
        write_manifest(d / "manifest.json", m)
    if resign:
        _resign(d)
    capsys.readouterr()
    assert main(["gate", str(d)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_compare_two_runs(runs, tmp_path, capsys):
    a, b, _ = runs
    out = tmp_path / "cmp"
    assert main(["compare", str(a), str(b), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    rows = _rows(out / "compare.csv")
    assert [r["case_id"] for r in rows] == ["pair-meo", "pair-gto-tight"]
    for r in rows:  # doubled separation: the error percent roughly doubles (second order)
        ratio = float(r["max_error_percent_b"]) / float(r["max_error_percent_a"])
        assert 1.8 < ratio < 2.2
        assert float(r["max_error_diff"]) == pytest.approx(
            float(r["max_error_percent_b"]) - float(r["max_error_percent_a"]), rel=1e-12)
    assert "only in A (6): sweep-heo-inc_deg10-separation_km0" in text
    assert "only in B (6): extra-heo-inc_deg10-separation_km0" in text
    assert (out / "figures" / "pair-compare.png").stat().st_size > 10_000
    assert "**only in A** (6)" in (out / "compare.md").read_text()
    page = (out / "compare.html").read_text()      # the page: the cases that moved most first, their curves
    moved = sorted(rows, key=lambda r: -abs(float(r["max_error_diff"])))
    assert page.index(moved[0]["case_id"]) < page.index(moved[1]["case_id"])
    assert page.count("data-root-id") == 2 and "Only in A</b> (6)" in page
    assert "compare.html" in text


@pytest.mark.parametrize("argv,message", [
    (["compare", "ONE"], "compare takes two runs, got 1"),
    (["compare", "A", "B", "--baseline"], "--baseline takes one run, got 2"),
    (["compare", "A", "--update-baseline"], "--update-baseline goes with --baseline"),
    (["compare", "NOWHERE", "A"], "no such run directory"),
])
def test_compare_usage_errors_exit_2(runs, tmp_path, capsys, argv, message):
    a, _, _ = runs
    argv = [str(a) if x == "A" else (str(tmp_path / "x") if x == "NOWHERE" else x) for x in argv]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_compare_incomplete_run_exits_2(runs, tmp_path, capsys):
    a, b, _ = runs
    d = _copy(b, tmp_path)
    (d / "manifest.json").unlink()
    assert main(["compare", str(a), str(d), "--out", str(tmp_path / "o")]) == 2
    assert "did not finish" in capsys.readouterr().err


def test_baseline_regression_cycle(runs, tmp_path, capsys):
    a, _, _ = runs
    bl = tmp_path / "baseline"
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl), "--update-baseline"]) == 0
    assert len(list(bl.glob("*.csv"))) == 8
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl)]) == 0
    # Move one curve by 1e-5 percentage points, ten times the tolerance.
    p = bl / "pair-meo.csv"
    rows = p.read_text().splitlines()
    t, e = rows[20].split(",")
    rows[20] = f"{t},{float(e) + 1e-5!r}"
    p.write_text("\n".join(rows) + "\n")
    capsys.readouterr()
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl)]) == 1
    out = capsys.readouterr().out
    assert "REGRESSED pair-meo" in out and "tolerance 1e-06 pp" in out and "1 regressed" in out
    obtained = bl / "pair-meo.obtained.csv"
    assert obtained.is_file() and obtained.read_text().splitlines()[20] != rows[20]
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl), "--update-baseline"]) == 0
    assert not obtained.exists()
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl)]) == 0


@pytest.mark.parametrize("damage,message", [
    ("summary-only", "re-run without --summary-only"),
    ("no-tolerance", "without a tolerance"),
    ("corrupt-baseline", "not a baseline curve"),
    ("no-baselines", "no baseline curve for any of the run's 8 cases; a regression check over zero curves"),
])
def test_baseline_bad_input_exits_2(runs, tmp_path, capsys, damage, message):
    _, _, base = runs
    bl = tmp_path / "bl"
    if damage == "summary-only":
        run = tmp_path / "s"
        assert _run(base / "ca", run, "--summary-only") == 1
    elif damage == "no-tolerance":
        c = write_cases(tmp_path / "c", pair=PAIR.replace("baseline_tolerance_percent = 1e-6\n", ""))
        run = tmp_path / "n"
        _run(c, run)
    elif damage == "no-baselines":
        run = base / "a"
        bl.mkdir()
    else:
        run = base / "a"
        assert main(["compare", "--baseline", str(run), "--baseline-dir", str(bl), "--update-baseline"]) == 0
        (bl / "pair-meo.csv").write_text("t,err\n1,2\n")
    capsys.readouterr()
    assert main(["compare", "--baseline", str(run), "--baseline-dir", str(bl)]) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_committed_baselines_match_the_registry(tmp_path, capsys):
    """results/baseline/ holds the registry's curves: a fresh run reproduces them."""
    run = tmp_path / "reg"
    assert main(["run", "--out", str(run), "--no-figures", "--no-progress", "--jobs", "1"]) == 0
    capsys.readouterr()
    assert main(["compare", "--baseline", str(run)]) == 0  # default: the shipped baselines
    n = len(vv.load_cases())
    assert f"{n} within tolerance, 0 regressed, 0 without baseline" in capsys.readouterr().out


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids, self.imgs, self.text, self.links = set(), [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.links += [a[k] for k in ("src", "href") if a.get(k)]
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.imgs.append(a["src"])

    def handle_data(self, data):
        self.text.append(data)


def test_report_is_self_contained(runs, tmp_path, capsys):
    """The page holds its verdict, provenance, scoreboard and cases, every
    case id, and its chart library inlined: no request can leave it (no
    src or href to a network address), and the run's PNG figures are linked
    beside it, not embedded."""
    import re
    a, _, _ = runs
    d = _copy(a, tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    assert main(["report", str(d)]) == 0
    raw = (d / "report.html").read_text()
    page = _Page()
    page.feed(raw)
    text = "".join(page.text)
    assert {"verdict", "provenance", "scoreboard", "cases"} <= page.ids
    assert "FAILED: 7 of 8 cases pass, 1 fails." in text
    assert man["git_commit"] is None or man["git_commit"][:12] in text
    for cid in man["case_ids"]:
        assert cid in text
    assert not page.imgs
    # No element asks the network (BokehJS's code names a MathJax address it
    # fetches only for LaTeX labels, which the page has none of; the browser
    # test watches the requests themselves).
    assert not [x for x in page.links if re.match(r"(https?:)?//", x)], page.links
    assert "Bokeh" in raw and len(raw) < 2_000_000
    for f in man["settings"]["figures"]:
        assert f"href='{f}'" in raw


@pytest.mark.skipif(not shutil.which("chromium"), reason="headless Chromium not installed "
                    "(apt-get install chromium; see tools/check_report_chromium.sh)")
def test_report_renders_in_headless_chromium(runs, tmp_path):
    a, _, _ = runs
    d = _copy(a, tmp_path)
    assert main(["report", str(d)]) == 0
    script = Path(__file__).resolve().parent.parent / "tools" / "check_report_chromium.sh"
    r = subprocess.run(["bash", str(script), str(d / "report.html")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "report renders" in r.stdout


def test_the_baseline_check_writes_its_page_when_asked(runs, tmp_path, capsys):
    """compare --baseline RUN --out DIR writes DIR/baseline.html: the
    regressions first, each curve against its reference."""
    a, _, _ = runs
    bl = tmp_path / "baseline"
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl), "--update-baseline"]) == 0
    p = bl / "pair-meo.csv"
    rows = p.read_text().splitlines()
    t, e = rows[20].split(",")
    rows[20] = f"{t},{float(e) + 1e-5!r}"
    p.write_text("\n".join(rows) + "\n")
    out = tmp_path / "page"
    assert main(["compare", "--baseline", str(a), "--baseline-dir", str(bl), "--out", str(out)]) == 1
    page = (out / "baseline.html").read_text()
    assert "7 of 8 curves within their tolerance, 1 regressed" in page
    body = page[page.index("id='baseline'"):]
    assert body.index("pair-meo") < min(body.index(c) for c in ("pair-gto-tight", "sweep-heo"))
    assert "baseline.html" in capsys.readouterr().out


def test_compare_and_the_baseline_check_from_the_api(runs, tmp_path):
    """vv.compare and vv.baseline_check do what `compare` does, page and all."""
    a, b, _ = runs
    df = vv.compare(a, b, out=tmp_path / "cmp")
    assert list(df["case_id"]) == ["pair-meo", "pair-gto-tight"]
    assert df.attrs["only_a"][0] == "sweep-heo-inc_deg10-separation_km0" and len(df.attrs["only_b"]) == 6
    assert (tmp_path / "cmp" / "compare.html").is_file() and df.attrs["page"].endswith("compare.html")
    bl = tmp_path / "bl"
    assert vv.baseline_check(a, baseline_dir=bl, update=True) == ([], [])
    assert vv.baseline_check(a, baseline_dir=bl, out=tmp_path / "page") == ([], [])
    assert (tmp_path / "page" / "baseline.html").is_file()
    regressions, missing = vv.baseline_check(b, baseline_dir=bl)
    assert "pair-meo" in regressions           # B doubled the separation of the pair family

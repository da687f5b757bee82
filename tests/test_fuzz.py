"""The fuzzer: property-based tests (Hypothesis) that look for the next
defect the way a hostile user would, so that the suite finds it first.

- Case files, both random structures and mutations of the registry's own
  files (types swapped, keys dropped or duplicated, values at float
  extremes, NaN and inf, deep nesting, odd unicode): every one gives exit
  0, 1 or 2, never 3 and never a traceback. Work is bounded by the
  harness's own limits (``--max-steps``), not by a wall clock.
- Run directories: one single-byte flip, truncation or deletion of any file
  of a real run that the readers take as evidence (every file the manifest
  lists, and the manifest): ``gate``, ``compare --baseline``, ``report``,
  ``budget`` and ``vv.open_run`` each refuse every one (exit 2 / RunError).
- Output paths into and around a run directory: no command changes a file
  the manifest vouches for, and the run stays whole.

Profiles (tests/conftest.py): ``ci``, the default, a bounded and
reproducible number of examples; ``long`` for a local hunt:
``python3 -m pytest tests/test_fuzz.py --hypothesis-profile long``.
"""

import hashlib
import json
import math
import os
import shutil
import string
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases

#: The fuzzer runs in the full suite (CI: `python3 -m pytest -m slow`), not in
#: the default one: its 600 examples take about 45 s here.
pytestmark = pytest.mark.slow

#: Counts of generated inputs, per property, printed at the end of the session
#: (the closing figures of the fuzzer) and checked to be nonzero.
COUNTS = {}


def _count(name):
    COUNTS[name] = COUNTS.get(name, 0) + 1


# TOML, written by hand (the standard library reads TOML but does not write it)

_BARE = set(string.ascii_letters + string.digits + "_-")


def _key(k):
    return k if k and set(k) <= _BARE else json.dumps(k, ensure_ascii=False)


def _str(s):
    out = []
    for ch in s:
        o = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif o < 0x20 or o == 0x7F or 0xD800 <= o <= 0xDFFF:
            out.append(f"\\u{o:04X}" if not 0xD800 <= o <= 0xDFFF else "\\uFFFD")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return _str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(doc):
    """A document as TOML: top-level scalars and inline values first, then
    [tables] and [[arrays of tables]] one level down."""
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v, many in tables:
        for t in (v if many else [v]):
            lines.append(f"[[{_key(k)}]]" if many else f"[{_key(k)}]")
            lines += [f"{_key(a)} = {_value(b)}" for a, b in t.items()]
    return "\n".join(lines) + "\n"


# Case files --------------------------------------------------------------------

_KNOWN_KEYS = ["family", "description", "formation", "separation_km", "relative_velocity_km_s", "control",
               "kp_s2", "kd_s", "run", "orbits", "sample_step_s", "mu_km3_s2", "gate", "max_error_percent",
               "final_error_percent", "baseline_tolerance_percent", "at", "sweep", "orbit", "name", "sma_km", "ecc",
               "perigee_radius_km", "apogee_radius_km", "inc_deg", "raan_deg", "aop_deg", "ta_deg", "truth",
               "backend", "epoch_utc", "perturbations", "gravity_degree", "drag", "model", "names", "analysis",
               "leader", "follower", "mass_kg", "cd"]
_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-308, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308, 1e300,
                     float("nan"), float("inf"), float("-inf"), 6378.1366, 6378.0, 1.0 - 1e-16, 1.0, 100.0]))
_TEXT = st.one_of(st.text(max_size=12),
                  st.sampled_from(["", " ", "\u202e", "\x00", "\ufeff", "é", "𝔵", "drift-100m", "calhoun-shah",
                                   "satkit", "gmat", "j2", "2026-03-20T00:00:00Z", "2649-12-31T00:00:00Z",
                                   "../../etc", "a" * 300, "hcw", "module:attr", "os:system"]))
_SCALARS = st.one_of(st.booleans(), st.integers(min_value=-2 ** 63, max_value=2 ** 63 - 1),
                     st.sampled_from([0, 1, -1, 3, 10 ** 6, 2 ** 62]), _FLOATS, _TEXT)
_KEYS = st.one_of(st.sampled_from(_KNOWN_KEYS), st.text(min_size=1, max_size=8))
_VALUES = st.recursive(_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(_KEYS, inner, max_size=4)), max_leaves=12)


def _registry_docs():
    import tomllib

    from vtxo_validate._data import registry_dir
    out = {}
    for p in sorted(Path(registry_dir()).glob("*.toml")):
        out[p.name] = (p.read_text(), tomllib.loads(p.read_text()))
    return out


REGISTRY = _registry_docs()


def _paths(doc, prefix=()):
    """Every (path) to a value of a parsed document."""
    out = []
    for k, v in (doc.items() if isinstance(doc, dict) else enumerate(doc)):
        out.append((*prefix, k))
        if isinstance(v, (dict, list)):
            out += _paths(v, (*prefix, k))
    return out


def _get(doc, path):
    for k in path[:-1]:
        doc = doc[k]
    return doc


@st.composite
def mutated_registry_file(draw):
    """A registry file with a few mutations applied to its parsed tree."""
    import copy
    name = draw(st.sampled_from(sorted(REGISTRY)))
    doc = copy.deepcopy(REGISTRY[name][1])
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 3]))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, k = _get(doc, path), path[-1]
        numeric = isinstance(parent[k], (int, float)) and not isinstance(parent[k], bool)
        # A number is most often scaled (valid but odd values reach the numerics).
        op = draw(st.sampled_from(["scale"] * 6 + ["extreme", "swap"] if numeric else
                                  ["swap", "drop", "extreme", "nest", "unicode", "add"]))
        if op == "scale":
            parent[k] = parent[k] * draw(st.sampled_from([0, -1, 1e-9, 1e-3, 0.5, 0.99, 1.01, 2, 10, 1e3, 1e6]))
        elif op == "swap":
            parent[k] = draw(_VALUES)
        elif op == "drop":
            del parent[k]
        elif op == "extreme":
            parent[k] = draw(_FLOATS)
        elif op == "nest":
            parent[k] = draw(st.integers(2, 40)) * [parent[k]] if draw(st.booleans()) else \
                _nest(parent[k], draw(st.integers(5, 60)))
        elif op == "unicode":
            parent[k] = draw(_TEXT)
        elif op == "add" and isinstance(parent, dict):
            parent[draw(_KEYS)] = draw(_VALUES)
    text = dump_toml(doc)
    if draw(st.booleans()):  # a text-level mutation: a duplicated line, or a byte replaced
        lines = text.splitlines()
        i = draw(st.integers(0, len(lines) - 1))
        if draw(st.booleans()):
            lines.insert(i, lines[i])
        else:
            s = lines[i]
            j = draw(st.integers(0, max(0, len(s) - 1)))
            lines[i] = s[:j] + draw(st.sampled_from(list("=[]{}\"',.#0x\\\n"))) + s[j + 1:]
        text = "\n".join(lines) + "\n"
    return name, text


def _nest(v, depth):
    for _ in range(depth):
        v = [v]
    return v


@st.composite
def random_case_file(draw):
    doc = draw(st.dictionaries(_KEYS, _VALUES, max_size=8))
    return "random.toml", dump_toml(doc)


_DISPERSABLE = ["orbit.inc_deg", "orbit.ta_deg", "orbit.ecc", "orbit.perigee_radius_km", "run.orbits",
                "run.sample_step_s", "formation.separation_km", "formation.relative_velocity_km_s",
                "gate.max_error_percent", "follower.mass_kg", "leader.cr", "orbit.colour"]


@st.composite
def dispersed_file(draw):
    """drift-100m.toml with a random [dispersion]: sample counts, seeds, keys
    (some not drawable) and distributions with any parameters, extremes
    included."""
    text = REGISTRY["drift-100m.toml"][0]
    keys = draw(st.lists(st.sampled_from(_DISPERSABLE[:-1] * 5 + _DISPERSABLE[-1:]), min_size=1, max_size=4,
                         unique=True))
    # Mostly sound, so that many reach a run; sometimes hostile.
    lines = ["[dispersion]", f"samples = {draw(st.sampled_from([1, 2, 3] * 6 + [0, -1, 2.5, 10 ** 9]))}",
             f"seed = {draw(st.sampled_from([0, 1, 7] * 4 + [-3, 2 ** 63, 2 ** 62]))}", "[dispersion.keys]"]
    num = st.one_of(st.sampled_from([0.0, 0.001, 0.01, 0.1, 0.5, 1.0, 2.0] * 3 + [-1.0, 1e-9, 1e9, 360.0, 6778.0]),
                    _FLOATS)
    for k in keys:
        name = draw(st.sampled_from(["normal", "uniform", "lognormal", "truncnorm"] * 4 + ["gaussian"]))
        n = {"truncnorm": 4}.get(name, 2) + draw(st.sampled_from([0] * 8 + [1, -1]))
        vec = k.startswith("formation.")
        params = [draw(st.lists(num, min_size=3, max_size=3)) if vec and draw(st.booleans()) or vec and
                  draw(st.booleans()) else draw(num) for _ in range(max(n, 0))]
        lines.append(f'"{k}" = {{ {name} = {dump_toml({"x": params}).split("=", 1)[1].strip()} }}')
    return "dispersed.toml", text + "\n" + "\n".join(lines) + "\n"


#: Runs of a generated file are bounded by the harness's own limits: at most
#: this many cases, and --max-steps of 4e4 truth steps a case (100 orbits).
_MAX_FUZZ_CASES = 30


def _exercise(tmp_path, name, text):
    """Load and run one case file through the CLI; returns (code, stderr)."""
    import io
    from contextlib import redirect_stderr, redirect_stdout
    d = tmp_path / f"c{COUNTS.get('files', 0)}"
    d.mkdir()
    (d / name).write_text(text, encoding="utf-8", errors="surrogatepass")
    err, outbuf = io.StringIO(), io.StringIO()
    trace = os.environ.get("VTXO_FUZZ_TRACE")  # a file that holds the input under test (for a hang or a kill)
    if trace:
        Path(trace).write_text(f"{name}\n{text}", encoding="utf-8", errors="replace")
    with redirect_stderr(err), redirect_stdout(outbuf):
        code = main(["cases", "--cases", str(d)])
        if code == 0:
            try:
                n = len(vv.load_cases(d))
            except vv.UserError:
                n = 0
            if 0 < n <= _MAX_FUZZ_CASES:
                _count("case files run")
                code = main(["run", "--cases", str(d), "--out", str(d / "out"), "--no-progress", "--no-figures",
                             "--summary-only", "--jobs", "1", "--max-steps", "4e4"])
                if code in (0, 1) and n <= 3 and COUNTS["files"] % 3 == 0:  # a third of them: breakdown too
                    _count("breakdowns run")
                    code = main(["breakdown", "--cases", str(d), *[c.case_id for c in vv.load_cases(d)][:1],
                                 "--threshold-percent", "5", "--orbits", "1", "--max-steps", "2e6",
                                 "--out", str(d / "bd")])
            try:
                fams = sorted({c.family for c in vv.load_cases(d, analysis=True)})
            except vv.UserError:
                fams = []
            if fams and code == 0:  # an analysis family: the paper's accel analysis on it
                _count("analyses run")
                code = main(["analyze", "accel", "--cases", str(d), "--family", fams[0], "--out", str(d / "an")])
    shutil.rmtree(d, ignore_errors=True)
    return code, err.getvalue()


def _check_exit(code, err):
    _count(f"exit {code}")
    assert code in (0, 1, 2), f"exit {code}:\n{err}"
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:  # a user error is named on stderr
        assert err.strip(), "exit 2 with nothing said"


_SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                                       HealthCheck.data_too_large])


@settings(**_SETTINGS)
@given(mutated_registry_file())
def test_mutated_registry_files_never_exit_3(tmp_path, case):
    _count("files")
    _count("mutated case files")
    _check_exit(*_exercise(tmp_path, *case))


@settings(**_SETTINGS)
@given(random_case_file())
def test_random_case_files_never_exit_3(tmp_path, case):
    _count("files")
    _count("random case files")
    _check_exit(*_exercise(tmp_path, *case))


@settings(**_SETTINGS)
@given(dispersed_file())
def test_dispersed_case_files_never_exit_3(tmp_path, case):
    _count("files")
    _count("dispersed case files")
    _check_exit(*_exercise(tmp_path, *case))


# Mixed families: the seams of the statistics -----------------------------------

_MIXED_HEAD = """family = "{family}"
description = "a fuzzed file of a mixed family"
[formation]
separation_km = [0.1, 0.02, -0.03]
[run]
orbits = 1
sample_step_s = 900.0
[gate]
max_error_percent = {thr!r}
{gate}
{model}
{sweep}
{dispersion}
[[orbit]]
name = "{orbit}"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 2.0
raan_deg = 10.0
aop_deg = 20.0
ta_deg = 30.0
"""
_MIX_MODELS = ["calhoun-shah", "hcw", "yamanaka-ankersen"]


@st.composite
def mixed_family(draw):
    """A directory of two or three files: a dispersed file, and plain or
    dispersed files that share its family or not, with percentiles that
    agree or not, several models, sweeps beside dispersions (sometimes of
    the same key), and orbit names that look like draw ids."""
    files = []
    fam = "mc"
    for k in range(draw(st.integers(2, 3))):
        same = k == 0 or draw(st.booleans())
        dispersed = k == 0 or draw(st.booleans())
        pct = draw(st.sampled_from([None, 10, 50, 90, 100])) if k else draw(st.sampled_from([None, 50, 90, 100]))
        gate = "" if pct is None else f"percentile = {pct}" + (
            "\nconfidence = 0.8" if draw(st.booleans()) else "")
        names = draw(st.lists(st.sampled_from(_MIX_MODELS), min_size=1, max_size=2, unique=True))
        model = f"[model]\nnames = {json.dumps(names)}" if names != ["calhoun-shah"] or draw(st.booleans()) else ""
        key = draw(st.sampled_from(["orbit.inc_deg", "orbit.ta_deg", "formation.separation_km"]))
        disp = ""
        if dispersed:
            law = {"orbit.inc_deg": "{ uniform = [0.0, 4.0] }", "orbit.ta_deg": "{ normal = [30.0, 5.0] }",
                   "formation.separation_km": "{ uniform = [[0.05, 0.0, -0.05], [0.5, 0.04, 0.0]] }"}[key]
            disp = (f"[dispersion]\nsamples = {draw(st.integers(1, 5))}\nseed = {draw(st.integers(0, 9))}\n"
                    f'[dispersion.keys]\n"{key}" = {law}')
        sweep = ""
        if draw(st.integers(0, 3)) == 0:
            skey = key if draw(st.booleans()) else "orbit.raan_deg"
            sweep = f'[sweep]\n"{skey}" = ' + ("[[0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]" if skey.startswith("formation")
                                               else "[1.0, 3.0]")
        orbit = draw(st.sampled_from(["gto", "gto-mc1", "gto-mc9", "heo"])) if k else "gto"
        thr = draw(st.sampled_from([0.5, 1.0, 2.0, 5.0, 50.0]))
        files.append((f"f{k}.toml", _MIXED_HEAD.format(family=fam if same else f"other{k}", thr=thr, gate=gate,
                                                        model=model, sweep=sweep, dispersion=disp, orbit=orbit)))
    return files, draw(st.booleans())


def _plugin_verdict(d):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(d)],
                       capture_output=True, text=True, timeout=600, cwd=d)
    return r.returncode, r.stdout + r.stderr


@settings(**{**_SETTINGS, "max_examples": 40})
@given(mixed_family())
def test_mixed_families_give_one_verdict_everywhere(tmp_path_factory, monkeypatch, case):
    """`run`, `gate`, the API (on disk, in memory, and past CSV_MAX_ROWS)
    and, on every fourth example, the pytest plugin give the same verdict
    on a mixed family, or every one refuses it at load (exit 2): never
    exit 3, never a disagreement."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from vtxo_validate.pipeline import dataset
    files, columns = case
    _count("mixed families")
    d = tmp_path_factory.mktemp("mix")
    for name, text in files:
        (d / name).write_text(text)
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 3 if columns else 10_000)
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(["run", "--cases", str(d), "--out", str(d / "o"), "--no-progress", "--summary-only",
                     "--jobs", "1"])
    _check_exit(code, err.getvalue())
    if code == 2:
        assert not (d / "o" / "manifest.json").exists()
        return
    _count("mixed families run")
    with redirect_stderr(io.StringIO()), redirect_stdout(io.StringIO()):
        assert main(["gate", str(d / "o")]) == code, files
    assert vv.open_run(d / "o").gate().passed is (code == 0)
    assert vv.run(vv.load_cases(d)).gate().passed is (code == 0), files   # eager, in memory
    if COUNTS["mixed families"] % 4 == 1:
        _count("mixed families through the plugin")
        p, said = _plugin_verdict(d)
        assert p == code, (files, said)


# Run directories ---------------------------------------------------------------

@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("fuzzrun")
    cases = write_cases(base / "c", pair=PAIR)
    assert main(["run", "--cases", str(cases), "--out", str(base / "r"), "--no-progress", "--jobs", "1"]) == 1
    assert main(["compare", "--baseline", str(base / "r"), "--baseline-dir", str(base / "base"),
                 "--update-baseline"]) == 0
    man = json.loads((base / "r" / "manifest.json").read_text())
    evidence = sorted(man["files"]) + ["manifest.json"]
    return base / "r", base / "base", evidence


@st.composite
def damage(draw, evidence):
    rel = draw(st.sampled_from(evidence))
    kind = draw(st.sampled_from(["flip", "flip", "truncate", "delete"]))
    return rel, kind, draw(st.floats(0, 1, exclude_max=True)), draw(st.integers(0, 7))


def _refuses(argv):
    import io
    from contextlib import redirect_stderr, redirect_stdout
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(argv)
    assert code == 2 and "Traceback" not in err.getvalue(), (argv, code, err.getvalue())


def test_run_directory_damage_is_refused_by_every_reader(real_run, tmp_path):
    run, base, evidence = real_run

    @settings(**_SETTINGS)
    @given(damage(evidence))
    def prop(d):
        rel, kind, at, bit = d
        _count("damaged run directories")
        r = tmp_path / f"r{COUNTS['damaged run directories']}"
        shutil.copytree(run, r)
        p = r / rel
        data = p.read_bytes()
        if kind == "flip":
            b = bytearray(data)
            b[int(at * len(b))] ^= 1 << bit
            p.write_bytes(bytes(b))
        elif kind == "truncate":
            p.write_bytes(data[:int(at * len(data))])
        else:
            p.unlink()
        for argv in (["gate", str(r)], ["compare", "--baseline", str(r), "--baseline-dir", str(base)],
                     ["report", str(r), "--out", str(tmp_path / "x.html")],
                     ["budget", str(r), "--out", str(tmp_path / "b")]):
            _refuses(argv)
        with pytest.raises(vv.RunError):
            vv.open_run(r)
        shutil.rmtree(r)
    prop()


# Output paths --------------------------------------------------------------------

def _vouched(run):
    man = json.loads((run / "manifest.json").read_text())
    out = {rel: hashlib.sha256((run / rel).read_bytes()).hexdigest() for rel in man["files"]}
    out["manifest.json"] = hashlib.sha256((run / "manifest.json").read_bytes()).hexdigest()
    return out


@st.composite
def output_path(draw, run, evidence):
    roots = [run, run / "cases", run / "cases" / "pair-meo", run / "figures", run.parent, run.parent / "elsewhere",
             run / ".campaign"] + [run / e for e in evidence]
    p = draw(st.sampled_from(roots))
    for _ in range(draw(st.integers(0, 2))):
        p = p / draw(st.sampled_from([".", "..", "x", "summary.csv", "report.html", "analysis", "baseline",
                                      "cases", "figures", "manifest.json", "pair-meo"]))
    return p, draw(st.booleans())


def test_output_paths_never_change_a_vouched_file(real_run, tmp_path):
    run, base, evidence = real_run
    r = tmp_path / "r"
    shutil.copytree(run, r)
    before = _vouched(r)

    @settings(**_SETTINGS)
    @given(output_path(r, evidence), st.sampled_from(["junit", "md", "report", "compare", "budget", "baseline",
                                                      "analyze"]))
    def prop(target, command):
        import io
        from contextlib import redirect_stderr, redirect_stdout
        _count("output paths")
        p, via_link = target
        if via_link:  # the same path reached through a symbolic link outside the run
            link = tmp_path / f"link{COUNTS['output paths']}"
            link.symlink_to(p)
            p = link
        argv = {"junit": ["gate", str(r), "--junit", str(p)], "md": ["gate", str(r), "--summary-md", str(p)],
                "report": ["report", str(r), "--out", str(p)], "compare": ["compare", str(r), str(r), "--out", str(p)],
                "budget": ["budget", str(r), "--out", str(p)],
                "baseline": ["compare", "--baseline", str(r), "--baseline-dir", str(p), "--update-baseline"],
                "analyze": ["analyze", "accel", "--axis", "normal", "--out", str(p)]}[command]
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main(argv)
        assert code in (0, 1, 2) and "Traceback" not in err.getvalue(), (argv, code, err.getvalue())
        assert _vouched(r) == before, argv
    prop()
    vv.open_run(r)  # still a whole run, after every command aimed at it


def test_the_fuzzer_ran(request):
    """A fuzzer that generated nothing has not passed (run last in this file)."""
    if request.config.option.keyword:
        pytest.skip("a selection (-k) of the fuzzer ran; the counts cover the whole file only")
    for n in ("mutated case files", "random case files", "dispersed case files", "damaged run directories",
              "output paths", "mixed families", "mixed families run", "mixed families through the plugin"):
        assert COUNTS.get(n, 0) > 0, f"the fuzzer generated no {n}: {COUNTS}"
    print(f"\nfuzzer: generated inputs {COUNTS}")

"""Verdicts at the seams of the statistics: every case judged by exactly
one rule, a family's gate one setting, each model variant judged on its own
draws, and the same verdict from `run`, `gate`, JUnit, the step summary,
the report, the API and the pytest plugin, eager and streamed."""

import subprocess
import sys
from xml.etree import ElementTree as ET

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.pipeline import dataset
from vtxo_validate.verdicts.run import _verdict

from .test_dispersion import GTO, _file

PLAIN = """family = "mc-gto"
description = "a plain case of the family"
[formation]
separation_km = [0.1, 0.02, -0.03]
[run]
orbits = 1
sample_step_s = 600.0
[gate]
max_error_percent = {thr}
[[orbit]]
name = "fixed"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 3.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""
DISP = """[dispersion]
samples = {n}
seed = 5
[dispersion.keys]
"orbit.inc_deg" = { truncnorm = [2.0, 1.0, 0.0, 5.0] }
"formation.separation_km" = { uniform = [[0.05, -0.01, -0.01], [0.2, 0.01, 0.01]] }
"""


def _disp(tmp_path, pct, n=10, extra="", name="mc.toml"):
    d = _file(tmp_path, DISP.replace("{n}", str(n)), extra=f"percentile = {pct}\n{extra}", name=name)
    return d


def test_plain_and_percentile_files_of_one_family_are_refused_at_load(tmp_path, capsys):
    """Another file giving the family a percentile once excused this
    file's failing case (gate exit 0, the plugin failing it): now the
    selection is refused before any work, naming both files and the key."""
    d = _disp(tmp_path, 50)
    (d / "plain.toml").write_text(PLAIN.format(thr=1e-6))
    for cmd in (["cases", "--cases", str(d)], ["run", "--cases", str(d), "--out", str(tmp_path / "o")]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "mc.toml" in err and "plain.toml" in err and "[gate] percentile" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("names", [("a.toml", "b.toml"), ("b.toml", "a.toml")])
def test_two_percentiles_of_one_family_are_refused_whatever_the_file_order(tmp_path, capsys, names):
    """The family was gated at its first file's percentile, so the verdict
    flipped with the files' alphabetical order."""
    d = _disp(tmp_path, 50, name=names[0])
    text = (d / names[0]).read_text().replace("percentile = 50", "percentile = 99").replace("seed = 5", "seed = 6")
    (d / names[1]).write_text(text.replace('name = "gto"', 'name = "gto2"'))
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "percentile = 50" in err and "percentile = 99" in err and "a.toml" in err and "b.toml" in err


def test_a_case_without_a_percentile_is_judged_on_its_checks_whatever_its_family():
    """A run written by hand (or by an older version) with a plain case
    beside a percentile family of the same name: the plain case's failure
    fails the verdict; it was excused by the family's name."""
    ids = ["f-a", "f-mc0", "f-mc1"]
    checks = {i: [{"check": "max_error", "t": 0.0, "value": v, "threshold": 1.0}]
              for i, v in zip(ids, (5.0, 0.5, 0.5))}
    thr = {"f-a": {}, "f-mc0": {"percentile": 50.0}, "f-mc1": {"percentile": 50.0}}
    v = _verdict("r", ids, checks, dict.fromkeys(ids, "f"), thr, {"f-a": 5.0, "f-mc0": 0.5, "f-mc1": 0.5})
    assert not v.passed and v.failed_cases == ["f-a"] and v.families[0].passed
    assert v.families[0].cases == 2 and v.ordinary_cases == 1
    assert "0 of 1 case pass, 1 fails; 1 of 1 statistical family passes" in repr(v)


def test_a_group_whose_cases_disagree_on_the_gate_is_refused():
    ids = ["f-mc0", "f-mc1"]
    checks = {i: [{"check": "max_error", "t": 0.0, "value": 0.5, "threshold": 1.0}] for i in ids}
    thr = {"f-mc0": {"percentile": 50.0}, "f-mc1": {"percentile": 99.0}}
    with pytest.raises(vv.RunError, match="two statistical gates"):
        _verdict("r", ids, checks, dict.fromkeys(ids, "f"), thr, {})


def _pytest(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


@pytest.mark.slow
@pytest.mark.parametrize("csv_rows", [10_000, 5])
def test_each_model_variant_of_a_percentile_family_is_judged_on_its_own_draws(tmp_path, monkeypatch, capsys,
                                                                              csv_rows):
    """[model] names = ["calhoun-shah", "hcw"] at the 50th percentile: the
    paper's model passes every draw and hcw fails every one (on this GTO it
    errs by tens of percent). Pooled, 10 of 20 passed the 50th percentile;
    per variant, hcw's 0 of 10 fails, in the run, the gate, JUnit, the step
    summary, the report and the API, eager and past CSV_MAX_ROWS."""
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", csv_rows)
    d = _disp(tmp_path, 50, extra='[model]\nnames = ["calhoun-shah", "hcw"]\n')
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 5.0")
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--summary-only", "--no-progress", "--jobs", "1"]) == 1
    said = " ".join(capsys.readouterr().out.split())
    assert "FAIL family mc-gto@hcw, gated at the 50th percentile 0 of 10 cases pass" in said, said
    assert "pass family mc-gto@calhoun-shah, gated at the 50th percentile 10 of 10 cases pass" in said
    junit, md = tmp_path / "j.xml", tmp_path / "g.md"
    assert main(["gate", str(out), "--junit", str(junit), "--summary-md", str(md)]) == 1
    said = " ".join(capsys.readouterr().out.split())
    assert "FAIL family mc-gto@hcw, gated at the 50th percentile 0 of 10 cases pass" in said
    assert "gate: FAILED: 1 of 2 statistical families pass (10 of 20 of their cases), 1 fails" in said
    root = ET.parse(junit).getroot()
    # Past CSV_MAX_ROWS the statistical cases are listed by their statistics only.
    assert root.get("failures") == "1" and root.get("tests") == ("22" if csv_rows > 100 else "2")
    fails = [t.get("name") for t in root.iter("testcase") if t.find("failure") is not None]
    assert fails == ["mc-gto@hcw (50th percentile)"]
    assert "FAILED (1 of 2 statistical families pass (10 of 20 of their cases), 1 fails)" in md.read_text()
    v = vv.open_run(out).gate()
    assert not v.passed and v.failed_families == ["mc-gto@hcw"]
    st = {f.name: f for f in v.families}
    assert st["mc-gto@hcw"].max_error_percentiles[0][1] > 5.0 > st["mc-gto@calhoun-shah"].max_error_percentiles[-1][1]
    run = vv.open_run(out)                      # each variant's cases, as the report draws them
    for model, n_ok in (("hcw", 0), ("calhoun-shah", 10)):
        ids, errs, ok, thr = run.family_cases("mc-gto", model)
        s = run.summary[(run.summary["family"] == "mc-gto") & (run.summary["model"] == model)]
        assert list(ids) == list(s["case_id"]) and len(ids) == 10
        np.testing.assert_array_equal(errs, s["max_error_percent"].to_numpy(dtype=float))
        assert int(ok.sum()) == n_ok and thr == 5.0
    assert len(run.family_cases("mc-gto")[0]) == 20 and len(run.family_cases("no-such-family")[0]) == 0
    if csv_rows > 100:  # the pytest plugin on the same files, and the report
        r = _pytest(str(d), "-v", cwd=tmp_path)
        assert r.returncode == 1, r.stdout + r.stderr
        assert "mc-gto@hcw (50th percentile) FAILED" in r.stdout and "mc-gto@calhoun-shah (50th percentile) PASSED" \
            in r.stdout, r.stdout
    assert main(["report", str(out)]) == 0          # a report is written whatever the verdict
    page = (out / "report.html").read_text()
    assert "mc-gto@hcw: FAIL at the 50th percentile" in page and "mc-gto@calhoun-shah: pass" in page


@pytest.mark.slow
def test_the_plugin_judges_a_family_over_all_its_files(tmp_path):
    """Two files of one percentile family are one item, judged on both
    files' draws, as `gate` judges them."""
    d = _disp(tmp_path, 60, n=5)
    text = (d / "mc.toml").read_text().replace('name = "gto"', 'name = "gto2"').replace("seed = 5", "seed = 9")
    (d / "mc2.toml").write_text(text)
    r = _pytest(str(d), "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("mc-gto (60th percentile) PASSED") == 1 and "1 passed" in r.stdout, r.stdout
    assert GTO  # the orbit both files fly


@pytest.mark.parametrize("p,word", [(1, "1st"), (2, "2nd"), (3, "3rd"), (11, "11th"), (21, "21st"), (99.5, "99.5th"),
                                    (100, "100th"), (50, "50th")])
def test_ordinals(p, word):
    from vtxo_validate.verdicts.statistics import ordinal
    assert ordinal(p) == word


def test_a_key_both_swept_and_drawn_is_refused(tmp_path, capsys):
    """The draw replaced the sweep value while the ids and case.json
    recorded sweep values never flown."""
    d = _disp(tmp_path, 50)
    text = (d / "mc.toml").read_text().replace("[dispersion]", '[sweep]\n"orbit.inc_deg" = [0.0, 3.0]\n[dispersion]')
    (d / "mc.toml").write_text(text)
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert 'dispersion.keys."orbit.inc_deg": is also a [sweep] key' in err and "sweep it or draw it" in err, err


@pytest.mark.parametrize("lazy", [False, True])
def test_a_plain_id_that_is_a_draws_id_is_refused_before_any_work(tmp_path, capsys, lazy):
    """An orbit named gto-mc3 in a plain file of family mc-gto beside the
    dispersed family's orbit gto: both are mc-gto-gto-mc3. Streamed, this
    overwrote one case folder and ended in exit 2 with a re-run hint that
    failed again."""
    d = _disp(tmp_path, 50)
    (d / "plain.toml").write_text(PLAIN.format(thr=50.0).replace('name = "fixed"', 'name = "gto-mc3"')
                                  .replace("[gate]\n", "[gate]\npercentile = 50\n"))
    if lazy:
        assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only"]) == 2
        assert not (tmp_path / "o").exists()
        err = capsys.readouterr().err
    else:
        with pytest.raises(vv.RegistryError) as exc:
            vv.load_cases(d)                        # the eager registry: every draw built
        err = str(exc.value)
    assert "'mc-gto-gto-mc3'" in err and "plain.toml" in err, err
    # Ids that only look like draws do not collide: past the samples, or a zero-padded index.
    for name in ("gto-mc10", "gto-mc03"):
        (d / "plain.toml").write_text(PLAIN.format(thr=50.0).replace('name = "fixed"', f'name = "{name}"')
                                      .replace("[gate]\n", "[gate]\npercentile = 50\n"))
        assert main(["cases", "--cases", str(d)]) == 0
        capsys.readouterr()


def test_a_draw_id_with_a_model_it_does_not_run_is_an_unknown_id(tmp_path, capsys):
    """mc-gto-gto-mc3@hcw of a family that runs the paper's model alone
    selected nothing and wrote a zero-case run."""
    d = _disp(tmp_path, 50)
    assert main(["run", "mc-gto-gto-mc3@hcw", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "no case 'mc-gto-gto-mc3@hcw'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_dispersed_step_cannot_escape_the_batch_memory_check(tmp_path, capsys):
    """run.sample_step_s ~ U(1, 600) s over four orbits of the paper's GTO:
    the median (300.5 s, about 510 samples a case) fits any batch, but a
    draw near 1 s has about 153,000 samples, and a batch of 1,000 such
    cases about 46 GiB. The check looked at the median only (a batch of
    1,000 then ended in MemoryError, exit 3); it now bounds every draw and
    names the batch size that fits."""
    from vtxo_validate.pipeline.limits import _BYTES_PER_SAMPLE, MAX_BATCH_BYTES, check_memory
    text = DISP.replace("{n}", "1000").replace('"orbit.inc_deg"', '"run.sample_step_s" = { uniform = [1.0, 600.0] }\n'
                                                                 '"orbit.inc_deg"')
    d = _file(tmp_path, text, extra="percentile = 50")
    (d / "mc.toml").write_text((d / "mc.toml").read_text().replace("orbits = 1\n", "orbits = 4\n"))
    cases = vv.load_cases(d, lazy=True)
    (n, why), = cases[0].max_samples()
    period = cases[0].centre[0].period_s
    assert n == pytest.approx(4 * period / 1.0 + 2, rel=1e-9) and "run.sample_step_s down to 1 s" in why
    with pytest.raises(vv.InputError) as exc:
        check_memory(cases, 1000)
    fit = int(MAX_BATCH_BYTES // (n * _BYTES_PER_SAMPLE))
    assert f"give --batch-size {fit} or less" in str(exc.value) and "mc.toml" in str(exc.value)
    check_memory(cases, fit)                          # the size it names fits
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--batch-size", "1000",
                 "--summary-only"]) == 2
    assert f"--batch-size {fit} or less" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_value_bounds_hold_every_draw():
    """The values at the extreme uniforms bound 20,000 draws of each law."""
    from vtxo_validate.cases.dispersion import Dispersion, _params, value_bounds

    class Chk:
        def bad(self, *a):
            raise AssertionError(a)
    specs = {"a": {"normal": [5.0, 2.0]}, "b": {"uniform": [1.0, 3.0]}, "c": {"lognormal": [0.0, 0.5]},
             "d": {"truncnorm": [0.0, 1.0, -0.5, 2.0]}}
    disp = Dispersion(20_000, 11, [(k, *_params(Chk(), k, v, False)) for k, v in specs.items()])
    b = value_bounds(disp)
    draws = disp.draw(range(20_000))
    for j, k in enumerate(specs):
        vals = [d[j][1] for d in draws]
        assert b[k][0] <= min(vals) and max(vals) <= b[k][1]
    assert b["d"] == pytest.approx((-0.5, 2.0), abs=1e-9) and b["b"] == pytest.approx((1.0, 3.0), abs=1e-12)


def test_a_degenerate_truncnorm_outside_its_bounds_is_refused(tmp_path, capsys):
    """sd = 0 held the mean, drawn outside [low, high]."""
    text = DISP.replace("{n}", "4").replace("truncnorm = [2.0, 1.0, 0.0, 5.0]", "truncnorm = [7.0, 0.0, 0.0, 5.0]")
    d = _file(tmp_path, text)
    assert main(["cases", "--cases", str(d)]) == 2
    assert "truncnorm with sd = 0 holds its mean, which lies outside [low, high]" in capsys.readouterr().err


def test_map_estimates_its_work_and_takes_max_steps(tmp_path, capsys):
    """A 20,000-point, 100-orbit map started (no estimate at all) while
    breakdown refused past 1e8 steps; now the map is refused before any
    work, and --max-steps raises the limit."""
    from vtxo_validate.maps.validity_map import work_estimate
    runs, steps = work_estimate(4, 2, [0.001, 0.01, 0.1], 1, 3, 4.0)
    # 24 grid points, then 4 x 2 x 1 x 3 brackets of log2(ln 10 / ln 1.001) -> 12 bisections each.
    assert runs == 24 + 24 * 12 and steps == runs * 400 * 4.0
    out = tmp_path / "m"
    assert main(["map", "--ecc", ",".join(str(0.001 * k) for k in range(50)), "--inc", "0,10,20,30",
                 "--separation", "0.001..10", "--separation-num", "100", "--orbits", "100", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "more than the limit of 1e+08" in err and "--max-steps" in err, err
    assert not out.exists()


def test_map_blames_its_flags_not_its_generated_file(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["map", "--perigee-km", "6000", "--ecc", "0", "--inc", "0", "--separation", "0.1",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the flags give an invalid grid" in err and "--perigee-km" in err and "map.toml" not in err, err


def test_map_eccentricities_that_agree_to_six_digits_stay_apart():
    from vtxo_validate.maps.validity_map import _name
    assert _name(0.1234561, 0.0) != _name(0.1234562, 0.0)
    assert _name(0.5, 28.5) == "e0.5-i28.5" and _name(0.0, 0.0) == "e0-i0"


def test_map_truth_keys_are_quoted(tmp_path):
    """A quoted key broke the generated file, and a crafted key added a table."""
    import tomllib

    from vtxo_validate.maps.validity_map import _truth_tables
    f = tmp_path / "t.toml"
    f.write_text('[truth]\nbackend = "satkit"\n"a\\"b" = 1\n"x]\\n[gate" = 2\n')
    doc = tomllib.loads(_truth_tables(str(f)))
    assert set(doc) == {"truth"} and doc["truth"] == {"backend": "satkit", 'a"b': 1, "x]\n[gate": 2}


def test_the_manuals_least_all_pass_sample_is_299():
    """docs/manual/monte-carlo.md: 299 of 299 passes 99 % with 95 %
    confidence, 298 of 298 does not (it said 300 of 300 was the least)."""
    from pathlib import Path

    from vtxo_validate.verdicts.statistics import clopper_pearson
    assert clopper_pearson(299, 299, 0.95)[1] >= 0.99 > clopper_pearson(298, 298, 0.95)[1]
    text = (Path(__file__).resolve().parent.parent / "docs/manual/monte-carlo.md").read_text()
    assert "299 of 299 passing is the least" in text and "300 of 300 passing is the least" not in text


def test_the_gate_counts_rejected_draws_beside_the_fraction(tmp_path, capsys):
    """At the 100th percentile the gate said "14 of 14 cases pass" without
    the draws rejected as invalid; it now says how many there were."""
    text = DISP.replace("{n}", "20").replace('"orbit.inc_deg" = { truncnorm = [2.0, 1.0, 0.0, 5.0] }',
                                             '"run.sample_step_s" = { normal = [600.0, 700.0] }')
    d = _file(tmp_path, text, extra="percentile = 100")
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--summary-only", "--no-progress"]) == 0
    f = vv.open_run(out).manifest["families"]["mc-gto"]
    assert 0 < f["rejected"] < 20
    capsys.readouterr()
    assert main(["gate", str(out)]) == 0
    said = capsys.readouterr().out
    n = 20 - f["rejected"]
    assert f"{n} of {n} cases pass" in said and f"{f['rejected']} of 20 draws rejected as invalid" in said, said


def test_a_verdict_of_statistical_families_alone_does_not_count_their_cases_as_passing():
    """The repr said "20 of 20 cases pass" when none did."""
    ids = [f"f-mc{i}" for i in range(20)]
    checks = {i: [{"check": "max_error", "t": 0.0, "value": 5.0, "threshold": 1.0}] for i in ids}
    v = _verdict("r", ids, checks, dict.fromkeys(ids, "f"), {i: {"percentile": 50.0} for i in ids}, {})
    assert repr(v) == "<Verdict FAILED: 0 of 1 statistical family pass (0 of 20 of their cases), 1 fails>"


def test_a_draw_of_a_model_the_file_does_not_select_names_the_dispersion_key(tmp_path, capsys):
    """"model.hcw.rel_tol" for a model not selected blamed a [model.hcw]
    table the file does not have."""
    d = _file(tmp_path, DISP.replace("{n}", "4").replace('"orbit.inc_deg"', '"model.hcw.rel_tol" = { uniform = '
                                                         '[1e-9, 1e-8] }\n"orbit.inc_deg"'))
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert 'dispersion.keys."model.hcw.rel_tol": draws an option of model \'hcw\', which the file does not select' \
        in err and "[model.hcw]" not in err, err


def test_an_apogee_beyond_the_hill_sphere_is_refused(tmp_path, capsys):
    """sma_km was bounded by the Hill sphere (1.5e6 km) but not the apogee
    sma (1 + ecc) it gives."""
    d = tmp_path / "c"
    d.mkdir()
    (d / "f.toml").write_text(PLAIN.format(thr=50.0).replace(
        "perigee_radius_km = 6778.0\napogee_radius_km = 42164.0", "sma_km = 1.0e6\necc = 0.9"))
    assert main(["cases", "--cases", str(d)]) == 2
    assert "the apogee radius sma_km (1 + ecc) = 1.9e+06 km is beyond 1.5e+06 km" in capsys.readouterr().err

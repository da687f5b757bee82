"""[dispersion]: counter-based draws of a case file's keys, their
distributions, ids and records, rejected draws, and bad input."""

import json

import numpy as np
import pytest
from scipy import stats

import vtxo_validate as vv
from vtxo_validate.cases.dispersion import Dispersion
from vtxo_validate.cli import main

GTO = """
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""


def _file(tmp_path, dispersion, extra="", name="mc.toml", orbits=GTO):
    d = tmp_path / "cases"
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(f"""family = "mc-gto"
description = "dispersed"
[formation]
separation_km = [0.1, 0.0, 0.0]
[run]
orbits = 1
sample_step_s = 600.0
[gate]
max_error_percent = 50.0
{extra}
{dispersion}
{orbits}""")
    return d


DISP = """[dispersion]
samples = 12
seed = 7
[dispersion.keys]
"orbit.inc_deg" = { truncnorm = [0.0, 0.5, 0.0, 5.0] }
"formation.separation_km" = { uniform = [[0.05, -0.01, -0.01], [0.5, 0.01, 0.01]] }
"run.orbits" = { uniform = [1.0, 1.5] }
"""
SATKIT = '[truth]\nbackend = "satkit"\nepoch_utc = "2024-03-20T00:00:00Z"\n'


def test_a_sample_depends_on_the_seed_and_its_index_only():
    """Sample i drawn alone, among 10 or among 1,000 is the same, bit for
    bit; another seed draws otherwise."""
    from vtxo_validate.cases.dispersion import _params

    class Chk:
        def bad(self, *a):
            raise AssertionError(a)
    keys = [("orbit.inc_deg", *_params(Chk(), "k", {"normal": [0.0, 1.0]}, False)),
            ("formation.separation_km", *_params(Chk(), "k", {"uniform": [[0, 0, 0], [1, 1, 1]]}, True))]
    d = Dispersion(1000, 3, keys)
    many = d.draw(range(1000))
    assert d.draw([5])[0] == many[5] == d.draw(range(10))[5]
    assert Dispersion(1000, 4, keys).draw([5])[0] != many[5]


@pytest.mark.parametrize("spec,dist", [
    ({"normal": [2.0, 0.5]}, stats.norm(2.0, 0.5)),
    ({"uniform": [-1.0, 3.0]}, stats.uniform(-1.0, 4.0)),
    ({"lognormal": [0.1, 0.3]}, stats.lognorm(s=0.3, scale=np.exp(0.1))),
    ({"truncnorm": [1.0, 2.0, 0.0, 1.5]}, stats.truncnorm(-0.5, 0.25, loc=1.0, scale=2.0)),
])
def test_the_draws_follow_their_distribution(spec, dist):
    """20,000 draws: the Kolmogorov-Smirnov test against the distribution
    itself does not reject it (p > 1e-3; a fixed seed, so the test is
    deterministic), and the mean is within 5 standard errors; truncnorm
    stays inside its bounds."""
    from vtxo_validate.cases.dispersion import _params

    class Chk:
        def bad(self, *a):
            raise AssertionError(a)
    d = Dispersion(20000, 11, [("orbit.inc_deg", *_params(Chk(), "k", spec, False))])
    x = np.array([v[0][1] for v in d.draw(range(20000))])
    assert stats.kstest(x, dist.cdf).pvalue > 1e-3
    assert abs(x.mean() - dist.mean()) < 5 * dist.std() / np.sqrt(len(x))
    if "truncnorm" in spec:
        assert x.min() >= 0.0 and x.max() <= 1.5


def test_cases_are_drawn_named_and_recorded(tmp_path):
    d = _file(tmp_path, DISP)
    cases = vv.load_cases(d)
    assert [c.case_id for c in cases] == [f"mc-gto-gto-mc{i}" for i in range(12)]
    incs = [c.elements["inc_deg"] for c in cases]
    assert len(set(incs)) == 12 and min(incs) >= 0.0
    c = cases[4]
    drawn = dict(c.dispersion)
    assert c.elements["inc_deg"] == drawn["orbit.inc_deg"]
    assert c.separation_km == drawn["formation.separation_km"]
    assert c.orbits == drawn["run.orbits"]
    assert c.mc == (4, 12, 7, 0)
    out = tmp_path / "out"
    assert main(["run", "--cases", str(d), "--out", str(out), "--every-draw"]) in (0, 1)
    rec = json.loads((out / "cases" / "mc-gto-gto-mc4" / "case.json").read_text())["dispersion"]
    assert rec["index"] == 4 and rec["samples"] == 12 and rec["seed"] == 7
    fam = json.loads((out / "manifest.json").read_text())["families"]["mc-gto"]
    assert (fam["draws"], fam["rejected"]) == (12, 0)
    assert rec["values"]["formation.separation_km"] == list(drawn["formation.separation_km"])


def test_more_samples_keep_the_first_ones(tmp_path):
    a = vv.load_cases(_file(tmp_path / "a", DISP))
    b = vv.load_cases(_file(tmp_path / "b", DISP.replace("samples = 12", "samples = 30")))
    assert [x.dispersion for x in a] == [x.dispersion for x in b[:12]]


def test_a_dispersion_sits_on_a_sweep(tmp_path):
    """A sweep of a key the dispersion does not draw (a key both swept and
    drawn is refused: tests/test_seams.py)."""
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 3"), extra='[sweep]\n"orbit.aop_deg" = [10, 20]\n')
    cases = vv.load_cases(d)
    assert [c.case_id for c in cases] == [f"mc-gto-gto-aop_deg{o}-mc{i}" for o in (10, 20) for i in range(3)]
    assert [c.elements["aop_deg"] for c in cases] == [10] * 3 + [20] * 3


def test_a_draw_outside_a_keys_range_is_rejected_and_counted_never_clipped(tmp_path):
    """A mass of N(20, 15) kg is negative in about 9 % of draws: those
    samples are left out and counted on every kept case; no kept case has
    a clipped (zero) mass."""
    text = DISP.replace('"run.orbits" = { uniform = [1.0, 1.5] }', '"follower.mass_kg" = { normal = [20.0, 15.0] }')
    text = text.replace("samples = 12", "samples = 200")
    cases = vv.load_cases(_file(tmp_path, text, extra=SATKIT))
    masses = [dict(c.follower_props)["mass_kg"] for c in cases]
    rejected = cases[0].mc[3]
    assert 5 <= rejected <= 40 and len(cases) == 200 - rejected
    assert min(masses) > 0 and all(c.mc[3] == rejected for c in cases)
    assert len({c.mc[0] for c in cases}) == len(cases)


def test_a_key_this_file_cannot_draw_is_the_files_problem(tmp_path, capsys):
    """Spacecraft properties on an encke case: refused as at the median,
    where the file is checked, not counted as rejected draws."""
    d = _file(tmp_path, DISP.replace('"run.orbits" = { uniform = [1.0, 1.5] }',
                                     '"follower.cr" = { normal = [1.3, 0.05] }'))
    assert main(["cases", "--cases", str(d)]) == 2
    assert "follower: spacecraft properties are used by the satkit backend only" in capsys.readouterr().err


def test_rejected_draws_are_counted_and_all_rejected_is_exit_2(tmp_path, capsys):
    """A mass of U(-3, -1) kg is invalid at its median: the file's problem.
    U(-100, 120) kg is valid at its median and negative in 45 % of draws:
    those are left out and counted; with one sample, drawn negative (seed
    7 draws -81.8 kg), every draw is rejected: exit 2, naming the fix."""
    mass = '"follower.mass_kg" = { uniform = [-3.0, -1.0] }'
    text = DISP.replace('"run.orbits" = { uniform = [1.0, 1.5] }', mass)
    d = _file(tmp_path, text, extra=SATKIT)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "follower.mass_kg: must be > 0" in capsys.readouterr().err
    wide = text.replace("[-3.0, -1.0]", "[-100.0, 120.0]")
    cases = vv.load_cases(_file(tmp_path / "b", wide, extra=SATKIT))
    assert all(dict(c.follower_props)["mass_kg"] > 0 for c in cases)
    k = cases[0].mc[3]
    assert k >= 1 and len(cases) == 12 - k
    assert main(["cases", "--cases", str(tmp_path / "b" / "cases")]) == 0
    assert f"mc-gto: {k} of 12 draws rejected (a case outside a key's valid range), left out" in \
        capsys.readouterr().out
    one = _file(tmp_path / "c", wide.replace("samples = 12", "samples = 1"), extra=SATKIT)
    assert main(["cases", "--cases", str(one)]) == 2
    err = capsys.readouterr().err
    assert "dispersion: every one of its 1 draws gives an invalid case (draw 0:" in err
    assert "narrow the distributions or bound them (truncnorm)" in err


@pytest.mark.parametrize("bad,expect", [
    ('"orbit.colour" = { normal = [0.0, 1.0] }', 'dispersion.keys."orbit.colour": not a key a dispersion can draw'),
    ('"model.names.x" = { normal = [0.0, 1.0] }', 'dispersion.keys."model.names.x": not a key a dispersion can draw'),
    ('"orbit.inc_deg" = { gaussian = [0.0, 1.0] }', "expected one distribution"),
    ('"orbit.inc_deg" = { normal = [0.0] }', "normal takes [mean, sd]"),
    ('"orbit.inc_deg" = { normal = [0.0, -1.0] }', "sd must be >= 0"),
    ('"orbit.inc_deg" = { uniform = [2.0, 1.0] }', "uniform's high is below its low"),
    ('"formation.separation_km" = { normal = [0.1, 0.01] }', "must be a 3-vector for this key"),
    ('"orbit.inc_deg" = { truncnorm = [0.0, 1.0, 2.0, 1.0] }', "truncnorm's high must be above its low"),
])
def test_bad_distributions_name_the_key_and_the_fix(tmp_path, capsys, bad, expect):
    d = _file(tmp_path, f"[dispersion]\nsamples = 4\nseed = 1\n[dispersion.keys]\n{bad}\n")
    assert main(["cases", "--cases", str(d)]) == 2
    assert expect in capsys.readouterr().err


@pytest.mark.parametrize("head,expect", [
    ("samples = 0\nseed = 1", "dispersion.samples: expected a whole number of samples from 1 to 10,000,000"),
    ("samples = 4.5\nseed = 1", "dispersion.samples"),
    ("samples = 4\nseed = -1", "dispersion.seed: expected a whole number from 0"),
    ("samples = 4\nseed = 1\ncolour = 3", "dispersion.colour: unknown key"),
    ("samples = 6000000\nseed = 1", "dispersion.samples: the file draws 12,000,000 cases"),
])
def test_bad_sample_counts_and_seeds_are_refused(tmp_path, capsys, head, expect):
    orbits = GTO + GTO.replace('name = "gto"', 'name = "gto2"')
    d = _file(tmp_path, f'[dispersion]\n{head}\n[dispersion.keys]\n"orbit.ta_deg" = {{ uniform = [0.0, 1.0] }}\n',
              orbits=orbits)
    assert main(["cases", "--cases", str(d)]) == 2
    assert expect in capsys.readouterr().err


def test_loaded_at_once_a_file_keeps_the_200000_cap_and_says_how_to_stream(tmp_path):
    orbits = GTO + GTO.replace('name = "gto"', 'name = "gto2"')
    d = _file(tmp_path, '[dispersion]\nsamples = 200000\nseed = 1\n[dispersion.keys]\n'
              '"orbit.ta_deg" = { uniform = [0.0, 1.0] }\n', orbits=orbits)
    with pytest.raises(vv.RegistryError, match=r"the file draws 400,000 cases"):
        vv.load_cases(d)
    (draws,) = vv.load_cases(d, lazy=True)
    assert len(draws) == 400_000 and draws.per_draw == 2


def test_a_models_option_can_be_drawn_and_is_checked_like_any(tmp_path, capsys):
    """"model.<name>.<option>": each case's model options carry its draw;
    an option the model does not take is the file's problem (exit 2)."""
    extra = '[model]\nnames = ["calhoun-shah-j2"]\n'
    text = DISP.replace('"run.orbits" = { uniform = [1.0, 1.5] }',
                        '"model.calhoun-shah-j2.rel_tol" = { lognormal = [-23.0, 0.5] }')
    cases = vv.load_cases(_file(tmp_path, text, extra=extra))
    tols = [dict(c.model_options)["rel_tol"] for c in cases]
    assert len(cases) == 12 and len(set(tols)) == 12 and all(1e-12 < t < 1e-8 for t in tols)
    assert [dict(c.dispersion)["model.calhoun-shah-j2.rel_tol"] for c in cases] == tols
    bad = text.replace("rel_tol", "tolerance")
    assert main(["cases", "--cases", str(_file(tmp_path / "b", bad, extra=extra))]) == 2
    assert "unknown option tolerance" in capsys.readouterr().err

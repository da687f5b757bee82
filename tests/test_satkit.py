"""The satkit truth backend: its rho floor against exact Kepler, forces that
act where they should, and every bad [truth], [leader] or [follower] key
refused with the file, the key and the fix."""

import dataclasses

import numpy as np
import pytest

import truth
import vtxo_validate as vv
from truth import satkit_backend
from vtxo_validate.cli import main
from vtxo_validate.pipeline.engine import run_batch

from .campaign_cases import untimed, write_cases

pytestmark = pytest.mark.skipif(not satkit_backend.available(), reason="satkit not installed")

ENV = """\
family = "env"
description = "an eccentric inclined orbit, skew offset, on the satkit backend"
[formation]
separation_km = [0.06, -0.05, 0.055]
[run]
orbits = {orbits}
sample_step_s = 120.0
[gate]
max_error_percent = 1000.0
[truth]
backend = "satkit"
epoch_utc = "2026-03-20T00:00:00Z"
{forces}
[[orbit]]
name = "heo"
perigee_radius_km = 6978.0
apogee_radius_km = 42164.0
inc_deg = 27.0
raan_deg = 40.0
aop_deg = 178.0
ta_deg = 33.0
"""

#: The floor design.md asks of a backend that propagates the two spacecraft
#: separately: 1 cm over four orbits at 100 m. Measured: 0.03 mm.
TOL_RHO_KM = 1e-5


def _cases(tmp_path, forces, orbits=4, name="c"):
    return vv.load_cases(write_cases(tmp_path / name, env=ENV.format(forces=forces, orbits=orbits)))


def test_point_mass_satkit_is_exact_kepler_to_its_floor(tmp_path):
    (c,) = _cases(tmp_path, "gravity_degree = 0")
    assert c.mu_km3_s2 == satkit_backend.GM_GRAVITY_MODEL_km3_s2  # the model uses satkit's GM too
    (r,) = run_batch([c])
    t = r["t_s"][None]
    ex = (truth.kepler_propagate(np.array([c.follower_state0_km_kms]), t, c.mu_km3_s2)
          - truth.kepler_propagate(np.array([c.leader_state0_km_kms]), t, c.mu_km3_s2))[0, :, :3]
    err = np.linalg.norm(r["rho_truth_km"] - ex, axis=1).max()
    print(f"satkit point mass: rho within {err * 1e6:.4f} mm of exact Kepler over four orbits")
    assert err < TOL_RHO_KM, f"rho floor {err * 1e6:.4f} mm"
    # And the encke truth agrees with it at the same GM.
    lt, rt, _ = truth.propagate(np.array([c.leader_state0_km_kms]), np.array([c.follower_state0_km_kms]), t,
                                c.mu_km3_s2)
    assert np.linalg.norm(rt[0, :, :3] - r["rho_truth_km"], axis=1).max() < TOL_RHO_KM


#: The floor of rho over four orbits at 100 m, shown by tightening the
#: tolerance threefold: measured 0.054 mm with the field, Sun and Moon and
#: 0.19 mm with every force (SRP's shadow and drag's density, which the two
#: craft meet in different steps, are what is left). Bound: 1 mm, design.md's
#: 1 cm with a margin of ten for the requirement.
FLOOR_CASES = {"gravity-sun-moon": "gravity_degree = 8\nsun = true\nmoon = true",
               "every-force": "gravity_degree = 8\nsun = true\nmoon = true\nsrp = true\ndrag = true"}


def _args(c):
    return (np.array([c.leader_state0_km_kms]), np.array([c.follower_state0_km_kms]), c.time_grid()[None],
            np.array([len(c.time_grid())]), [c.epoch_utc], [dict(c.forces)], [dict(c.leader_props)],
            [dict(c.follower_props)])


@pytest.mark.parametrize("name", list(FLOOR_CASES))
def test_rho_floor_by_tolerance_tightening(tmp_path, name):
    (c,) = _cases(tmp_path, FLOOR_CASES[name])
    _, a, _ = satkit_backend.propagate(*_args(c))
    _, b, _ = satkit_backend.propagate(*_args(c), rel_error=satkit_backend.REL_ERROR / 3, abs_error_m=1e-12)
    d = np.linalg.norm(a[0, :, :3] - b[0, :, :3], axis=1).max()
    print(f"satkit, {name}: rho moves {d * 1e6:.3f} mm when the tolerance is tightened threefold")
    assert d < 1e-6


def test_rho_against_a_fixed_step_integrator_on_shared_steps(tmp_path):
    """A second opinion with another integrator: satkit's Gauss-Jackson 8 at
    fixed 1.25 s steps, the same for both craft, with every force. Within
    design.md's 1 cm (measured 4.0 mm; Gauss-Jackson's own error across the
    shadow and drag transitions is of that size: 2.5 against 1.25 s steps
    differ by 4.9 mm)."""
    (c,) = _cases(tmp_path, FLOOR_CASES["every-force"])
    _, a, _ = satkit_backend.propagate(*_args(c))
    _, g, _ = satkit_backend.propagate(*_args(c), gauss_jackson_step_s=1.25)
    d = np.linalg.norm(a[0, :, :3] - g[0, :, :3], axis=1).max()
    print(f"satkit adaptive against Gauss-Jackson 8 at 1.25 s: {d * 1e6:.3f} mm")
    assert d < 1e-5


def test_drag_above_the_atmosphere_is_refused(tmp_path, capsys):
    text = ENV.format(forces="drag = true", orbits=1).replace("perigee_radius_km = 6978.0",
                                                               "perigee_radius_km = 7500.0")
    d = write_cases(tmp_path / "c", env=text)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "truth.drag: orbit 'heo' never comes below 1000 km altitude" in capsys.readouterr().err


def test_each_force_acts_and_srp_is_differential(tmp_path):
    """Two orbits: the field and third bodies move rho by kilometres (J2 alone
    ~30 km on a GTO pair, real-environment notes); SRP on the dissimilar VTXO
    pair moves it by millimetres or more, on identical craft by far less
    (only the separation changes their SRP)."""
    base = _cases(tmp_path, "gravity_degree = 0", orbits=2, name="a")[0]
    runs = {}
    for name, forces in {"pm": "gravity_degree = 0", "field": "gravity_degree = 8",
                         "sunmoon": "gravity_degree = 0\nsun = true\nmoon = true",
                         "srp": "gravity_degree = 0\nsrp = true"}.items():
        (c,) = _cases(tmp_path, forces, orbits=2, name=name)
        runs[name] = run_batch([c])[0]["rho_truth_km"]
    d = {k: np.linalg.norm(v - runs["pm"], axis=1).max() for k, v in runs.items()}
    print("max |rho - rho_point_mass| over two orbits, km:", {k: f"{v:.3e}" for k, v in d.items()})
    assert d["field"] > 1.0 and d["sunmoon"] > 1e-3
    assert d["srp"] > 1e-6
    same = dataclasses.replace(base, follower_props=base.leader_props,
                               forces=tuple(sorted({**dict(base.forces), "srp": True}.items())))
    rho_same = run_batch([same])[0]["rho_truth_km"]
    d_same = np.linalg.norm(rho_same - runs["pm"], axis=1).max()
    print(f"SRP on identical craft: {d_same:.3e} km")
    assert d_same < 0.1 * d["srp"], (d_same, d["srp"])


@pytest.mark.parametrize("truth_table,extra,message", [
    ('backend = "orekit"', "", 'truth.backend: unknown backend \'orekit\'; use one of encke, satkit, gmat'),
    ('backend = "satkit"', "", "truth.epoch_utc: missing"),
    ('backend = "satkit"\nepoch_utc = "yesterday"', "", "'yesterday' is not an ISO 8601 UTC time"),
    ('backend = "satkit"\nepoch_utc = "2700-01-01T00:00:00Z"', "", "outside the satkit ephemeris's span (1550-2650)"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\ngravity_model = "EGM2009"', "",
     "unknown gravity model 'EGM2009' for the satkit backend; use one of EGM2008"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\ngravity_degree = 71', "",
     "truth.gravity_degree: expected a whole number 0 to 70"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\ngravity_degree = 4\ngravity_order = 6', "",
     "truth.gravity_order: order 6 exceeds degree 4"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\nsun = "yes"', "", "truth.sun: expected true or false"),
    ('backend = "satkit"\nepoch_utc = "2060-03-20T00:00:00Z"\ndrag = true', "",
     "truth.drag: the epoch 2060-03-20T00:00:00Z is outside the space-weather table"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"', "[leader]\nmass_kg = -3.0\n",
     "leader.mass_kg: must be > 0"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"', "[follower]\nmass = 3.0\n",
     "follower.mass: unknown key; remove it (did you mean `mass_kg`?)"),
    ('perturbations = ["j2"]', "[leader]\nmass_kg = 12.0\n", "leader: spacecraft properties are used by the satkit"),
    ('epoch_utc = "2026-03-20T00:00:00Z"', "", "truth.epoch_utc: is a setting of the satkit backend"),
    ('backend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"', "[control]\nkp_s2 = 1.0\nkd_s = 1.0\n",
     "control: the satkit backend flies the PD loop in `vtxo-validate analyze environment` only"),
])
def test_bad_truth_keys_exit_2(tmp_path, capsys, truth_table, extra, message):
    text = ENV.format(forces="", orbits=1).replace(
        '[truth]\nbackend = "satkit"\nepoch_utc = "2026-03-20T00:00:00Z"\n', extra + "[truth]\n" + truth_table + "\n")
    d = write_cases(tmp_path / "c", env=text)
    capsys.readouterr()
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "env.toml" in err, err


def test_satkit_backend_refuses_a_user_mu(tmp_path, capsys):
    text = ENV.format(forces="", orbits=1).replace("sample_step_s = 120.0",
                                                   "sample_step_s = 120.0\nmu_km3_s2 = 398600.4418")
    d = write_cases(tmp_path / "c", env=text)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "run.mu_km3_s2: the satkit backend uses its gravity model's GM" in capsys.readouterr().err


def test_case_json_records_the_backend_and_its_forces(tmp_path):
    cases = _cases(tmp_path, "gravity_degree = 4\nsun = true", orbits=1)
    r = vv.run(cases, out=tmp_path / "o", jobs=1, figures=False)
    import json
    cj = json.loads((tmp_path / "o" / "cases" / "env-heo" / "case.json").read_text())
    assert cj["truth"]["backend"] == "satkit" and cj["truth"]["forces"]["gravity_degree"] == 4
    assert cj["truth"]["follower"]["mass_kg"] == 180.0 and cj["truth"]["mu_km3_s2"] == 398600.4415
    assert cj["truth"]["version"].startswith("satkit 0.") and any("DE440" in f for f in cj["truth"]["data_files"])
    assert "satkit" in r.manifest["libraries"]


def test_satkit_cases_are_bit_identical_across_executors(tmp_path):
    """The real-environment truth runs in pool workers as in this process
    (each worker sets satkit offline on its own) and gives the same bytes."""
    a = _cases(tmp_path, "gravity_degree = 4\nsun = true\nsrp = true", orbits=1, name="a")
    b = [dataclasses.replace(a[0], case_id="env-heo2", separation_km=(0.3, 0.2, -0.1),
                             follower_state0_km_kms=tuple(np.array(a[0].leader_state0_km_kms)
                                                          + np.array([0.3, 0.2, -0.1, 0, 0, 0])))]
    one = vv.run(a + b, out=tmp_path / "one", jobs=1, figures=False)
    two = vv.run(a + b, out=tmp_path / "two", jobs=2, batch_size=1, figures=False)
    assert untimed(tmp_path / "one" / "summary.csv") == untimed(tmp_path / "two" / "summary.csv")
    for i in one.case_ids:
        assert one.timeseries(i).equals(two.timeseries(i))


def test_threads_change_no_bit(tmp_path):
    """The spacecraft propagate side by side in threads (satkit releases the
    GIL); each propagation is its own, so the bytes equal one thread's."""
    (c,) = _cases(tmp_path, "gravity_degree = 4\nsun = true\nmoon = true\nsrp = true\ndrag = true", orbits=1)
    from vtxo_validate.cases.schema import padded_grids
    from vtxo_validate.pipeline.engine import environment_args
    t, n = padded_grids([c, c])
    args = (np.array([c.leader_state0_km_kms] * 2), np.array([c.follower_state0_km_kms] * 2), t, n,
            *environment_args([c, c]))
    one = satkit_backend.propagate(*args, threads=1)
    four = satkit_backend.propagate(*args, threads=4)
    assert np.array_equal(one[0], four[0], equal_nan=True) and np.array_equal(one[1], four[1], equal_nan=True)

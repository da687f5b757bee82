"""The J2 models wherever a case is valid: Kepler's equation solved from a
start radians away (the follower's anomaly after a drift), the
osculating-to-mean iteration on retrograde orbits up to the models'
documented limit, and the models' case-dependent refusals made at load
(one line per case, naming the file) or, in a dispersed family, as rejected
draws."""

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.orbital import brouwer


@pytest.mark.parametrize("e", [0.0, 0.3, 0.7235, 0.9, 0.99, 0.999])
def test_kepler_converges_from_any_start(e):
    """Starts up to 3.1 rad off each root, on 2,000 mean anomalies: every
    solve meets Kepler's equation to 4e-15 rad (a few ulps of 2 pi) and
    stays on its start's branch. Plain Newton from such starts cycled at
    high eccentricity ("Newton did not converge in 60 steps")."""
    rng = np.random.default_rng(4)
    M = rng.uniform(-40.0, 40.0, 2000)
    E_true = brouwer.eccentric_anomaly(M, e, start=M)
    start = E_true + rng.uniform(-3.1, 3.1, M.size)
    E = brouwer.eccentric_anomaly(M, e, start=start)
    res = brouwer.wrap(E - e * np.sin(E) - M)
    assert np.max(np.abs(res)) < 4e-15 * (1 + np.abs(M)).max() / 10
    # The same root, on the turn of its start (M is moved by whole turns to the start's branch).
    assert np.max(np.abs(brouwer.wrap(E - E_true))) < 1e-12 / max(1e-3, 1 - e)
    assert np.max(np.abs(E - start)) <= np.pi + 2 * e + 1e-12   # |dM| <= pi, and e|sin E - sin E0| <= 2e


GTO_J2 = """family = "gto-j2"
description = "the paper's GTO under J2, far offsets along x"
[formation]
separation_km = [-50.0, 0.0, 0.0]
[run]
orbits = 4
sample_step_s = 300.0
[truth]
perturbations = ["j2"]
[gate]
max_error_percent = 100.0
[model]
names = ["koenig-j2", "gim-alfriend"]
[sweep]
"formation.separation_km" = [[-50.0, 0.0, 0.0], [90.0, 0.0, 0.0], [100.0, 0.0, 0.0]]
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""


def test_koenig_j2_flies_the_gto_at_tens_of_km(tmp_path, capsys):
    """-50, +90 and +100 km along x on the paper's GTO under J2: koenig-j2
    raised "Newton did not converge" (the follower's Kepler solve started
    from the leader's anomaly), so tools/j2_verdict.py crashed. Now both
    J2 models run to the end (the craft drift 40,000-51,000 km apart over
    four orbits, far past any linearization: koenig-j2 reads 41-117 %,
    gim-alfriend 290-496 %, measured)."""
    d = tmp_path / "c"
    d.mkdir()
    (d / "gto.toml").write_text(GTO_J2.replace("max_error_percent = 100.0", "max_error_percent = 1000.0"))
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-figures", "--no-progress"]) == 0
    s = vv.open_run(tmp_path / "o").summary
    assert len(s) == 6 and np.all(np.isfinite(s["max_error_percent"]))


def test_the_deputys_position_does_not_depend_on_its_kepler_start():
    """brouwer.osc_position from another craft's anomaly (radians off, as
    the follower's after a drift) equals the one solved from its own mean
    anomaly, to 1e-9 km on a GTO-sized orbit."""
    rng = np.random.default_rng(8)
    a, e = 24471.0, 0.7235
    varpi = rng.uniform(0, 2 * np.pi, 500)
    el = np.stack([np.full(500, a), rng.uniform(-30, 30, 500), e * np.cos(varpi), e * np.sin(varpi),
                   rng.uniform(-0.3, 0.3, 500), rng.uniform(-0.3, 0.3, 500)], axis=-1)
    M = el[:, 1] - varpi
    far = brouwer.eccentric_anomaly(M, e) + rng.uniform(-3.0, 3.0, 500)
    own = brouwer.osc_position(el, False)
    assert np.max(np.abs(brouwer.osc_position(el, False, E=far) - own)) < 1e-9


RETRO = """family = "retro"
description = "retrograde LEO under J2"
[formation]
separation_km = [0.05, 0.06, 0.07]
[run]
orbits = 2
sample_step_s = 60.0
[truth]
perturbations = ["j2"]
[gate]
max_error_percent = 0.5
[model]
names = ["koenig-j2", "gim-alfriend"]
[sweep]
"orbit.inc_deg" = [170.75, 172.0, 174.5, 175.9]
[[orbit]]
name = "leo"
sma_km = 7000.0
ecc = 0.01
inc_deg = 0.0
raan_deg = 17.0
aop_deg = 23.0
ta_deg = 29.0
"""


def test_retrograde_orbits_up_to_176_deg_run_and_hold(tmp_path):
    """170.75 to 176 deg stopped the run ("the osculating-to-mean iteration
    did not converge"): its absolute 1e-13 on ix, iy of 10-25 was below
    their round-off. Now each model holds to 0.5 % of 110 m over two orbits
    against the encke truth with J2 (measured 0.08-0.12 %; the paper's
    model reads 3.1 % there)."""
    d = tmp_path / "c"
    d.mkdir()
    (d / "r.toml").write_text(RETRO)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-figures", "--no-progress"]) == 0
    assert len(vv.open_run(tmp_path / "o").summary) == 8


def test_the_mean_elements_round_trip_near_the_retrograde_equator():
    """mean_to_osc(osc_to_mean(el)) returns el to 1e-12 of each element's
    size at 150 to 175.9 deg."""
    from vtxo_validate.orbital.kepler import elements_to_state
    mu = np.array([398600.4418])
    for inc in (150.0, 170.75, 174.5, 175.9):
        x = elements_to_state(7000.0, 0.01, np.radians(inc), 0.3, 0.4, 0.5, mu[0])
        el = brouwer.to_equinoctial(x[None, :3], x[None, 3:], mu)
        back = brouwer.mean_to_osc(brouwer.osc_to_mean(el, mu, False), mu, False)
        d = back - el
        d[..., 1] = brouwer.wrap(d[..., 1])
        assert np.all(np.abs(d) <= 1e-12 * np.maximum(1.0, np.abs(el))), (inc, d)


def test_refusals_are_made_at_load_one_line_per_case(tmp_path, capsys):
    """Past 176 deg, and the critical inclination with long_period: the
    refusal came from inside propagate, after the truth had run (a
    traceback, "fix the model", no file). Now `cases` and `run` refuse at
    load, one line per case naming the file, the model and the case."""
    d = tmp_path / "c"
    d.mkdir()
    (d / "r.toml").write_text(RETRO.replace("[170.75, 172.0, 174.5, 175.9]", "[63.0, 177.0, 178.0]")
                              .replace('names = ["koenig-j2", "gim-alfriend"]',
                                       'names = ["koenig-j2", "gim-alfriend"]\n[model.gim-alfriend]\n'
                                       'long_period = true'))
    for cmd in (["cases", "--cases", str(d)], ["run", "--cases", str(d), "--out", str(tmp_path / "o")]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        lines = [x for x in err.splitlines() if "r.toml: model." in x]
        assert len(lines) == 5, err                   # 177 and 178 for both models; 63 for gim-alfriend's long_period
        assert "model.gim-alfriend: model gim-alfriend: case retro-leo-inc_deg63@gim-alfriend is within 1.3 deg of " \
            "the critical inclination" in err
        assert "case retro-leo-inc_deg177@koenig-j2: the leader is inclined more than 176 deg" in err
        assert "fix the model" not in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_draw_a_model_refuses_is_rejected_and_counted(tmp_path, capsys):
    """In a dispersed family one refused draw stopped the whole campaign,
    and a rerun stopped at the same draw; then it was rejected for every
    model. Now (issue 31, item 2) it is counted against the model that
    refuses it, and leaves that model's statistics only."""
    text = RETRO.replace('[sweep]\n"orbit.inc_deg" = [170.75, 172.0, 174.5, 175.9]\n',
                         '[dispersion]\nsamples = 40\nseed = 2\n[dispersion.keys]\n'
                         '"orbit.inc_deg" = { uniform = [172.0, 179.0] }\n')
    d = tmp_path / "c"
    d.mkdir()
    (d / "r.toml").write_text(text)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only", "--no-progress"]) == 0
    err = capsys.readouterr().err
    man = vv.open_run(tmp_path / "o").manifest
    f = man["families"]["retro"]
    # U(172, 179): draws past 176 deg (3/7 of them, about 17 of 40) are refused by each of the two models.
    k = {m: r["count"] for m, r in f["refused"].items()}
    assert f["draws"] == 40 and f["rejected"] == 0 and set(k) == {"koenig-j2", "gim-alfriend"}, f
    assert 8 <= k["koenig-j2"] == k["gim-alfriend"] <= 26
    for m in k:
        assert f"retro@{m}: {k[m]} of 40 draws refused by model {m}" in err, err
        assert "inclined more than 176 deg" in str(f["refused"][m]["first"])
    assert len(vv.open_run(tmp_path / "o").summary) == 2 * (40 - k["koenig-j2"])


def test_a_draw_refused_by_a_model_given_with_dash_dash_model_is_rejected(tmp_path, capsys):
    text = RETRO.replace('[sweep]\n"orbit.inc_deg" = [170.75, 172.0, 174.5, 175.9]\n',
                         '[dispersion]\nsamples = 20\nseed = 2\n[dispersion.keys]\n'
                         '"orbit.inc_deg" = { uniform = [172.0, 179.0] }\n').replace(
                             'names = ["koenig-j2", "gim-alfriend"]', 'names = ["calhoun-shah"]')
    d = tmp_path / "c"
    d.mkdir()
    (d / "r.toml").write_text(text.replace("max_error_percent = 0.5", "max_error_percent = 50"))
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only", "--no-progress",
                 "--model", "koenig-j2"]) == 0
    f = vv.open_run(tmp_path / "o").manifest["families"]["retro"]["refused"]["koenig-j2"]
    assert 3 <= f["count"] <= 15 and "inclined more than 176 deg" in str(f["first"])

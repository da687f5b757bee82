"""The PD loop closed on the satkit truth (``analyze environment``): held at
1 Hz, it must fly the continuous loop's Delta-V where both truths carry the
same forces, converge as its hold shortens, and carry each spacecraft's own
radiation pressure into the thrust exactly as physics says."""

import json

import numpy as np
import pytest

from truth import satkit_backend
from vtxo_validate.cases.registry import load_registry
from vtxo_validate.cli import main
from vtxo_validate.deltav import analysis as an

pytestmark = pytest.mark.skipif(not satkit_backend.available(), reason="satkit not installed")

FAMILY = """\
family = "loop"
description = "an eccentric inclined orbit on the satkit truth, for the closed loop"
[analysis]
focal_m = 700.0
window_h = 0.2
apogee = 1
sample_step_s = 10.0
search_h = 0.5
[control]
kp_s2 = 1.0
kd_s = 1.0
[truth]
backend = "satkit"
epoch_utc = "{epoch}"
gravity_degree = 8
sun = true
moon = true
srp = true
drag = true
[run]
orbits = 2
sample_step_s = 60.0
[[orbit]]
name = "{name}"
perigee_radius_km = {rp}
apogee_radius_km = {ra}
inc_deg = {inc}
raan_deg = {raan}
aop_deg = {aop}
ta_deg = {ta}
"""
#: The paper's analysis orbit and an eccentric, inclined one whose every angle is nonzero.
ORBITS = {"gto": dict(rp=6778.0, ra=42164.0, inc=0.0, raan=0.0, aop=0.0, ta=0.0),
          "heo": dict(rp=7100.0, ra=30000.0, inc=28.5, raan=40.0, aop=70.0, ta=20.0)}
POINT_MASS = dict(gravity_model="EGM2008", gravity_degree=0, gravity_order=0, sun=False, moon=False, srp=False,
                  drag=False)
#: satkit's solar radiation pressure at 1 AU, N/m^2 (its force model's constant).
P_SUN_1AU = 4.56e-6
AU_M = 1.495978707e11


def _case(tmp_path, orbit="heo", epoch="2026-03-20T00:00:00Z"):
    d = tmp_path / f"c-{orbit}-{epoch[:10]}"
    d.mkdir()
    (d / "loop.toml").write_text(FAMILY.format(epoch=epoch, name=orbit, **ORBITS[orbit]))
    (c,) = load_registry(d, analysis=True)
    return d, c


def _window(s):
    H = s.window_h * 3600.0
    ta = s.apogee_time()
    return ta - H / 2, ta + H / 2


@pytest.mark.parametrize("orbit,axis", [("gto", "normal"), ("heo", "33,21")])
def test_held_loop_on_point_mass_satkit_flies_the_continuous_loops_delta_v(tmp_path, orbit, axis):
    """Point-mass Earth on both truths. The encke truth flies the continuous
    law, satkit the law held over 1 s arcs: the settled thrust cancels the
    slowly varying gravity gradient either way, so the two Delta-Vs agree to
    the hold's error. Measured: 1.1e-7 of it on the paper's orbit, 1.4e-7 on
    the eccentric inclined one (4e-7 on the paper's over a 1 h window). The
    tolerance, 1e-5, is the hold's effect bound (arc x |du/dt| / |u|, at most
    ~1e-4 per arc at perigee, far less at apogee) with margin, and 1e4
    times above the two GMs' difference (both use satkit's here)."""
    _, c = _case(tmp_path, orbit)
    s = an.Setup.from_case(c)
    _, ax = an.resolve_axis(s, axis)
    assert np.all(np.abs(ax) > 0.05) or orbit == "gto"
    R = an.r_ref_km(ax, s.focal_m)[None]
    lo, hi = _window(s)
    held = an.environment_window_dv(s, c.epoch_utc, POINT_MASS, dict(c.leader_props), dict(c.follower_props),
                                    R, lo, hi)
    cont = an.truth_window_dv(s, R, lo, hi)
    lin = an.linear_window_dv(s, R, lo, hi)
    print(f"\n{orbit} {axis}: held {held['dv_km_s'][0] * 1e6:.6f}, continuous {cont[0] * 1e6:.6f}, linear "
          f"{lin[0] * 1e6:.6f} mm/s; held/continuous - 1 = {held['dv_km_s'][0] / cont[0] - 1:.1e}")
    assert held["arc_s"] == pytest.approx(1.0)
    assert held["dv_km_s"][0] == pytest.approx(cont[0], rel=1e-5)
    assert held["dv_km_s"][0] == pytest.approx(lin[0], rel=1e-3)  # the model: 1e-3 at 700 m is its own error


@pytest.mark.slow
def test_held_loop_converges_as_the_hold_shortens(tmp_path):
    """Halving the hold moves the Delta-V by the hold's error: measured 8.5e-7
    of itself from 1 s to 0.5 s on the eccentric inclined orbit with every
    force (2.6e-7 on the paper's, 1 h window).
    Tolerance 1e-5, as above."""
    _, c = _case(tmp_path, "heo")
    s = an.Setup.from_case(c)
    R = an.r_ref_km(an.named_axes(s.leader0, s.mu)["diagonal"], s.focal_m)[None]
    lo, hi = _window(s)
    args = (s, c.epoch_utc, dict(c.forces), dict(c.leader_props), dict(c.follower_props), R, lo, hi)
    one, half = (an.environment_window_dv(*args, control_step_s=h)["dv_km_s"][0] for h in (1.0, 0.5))
    print(f"\nheo diagonal, every force: 1 s {one * 1e6:.6f}, 0.5 s {half * 1e6:.6f} mm/s ({one / half - 1:.1e})")
    assert one == pytest.approx(half, rel=1e-5)


def test_differential_radiation_pressure_reaches_the_thrust(tmp_path):
    """At the June solstice the apogee is sunlit. Switching SRP on changes the
    window's mean thrust by the differential pressure the loop must cancel:
    u = -(a_F - a_L) = (c_F - c_L) P (AU/d)^2 s_hat, c = Cr A / m and s_hat
    the unit vector to the Sun. The lens craft (Cr 1.5, SRP 0.1 m^2, 12 kg) and
    the detector craft (Cr 1.3, 1.5 m^2, 180 kg) differ by 1.67e-3 m^2/kg:
    7.4e-9 m/s^2. Measured: 2.1e-4 of it. Tolerance 0.5 %: SRP also moves
    the leader's orbit, which shifts the gravity gradient by up to ~1e-11
    m/s^2 (0.15 %; the Sun and Moon step moves it by 8e-11 over 1.5 orbits),
    and the Sun direction turns 0.01 deg in the window."""
    _, c = _case(tmp_path, "gto", epoch="2026-06-21T00:00:00Z")
    s = an.Setup.from_case(c)
    R = an.r_ref_km(an.named_axes(s.leader0, s.mu)["normal"], s.focal_m)[None]
    lo, hi = _window(s)
    steps = dict(an.environment_steps(dict(c.forces)))
    lp, fp = dict(c.leader_props), dict(c.follower_props)
    off, on = (an.environment_window_dv(s, c.epoch_utc, steps[k], lp, fp, R, lo, hi)
               for k in ("+ Sun and Moon", "+ SRP"))
    assert on["sunlit_fraction"] == 1.0
    sk = satkit_backend._setup()
    sun = np.asarray(sk.sun.pos_gcrf(sk.time.from_string(c.epoch_utc) + sk.duration(seconds=0.5 * (lo + hi))))
    dc = fp["cr"] * fp["srp_area_m2"] / fp["mass_kg"] - lp["cr"] * lp["srp_area_m2"] / lp["mass_kg"]
    expect = dc * P_SUN_1AU * (AU_M / np.linalg.norm(sun)) ** 2 * sun / np.linalg.norm(sun)
    got = (on["mean_u_km_s2"][0] - off["mean_u_km_s2"][0]) * 1e3
    print(f"\nSRP step: mean thrust change {got} m/s^2, expected {expect} "
          f"({np.linalg.norm(got - expect) / np.linalg.norm(expect):.1e} of it)")
    assert np.linalg.norm(got - expect) <= 0.005 * np.linalg.norm(expect)


@pytest.mark.slow
def test_analyze_environment_writes_its_table(tmp_path, capsys):
    d, _ = _case(tmp_path, "heo")
    out = tmp_path / "out"
    assert main(["analyze", "environment", "--cases", str(d), "--family", "loop", "--window-h", "0.05",
                 "--out", str(out)]) == 0
    rows = json.loads((out / "environment.json").read_text())["rows"]
    assert [r["step"] for r in rows] == ["none: linear model", "none: encke truth", "point mass", "+ J2",
                                         "8x8 EGM2008", "+ Sun and Moon", "+ SRP", "+ drag"]
    assert all(r["dv_per_hour_mm_s"] > 0 for r in rows)
    assert rows[2]["dv_per_hour_mm_s"] == pytest.approx(rows[1]["dv_per_hour_mm_s"], rel=1e-5)
    assert (out / "environment.csv").read_text().count("\n") == 9 and (out / "environment.png").stat().st_size
    assert "Delta-V per hour" in capsys.readouterr().out


@pytest.mark.parametrize("extra,message", [
    (["--family", "analysis-gto"], "closes the loop on the satkit truth"),
    (["--epoch", "soon"], "--epoch: 'soon' is not an ISO 8601 UTC time"),
    (["--epoch", "2700-01-01T00:00:00Z"], "--epoch: 2700-01-01T00:00:00Z is outside the satkit ephemeris"),
    (["--control-step-s", "5"], "--control-step-s 5: give 0.01 s to 2 s"),
    (["--control-step-s", "nan"], "--control-step-s nan"),
    (["--window-h", "1000"], "outside the run"),
])
def test_analyze_environment_bad_input_exits_2(tmp_path, capsys, extra, message):
    assert main(["analyze", "environment", "--out", str(tmp_path / "o")] + extra) == 2
    err = capsys.readouterr().err
    assert message in err, err

"""The Delta-V analyses: the controlled linear model against independent
oracles (SciPy's Radau on eqs. 1-4, the truth's closed loop), the
reconfiguration manoeuvre on truth, and the subcommands' outputs."""

import csv
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import truth
from vtxo_validate.cases.registry import load_registry
from vtxo_validate.cli import main
from vtxo_validate.deltav import analysis as an
from vtxo_validate.orbital.kepler import kepler_states
from vtxo_validate.orbital.linear import gravity_gradient, propagate_linear

from .conftest import MU, ORBITS, leader_state


@pytest.fixture(scope="module")
def paper():
    return an.Setup.from_case([c for c in load_registry(analysis=True) if c.family == "analysis-gto"][0])


def _skewed():
    """An inclined eccentric orbit, every angle nonzero, Kp and Kd not diagonal."""
    l0 = leader_state(*ORBITS["skewed-gto"])
    kp = np.array([[1.0, 0.1, 0.0], [0.1, 0.8, 0.05], [0.0, 0.05, 1.2]])
    kd = np.array([[1.1, 0.0, 0.1], [0.0, 0.9, 0.0], [0.1, 0.0, 1.0]])
    P = 2 * np.pi * np.sqrt(24471.0 ** 3 / MU)
    return an.Setup(case_id="skewed", leader0=l0, mu=MU, period_s=P, orbits=1.0, kp=kp, kd=kd,
                    focal_m=600.0, window_h=1.0, sample_step_s=30.0, apogee=1, search_h=1.0)


@pytest.mark.slow
def test_controlled_model_matches_scipy_radau():
    """The Radau IIA integrator (with its graded start) against SciPy's
    adaptive Radau at rtol 1e-10 on the same eqs. 1-4, one orbit of a skewed
    GTO with non-diagonal gains. |u| agrees within 1e-5 of itself: our
    integrator's error is ~1e-7 of u at 480 steps per orbit (measured), and
    the start-up transient is resolved (the first minute is included)."""
    s = _skewed()
    R = np.array([0.3, -0.4, 0.35])
    t = np.concatenate([np.arange(0.0, 60.0, 0.5), np.arange(60.0, s.period_s, 120.0)])
    d = propagate_linear(s.leader0[None], R[None], np.zeros((1, 6)), t[None], MU,
                         kp=s.kp[None], kd=s.kd[None])[0]
    u = -(d[:, 3:] @ s.kd.T + d[:, :3] @ s.kp.T)

    # Independent of the model's code: the leader from the truth package's
    # eccentric-anomaly Kepler solver (not the model's universal variables)
    # and the gravity gradient of eq. 2 written out here.
    def rhs(tt, x):
        r = truth.kepler_propagate(s.leader0[None], np.array([[tt]]), MU)[0, 0, :3]
        rn = np.linalg.norm(r)
        G = -MU / rn ** 3 * (np.eye(3) - 3.0 * np.outer(r, r) / rn ** 2)
        return np.concatenate([x[3:], G @ (x[:3] + R) - s.kd @ x[3:] - s.kp @ x[:3]])

    ref = solve_ivp(rhs, (0.0, t[-1]), np.zeros(6), method="Radau", t_eval=t, rtol=1e-10, atol=1e-17)
    u_ref = -(ref.y[3:].T @ s.kd.T + ref.y[:3].T @ s.kp.T)
    n = np.linalg.norm(u_ref, axis=1)
    rel = np.linalg.norm(u - u_ref, axis=1)[1:] / n[1:]
    assert rel.max() < 1e-5, f"max relative |u| error {rel.max():.2e}"


def test_acceleration_matrix_is_the_response_for_any_axis(paper):
    """Linearity in R_ref: U(t) R equals a direct run with that R (round-off)."""
    t = paper.grid()[::20]
    U = an.acceleration_matrix(paper, t)
    R = an.r_ref_km(an.radec_axis(37.0, -22.0), 750.0)
    d = propagate_linear(paper.leader0[None], R[None], np.zeros((1, 6)), t[None], MU,
                         kp=paper.kp[None], kd=paper.kd[None])[0]
    u = -(d[:, 3:] + d[:, :3])
    # Same arithmetic up to the order of the sums: round-off, 1e-12 of |u|.
    assert np.abs(U @ R - u).max() < 1e-12 * np.abs(u).max()


def test_quasi_static_cross_check(paper):
    """With Kp = Kd = I the loop holds delta ~ Gamma R / Kp, so |u| is
    |Gamma_GG R_ref| to ~|Gamma|/Kp ~ 1e-6 after the start-up (a cross-check,
    not the answer)."""
    t = paper.grid()
    t = t[t > 120.0]
    U = an.acceleration_matrix(paper, np.concatenate([[0.0], t]))[1:]
    R = an.r_ref_km([0.0, 0.6, 0.8], 1000.0)
    G = gravity_gradient(kepler_states(paper.leader0[None], t[None], MU)[0, :, :3], MU)
    qs = np.linalg.norm(G @ R, axis=1)
    assert np.max(np.abs(np.linalg.norm(U @ R, axis=1) / qs - 1)) < 1e-5


@pytest.mark.parametrize("focal_m", [100.0, 1000.0])
def test_delta_v_on_truth_matches_the_linear_model(paper, focal_m):
    """Issue: within 1 % over a one-hour window at apogee. Measured (normal,
    apse, a skew axis): 5e-9, 3.6e-6, 1.1e-6 at 100 m; 1.3e-9, 3.6e-5,
    1.1e-5 at 1 km. The difference is the gravity nonlinearity the linear
    model leaves out: first order in rho/r (2.4e-5 at 1 km from 42,000 km)
    for axes with a radial component, second order for the orbit normal.
    The bound 1e-4 holds it with room to spare."""
    ta = paper.apogee_time()
    R = np.array([an.r_ref_km(a, focal_m) for a in
                  ([0, 0, 1.0], [1.0, 0, 0], an.radec_axis(50.0, 35.0))])
    lin = an.linear_window_dv(paper, R, ta - 1800.0, ta + 1800.0)
    tru = an.truth_window_dv(paper, R, ta - 1800.0, ta + 1800.0)
    rel = np.abs(tru - lin) / lin
    # The measured difference, shown by `pytest -rP` (and in a failure).
    print(f"focal {focal_m:g} m: linear Delta-V {lin * 1e6} mm/s, truth vs linear {rel}")
    assert rel.max() < 1e-4, f"truth vs linear Delta-V: {rel} (linear {lin * 1e6} mm/s)"


def test_stm_inverse_and_composition(paper):
    P = an.stm(paper.leader0, MU, [3000.0, 20000.0])
    # Entries of Phi reach 1e4 (km per km/s and back), so the product's
    # round-off is ~1e-12; 1e-8 leaves room and still catches a wrong sign.
    assert np.abs(an.stm_inverse(P) @ P - np.eye(6)).max() < 1e-8
    # Phi(t2, t1) from two Phis from 0 equals a tangent started at t1.
    x1 = kepler_states(paper.leader0[None], np.array([[3000.0]]), MU)[0, 0]
    P21 = an.stm(x1, MU, [17000.0])[0]
    ref = P[1] @ an.stm_inverse(P[0])
    # The tangent from t1 starts from kepler_states' x1 (1e-12 relative), so
    # the two agree to round-off grown over 17,000 s; 1e-9 of the entries.
    assert np.abs(P21 - ref).max() < 1e-9 * np.abs(ref).max()


def test_reconfiguration_hits_the_formation_on_truth(paper):
    """The two-impulse plan from the linear model's STM, flown on the truth:
    the miss at the next window grows as the square of the focal length
    (it is the gravity nonlinearity); at 1 km it is a few cm, under 0.1 % of
    the focal length."""
    out = {}
    for f in (100.0, 1000.0):
        s = an.Setup(**{**paper.__dict__, "focal_m": f})
        out[f] = an.lifetime(s, 100.0)["reconfiguration"]
    print("truth arrival miss (m):", {f: out[f]["truth_arrival_miss_m"] for f in out})
    assert out[1000.0]["truth_arrival_miss_m"] < 1e-3 * 1000.0
    ratio = out[1000.0]["truth_arrival_miss_m"] / out[100.0]["truth_arrival_miss_m"]
    assert 80 < ratio < 120, ratio
    # The impulses scale linearly with the focal length (the STM is linear).
    assert out[1000.0]["dv1_mm_s"] == pytest.approx(10 * out[100.0]["dv1_mm_s"], rel=1e-9)


def test_named_axes_are_perifocal():
    l0 = leader_state(*ORBITS["skewed-gto"])
    ax = an.named_axes(l0, MU)
    P, Q, W = ax["apse"], ax["inplane"], ax["normal"]
    # Unit vectors from cross products and normalizations: a few ulps.
    assert np.allclose(np.array([P, Q, W]) @ np.array([P, Q, W]).T, np.eye(3), atol=1e-14)
    h = np.cross(l0[:3], l0[3:])
    assert np.allclose(W, h / np.linalg.norm(h), atol=1e-14)
    assert np.allclose(ax["diagonal"], (P + Q + W) / np.sqrt(3), atol=1e-14)


def _csv(path):
    with open(path, newline="") as fh:
        r = list(csv.DictReader(fh))
    return r[0].keys() if r else [], r


@pytest.mark.slow
def test_subcommands_write_their_columns(tmp_path, capsys):
    out = tmp_path / "a"
    assert main(["analyze", "accel", "--out", str(out)]) == 0
    cols, rows = _csv(out / "accel.csv")
    assert list(cols) == ["t_s"] + [f"accel_{n}_m_s2" for n in an.AXIS_NAMES]
    assert (out / "accel-orbits.png").is_file() and (out / "accel-apogee.png").is_file()

    assert main(["analyze", "pointing", "--out", str(out), "--step-deg", "30", "--window-h", "1"]) == 0
    cols, rows = _csv(out / "pointing.csv")
    assert list(cols) == ["ra_deg", "dec_deg", "dv_mm_s", "dv_per_hour_mm_s", "best_center_offset_s",
                          "best_dv_per_hour_mm_s"]
    assert len(rows) == 12 * 7
    d = {(float(r["ra_deg"]), float(r["dec_deg"])): float(r["dv_mm_s"]) for r in rows}
    for (ra, dec), v in d.items():  # antipodal axes cost the same (|u| is odd in R_ref)
        assert v == pytest.approx(d[((ra + 180.0) % 360.0, -dec)], rel=1e-9)
    assert min(d, key=d.get)[1] in (-90.0, 90.0)  # the orbit normal of the equatorial GTO
    for r in rows:
        assert float(r["best_dv_per_hour_mm_s"]) <= float(r["dv_per_hour_mm_s"]) * (1 + 1e-12)

    assert main(["analyze", "window", "--out", str(out), "--windows-h", "1,2,4"]) == 0
    cols, rows = _csv(out / "window.csv")
    assert list(cols) == ["axis", "window_h", "dv_per_hour_mm_s"] and len(rows) == 3 * len(an.AXIS_NAMES)

    assert main(["analyze", "focal", "--out", str(out), "--focal-m", "100,500,1000"]) == 0
    cols, rows = _csv(out / "focal.csv")
    assert list(cols)[:2] == ["focal_m", "dv_per_hour_mm_s"]
    fit = json.loads((out / "focal-fit.json").read_text())
    assert fit["max_relative_residual"] < 1e-10  # the linear model is linear in R_ref
    assert fit["truth_vs_linear_max_relative"] < 1e-4

    assert main(["analyze", "lifetime", "--out", str(out), "--budget-m-s", "100"]) == 0
    res = json.loads((out / "lifetime.json").read_text())
    for k in ("keeping_dv_per_window_mm_s", "reconfiguration_dv_per_orbit_mm_s",
              "hours_without_reconfiguration", "hours_with_reconfiguration"):
        assert res[k] > 0
    assert res["hours_with_reconfiguration"] < res["hours_without_reconfiguration"]
    assert res["hours_without_reconfiguration"] == pytest.approx(
        100e3 / res["keeping_dv_per_hour_mm_s"], rel=1e-12)
    cols, rows = _csv(out / "lifetime.csv")
    assert "hours_with_reconfiguration" in cols and (out / "lifetime.png").is_file()


@pytest.mark.parametrize("argv,message", [
    (["analyze", "accel", "--family", "nope"], "no analysis family 'nope'"),
    (["analyze", "accel", "--focal-m", "-5"], "--focal-m must be a positive number"),
    (["analyze", "pointing", "--window-h", "30"], "falls outside the run"),
    (["analyze", "pointing", "--step-deg", "0"], "--step-deg must be in (0, 90]"),
])
def test_analyze_bad_input_exits_2(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


CONTROLLED_CASE = """\
family = "ctl"
description = "a controlled validation case: PD loop on both sides"
[formation]
separation_km = [0.3, -0.2, 0.4]
relative_velocity_km_s = [1e-5, -2e-5, 5e-6]
[control]
kp_s2 = [1.0, 0.8, 1.2]
kd_s = 1.0
[run]
orbits = 0.25
sample_step_s = 60.0
[gate]
max_error_percent = 1e-4
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 20.0
raan_deg = 30.0
aop_deg = 40.0
ta_deg = 170.0
"""


def test_controlled_validation_case_closes_the_loop_on_both_sides(tmp_path):
    """`run` on a case with [control]: truth flies the same PD law, so the
    model error is the linearization's alone. With the loop holding the
    error at ~1e-6 of R_ref it is far below 1e-4 % (measured 3e-8 %); an
    uncontrolled truth would be hundreds of percent off."""
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "ctl.toml").write_text(CONTROLLED_CASE)
    assert main(["run", "--cases", str(tmp_path / "c"), "--out", str(tmp_path / "o"), "--no-figures",
                 "--jobs", "1", "--no-progress"]) == 0
    _, rows = _csv(tmp_path / "o" / "summary.csv")
    assert float(rows[0]["max_error_percent"]) < 1e-4


@pytest.mark.slow
def test_custom_axes_by_right_ascension_and_declination(tmp_path, capsys, paper):
    """--axis RA,DEC: the column is named after it, and its |u| is the
    response to R_ref = -focal * axis (here the orbit normal written as
    RA/Dec must equal the named axis exactly)."""
    out = tmp_path / "x"
    assert main(["analyze", "accel", "--axis", "normal", "--axis", "0,90", "--axis", "83.63,-22.01",
                 "--out", str(out)]) == 0
    cols, rows = _csv(out / "accel.csv")
    assert list(cols) == ["t_s", "accel_normal_m_s2", "accel_ra0_dec90_m_s2", "accel_ra83.63_decm22.01_m_s2"]
    a = np.array([[float(r["accel_normal_m_s2"]), float(r["accel_ra0_dec90_m_s2"])] for r in rows])
    # RA 0, Dec 90 is the unit z of the orbit normal up to cos(90 deg) ~ 6e-17.
    assert np.abs(a[:, 0] - a[:, 1]).max() <= 1e-12 * a[:, 0].max()
    assert main(["analyze", "lifetime", "--axis", "83.63,-22.01", "--out", str(out)]) == 0
    assert json.loads((out / "lifetime.json").read_text())["axis"] == "ra83.63_decm22.01"
    capsys.readouterr()
    assert main(["analyze", "window", "--axis", "12,95", "--out", str(out)]) == 2
    assert "declination must be within [-90, 90]" in capsys.readouterr().err


def test_sky_minimum_is_the_orbit_normal_on_an_inclined_orbit():
    """Not only on the equatorial GTO: on the skewed GTO (28.5 deg, every
    angle nonzero, non-diagonal gains) the cheapest direction of a 5-deg sky
    grid lies within one grid step of the orbit normal or its antipode."""
    s = _skewed()
    p = an.pointing(s, 5.0)
    k = int(np.argmin(p["dv_per_hour_mm_s"]))
    d = an.radec_axis(p["ra_deg"][k], p["dec_deg"][k])
    W = an.named_axes(s.leader0, MU)["normal"]
    assert np.degrees(np.arccos(min(1.0, abs(d @ W)))) < 5.0 * np.sqrt(2)

"""The J2 state transition matrices (``gim-alfriend``, ``koenig-j2``) and
``schweighart-sedwick`` against oracles outside them: the theory's own
map checked on a numerically integrated J2 orbit; each STM against the
finite-difference Jacobian of the exact secular drift it linearizes; each
model with J2 off against its Keplerian parent (Yamanaka-Ankersen, HCW on
a circular orbit); the nonlinear truth with J2 (errors, and their order in
the separation); a case alone against it in a batch. Orbits eccentric and
inclined, offsets skew, beside the paper's equatorial GTO."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vtxo_validate import models
from vtxo_validate.constants import J2_EARTH, R_EARTH_J2_km
from vtxo_validate.errors import InputError
from vtxo_validate.models import ModelBatch
from vtxo_validate.models._mean_elements import absolute, nonsingular_apply, nonsingular_stm, relative
from vtxo_validate.models.koenig_j2 import qns_absolute, qns_apply, qns_relative, qns_stm
from vtxo_validate.orbital import brouwer

from .test_models import MU, _with_leader_truth, batch, err_percent, mixed_batch

STMS = ("gim-alfriend", "koenig-j2")
J2_MODELS = STMS + ("schweighart-sedwick",)


def _eq(a, e, i, node, w, M):
    """Equinoctial elements of classical ones (degrees for the angles)."""
    i, node, w, M = np.radians([i, node, w, M])
    return np.array([a, M + w + node, e * np.cos(w + node), e * np.sin(w + node), np.tan(i / 2) * np.cos(node),
                     np.tan(i / 2) * np.sin(node)])


ORBITS = {"gto": _eq(24471.0, 0.724, 0.0, 0.0, 0.0, 10.0), "gto-inclined": _eq(24471.0, 0.724, 28.5, 40.0, 178.0, 33.0),
          "leo": _eq(6878.0, 0.05, 45.0, 17.0, 57.0, 11.0), "circular": _eq(7000.0, 0.0, 51.6, 200.0, 0.0, 80.0),
          "polar-heo": _eq(26600.0, 0.74, 90.0, 300.0, 270.0, 5.0)}


# --- the theory: elements and the Brouwer-Lyddane map ------------------------

@pytest.mark.parametrize("name", sorted(ORBITS))
def test_equinoctial_elements_round_trip(name):
    """Cartesian -> equinoctial -> Cartesian: position to 1e-9 km (a
    micrometre), velocity to 1e-12 km/s (round-off of 26,000 km orbits)."""
    r, v = brouwer.from_equinoctial(ORBITS[name], MU)
    r2, v2 = brouwer.from_equinoctial(brouwer.to_equinoctial(r, v, MU), MU)
    assert np.max(np.abs(r2 - r)) < 1e-9 and np.max(np.abs(v2 - v)) < 1e-12


@pytest.mark.parametrize("name", sorted(ORBITS))
def test_the_map_inverts_and_is_the_identity_without_j2(name):
    """To round-off: 1e-12 of a and of each angle-sized element."""
    el = ORBITS[name]
    ident = brouwer.mean_to_osc(el, MU, j2=0.0)
    assert abs(ident[0] - el[0]) < 1e-12 * el[0] and np.max(np.abs(ident[1:] - el[1:])) < 1e-12
    osc = brouwer.mean_to_osc(el, MU)
    assert abs(osc[0] - el[0]) > 1e-5 * el[0]                           # J2 moved it
    back = brouwer.mean_to_osc(brouwer.osc_to_mean(osc, MU), MU)
    assert abs(back[0] - osc[0]) < 1e-12 * osc[0] and np.max(np.abs(back[1:] - osc[1:])) < 1e-12


@pytest.mark.parametrize("el0,el1", [(_eq(24471.0, 0.724, 0.0, 0.0, 10.0, 3.0), _eq(24471.0, 0.724, 1e-9, 130.0,
                                                                                     -120.0, 3.0)),
                                     (_eq(7000.0, 0.0, 51.6, 10.0, 0.0, 80.0), _eq(7000.0, 1e-12, 51.6, 10.0,
                                                                                    -70.0, 150.0))])
def test_the_map_is_continuous_where_the_classical_elements_are_not(el0, el1):
    """The same orbit given with a node (or a perigee) at another angle, i =
    1e-9 rad against i = 0 (or e = 1e-12 against e = 0): the map's
    displacement of the position (km-sized: J2's short-period terms) is
    the same to 1e-8 km, as it must be for orbits 1e-9 apart; a singular
    term would move it by its own size."""
    disp = []
    for el in (el0, el1):
        r_mean, _ = brouwer.from_equinoctial(el, MU)
        r_osc, _ = brouwer.from_equinoctial(brouwer.mean_to_osc(el, MU), MU)
        disp.append(r_osc - r_mean)
    assert np.linalg.norm(disp[0]) > 0.1
    assert np.max(np.abs(disp[1] - disp[0])) < 1e-8


def _j2_orbit(el, orbits, n=2001):
    """The osculating elements of an orbit integrated under point mass + J2
    about z by scipy's DOP853 at rtol 1e-12 (outside the harness)."""
    r, v = brouwer.from_equinoctial(brouwer.mean_to_osc(el, MU), MU)

    def f(t, y):
        p = y[:3]
        rn = np.linalg.norm(p)
        k = 1.5 * J2_EARTH * MU * R_EARTH_J2_km ** 2 / rn ** 5
        z2 = 5.0 * p[2] ** 2 / rn ** 2
        return np.r_[y[3:], -MU * p / rn ** 3 + k * p * np.array([z2 - 1.0, z2 - 1.0, z2 - 3.0])]
    t = np.linspace(0.0, orbits * 2 * np.pi * np.sqrt(el[0] ** 3 / MU), n)
    s = solve_ivp(f, (0.0, t[-1]), np.r_[r, v], t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    return t, brouwer.to_equinoctial(s.y[:3].T, s.y[3:].T, MU)


@pytest.mark.parametrize("name,a_tol_m,lam_tol", [("leo", 10.0, 1e-4), ("gto", 500.0, 5e-4),
                                                  ("gto-inclined", 500.0, 5e-4)])
def test_mean_elements_of_an_integrated_j2_orbit_drift_secularly(name, a_tol_m, lam_tol):
    """Along five orbits integrated under J2, the mean elements of the
    osculating ones stay on Brouwer's secular drift to the theory's second
    order: the mean a holds to J2^2-sized metres (measured 3.7, 340, 169 m
    against osculating swings of 10.7, 82, 59 km; J2 eps^2 a with the
    perigee's amplification (a/r)^3 eta^-4), and lam, the vectors, to
    7e-5, 4e-4, 3e-4 rad (the second-order secular rates, ~1e-5 rad per
    radian of motion)."""
    t, osc = _j2_orbit(ORBITS[name], 5.0)
    mean = brouwer.osc_to_mean(osc, MU)
    pred = brouwer.propagate_mean(mean[:1], np.array([MU]), t[None])[0]
    d = mean - pred
    d[:, 1] = brouwer.wrap(d[:, 1])
    assert np.ptp(osc[:, 0]) > 50.0 * a_tol_m / 1e3                    # the check compares a real swing
    assert np.max(np.abs(d[:, 0])) * 1e3 < a_tol_m
    assert np.max(np.abs(d[:, 1:])) < lam_tol


def test_the_critical_inclination_is_refused_with_long_period_terms():
    """Their 1 / (1 - 5 cos^2 i) diverges at 63.43 deg; without them (the
    default) the models fly there."""
    b = batch(26600.0, 0.74, inc=63.4, orbits=0.5)
    for name in STMS:
        with pytest.raises(InputError, match="critical inclination.*long_period = false"):
            models.get(name).propagate(b, long_period=True)
        assert np.all(np.isfinite(models.get(name).propagate(b)))


@pytest.mark.parametrize("name", STMS)
def test_long_period_terms_change_little_over_a_few_orbits(name):
    """Four orbits on the J2 truth, a skew 78 m offset: with and without the
    long-period terms the error differs by under 0.05 of a percentage point
    (measured at most 0.02 on the inclined GTO, a 60 deg HEO, LEO at 45 and
    97 deg), which is why they are off by default."""
    for sma, ecc, inc in ((24471.0, 0.724, 28.5), (26600.0, 0.74, 60.0)):
        b = batch(sma, ecc, inc=inc, sep=(0.06, -0.05, 0.055), relv=(0.0, 0.0, 0.0))
        ref = _with_leader_truth(b, True)
        b.leader_truth = None
        m = models.get(name)
        on, off = (err_percent(m.propagate(b, long_period=lp), ref) for lp in (True, False))
        assert abs(on - off) < 0.05, (on, off)


# --- the matrices against the drift they linearize ---------------------------

def _fd_jacobian(rel, ab, mc, tau, h=1e-7):
    """Central differences (N=1, 6, 6) of the exact secular drift of relative
    elements d -> rel(drift(ab(d, mc)), drift(mc))."""
    mu = np.array([MU])
    mc_t = brouwer.propagate_mean(mc[None], mu, np.array([[tau]]))[0, 0]
    cols = []
    for j in range(6):
        d = np.zeros(6)
        d[j] = h
        out = []
        for sgn in (1.0, -1.0):
            md = ab(sgn * d, mc)
            md_t = brouwer.propagate_mean(md[None], mu, np.array([[tau]]))[0, 0]
            out.append(rel(md_t, mc_t))
        cols.append((out[0] - out[1]) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", sorted(ORBITS))
def test_the_nonsingular_stm_is_the_jacobian_of_the_secular_drift(name):
    """Four orbits: the matrix (KGD's nonsingular J2 STM, written out in
    models/_mean_elements.py) against central differences at h = 1e-7
    (truncation h^2 |Phi'''| and round-off eps / h, both ~1e-9 of |Phi|;
    tolerance 1e-7 of its largest entry, ~40 = 3/2 n tau)."""
    mc = ORBITS[name]
    tau = 4 * 2 * np.pi * np.sqrt(mc[0] ** 3 / MU)
    phi = nonsingular_stm(mc[None], np.array([MU]), np.array([[tau]]))[0, 0]
    num = _fd_jacobian(relative, absolute, mc, tau)
    assert np.max(np.abs(phi - num)) < 1e-7 * np.max(np.abs(phi))


@pytest.mark.parametrize("name", ["gto-inclined", "leo", "circular", "polar-heo"])
def test_the_quasi_nonsingular_stm_is_the_jacobian_of_the_secular_drift(name):
    """KGD eq. A6 against central differences of the exact drift in the
    quasi-nonsingular state (its definition, eq. 2); tolerance as above.
    Every entry the J2 terms add is checked: with J2 the matrix moves from
    the Keplerian one by far more than the tolerance."""
    mc = ORBITS[name]
    tau = 4 * 2 * np.pi * np.sqrt(mc[0] ** 3 / MU)
    phi = qns_stm(mc[None], np.array([MU]), np.array([[tau]]))[0, 0]
    num = _fd_jacobian(qns_relative, qns_absolute, mc, tau)
    kepler = qns_stm(mc[None], np.array([MU]), np.array([[tau]]), j2=0.0)[0, 0]
    assert np.max(np.abs(phi - num)) < 1e-7 * np.max(np.abs(phi))
    assert np.max(np.abs(phi - kepler)) > 1e3 * 1e-7 * np.max(np.abs(phi))


@pytest.mark.parametrize("name", ["gto-inclined", "leo", "polar-heo"])
def test_the_models_apply_the_matrices_they_were_checked_as(name):
    """The models never form the (N, T, 6, 6) matrices: each applies them to
    d alpha(0) directly. The product equals the matrix times the state to
    round-off (1e-13 of the state's largest component), at every sample."""
    mc = ORBITS[name][None]
    tau = np.linspace(0.0, 4 * 2 * np.pi * np.sqrt(mc[0, 0] ** 3 / MU), 7)[None]
    d0 = np.array([[2e-5, -3e-5, 1e-5, -2e-5, 1.5e-5, 2.5e-5]])
    mu = np.array([MU])
    for stm, apply in ((nonsingular_stm, nonsingular_apply), (qns_stm, qns_apply)):
        ref = np.einsum("ntij,nj->nti", stm(mc, mu, tau), d0)
        assert np.max(np.abs(apply(mc, mu, tau, d0) - ref)) < 1e-13 * np.max(np.abs(ref))


# --- each model with J2 off: its Keplerian parent ----------------------------

@pytest.mark.parametrize("sma,ecc,inc", [(24471.0, 0.724, 0.0), (24471.0, 0.724, 28.5), (7000.0, 0.01, 97.0)])
def test_gim_alfriend_without_j2_is_yamanaka_ankersen(sma, ecc, inc):
    """Both are the linearized Kepler problem about an eccentric orbit: to
    the central differences' round-off (measured 2-4e-9 of the separation;
    tolerance 1e-8, 10 um at 1 km)."""
    b = batch(sma, ecc, inc=inc, sep=(0.6, -0.5, 0.55))
    ga = models.get("gim-alfriend").propagate(b, j2=False)
    ya = models.get("yamanaka-ankersen").propagate(b)
    assert np.nanmax(np.linalg.norm(ga - ya, axis=-1)) < 1e-8 * np.nanmax(np.linalg.norm(ya, axis=-1))


def test_koenig_without_j2_is_yamanaka_ankersen_to_first_order():
    """Linear in elements against linear in Cartesian coordinates: the two
    differ at second order in the separation, so their difference as a
    fraction of it grows tenfold from 100 m to 1 km (measured 10.0;
    tolerance 15 %), and is below 1e-2 at 100 m (measured 4.3e-3)."""
    frac = {}
    for state in ("quasi-nonsingular", "nonsingular"):
        for s in (0.1, 1.0):
            b = batch(24471.0, 0.724, inc=28.5, sep=(0.6 * s, -0.5 * s, 0.55 * s), relv=(2e-5 * s, -1e-5 * s,
                                                                                        1.5e-5 * s))
            kgd = models.get("koenig-j2").propagate(b, j2=False, state=state)
            ya = models.get("yamanaka-ankersen").propagate(b)
            frac[state, s] = np.nanmax(np.linalg.norm(kgd - ya, axis=-1)) / np.nanmax(np.linalg.norm(ya, axis=-1))
        assert frac[state, 1.0] / frac[state, 0.1] == pytest.approx(10.0, rel=0.15), frac
        assert frac[state, 0.1] < 1e-2, frac


@pytest.mark.parametrize("inc", [51.6, 0.0])
def test_schweighart_sedwick_without_j2_is_hcw_on_a_circular_orbit(inc):
    """s = 0, c = 1, k = n: Clohessy-Wiltshire, in closed form both; to
    round-off (1e-12 of the separation; measured 1e-14)."""
    b = batch(6878.0, 0.0, inc=inc, sep=(0.6, -0.5, 0.55))
    ss = models.get("schweighart-sedwick").propagate(b, j2=False)
    cw = models.get("hcw").propagate(b)
    assert np.nanmax(np.linalg.norm(ss - cw, axis=-1)) < 1e-11 * np.nanmax(np.linalg.norm(cw, axis=-1))


# --- on the nonlinear truth with J2 -------------------------------------------

def _gto(s, inc=0.0):
    return batch(24471.0, 0.724, inc=inc, raan=40.0 if inc else 0.0, aop=178.0 if inc else 0.0,
                 ta=33.0 if inc else 0.0, sep=(0.6 * s, -0.5 * s, 0.55 * s), relv=(0.0, 0.0, 0.0))


def test_on_a_j2_truth_the_stms_hold_where_the_keplerian_models_fail():
    """The encke truth with J2 about z, four orbits of the paper's GTO and
    of an inclined one, a skew 100 m offset: GA 0.30 % and 0.10 %, KGD
    0.35 % and 0.13 % (tolerances 0.5 % and 0.2 %), where
    Yamanaka-Ankersen reads 67 % and 46 %; at 1 km KGD's linearization in
    elements holds to 0.9 % (tolerance 1.2 %), GA's in Cartesian
    coordinates reads 6 %."""
    out = {}
    for inc in (0.0, 28.5):
        for s in (0.1, 1.0):
            b = _gto(s, inc)
            ref = _with_leader_truth(b, True)
            b.leader_truth = None
            for name in STMS + ("yamanaka-ankersen",):
                out[name, inc, s] = err_percent(models.get(name).propagate(b), ref)
    assert out["gim-alfriend", 0.0, 0.1] < 0.5 and out["koenig-j2", 0.0, 0.1] < 0.5, out
    assert out["gim-alfriend", 28.5, 0.1] < 0.2 and out["koenig-j2", 28.5, 0.1] < 0.2, out
    assert out["koenig-j2", 0.0, 1.0] < 1.2 and out["yamanaka-ankersen", 0.0, 0.1] > 60.0, out


def _theory_nonlinear(b):
    """The first-order theory without its linearization: each craft's mean
    elements drift on their own and map back, rho their difference (the
    models' default map: short-period terms)."""
    lead = b.leader0
    fol = lead + np.concatenate([b.sep0, b.relv0], axis=1)
    r = []
    for x in (lead, fol):
        m = brouwer.osc_to_mean(brouwer.to_equinoctial(x[:, :3], x[:, 3:], b.mu), b.mu, long_period=False)
        m_t = brouwer.propagate_mean(m, b.mu, b.t)
        r.append(brouwer.from_equinoctial(brouwer.mean_to_osc(m_t, b.mu[:, None], long_period=False), b.mu[:, None])[0])
    return r[1] - r[0]


@pytest.mark.parametrize("name", STMS)
def test_the_linearization_error_is_second_order_in_the_separation(name):
    """Against the same theory flown nonlinearly, each STM's difference as a
    fraction of the separation grows tenfold per decade (100 m to 1 km;
    tolerance 15 %) on the inclined GTO: the STM is the theory's exact
    linearization. The theory itself, against the truth, errs by the same
    fraction of the separation at 1 m and at 1 km (0.1304 %, to 1 %): its
    first-order truncation, which no linearization adds to; at 1 m each STM
    reads it (to 1 %)."""
    frac, pct = {}, {}
    for s in (0.001, 0.1, 1.0):
        b = _gto(s, 28.5)
        rho = models.get(name).propagate(b)
        nl = _theory_nonlinear(b)
        frac[s] = np.nanmax(np.linalg.norm(rho - nl, axis=-1)) / np.nanmax(np.linalg.norm(nl, axis=-1))
        ref = _with_leader_truth(b, True)
        pct[s] = err_percent(nl, ref), err_percent(rho, ref)
    assert frac[1.0] / frac[0.1] == pytest.approx(10.0, rel=0.15), frac
    assert pct[0.001][0] == pytest.approx(pct[1.0][0], rel=0.01), pct
    assert pct[0.001][1] == pytest.approx(pct[0.001][0], rel=0.01), pct


@pytest.mark.parametrize("inc", [51.6, 0.0])
def test_schweighart_sedwick_holds_on_a_circular_orbit_under_j2(inc):
    """Four orbits of a circular LEO (6878 km), a 100 m radial offset, on the
    encke truth with J2: 0.41 % and 0.45 % at 51.6 and 0 deg (tolerance 0.6
    %) where HCW reads 3.2 % and 7.1 %."""
    b = batch(6878.0, 0.0, inc=inc, sep=(0.1, 0.0, 0.0), relv=(0.0, 0.0, 0.0))
    ref = _with_leader_truth(b, True)
    b.leader_truth = None
    ss = err_percent(models.get("schweighart-sedwick").propagate(b), ref)
    cw = err_percent(models.get("hcw").propagate(b), ref)
    assert ss < 0.6 and cw > 3.0, (ss, cw)


# --- the contract: batches, poles, options ------------------------------------

@pytest.mark.parametrize("name", J2_MODELS)
def test_a_case_alone_equals_it_in_a_batch(name):
    """Bit for bit alone and beside a case of another length and orbit (every
    iteration stops case by case)."""
    bs = [batch(24471.0, 0.724, orbits=1.0), batch(7000.0, 0.001, inc=97.0, orbits=1.5)]
    mixed = mixed_batch(bs)
    m = models.get(name)
    both = m.propagate(mixed)
    for i, b in enumerate(bs):
        assert np.array_equal(m.propagate(b)[0], both[i, :b.t.shape[1]])


@pytest.mark.parametrize("name", J2_MODELS)
def test_about_the_epochs_pole_it_is_the_model_about_z_turned(name):
    """A case with an epoch, axis = "pole": the same as the case turned so
    the pole is z, run about z, and turned back (to 1e-8 of the
    separation: gim-alfriend's central differences round off at 2-4e-9,
    the others at 1e-12); and the tilt matters (0.15 deg moves rho by far
    more)."""
    from vtxo_validate.models._pole import earth_pole, pole_frames
    b = batch(24471.0, 0.724, inc=28.5, sep=(0.6, -0.5, 0.55), orbits=2.0)
    b.epochs = ("2026-03-20T00:00:00Z",)
    R = pole_frames(earth_pole(b.epochs[0])[None])[0]
    m = models.get(name)
    pole = m.propagate(b, axis="pole")
    turned = ModelBatch(leader0=np.concatenate([b.leader0[:, :3] @ R.T, b.leader0[:, 3:] @ R.T], axis=1),
                        sep0=b.sep0 @ R.T, relv0=b.relv0 @ R.T, t=b.t, n=None, mu=b.mu, kp=None, kd=None)
    back = m.propagate(turned, axis="z") @ R
    scale = np.nanmax(np.linalg.norm(pole, axis=-1))
    assert np.nanmax(np.linalg.norm(pole - back, axis=-1)) < 1e-8 * scale
    assert np.nanmax(np.linalg.norm(pole - m.propagate(b, axis="z"), axis=-1)) > 1e-6 * scale


def test_their_options_are_checked_when_the_case_file_loads():
    bad = dict(models.option_problems(models.get("koenig-j2"), {"state": "singular", "axis": "north", "j2": 1,
                                                                "long_period": "no"}))
    assert set(bad) == {"state", "axis", "j2", "long_period"}
    assert "'auto', 'quasi-nonsingular', 'nonsingular'" in bad["state"]
    assert set(dict(models.option_problems(models.get("gim-alfriend"), {"state": "auto"}))) == {"state"}


@pytest.mark.parametrize("name", J2_MODELS)
def test_a_leader_near_the_retrograde_equator_is_refused_naming_the_fix(name):
    """Past 176 deg tan(i/2) grows without bound (the models hold at 175,
    measured); a retrograde orbit short of it flies."""
    with pytest.raises(InputError, match="near the retrograde equator.*use calhoun-shah-j2 for this case"):
        models.get(name).propagate(batch(24471.0, 0.724, inc=179.0, orbits=0.5))
    assert np.all(np.isfinite(models.get(name).propagate(batch(24471.0, 0.724, inc=150.0, orbits=0.5))))


def test_the_quasi_nonsingular_state_on_an_equatorial_orbit_is_refused():
    with pytest.raises(InputError, match="equatorial.*state = \"nonsingular\" or \"auto\""):
        models.get("koenig-j2").propagate(_gto(0.1), state="quasi-nonsingular")


# --- the compiled kernel (models/_j2_kernel.py) against the numpy path -------

needs_heyoka = pytest.mark.skipif(not __import__("vtxo_validate.orbital.jit", fromlist=["jit"]).available(),
                                  reason="heyoka is not installed (Linux wheels only)")


def _kernel_batch():
    """Every path of the kernel: the equatorial GTO (nonsingular state), an
    inclined GTO and a polar HEO (quasi-nonsingular), a near-circular
    sun-synchronous LEO, skew offsets, lengths of 1 to 3 orbits."""
    return mixed_batch([batch(24471.0, 0.724, inc=0.0, orbits=3.0), batch(24471.0, 0.724, orbits=2.0),
                        batch(26600.0, 0.74, inc=90.0, sep=(0.6, -0.5, 0.55), orbits=1.0),
                        batch(7000.0, 1e-4, inc=97.0, orbits=1.5)])


@needs_heyoka
@pytest.mark.parametrize("name,opts", [(n, o) for n in STMS for o in ({}, {"long_period": True}, {"j2": False})]
                         + [("koenig-j2", {"state": "nonsingular"})],
                         ids=lambda x: x if isinstance(x, str) else ",".join(x) or "default")
def test_the_compiled_kernel_is_the_numpy_path(name, opts):
    """The same model by both paths, to 1e-7 of the separation plus 1e-9 km.
    What separates them is round-off: the numpy solver stops Kepler's
    equation at 8 eps (1 + |M|) (4e-14 rad after four orbits, 1e-9 km along
    a GTO), the kernel's Halley steps at the last bit; gim-alfriend divides
    a position's round-off by its 1e-6 step (1e-9 / (24,471 x 1e-6) = 4e-8
    of the separation, measured 5e-8 on separations grown to 200 km)."""
    b = _kernel_batch()
    m = models.get(name)
    fast, slow = m.propagate(b, **opts), m.propagate(b, compiled=False, **opts)
    assert np.array_equal(np.isnan(fast), np.isnan(slow))
    sep = np.linalg.norm(slow, axis=-1)
    assert np.nanmax(np.linalg.norm(fast - slow, axis=-1) - 1e-7 * sep) < 1e-9
    assert np.nanmax(sep) > 0.05


@needs_heyoka
def test_a_kernel_block_whose_kepler_steps_fall_short_takes_the_numpy_path(monkeypatch):
    """With no Halley step allowed to be left (MAX_STEP below zero) every
    block is refused, and the model returns the numpy path's numbers bit
    for bit."""
    from vtxo_validate.models import _j2_kernel
    b = _kernel_batch()
    m = models.get("koenig-j2")
    slow = m.propagate(b, compiled=False)
    monkeypatch.setattr(_j2_kernel, "MAX_STEP", -1.0)
    assert np.array_equal(m.propagate(b), slow, equal_nan=True)


@needs_heyoka
def test_the_kernels_kepler_steps_reach_round_off():
    """Danby's start and five Halley steps (the chief's solve) against
    numpy's safeguarded Newton (brouwer.eccentric_anomaly) on e in [0, 0.99]
    and M over four turns: the scaled residual at round-off (16 eps, the
    kernel's bound), E within the two solvers' round-off, 16 eps (1 + |M|)
    / (1 - e cos E); and a start that the steps cannot bring in (Danby's
    start with one step) is flagged."""
    from vtxo_validate.orbital import jit

    def build(hy, ops):
        e, M = hy.make_vars("e", "M")
        E0 = jit.danby(hy, M, e)
        E, _, _, res = jit.halley_kepler(hy, E0, e, M, 5)
        _, _, _, res1 = jit.halley_kepler(hy, E0, e, M, 1)
        return [e, M], [E, res, res1]
    e, M = (x.ravel() for x in np.meshgrid(np.linspace(0.0, 0.99, 100), np.linspace(-2.0, 25.0, 2001)))
    k = jit.kernel(("test-halley",), build)
    out = np.empty((3, 1, len(e)))

    def fill(buf, cs, w):
        buf[0, 0], buf[1, 0] = e[:w], M[:w]

    def emit(o, cs, w):
        out[:, :, :w] = o
    k.by_cases(1, len(e), fill, emit)
    E, res, res1 = out[:, 0]
    ref = brouwer.eccentric_anomaly(M, e, start=M)
    eps = np.finfo(float).eps
    assert np.max(np.abs(res)) <= 16 * eps
    assert np.all(np.abs(E - ref) <= 16 * eps * (1.0 + np.abs(M)) / (1.0 - e * np.cos(ref)))
    assert np.max(np.abs(res1)) > 1e-3


@needs_heyoka
def test_a_case_the_kernel_hands_back_is_handed_back_alone():
    """Craft 30 km apart drifting for ten orbits end up 41,000 km apart, on
    the far side of the orbit, where the deputy's anomaly is outside the
    Halley steps' reach from the chief's: that case, and no other, takes
    the numpy path, and each case's numbers are the same alone and in the
    batch, bit for bit."""
    from vtxo_validate.models import _j2_kernel
    bs = [batch(24471.0, 0.724, inc=20.0, sep=(30.0, -20.0, 10.0), orbits=10.0), batch(24471.0, 0.724, orbits=2.0)]
    m = models.get("koenig-j2")
    before = _j2_kernel.fallbacks
    both = m.propagate(mixed_batch(bs))
    assert _j2_kernel.fallbacks - before == 1
    assert np.array_equal(both[0], m.propagate(bs[0], compiled=False)[0], equal_nan=True)
    for i, b in enumerate(bs):
        assert np.array_equal(m.propagate(b)[0], both[i, :b.t.shape[1]])

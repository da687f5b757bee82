"""The truth integrator against the exact two-body solution (its oracle)."""

import numpy as np
import pytest

import truth
from vtxo_validate.cases.registry import load_registry
from vtxo_validate.cases.schema import padded_grids

from .conftest import MU, ORBITS, grid, leader_state

#: 1 mm over four orbits: the floor issue 2 asks for. Measured worst case on
#: the registry: 0.41 mm with dop853 (drift-1000m-gto, 2,437 km apart at the
#: end), 0.0022 mm with the Taylor integrator (200 generated GTO-like cases,
#: benchmarks/bench_command.py).
TOL_RHO_KM = 1e-6

#: Both integrators of the truth are held to the same oracles.
INTEGRATORS = [pytest.param("taylor", marks=pytest.mark.skipif(not truth.taylor.available(),
                                                                reason="heyoka not installed")), "dop853"]
#: Leader absolute position: 1 cm over four orbits (measured worst 6.2 mm,
#: heo-proba3 over 78 h). Only the relative state is held to 1 mm; the
#: leader's error moves rho by (|rho|/r) of it, under 0.4 mm here.
TOL_LEADER_KM = 1e-5


def _exact(leader0, follower0, t, mu):
    kl = truth.kepler_propagate(leader0, t, mu)
    kf = truth.kepler_propagate(follower0, t, mu)
    return kl, kf - kl


@pytest.mark.parametrize("integ", INTEGRATORS)
def test_every_registry_case_within_1mm_of_exact_kepler(integ):
    cases = load_registry()
    t, n = padded_grids(cases)
    l0 = np.array([c.leader_state0_km_kms for c in cases])
    f0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    lead, rho, _ = truth.propagate(l0, f0, t, mu, n_eval=n, integrator=integ)
    kl, krho = _exact(l0, f0, t, mu)
    for i, c in enumerate(cases):
        k = n[i]
        e_rho = np.linalg.norm(rho[i, :k, :3] - krho[i, :k, :3], axis=1).max()
        e_lead = np.linalg.norm(lead[i, :k, :3] - kl[i, :k, :3], axis=1).max()
        assert e_rho < TOL_RHO_KM, f"{c.case_id}: rho error {e_rho * 1e6:.3f} mm"
        assert e_lead < TOL_LEADER_KM, f"{c.case_id}: leader error {e_lead * 1e6:.3f} mm"
        assert np.all(np.isnan(rho[i, k:]))


@pytest.mark.parametrize("integ", INTEGRATORS)
@pytest.mark.parametrize("name", ["skewed-gto", "molniya", "leo-circular"])
def test_all_components_nonzero_offset_and_velocity(name, integ):
    l0 = leader_state(*ORBITS[name])[None]
    f0 = l0 + np.array([[0.31, -0.47, 0.22, 2e-5, -1.3e-5, 0.8e-5]])
    t = grid(l0[0])[None]
    lead, rho, st = truth.propagate(l0, f0, t, MU, integrator=integ)
    _, krho = _exact(l0, f0, t, MU)
    assert np.linalg.norm(rho[0, :, :3] - krho[0, :, :3], axis=1).max() < TOL_RHO_KM
    # Velocity: 1 mm over the orbit's time scale, i.e. 1e-9 km/s.
    assert np.abs(rho[0, :, 3:] - krho[0, :, 3:]).max() < 1e-9
    assert st["steps"][0] > 0


@pytest.mark.parametrize("integ", INTEGRATORS)
def test_batch_matches_single_case_and_repeats_bit_for_bit(integ):
    l0 = np.stack([leader_state(*ORBITS[k]) for k in ("skewed-gto", "molniya")])
    f0 = l0 + np.array([0.1, 0.2, -0.3, 0, 0, 0])
    t = np.stack([grid(l0[0], step=300.0)[:400], grid(l0[0], step=300.0)[:400]])
    _, rho_b, _ = truth.propagate(l0, f0, t, MU, integrator=integ)
    _, rho_1, _ = truth.propagate(l0[1:], f0[1:], t[1:], MU, integrator=integ)
    # Every operation across cases is elementwise (dop853) or lane-wise
    # (heyoka's SIMD lanes): a case's numbers do not depend on its batch-mates.
    assert np.array_equal(rho_b[1], rho_1[0])
    _, rho_again, _ = truth.propagate(l0, f0, t, MU, integrator=integ)
    assert np.array_equal(rho_b, rho_again)


@pytest.mark.parametrize("integ", INTEGRATORS)
def test_cancellation_safe_at_one_metre(integ):
    """A 1 m offset: the relative state keeps full precision (Encke form)."""
    l0 = leader_state(*ORBITS["paper-gto"])[None]
    f0 = l0 + np.array([[1e-3, 0.0, 0.0, 0, 0, 0]])
    t = grid(l0[0], orbits=1.0)[None]
    _, rho, _ = truth.propagate(l0, f0, t, MU, integrator=integ)
    _, krho = _exact(l0, f0, t, MU)
    # 1 um at a 1 m offset; a naive difference of two absolute states loses ~1e-9 km to round-off.
    assert np.linalg.norm(rho[0, :, :3] - krho[0, :, :3], axis=1).max() < 1e-9


def _j2_potential(r, mu):
    """The J2 part of the potential energy per unit mass, from its definition
    U = -(mu / r) [1 - J2 (R_e / r)^2 P2(z / r)] (Vallado, eq. 8-19):
    U_J2 = (mu / r) J2 (R_e / r)^2 P2(z / r), independent of the acceleration
    formula in truth.propagate."""
    from truth.constants import J2_EARTH_EGM2008 as J2
    from truth.constants import R_EARTH_EGM2008_km as RE
    rn = np.linalg.norm(r)
    s = r[2] / rn
    return mu / rn * J2 * (RE / rn) ** 2 * 0.5 * (3 * s * s - 1)


def test_j2_acceleration_is_the_gradient_of_the_j2_potential():
    from truth.constants import J2_EARTH_EGM2008 as J2
    from truth.constants import R_EARTH_EGM2008_km as RE
    from truth.propagate import j2_acceleration
    r = np.array([5000.0, -3000.0, 4000.0])
    a = j2_acceleration(r[:, None], np.array([MU]), np.array([J2 * RE ** 2]))[:, 0]
    h = 1e-2  # km; central differences, Richardson-extrapolated: error ~h^4
    def grad(h):
        return np.array([(_j2_potential(r + h * e, MU) - _j2_potential(r - h * e, MU)) / (2 * h)
                         for e in np.eye(3)])
    g = (4 * grad(h / 2) - grad(h)) / 3
    # a = -grad U_J2. 1e-9 relative is far above the extrapolated difference
    # error and far below any wrong term.
    assert np.abs(a + g).max() < 1e-9 * np.abs(a).max()


@pytest.mark.parametrize("integ", INTEGRATORS)
def test_j2_truth_against_scipy_on_absolute_states(integ):
    """J2 has no exact solution, so the oracle is SciPy's DOP853 on the two
    spacecraft's absolute states (12 components, tolerance 1e-13), a separate
    implementation and formulation. 1 mm over four orbits of an inclined,
    eccentric orbit with a skew offset: SciPy's own error on 40,000 km radii
    at rtol 1e-13 is ~1e-8 km; the difference measured is 8.5e-9 km."""
    from scipy.integrate import solve_ivp

    from truth.constants import J2_EARTH_EGM2008 as J2
    from truth.constants import R_EARTH_EGM2008_km as RE
    l0 = leader_state(*ORBITS["skewed-gto"])
    f0 = l0 + np.array([0.3, -0.2, 0.25, 1e-6, 2e-6, -1e-6])
    t = grid(l0)

    def acc(r):
        rn = np.linalg.norm(r)
        z2 = (r[2] / rn) ** 2
        k = -1.5 * J2 * RE ** 2 * MU / rn ** 5
        return -MU * r / rn ** 3 + k * np.array([r[0] * (1 - 5 * z2), r[1] * (1 - 5 * z2), r[2] * (3 - 5 * z2)])

    ref = solve_ivp(lambda tt, y: np.concatenate([y[3:6], acc(y[:3]), y[9:12], acc(y[6:9])]),
                    (0, t[-1]), np.concatenate([l0, f0]), method="DOP853", rtol=1e-13, atol=1e-10,
                    t_eval=t)
    rho_ref = (ref.y[6:9] - ref.y[0:3]).T
    _, rho, _ = truth.propagate(l0[None], f0[None], t[None], MU, j2=True, integrator=integ)
    assert np.linalg.norm(rho[0, :, :3] - rho_ref, axis=1).max() < 1e-6
    # And J2 does act: the pair ends far from its point-mass motion.
    _, rho_pm, _ = truth.propagate(l0[None], f0[None], t[None], MU, integrator=integ)
    assert np.linalg.norm(rho_pm[0, -1, :3] - rho[0, -1, :3]) > 1.0


@pytest.mark.parametrize("integ", INTEGRATORS)
def test_j2_truth_conserves_energy_and_polar_angular_momentum(integ):
    """J2 is axisymmetric and static: v^2/2 - mu/r + U_J2 and h_z are
    constant along each orbit. 1e-11 relative: the integrator's tolerance
    (rtol 1e-13) accumulated over four orbits."""
    l0 = leader_state(*ORBITS["molniya"])
    f0 = l0 + np.array([0.4, 0.3, -0.5, 0, 0, 0])
    t = grid(l0)[::10]
    lt, rho, _ = truth.propagate(l0[None], f0[None], t[None], MU, j2=True, integrator=integ)
    for x in (lt[0], lt[0] + rho[0]):
        E = np.array([0.5 * v @ v - MU / np.linalg.norm(r) + _j2_potential(r, MU)
                      for r, v in zip(x[:, :3], x[:, 3:])])
        hz = x[:, 0] * x[:, 4] - x[:, 1] * x[:, 3]
        assert np.ptp(E) < 1e-11 * abs(E[0])
        assert np.ptp(hz) < 1e-11 * abs(hz[0])


@pytest.mark.slow
def test_the_two_integrators_agree_within_their_floors():
    """Taylor (heyoka) against dop853 on every registry case, point mass and
    J2: within the sum of their measured floors (0.41 + 0.002 mm)."""
    if not truth.taylor.available():
        pytest.skip("heyoka not installed")
    cases = load_registry()
    t, n = padded_grids(cases)
    l0 = np.array([c.leader_state0_km_kms for c in cases])
    f0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    for j2 in (None, np.ones(len(cases), dtype=bool)):
        a = truth.propagate(l0, f0, t, mu, n_eval=n, j2=j2, integrator="taylor")[1]
        b = truth.propagate(l0, f0, t, mu, n_eval=n, j2=j2, integrator="dop853")[1]
        d = np.nanmax(np.linalg.norm(a[..., :3] - b[..., :3], axis=-1))
        assert d < 0.45e-6, f"{'J2' if j2 is not None else 'point mass'}: {d * 1e6:.3f} mm"


@pytest.mark.slow
def test_taylor_closes_the_pd_loop_as_dop853_does():
    """The controlled truth (Kp = Kd = I, the paper's gains) by both
    integrators, 0.2 orbit of an inclined GTO (every angle nonzero) with a skew
    R_ref: the two agree to 1e-9 km (measured 2e-13 over four orbits of the
    paper's GTO)."""
    if not truth.taylor.available():
        pytest.skip("heyoka not installed")
    l0 = leader_state(*ORBITS["skewed-gto"])[None]
    R = np.array([[0.3, -0.4, 0.5]])
    f0 = l0 + np.concatenate([R, np.zeros((1, 3))], axis=1)
    t = grid(l0[0], orbits=0.2, step=30.0)[None]
    ctl = (np.eye(3)[None], np.eye(3)[None], R)
    a = truth.propagate(l0, f0, t, MU, control=ctl, integrator="taylor")[1]
    b = truth.propagate(l0, f0, t, MU, control=ctl, integrator="dop853")[1]
    assert np.abs(a - b).max() < 1e-9

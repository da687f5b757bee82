"""The two exact two-body solutions (truth's oracle and the model's leader)
against each other and against conserved quantities."""

import numpy as np
import pytest

import truth
from vtxo_validate.orbital.kepler import (
    anomaly_constants,
    anomaly_guess,
    kepler_increment,
    kepler_states,
    kepler_stm_at_anomaly,
    kepler_tangent,
    kepler_tangent_at_anomaly,
    kepler_tangent_complex_step,
)

from .conftest import MU, ORBITS, grid, leader_state

#: 1 um: the two formulations (eccentric anomaly vs universal variable) agree
#: to 7e-10 km over four GTO orbits (measured); round-off of n*t is 1e-11 km.
TOL_POS_KM = 1e-9
TOL_VEL_KMS = 1e-12


@pytest.mark.parametrize("name", ORBITS)
def test_two_kepler_solutions_agree(name):
    s = leader_state(*ORBITS[name])[None]
    t = grid(s[0])
    a = truth.kepler_propagate(s, t, MU)
    b = kepler_states(s, t[None], MU)
    assert np.abs(a[..., :3] - b[..., :3]).max() < TOL_POS_KM
    assert np.abs(a[..., 3:] - b[..., 3:]).max() < TOL_VEL_KMS


@pytest.mark.parametrize("name", ORBITS)
def test_kepler_conserves_energy_and_momentum(name):
    s = leader_state(*ORBITS[name])[None]
    x = truth.kepler_propagate(s, grid(s[0]), MU)[0]
    r = np.linalg.norm(x[:, :3], axis=1)
    energy = 0.5 * np.sum(x[:, 3:] ** 2, axis=1) - MU / r
    h = np.cross(x[:, :3], x[:, 3:])
    # Relative 1e-12: a few ulps of the f and g evaluation.
    assert np.ptp(energy) < 1e-12 * abs(energy[0])
    assert np.abs(h - h[0]).max() < 1e-12 * np.linalg.norm(h[0])


def test_element_conversion_round_trip():
    """vtxo_validate's COE->state inverted by truth's own state->COE."""
    sets = [ORBITS["skewed-gto"], ORBITS["molniya"], (36943.0, 0.8111, 59.0, 84.0, 188.0, 30.0)]
    for el in sets:
        s = leader_state(*el)[None]
        back = truth.state_to_elements(s, MU)[0]
        assert back[0] == pytest.approx(el[0], rel=1e-12)
        assert back[1] == pytest.approx(el[1], abs=1e-12)
        assert np.degrees(back[2:]) == pytest.approx(np.array(el[2:]), abs=1e-9)


def test_period_and_perigee_of_the_paper_gto():
    # The paper's GTO: perigee 6778 km, apogee 42164 km (Analysis section).
    s = leader_state(*ORBITS["paper-gto"])
    assert np.linalg.norm(s[:3]) == pytest.approx(6778.0, rel=1e-12)
    x = truth.kepler_propagate(s[None], np.linspace(0, 2 * np.pi * np.sqrt(24471.0 ** 3 / MU), 5), MU)
    assert np.linalg.norm(x[0, 2, :3]) == pytest.approx(42164.0, rel=1e-12)
    assert x[0, -1, :3] == pytest.approx(s[:3], abs=1e-8)


def test_hyperbolic_is_refused():
    s = np.array([[7000.0, 0, 0, 0, 12.0, 0]])
    with pytest.raises(ValueError, match="not elliptic"):
        truth.kepler_propagate(s, [0.0, 10.0], MU)


@pytest.mark.parametrize("name", ORBITS)
def test_tangent_matches_complex_step(name):
    """Forward-mode tangent against the complex-step derivative (two exact
    methods, different arithmetic): agree to 1e-13 of the tangent's scale,
    a few hundred ulps after four orbits of growth."""
    s = leader_state(*ORBITS[name])[None]
    t = np.concatenate([[0.0, 1e-3, 1.0], grid(s[0])])[None]  # tiny psi: the series branch
    d = np.array([[0.3, -0.5, 0.7, 1e-5, -2e-5, 3e-5]])
    x1, d1 = kepler_tangent(s, d, t, MU)
    x2, d2 = kepler_tangent_complex_step(s, d, t, MU)
    assert np.abs(x1 - x2).max() < TOL_POS_KM
    for sl in (slice(0, 3), slice(3, 6)):
        assert np.abs(d1[..., sl] - d2[..., sl]).max() < 1e-13 * np.abs(d1[..., sl]).max()
    assert np.array_equal(d1[0, 0], d[0])  # Phi(0, 0) = I exactly


@pytest.mark.parametrize("ecc", [0.0, 0.724, 0.9, 0.95, 0.99])
def test_kepler_increment_converges_at_high_eccentricity_over_many_orbits(ecc):
    """Kepler's equation in the increment over ten orbits, from every start
    anomaly: its residual at the round-off of its evaluation (8 eps of the
    terms), and whole revolutions adding exactly 2 pi. Before, near perigee
    of e >= 0.9 orbits past the first revolution, the 1e-15 step test could
    never pass and the hcw and yamanaka-ankersen models raised."""
    E0 = np.linspace(0.0, 2 * np.pi, 13)[:, None]
    esinE0, ecosE0 = ecc * np.sin(E0), ecc * np.cos(E0)
    M = np.linspace(0.0, 20 * np.pi, 2001)[None, :]
    dE = kepler_increment(M, esinE0, ecosE0)
    f = dE + esinE0 * (1.0 - np.cos(dE)) - ecosE0 * np.sin(dE) - M
    assert np.all(np.abs(f) <= 8 * np.finfo(float).eps * (1.0 + np.abs(dE) + np.abs(M)))
    one = kepler_increment(M[:, :201], esinE0, ecosE0)
    assert np.abs(dE[:, 1000:1201] - (one + 10 * np.pi)).max() < 1e-12


@pytest.mark.parametrize("ecc,tol", [(0.01, 1e-11), (0.724, 1e-7), (0.9, 1e-7), (0.95, 1e-7)])
def test_anomaly_guess_is_near_the_root(ecc, tol):
    """The dense-grid start (a quintic Hermite in M on panels uniform in the
    anomaly) against Kepler's equation solved from Danby's start, over four
    orbits at 60 s: measured 1.2e-12, 5.9e-8, 3.3e-8 and 2.3e-8 rad (the
    panels grow with e past 0.724). Outside the grid's range it holds the
    end values: a start only, Newton's method gives the answer."""
    sma = 6578.0 / (1.0 - ecc)
    s = leader_state(sma, ecc, 28.5, 40.0, 70.0, 20.0)[None]
    ac = anomaly_constants(s, MU)
    M = ac.n[:, None] * grid(s[0])[None]
    exact = kepler_increment(M, ac.esinE0[:, None], ac.ecosE0[:, None])
    assert np.abs(anomaly_guess(M, ac.esinE0, ac.ecosE0) - exact).max() < tol
    held = anomaly_guess(np.array([[-1.0, 3.0]]), ac.esinE0, ac.ecosE0)
    assert held[0, 0] == 0.0
    assert held[0, 1] == pytest.approx(kepler_increment(np.array([3.0]), ac.esinE0, ac.ecosE0)[0], abs=1e-12)


@pytest.mark.parametrize("name", ORBITS)
def test_tangent_at_anomaly_equals_tangent_at_its_time(name):
    """Given the anomaly instead of the time: the time it returns is Kepler's
    equation in the eccentric anomaly, M = dE + e sin E0 (1 - cos dE) -
    e cos E0 sin dE (a formula apart from its universal-variable one), to
    1e-9 s of up to 3.4e5 s (measured 6e-11: ulps of the times); and at
    that time the tangent equals the one of :func:`kepler_tangent`, which
    solves Kepler's equation, to 2e-13 of its scale (measured 2.4e-14: the
    solved anomaly's round-off, grown over four orbits). Multiples of 2 pi
    and zero are in."""
    s = leader_state(*ORBITS[name])[None]
    dE = np.concatenate([[0.0, 1e-9, 2 * np.pi, 4 * np.pi], np.linspace(0.0, 8 * np.pi, 97)[1:] - 0.05])[None]
    d = np.array([[0.3, -0.5, 0.7, 1e-5, -2e-5, 3e-5]])
    t, x, dx = kepler_tangent_at_anomaly(s, d, dE, MU)
    ac = anomaly_constants(s, MU)
    t_ea = (dE + ac.esinE0[:, None] * (1.0 - np.cos(dE)) - ac.ecosE0[:, None] * np.sin(dE)) / ac.n[:, None]
    assert np.abs(t - t_ea).max() < 1e-9
    x2, dx2 = kepler_tangent(s, d, t, MU)
    assert np.abs(x - x2).max() < TOL_POS_KM
    for sl in (slice(0, 3), slice(3, 6)):
        assert np.abs(dx[..., sl] - dx2[..., sl]).max() < 2e-13 * np.abs(dx2[..., sl]).max()
    # Several directions at once (the matrix's columns) give the same.
    dirs = np.concatenate([d[:, None], np.broadcast_to(np.eye(6), (1, 6, 6))], axis=1)
    tm, xm, dm = kepler_tangent_at_anomaly(s, dirs, dE, MU)
    assert np.array_equal(tm, t)
    assert np.abs(dm[:, :, 0] - dx).max() <= 1e-14 * np.abs(dx).max()
    assert np.abs(np.einsum("nkjc,nj->nkc", dm[:, :, 1:], d) - dx).max() < 1e-12 * np.abs(dx).max()


@pytest.mark.parametrize("name", ORBITS)
def test_an_anomaly_guess_changes_the_tangent_by_round_off_only(name):
    """Newton's iteration from a guessed anomaly (here the root off by
    +-1e-6 rad, the second-order model's quintic being within 1.2e-6 at
    e = 0.9) converges to the same tolerance as from the starter: the
    tangents agree to 2e-13 of their scale (measured 1.7e-14)."""
    s = leader_state(*ORBITS[name])[None]
    t = grid(s[0])[None]
    d = np.array([[0.3, -0.5, 0.7, 1e-5, -2e-5, 3e-5]])
    ac = anomaly_constants(s, MU)
    dE = kepler_increment(ac.n[:, None] * t, ac.esinE0[:, None], ac.ecosE0[:, None])
    off = 1e-6 * np.where(np.arange(t.shape[1]) % 2, 1.0, -1.0)
    _, ref = kepler_tangent(s, d, t, MU, positions_only=True)
    _, got = kepler_tangent(s, d, t, MU, positions_only=True, anomaly_guess=dE + off)
    assert np.abs(got - ref).max() < 2e-13 * np.abs(ref).max()


@pytest.mark.parametrize("name", ORBITS)
def test_factored_stm_is_the_matrix_of_six_tangents(name):
    """The factored matrix (f, g, f_dot, g_dot and their partials in the
    three invariants) against the six tangents of the unit directions, as
    Phi d (one d per case, and one per anomaly) and as Phi_pos^T a, with
    every component nonzero: 1e-13 of the scale (measured 1.2e-14:
    round-off); the positions-only form gives the same position rows bit
    for bit."""
    s = leader_state(*ORBITS[name])[None]
    dE = np.concatenate([[0.0, 1e-9, 2 * np.pi], np.linspace(0.0, 8 * np.pi, 97)[1:] - 0.05])[None]
    F = kepler_stm_at_anomaly(s, dE, MU)
    t, x, cols = kepler_tangent_at_anomaly(s, np.eye(6)[None], dE, MU)
    assert np.array_equal(F.t, t) and np.array_equal(F.x, x)
    Phi = np.swapaxes(cols, -1, -2)                                   # (1, K, 6, 6)
    d = np.array([[0.3, -0.5, 0.7, 1e-5, -2e-5, 3e-5]])
    ref = np.einsum("nkij,nj->nki", Phi, d)
    for sl in (slice(0, 3), slice(3, 6)):
        assert np.abs(F.apply(d)[..., sl] - ref[..., sl]).max() < 1e-13 * np.abs(ref[..., sl]).max()
    # A perturbation per anomaly (the second-order model's integral), every component nonzero.
    dk = d[:, None, :] * (1.0 + np.linspace(0.0, 2.0, dE.shape[1]))[None, :, None] * np.array([1, -2, 3, 1, 2, -1])
    refk = np.einsum("nkij,nkj->nki", Phi, dk)
    for sl in (slice(0, 3), slice(3, 6)):
        assert np.abs(F.apply(dk)[..., sl] - refk[..., sl]).max() < 1e-13 * np.abs(refk[..., sl]).max()
    a = np.stack([np.sin(dE[0]), np.cos(3 * dE[0]) + 0.1, np.full(dE.shape[1], -0.4)], axis=-1)[None]
    reft = np.einsum("nkij,nki->nkj", Phi[:, :, :3], a)
    assert np.abs(F.transpose_positions(a) - reft).max() < 1e-13 * np.abs(reft).max()
    P = kepler_stm_at_anomaly(s, dE, MU, positions_only=True)
    assert np.array_equal(P.apply(d), F.apply(d)[..., :3])
    assert np.array_equal(P.apply(dk), F.apply(dk)[..., :3])
    assert np.array_equal(P.transpose_positions(a), F.transpose_positions(a))
    assert np.array_equal(F.at(slice(3, 9)).apply(d), F.apply(d)[:, 3:9])


def test_tangent_is_symplectic_and_second_order():
    """Phi from six tangents satisfies Phi^T J Phi = J (two-body flow is
    Hamiltonian), and the exact Kepler difference minus the tangent shrinks
    as the square of the perturbation (it is the first-order term)."""
    s = leader_state(*ORBITS["skewed-gto"])[None]
    t = grid(s[0])[None, ::50]
    Phi = np.stack([kepler_tangent(s, e[None], t, MU)[1][0] for e in np.eye(6)], axis=-1)
    J = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.eye(3), np.zeros((3, 3))]])
    defect = np.einsum("tji,jk,tkl->til", Phi, J, Phi) - J
    # Entries of Phi reach 1e6 (s), so products reach 1e12: 1e-16 of that.
    assert np.abs(defect).max() < 1e-16 * np.abs(Phi).max() ** 2
    d = np.array([[0.3, -0.5, 0.7, 1e-5, -2e-5, 3e-5]])
    x0 = truth.kepler_propagate(s, t[0], MU)
    _, dx = kepler_tangent(s, d, t, MU)
    rem = [np.abs(truth.kepler_propagate(s + e * d, t[0], MU) - x0 - e * dx)[..., :3].max()
           for e in (1e-2, 1e-3)]
    assert 90 < rem[0] / rem[1] < 110  # second order: ratio 100


# Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed. (2013),
# Example 2-4 (pp. 94-95): Kepler's problem over 40 min with
# mu = 398600.4418 km^3/s^2. The book prints the answer to 1e-4 km and 1e-6
# km/s, so both solvers must agree with it to half a unit of those digits.
VALLADO_2_4_STATE0 = (1131.340, -2282.343, 6672.423, -5.64305, 4.30333, 2.42879)
VALLADO_2_4_DT_S = 40.0 * 60.0
VALLADO_2_4_STATE1 = (-4219.7527, 4363.0292, -3958.7666, 3.689866, -1.916735, -6.112511)
TOL_PRINTED_KM, TOL_PRINTED_KM_S = 0.5e-4, 0.5e-6


@pytest.mark.parametrize("solver", ["model", "truth"])
def test_vallado_example_2_4(solver):
    import truth
    s0 = np.array([VALLADO_2_4_STATE0])
    t = np.array([[VALLADO_2_4_DT_S]])
    fn = kepler_states if solver == "model" else truth.kepler_propagate
    s1 = fn(s0, t, 398600.4418)[0, 0]
    ref = np.array(VALLADO_2_4_STATE1)
    assert np.max(np.abs(s1[:3] - ref[:3])) <= TOL_PRINTED_KM, s1[:3] - ref[:3]
    assert np.max(np.abs(s1[3:] - ref[3:])) <= TOL_PRINTED_KM_S, s1[3:] - ref[3:]

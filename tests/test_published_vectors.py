"""Published vectors, cited: the linear models against numbers printed or
pinned outside this project.

- Yamanaka and Ankersen, "New State Transition Matrix for Relative Motion
  on an Arbitrary Elliptical Orbit", JGCD 25(1), 2002, Table 1's case:
  e = 0.1 and 0.7, perigee height 500 km, i = 30 deg, RAAN = argument of
  perigee = 0, true anomaly 45 deg at the start; the chaser at [100, 10,
  10] m and [0.1, 0.1, 0.1] m/s in YA's frame (x along-track, y = -orbit
  normal, z = -radial; the velocity relative to the rotating frame). The
  chaser positions below are the ones an independent public implementation
  of YA's STM pins for that case (mu = 3.98600936839470e14 m^3/s^2, R =
  6,378,136.3 m), at t = 13,260 s (e = 0.1) and 69,060 s (e = 0.7).
- Vallado, *Fundamentals of Astrodynamics and Applications*, Example 6-14:
  the Hill-Clohessy-Wiltshire solution at altitude 590 km (R = 6378.1363
  km, mu = 398600.4415 km^3/s^2), from r0 = 0, v0 = [-0.1, -0.04, -0.02]
  km/s in RSW, after 300 s.

`yamanaka-ankersen` equals the paper's eqs. 1-4 to round-off
(tests/test_models.py), so the first vector checks the paper's model too.
"""

import numpy as np
import pytest

from truth.kepler import kepler_propagate
from vtxo_validate import models
from vtxo_validate.models._frames import hill_axes
from vtxo_validate.models.batch import ModelBatch
from vtxo_validate.models.hcw import cw_solution
from vtxo_validate.models.yamanaka_ankersen import ya_axes
from vtxo_validate.orbital.kepler import elements_to_state

MU_YA = 3.98600936839470e5      # km^3/s^2 (the implementation's 3.98600936839470e14 m^3/s^2)
R_YA = 6378.1363                # km
YA_CASES = [  # e, t (s), chaser position at t in YA's frame (m)
    (0.1, 13_260.0, [-2908.182250516494, 6.202752618784139, 195.5364351224569]),
    (0.7, 69_060.0, [-10326.759184987815, 6.20243448860358, 3260.6919703051335]),
]


def _ya_to_eci(C, w, x, v):
    """A relative state in the rotating frame C (rows) to ECI: rho = C^T x,
    rho_dot = C^T v + omega x rho (the inverse of _frames.to_frame)."""
    rho = C.T @ x
    return rho, C.T @ v + np.cross(w, rho)


@pytest.mark.parametrize("model", ["yamanaka-ankersen", "calhoun-shah"])
@pytest.mark.parametrize("e,t,want", YA_CASES)
def test_yamanaka_ankersen_table_1_case(model, e, t, want):
    """Within 1 mm of the pinned chaser positions (3-10 km from the
    target). The tolerance: the two implementations differ in their Kepler
    solves and their sums, both near 1e-12 of the 10^4 m range, and 1 mm
    is far below the first-order theory's own error at these ranges; a
    wrong frame axis, sign or anomaly would move them by metres or more."""
    rp = R_YA + 500.0
    a = rp / (1.0 - e)
    leader0 = elements_to_state(a, e, np.radians(30.0), 0.0, 0.0, np.radians(45.0), MU_YA)
    C0, w0 = ya_axes(leader0)
    rho0, rhod0 = _ya_to_eci(C0, w0, np.array([0.1, 0.01, 0.01]), np.array([1e-4, 1e-4, 1e-4]))
    batch = ModelBatch(leader0=leader0[None], sep0=rho0[None], relv0=rhod0[None], t=np.array([[0.0, t]]), n=None,
                       mu=np.array([MU_YA]), kp=None, kd=None, case_ids=("ya",))
    rho = models.get(model).propagate(batch)[0, -1]
    leader_t = kepler_propagate(leader0[None], np.array([t]), MU_YA)[0, 0]   # the truth's own exact Kepler
    C, _ = ya_axes(leader_t)
    got_m = 1000.0 * (C @ rho)
    assert got_m == pytest.approx(want, abs=1e-3)


def test_vallado_example_6_14_hcw():
    """The printed r and v after 300 s, to 1e-9 km and 1e-12 km/s
    (Vallado prints 15 digits; the closed form is evaluated to round-off).
    The velocity is the time derivative of cw_solution's position formulas,
    written out here (x0 = 0): vx = c vx0 + 2 s vy0, vy = -2 s vx0 + (4 c - 3)
    vy0, vz = c vz0, with s, c of n t; and cw_solution's own positions at t
    +- 1 ms agree with it to the central difference's round-off (3e-11 km/s)."""
    mu, a = 398600.4415, 6378.1363 + 590.0
    n = np.array([np.sqrt(mu / a ** 3)])
    x0, v0 = np.zeros((1, 3)), np.array([[-0.1, -0.04, -0.02]])
    h = 1e-3
    r = cw_solution(x0, v0, n, np.array([[300.0 - h, 300.0, 300.0 + h]]))[0]
    assert r[1] == pytest.approx([-33.345724432187964, -1.473560307487475, -5.894530311607677], abs=1e-9)
    s_, c_ = np.sin(n[0] * 300.0), np.cos(n[0] * 300.0)
    vx0, vy0, vz0 = v0[0]
    v = np.array([c_ * vx0 + 2 * s_ * vy0, -2 * s_ * vx0 + (4 * c_ - 3) * vy0, c_ * vz0])
    want_v = [-0.120337093866688, 0.032387584447866, -0.018949031717993]
    assert v == pytest.approx(want_v, abs=1e-12)
    assert (r[2] - r[0]) / (2 * h) == pytest.approx(want_v, abs=3e-11)


def test_vallado_example_6_14_through_the_hcw_model():
    """The same example through the model's frames: a circular leader at
    590 km with every angle nonzero, the RSW state rotated into ECI, and
    rho(300 s) rotated back into the leader's RSW at 300 s."""
    mu, a = 398600.4415, 6378.1363 + 590.0
    leader0 = elements_to_state(a, 0.0, np.radians(51.6), np.radians(40.0), 0.0, np.radians(70.0), mu)
    C0, w0 = hill_axes(leader0)
    rho0, rhod0 = _ya_to_eci(C0, w0, np.zeros(3), np.array([-0.1, -0.04, -0.02]))
    batch = ModelBatch(leader0=leader0[None], sep0=rho0[None], relv0=rhod0[None], t=np.array([[0.0, 300.0]]),
                       n=None, mu=np.array([mu]), kp=None, kd=None, case_ids=("v",))
    rho = models.get("hcw").propagate(batch)[0, -1]
    C, _ = hill_axes(kepler_propagate(leader0[None], np.array([300.0]), mu)[0, 0])
    assert C @ rho == pytest.approx([-33.345724432187964, -1.473560307487475, -5.894530311607677], abs=1e-9)

"""The truth integrator against the exact two-body solution (its oracle)."""

import numpy as np
import pytest

import truth
from vtxo_validate.engine import padded_grids
from vtxo_validate.registry import load_registry

from .conftest import MU, ORBITS, grid, leader_state

#: 1 mm over four orbits: the floor issue 2 asks for. Measured worst case on
#: the registry: 0.41 mm (drift-1000m-gto, 2,437 km apart at the end).
TOL_RHO_KM = 1e-6
#: Leader absolute position: 1 cm over four orbits (measured worst 6.2 mm,
#: heo-proba3 over 78 h). Only the relative state is held to 1 mm; the
#: leader's error moves rho by (|rho|/r) of it, under 0.4 mm here.
TOL_LEADER_KM = 1e-5


def _exact(leader0, follower0, t, mu):
    kl = truth.kepler_propagate(leader0, t, mu)
    kf = truth.kepler_propagate(follower0, t, mu)
    return kl, kf - kl


def test_every_registry_case_within_1mm_of_exact_kepler():
    cases = load_registry()
    t, n = padded_grids(cases)
    l0 = np.array([c.leader_state0_km_kms for c in cases])
    f0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    lead, rho, _ = truth.propagate(l0, f0, t, mu, n_eval=n)
    kl, krho = _exact(l0, f0, t, mu)
    for i, c in enumerate(cases):
        k = n[i]
        e_rho = np.linalg.norm(rho[i, :k, :3] - krho[i, :k, :3], axis=1).max()
        e_lead = np.linalg.norm(lead[i, :k, :3] - kl[i, :k, :3], axis=1).max()
        assert e_rho < TOL_RHO_KM, f"{c.case_id}: rho error {e_rho * 1e6:.3f} mm"
        assert e_lead < TOL_LEADER_KM, f"{c.case_id}: leader error {e_lead * 1e6:.3f} mm"
        assert np.all(np.isnan(rho[i, k:]))


@pytest.mark.parametrize("name", ["skewed-gto", "molniya", "leo-circular"])
def test_all_components_nonzero_offset_and_velocity(name):
    l0 = leader_state(*ORBITS[name])[None]
    f0 = l0 + np.array([[0.31, -0.47, 0.22, 2e-5, -1.3e-5, 0.8e-5]])
    t = grid(l0[0])[None]
    lead, rho, st = truth.propagate(l0, f0, t, MU)
    _, krho = _exact(l0, f0, t, MU)
    assert np.linalg.norm(rho[0, :, :3] - krho[0, :, :3], axis=1).max() < TOL_RHO_KM
    # Velocity: 1 mm over the orbit's time scale, i.e. 1e-9 km/s.
    assert np.abs(rho[0, :, 3:] - krho[0, :, 3:]).max() < 1e-9
    assert st["steps"][0] > 0


def test_batch_matches_single_case_and_repeats_bit_for_bit():
    l0 = np.stack([leader_state(*ORBITS[k]) for k in ("skewed-gto", "molniya")])
    f0 = l0 + np.array([0.1, 0.2, -0.3, 0, 0, 0])
    t = np.stack([grid(l0[0], step=300.0)[:400], grid(l0[0], step=300.0)[:400]])
    _, rho_b, _ = truth.propagate(l0, f0, t, MU)
    _, rho_1, _ = truth.propagate(l0[1:], f0[1:], t[1:], MU)
    # Batching changes only the BLAS summation order; the ulp-level change of
    # the error estimate can shift the adaptive step sequence, which moves the
    # answer inside the integration error. 1 um bound, measured 8e-11 km.
    assert np.abs(rho_b[1] - rho_1[0]).max() < 1e-9
    _, rho_again, _ = truth.propagate(l0, f0, t, MU)
    assert np.array_equal(rho_b, rho_again)


def test_cancellation_safe_at_one_metre():
    """A 1 m offset: the relative state keeps full precision (Encke form)."""
    l0 = leader_state(*ORBITS["paper-gto"])[None]
    f0 = l0 + np.array([[1e-3, 0.0, 0.0, 0, 0, 0]])
    t = grid(l0[0], orbits=1.0)[None]
    _, rho, _ = truth.propagate(l0, f0, t, MU)
    _, krho = _exact(l0, f0, t, MU)
    # 1 um at a 1 m offset; a naive difference of two absolute states loses ~1e-9 km to round-off.
    assert np.linalg.norm(rho[0, :, :3] - krho[0, :, :3], axis=1).max() < 1e-9

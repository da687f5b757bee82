"""GMAT as the authority: the committed GMAT ephemerides
(tests/authorities/gmat/, written by tools/gmat_authorities.py) replayed on
the satkit truth, from the very states GMAT started from, with GMAT's
settings. Tolerances come from what the two engines do differently, each
stated with its reason; drag, where they use different atmospheres, is
measured and bounded, not matched."""

import json
from pathlib import Path

import numpy as np
import pytest

import truth
from truth import satkit_backend

AUTH = sorted((Path(__file__).resolve().parent / "authorities" / "gmat").glob("*.json"))
pytestmark = pytest.mark.skipif(not satkit_backend.available(), reason="satkit not installed")

#: rho, no drag: GMAT's states are EarthMJ2000Eq, satkit's GCRF; the frame
#: bias between them (23 mas, 1.1e-7 rad) rotates rho by 1.1e-7 of its size,
#: and the two engines' Earth-orientation models turn the gravity field
#: differently on inclined orbits (measured: the leaders part by 1-2 m over
#: three or four HEO/GTO orbits, 5e-8 of the radius, and rho by 1.6e-7 of
#: itself). 5e-7 of |rho| is three times the worst measured, plus 1 mm for
#: the integrators' floors (GMAT RK89 at 1e-12, satkit RKV98 at 1e-13).
TOL_REL_RHO = 5e-7
TOL_RHO_FLOOR_KM = 1e-6
#: Leader, no drag: 5 m (measured 5.5 cm equatorial, 2.0 m on the HEO).
TOL_LEADER_KM = 5e-3
#: Drag: satkit's NRLMSISE-00 with the March 2026 space weather against
#: GMAT's Jacchia-Roberts at a constant F10.7 of 150 and Kp 3 (the density
#: models and their inputs differ by tens of percent at perigee). Measured:
#: the GTO leaders part by 4.6 km and rho by 95 m over four orbits, the LEO
#: ones by 2.5 km and 11 m over eight. Bounded at twice that, and required
#: to be far above the no-drag agreement, so that it is the drag.
DRAG_BOUNDS_M = {"gto-8x8-sun-moon-srp-drag": 200.0, "leo-8x8-drag": 25.0}


def _replay(doc):
    t = np.array(doc["t_s"])
    fo = doc["forces"]
    forces = {k: fo[k] for k in ("gravity_model", "gravity_degree", "gravity_order", "sun", "moon", "srp", "drag")}
    lt, rt, _ = satkit_backend.propagate(np.array([doc["leader0"]]), np.array([doc["follower0"]]), t[None],
                                         np.array([len(t)]), [doc["epoch_utc"]], [forces],
                                         [doc["leader_properties"]], [doc["follower_properties"]])
    return t, lt[0], rt[0]


def test_the_authorities_are_there():
    assert len(AUTH) >= 8, "tests/authorities/gmat/ is missing GMAT's ephemerides"


@pytest.mark.parametrize("path", AUTH, ids=[p.stem for p in AUTH])
def test_satkit_agrees_with_gmat(path):
    doc = json.loads(path.read_text())
    assert doc["gmatpy"] == "0.2.1" and doc["frame"] == "EarthMJ2000Eq"
    t, lt, rt = _replay(doc)
    L, F = np.array(doc["leader"]), np.array(doc["follower"])
    rho_g = F - L
    d_rho = np.linalg.norm(rt[:, :3] - rho_g[:, :3], axis=1)
    d_lead = np.linalg.norm(lt[:, :3] - L[:, :3], axis=1)
    sep = np.linalg.norm(rho_g[:, :3], axis=1)
    print(f"{doc['case']}: leader {d_lead.max() * 1e3:.3f} m, rho {d_rho.max() * 1e3:.4f} m "
          f"({np.max(d_rho / sep):.2e} of |rho|)")
    if doc["forces"]["drag"]:
        assert d_rho.max() * 1e3 < DRAG_BOUNDS_M[doc["case"]]
        assert d_rho.max() > 100 * (TOL_REL_RHO * sep.max() + TOL_RHO_FLOOR_KM)  # it is the drag, not the frames
    else:
        assert np.all(d_rho <= TOL_REL_RHO * sep + TOL_RHO_FLOOR_KM), np.max(d_rho / sep)
        assert d_lead.max() <= TOL_LEADER_KM


def test_encke_truth_agrees_with_gmat_point_mass():
    """The default truth (Encke form, Taylor integrator) at GMAT's GM against
    GMAT's point-mass run: both are two-body motion, so within the integrators'
    floors (1 mm; measured well under it)."""
    doc = json.loads(next(p for p in AUTH if p.stem == "gto-point-mass").read_text())
    t = np.array(doc["t_s"])[None]
    _, rho, _ = truth.propagate(np.array([doc["leader0"]]), np.array([doc["follower0"]]), t, doc["gm_km3_s2"])
    rho_g = np.array(doc["follower"]) - np.array(doc["leader"])
    assert np.linalg.norm(rho[0, :, :3] - rho_g[:, :3], axis=1).max() < 1e-6

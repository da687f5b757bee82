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
#: three or four HEO/GTO orbits, 5e-8 of the radius, and rho by 1.5e-7 of
#: itself). 5e-7 of |rho| is three times the worst measured, plus 1 mm for
#: the integrators' floors (GMAT RK89 at 1e-12, satkit RKV98 at 1e-15).
TOL_REL_RHO = 5e-7
TOL_RHO_FLOOR_KM = 1e-6
#: Leader, no drag: 5 m (measured 5.5 cm equatorial, 2.0 m on the HEO).
TOL_LEADER_KM = 5e-3
#: Drag: satkit's NRLMSISE-00 with the March 2026 space weather against
#: GMAT's Jacchia-Roberts at a constant F10.7 of 150 and Kp 3 (the density
#: models and their inputs differ by tens of percent at perigee). The lens
#: craft's Cd A / m is 0.70 of the detector craft's, so drag is differential:
#: over four GTO orbits it moves rho by 1.45 km on satkit and 2.68 km on GMAT
#: (GMAT's perigee density about 1.85 times satkit's), and the two rho part
#: by 1.37 km; over eight LEO orbits by 0.95 and 1.70 km, parting by 0.76 km
#: (tools: the no-drag replay beside each). Bounded at 1.5 times that, and
#: required to be far above the no-drag agreement, so that it is the drag.
DRAG_BOUNDS_M = {"gto-8x8-sun-moon-srp-drag": 2050.0, "leo-8x8-drag": 1150.0}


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


GMAT = pytest.mark.skipif(not __import__("truth.gmat_backend").gmat_backend.available()[0],
                          reason="GMAT not available (set VTXO_GMAT_PYTHON to a Python >= 3.12 with gmatpy)")

GMAT_CASE = """\
family = "gmat"
description = "the gto-8x8-sun-moon-srp authority, as a case on the gmat backend"
[formation]
separation_km = [0.1, 0.0, 0.0]
[run]
orbits = 4
sample_step_s = 300.0
[gate]
max_error_percent = 70.0
[truth]
backend = "gmat"
epoch_utc = "2026-03-20T00:00:00Z"
gravity_model = "EGM96"
gravity_degree = 8
sun = true
moon = true
srp = true
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""


@GMAT
def test_gmat_backend_reproduces_its_committed_authority(tmp_path):
    """The same settings through the harness's gmat backend give GMAT's
    committed ephemeris (same engine, same inputs; 1 um for the initial states,
    which the harness converts from elements itself)."""
    import vtxo_validate as vv

    from .campaign_cases import write_cases
    (c,) = vv.load_cases(write_cases(tmp_path / "c", gmat=GMAT_CASE))
    r = vv.run([c], out=tmp_path / "o", jobs=1, figures=False)
    doc = json.loads(next(p for p in AUTH if p.stem == "gto-8x8-sun-moon-srp").read_text())
    ts = r.timeseries("gmat-gto")
    rho = ts[["rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km"]].to_numpy()
    rho_g = (np.array(doc["follower"]) - np.array(doc["leader"]))[:, :3]
    assert len(rho) == len(rho_g)
    assert np.linalg.norm(rho - rho_g, axis=1).max() < 1e-6


def test_gmat_backend_without_gmat_is_a_clear_error(tmp_path, capsys, monkeypatch):
    from truth import gmat_backend
    from vtxo_validate.cli import main

    from .campaign_cases import write_cases
    monkeypatch.setattr(gmat_backend, "_in_process", lambda: False)
    monkeypatch.setattr(gmat_backend, "_AVAILABLE", {})
    monkeypatch.setenv(gmat_backend.ENV, str(tmp_path / "no-python"))
    d = write_cases(tmp_path / "c", gmat=GMAT_CASE)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "truth.backend: GMAT is not available" in err and "VTXO_GMAT_PYTHON=" in err and "no-python" in err
    monkeypatch.delenv(gmat_backend.ENV)
    monkeypatch.setattr(gmat_backend, "_AVAILABLE", {})
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "set VTXO_GMAT_PYTHON to such an interpreter" in capsys.readouterr().err

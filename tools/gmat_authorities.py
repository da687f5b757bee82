"""Write GMAT's reference ephemerides of the VTXO pair into tests/authorities/gmat/.

Run under Python >= 3.12 with gmatpy (GMAT's standalone Python engine):

    python3.12 -m venv /tmp/gmat && /tmp/gmat/bin/pip install gmatpy==0.2.1
    /tmp/gmat/bin/python tools/gmat_authorities.py

It imports nothing of this project: each case's initial states are computed
here from Keplerian elements (Vallado, Algorithm 10) and written beside
GMAT's output, so the replaying test (tests/test_gmat_authorities.py) starts
its own truth from exactly the states GMAT started from. One JSON file per
case: the settings given to GMAT, GMAT's version, and both spacecraft's
EarthMJ2000Eq states (km, km/s) on the sample grid.
"""

import json
import math
from pathlib import Path

import gmatpy

OUT = Path(__file__).resolve().parent.parent / "tests" / "authorities" / "gmat"
EPOCH_UTC = "2026-03-20T00:00:00Z"
#: EGM96's GM (its coefficient file's), which GMAT's gravity field uses.
GM_km3_s2 = 398600.4415
#: GMAT's integrator accuracy (its RungeKutta89 error control), the setting
#: the real-environment notes found to agree with satkit at 1e-8 of rho.
ACCURACY = 1e-12
SAMPLE_STEP_S = 300.0

#: The VTXO pair (the registry's defaults): a 12 kg 6U lens craft and a 180 kg
#: ESPA-class detector craft, with different Cd A / m and Cr A / m.
LEADER = {"mass_kg": 12.0, "drag_area_m2": 0.07, "srp_area_m2": 0.1, "cd": 2.2, "cr": 1.5}
FOLLOWER = {"mass_kg": 180.0, "drag_area_m2": 1.5, "srp_area_m2": 1.5, "cd": 2.2, "cr": 1.3}

ORBITS = {  # perigee radius km, apogee radius km, inc, raan, aop, ta (deg)
    "gto": (6778.0, 42164.0, 0.0, 0.0, 0.0, 0.0),
    "gto-inclined": (6778.0, 42164.0, 27.0, 40.0, 178.0, 33.0),
    "heo": (7000.0, 40000.0, 63.4, 300.0, 270.0, 10.0),
    "leo": (6778.0, 6798.0, 51.6, 120.0, 30.0, 45.0),
}

PM = dict(degree=0, sun=False, moon=False, srp=False, drag=False)
CASES = {  # name: (orbit, orbits, separation km, forces)
    "gto-point-mass": ("gto", 4, (0.1, 0.0, 0.0), PM),
    "gto-j2": ("gto", 4, (0.1, 0.0, 0.0), dict(PM, degree=2, order=0)),
    "gto-8x8": ("gto", 4, (0.1, 0.0, 0.0), dict(PM, degree=8)),
    "gto-8x8-sun-moon": ("gto", 4, (0.1, 0.0, 0.0), dict(PM, degree=8, sun=True, moon=True)),
    "gto-8x8-sun-moon-srp": ("gto", 4, (0.1, 0.0, 0.0), dict(PM, degree=8, sun=True, moon=True, srp=True)),
    "gto-8x8-sun-moon-srp-drag": ("gto", 4, (0.1, 0.0, 0.0),
                                  dict(PM, degree=8, sun=True, moon=True, srp=True, drag=True)),
    "gto-inclined-1km-8x8-sun-moon-srp": ("gto-inclined", 4, (0.6, -0.5, 0.62),
                                          dict(PM, degree=8, sun=True, moon=True, srp=True)),
    "heo-8x8-sun-moon-srp": ("heo", 3, (0.3, -0.2, 0.25), dict(PM, degree=8, sun=True, moon=True, srp=True)),
    "leo-8x8-drag": ("leo", 8, (0.1, 0.05, -0.08), dict(PM, degree=8, drag=True)),
}


def state_from_elements(rp, ra, inc, raan, aop, ta, mu=GM_km3_s2):
    """ECI state from perigee/apogee radii and angles in degrees (Vallado, Algorithm 10)."""
    a, e = 0.5 * (rp + ra), (ra - rp) / (ra + rp)
    i, Om, w, nu = (math.radians(x) for x in (inc, raan, aop, ta))
    p = a * (1 - e * e)
    r = p / (1 + e * math.cos(nu))
    rpf = (r * math.cos(nu), r * math.sin(nu), 0.0)
    vpf = (-math.sqrt(mu / p) * math.sin(nu), math.sqrt(mu / p) * (e + math.cos(nu)), 0.0)
    cO, sO, ci, si, cw, sw = math.cos(Om), math.sin(Om), math.cos(i), math.sin(i), math.cos(w), math.sin(w)
    Q = ((cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si),
         (sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si),
         (sw * si, cw * si, ci))
    rot = lambda v: tuple(sum(Q[k][j] * v[j] for j in range(3)) for k in range(3))  # noqa: E731
    return rot(rpf) + rot(vpf), 2 * math.pi * math.sqrt(a ** 3 / mu)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for name, (orbit, n_orbits, sep, f) in CASES.items():
        leader0, period = state_from_elements(*ORBITS[orbit])
        follower0 = tuple(x + d for x, d in zip(leader0, sep + (0.0, 0.0, 0.0)))
        duration = n_orbits * period
        times = [k * SAMPLE_STEP_S for k in range(int(duration // SAMPLE_STEP_S) + 1)] + [duration]
        forces = gmatpy.ForceModel(gravity_model="EGM96", degree=f["degree"], order=f.get("order"),
                                   sun=f["sun"], moon=f["moon"], srp=f["srp"], drag=f["drag"])
        out = gmatpy.propagate_many({"leader": leader0, "follower": follower0}, EPOCH_UTC, times, forces=forces,
                                    spacecraft={"leader": gmatpy.Spacecraft(**LEADER),
                                                "follower": gmatpy.Spacecraft(**FOLLOWER)},
                                    accuracy=ACCURACY)
        doc = {
            "case": name, "generator": "tools/gmat_authorities.py", "gmatpy": gmatpy.__version__,
            "frame": "EarthMJ2000Eq", "units": "km, km/s, s from epoch_utc",
            "epoch_utc": EPOCH_UTC, "orbit": orbit, "elements": ORBITS[orbit], "orbits": n_orbits,
            "gm_km3_s2": GM_km3_s2, "accuracy": ACCURACY,
            "forces": {"gravity_model": "EGM96", "gravity_degree": f["degree"],
                       "gravity_order": f.get("order", f["degree"]), "sun": f["sun"], "moon": f["moon"],
                       "srp": f["srp"], "drag": f["drag"],
                       "drag_model": "JacchiaRoberts, constant F10.7 = F10.7a = 150, Kp = 3" if f["drag"] else None},
            "leader_properties": LEADER, "follower_properties": FOLLOWER,
            "leader0": list(leader0), "follower0": list(follower0),
            "t_s": [s.time_s for s in out["leader"]],
            "leader": [list(s.state) for s in out["leader"]],
            "follower": [list(s.state) for s in out["follower"]],
        }
        (OUT / f"{name}.json").write_text(json.dumps(doc, indent=1) + "\n")
        print(f"{name}: {len(times)} samples over {n_orbits} orbits")


if __name__ == "__main__":
    main()

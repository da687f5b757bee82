"""Time the controlled analyses on the paper's GTO (cases/analysis-gto.toml,
Kp = Kd = I, four orbits) against a named baseline in the same run.

- one controlled four-orbit run: vtxo_validate.linear (Radau IIA in
  eccentric anomaly, graded start), one case, 60 s samples;
- the whole-sky pointing map at 5 deg (2,664 directions): three controlled
  runs give U(t), every direction is a matrix product (analysis.pointing);
- naive baseline: per direction, scipy.integrate.solve_ivp(method="RK45")
  on eqs. 1-4 over the four orbits (the leader from Kepler at each call),
  rtol 1e-8; timed on --naive directions and scaled to the 2,664 of the map.
  Its window Delta-V is compared with the map's for the same direction.

Usage: python3 benchmarks/bench_analysis.py [--naive 1] [--repeat 3]
"""

import argparse
import time

import numpy as np
from _timing import best_of
from scipy.integrate import solve_ivp

from vtxo_validate.cases.registry import load_registry
from vtxo_validate.deltav import analysis as an
from vtxo_validate.orbital.kepler import kepler_states
from vtxo_validate.orbital.linear import gravity_gradient, propagate_linear


def naive_direction(s, R, t_lo, t_hi):
    """Window Delta-V (km/s) from one RK45 run of eqs. 1-4 over four orbits."""
    l0 = s.leader0[None]

    def rhs(tt, x):
        G = gravity_gradient(kepler_states(l0, np.array([[tt]]), s.mu)[0, 0, :3], s.mu)
        return np.concatenate([x[3:], G @ (x[:3] + R) - s.kd @ x[3:] - s.kp @ x[:3]])

    t = np.arange(t_lo, t_hi + 1e-9, s.sample_step_s)
    sol = solve_ivp(rhs, (0.0, s.orbits * s.period_s), np.zeros(6), method="RK45", rtol=1e-8,
                    atol=1e-15, dense_output=True)
    x = sol.sol(t)
    u = -(s.kd @ x[3:] + s.kp @ x[:3])
    a = np.linalg.norm(u, axis=0)
    return float(np.sum(0.5 * (a[1:] + a[:-1]) * np.diff(t))), sol.nfev


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--naive", type=int, default=1, help="directions timed for the naive baseline")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    s = an.Setup.from_case([c for c in load_registry(analysis=True) if c.family == "analysis-gto"][0])

    def best(fn):
        return best_of(fn, a.repeat)

    t60 = np.arange(0.0, s.orbits * s.period_s, 60.0)
    R1 = an.r_ref_km([0.0, 0.0, 1.0], s.focal_m)
    _, one = best(lambda: propagate_linear(s.leader0[None], R1[None], np.zeros((1, 6)), t60[None], s.mu,
                                           kp=s.kp[None], kd=s.kd[None]))
    p, sky = best(lambda: an.pointing(s, 5.0))
    n_dir = len(p["ra_deg"])

    ta = s.apogee_time()
    H = s.window_h * 3600.0
    rng = np.random.default_rng(3)
    t0 = time.perf_counter()
    worst, nfev = 0.0, 0
    for _ in range(a.naive):
        k = int(rng.integers(n_dir))
        R = an.r_ref_km(an.radec_axis(p["ra_deg"][k], p["dec_deg"][k]), s.focal_m)
        dv, nf = naive_direction(s, R, ta - H / 2, ta + H / 2)
        nfev += nf
        worst = max(worst, abs(dv * an.KM_S_TO_MM_S - p["dv_mm_s"][k]) / p["dv_mm_s"][k])
    naive = (time.perf_counter() - t0) / a.naive

    print(f"{s.case_id}: Kp = Kd = I, {s.orbits:g} orbits, focal {s.focal_m:g} m (best of {a.repeat})")
    print(f"  one controlled four-orbit run (Radau IIA):      {one * 1e3:9.1f} ms")
    print(f"  naive solve_ivp RK45, one direction:            {naive * 1e3:9.1f} ms   "
          f"({nfev / a.naive:,.0f} rhs calls; {naive / one:6.0f}x the engine's run)")
    print(f"  whole-sky pointing map, {n_dir} directions:     {sky:9.2f} s")
    print(f"  naive RK45 map (scaled from {a.naive} direction(s)):   {naive * n_dir:9.0f} s   "
          f"({naive * n_dir / sky:8.0f}x the engine's map)")
    print(f"  naive vs map window Delta-V: max relative difference {worst:.1e}")


if __name__ == "__main__":
    main()

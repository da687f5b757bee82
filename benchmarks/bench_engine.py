"""Time the batched engine (truth + linear model + comparator) against named
baselines in the same run, on N generated four-orbit cases.

Baselines:
- naive: one case at a time with scipy.integrate.solve_ivp(DOP853) on the two
  spacecraft's absolute states (12 components) for truth and on eqs. 1-4
  (the leader's Kepler position per call) for the linear model, tolerances
  set for the same 1 mm floor; timed on a subset of the cases.
- kepler: the exact two-body solution of both spacecraft alone (the oracle),
  vectorized; the floor any truth of this problem pays for sampling.
- the truth's own dop853 integrator, beside its default (heyoka's Taylor).

Usage: python3 benchmarks/bench_engine.py [--n 200] [--naive 4] [--seed 1] [--repeat 3]
"""

import argparse
import dataclasses
import time

import numpy as np
from _timing import best_of
from scipy.integrate import solve_ivp

import truth
from vtxo_validate.cases.registry import load_registry
from vtxo_validate.cases.schema import padded_grids
from vtxo_validate.orbital.kepler import kepler_states
from vtxo_validate.orbital.linear import gravity_gradient, propagate_linear
from vtxo_validate.pipeline.engine import run_batch


def generated_cases(n, seed):
    """Eccentric, inclined orbits and skew offsets of 0.1-1 km (reproducible)."""
    rng = np.random.default_rng(seed)
    base = [c for c in load_registry() if c.case_id == "drift-100m-gto"][0]
    from vtxo_validate.orbital.kepler import elements_to_state, period_s
    out = []
    for k in range(n):
        rp = rng.uniform(6778, 9000)
        ra = rng.uniform(20000, 45000)
        a, e = 0.5 * (rp + ra), (ra - rp) / (ra + rp)
        ang = np.radians(rng.uniform([0, 0, 0, 0], [90, 360, 360, 360]))
        l0 = elements_to_state(a, e, *ang, base.mu_km3_s2)
        d = rng.normal(size=3)
        sep = tuple(rng.uniform(0.1, 1.0) * d / np.linalg.norm(d))
        per = float(period_s(l0, base.mu_km3_s2))
        out.append(dataclasses.replace(
            base, case_id=f"gen-{k}", leader_state0_km_kms=tuple(l0),
            follower_state0_km_kms=tuple(l0 + np.concatenate([sep, [0, 0, 0]])),
            separation_km=sep, period_s=per, duration_s=4 * per))
    return out


def naive_case(c):
    mu = c.mu_km3_s2
    t = c.time_grid()
    y0 = np.concatenate([c.leader_state0_km_kms, c.follower_state0_km_kms])

    def two(tt, y):
        r1, r2 = y[0:3], y[6:9]
        return np.concatenate([y[3:6], -mu * r1 / np.linalg.norm(r1) ** 3,
                               y[9:12], -mu * r2 / np.linalg.norm(r2) ** 3])
    s = solve_ivp(two, (0, t[-1]), y0, method="DOP853", t_eval=t, rtol=1e-13, atol=1e-12)
    rho_t = (s.y[6:9] - s.y[0:3]).T
    l0 = np.array([c.leader_state0_km_kms])
    R = np.array(c.separation_km)

    def lin(tt, x):
        G = gravity_gradient(kepler_states(l0, np.array([[tt]]), mu)[0, 0, :3], mu)
        return np.concatenate([x[3:], G @ x[:3] + G @ R])
    s2 = solve_ivp(lin, (0, t[-1]), np.zeros(6), method="DOP853", t_eval=t, rtol=1e-12, atol=1e-15)
    rho_l = R + s2.y[:3].T
    return 100 * np.linalg.norm(rho_l - rho_t, axis=1) / np.linalg.norm(rho_t, axis=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--naive", type=int, default=4, help="cases timed for the naive baseline")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats; the best is printed")
    a = ap.parse_args()
    cases = generated_cases(a.n, a.seed)
    run_batch(cases[:2])  # warm-up (imports, caches)

    def best(fn):
        """Best of --repeat runs, ms/case."""
        out, t = best_of(fn, a.repeat)
        return out, t / a.n * 1e3

    res, eng = best(lambda: run_batch(cases))
    # The named baseline of the compiled kernels: the same engine on its numpy
    # paths (VTXO_JIT=0), interleaved with the compiled runs.
    from vtxo_validate.orbital import jit
    eng_np = eng_c = float("inf")
    for _ in range(a.repeat):
        jit.ENABLED = False
        eng_np = min(eng_np, best_of(lambda: run_batch(cases), 1)[1] / a.n * 1e3)
        jit.ENABLED = True
        eng_c = min(eng_c, best_of(lambda: run_batch(cases), 1)[1] / a.n * 1e3)
    eng = min(eng, eng_c)
    l0 = np.array([c.leader_state0_km_kms for c in cases])
    f0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    sep = np.array([c.separation_km for c in cases])
    tg, n = padded_grids(cases)
    _, kep = best(lambda: truth.kepler_propagate(f0, tg, mu) - truth.kepler_propagate(l0, tg, mu))
    _, tru = best(lambda: truth.propagate(l0, f0, tg, mu, n_eval=n))
    _, tru_dop = best(lambda: truth.propagate(l0, f0, tg, mu, n_eval=n, integrator="dop853"))
    d0 = np.zeros((a.n, 6))
    _, lin_exact = best(lambda: propagate_linear(l0, sep, d0, tg, mu, n_eval=n, velocity=False))
    _, lin_gl3 = best(lambda: propagate_linear(l0, sep, d0, tg, mu, n_eval=n, velocity=False, method="gl3"))

    t0 = time.perf_counter()
    naive_pct = [naive_case(c) for c in cases[:a.naive]]
    nai = (time.perf_counter() - t0) / a.naive * 1e3
    agree = max(np.abs(p - r["error_percent"]).max() for p, r in zip(naive_pct, res))

    print(f"N = {a.n} four-orbit cases, 60 s samples (seed {a.seed})")
    print(f"  engine (truth + linear + comparator, batched): {eng:9.2f} ms/case")
    print(f"  naive per-case solve_ivp DOP853 ({a.naive} cases):   {nai:9.2f} ms/case"
          f"   engine is {nai / eng:6.1f}x faster")
    print(f"  exact-Kepler truth alone (vectorized):          {kep:9.2f} ms/case"
          f"   engine / kepler = {eng / kep:6.1f}")
    print(f"    of which truth.propagate ({truth.default_integrator()}, Encke):   {tru:9.2f} ms/case"
          f"   dop853 integrator: {tru_dop:6.2f} ms/case ({tru_dop / tru:4.1f}x)")
    print(f"    of which linear model, closed form:           {lin_exact:9.2f} ms/case"
          f"   GL3 integrator: {lin_gl3:6.2f} ms/case ({lin_gl3 / lin_exact:4.1f}x)")
    print(f"  engine vs naive error curves: max |diff| = {agree:.2e} percentage points")
    print(f"  engine / its truth = {eng / tru:.2f} (target <= 2); the engine on its numpy paths "
          f"(VTXO_JIT=0): {eng_np:.2f} ms/case, {eng_np / tru:.2f}x its truth, {eng_np / eng:.2f}x the engine")
    # The review's target, <= 2 ms/case, was set on a machine where this naive
    # baseline took 830 ms/case (README of 0.1.0): >= 415x the naive, in any machine's units.
    print(f"  target: <= 2 ms/case where naive took 830 ms/case, i.e. >= {830 / 2:.0f}x the naive: "
          f"measured {nai / eng:.0f}x, {'MET' if nai / eng >= 415 else 'NOT MET'}")


if __name__ == "__main__":
    main()

"""Time the real-environment truths side by side: the satkit backend against
GMAT (the gmat backend, when gmatpy is reachable; otherwise against the
recorded figure below), on the same four-orbit GTO pairs with 8x8 gravity,
Sun, Moon, SRP and drag on the VTXO pair (EGM96, which both ship), the same
60 s sample grid.

Baselines: GMAT (the authority, through truth.gmat_backend); the encke
truth (point mass) for scale.

Usage: python3 benchmarks/bench_truth.py [--n 8] [--repeat 2]
       VTXO_GMAT_PYTHON=/path/to/python3.12-with-gmatpy python3 benchmarks/bench_truth.py
"""

import argparse
import dataclasses

import numpy as np
from _timing import best_of

import truth
import vtxo_validate as vv
from truth import gmat_backend, satkit_backend

#: GMAT's time per pair when it cannot run here: gmatpy 0.2.1 through
#: VTXO_GMAT_PYTHON on these 2-CPU machines, 8 such pairs in one call, its
#: propagations alone (start-up excluded; measured 2026-12-13 with this script).
RECORDED_GMAT_S_PER_PAIR = 0.72


def cases(n):
    base = [c for c in vv.load_cases() if c.case_id == "env-gto-6-drag-gto-separation_km0"][0]
    rng = np.random.default_rng(1)
    out = []
    for k in range(n):  # skew offsets of 0.1-1 km on the paper's GTO, every force
        d = rng.normal(size=3)
        sep = tuple(float(x) for x in rng.uniform(0.1, 1.0) * d / np.linalg.norm(d))
        f0 = tuple(np.array(base.leader_state0_km_kms) + np.concatenate([sep, [0, 0, 0]]))
        forces = tuple(sorted({**dict(base.forces), "gravity_model": "EGM96"}.items()))  # a field both ship
        out.append(dataclasses.replace(base, case_id=f"b{k}", separation_km=sep, follower_state0_km_kms=f0,
                                       forces=forces))
    return out


def args_of(cs):
    from vtxo_validate.cases.schema import padded_grids
    from vtxo_validate.pipeline.engine import environment_args
    t, n = padded_grids(cs)
    return (np.array([c.leader_state0_km_kms for c in cs]), np.array([c.follower_state0_km_kms for c in cs]), t, n,
            *environment_args(cs))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    cs = cases(a.n)
    args = args_of(cs)
    satkit_backend.propagate(*[x[:1] if hasattr(x, "__len__") else x for x in args])  # warm-up: data files
    cpus = satkit_backend.usable_cpus()
    (_, rho_s, _), t_s = best_of(lambda: satkit_backend.propagate(*args), a.repeat)
    (_, rho_1, _), t_1 = best_of(lambda: satkit_backend.propagate(*args, threads=1), a.repeat)
    assert np.array_equal(rho_s, rho_1, equal_nan=True)
    (_, rho_f, _), _ = best_of(lambda: satkit_backend.propagate(*args, rel_error=satkit_backend.REL_ERROR / 3), 1)
    floor = np.nanmax(np.linalg.norm(rho_s[..., :3] - rho_f[..., :3], axis=-1)) * 1e6
    _, t_e = best_of(lambda: truth.propagate(args[0], args[1], args[2], cs[0].mu_km3_s2, n_eval=args[3]), a.repeat)
    ok, how = gmat_backend.available()
    print(f"{a.n} four-orbit GTO pairs, 8x8 + Sun + Moon + SRP + drag, VTXO pair, 60 s samples; {cpus} CPUs")
    print(f"  satkit truth, {cpus} threads:   {t_s / a.n:8.4f} s per pair (wall)")
    print(f"  satkit truth, 1 thread:    {t_1 / a.n:8.4f} s per pair (bit-identical)")
    print(f"  satkit rho floor: {floor:.2f} mm (moved by tightening the tolerance threefold)")
    print(f"  encke truth, point mass:   {t_e / a.n:8.4f} s per pair (scale)")

    def verdict(r):
        return f"{r:5.1f}x ({'MET' if r >= 20 else 'NOT MET'}: target >= 20x)"
    if ok:
        (_, rho_g, st), t_g = best_of(lambda: gmat_backend.propagate(*args), a.repeat)
        g = st["compute_s"] / a.n  # GMAT's propagations alone, as the satkit figures are after warm-up
        d = np.nanmax(np.linalg.norm(rho_s[..., :3] - rho_g[..., :3], axis=-1))
        print(f"  GMAT ({how}):")
        print(f"    propagation alone:       {g:8.4f} s per pair; satkit is {verdict(g / (t_s / a.n))} wall, "
              f"{g / (t_1 / a.n):4.1f}x on one thread")
        print(f"    with its start-up:       {t_g / a.n:8.4f} s per pair; satkit is {verdict(t_g / t_s)} wall")
        print(f"    rho differs by {d * 1e3:.0f} m (the two atmospheres)")
    else:
        g = RECORDED_GMAT_S_PER_PAIR
        print(f"  GMAT not available ({how[:60]}...); recorded {g} s per pair, propagation alone: "
              f"satkit is {verdict(g / (t_s / a.n))} wall, {g / (t_1 / a.n):4.1f}x on one thread")


if __name__ == "__main__":
    main()

"""Where a case's time goes: the engine's stages, and each J2 model's own
functions, on bench_engine.py's N generated four-orbit cases (eccentric,
inclined, skew separations), in batches of 100 as the campaign runs them.

- The engine: the stages of ``pipeline.engine.run_batch`` called in its
  order on the same batch, each timed (best of --repeat): the truth
  (``truth.propagate``), the paper's model (``free_drift_rho``), the
  comparator's arrays (``compare``: the error curves and RTN) and the per-case
  summaries and checks; and ``run_batch`` whole, the named baseline of the
  shares.
- Each model under test: its ``propagate`` on the whole batch (ms a case,
  ns a sample) and, under cProfile, the functions that take most of its
  own time (tottime), so the share of each stage reads directly.

Usage: python3 benchmarks/profile_engine.py [--n 200] [--repeat 3] [--models koenig-j2,gim-alfriend,calhoun-shah-j2]
"""

import argparse
import cProfile
import pstats

import numpy as np
from _timing import best_of
from bench_engine import generated_cases

import truth
from vtxo_validate.cases.schema import padded_grids
from vtxo_validate.orbital.linear import free_drift_rho
from vtxo_validate.pipeline.comparator import compare, summarize, threshold_checks
from vtxo_validate.pipeline.engine import model_batch, run_batch


def engine_stages(cases, repeat):
    t, n = padded_grids(cases)
    l0 = np.array([c.leader_state0_km_kms for c in cases])
    f0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    sep0 = np.array([c.separation_km for c in cases])
    relv = np.array([c.relative_velocity_km_s for c in cases])
    (lt, rt, _), s_truth = best_of(lambda: truth.propagate(l0, f0, t, mu, n_eval=n), repeat)
    lin, s_model = best_of(lambda: free_drift_rho(l0, sep0, relv, t, mu, n), repeat)
    (sep, err, pct, rtn), s_cmp = best_of(lambda: compare(lt, rt[..., 0:3], lin, n), repeat)

    def per_case():
        for i, c in enumerate(cases):
            k = n[i]
            summarize(sep[i, :k], pct[i, :k], rtn[i, :k])
            threshold_checks(c, t[i, :k], pct[i, :k])
    _, s_cases = best_of(per_case, repeat)
    _, s_all = best_of(lambda: run_batch(cases), repeat)
    return {"truth (truth.propagate)": s_truth, "the paper's model (free_drift_rho)": s_model,
            "comparator (compare: error curves and RTN)": s_cmp,
            "per case: summarize + threshold_checks": s_cases}, s_all, int(n.sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--models", default="calhoun-shah,koenig-j2,gim-alfriend,calhoun-shah-j2")
    args = ap.parse_args()
    cases = generated_cases(args.n, 1)
    batches = [cases[i:i + 100] for i in range(0, len(cases), 100)]
    run_batch(batches[0])  # warm: the truth's compiled code, imports
    tot, whole, samples = {}, 0.0, 0
    for b in batches:
        st, w, s = engine_stages(b, args.repeat)
        for k, v in st.items():
            tot[k] = tot.get(k, 0.0) + v
        whole += w
        samples += s
    N = len(cases)
    print(f"engine, {N} cases ({samples / N:.0f} samples a case), batches of 100")
    print(f"  {'run_batch whole (the baseline)':<42} {1e3 * whole / N:7.3f} ms a case  100 %")
    for k, v in tot.items():
        print(f"  {k:<42} {1e3 * v / N:7.3f} ms a case  {100 * v / whole:5.1f} %  {1e9 * v / samples:6.0f} ns a sample")
    rest = whole - sum(tot.values())
    print(f"  {'the rest (grouping, result dicts)':<42} {1e3 * rest / N:7.3f} ms a case  {100 * rest / whole:5.1f} %")
    from vtxo_validate import models
    base = None
    for name in args.models.split(","):
        m = models.get(name)
        bs = [model_batch(b) for b in batches]
        for b in bs:
            m.propagate(b)
        w = sum(best_of(lambda b=b, m=m: m.propagate(b), args.repeat)[1] for b in bs)
        pr = cProfile.Profile()
        pr.enable()
        for b in bs:
            m.propagate(b)
        pr.disable()
        base = w if base is None else base
        print(f"\n{name}: {1e3 * w / N:.3f} ms a case ({w / base:.2f}x {args.models.split(',')[0]}), "
              f"{1e9 * w / samples:.0f} ns a sample; its own time by function (cProfile tottime):")
        st = pstats.Stats(pr)
        total = sum(v[2] for v in st.stats.values())
        rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:8]
        for (f, line, fn), v in rows:
            where = f.split("vtxo_validate/")[-1] if "vtxo_validate/" in f else fn
            print(f"  {100 * v[2] / total:5.1f} %  {where}:{line} {fn}")


if __name__ == "__main__":
    main()

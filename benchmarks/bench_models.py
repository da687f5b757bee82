"""Each model under test's cost per case, side by side in one run, on N
generated four-orbit cases (bench_engine's: eccentric, inclined, skew
offsets), with the truth's cost and the paper's model as the baselines:
``calhoun-shah`` as it runs (its compiled closed form) and on its numpy
closed form (``VTXO_JIT=0``), the paper's model as issue 26 found it.

Usage: python3 benchmarks/bench_models.py [--n 200] [--repeat 3]
"""

import argparse

import numpy as np
from _timing import best_of
from bench_engine import generated_cases

import truth
from vtxo_validate import models
from vtxo_validate.pipeline.engine import model_batch

#: Models too slow for a 200-case run here; timed on the first 10 cases.
SLOW = {"second-order-truncated": 10}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cases = generated_cases(a.n, 1)
    b = model_batch(cases)
    (lt, _, _), t_truth = best_of(lambda: truth.propagate(b.leader0, np.array([c.follower_state0_km_kms
                                                                               for c in cases]), b.t, b.mu,
                                                          n_eval=b.n), a.repeat)
    b.leader_truth = lt
    print(f"{a.n} generated four-orbit cases; ms per case (best of {a.repeat} interleaved rounds)")
    print(f"  {'truth (encke, taylor)':<32} {t_truth / a.n * 1e3:8.2f}   (baseline)")
    # Rounds interleave the models (each timed once a round, best of the
    # rounds kept), so a slow phase of the machine lands on all of them.
    plan = []
    for name in models.BUILTINS:
        m = models.get(name)
        k = min(a.n, SLOW.get(name, a.n))
        bb = b if k == a.n else model_batch(cases[:k])
        if getattr(m, "needs_leader_truth", False) and bb is not b:
            bb.leader_truth = lt[:k, :bb.t.shape[1]]
        plan.append((name, m, bb, k))
    # A second named baseline: the paper's model on its numpy closed form
    # (VTXO_JIT=0: universal-variable Kepler and its exact tangent), the
    # paper's model as issue 26 found it, timed in the same rounds.
    from vtxo_validate.orbital import jit
    NUMPY = "calhoun-shah, numpy closed form"
    plan.insert(1, (NUMPY, models.get(models.DEFAULT), b, a.n))
    best = {}
    for r in range(a.repeat):
        for name, m, bb, k in plan:
            if k < a.n and r > 0:
                continue
            jit.ENABLED = name != NUMPY
            _, t = best_of(lambda m=m, bb=bb: m.propagate(bb), 1)
            best[name] = min(best.get(name, t), t)
    jit.ENABLED = True
    base = best[models.DEFAULT] / a.n * 1e3
    old = best[NUMPY] / a.n * 1e3
    for name, _, _, k in plan:
        ms = best[name] / k * 1e3
        print(f"  {name:<32} {ms:8.2f}   ({ms / base:6.1f}x calhoun-shah, {ms / old:6.2f}x its numpy closed form"
              f"{'' if k == a.n else f'; {k} cases'})")

if __name__ == "__main__":
    main()

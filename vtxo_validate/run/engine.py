"""Runs batches of cases through truth, the linear model and the comparator.

Each batch is one array program: the cases' grids are padded to a common
length, truth and the linear model integrate the whole batch at once.
"""

import numpy as np

import truth
from vtxo_validate.model.linear import propagate_linear
from vtxo_validate.run.comparator import error_curves, passes, summarize, threshold_checks

#: Cases per array program, the one batch size of the harness (campaigns,
#: the pytest plugin, the API). 100 runs at 8.4 ms/case against 7.7 at 200
#: (2 cores) and gives finer resume points and load balance.
BATCH_SIZE = 100


def padded_grids(cases):
    """The cases' time grids as one (N, T) array, each padded with its last
    instant, and the number of real samples of each."""
    grids = [c.time_grid() for c in cases]
    n = np.array([len(g) for g in grids])
    T = int(n.max())
    return np.stack([np.concatenate([g, np.full(T - len(g), g[-1])]) for g in grids]), n


def run_batch(cases):
    """Propagate a list of cases together; returns one result dict per case."""
    t, n = padded_grids(cases)
    leader0 = np.array([c.leader_state0_km_kms for c in cases])
    follower0 = np.array([c.follower_state0_km_kms for c in cases])
    mu = np.array([c.mu_km3_s2 for c in cases])
    sep0 = np.array([c.separation_km for c in cases])
    relv = np.array([c.relative_velocity_km_s for c in cases])
    kp = np.array([np.reshape(c.kp_s2, (3, 3)) for c in cases])
    kd = np.array([np.reshape(c.kd_s, (3, 3)) for c in cases])

    # A case with gains closes the same PD loop on the truth (R_ref = the
    # initial separation), so the two sides fly the same controlled formation.
    control = (kp, kd, sep0) if (kp.any() or kd.any()) else None
    j2 = np.array(["j2" in c.perturbations for c in cases])
    leader_t, rho_t, _ = truth.propagate(leader0, follower0, t, mu, n_eval=n, control=control,
                                         j2=j2 if j2.any() else None)
    # Free drift: R_ref is the initial separation and delta(0) = [0, relv].
    delta0 = np.concatenate([np.zeros_like(sep0), relv], axis=1)
    delta = propagate_linear(leader0, sep0, delta0, t, mu, n_eval=n,
                             kp=kp if kp.any() else None, kd=kd if kd.any() else None,
                             velocity=False)
    rho_l = sep0[:, None, :] + delta[..., 0:3]
    sep, err, pct = error_curves(rho_t[..., 0:3], rho_l)  # whole batch at once
    out = []
    for i, c in enumerate(cases):
        k = n[i]
        s = summarize(sep[i, :k], pct[i, :k])
        checks = threshold_checks(c, t[i, :k], pct[i, :k])
        out.append({
            "case": c,
            "t_s": t[i, :k],
            "leader_km": leader_t[i, :k, 0:3],
            "rho_truth_km": rho_t[i, :k, 0:3],
            "rho_linear_km": rho_l[i, :k],
            "separation_km": sep[i, :k],
            "error_km": err[i, :k],
            "error_percent": pct[i, :k],
            "summary": s,
            "checks": checks,
            "passed": all(passes(v, thr) for _, _, v, thr in checks),
        })
    return out


def run_cases(cases, batch_size=BATCH_SIZE):
    """Yield result dicts for every case, batch by batch, in input order."""
    for i in range(0, len(cases), batch_size):
        yield from run_batch(cases[i:i + batch_size])

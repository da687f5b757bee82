"""Runs batches of cases through truth, the linear model and the comparator.

Each batch is one array program: the cases' grids are padded to a common
length, truth and the linear model integrate the whole batch at once.
"""

import numpy as np

import truth
from vtxo_validate.cases.schema import padded_grids
from vtxo_validate.orbital.linear import fastest_pd_pole, free_drift_rho, propagate_linear
from vtxo_validate.pipeline.comparator import compare, passes, summarize, threshold_checks

#: Cases per array program, the one batch size of the harness (campaigns,
#: the pytest plugin, the API). 100 runs at 8.4 ms/case against 7.7 at 200
#: (2 cores) and gives finer resume points and load balance.
BATCH_SIZE = 100


def environment_args(cases):
    """The per-case arguments of a real-environment backend's ``propagate``
    after the states and grids: epochs, forces and the two spacecraft's
    properties, as lists of one entry per case."""
    return ([c.epoch_utc for c in cases], [dict(c.forces) for c in cases], [dict(c.leader_props) for c in cases],
            [dict(c.follower_props) for c in cases])


def model_batch(cases, leader_truth=None):
    """A :class:`ModelBatch` of resolved cases (vtxo_validate.cases.Case),
    on their padded grids."""
    from vtxo_validate.models.batch import batch_of
    t, n = padded_grids(cases)
    return batch_of(cases, t, n, leader_truth)


#: Step counts for :func:`work_estimate`: the truth takes at most about 400
#: adaptive steps per orbit on the registry's eccentric orbits (measured:
#: 150-330 on GTO, HEO and Molniya at the default tolerances), and a
#: controlled case steps at no more than 2/|fastest PD pole|.
_FREE_STEPS_PER_ORBIT = 400


def work_estimate(case):
    """Estimated truth integrator steps and samples of one case, before it runs."""
    steps = _FREE_STEPS_PER_ORBIT * case.orbits
    why = f"{case.orbits:g} orbits at about {_FREE_STEPS_PER_ORBIT} steps each"
    kp = np.reshape(case.kp_s2, (3, 3))
    kd = np.reshape(case.kd_s, (3, 3))
    controlled = bool(kp.any() or kd.any())
    if controlled:
        lam = float(fastest_pd_pole(kp, kd))
        if lam > 0:
            capped = case.duration_s * lam / 2.0
            if capped > steps:
                steps = capped
                why = (f"{case.duration_s:.3g} s at steps of at most 2/|pole| = {2.0 / lam:.3g} s for the "
                       "PD gains")
    return {"steps": float(steps), "samples": case.duration_s / case.sample_step_s + 2,
            "controlled": controlled, "why": why}


def _controlled(c):
    return any(c.kp_s2) or any(c.kd_s)


def _groups(cases):
    """Indices of the cases, grouped by what selects their numerics (gains
    or none, J2 or none): each group is propagated on its own, so a case's
    numbers never depend on which other cases share its batch."""
    g = {}
    for i, c in enumerate(cases):
        g.setdefault((_controlled(c), "j2" in c.perturbations, c.truth_backend), []).append(i)
    return list(g.items())


def _truth_and_paper_model(cases, paper_model):
    """Truth for each case (leader (N, T, 6) and rho (N, T, 3)) and the
    paper's model's rho (N, T, 3) for the groups holding a case whose id is
    in ``paper_model`` (NaN elsewhere)."""
    t_all, n_all = padded_grids(cases)
    T = t_all.shape[1]
    groups = _groups(cases)
    if len(groups) > 1:
        rho_t = np.full((len(cases), T, 3), np.nan)
        leader_t = np.full((len(cases), T, 6), np.nan)
        rho_l = np.full((len(cases), T, 3), np.nan)
    for (controlled, j2, backend), idx in groups:
        sub = [cases[i] for i in idx]
        t, n = (t_all, n_all) if len(groups) == 1 else padded_grids(sub)
        leader0 = np.array([c.leader_state0_km_kms for c in sub])
        follower0 = np.array([c.follower_state0_km_kms for c in sub])
        mu = np.array([c.mu_km3_s2 for c in sub])
        sep0 = np.array([c.separation_km for c in sub])
        relv = np.array([c.relative_velocity_km_s for c in sub])
        kp = np.array([np.reshape(c.kp_s2, (3, 3)) for c in sub])
        kd = np.array([np.reshape(c.kd_s, (3, 3)) for c in sub])
        # A case with gains closes the same PD loop on the truth (R_ref = the
        # initial separation), so the two sides fly the same controlled formation.
        if backend in ("satkit", "gmat"):  # the real environment, case by case (its own epoch and forces)
            from truth import gmat_backend, satkit_backend
            lib = satkit_backend if backend == "satkit" else gmat_backend
            from truth.errors import BackendError
            try:
                lt, rt, _ = lib.propagate(leader0, follower0, t, n, *environment_args(sub))
            except BackendError as exc:  # the user's installation: exit 2, with what the backend said
                from vtxo_validate.errors import InputError
                raise InputError(f"[truth] backend = {backend!r}: {exc}") from None
        else:
            lt, rt, _ = truth.propagate(leader0, follower0, t, mu, n_eval=n,
                                        control=(kp, kd, sep0) if controlled else None,
                                        j2=np.ones(len(sub), dtype=bool) if j2 else None)
        if any(c.case_id in paper_model for c in sub):
            if controlled:
                delta0 = np.concatenate([np.zeros_like(sep0), relv], axis=1)
                delta = propagate_linear(leader0, sep0, delta0, t, mu, n_eval=n, kp=kp, kd=kd, velocity=False)
                lin = sep0[:, None, :] + delta[..., 0:3]
            else:  # free drift: R_ref is the initial separation and delta(0) = [0, relv]
                lin = free_drift_rho(leader0, sep0, relv, t, mu, n)
        else:
            lin = np.full(rt[..., 0:3].shape, np.nan)
        if len(groups) == 1:  # the common case: the group is the batch, nothing to scatter
            return t_all, n_all, lt, rt[..., 0:3], lin
        w = t.shape[1]
        leader_t[idx, :w] = lt
        rho_t[idx, :w] = rt[..., 0:3]
        rho_l[idx, :w] = lin
    return t_all, n_all, leader_t, rho_t, rho_l


def _other_models(cases, variants, base_of, leader_full, rho_out):
    """rho of the variants whose model is not the paper's, model by model
    (each on the batch of its own cases), into ``rho_out`` (V, T, 3)."""
    from vtxo_validate import models
    by_model = {}
    for v, c in enumerate(variants):
        if c.model != models.DEFAULT:
            by_model.setdefault((c.model_spec or c.model, c.model_options), []).append(v)
    for (spec, opts), vs in by_model.items():
        m = models.get(spec)
        sub = [cases[base_of[v]] for v in vs]
        b = model_batch(sub)
        Tb = b.t.shape[1]
        if getattr(m, "needs_leader_truth", False):
            b.leader_truth = leader_full[[base_of[v] for v in vs], :Tb]
        rho = call_model(m, spec, b, dict(opts))
        if rho.shape != (len(vs), Tb, 3):
            from vtxo_validate.errors import ModelError
            raise ModelError(f"model {m.name!r} ({spec}): propagate returned an array of shape {rho.shape}, "
                             f"not ({len(vs)}, {Tb}, 3) (rho in km for each case and sample of the batch)")
        rho_out[vs, :Tb] = rho


def call_model(m, spec, batch, opts):
    """``m.propagate(batch, **opts)`` as a float array. Whatever escapes the
    model (an exception, ``sys.exit``, output that is not numbers) is a
    :class:`~vtxo_validate.errors.ModelError` naming the model, with its own
    traceback: never a success, never the harness's bug. An interrupt
    (Ctrl-C, SIGTERM) passes through as what it is."""
    import traceback

    from vtxo_validate.errors import ModelError

    def fail(what, exc):
        tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__.tb_next))
        return ModelError(f"model {m.name!r} ({spec}): {what}; fix the model (its traceback follows)", tb)
    try:
        out = m.propagate(batch, **opts)
    except (Exception, SystemExit, GeneratorExit) as exc:
        what = (f"propagate called sys.exit({exc.code!r}), which is never a success"
                if isinstance(exc, SystemExit) else f"propagate raised {type(exc).__name__}: {exc}")
        raise fail(what, exc) from None
    try:
        return np.asarray(out, dtype=float)
    except (Exception, SystemExit) as exc:
        raise fail(f"propagate returned {type(out).__name__}, which is not an array of numbers "
                   f"({type(exc).__name__}: {exc})", exc) from None


def _truth_key(c):
    """What the truth of a case depends on: variants of one case share it."""
    return (c.leader_state0_km_kms, c.follower_state0_km_kms, c.duration_s, c.sample_step_s, c.mu_km3_s2,
            c.kp_s2, c.kd_s, c.separation_km, c.perturbations, c.truth_backend, c.epoch_utc, c.forces,
            c.leader_props, c.follower_props)


def run_batch(cases):
    """Propagate a list of cases together; returns one result dict per case,
    in order. A case's model variants (``case@model``) share one truth
    propagation: the truth runs once per base case, and each model once
    over the variants that select it."""
    from vtxo_validate import models
    base_index, bases = {}, []
    for c in cases:
        k = _truth_key(c)
        if k not in base_index:
            base_index[k] = len(bases)
            bases.append(c)
    base_of = [base_index[_truth_key(c)] for c in cases]
    paper = {bases[base_of[v]].case_id for v, c in enumerate(cases) if c.model == models.DEFAULT}
    t_b, n_b, lead_b, rho_tb, rho_lb = _truth_and_paper_model(bases, paper)
    if len(bases) == len(cases) and all(c.model == models.DEFAULT for c in cases):
        t_all, n_all, leader_s, rho_t, rho_l = t_b, n_b, lead_b, rho_tb, rho_lb
    else:
        t_all, n_all = t_b[base_of], n_b[base_of]
        leader_s, rho_t = lead_b[base_of], rho_tb[base_of]
        rho_l = rho_lb[base_of].copy()
        _other_models(bases, cases, base_of, lead_b, rho_l)
    sep, err, pct, rtn = compare(leader_s, rho_t, rho_l, n_all)  # whole batch at once, elementwise
    out = []
    for i, c in enumerate(cases):
        k = n_all[i]
        s = summarize(sep[i, :k], pct[i, :k], rtn[i, :k])
        checks = threshold_checks(c, t_all[i, :k], pct[i, :k])
        out.append({
            "case": c,
            "t_s": t_all[i, :k],
            "leader_km": leader_s[i, :k, 0:3],
            "leader_v_km_s": leader_s[i, :k, 3:6],
            "error_rtn_km": rtn[i, :k],
            "rho_truth_km": rho_t[i, :k],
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

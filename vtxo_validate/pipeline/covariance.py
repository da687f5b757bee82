"""Covariance realism: a model's propagated uncertainty against the spread
of the truth's ensemble (``[gate.covariance]``, issue 25).

A relative navigation filter propagates its relative-state covariance with
the model it flies: P(t) = Phi(t) P0 Phi(t)^T, where Phi(t) (3 x 6) is the
sensitivity of the model's predicted relative position rho(t) to the
initial relative state x0 = (separation, relative velocity). This module
holds the two halves of the check that the campaign runs:

- **The prediction** (:func:`prediction`), once per family and model, in
  the client: the model on the family's nominal case (its mean) and Phi at
  the family's epochs, from the model itself (:func:`linear_map`):
  - a model that declares ``linear_in_initial_state = True`` (the paper's,
    HCW, Yamanaka-Ankersen) is exact by superposition: its own propagation
    from the six unit initial states is Phi (6 evaluations besides the
    nominal);
  - any other model, a user's included, by central differences of its own
    propagation, each component stepped by its own dispersed standard
    deviation (12 evaluations besides the nominal, at most 13 in all;
    a component the dispersion holds fixed needs none).
  All of them in one call of the model, on one batch.
- **The moments** (:func:`batch_moments`), in each worker, of its batch's
  truth draws at those epochs: the count, the mean, the scatter matrix
  about the batch's own mean (so the sum never cancels), the draws' NEES
  against the model's mean and P, how many lie inside the model's 99.73 %
  ellipsoid, and the truth leader's mean state (the RTN axes). Batches are
  merged by Chan, Golub and LeVeque's pairwise update (:func:`merge`), the
  same in any order up to round-off, so 10^6 draws need the memory of one
  batch, streamed and on Dask alike.

The statistics and the gate are
:mod:`vtxo_validate.verdicts.covariance`'s.
"""

import numpy as np

from vtxo_validate.cases.dispersion import initial_spread  # noqa: F401 (re-exported)

#: Epochs of a family at which the covariance is compared, at most: the
#: nominal case's samples, evenly thinned (its first and last kept).
EPOCHS = 200
#: chi-square(3) at 99.73 %: a draw inside the model's "3 sigma" ellipsoid
#: has e^T P^-1 e below it (scipy.stats.chi2.ppf(0.9973, 3), to the digit;
#: tests/test_covariance.py holds it to scipy's).
CHI2_3_9973 = 14.1562525005409
#: A P(t) whose condition number exceeds this is degenerate at that epoch
#: (for example t = 0 with only the velocity dispersed): no NEES there.
MAX_CONDITION = 1e12
#: The moment columns of one epoch, in a batch file's row order.
MOMENT_COLUMNS = ("n", "mean_x", "mean_y", "mean_z", "m2_xx", "m2_xy", "m2_xz", "m2_yy", "m2_yz", "m2_zz",
                  "nees_sum", "nees_n", "inside", "leader_rx", "leader_ry", "leader_rz", "leader_vx", "leader_vy",
                  "leader_vz")
_TRI = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def condition(P):
    """The condition numbers of matrices P (K, 3, 3); inf where P holds a
    NaN or an inf (a model that returned one: numpy's SVD would raise)."""
    P = np.asarray(P, dtype=float)
    out = np.full(len(P), np.inf)
    ok = np.all(np.isfinite(P), axis=(1, 2))
    if ok.any():
        with np.errstate(all="ignore"):
            out[ok] = np.linalg.cond(P[ok])
    return np.where(np.isnan(out), np.inf, out)


def epochs(n_samples, k=EPOCHS):
    """Sample indices of a family's epochs: at most ``k`` of its nominal
    case's ``n_samples``, evenly spaced, the first and last among them."""
    return np.unique(np.linspace(0, n_samples - 1, min(n_samples, k)).round().astype(np.int64))


def linear_map(model, batch, opts, sd):
    """(mean rho (N, T, 3), Phi (N, T, 3, 6), evaluations) of ``model`` about
    each case of ``batch``: d rho(t) / d (sep0, relv0). ``sd`` (6,) steps
    the central differences (and marks the components held fixed: their
    columns are zero)."""
    from vtxo_validate.pipeline.engine import call_model
    sd = np.asarray(sd, dtype=float)
    cols = [j for j in range(6) if sd[j] > 0]
    linear = bool(getattr(model, "linear_in_initial_state", False))
    # Rows: the nominal, then per column one (superposition) or two (central
    # differences) perturbed initial states, all in one batch.
    x0 = np.concatenate([batch.sep0, batch.relv0], axis=1)          # (N, 6)
    rows = [x0]
    for j in cols:
        if linear:
            e = np.zeros_like(x0)
            e[:, j] = 1.0
            rows.append(e)
        else:
            for s in (1.0, -1.0):
                x = x0.copy()
                x[:, j] += s * sd[j]
                rows.append(x)
    X = np.concatenate(rows, axis=0)                                  # (R * N, 6)
    R, N = len(rows), len(batch)
    big = _repeat(batch, R)
    big.sep0, big.relv0 = X[:, 0:3], X[:, 3:6]
    name = getattr(model, "name", "model")
    rho = call_model(model, name, big, dict(opts))
    if rho.shape[:1] != (R * N,) or rho.ndim != 3:
        from vtxo_validate.errors import ModelError
        raise ModelError(f"model {name!r}: propagate returned an array of shape {rho.shape} for the covariance "
                         f"map's {R * N} initial states, not ({R * N}, T, 3)")
    live = np.arange(rho.shape[1])[None, :] < np.asarray(big.n)[:, None]     # each row's own samples
    if not np.all(np.isfinite(rho[live])):
        from vtxo_validate.errors import ModelError
        bad = int(np.count_nonzero(~np.isfinite(rho[live])))
        raise ModelError(f"model {name!r}: its covariance map is not finite ({bad:,} NaN or inf components of rho "
                         f"over the {R} initial states about the nominal case, each stepped by its dispersed "
                         "standard deviation); fix the model's propagate for such states")
    rho = rho.reshape(R, N, *rho.shape[1:])
    phi = np.zeros((N, rho.shape[2], 3, 6))
    for k, j in enumerate(cols):
        if linear:
            phi[..., j] = rho[1 + k]
        else:
            phi[..., j] = (rho[1 + 2 * k] - rho[2 + 2 * k]) / (2.0 * sd[j])
    return rho[0], phi, R


def _repeat(batch, r):
    """The batch's cases repeated ``r`` times (row-major: all cases, then
    all cases again)."""
    import dataclasses
    def rep(a):
        return None if a is None else np.concatenate([np.asarray(a)] * r, axis=0)
    return dataclasses.replace(batch, leader0=rep(batch.leader0), sep0=rep(batch.sep0), relv0=rep(batch.relv0),
                               t=rep(batch.t), n=rep(batch.n), mu=rep(batch.mu), kp=rep(batch.kp),
                               kd=rep(batch.kd), leader_truth=rep(batch.leader_truth),
                               case_ids=tuple(batch.case_ids) * r, epochs=tuple(batch.epochs) * r)


def prediction(centre, model_name, sd):
    """The model's prediction about a family's nominal case ``centre`` (a
    resolved Case): {"epochs" (K,) sample indices, "t_s" (K,), "mean" (K, 3)
    km, "P" (K, 3, 3) km^2, "phi" (K, 3, 6), "evaluations": model calls'
    rows}. P = Phi P0 Phi^T with P0 = diag(sd^2)."""
    from vtxo_validate import models
    from vtxo_validate.pipeline.engine import model_batch
    c = centre
    m = models.get(c.model_spec or model_name)
    b = model_batch([c])
    if getattr(m, "needs_leader_truth", False):
        import truth
        t = b.t
        lt, _, _ = truth.propagate(np.array([c.leader_state0_km_kms]), np.array([c.follower_state0_km_kms]), t,
                                   np.array([c.mu_km3_s2]), n_eval=b.n,
                                   j2=np.ones(1, dtype=bool) if "j2" in c.perturbations else None)
        b.leader_truth = lt
    mean, phi, rows = linear_map(m, b, dict(c.model_options), sd)
    n = int(b.n[0])
    k = epochs(n)
    P0 = np.diag(np.asarray(sd, dtype=float) ** 2)
    ph = phi[0, k]
    return {"epochs": k, "t_s": b.t[0, k], "mean": mean[0, k], "P": ph @ P0 @ np.swapaxes(ph, -1, -2), "phi": ph,
            "evaluations": rows}


def batch_moments(rho, n, leader, pred):
    """The moments at ``pred``'s epochs of a batch's truth draws: rho
    (B, T, 3) km and leader (B, T, 6), each draw valid for its first n[i]
    samples. An (K, len(MOMENT_COLUMNS)) array; an epoch past a draw's end
    counts without it."""
    k = np.asarray(pred["epochs"])
    K = len(k)
    out = np.zeros((K, len(MOMENT_COLUMNS)))
    if not len(rho):
        return out
    take = np.minimum(k, rho.shape[1] - 1)
    X = rho[:, take, :]                                  # (B, K, 3)
    L = leader[:, take, :]
    valid = (k[None, :] < np.asarray(n)[:, None]) & np.all(np.isfinite(X), axis=2)
    cnt = valid.sum(axis=0).astype(float)                # (K,)
    w = valid[..., None].astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt[:, None] > 0, (np.where(valid[..., None], X, 0.0)).sum(axis=0) / cnt[:, None], 0.0)
        lmean = np.where(cnt[:, None] > 0, (np.where(valid[..., None], L, 0.0)).sum(axis=0) / cnt[:, None], 0.0)
    D = np.where(valid[..., None], X - mean[None], 0.0)  # centred on the batch's own mean
    M2 = np.einsum("bki,bkj->kij", D * w, D)
    # NEES of each draw against the model's mean and P (where P is not degenerate).
    P = np.asarray(pred["P"])
    ok_p = condition(P) < MAX_CONDITION
    Pinv = np.zeros_like(P)
    Pinv[ok_p] = np.linalg.inv(P[ok_p])
    E = np.where(valid[..., None], X - np.asarray(pred["mean"])[None], 0.0)
    q = np.einsum("bki,kij,bkj->bk", E, Pinv, E)
    use = valid & ok_p[None, :]
    out[:, 0] = cnt
    out[:, 1:4] = mean
    out[:, 4:10] = np.stack([M2[:, i, j] for i, j in _TRI], axis=1)
    out[:, 10] = np.where(use, q, 0.0).sum(axis=0)
    out[:, 11] = use.sum(axis=0)
    out[:, 12] = (use & (q <= CHI2_3_9973)).sum(axis=0)
    out[:, 13:19] = lmean
    return out


def merge(a, b):
    """Two epochs' moments (K, len(MOMENT_COLUMNS)) merged: Chan, Golub and
    LeVeque's pairwise update of the mean and scatter, the sums added."""
    na, nb = a[:, 0:1], b[:, 0:1]
    n = na + nb
    out = a + b
    with np.errstate(invalid="ignore", divide="ignore"):
        fa = np.where(n > 0, na / n, 0.0)
        fb = np.where(n > 0, nb / n, 0.0)
        d = b[:, 1:4] - a[:, 1:4]
        out[:, 1:4] = a[:, 1:4] + d * fb
        cross = np.where(n > 0, na * nb / n, 0.0)
        out[:, 4:10] = a[:, 4:10] + b[:, 4:10] + cross * np.stack([d[:, i] * d[:, j] for i, j in _TRI], axis=1)
        out[:, 13:19] = a[:, 13:19] * fa + b[:, 13:19] * fb
    return out


def scatter_matrix(m):
    """(K, 3, 3) scatter matrices of moments ``m`` (the sum of outer
    products of the deviations from the mean)."""
    S = np.zeros((len(m), 3, 3))
    for c, (i, j) in enumerate(_TRI):
        S[:, i, j] = S[:, j, i] = m[:, 4 + c]
    return S


def group_key(case):
    """The covariance group of a drawn case: (its draws' id prefix, i.e.
    family and orbit with any sweep suffix, its model). Draws on different
    orbits or sweep points are never pooled: their spreads differ."""
    import re
    orbit = re.sub(r"-mc[0-9]+$", "", case.orbit)  # a draw's orbit carries its index; the centre's does not
    return f"{case.family}-{orbit}", case.model


def group_name(key):
    prefix, model = key
    return f"{prefix}@{model}"


def predictions(cases):
    """{group name: prediction} of every covariance family among a
    campaign's items (Draws), computed here, once per group: at most 13
    rows of one model call each."""
    from vtxo_validate.cases.draws import _parsed, is_draws
    out = {}
    for d in cases:
        if not is_draws(d) or not d.centre[0].gate_covariance:
            continue
        disp = _parsed(d.source_file, d.text, d.suffix)[2]
        sd, _ = initial_spread(disp)
        for c in d.centre:
            name = group_name(group_key(c))
            if name not in out:
                p = prediction(c, c.model, sd)
                p.update(sd=sd, period_s=float(c.period_s), settings=dict(c.gate_covariance), family=c.family,
                         model=c.model, prefix=group_key(c)[0], kind=c.gate_kind)
                out[name] = p
    return out


def results_moments(results, preds):
    """{group name: moments (K, len(MOMENT_COLUMNS))} of a batch's engine
    results (``run_batch``'s dicts) in covariance groups."""
    by = {}
    for r in results:
        c = r["case"]
        if not c.gate_covariance:
            continue
        name = group_name(group_key(c))
        if name in preds:
            by.setdefault(name, []).append(r)
    out = {}
    for name, rs in by.items():
        T = max(len(r["t_s"]) for r in rs)
        rho = np.full((len(rs), T, 3), np.nan)
        lead = np.full((len(rs), T, 6), np.nan)
        for i, r in enumerate(rs):
            k = len(r["t_s"])
            rho[i, :k] = r["rho_truth_km"]
            lead[i, :k, 0:3] = r["leader_km"]
            lead[i, :k, 3:6] = r["leader_v_km_s"]
        out[name] = batch_moments(rho, [len(r["t_s"]) for r in rs], lead, preds[name])
    return out


def to_json(preds):
    """The predictions as JSON-able lists (the run directory's record)."""
    return {name: {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in p.items()}
            for name, p in preds.items()}


def from_json(d):
    return {name: {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in p.items()} for name, p in d.items()}

"""The error budget of a finished run: each case's model error vector
split, at every sample, into three parts that add up exactly.

With rho_m the model's rho, rho_T the truth's, rho_2B the two-body truth
from the same initial states (the encke truth, point mass, the case's GM)
and rho_S the same truth with the follower given the leader's area, mass
and coefficients (identical craft):

- (a) linearization          rho_m  - rho_2B: the model against two-body motion;
- (b) reference orbit        rho_2B - rho_S: the environment acting on two
  identical craft, which moves the leader off its Keplerian orbit (and the
  field's gradient along it);
- (c) differential forces    rho_S  - rho_T: what the two craft's different
  radiation pressure and drag do to rho;

so that (a) + (b) + (c) = rho_m - rho_T. Each part's size is given in
percent of the truth's separation |rho_T|, its maximum and its final
value. On a truth without spacecraft properties (the encke truth with J2),
rho_S = rho_T and (c) is zero. rho_m and rho_T are read from the run (its
digests checked); rho_2B and rho_S are computed from the run's case files,
which must be unchanged since the run.
"""

from pathlib import Path

import numpy as np

from vtxo_validate.store import RunError, load_run, read_timeseries, write_csv

COLUMNS = ["case_id", "model", "part", "max_percent", "final_percent"]
PARTS = ("total", "linearization", "reference_orbit", "differential_forces", "sum_check")


def _run_cases(run_dir, man):
    """The run's cases, resolved again from its case files (checked unchanged)."""
    import hashlib

    from vtxo_validate.cases.registry import load_registry
    from vtxo_validate.cases.variants import with_models
    for f in man.get("case_files", []):
        p = Path(f["path"])
        if not p.is_file() or hashlib.sha256(p.read_bytes()).hexdigest() != f["sha256"]:
            raise RunError(f"{run_dir}: case file {p} has changed (or gone) since the run; re-run it "
                           f"(`vtxo-validate run --out {run_dir}`) before its budget")
    cdir = man.get("settings", {}).get("cases_dir")
    reg = load_registry(None if cdir in (None, "built-in") else cdir)
    by_id = {c.case_id: c for c in reg}
    bases = {c.base_case_id: c for c in reg}
    out = []
    for cid in man["case_ids"]:
        if cid in by_id:
            out.append(by_id[cid])
            continue
        base, _, model = cid.partition("@")
        if base not in bases or not model:
            raise RunError(f"{run_dir}: case {cid} is not in its case files any more; re-run it")
        out.append(with_models([bases[base]], [model])[0])
    return out


def budget(run_dir):
    """({case_id: {part: (N,) percent curve}}, rows of budget.csv, t per case)."""
    import truth
    from vtxo_validate.cases.schema import padded_grids
    from vtxo_validate.pipeline.engine import environment_args
    man = load_run(run_dir)[0]  # every file verified, every check against its thresholds
    cases = _run_cases(run_dir, man)
    if not cases:
        raise RunError(f"{run_dir}: the run holds zero cases; a budget over zero cases means nothing")
    curves, rows, times = {}, [], {}
    for c in cases:
        ts = read_timeseries(run_dir, c.case_id, man)
        t = ts["t_s"].to_numpy()
        xyz = lambda p, ts=ts: np.stack([ts[f"{p}_{a}_km"].to_numpy() for a in "xyz"], axis=1)  # noqa: E731
        rho_t, rho_m = xyz("rho_truth"), xyz("rho_linear")
        grid, n = padded_grids([c])
        l0, f0 = np.array([c.leader_state0_km_kms]), np.array([c.follower_state0_km_kms])
        _, r2b, _ = truth.propagate(l0, f0, grid, np.array([c.mu_km3_s2]), n_eval=n)
        r2b = r2b[0, :, :3]
        if c.truth_backend in ("satkit", "gmat"):
            from truth import gmat_backend, satkit_backend
            lib = satkit_backend if c.truth_backend == "satkit" else gmat_backend
            ep, fo, lp, _ = environment_args([c])
            _, rs, _ = lib.propagate(l0, f0, grid, n, ep, fo, lp, lp)
            rs = rs[0, :, :3]
        else:
            rs = rho_t
        sep = np.linalg.norm(rho_t, axis=1)
        parts = {"total": rho_m - rho_t, "linearization": rho_m - r2b, "reference_orbit": r2b - rs,
                 "differential_forces": rs - rho_t}
        parts["sum_check"] = parts["linearization"] + parts["reference_orbit"] + parts["differential_forces"] \
            - parts["total"]
        pct = {k: 100.0 * np.linalg.norm(v, axis=1) / sep for k, v in parts.items()}
        curves[c.case_id], times[c.case_id] = pct, t
        for k in PARTS:
            rows.append({"case_id": c.case_id, "model": c.model, "part": k, "max_percent": float(np.max(pct[k])),
                         "final_percent": float(pct[k][-1])})
    return curves, rows, times


def write_budget(run_dir, out):
    from vtxo_validate.plots import _save, plt
    from vtxo_validate.store import check_output_dir
    out = check_output_dir(out, "--out")
    curves, rows, times = budget(run_dir)
    write_csv(out / "budget.csv", COLUMNS, rows)
    figs = []
    for cid, pct in curves.items():
        fig, ax = plt.subplots(figsize=(8, 4.2))
        t = times[cid] / 3600.0
        for k, style in (("total", "k-"), ("linearization", "-"), ("reference_orbit", "-"),
                         ("differential_forces", "-")):
            ax.semilogy(t, np.maximum(pct[k], 1e-12), style, lw=1.0, label=k.replace("_", " "))
        ax.set_xlabel("time (h)")
        ax.set_ylabel("part of the error (% of separation)")
        ax.set_title(f"{cid}: error budget (sum check {np.max(pct['sum_check']):.1e} %)", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / f"budget-{cid.replace('@', '--')}.png"
        _save(fig, path)
        figs.append(path)
    return out / "budget.csv", rows

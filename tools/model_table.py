"""The model comparison of docs/models.md: every built-in model on the
registry's free-drift cases (the paper's and the literature's, one truth),
and the paper's model integrated by ode45 over RelTol 1e-3 to 1e-7 at 100 m
and 1000 m on the paper's GTO. Prints the markdown tables and writes
docs/models.png.

Usage: python3 tools/model_table.py
"""

import time
from pathlib import Path

import numpy as np

import vtxo_validate as vv
from vtxo_validate import models

DOCS = Path(__file__).resolve().parent.parent / "docs"
ZOO = ["calhoun-shah", "yamanaka-ankersen", "hcw", "second-order", "second-order-truncated", "calhoun-shah-ode45"]


def main():
    cases = [c for c in vv.load_cases() if c.truth_backend == "encke"]
    tic = time.perf_counter()
    r = vv.run(cases, models=ZOO, jobs=1)
    print(f"{len(cases)} cases x {len(ZOO)} models in {time.perf_counter() - tic:.1f} s\n")
    s = r.summary
    s["base"] = [cid.split("@")[0] for cid in s["case_id"]]
    table = s.pivot(index="base", columns="model", values="max_error_percent")[ZOO]
    print("| case | " + " | ".join(f"`{m}`" for m in ZOO) + " |")
    print("| --- | " + " | ".join("---:" for _ in ZOO) + " |")
    fmt = lambda v: "diverges" if not np.isfinite(v) or v > 1e4 else f"{v:.4g} %"  # noqa: E731
    for base, row in table.iterrows():
        print(f"| {base} | " + " | ".join(fmt(row[m]) for m in ZOO) + " |")

    from vtxo_validate.plots import plt
    fig, ax = plt.subplots(figsize=(11, 4.8))
    x = np.arange(len(table))
    w = 0.8 / len(ZOO)
    for k, m in enumerate(ZOO):
        v = np.clip(np.nan_to_num(table[m].to_numpy(), nan=1e4), 1e-6, 1e4)
        ax.bar(x + (k - len(ZOO) / 2 + 0.5) * w, v, w, label=m)
    ax.set_yscale("log")
    ax.set_xticks(x, table.index, rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("max error over the run (% of separation)")
    ax.set_title("Models under test on the registry (encke truth, four orbits; 1e4 = diverged)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(DOCS / "models.png", dpi=110)
    print(f"\nwrote {DOCS / 'models.png'}\n")

    import truth
    from vtxo_validate.pipeline.engine import model_batch
    gto = [c for c in cases if c.case_id in ("drift-100m-gto", "drift-1000m-gto")]
    ids = [c.case_id for c in gto]
    b = model_batch(gto)
    _, ref, _ = truth.propagate(b.leader0, np.array([c.follower_state0_km_kms for c in gto]), b.t, b.mu, n_eval=b.n)
    m = models.get("calhoun-shah-ode45")
    print("| RelTol | steps | 100 m | 1000 m |")
    print("| ---: | ---: | ---: | ---: |")
    for rt in np.logspace(-3, -7, 17):
        rho = m.propagate(b, rel_tol=float(rt))
        e = np.nanmax(np.linalg.norm(rho - ref[..., :3], axis=-1) / np.linalg.norm(ref[..., :3], axis=-1), axis=1) * 100
        print(f"| {rt:.2e} | {m.last_steps[ids.index('drift-100m-gto')]} | {e[ids.index('drift-100m-gto')]:.3f} % | "
              f"{e[ids.index('drift-1000m-gto')]:.3f} % |")


def environment():
    """The paper's GTO under J2 and every force (satkit truth): the paper's
    model, the self-contained J2 model, the perturbed-leader model without
    and with the J2 gradient, and the second-order flow."""
    from vtxo_validate.pipeline.engine import _truth_and_paper_model, model_batch
    cases = [c for c in vv.load_cases() if c.family in ("env-gto-2-j2", "env-gto-6-drag")]
    # The truth once for all cases, with the paper's model beside it.
    _, _, lead, rho_t, rho_cs = _truth_and_paper_model(cases, {c.case_id for c in cases})
    print("\n| case | `calhoun-shah` | `calhoun-shah-j2` (self-contained) | `calhoun-shah-perturbed` | "
          "`calhoun-shah-perturbed`, j2 | `second-order` |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    pert = models.get("calhoun-shah-perturbed")
    for i, c in enumerate(cases):
        b = model_batch([c])
        T = b.t.shape[1]
        b.leader_truth = lead[i:i + 1, :T]
        ref = rho_t[i:i + 1, :T]
        e = lambda rho, ref=ref: np.nanmax(np.linalg.norm(rho - ref, axis=-1) / np.linalg.norm(ref, axis=-1)) * 100  # noqa: E731,E501
        own = model_batch([c])  # never the truth's leader
        row = [e(rho_cs[i:i + 1, :T]), e(models.get("calhoun-shah-j2").propagate(own)), e(pert.propagate(b)),
               e(pert.propagate(b, j2=True)),
               e(models.get("second-order").propagate(b))]
        print(f"| {c.case_id} | " + " | ".join(f"{v:.4g} %" for v in row) + " |")


if __name__ == "__main__":
    main()
    environment()

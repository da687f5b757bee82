"""Regenerate docs/environment.md's table and docs/env-gto.png: the paper's
model's error on its GTO with the real environment's forces switched on in
turn (the registry's env-gto-* families, satkit truth).

Usage: python3 tools/env_table.py [--out results/env-gto]   (about 5 s)
"""

import argparse
from pathlib import Path

import vtxo_validate as vv

LEVELS = [("1-pm", "point mass"), ("2-j2", "+ J2"), ("3-8x8", "J2 → 8×8 field"), ("4-sunmoon", "+ Sun, Moon"),
          ("5-srp", "+ SRP"), ("6-drag", "+ drag")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/env-gto")
    a = ap.parse_args()
    ids = [c.case_id for c in vv.load_cases() if c.family.startswith("env-gto-")]
    run = vv.run(vv.load_cases(ids=ids), out=a.out, figures=False)
    s = run.summary.set_index("case_id")
    rows = ["| forces | 100 m: max error | final separation | 1000 m: max error | final separation |",
            "| --- | ---: | ---: | ---: | ---: |"]
    for key, label in LEVELS:
        c0, c1 = (f"env-gto-{key}-gto-separation_km{k}" for k in (0, 1))
        rows.append(f"| {label} | {s.loc[c0, 'max_error_percent']:.4f} % | {s.loc[c0, 'final_separation_km']:.3f} km "
                    f"| {s.loc[c1, 'max_error_percent']:.4f} % | {s.loc[c1, 'final_separation_km']:.3f} km |")
    print("\n".join(rows))
    from vtxo_validate.plots import _figure, _save
    fig = _figure(figsize=(9, 6.5))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, k, sep in zip(axes, (0, 1), ("100 m", "1000 m")):
        for key, label in LEVELS:
            ts = run.timeseries(f"env-gto-{key}-gto-separation_km{k}")
            ax.plot(ts.t_s / 3600.0, ts.error_percent, lw=1.1, label=label)
        ax.set_ylabel(f"error at {sep} (% of separation)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[1].set_xlabel("time (h)")
    axes[0].set_title("The paper's model on its GTO, satkit truth, forces switched on in turn (VTXO pair)")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.08, top=0.94, hspace=0.08)
    out = Path(__file__).resolve().parent.parent / "docs" / "env-gto.png"
    _save(fig, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

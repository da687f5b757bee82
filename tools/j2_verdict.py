"""docs/models.md's verdict under J2: every model's max error at 100 m and
1000 m on the paper's GTO under J2 and under every force (the satkit
truth), the breakdown separations under J2 at 1 %, 2 % and 10 % (the
encke truth with J2, a map of the GTO's one point), and the validity maps
on the two-body and the J2 truth (their figures into docs/). Prints the
markdown tables.

Usage: python3 tools/j2_verdict.py [--jobs 2] [--skip-maps] [--work DIR]
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import vtxo_validate as vv
from vtxo_validate import models

DOCS = Path(__file__).resolve().parent.parent / "docs"
#: Self-contained models (they see the initial states, grid, GM and epoch only).
SELF_CONTAINED = ["calhoun-shah", "yamanaka-ankersen", "hcw", "second-order", "schweighart-sedwick",
                  "calhoun-shah-j2", "gim-alfriend", "koenig-j2"]
#: The models of the maps: the paper's, its Keplerian STM, and the J2-aware ones.
MAP_MODELS = ["calhoun-shah", "yamanaka-ankersen", "schweighart-sedwick", "calhoun-shah-j2", "gim-alfriend",
              "koenig-j2"]
#: The paper's GTO (perigee 6,778 km, apogee 42,164 km).
GTO_ECC = (42164.0 - 6778.0) / (42164.0 + 6778.0)
SEPARATIONS = tuple(float(s) for s in np.logspace(-3, 1, 13))
#: The GTO's breakdowns: out to 100 km (koenig-j2 holds to 10 % near 10 km).
GTO_SEPARATIONS = tuple(float(s) for s in np.logspace(-3, 2, 16))


def environment():
    """Max error (%) of every model on env-gto-2-j2 and env-gto-6-drag."""
    from vtxo_validate.pipeline.engine import _truth_and_paper_model, model_batch
    cases = [c for c in vv.load_cases() if c.family in ("env-gto-2-j2", "env-gto-6-drag")]
    tic = time.perf_counter()
    _, _, lead, rho_t, _ = _truth_and_paper_model(cases, set())
    print(f"satkit truth for {len(cases)} cases in {time.perf_counter() - tic:.1f} s\n")
    cols = SELF_CONTAINED + ["calhoun-shah-perturbed"]
    print("| case | " + " | ".join(f"`{m}`" for m in SELF_CONTAINED) + " | `calhoun-shah-perturbed`, j2 (truth's "
          "leader) |")
    print("| --- |" + " ---: |" * len(cols))
    out = {}
    for i, c in enumerate(cases):
        T = model_batch([c]).t.shape[1]
        ref = rho_t[i:i + 1, :T]
        row = []
        for m in cols:
            b = model_batch([c])
            opts = {}
            if m == "calhoun-shah-perturbed":
                b.leader_truth, opts = lead[i:i + 1, :T], {"j2": True}
            rho = models.get(m).propagate(b, **opts)
            row.append(np.nanmax(np.linalg.norm(rho - ref, axis=-1) / np.linalg.norm(ref, axis=-1)) * 100)
        out[c.case_id] = dict(zip(cols, row))
        label = ("100 m" if c.separation_km[0] < 0.5 else "1000 m") + (", J2" if "j2" in c.family else
                                                                        ", every force")
        print(f"| {label} | " + " | ".join(f"{v:.4g} %" for v in row) + " |")
    return out


def breakdowns(work, jobs):
    """The breakdown separations on the paper's GTO under J2 (encke)."""
    tic = time.perf_counter()
    _, brk = vv.validity_map(SELF_CONTAINED, work / "gto-j2", truth="j2", ecc=(GTO_ECC,), inc=(0.0,),
                             separation_km=GTO_SEPARATIONS, thresholds=(1.0, 2.0, 10.0), jobs=jobs)
    print(f"\nbreakdowns under J2 in {time.perf_counter() - tic:.1f} s\n")
    print("| model | 1 % | 2 % | 10 % |")
    print("| --- | ---: | ---: | ---: |")
    table = {}
    for r in brk:
        table.setdefault(r["model"], {})[r["threshold_percent"]] = r
    for m in SELF_CONTAINED:
        cells = []
        for th in (1.0, 2.0, 10.0):
            r = table[m][th]
            cells.append(_cell(r, max(GTO_SEPARATIONS)))
        print(f"| `{m}` | " + " | ".join(cells) + " |")
    return brk


def _cell(r, end):
    """A breakdown row as the docs print it."""
    s, note = r["separation_km"], str(r["note"] or "")
    if note.startswith("at or below"):
        return f"beyond {end:g} km"
    if note.startswith("above"):
        return "none (above it at 1 m)"
    return f"{s * 1e3:,.0f} m" if s < 10 else f"{s:,.1f} km"


def map_table(work, tag="j2", inc=28.5):
    """The J2 map's breakdowns at one inclination, by eccentricity."""
    import pandas as pd
    b = pd.read_csv(work / f"map-{tag}" / "breakdown.csv")
    b["note"] = b["note"].fillna("")
    b = b[b.inc_deg == inc]
    ms = ["calhoun-shah-j2", "gim-alfriend", "koenig-j2"]
    print("\n| e | " + " | ".join(f"`{m}` {t:g} %" for m in ms for t in (1.0, 10.0)) + " |")
    print("| ---: |" + " ---: |" * 6)
    for e in sorted(b.ecc.unique()):
        cells = [_cell(b[(b.ecc == e) & (b.model == m) & (b.threshold_percent == t)].iloc[0].to_dict(),
                       max(SEPARATIONS)) for m in ms for t in (1.0, 10.0)]
        print(f"| {e:g} | " + " | ".join(cells) + " |")


def maps(work, jobs):
    for truth, tag in (("two-body", "2body"), ("j2", "j2")):
        tic = time.perf_counter()
        vv.validity_map(MAP_MODELS, work / f"map-{tag}", truth=truth,
                        ecc=(0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9), inc=(0.0, 28.5, 63.4),
                        separation_km=SEPARATIONS, jobs=jobs)
        print(f"map on the {truth} truth: {time.perf_counter() - tic:.1f} s")
        for png in sorted((work / f"map-{tag}" / "figures").glob("*.png")):
            shutil.copyfile(png, DOCS / f"map-{tag}-{png.name.removesuffix('-map.png').removesuffix('.png')}.png")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skip-maps", action="store_true")
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="vtxo-j2-verdict-"))
    environment()
    breakdowns(work, a.jobs)
    if not a.skip_maps:
        maps(work, a.jobs)
        map_table(work)
    print(f"\nwork in {work}")


if __name__ == "__main__":
    main()

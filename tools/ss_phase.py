"""docs/models.md's offset-direction and starting-phase table of the J2
models on a circular LEO: 100 m radial, along-track and cross-track
offsets, starting arguments of latitude 0, 20, 45 and 90 deg, inclinations
0, 28.5 and 63.4 deg, four orbits on the encke truth with J2. The validity
map starts every orbit at u0 = 0 with a radial offset; this is what it does
not cover. Prints the markdown table of max error (%).

Usage: python3 tools/ss_phase.py [--work DIR]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

import vtxo_validate as vv

MODELS = ["schweighart-sedwick", "koenig-j2", "calhoun-shah-j2"]
INCS, PHASES = (0.0, 28.5, 63.4), (0.0, 20.0, 45.0, 90.0)
CASE = """family = "{family}"
description = "a 100 m offset {direction} at u0 = {u} deg"
[formation]
separation_km = [{s0!r}, {s1!r}, {s2!r}]
[run]
orbits = 4
sample_step_s = 60.0
[truth]
perturbations = ["j2"]
[gate]
max_error_percent = 1.0
[model]
names = {models}
[[orbit]]
name = "leo"
sma_km = 6778.0
ecc = 0.0
inc_deg = {inc!r}
raan_deg = 0.0
aop_deg = 0.0
ta_deg = {u!r}
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None)
    args = ap.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="ss-phase-"))
    cdir = work / "cases"
    cdir.mkdir(parents=True, exist_ok=True)
    for inc in INCS:
        for u in PHASES:
            i, uu = np.radians(inc), np.radians(u)
            rad = np.array([np.cos(uu), np.sin(uu) * np.cos(i), np.sin(uu) * np.sin(i)])
            alo = np.array([-np.sin(uu), np.cos(uu) * np.cos(i), np.cos(uu) * np.sin(i)])
            for direction, d in (("radial", rad), ("along", alo), ("cross", np.cross(rad, alo))):
                s = [float(x) for x in 0.1 * d]
                fam = f"ss-i{inc:g}-u{u:g}-{direction}".replace(".", "p")
                (cdir / f"{fam}.toml").write_text(CASE.format(family=fam, direction=direction, u=u, s0=s[0], s1=s[1],
                                                              s2=s[2], inc=inc, models=str(MODELS).replace("'", '"')))
    run = vv.run(vv.load_cases(cdir), out=work / "run", summary_only=True)
    s = run.summary
    err = {(r.family, r.model): r.max_error_percent for r in s.itertuples()}
    print("| offset | inclination | " + " | ".join(f"u0 = {u:g} deg" for u in PHASES) + " |")
    print("| --- | ---: |" + " ---: |" * len(PHASES))
    for m in MODELS:
        print(f"| **`{m}`** | | " + " | " * (len(PHASES) - 1) + " |")
        for direction in ("radial", "along", "cross"):
            for inc in INCS:
                cells = [err[(f"ss-i{inc:g}-u{u:g}-{direction}".replace(".", "p"), m)] for u in PHASES]
                print(f"| {direction} | {inc:g} deg | " + " | ".join(f"{c:.3g} %" for c in cells) + " |")


if __name__ == "__main__":
    main()

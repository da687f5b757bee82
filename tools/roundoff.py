"""How far two checkouts' numbers differ: the models' rho and each case's
max error, on bench_engine.py's 200 generated cases (eccentric, inclined,
skew offsets; the paper's model, and the first 50 under the J2 STMs and
Schweighart-Sedwick), one PD-controlled
case (the collocation's dense output) and the built-in registry.

    python3 tools/roundoff.py OLD_CHECKOUT NEW_CHECKOUT

Each checkout runs in its own process with itself first on sys.path; the
truth is propagated by each (it should agree to the last bit: truth/ is the
same code). Prints the largest difference of rho (mm) and of max error
(percentage points) per set, and where it is.
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_RUN = r"""
import dataclasses, json, sys
import numpy as np
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + "/benchmarks")
import vtxo_validate as vv
from vtxo_validate.pipeline.engine import run_batch
from bench_engine import generated_cases
try:
    from vtxo_validate.cases.variants import with_models
except ImportError:  # a checkout before the registry's split
    from vtxo_validate.cases.registry import with_models
sets = {}
gen = generated_cases(200, 1)
sets["bench-200 calhoun-shah"] = gen
for m in ("koenig-j2", "gim-alfriend", "schweighart-sedwick"):
    sets[f"bench-50 {m}"] = with_models([dataclasses.replace(c, base_id=None) for c in gen[:50]], [m])
reg = vv.load_cases()
base = [c for c in reg if c.case_id == "drift-100m-gto"][0]
eye = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
sets["controlled gto"] = [dataclasses.replace(base, case_id="x-controlled", kp_s2=eye, kd_s=eye, orbits=0.25,
                                              duration_s=0.25 * base.period_s)]
sets["registry"] = reg
out = {}
for name, cases in sets.items():
    res = run_batch(cases)
    out[name] = {"ids": [r["case"].case_id for r in res],
                 "rho": [np.asarray(r["rho_linear_km"]).tolist() for r in res],
                 "err": [float(r["summary"]["max_error_percent"]) for r in res]}
json.dump(out, open(sys.argv[2], "w"))
"""


def run(root, path):
    env = dict(os.environ, PYTHONPATH=str(root))
    subprocess.run([sys.executable, "-c", _RUN, str(root), str(path)], check=True, env=env, cwd=tempfile.gettempdir())
    return json.loads(Path(path).read_text())


def main():
    old, new = (Path(p).resolve() for p in sys.argv[1:3])
    with tempfile.TemporaryDirectory() as d:
        a, b = run(old, Path(d) / "a.json"), run(new, Path(d) / "b.json")
    print(f"{'set':<30} {'cases':>5}  {'max |d rho| (mm)':>16}  {'max |d error| (pp)':>18}  {'max |d rho| / sep':>17}")
    for name in a:
        ra, rb = a[name], b[name]
        assert ra["ids"] == rb["ids"], name
        drho, derr, rel = 0.0, 0.0, 0.0
        for x, y, ea, eb in zip(ra["rho"], rb["rho"], ra["err"], rb["err"]):
            x, y = np.asarray(x), np.asarray(y)
            ok = np.isfinite(x) & np.isfinite(y)
            dd = np.abs(x - y)[ok]
            if dd.size:
                drho = max(drho, float(dd.max()) * 1e6)
                rel = max(rel, float(dd.max() / np.abs(x[ok]).max()))
            derr = max(derr, abs(ea - eb))
        print(f"{name:<30} {len(ra['ids']):>5}  {drho:16.3g}  {derr:18.3g}  {rel:17.3g}")


if __name__ == "__main__":
    main()

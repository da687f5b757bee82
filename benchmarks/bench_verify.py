"""What a verdict costs now that every reader verifies every file: `gate` on
a real run of N cases, against a named baseline in the same run.

- verify: one sha256 pass over every file the manifest lists
  (`store.verify_files`);
- gate: the whole `gate` (open the run, verify every file, recompute every
  check);
- baseline "two files": the same gate with the pass switched off, reading
  only summary.csv and checks.csv, as the gate did before it verified whole
  runs.

The run: one case file, a sweep of N cases (inclination x RAAN) on the
paper's GTO shape, 100 m skew separation, four orbits at 60 s samples, with
every per-case file (about 260 kB a case). Built once in --dir (kept for the
next call), timed warm (the files in the page cache), best of --repeat.

Usage: python3 benchmarks/bench_verify.py [--n 10000] [--dir /tmp/vv-bench-verify] [--repeat 3]
"""

import argparse
import contextlib
import io
import math
import subprocess
import sys
import time
from pathlib import Path

CASE = """\
family = "bench"
description = "a sweep of {n} cases for the verification benchmark"
[formation]
separation_km = [0.1, 0.05, -0.02]
[run]
orbits = 4
sample_step_s = 60.0
[gate]
max_error_percent = 50.0
[sweep]
"orbit.inc_deg" = {{start = 0.0, stop = 99.0, num = {a}}}
"orbit.raan_deg" = {{start = 0.0, stop = 356.0, num = {b}}}
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 30.0
ta_deg = 10.0
"""


def best(fn, repeat):
    out = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--dir", default="/tmp/vv-bench-verify")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    a = max(1, int(round(math.sqrt(args.n))))
    b = max(1, args.n // a)
    d = Path(args.dir) / f"n{a * b}"
    run = d / "run"
    if not (run / "manifest.json").is_file():
        (d / "cases").mkdir(parents=True, exist_ok=True)
        (d / "cases" / "bench.toml").write_text(CASE.format(n=a * b, a=a, b=b))
        subprocess.run([sys.executable, "-m", "vtxo_validate", "run", "--cases", str(d / "cases"), "--out", str(run),
                        "--no-figures", "--no-progress"], check=True, stdout=subprocess.DEVNULL)
    from vtxo_validate import store
    from vtxo_validate.verdicts.gate import gate
    man = store.read_manifest(run)
    size = sum((run / f).stat().st_size for f in man["files"])

    def quiet_gate():
        with contextlib.redirect_stdout(io.StringIO()):
            gate(run)
    t_verify = best(lambda: store.verify_files(run, man), args.repeat)
    t_gate = best(quiet_gate, args.repeat)
    full = store.verify_files
    store.verify_files = lambda *x, **k: None
    try:
        t_two = best(quiet_gate, args.repeat)
    finally:
        store.verify_files = full
    print(f"run: {a * b} cases, {len(man['files'])} files, {size / 1e9:.2f} GB (warm, best of {args.repeat})")
    print(f"verify every file        {t_verify:7.2f} s  ({size / 1e9 / t_verify:.2f} GB/s)")
    print(f"gate, every file         {t_gate:7.2f} s")
    print(f"gate, two files (before) {t_two:7.2f} s  -> the whole-run check costs {t_gate / t_two:.1f}x")


if __name__ == "__main__":
    main()

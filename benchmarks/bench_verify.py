"""What a verdict costs now that every reader verifies every file: `gate` on
a real run of N cases, against a named baseline in the same run.

- verify: one sha256 pass over every file the manifest lists
  (`store.verify_files`);
- gate: the whole `gate` (open the run, verify every file, recompute every
  check);
- baseline "two files": the same gate with the pass switched off, reading
  only summary.csv and checks.csv, as the gate did before it verified whole
  runs.

The run: bench_campaign.py's N cases (a multiple of 400: inclination x
RAAN x skew separation on a GTO, four orbits at 60 s samples), with every
per-case file (about 260 kB a case). Built once in --dir (kept for the next
call), timed warm (the files in the page cache), best of --repeat.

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

from bench_campaign import case_file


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
    d = Path(args.dir) / f"n{args.n}"
    run = d / "run"
    if not (run / "manifest.json").is_file():
        cases = case_file(d / "cases", args.n)
        r = subprocess.run([sys.executable, "-m", "vtxo_validate", "run", "--cases", str(cases), "--out", str(run),
                            "--no-figures", "--no-progress"], stdout=subprocess.DEVNULL)
        if r.returncode not in (0, 1):  # 1: some cases fail their gate, and the run is whole
            raise SystemExit(f"the run exited {r.returncode}")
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
    print(f"run: {args.n} cases, {len(man['files'])} files, {size / 1e9:.2f} GB (warm, best of {args.repeat})")
    print(f"verify every file        {t_verify:7.2f} s  ({size / 1e9 / t_verify:.2f} GB/s)")
    print(f"gate, every file         {t_gate:7.2f} s")
    print(f"gate, two files (before) {t_two:7.2f} s  -> the whole-run check costs {t_gate / t_two:.1f}x")


if __name__ == "__main__":
    main()

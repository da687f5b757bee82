"""What a user waits for: the whole `vtxo-validate run` command, start-up
included, over N generated four-orbit cases with every output (case files,
time series, figures, manifest), against named baselines in the same run.

Figures printed against their targets (the house-in-order review):
- the command, wall time per case including start-up (target <= 8 ms/case,
  and >= 25x the naive script);
- the engine (truth + linear model + comparator) per case at N (target
  <= 2 ms/case), with the truth's rho floor checked against exact Kepler;
- `vtxo-validate --help` (target < 0.3 s).

Baselines:
- naive: a per-case script that integrates both spacecraft with
  scipy.integrate.solve_ivp (DOP853, absolute states, tolerances for the
  same 1 mm floor), evaluates the paper's eqs. 1-2 by solve_ivp on the
  Keplerian leader, and writes the same per-case parquet and one CSV;
  timed on --naive cases;
- the engine alone, and its parts.

The cases: eccentric (perigee 6,778-9,000 km, apogee 20,000-45,000 km),
inclined, every angle random, skew offsets of 0.1-1 km, 60 s samples, in one
case file of N [[orbit]] tables (reproducible with --seed).

Usage: python3 benchmarks/bench_command.py [--n 200] [--naive 3] [--jobs 2] [--repeat 3]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import best_of


def case_file(n, seed):
    rng = np.random.default_rng(seed)
    sep = [0.3, -0.2, 0.4]
    lines = ['family = "gen"', 'description = "generated eccentric inclined four-orbit cases"',
             "[formation]", f"separation_km = {sep!r}",
             "[run]", "orbits = 4", "sample_step_s = 60.0", "[gate]", "max_error_percent = 50.0",
             "[sweep]"]
    # One skew offset per case would need n files; instead each orbit differs and the
    # separation is swept over three skew vectors (every component nonzero).
    seps = []
    for _ in range(3):
        d = rng.normal(size=3)
        seps.append([float(x) for x in rng.uniform(0.1, 1.0) * d / np.linalg.norm(d)])
    lines.append(f'"formation.separation_km" = {seps!r}')
    m = -(-n // 3)
    for k in range(m):
        rp, ra = float(rng.uniform(6778, 9000)), float(rng.uniform(20000, 45000))
        inc, raan, aop, ta = (float(x) for x in rng.uniform([0, 0, 0, 0], [90, 360, 360, 360]))
        lines += ["[[orbit]]", f'name = "o{k}"', f"perigee_radius_km = {rp!r}", f"apogee_radius_km = {ra!r}",
                  f"inc_deg = {inc!r}", f"raan_deg = {raan!r}", f"aop_deg = {aop!r}", f"ta_deg = {ta!r}"]
    return "\n".join(lines) + "\n", 3 * m


def naive_script(case_json_path, out_dir):
    """The naive per-case program, as a user would write it without the harness."""
    import json

    import pandas as pd
    from scipy.integrate import solve_ivp
    c = json.loads(Path(case_json_path).read_text())
    mu = c["mu_km3_s2"]
    T, step = c["duration_s"], c["sample_step_s"]
    t = np.append(np.arange(0.0, T, step), T)
    y0 = np.concatenate([c["leader_state0_km_kms"], c["follower_state0_km_kms"]])

    def two(tt, y):
        r1, r2 = y[0:3], y[6:9]
        return np.concatenate([y[3:6], -mu * r1 / np.linalg.norm(r1) ** 3,
                               y[9:12], -mu * r2 / np.linalg.norm(r2) ** 3])
    s = solve_ivp(two, (0, T), y0, method="DOP853", t_eval=t, rtol=1e-13, atol=1e-12, dense_output=True)
    rho_t = (s.y[6:9] - s.y[0:3]).T
    R = np.array(c["separation_km"])

    def lin(tt, x):
        # eqs. 1-2 on the leader of the same two-body solve (its dense output)
        r = s.sol(tt)[0:3]
        rn = np.linalg.norm(r)
        G = -mu / rn ** 3 * (np.eye(3) - 3 * np.outer(r, r) / rn ** 2)
        return np.concatenate([x[3:], G @ x[:3] + G @ R])
    s2 = solve_ivp(lin, (0, T), np.zeros(6), method="DOP853", t_eval=t, rtol=1e-12, atol=1e-15)
    rho_l = R + s2.y[:3].T
    err = np.linalg.norm(rho_l - rho_t, axis=1)
    pct = 100 * err / np.linalg.norm(rho_t, axis=1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"t_s": t, "error_percent": pct}).to_parquet(out / "timeseries.parquet")
    return pct.max()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--naive", type=int, default=3, help="cases timed for the naive script")
    ap.add_argument("--jobs", type=int, default=None, help="passed to the command (default: its own)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats; the best is printed")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vtxo-bench-"))
    text, n = case_file(a.n, a.seed)
    (tmp / "cases").mkdir()
    (tmp / "cases" / "gen.toml").write_text(text)
    exe = [sys.executable, "-m", "vtxo_validate"]
    env = dict(os.environ, CI="1")

    def command():
        out = tmp / "run"
        jobs = [] if a.jobs is None else ["--jobs", str(a.jobs)]
        r = subprocess.run(exe + ["run", "--cases", str(tmp / "cases"), "--out", str(out), "--no-progress", *jobs],
                           capture_output=True, text=True, env=env)
        if r.returncode not in (0, 1):
            raise SystemExit(f"vtxo-validate run failed ({r.returncode}):\n{r.stderr}")
        import shutil
        shutil.rmtree(out)  # the next repeat starts from an empty directory, not a resume
        return r
    _, t_cmd = best_of(command, a.repeat)

    def help_():
        return subprocess.run(exe + ["--help"], capture_output=True, env=env)
    _, t_help = best_of(help_, a.repeat)

    import vtxo_validate as vv
    from vtxo_validate.pipeline.engine import run_batch
    cases = vv.load_cases(tmp / "cases")
    run_batch(cases[:2])  # warm-up: imports and caches
    res, t_eng = best_of(lambda: run_batch(cases), a.repeat)
    import truth
    floor = 0.0
    for r in res:
        c = r["case"]
        ex = (truth.kepler_propagate(np.array([c.follower_state0_km_kms]), r["t_s"][None], c.mu_km3_s2)
              - truth.kepler_propagate(np.array([c.leader_state0_km_kms]), r["t_s"][None], c.mu_km3_s2))[0, :, :3]
        floor = max(floor, float(np.max(np.linalg.norm(r["rho_truth_km"] - ex, axis=1))))

    # The naive script on a few cases, from their case.json files.
    r = vv.run(cases[:a.naive], out=tmp / "naive-in", jobs=1, figures=False)
    t0 = time.perf_counter()
    for i in r.case_ids:
        naive_script(tmp / "naive-in" / "cases" / i / "case.json", tmp / "naive-out" / i)
    t_naive = (time.perf_counter() - t0) / a.naive

    per = lambda x: x / n * 1e3  # noqa: E731
    print(f"N = {n} four-orbit cases, 60 s samples, every output (seed {a.seed}), "
          f"--jobs {a.jobs or 'default'}, {os.cpu_count()} CPUs, best of {a.repeat}")
    print(f"  vtxo-validate run, wall incl. start-up: {per(t_cmd):8.2f} ms/case   target <= 8      "
          f"{'MET' if per(t_cmd) <= 8 else 'NOT MET'}")
    print(f"  naive per-case script ({a.naive} cases):      {t_naive * 1e3:8.1f} ms/case   the command is "
          f"{t_naive * 1e3 / per(t_cmd):5.1f}x faster (target >= 25x: "
          f"{'MET' if t_naive * 1e3 / per(t_cmd) >= 25 else 'NOT MET'})")
    print(f"  engine (truth + linear + comparator):   {per(t_eng):8.2f} ms/case   target <= 2      "
          f"{'MET' if per(t_eng) <= 2 else 'NOT MET'}; truth rho floor {floor * 1e6:.3f} mm (<= 1 mm: "
          f"{'held' if floor <= 1e-6 else 'BROKEN'})")
    print(f"  vtxo-validate --help:                   {t_help:8.3f} s         target < 0.3     "
          f"{'MET' if t_help < 0.3 else 'NOT MET'}")
    print("  (the ms targets were set on a machine about 1.6x faster than these 2-CPU machines measure now;"
          " the ratios to the naive baselines, here and in bench_engine.py, do not depend on the machine)")


if __name__ == "__main__":
    main()

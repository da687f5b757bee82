"""A dispersed Monte Carlo campaign streamed through a Dask cluster: wall
time and memory at 10^4 and 10^5 cases (10^6 behind --million).

The cases are the paper's GTO over four orbits at 60 s samples, the
separation dispersed in all three components and the insertion dispersed
in inclination, argument of perigee and true anomaly, gated at the 99th
percentile with 95 % confidence (one [dispersion] file, ``samples = N``).

The cluster is started as a user would start one: ``dask scheduler`` and
``dask worker --nworkers 1 --nthreads 1 --no-nanny`` processes over TCP on
this machine. Each point runs ``vtxo-validate run --scheduler ... --summary-only``
in a fresh process and reports:
- the client's peak RSS (its own VmHWM: it starts no children);
- each worker's peak RSS (VmHWM of the worker processes, sampled after the
  run; a fresh cluster per point, so the peak is that point's);
- the wall time and the disk the run directory takes;
- then `vtxo-validate gate` and `vtxo-validate report` on the finished run,
  each in its own process: wall time and peak RSS.

Named baselines in the same run: the 10^4 point's client is the reference
for the memory of every later process (flat means the 10^5 and 10^6 runs,
and their gate and report, are within 30 % of it), and the same 10^4 cases through a local process pool (``--jobs 2``),
the harness's default executor.

Usage: python3 benchmarks/bench_stream.py [--workers 2] [--million]
"""

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_campaign import _WRAP  # the run's own peak RSS, through a wrapper process

CASE = """\
family = "mc-gto"
description = "the paper's GTO: insertion errors and a separation dispersion"
[formation]
separation_km = [0.1, 0.0, 0.0]
[run]
orbits = 4
sample_step_s = 60.0
[gate]
max_error_percent = 2.5
percentile = 99
confidence = 0.95
[dispersion]
samples = {n}
seed = 1
[dispersion.keys]
"orbit.inc_deg" = {{ truncnorm = [0.0, 0.1, 0.0, 1.0] }}
"orbit.aop_deg" = {{ normal = [0.0, 0.1] }}
"orbit.ta_deg" = {{ normal = [0.0, 0.05] }}
"formation.separation_km" = {{ uniform = [[0.09, -0.01, -0.01], [0.11, 0.01, 0.01]] }}
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""



def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hwm_mb(pid):
    """A process's peak resident set (VmHWM), MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Cluster:
    """``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes on TCP."""

    def __init__(self, workers, tmp):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = dict(os.environ, OMP_NUM_THREADS="1", DASK_DISTRIBUTED__WORKER__DAEMON="False")
        log = open(tmp / "dask.log", "ab")
        self.procs = [subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                        "--dashboard-address", ":0", "--no-show"], stdout=log, stderr=log, env=env)]
        self.workers = [subprocess.Popen(["dask", "worker", self.address, "--nthreads", "1", "--no-nanny",
                                          "--no-dashboard", "--memory-limit", "0"], stdout=log, stderr=log, env=env)
                        for _ in range(workers)]
        self.procs += self.workers
        from dask.distributed import Client
        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(self.address, timeout=5) as c:
                    if len(c.scheduler_info()["workers"]) == workers:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("the Dask cluster did not come up in 120 s")
            time.sleep(0.5)

    def worker_peaks(self):
        return [_hwm_mb(p.pid) for p in self.workers]

    def close(self):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def point(tmp, n, workers, scheduler=True):
    cases = tmp / f"c{n}"
    cases.mkdir(parents=True, exist_ok=True)
    (cases / "mc.toml").write_text(CASE.format(n=n))
    out = tmp / f"o{n}-{'dask' if scheduler else 'pool'}"
    cluster = Cluster(workers, tmp) if scheduler else None
    try:
        cmd = [sys.executable, "-m", "vtxo_validate", "run", "--cases", str(cases), "--out", str(out),
               "--summary-only", "--no-progress"]
        cmd += ["--scheduler", cluster.address] if scheduler else ["--jobs", str(workers)]
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", _WRAP, *cmd], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode not in (0, 1):
            raise SystemExit(r.stderr[-3000:])
        peak = int(r.stdout.strip().splitlines()[-1]) / 1024
        wpeak = cluster.worker_peaks() if scheduler else []
    finally:
        if cluster:
            cluster.close()
    disk = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    man = json.loads((out / "manifest.json").read_text())
    last = [x for x in r.stdout.splitlines() if x.startswith("family ")]
    after = {}
    if scheduler:  # the verdict read back: `gate` and `report` on the finished run, each its own process
        for cmd in ("gate", "report"):
            t0 = time.perf_counter()
            g = subprocess.run([sys.executable, "-c", _WRAP, sys.executable, "-m", "vtxo_validate", cmd, str(out)],
                               capture_output=True, text=True)
            if g.returncode not in (0, 1):
                raise SystemExit(g.stderr[-3000:])
            after[cmd] = (time.perf_counter() - t0, int(g.stdout.strip().splitlines()[-1]) / 1024)
    shutil.rmtree(out, ignore_errors=True)
    return {"n": n, "wall": wall, "client_mb": peak, "workers_mb": wpeak, "disk": disk,
            "cases": man["case_count"], "verdict": last[0] if last else "", "after": after}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--million", action="store_true", help="add the 10^6-case point (about half an hour on 2 cores)")
    ap.add_argument("--sizes", type=int, nargs="*", help="the points to run, in place of 10^4 and 10^5")
    a = ap.parse_args()
    sizes = a.sizes or [10_000, 100_000] + ([1_000_000] if a.million else [])
    tmp = Path(tempfile.mkdtemp(prefix="vtxo-stream-"))
    try:
        print(f"dispersed four-orbit GTO cases, 60 s samples, summary-only, {a.workers} Dask workers over TCP")
        base = point(tmp, sizes[0], a.workers, scheduler=False)
        print(f"  baseline: process pool --jobs {a.workers}, N = {base['n']:>9,}: {base['wall']:8.1f} s wall, "
              f"{1e3 * base['wall'] / base['n']:5.2f} ms/case, peak RSS {base['client_mb']:5.0f} MB (largest process)")
        res = []
        for n in sizes:
            p = point(tmp, n, a.workers)
            res.append(p)
            print(f"  dask N = {n:>9,}: {p['wall']:8.1f} s wall, {1e3 * p['wall'] / n:5.2f} ms/case, client peak RSS "
                  f"{p['client_mb']:5.0f} MB, workers {', '.join(f'{w:.0f}' for w in p['workers_mb'])} MB, "
                  f"{p['disk'] / 1e6:7.1f} MB on disk", flush=True)
            print(f"    {p['verdict']}", flush=True)
            print("    then " + "; ".join(f"`{k}` {w:.1f} s at {mb:.0f} MB peak" for k, (w, mb) in p["after"].items()),
                  flush=True)
        ref = res[0]["client_mb"]
        for p in res[1:]:
            print(f"  client peak RSS at N = {p['n']:,} vs N = {res[0]['n']:,}: {p['client_mb'] / ref:.2f}x (target "
                  f"<= 1.3); gate {p['after']['gate'][1] / ref:.2f}x, report {p['after']['report'][1] / ref:.2f}x "
                  f"the N = {res[0]['n']:,} run's client")
        print(f"  dask vs process pool at N = {base['n']:,}: {base['wall'] / res[0]['wall']:.2f}x the pool's speed")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

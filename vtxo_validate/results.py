"""The results store: the layout of design.md, written atomically.

Every file is written under a temporary name in its directory and renamed
into place, so a killed run never leaves a half-written file under a final
name.
"""

import csv
import datetime as _dt
import hashlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SUMMARY_COLUMNS = ["case_id", "family", "orbit", "separation0_km", "orbits", "duration_s",
                   "final_separation_km", "max_separation_km", "final_error_percent",
                   "max_error_percent", "threshold_percent", "passed"]
TIMESERIES_COLUMNS = ["t_s", "leader_x_km", "leader_y_km", "leader_z_km",
                      "rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km",
                      "rho_linear_x_km", "rho_linear_y_km", "rho_linear_z_km",
                      "separation_km", "error_km", "error_percent"]


def atomic_write_bytes(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path, text):
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path, obj):
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _git_info():
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    cwd=root, capture_output=True, text=True,
                                    timeout=10).stdout.strip()) if commit else None
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return commit, dirty


def manifest(cases, started, finished, settings):
    import numpy
    import scipy

    from . import __version__
    commit, dirty = _git_info()
    files = {}
    for c in cases:
        files[c.source_file] = c.source_sha256
    return {
        "run_id": started.strftime("%Y%m%dT%H%M%SZ") + "-" + hashlib.sha256(
            "".join(sorted(files.values())).encode()).hexdigest()[:8],
        "started_utc": started.isoformat(),
        "finished_utc": finished.isoformat(),
        "tool": "vtxo-validate",
        "tool_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "case_files": [{"path": p, "sha256": h} for p, h in sorted(files.items())],
        "case_ids": [c.case_id for c in cases],
        "settings": settings,
    }


def now_utc():
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)


def summary_row(result):
    c, s = result["case"], result["summary"]
    return {
        "case_id": c.case_id, "family": c.family, "orbit": c.orbit,
        "separation0_km": float(np.linalg.norm(c.separation_km)),
        "orbits": c.orbits, "duration_s": c.duration_s,
        "final_separation_km": s["final_separation_km"],
        "max_separation_km": s["max_separation_km"],
        "final_error_percent": s["final_error_percent"],
        "max_error_percent": s["max_error_percent"],
        "threshold_percent": c.max_error_percent,
        "passed": result["passed"],
    }


def write_summary(path, rows):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def timeseries_table(result):
    import pyarrow as pa
    cols = [result["t_s"], *result["leader_km"].T, *result["rho_truth_km"].T,
            *result["rho_linear_km"].T, result["separation_km"], result["error_km"],
            result["error_percent"]]
    return pa.table({name: np.ascontiguousarray(col, dtype=float)
                     for name, col in zip(TIMESERIES_COLUMNS, cols)})


def write_case(out_dir, result):
    import pyarrow.parquet as pq
    d = Path(out_dir) / "cases" / result["case"].case_id
    write_json(d / "case.json", result["case"].to_json())
    buf = io.BytesIO()
    pq.write_table(timeseries_table(result), buf)
    atomic_write_bytes(d / "timeseries.parquet", buf.getvalue())


def read_timeseries(run_dir, case_id):
    import pandas as pd
    return pd.read_parquet(Path(run_dir) / "cases" / case_id / "timeseries.parquet")

"""The results store: the layout of design.md, written atomically.

Every file is written under a temporary name in its directory and renamed
into place, so a killed run never leaves a half-written file under a final
name.
"""

import contextlib
import csv
import datetime as _dt
import hashlib
import io
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from vtxo_validate.run.comparator import passes

SUMMARY_COLUMNS = ["case_id", "family", "orbit", "separation0_km", "orbits", "duration_s",
                   "final_separation_km", "max_separation_km", "final_error_percent",
                   "max_error_percent", "threshold_percent", "passed"]
#: checks.csv: one row per threshold check of a case (read by ``gate``).
CHECK_COLUMNS = ["case_id", "family", "check", "t_s", "value_percent", "threshold_percent",
                 "margin_percent", "passed"]
TIMESERIES_COLUMNS = ["t_s", "leader_x_km", "leader_y_km", "leader_z_km",
                      "rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km",
                      "rho_linear_x_km", "rho_linear_y_km", "rho_linear_z_km",
                      "separation_km", "error_km", "error_percent"]


def _umask():
    u = os.umask(0o022)
    os.umask(u)
    return u


#: Mode of the files we write: what open() would give (mkstemp's is 0600).
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_open(path, mode="wb", **kw):
    """Open a temporary file beside ``path``; on a clean exit it is flushed,
    fsynced, given the umask's mode and renamed onto ``path``; on any error
    it is removed, and ``path`` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path, data):
    with atomic_open(path, "wb") as fh:
        fh.write(data)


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

    from vtxo_validate import __version__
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
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0)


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


def check_rows(result):
    """checks.csv rows of one case; margin = threshold - value (negative fails)."""
    c = result["case"]
    return [{"case_id": c.case_id, "family": c.family, "check": name, "t_s": t,
             "value_percent": v, "threshold_percent": thr, "margin_percent": thr - v,
             "passed": passes(v, thr)} for name, t, v, thr in result["checks"]]


def _cell(v):
    return repr(float(v)) if isinstance(v, (float, np.floating)) else v


@contextlib.contextmanager
def csv_writer(path, columns):
    """An atomic CSV (see :func:`atomic_open`): yields ``write(row_dict)``.
    Floats are written with repr, so they read back bit-identical."""
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        yield lambda row: w.writerow({k: _cell(row[k]) for k in columns})


def write_csv(path, columns, rows):
    """Stream rows (an iterable of dicts) into an atomic CSV (:func:`csv_writer`)."""
    with csv_writer(path, columns) as write:
        for row in rows:
            write(row)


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


def read_case_json(run_dir, case_id):
    return json.loads((Path(run_dir) / "cases" / case_id / "case.json").read_text())


def load_result(run_dir, case_id):
    """A case's stored time series, in the shape of an engine result dict
    (what the figures take); ``case`` carries case_id, family and orbit."""
    from types import SimpleNamespace
    cj = read_case_json(run_dir, case_id)
    df = read_timeseries(run_dir, case_id)
    xyz = lambda p: df[[f"{p}_x_km", f"{p}_y_km", f"{p}_z_km"]].to_numpy()  # noqa: E731
    return {"case": SimpleNamespace(case_id=cj["case_id"], family=cj["family"], orbit=cj["orbit"]),
            "t_s": df["t_s"].to_numpy(), "leader_km": xyz("leader"),
            "rho_truth_km": xyz("rho_truth"), "rho_linear_km": xyz("rho_linear"),
            "separation_km": df["separation_km"].to_numpy(), "error_km": df["error_km"].to_numpy(),
            "error_percent": df["error_percent"].to_numpy()}


def read_csv_rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


class RunError(ValueError):
    """A run directory that cannot be read: the message says what and how to fix it."""


def _read_csv(path, columns, what):
    if not path.is_file():
        raise RunError(f"{path}: missing; the run is incomplete or not a vtxo-validate run "
                       f"(re-run `vtxo-validate run --out {path.parent}`)")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            missing = [c for c in columns if c not in header]
            if missing:
                raise RunError(f"{path}: not a {what} file (missing columns {', '.join(missing)}); "
                               f"re-run `vtxo-validate run --out {path.parent}`")
            rows = list(reader)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise RunError(f"{path}: unreadable ({exc}); re-run `vtxo-validate run --out {path.parent}`") from None
    for k, r in enumerate(rows, start=2):
        if None in r or any(r.get(c) is None for c in columns):
            raise RunError(f"{path}: line {k} is truncated; the file is corrupt, re-run the campaign")
    return rows


def _float(path, line, row, key):
    try:
        v = float(row[key])
    except (TypeError, ValueError):
        raise RunError(f"{path}: line {line}: {key} = {row[key]!r} is not a number; "
                       "the file is corrupt, re-run the campaign") from None
    return v


def load_run(run_dir):
    """(manifest, summary rows, {case_id: [checks]}) of a finished run; RunError otherwise."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunError(f"{d}: no such run directory; give the --out of a `vtxo-validate run`")
    mp = d / "manifest.json"
    if not mp.is_file():
        raise RunError(f"{d}: no manifest.json, so the run did not finish (or this is not a run "
                       f"directory); finish it with `vtxo-validate run --out {d}` (it resumes)")
    try:
        man = json.loads(mp.read_text(encoding="utf-8"))
        ids = list(man["case_ids"])
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise RunError(f"{mp}: corrupt manifest ({exc}); re-run `vtxo-validate run --out {d}`") from None
    summary = _read_csv(d / "summary.csv", SUMMARY_COLUMNS, "summary")
    checks_rows = _read_csv(d / "checks.csv", CHECK_COLUMNS, "checks")
    if not summary:
        raise RunError(f"{d}: the run holds zero cases; a gate over zero cases never passes "
                       "(select at least one case)")
    got = [r["case_id"] for r in summary]
    if got != ids:
        missing = sorted(set(ids) - set(got))
        raise RunError(f"{d / 'summary.csv'}: does not match manifest.json "
                       f"({len(got)} rows for {len(ids)} cases"
                       + (f"; missing {', '.join(missing[:5])}" if missing else "")
                       + f"); re-run `vtxo-validate run --out {d}`")
    checks = {}
    for k, r in enumerate(checks_rows, start=2):
        p = d / "checks.csv"
        r["value"] = _float(p, k, r, "value_percent")
        r["threshold"] = _float(p, k, r, "threshold_percent")
        r["t"] = _float(p, k, r, "t_s")
        checks.setdefault(r["case_id"], []).append(r)
    for k, r in enumerate(summary, start=2):
        p = d / "summary.csv"
        thr = r.get("threshold_percent", "")
        if thr in ("", "nan", "None") or not math.isfinite(_float(p, k, r, "threshold_percent")):
            raise RunError(f"{p}: line {k}: case {r['case_id']} has no threshold; "
                           "set gate.max_error_percent in its case file and re-run")
        if r["case_id"] not in checks:
            raise RunError(f"{d / 'checks.csv'}: case {r['case_id']} has no threshold checks; "
                           "set gate.max_error_percent in its case file and re-run")
        for ch in checks[r["case_id"]]:
            if not math.isfinite(ch["threshold"]) or ch["threshold"] <= 0:
                raise RunError(f"{d / 'checks.csv'}: case {r['case_id']} check {ch['check']} has "
                               f"threshold {ch['threshold']}; give a positive threshold in the case file")
    return man, summary, checks

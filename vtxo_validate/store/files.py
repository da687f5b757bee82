"""The results layout's files, written atomically: the column sets, the
atomic writers (a temporary name, then a rename), CSV, the time series and
a case's folder."""

import contextlib
import csv
import datetime as _dt
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

SUMMARY_COLUMNS = ["case_id", "family", "orbit", "separation0_km", "orbits", "duration_s",
                   "final_separation_km", "max_separation_km", "final_error_percent",
                   "max_error_percent", "threshold_percent", "passed"]
#: checks.csv: one row per threshold check of a case (read by ``gate``).
CHECK_COLUMNS = ["case_id", "family", "check", "t_s", "value_percent", "threshold_percent",
                 "margin_percent", "passed"]
#: The model column of summary.csv and checks.csv, written (after ``orbit``
#: and ``family``) when a run's cases select any model besides the paper's:
#: a run of the default model alone reads as it always has.
MODEL_COLUMN = "model"
#: The error in the truth leader's local orbital frame (RTN: radial, along-
#: track, cross-track), in km: each component's largest magnitude over the
#: run and its signed final value. Written after design.md's columns; a run of
#: an earlier version, which lacks them, still reads.
RTN_SUMMARY_COLUMNS = [f"{w}_error_{a}_km" for w in ("max", "final") for a in ("radial", "along", "cross")]
#: The case's compute time (s): its batch's wall time in the engine, shared
#: among the batch's cases by their samples (a batch is one array program;
#: a case's own time is not separable). Last, after the RTN columns.
TIME_COLUMN = "compute_s"
TIMESERIES_COLUMNS = ["t_s", "leader_x_km", "leader_y_km", "leader_z_km",
                      "rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km",
                      "rho_linear_x_km", "rho_linear_y_km", "rho_linear_z_km",
                      "separation_km", "error_km", "error_percent",
                      # beyond design.md's: the leader's velocity, and the error vector in its RTN frame
                      "leader_vx_km_s", "leader_vy_km_s", "leader_vz_km_s",
                      "error_radial_km", "error_along_km", "error_cross_km"]


def _umask():
    u = os.umask(0o022)
    os.umask(u)
    return u


#: Mode of the files we write: what open() would give (mkstemp's is 0600).
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_open(path, mode="wb", fsync=True, **kw):
    """Open a temporary file beside ``path``; on a clean exit it is flushed,
    fsynced (unless ``fsync=False``), given the umask's mode and renamed onto
    ``path``; on any error it is removed, and ``path`` is untouched. The
    rename alone makes the write atomic against a killed process; the fsync
    adds durability against a crash of the machine."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path, data, fsync=True):
    with atomic_open(path, "wb", fsync=fsync) as fh:
        fh.write(data)


def atomic_write_text(path, text):
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path, obj):
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def now_utc():
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0)


def multi_model(cases_or_rows):
    """Whether any case (or summary row) selects a model besides the paper's."""
    from vtxo_validate.models import DEFAULT
    return any((getattr(c, "model", None) if not isinstance(c, dict) else c.get(MODEL_COLUMN)) not in (None, DEFAULT)
               for c in cases_or_rows)


def summary_columns(multi, rtn=True, time=True):
    """summary.csv's columns: design.md's, the model column in a multi-model
    run, (``rtn``) the RTN error columns after them, and (``time``) the
    case's compute time last (a run of an earlier version holds neither)."""
    cols = SUMMARY_COLUMNS[:3] + [MODEL_COLUMN] + SUMMARY_COLUMNS[3:] if multi else list(SUMMARY_COLUMNS)
    return cols + (RTN_SUMMARY_COLUMNS if rtn else []) + ([TIME_COLUMN] if rtn and time else [])


def check_columns(multi):
    return CHECK_COLUMNS[:2] + [MODEL_COLUMN] + CHECK_COLUMNS[2:] if multi else list(CHECK_COLUMNS)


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
    T = len(result["t_s"])
    a = np.empty((len(TIMESERIES_COLUMNS), T))  # one contiguous row per column
    a[0] = result["t_s"]
    a[1:4] = result["leader_km"].T
    a[4:7] = result["rho_truth_km"].T
    a[7:10] = result["rho_linear_km"].T
    a[10], a[11], a[12] = result["separation_km"], result["error_km"], result["error_percent"]
    a[13:16] = result["leader_v_km_s"].T
    a[16:19] = result["error_rtn_km"].T
    return pa.Table.from_arrays([pa.array(row) for row in a], names=TIMESERIES_COLUMNS)


def sha256_hex(data):
    return hashlib.sha256(data).hexdigest()


def write_case(out_dir, result):
    """Write a case's case.json and timeseries.parquet; returns their digests
    ({path relative to out_dir: sha256}) for the manifest."""
    import pyarrow.parquet as pq
    rel = f"cases/{result['case'].case_id}"
    d = Path(out_dir) / rel
    cj = (json.dumps(result["case"].to_json(), indent=2) + "\n").encode()
    buf = io.BytesIO()
    # No dictionary or statistics pages: float curves gain nothing from them,
    # and the writes take half the time (0.9 against 1.9 ms per case).
    pq.write_table(timeseries_table(result), buf, use_dictionary=False, write_statistics=False)
    ts = buf.getvalue()
    # Renamed into place but not fsynced one by one (1 ms each): a machine
    # crash that lost them would show as a digest mismatch on reading, never
    # as a wrong number; the batch's part file, written after, is fsynced.
    atomic_write_bytes(d / "case.json", cj, fsync=False)
    atomic_write_bytes(d / "timeseries.parquet", ts, fsync=False)
    return {f"{rel}/case.json": sha256_hex(cj), f"{rel}/timeseries.parquet": sha256_hex(ts)}


def read_csv_rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))

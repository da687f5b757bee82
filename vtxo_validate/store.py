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


def manifest(cases, started, finished, settings, files=None, stream=None):
    """The manifest of a run of ``cases``. ``stream``: a streamed campaign's
    statistics (:func:`vtxo_validate.pipeline.campaign.run_campaign`), whose
    case ids and thresholds come from the written dataset (None above
    CSV_MAX_ROWS cases: the manifest then counts the cases and lists the
    dataset files, and readers take the ids and thresholds from them)."""
    import numpy
    import scipy

    from vtxo_validate._version import __version__
    commit, dirty = _git_info()
    sources = {}
    for c in cases:
        sources[c.source_file] = c.source_sha256
    return {
        "run_id": started.strftime("%Y%m%dT%H%M%SZ") + "-" + hashlib.sha256(
            "".join(sorted(sources.values())).encode()).hexdigest()[:8],
        "started_utc": started.isoformat(),
        "finished_utc": finished.isoformat(),
        "tool": "vtxo-validate",
        "tool_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "libraries": _libraries(),
        "platform": platform.platform(),
        "case_files": [{"path": p, "sha256": h} for p, h in sorted(sources.items())],
        "case_ids": [c.case_id for c in cases] if stream is None else stream["case_ids"],
        "settings": settings,
        # What the gate recomputes each verdict against, and the digest of
        # every file this manifest vouches for (readers refuse an altered run).
        "thresholds": {c.case_id: case_thresholds(c) for c in cases} if stream is None else stream["thresholds"],
        **({} if stream is None else {"layout": "stream", "case_count": stream["cases"],
                                      "summary_dataset": stream["tables"], "families": stream["families"]}),
        "files": dict(sorted((files or {}).items())),
    }


def _libraries():
    """The numerical libraries behind the numbers (the resume key hashes them too)."""
    from vtxo_validate.provenance import library_versions
    return library_versions()


def case_thresholds(c):
    """A case's resolved thresholds, as the manifest records them."""
    out = {"max_error_percent": c.max_error_percent, "final_error_percent": c.final_error_percent,
           "error_at": [[t, m] for t, m in c.error_at]}
    if getattr(c, "gate_percentile", None) is not None:  # a statistical family ([gate] percentile)
        out["percentile"] = c.gate_percentile
        out["confidence"] = c.gate_confidence
    return out


def now_utc():
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0)


def multi_model(cases_or_rows):
    """Whether any case (or summary row) selects a model besides the paper's."""
    from vtxo_validate.models import DEFAULT
    return any((getattr(c, "model", None) if not isinstance(c, dict) else c.get(MODEL_COLUMN)) not in (None, DEFAULT)
               for c in cases_or_rows)


def summary_columns(multi):
    return SUMMARY_COLUMNS[:3] + [MODEL_COLUMN] + SUMMARY_COLUMNS[3:] if multi else list(SUMMARY_COLUMNS)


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


def read_timeseries(run_dir, case_id, man=None):
    """A case's time series (DataFrame); with the run's manifest, its digest is checked."""
    import pandas as pd
    data = read_verified(run_dir, f"cases/{case_id}/timeseries.parquet", man)
    return pd.read_parquet(io.BytesIO(data))


def read_case_json(run_dir, case_id, man=None):
    return json.loads(read_verified(run_dir, f"cases/{case_id}/case.json", man))


def load_result(run_dir, case_id, man=None):
    """A case's stored time series, in the shape of an engine result dict
    (what the figures take); ``case`` carries case_id, family and orbit.
    Read with pyarrow alone (pandas costs 0.25 s of start-up)."""
    from types import SimpleNamespace

    import pyarrow.parquet as pq
    man = read_manifest(run_dir) if man is None else man
    cj = read_case_json(run_dir, case_id, man)
    tab = pq.read_table(io.BytesIO(read_verified(run_dir, f"cases/{case_id}/timeseries.parquet", man)))
    col = lambda name: tab.column(name).to_numpy()  # noqa: E731
    xyz = lambda p: np.stack([col(f"{p}_{a}_km") for a in "xyz"], axis=1)  # noqa: E731
    return {"case": SimpleNamespace(case_id=cj["case_id"], family=cj["family"], orbit=cj["orbit"]),
            "t_s": col("t_s"), "leader_km": xyz("leader"),
            "rho_truth_km": xyz("rho_truth"), "rho_linear_km": xyz("rho_linear"),
            "separation_km": col("separation_km"), "error_km": col("error_km"),
            "error_percent": col("error_percent")}


def read_csv_rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))




from vtxo_validate.errors import RunError  # noqa: E402  (the store's error, re-exported)

MANIFEST = "manifest.json"
LOCK = ".lock"
PARTS_DIR = ".campaign"
#: A streamed campaign's summary dataset (:mod:`vtxo_validate.pipeline.dataset`).
DATASET_DIRS = ("summary", "checks")


#: The manifest's own digest: the sha256 of the manifest's text without this
#: key, the last key of the file. It seals the manifest against damage (a
#: flipped bit, a truncation, a hand edit that does not reseal), as the
#: manifest's digests seal every other file; it is not a signature.
SEAL = "manifest_sha256"


def _manifest_text(man):
    return json.dumps(man, indent=2, sort_keys=False) + "\n"


def write_manifest(path, man):
    """Write a manifest (atomically) with its seal (:data:`SEAL`) as its last key."""
    body = {k: v for k, v in man.items() if k != SEAL}
    atomic_write_text(path, _manifest_text({**body, SEAL: sha256_hex(_manifest_text(body).encode())}))


def read_manifest(run_dir):
    """The manifest of a finished run, its seal checked; RunError for a
    missing, incomplete or damaged one."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunError(f"{d}: no such run directory; give the --out of a `vtxo-validate run`")
    mp = d / MANIFEST
    if not mp.is_file():
        raise RunError(f"{d}: no manifest.json, so the run did not finish (or this is not a run "
                       f"directory); finish it with `vtxo-validate run --out {d}` (it resumes)")
    try:
        raw = mp.read_bytes()
        man = json.loads(raw.decode("utf-8"))
        if not isinstance(man, dict):
            raise TypeError("not a JSON object")
        seal = man.pop(SEAL, None)
        if seal is None:
            raise KeyError(SEAL)
        if sha256_hex(_manifest_text(man).encode()) != seal or _manifest_text({**man, SEAL: seal}).encode() != raw:
            raise RunError(f"{mp}: altered since the run wrote it (its text does not match its {SEAL}); "
                           f"re-run `vtxo-validate run --out {d}` rather than edit results")
        files, thr = man["files"], man["thresholds"]
        if man["case_ids"] is None:  # a streamed run past CSV_MAX_ROWS: its ids are its dataset's
            if man.get("layout") != "stream" or thr is not None or isinstance(man.get("case_count"), bool) \
                    or not isinstance(man.get("case_count"), int) or not isinstance(files, dict):
                raise TypeError("a run without case ids must be a streamed run with a case count")
        else:
            ids = list(man["case_ids"])
            if not isinstance(files, dict) or not isinstance(thr, dict) or not all(i in thr for i in ids):
                raise TypeError("files or thresholds are not complete tables")
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError, OSError,
            RecursionError) as exc:
        if isinstance(exc, RunError):
            raise
        raise RunError(f"{mp}: corrupt manifest or one written by an older version ({exc}); "
                       f"re-run `vtxo-validate run --out {d}`") from None
    return man


def read_verified(run_dir, rel, man=None):
    """The bytes of a file the run's manifest vouches for, after checking its
    sha256; RunError when it is missing, unlisted or altered."""
    d = Path(run_dir)
    man = read_manifest(d) if man is None else man
    want = man["files"].get(rel)
    p = d / rel
    if want is None:
        raise RunError(f"{p}: not part of the run that {d / MANIFEST} describes "
                       f"(a summary-only run, or a stale file); re-run `vtxo-validate run --out {d}`")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise RunError(f"{p}: unreadable ({exc.strerror}); the run is damaged, "
                       f"re-run `vtxo-validate run --out {d}`") from None
    if sha256_hex(data) != want:
        raise RunError(f"{p}: altered since the run wrote it (its sha256 differs from the one in "
                       f"{MANIFEST}); re-run `vtxo-validate run --out {d}` rather than edit results")
    return data


def _file_sha256(path):
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def verify_files(run_dir, man=None):
    """Check that every file the manifest lists exists and has its digest:
    one hash pass over the run, 2.5 s for a 10,000-case run of 2.6 GB in the
    page cache (benchmarks/bench_verify.py; threads measured slower: 3.4 s
    with two, 4.1 with four, on files of 130 kB). RunError naming the first bad file, and how many are
    bad in all."""
    d = Path(run_dir)
    man = read_manifest(d) if man is None else man
    files = man["files"]
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        raise RunError(f"{d / MANIFEST}: its files table is not a table of digests; re-run `vtxo-validate run "
                       f"--out {d}`")

    def check(item):
        rel, want = item
        p = d / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            return rel, "lies outside the run directory"
        try:
            got = _file_sha256(p)
        except FileNotFoundError:
            return rel, "missing"
        except OSError as exc:
            return rel, f"unreadable ({exc.strerror})"
        return (rel, "altered since the run wrote it (its sha256 differs from the one in manifest.json)") \
            if got != want else None
    items = sorted(files.items())
    bad = [b for b in map(check, items) if b]
    if bad:
        rel, why = bad[0]
        more = f" ({len(bad)} of the run's {len(items)} files are bad)" if len(bad) > 1 else ""
        raise RunError(f"{d / rel}: {why}{more}; the run is damaged, re-run `vtxo-validate run --out {d}` "
                       "rather than edit results")


def _parse_csv(path, data, columns, what):
    try:
        reader = csv.DictReader(io.StringIO(data.decode("utf-8"), newline=""))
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
    """(manifest, summary rows, {case_id: [checks]}) of a finished, unaltered run.

    Every file the manifest lists is checked against its digest (a missing
    case folder or one flipped bit anywhere refuses the run), and every check row
    against the case's resolved thresholds in the manifest: the values of
    ``max_error`` and ``final_error`` must be the summary's, the thresholds
    and times the case file's, and no check may be missing or extra. Each
    check then carries ``value``, ``threshold`` and ``t`` as floats; its
    verdict is recomputed by :func:`vtxo_validate.pipeline.comparator.passes`.
    RunError on anything else.
    """
    d = Path(run_dir)
    man = read_manifest(d)
    if man["case_ids"] is None:
        raise RunError(f"{d}: a streamed run of {man['case_count']:,} cases keeps its summary as a Parquet dataset "
                       "and no time series; open it with vv.open_run (gate and report read it), or run fewer "
                       "cases for what needs their curves")
    verify_files(d, man)  # every file the manifest lists, before any verdict
    ids = list(man["case_ids"])
    summary = _parse_csv(d / "summary.csv", read_verified(d, "summary.csv", man), SUMMARY_COLUMNS, "summary")
    checks_rows = _parse_csv(d / "checks.csv", read_verified(d, "checks.csv", man), CHECK_COLUMNS, "checks")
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
    p = d / "checks.csv"
    for k, r in enumerate(checks_rows, start=2):
        r["value"] = _float(p, k, r, "value_percent")
        r["threshold"] = _float(p, k, r, "threshold_percent")
        r["t"] = _float(p, k, r, "t_s")
        checks.setdefault(r["case_id"], []).append(r)
    extra = sorted(set(checks) - set(ids))
    if extra:
        raise RunError(f"{p}: checks for case(s) not in the run ({', '.join(extra[:3])}); "
                       f"re-run `vtxo-validate run --out {d}`")
    ps = d / "summary.csv"
    for k, r in enumerate(summary, start=2):
        cid = r["case_id"]
        thr = man["thresholds"][cid]
        if not isinstance(thr.get("max_error_percent"), (int, float)) or \
                not math.isfinite(thr["max_error_percent"]) or thr["max_error_percent"] <= 0:
            raise RunError(f"{d / MANIFEST}: case {cid} has no positive max_error_percent threshold; "
                           "set gate.max_error_percent in its case file and re-run")
        want = [("max_error", None, thr["max_error_percent"], _float(ps, k, r, "max_error_percent"))]
        if thr.get("final_error_percent") is not None:
            want.append(("final_error", None, thr["final_error_percent"], _float(ps, k, r, "final_error_percent")))
        want += [("error_at", float(t), float(m), None) for t, m in thr.get("error_at", [])]
        have = checks.get(cid, [])
        same = len(have) == len(want) and all(
            h["check"] == name and h["threshold"] == m and (t is None or h["t"] == t)
            and (v is None or h["value"] == v or (math.isnan(v) and math.isnan(h["value"])))
            for h, (name, t, m, v) in zip(have, want))
        if not same:
            raise RunError(f"{p}: the checks of case {cid} do not match its thresholds and summary "
                           f"({len(have)} rows for {len(want)} checks); re-run `vtxo-validate run --out {d}`")
    return man, summary, checks


#: Names a run directory may hold besides its own files: ``baseline`` (the
#: committed baselines) and ``analysis`` (the default output of ``analyze``)
#: sit beside the default ``--out results``; a run never touches them.
_RUN_NAMES = {MANIFEST, LOCK, PARTS_DIR, "summary.csv", "checks.csv", "cases", "figures", "report.html",
              "baseline", "analysis", *DATASET_DIRS}


def prepare_out(out, flag="--out"):
    """Check and create a run directory; RunError naming ``flag`` otherwise.

    Refused: a path that is a file, one that cannot be created or written,
    and a non-empty directory that is not a vtxo-validate run (a run deletes
    its stale files, so it must not be pointed at a user's folder).
    """
    out = check_output_dir(out, flag, own_run=True)
    is_run = (out / MANIFEST).is_file() or (out / PARTS_DIR).is_dir()
    foreign = sorted(p.name for p in out.iterdir() if p.name not in _RUN_NAMES and not _is_tmp(p))
    if foreign and not is_run:
        raise RunError(f"{flag} {out}: not empty and not a vtxo-validate run directory (holds "
                       f"{', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); "
                       "give a new or empty directory")
    if is_run:
        theirs = foreign_files(out)
        if theirs:
            raise RunError(f"{flag} {out}: holds {len(theirs)} file(s) the harness did not write "
                           f"({', '.join(str(p) for p in theirs[:3])}{', ...' if len(theirs) > 3 else ''}), "
                           "which the run would replace or delete; move them out of the run directory, or "
                           "give another --out")
    return out


def _is_tmp(p):
    """A temporary name of :func:`atomic_open` (or of the output probe)."""
    return p.name.startswith(".") and p.name.endswith(".tmp")


def _harness_figures(out):
    """The figures a finished run's manifest lists, or None where there is
    no readable manifest (an interrupted run: its figures/ is its own)."""
    try:
        return {Path(f).name for f in read_manifest(out)["files"] if f.startswith("figures/")}
    except RunError:
        return None


def foreign_files(out):
    """Paths (relative to ``out``) inside a run directory that the harness
    did not write there: anything at the top but its names
    (:data:`_RUN_NAMES`), anything in a case folder but case.json and
    timeseries.parquet, anything in figures/ but the run's PNGs, anything in
    .campaign/ but its parts. A run replaces or deletes only what it wrote,
    so it refuses to start over any of these."""
    out = Path(out)
    bad = [Path(p.name) for p in out.iterdir() if p.name not in _RUN_NAMES and not _is_tmp(p)]
    for name, want_dir in (("cases", True), ("figures", True), (PARTS_DIR, True), *((d, True) for d in DATASET_DIRS),
                           ("summary.csv", False),
                           ("checks.csv", False), ("report.html", False), (MANIFEST, False), (LOCK, False)):
        p = out / name
        if (p.exists() or p.is_symlink()) and (p.is_symlink() or p.is_dir() != want_dir):
            bad.append(Path(name))
    cdir = out / "cases"
    if cdir.is_dir() and not cdir.is_symlink():
        for c in cdir.iterdir():
            if c.is_symlink() or not c.is_dir():
                bad.append(c.relative_to(out))
                continue
            bad += [f.relative_to(out) for f in c.iterdir()
                    if not (f.name in ("case.json", "timeseries.parquet") and f.is_file() and not f.is_symlink())
                    and not _is_tmp(f)]
    fdir = out / "figures"
    if fdir.is_dir() and not fdir.is_symlink():
        mine = _harness_figures(out)
        bad += [f.relative_to(out) for f in fdir.iterdir()
                if not _is_tmp(f) and (f.suffix != ".png" or not f.is_file() or f.is_symlink()
                                       or (mine is not None and f.name not in mine))]
    pdir = out / PARTS_DIR
    if pdir.is_dir() and not pdir.is_symlink():
        bad += [f.relative_to(out) for f in pdir.iterdir()
                if not _is_tmp(f) and not (f.name.startswith("batch-") and f.suffix == ".json" and f.is_file())]
    for name in DATASET_DIRS:
        ddir = out / name
        if ddir.is_dir() and not ddir.is_symlink():
            bad += [f.relative_to(out) for f in ddir.iterdir()
                    if not _is_tmp(f) and not (f.name.startswith("batch-") and f.suffix == ".parquet"
                                               and f.is_file() and not f.is_symlink())]
    return sorted(bad)


def clear_temporaries(out):
    """Remove what a killed run left under temporary names (never renamed
    into place, so nothing reads them), in the run's own folders only."""
    out = Path(out)
    dirs = [out, out / "figures", out / PARTS_DIR, *(out / d for d in DATASET_DIRS)]
    if (out / "cases").is_dir():
        dirs += [p for p in (out / "cases").iterdir() if p.is_dir() and not p.is_symlink()]
    for d in dirs:
        if d.is_dir() and not d.is_symlink():
            for p in d.iterdir():
                if _is_tmp(p) and p.is_file():
                    p.unlink(missing_ok=True)


@contextlib.contextmanager
def run_lock(out):
    """Hold ``<out>/.lock`` (an advisory flock, released by the kernel when the
    process dies) for the duration of a run; a second run on the same
    directory gets RunError naming the holder."""
    import fcntl
    out = Path(out)
    path = out / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 300, 0).decode("utf-8", "replace").strip() or "another process"
            raise RunError(f"--out {out}: another run is writing this directory ({holder}); wait for it "
                           "to finish, or give another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {platform.node()}, since {now_utc().isoformat()}".encode(), 0)
        yield
    finally:
        os.close(fd)


def remove_stale(out, case_ids, figures, keep_parts, keep_csv=True):
    """After a run: delete what an earlier run left that this one did not
    write (case folders of other cases, or all of them for a summary-only run;
    figures; a report; campaign parts of other batches and their summary
    dataset files; summary.csv and checks.csv unless ``keep_csv``). Only names the
    harness writes are touched: a folder that holds anything else (put
    there while the run ran; :func:`prepare_out` refuses it before) is left
    in place, and said so on stderr."""
    out = Path(out)
    keep = set(case_ids)
    cdir = out / "cases"
    if cdir.is_dir():
        for p in cdir.iterdir():
            if p.is_dir() and not p.is_symlink() and p.name not in keep:
                for name in ("case.json", "timeseries.parquet"):
                    (p / name).unlink(missing_ok=True)
                try:
                    p.rmdir()
                except OSError:
                    print(f"vtxo-validate: left {p} in place: it holds files the harness did not write",
                          file=sys.stderr)
        if not any(cdir.iterdir()):
            cdir.rmdir()
    fdir = out / "figures"
    if fdir.is_dir():
        keep_f = {Path(f).name for f in figures}
        for p in fdir.glob("*.png"):
            if p.name not in keep_f:
                p.unlink()
        if not any(fdir.iterdir()):
            fdir.rmdir()
    (out / "report.html").unlink(missing_ok=True)
    pdir = out / PARTS_DIR
    if pdir.is_dir():
        for p in pdir.glob("batch-*.json"):
            if p.name not in keep_parts:
                p.unlink()
    stems = {Path(n).stem for n in keep_parts}
    for name in DATASET_DIRS:
        ddir = out / name
        if ddir.is_dir() and not ddir.is_symlink():
            for p in ddir.glob("batch-*.parquet"):
                if p.stem not in stems:
                    p.unlink()
            if not any(ddir.iterdir()):
                ddir.rmdir()
    if not keep_csv:
        for name in ("summary.csv", "checks.csv"):
            (out / name).unlink(missing_ok=True)


def run_root(path):
    """The run directory at or above ``path`` (symbolic links resolved): the
    nearest folder holding a manifest.json or a campaign's .campaign folder;
    None outside every run."""
    p = Path(os.path.realpath(path))
    for q in (p, *p.parents):
        try:
            if (q / PARTS_DIR).is_dir() or _is_our_manifest(q / MANIFEST):
                return q
        except OSError:  # an unreadable folder on the way up holds no run we could vouch for
            continue
    return None


def _is_our_manifest(p):
    """Whether ``p`` is a manifest.json this harness wrote (a web project's
    manifest.json in a parent folder makes no run of it)."""
    if not p.is_file():
        return False
    with open(p, "rb") as fh:
        return b'"tool": "vtxo-validate"' in fh.read(4096)


def guard_output(path, flag, owns=(), run_dir=None):
    """Refuse, before any work, an output path inside a run directory.

    A run directory's files are the evidence its manifest vouches for; no
    command writes over them, nor puts anything else inside the run, except
    what it owns there: ``owns`` lists those first path components (the
    report's ``report.html``, ``analyze``'s ``analysis`` folder, the
    baselines' ``baseline`` folder). With ``run_dir``, an owned name counts
    only inside that run (a report owns its own run's page, not another's).
    Raises RunError naming ``flag`` and the run."""
    p = Path(os.path.realpath(path))
    root = run_root(p)
    if root is None:
        return
    rel = p.relative_to(root)
    mine = run_dir is None or Path(os.path.realpath(run_dir)) == root
    if rel.parts and rel.parts[0] in owns and mine:
        return
    what = "is a run directory" if not rel.parts else f"is inside the run directory {root} (at {rel})"
    raise RunError(f"{flag} {path}: {what}, whose files are evidence that its manifest vouches for; "
                   "write the output outside the run" + (f" (or to {root / owns[0]})" if owns and mine else ""))


def guard_case_files(path, flag, man):
    """Refuse an output path that is one of the case files a run's manifest
    records by digest (the inputs the run vouches for)."""
    p = os.path.realpath(path)
    for cf in man.get("case_files", []):
        if isinstance(cf, dict) and isinstance(cf.get("path"), str) and os.path.realpath(cf["path"]) == p:
            raise RunError(f"{flag} {path}: is the case file {cf['path']} that the run's manifest vouches for; "
                           "write the output elsewhere")


def check_output_dir(path, flag, owns=(), run_dir=None, own_run=False, guard=True):
    """Refuse, before any work, an output directory that is a file, cannot
    be created and written, or lies inside a run directory (see
    :func:`guard_output`); returns it as a Path. ``own_run``: the path is a
    run directory the caller is about to write (``run --out``), so only a
    run around it is refused."""
    p = Path(path)
    if own_run:
        outer = run_root(Path(os.path.realpath(p)).parent)
        if outer is not None:
            raise RunError(f"{flag} {p}: is inside the run directory {outer}, whose files are evidence that its "
                           "manifest vouches for; give a directory outside every run")
    elif guard:
        guard_output(p, flag, owns, run_dir)
    if p.exists() and not p.is_dir():
        raise RunError(f"{flag} {p}: is a file, not a directory; give a directory (it is created if missing)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", suffix=".tmp", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise RunError(f"{flag} {p}: cannot write there ({exc.strerror}); give a directory you can write") from None
    return p


def check_output_file(path, flag, owns=(), run_dir=None):
    """Refuse, before any work, an output file path that is a directory, whose
    folder cannot be written, or that lies inside a run directory (see
    :func:`guard_output`); returns it as a Path."""
    p = Path(path)
    guard_output(p, flag, owns, run_dir)
    if p.is_dir():
        raise RunError(f"{flag} {p}: is a directory; give a file name, e.g. {p / 'out'}")
    parent = p.parent if str(p.parent) else Path(".")
    check_output_dir(parent, f"{flag} {p}: its folder", guard=False)
    return p

"""Reading a finished run: every file checked against the manifest's
digest, every check against the case's resolved thresholds."""

import csv
import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np

from vtxo_validate.errors import RunError
from vtxo_validate.store.files import CHECK_COLUMNS, SUMMARY_COLUMNS, sha256_hex
from vtxo_validate.store.manifest import MANIFEST, read_manifest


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
        if not missing and len(got) == len(ids):   # the same cases, permuted: the summary's own rows moved
            k = next(i for i, (a, b) in enumerate(zip(got, ids)) if a != b)
            raise RunError(f"{d / 'summary.csv'}: its rows are out of the run's order (line {k + 2} holds {got[k]}, "
                           f"the run's case {k + 1} is {ids[k]}); re-run `vtxo-validate run --out {d}`")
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
        which = "a case" if len(extra) == 1 else "cases"
        raise RunError(f"{p}: checks for {which} not in the run ({', '.join(extra[:3])}); "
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


def read_timeseries(run_dir, case_id, man=None):
    """A case's time series (DataFrame); with the run's manifest, its digest is checked."""
    import pandas as pd
    data = read_verified(run_dir, f"cases/{case_id}/timeseries.parquet", man)
    return pd.read_parquet(io.BytesIO(data))


def read_case_json(run_dir, case_id, man=None):
    return json.loads(read_verified(run_dir, f"cases/{case_id}/case.json", man))


def load_result(run_dir, case_id, man=None):
    """A case's stored time series, in the shape of an engine result dict
    (what the figures take); ``case`` carries its id, family, orbit, model,
    base id, period and max-error threshold with its kind.
    Read with pyarrow alone (pandas costs 0.25 s of start-up)."""
    from types import SimpleNamespace

    import pyarrow.parquet as pq
    man = read_manifest(run_dir) if man is None else man
    cj = read_case_json(run_dir, case_id, man)
    tab = pq.read_table(io.BytesIO(read_verified(run_dir, f"cases/{case_id}/timeseries.parquet", man)))
    col = lambda name: tab.column(name).to_numpy()  # noqa: E731
    xyz = lambda p: np.stack([col(f"{p}_{a}_km") for a in "xyz"], axis=1)  # noqa: E731
    model = (cj.get("model") or {}).get("name", "calhoun-shah")
    thr = cj.get("thresholds") or {}
    case = SimpleNamespace(case_id=cj["case_id"], family=cj["family"], orbit=cj["orbit"], model=model,
                           base_case_id=cj["case_id"].split("@", 1)[0], period_s=float(cj["period_s"]),
                           max_error_percent=float(thr.get("max_error_percent", float("nan"))),
                           gate_kind=thr.get("kind", "requirement"))
    vel = [f"leader_v{a}_km_s" for a in "xyz"]
    return {"case": case, "t_s": col("t_s"), "leader_km": xyz("leader"),
            "leader_v_km_s": np.stack([col(v) for v in vel], axis=1) if all(v in tab.column_names for v in vel)
            else None,
            "rho_truth_km": xyz("rho_truth"), "rho_linear_km": xyz("rho_linear"),
            "separation_km": col("separation_km"), "error_km": col("error_km"),
            "error_percent": col("error_percent")}

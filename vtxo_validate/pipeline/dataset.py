"""The summary of a streamed campaign: a Parquet dataset, one file per batch.

A campaign that holds dispersed families (:mod:`vtxo_validate.cases.draws`)
streams: its cases are built on the workers, and each batch's summary rows
and threshold checks are written as soon as the batch finishes::

    <out>/summary/batch-<index>-<key>.parquet   summary.csv's columns (model always), plus the
                                                case's resolved thresholds: final_threshold_percent,
                                                percentile, confidence, n_checks, mc_index
    <out>/checks/batch-<index>-<key>.parquet    checks.csv's columns (model always)

Nothing is held in the client but the batch in hand; the family statistics
are computed from these columns, read one file at a time (:func:`load`). ``summary.csv`` and
``checks.csv`` are written beside them for a run of at most
:data:`CSV_MAX_ROWS` cases, with the classic manifest (case ids and
thresholds), so every reader of an ordinary run reads such a run too.
"""

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vtxo_validate.store import (
    CHECK_COLUMNS,
    DATASET_DIRS,
    MODEL_COLUMN,
    RTN_SUMMARY_COLUMNS,
    SUMMARY_COLUMNS,
    atomic_write_bytes,
    sha256_hex,
)

#: Largest streamed run that also gets summary.csv, checks.csv and a manifest
#: listing its case ids (about 3 MB of CSV); above it the dataset alone.
CSV_MAX_ROWS = 10_000

SUMMARY_DIR, CHECKS_DIR, COVARIANCE_DIR = DATASET_DIRS
#: The dataset's summary columns: summary.csv's (model always), then the
#: thresholds the worker resolved for the case (what the gate re-checks).
DATASET_SUMMARY = SUMMARY_COLUMNS[:3] + [MODEL_COLUMN] + SUMMARY_COLUMNS[3:] + [
    "final_threshold_percent", "percentile", "confidence", "n_checks", "mc_index", "kind"] + RTN_SUMMARY_COLUMNS \
    + ["compute_s"]
DATASET_CHECKS = CHECK_COLUMNS[:2] + [MODEL_COLUMN] + CHECK_COLUMNS[2:]
_STRINGS = {"case_id", "family", "orbit", MODEL_COLUMN, "check", "kind"}
_BOOLS = {"passed"}
_INTS = {"n_checks", "mc_index"}


def summary_record(case, row, checks):
    """A case's dataset summary row: its summary row, its resolved
    thresholds and how many checks it has."""
    row = dict(row)
    row.update(final_threshold_percent=case.final_error_percent, percentile=case.gate_percentile,
               confidence=case.gate_confidence, n_checks=len(checks), mc_index=case.mc[0] if case.mc else -1,
               kind=case.gate_kind)
    return row


def _table(rows, names):
    import pyarrow as pa
    arrays = []
    for n in names:
        vals = [r[n] for r in rows]
        if n in _STRINGS:
            arrays.append(pa.array(vals, type=pa.string()))
        elif n in _BOOLS:
            arrays.append(pa.array([bool(v) for v in vals], type=pa.bool_()))
        elif n in _INTS:
            arrays.append(pa.array(vals, type=pa.int64()))
        else:  # floats; None (no final-error threshold, no percentile) stays null
            arrays.append(pa.array([None if v is None else float(v) for v in vals], type=pa.float64()))
    return pa.Table.from_arrays(arrays, names=names)


def _bytes(table):
    import pyarrow.parquet as pq
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd", write_statistics=False)
    return buf.getvalue()


def write_batch(out, name, summary_rows, check_rows):
    """Write one batch's two Parquet files atomically; their digests
    ({path relative to out: sha256})."""
    files = {}
    for sub, rows, names in ((SUMMARY_DIR, summary_rows, DATASET_SUMMARY), (CHECKS_DIR, check_rows, DATASET_CHECKS)):
        data = _bytes(_table(rows, names))
        rel = f"{sub}/{name}.parquet"
        atomic_write_bytes(Path(out) / rel, data, fsync=False)
        files[rel] = sha256_hex(data)
    return files


def write_moments(out, name, moments):
    """Write one batch's covariance moments ({group: (K, C) array}, see
    :mod:`vtxo_validate.pipeline.covariance`) atomically as one Parquet
    file; its digest ({path relative to out: sha256})."""
    import pyarrow as pa

    from vtxo_validate.pipeline.covariance import MOMENT_COLUMNS
    groups = sorted(moments)
    cols = {"group": pa.array([g for g in groups for _ in range(len(moments[g]))], type=pa.string()),
            "row": pa.array(np.concatenate([np.arange(len(moments[g])) for g in groups]).astype(np.int64))}
    stacked = np.concatenate([moments[g] for g in groups], axis=0)
    for j, c in enumerate(MOMENT_COLUMNS):
        cols[c] = pa.array(stacked[:, j], type=pa.float64())
    data = _bytes(pa.table(cols))
    rel = f"{COVARIANCE_DIR}/{name}.parquet"
    atomic_write_bytes(Path(out) / rel, data, fsync=False)
    return {rel: sha256_hex(data)}


def read_moments(out, rel):
    """{group: (K, C) array} of one batch's covariance file."""
    import pyarrow.parquet as pq

    from vtxo_validate.pipeline.covariance import MOMENT_COLUMNS
    t = pq.read_table(Path(out) / rel)
    g = np.asarray(t.column("group").to_pylist())
    vals = np.stack([t.column(c).to_numpy() for c in MOMENT_COLUMNS], axis=1)
    return {name: vals[g == name] for name in dict.fromkeys(g.tolist())}


def read_rows(out, rel):
    """The rows of one dataset file, as dicts (floats bit-identical)."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out) / rel).to_pylist()


class Labels:
    """A string column of few distinct values (family, model, check name):
    ``codes`` (numpy int32 per row) into ``values`` (the distinct strings)."""

    def __init__(self, arr=None, codes=None, values=None):
        if arr is not None:
            import pyarrow.compute as pc
            enc = pc.dictionary_encode(arr)
            codes, values = enc.indices.to_numpy(zero_copy_only=False).astype(np.int32), enc.dictionary.to_pylist()
        self.codes, self.values = codes, values

    def __eq__(self, value):
        """Rows equal to ``value`` (a boolean array)."""
        return self.codes == (self.values.index(value) if value in self.values else -1)

    __hash__ = None

    def __getitem__(self, rows):
        return np.asarray(self.values, dtype=object)[self.codes[rows]]


class _LabelCodes:
    """Codes of one string column across files into ``codes`` (preallocated
    int32, one a case), one table of values."""

    def __init__(self, n):
        self.index, self.codes = {}, np.empty(n, dtype=np.int32)

    def add(self, arr, at):
        import pyarrow.compute as pc
        enc = pc.dictionary_encode(arr)
        local = np.array([self.index.setdefault(v, len(self.index)) for v in enc.dictionary.to_pylist()],
                         dtype=np.int32)
        if len(arr):
            self.codes[at:at + len(arr)] = local[enc.indices.to_numpy(zero_copy_only=False)]

    def labels(self):
        return Labels(codes=self.codes, values=list(self.index))


#: Columns added after the dataset's first version, and the value an earlier
#: dataset's rows stand for.
DEFAULTS = {"kind": "requirement", "compute_s": float("nan")}


def _tables(out, pairs, names):
    """(summary table, checks table) of each (summary rel, checks rel) in
    ``pairs``, in order, the columns ``names`` = (summary's, checks'), a
    few files at a time on threads: one ParquetFile a file (its schema and
    columns in one open; 10^4 files of 100 rows read 4x faster than by
    read_schema + read_table one by one, benchmarks/bench_report.py), and
    no more than a chunk's tables wait in memory."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    import pyarrow as pa
    import pyarrow.parquet as pq

    def one(rel, want):
        with pq.ParquetFile(Path(out) / rel) as f:
            have = f.schema_arrow.names
            t = f.read(columns=[n for n in want if n in have], use_threads=False)
        for n in want:
            if n not in have and n in DEFAULTS:  # a column a dataset of an earlier version does not hold
                kind = pa.float64() if isinstance(DEFAULTS[n], float) else pa.string()
                t = t.append_column(n, pa.array([DEFAULTS[n]] * t.num_rows, type=kind))
        return t

    def read(pair):
        return one(pair[0], names[0]), one(pair[1], names[1])
    with ThreadPoolExecutor(max(1, min(4, os.cpu_count() or 1))) as pool:
        for i in range(0, len(pairs), 64):
            yield from zip(pairs[i:i + 64], pool.map(read, pairs[i:i + 64]))


_SUMMARY_READ = ("case_id", "family", MODEL_COLUMN, "max_error_percent", "final_error_percent", "threshold_percent",
                 "final_threshold_percent", "percentile", "confidence", "n_checks", "kind", "compute_s")
#: The summary's number columns read from each file, and those kept past it.
_NUMBERS = ("max_error_percent", "final_error_percent", "threshold_percent", "final_threshold_percent", "percentile",
            "confidence", "n_checks", "compute_s")
_KEPT = ("max_error_percent", "threshold_percent", "percentile", "confidence", "compute_s")
_CHECKS_READ = ("case_id", "check", "t_s", "value_percent", "threshold_percent")


def _types(table, numbers, strings, rel, bad):
    """A file's columns of the types the reader takes: ``numbers`` integer
    or floating, ``strings`` text. A file altered and resealed with another
    type is named with its column (it ended in a numpy TypeError, exit 3)."""
    import pyarrow as pa
    for name in numbers + strings:
        if name not in table.column_names:
            continue
        t = table.schema.field(name).type
        want = (pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_null(t)) if name in numbers \
            else (pa.types.is_string(t) or pa.types.is_large_string(t) or pa.types.is_dictionary(t))
        if not want:
            bad(f"column {name!r} holds {t}, not {'numbers' if name in numbers else 'text'}", rel)


def _draw_order(ids):
    """Whether a file's case ids come in run order: their draw indices
    (``-mc<i>``) never decrease. None where the ids carry none."""
    import re
    idx = [int(m.group(1)) for m in (re.search(r"-mc([0-9]+)(?:@|$)", i) for i in ids) if m]
    if len(idx) != len(ids) or not idx:
        return None
    return all(a <= b for a, b in zip(idx, idx[1:]))


def _misordered(summary_ids, check_ids, rel, crel):
    """(what, which file) when a batch's check rows do not follow its
    summary's cases: the file whose rows left run order is blamed (its draw
    indices decrease), the summary's own permuted rows included."""
    only_s, only_c = set(summary_ids) - set(check_ids), set(check_ids) - set(summary_ids)
    s_ok, c_ok = _draw_order(summary_ids), _draw_order(list(dict.fromkeys(check_ids)))
    # The file left in run order (or holding no case the other lacks) is the one the run wrote.
    summary = ("the summary's rows are altered (out of run order, or a case its checks do not hold), so no check "
               "row is its case's", rel)
    checks = "a check row is not its case's (the checks are out of order)", crel
    if s_ok is False and c_ok is not False:
        return summary
    if c_ok is False and s_ok is not False:
        return checks
    if only_s and not only_c:
        return summary
    if only_c and not only_s:
        return checks
    return ("the summary's rows and the check rows disagree on the cases (one of the two files was altered)",
            f"{rel} and {crel}")


def _same(a, b):
    """Elementwise equality, a NaN equal to a NaN."""
    return (a == b) | (np.isnan(a) & np.isnan(b))


def load(run_dir, man):
    """The verified columns of a streamed run's summary dataset (the run's
    files already checked against the manifest's digests), accumulated one
    file at a time: ``summary`` ({column: array}: the case ids as one Arrow
    string array, family, model and kind as :class:`Labels`, the max error,
    threshold, percentile and confidence as numpy arrays), ``ok`` (per case:
    every check passes, by :func:`vtxo_validate.pipeline.comparator.passes_array`)
    and ``plain`` (the check rows of the cases judged one by one, whose
    percentile is unset, with ``owner``, their case's row). A statistical
    family's check rows are judged in their file and not kept: a 10^6-case
    run holds 66 bytes a case here (ids 21 in Arrow, four numbers 32, three
    label codes 12, the pass flag 1), none of its 2 x 10^6 check rows.

    Each check row must belong to its case, in order (``n_checks`` per
    case), its ``max_error`` and ``final_error`` values must be the
    summary's, and its thresholds the case's resolved thresholds; RunError
    naming the file and the first row that is not."""
    import pyarrow as pa
    import pyarrow.compute as pc

    from vtxo_validate.errors import RunError
    from vtxo_validate.pipeline.comparator import passes_array
    d = Path(run_dir)
    rels = man.get("summary_dataset")
    if not isinstance(rels, list) or not all(isinstance(r, str) and r.startswith(f"{SUMMARY_DIR}/") for r in rels) \
            or not rels:
        raise RunError(f"{d / 'manifest.json'}: lists no summary dataset; re-run `vtxo-validate run --out {d}`")
    pairs = [(r, CHECKS_DIR + r[len(SUMMARY_DIR):]) for r in rels]
    for pair in pairs:
        for rel in pair:
            if rel not in man["files"]:
                raise RunError(f"{d / rel}: not vouched for by the manifest; re-run `vtxo-validate run --out {d}`")

    def bad(what, where=SUMMARY_DIR):
        raise RunError(f"{d / where}: {what}; re-run `vtxo-validate run --out {d}`")
    total = man.get("case_count")
    if not isinstance(total, int) or isinstance(total, bool) or total < 0:
        bad(f"the manifest's case_count is {total!r}, not a count of cases")
    if total == 0:
        bad("the run holds zero cases; a gate over zero cases never passes")
    # Preallocated to the manifest's count (a list of 10^4 files' small
    # arrays, and their concatenation, held 100 MB more at 10^6 cases).
    ids, chunk = [], []
    nums = {k: np.empty(total) for k in _KEPT}
    ok = np.empty(total, dtype=bool)
    labels = {k: _LabelCodes(total) for k in ("family", MODEL_COLUMN, "kind")}
    plain = {k: [] for k in ("owner", "case_id", "check", "t_s", "value_percent", "threshold_percent")}
    n = 0
    try:
        for (rel, crel), (ts, tc) in _tables(d, pairs, (_SUMMARY_READ, _CHECKS_READ)):
            _types(ts, _NUMBERS, ("case_id",), rel, bad)
            _types(tc, ("t_s", "value_percent", "threshold_percent"), ("case_id", "check"), crel, bad)
            s = {k: ts.column(k).combine_chunks() for k in _SUMMARY_READ}
            c = {k: tc.column(k).combine_chunks() for k in _CHECKS_READ}
            f = {k: s[k].to_numpy(zero_copy_only=False) for k in _NUMBERS}
            cv, ct = (c[k].to_numpy(zero_copy_only=False) for k in ("value_percent", "threshold_percent"))
            name = c["check"].to_numpy(zero_copy_only=False)
            m = ts.num_rows
            k = f["n_checks"].astype(np.int64)
            if np.any(k < 1) or int(k.sum()) != tc.num_rows:
                bad(f"{tc.num_rows} check rows for the {int(k.sum())} checks of the cases of {rel}", crel)
            if not pc.all(pc.equal(s["case_id"].take(pa.array(np.repeat(np.arange(m), k))), c["case_id"])).as_py():
                bad(*_misordered(s["case_id"].to_pylist(), c["case_id"].to_pylist(), rel, crel))
            first = np.concatenate([[0], np.cumsum(k)[:-1]]).astype(np.int64)
            if m and not (np.all(name[first] == "max_error") and np.all(_same(cv[first], f["max_error_percent"]))
                          and np.all(ct[first] == f["threshold_percent"])):
                bad("a max_error check does not match its case's summary and threshold", crel)
            fin = np.isfinite(f["final_threshold_percent"])
            if np.any(fin):
                j = first[fin] + 1
                if np.any(j >= tc.num_rows) or not (np.all(name[j] == "final_error") and np.all(
                        _same(cv[j], f["final_error_percent"][fin]))
                        and np.all(ct[j] == f["final_threshold_percent"][fin])):
                    bad("a final_error check does not match its case's summary and threshold", crel)
            if not np.all(np.isfinite(f["threshold_percent"]) & (f["threshold_percent"] > 0)):
                bad("a case has no positive max_error_percent threshold", rel)
            if n + m > total:
                bad(f"more cases than the manifest's {total}", rel)
            if m:
                ok[n:n + m] = np.logical_and.reduceat(passes_array(cv, ct), first)
            one = ~np.isfinite(f["percentile"])
            if one.any():      # the check rows of the cases judged one by one
                rows = np.flatnonzero(np.repeat(one, k))
                plain["owner"].append(n + np.repeat(np.arange(m), k)[rows])
                plain["case_id"] += c["case_id"].take(pa.array(rows)).to_pylist()
                plain["check"] += name[rows].tolist()
                for key, col in (("t_s", c["t_s"].to_numpy(zero_copy_only=False)), ("value_percent", cv),
                                 ("threshold_percent", ct)):
                    plain[key].append(col[rows])
            chunk.append(s["case_id"])
            if len(chunk) == 64:  # ids gathered 64 files at a time: no 10^4 small arrays left about
                ids.append(pa.concat_arrays(chunk))
                chunk = []
            for key in _KEPT:
                nums[key][n:n + m] = f[key]
            for key, lab in labels.items():
                lab.add(s[key], n)
            n += m
    except RunError:
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise RunError(f"{d}: its summary dataset is unreadable ({exc}); re-run `vtxo-validate run --out {d}`") \
            from None
    if n == 0:
        bad("the run holds zero cases; a gate over zero cases never passes")
    if n != man.get("case_count"):
        bad(f"{n} cases for the manifest's {man.get('case_count')}")
    summary = {"case_id": pa.concat_arrays(ids + chunk)}
    del ids, chunk
    # Two equal ids sort side by side: the sort's indices (8 bytes a case),
    # neighbours compared a slice at a time, where a hash set of 10^6
    # strings took 135 MB (measured).
    order = pc.sort_indices(summary["case_id"]).to_numpy()
    for a in range(0, n - 1, 65_536):
        run_ = summary["case_id"].take(pa.array(order[a:a + 65_537]))
        if pc.any(pc.equal(run_.slice(1), run_.slice(0, len(run_) - 1))).as_py():
            bad("a case id appears twice")
    del order
    summary.update(nums)
    summary.update({key: lab.labels() for key, lab in labels.items()})
    for key in ("owner", "t_s", "value_percent", "threshold_percent"):
        plain[key] = np.concatenate(plain[key]) if plain[key] else np.zeros(0, dtype=np.int64 if key == "owner"
                                                                                else float)
    return {"summary": summary, "ok": ok, "plain": plain, "rels": rels}


class Ids(Sequence):
    """A run's case ids as a sequence over their Arrow column: 10^6 ids
    cost about 20 MB there, against 100 MB as Python strings."""

    def __init__(self, arr):
        self._arr = arr

    def __len__(self):
        return len(self._arr)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return self._arr[i].to_pylist()
        return self._arr[i].as_py()

    def __iter__(self):
        for chunk in range(0, len(self._arr), 65_536):
            yield from self._arr[chunk:chunk + 65_536].to_pylist()

    def __eq__(self, other):
        """Equal to any sequence of the same ids in the same order."""
        if isinstance(other, Ids):
            return self._arr.equals(other._arr)
        try:
            return len(other) == len(self) and all(a == b for a, b in zip(self, other))
        except TypeError:
            return NotImplemented

    __hash__ = None


def one_group(s):
    """Whether every row is of one family, one model, one percentile and
    one confidence (their codes and values all the first row's)."""
    c0 = s["confidence"][0]
    same_conf = np.all(np.isnan(s["confidence"])) if np.isnan(c0) else np.all(s["confidence"] == c0)
    return bool(np.all(s["family"].codes == s["family"].codes[0]) and np.all(s["model"].codes == s["model"].codes[0])
                and np.all(s["percentile"] == s["percentile"][0]) and same_conf)


class Rows(Sequence):
    """The ids of rows ``rows`` of an Arrow id column, read one at a time
    (a statistical family names its few worst cases: no copy of its ids)."""

    def __init__(self, arr, rows):
        self._arr, self._rows = arr, rows

    def __len__(self):
        return len(self._rows)

    def __getitem__(self, i):
        return self._arr[int(self._rows[i])].as_py()

"""A finished run read back and judged: :class:`Run` (its summary, checks,
time series), :class:`DatasetRun` (a streamed run past CSV_MAX_ROWS, read
by columns), :func:`open_run`, and the :class:`Verdict` of its
:class:`Check` s and statistical families. The API (:mod:`vtxo_validate.api`)
re-exports them; every verdict of the harness is computed here."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from vtxo_validate.errors import InputError, RunError
from vtxo_validate.pipeline.dataset import Ids, Rows, one_group


@dataclasses.dataclass(frozen=True)
class Check:
    """One threshold check of one case, its verdict recomputed."""

    case_id: str
    family: str
    check: str            # max_error | final_error | error_at
    t_s: float
    value_percent: float
    threshold_percent: float
    passed: bool
    statistical: bool = False  # the case is judged on its family's statistics, not on this check
    kind: str = "requirement"  # "regression": a ceiling that catches change, no claim of validity

    @property
    def ceiling(self):
        """Whether the threshold is a regression ceiling ([gate] kind)."""
        return self.kind == "regression"

    @property
    def margin_percent(self):
        return self.threshold_percent - self.value_percent

    @property
    def description(self):
        from vtxo_validate.pipeline.comparator import describe_check
        return describe_check(self.check, self.t_s, self.value_percent, self.threshold_percent)


@dataclasses.dataclass(frozen=True)
class Tally:
    """How one kind of unit of a run (its cases judged one by one, its
    statistical families, its covariance groups) fared: ``passed`` met a
    requirement, ``held`` stayed within a regression ceiling (which claims
    no validity), ``failed`` did neither."""

    unit: str          # "case", "statistical family", "covariance group"
    units: str         # its plural
    total: int
    passed: int
    held: int
    failed: int
    word: str = "pass"  # what a unit that met its requirement did: "pass", "consistent"
    detail: str = ""    # what it rests on: "(35 of 40 of their cases)" for statistical families

    @property
    def text(self):
        """"3 of 5 cases pass, 1 within a regression ceiling (no claim of
        validity), 1 fails": every surface's words for it."""
        from vtxo_validate.terminal import count
        verb = self.word if self.word != "pass" else ("passes" if self.passed == 1 and self.total == 1 else "pass")
        out = f"{self.passed:,} of {count(self.total, self.unit, self.units)} {verb}" \
            + (f" {self.detail}" if self.detail else "")
        if self.held:
            out += f", {self.held:,} within {'a regression ceiling' if self.held == 1 else 'regression ceilings'}" \
                   " (no claim of validity)"
        if self.failed:
            out += f", {self.failed:,} {'fails' if self.failed == 1 else 'fail'}" if self.word == "pass" \
                else f", {self.failed:,} inconsistent"
        return out


def verdict_word(passed, tallies):
    """The verdict in one word, the same on every surface: FAILED when a
    unit fails; NO CLAIM when none fails and none met a requirement (every
    pass is within a regression ceiling); PASSED otherwise."""
    if not passed:
        return "FAILED"
    return "PASSED" if any(t.passed for t in tallies) else "NO CLAIM"


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The gate's verdict on a run: ``passed`` when every check of every case
    of an ordinary family holds and every statistical family (``[gate]
    percentile``, :mod:`vtxo_validate.verdicts.statistics`) passes on its
    statistics. A verdict over zero cases or zero checks cannot be built."""

    run_id: str
    checks: tuple         # every Check, in run order
    case_ids: tuple
    families: tuple = ()  # FamilyStatistics of each statistical family
    covariance: tuple = ()  # CovarianceStatistics of each [gate.covariance] group

    def __post_init__(self):
        if not self.case_ids or not (self.checks or self.families):
            raise RunError("a gate over zero cases or zero checks never passes; run at least one case")

    @property
    def statistical(self):
        """The names of the statistical groups (a family, or ``family@model``
        when the family has several model variants)."""
        return {f.name for f in self.families}

    @property
    def passed(self):
        return not self.failing and all(f.passed for f in self.families) and all(c.passed for c in self.covariance)

    @property
    def failed_covariance(self):
        """The covariance groups ([gate.covariance]) whose model's covariance
        is not consistent with the truth's spread."""
        return [c.name for c in self.covariance if not c.passed]

    @property
    def failing(self):
        """The failing checks of cases judged one by one (a case whose own
        thresholds carry no percentile), whatever their family."""
        return [c for c in self.checks if not c.passed and not c.statistical]

    @property
    def case_ceilings(self):
        """The ids of the cases judged one by one whose thresholds are
        regression ceilings (a pass there claims no validity), in run order."""
        ids = {c.case_id for c in self.checks if c.ceiling and not c.statistical}
        return [i for i in self.case_ids if i in ids] if ids else []

    @property
    def ceilings(self):
        """Everything judged under a regression ceiling, by name: the cases
        judged one by one (:attr:`case_ceilings`), then the statistical
        families and covariance groups (:attr:`family_ceilings`)."""
        return self.case_ceilings + self.family_ceilings

    @property
    def ordinary_cases(self):
        """How many cases are judged one by one."""
        return len(self.case_ids) - sum(f.cases for f in self.families)

    @property
    def failed_cases(self):
        bad = {c.case_id for c in self.failing}
        return [i for i in self.case_ids if i in bad] if bad else []

    @property
    def failed_families(self):
        return [f.name for f in self.families if not f.passed]

    @property
    def family_ceilings(self):
        """The statistical families and covariance groups whose thresholds
        are regression ceilings, by name: a pass there claims no validity."""
        return [f.name for f in self.families if f.kind == "regression"] \
            + [c.name for c in self.covariance if c.kind == "regression"]

    @property
    def tallies(self):
        """One :class:`Tally` for each kind of unit the run has (its cases
        judged one by one, its statistical families, its covariance groups):
        what every surface counts, the same way."""
        out = []
        n, f = self.ordinary_cases, len(self.failed_cases)
        if n or not (self.families or self.covariance):
            held = len(set(self.case_ceilings) - set(self.failed_cases))
            out.append(Tally("case", "cases", n, n - f - held, held, f))
        for units, word, items in ((("statistical family", "statistical families"), "pass", self.families),
                                   (("covariance group", "covariance groups"), "consistent", self.covariance)):
            if items:
                held = sum(x.passed and x.kind == "regression" for x in items)
                bad = sum(not x.passed for x in items)
                detail = (f"({sum(x.passing for x in items):,} of {sum(x.cases for x in items):,} of their "
                          "cases)") if items is self.families else ""
                out.append(Tally(*units, len(items), len(items) - held - bad, held, bad, word, detail))
        return tuple(out)

    @property
    def word(self):
        """PASSED, FAILED or NO CLAIM (:func:`verdict_word`)."""
        return verdict_word(self.passed, self.tallies)

    @property
    def text(self):
        """The counts in words, as every surface prints them."""
        return "; ".join(t.text for t in self.tallies)

    def __bool__(self):
        return self.passed

    def __repr__(self):
        return f"<Verdict {self.word}: {self.text}>"


def _verdict(run_id, case_ids, checks_by_case, families, thresholds=None, max_errors=None, models=None, times=None):
    """The Verdict of an eager run: ``families`` and ``models`` map each
    case id to its family and model (None for the paper's model alone),
    ``thresholds`` to its resolved thresholds (the manifest's)."""
    from vtxo_validate.pipeline.comparator import passes
    thresholds, max_errors, models, times = thresholds or {}, max_errors or {}, models or {}, times or {}
    pct = [(thresholds.get(cid) or {}).get("percentile") for cid in case_ids]
    conf = [(thresholds.get(cid) or {}).get("confidence") for cid in case_ids]
    kinds = [(thresholds.get(cid) or {}).get("kind", "requirement") for cid in case_ids]
    out, ok = [], []
    for cid, p, kind in zip(case_ids, pct, kinds):
        good = True
        for ch in checks_by_case[cid]:
            v, thr = float(ch["value"]), float(ch["threshold"])
            out.append(Check(cid, families[cid], ch["check"], float(ch["t"]), v, thr, passes(v, thr), p is not None,
                             kind))
            good = good and out[-1].passed
        ok.append(good)
    from vtxo_validate.verdicts.statistics import family_statistics, groups
    g = groups([families[c] for c in case_ids], [models.get(c) for c in case_ids], pct, conf)
    stats = tuple(family_statistics(fam, p, cf, [case_ids[i] for i in rows], [ok[i] for i in rows],
                                    [max_errors.get(case_ids[i], float("nan")) for i in rows], model,
                                    kinds[rows[0]], sum(times.get(case_ids[i], float("nan")) for i in rows))
                  for (fam, model), (p, cf, rows) in g.items())
    return Verdict(run_id, tuple(out), tuple(case_ids), stats)


class Run:
    """A finished run: its summary, checks, time series and verdict.

    Built by :func:`run` or :func:`open_run`; ``path`` is None for a run kept
    in memory. A run read from disk is verified against its manifest on
    opening (summary and checks) and on every time series read.
    """

    def __init__(self, path, manifest, summary_rows, checks_by_case, results=None):
        self.path = None if path is None else Path(path)
        self.manifest = manifest
        self._rows = summary_rows
        self._checks = checks_by_case
        self._results = results  # in memory: {case_id: engine result}
        self._summary = self._checks_df = None
        self._verdict = None  # gate(), once: a read run does not change

    def __repr__(self):
        where = self.path or "in memory"
        return f"<Run {self.run_id} ({len(self.case_ids)} cases, {where})>"

    @property
    def summary_rows(self):
        """summary.csv's rows as dicts (strings as read from disk)."""
        return list(self._rows)

    @property
    def run_id(self):
        return self.manifest.get("run_id", "?")

    @property
    def case_ids(self):
        return list(self.manifest["case_ids"])

    @property
    def summary(self):
        """pandas DataFrame with summary.csv's columns, one row per case."""
        if self._summary is None:
            import pandas as pd

            from vtxo_validate.store import (
                RTN_SUMMARY_COLUMNS,
                SUMMARY_COLUMNS,
                TIME_COLUMN,
                multi_model,
                summary_columns,
            )
            rtn = bool(self._rows) and all(c in self._rows[0] for c in RTN_SUMMARY_COLUMNS)  # an earlier run: none
            timed = rtn and TIME_COLUMN in self._rows[0]
            df = pd.DataFrame(self._rows, columns=summary_columns(multi_model(self._rows), rtn, timed))
            for c in SUMMARY_COLUMNS[3:-1] + (RTN_SUMMARY_COLUMNS if rtn else []) + ([TIME_COLUMN] if timed else []):
                df[c] = df[c].astype(float)
            df["passed"] = df["passed"].map(lambda x: x is True or x == "True")
            self._summary = df
        return self._summary

    @property
    def checks(self):
        """pandas DataFrame with checks.csv's columns, one row per threshold check."""
        if self._checks_df is None:
            import pandas as pd

            from vtxo_validate.store import CHECK_COLUMNS
            rows = [{"case_id": c.case_id, "family": c.family, "check": c.check, "t_s": c.t_s,
                     "value_percent": c.value_percent, "threshold_percent": c.threshold_percent,
                     "margin_percent": c.margin_percent, "passed": c.passed} for c in self.gate().checks]
            self._checks_df = pd.DataFrame(rows, columns=CHECK_COLUMNS)
        return self._checks_df

    def gate_rows(self):
        """The summary rows a gate lists case by case (every case here; a
        streamed run past CSV_MAX_ROWS lists its statistical families'
        cases by their statistics only)."""
        return self.summary_rows

    def family_cases(self, family, model=None):
        """(ids, max errors, passed, threshold) of the statistical group
        ``family`` (of its variant ``model``, when given): the cases' ids (a
        sequence), their max errors (%) and whether each passes every check
        (numpy arrays, in run order), and the group's most common max-error
        threshold. What the report's ECDF, scatter and case lists draw."""
        from vtxo_validate.store import MODEL_COLUMN
        th = self.manifest["thresholds"]
        rows = [r for r in self._rows if r["family"] == family and (model is None or r.get(MODEL_COLUMN) == model)
                and th[r["case_id"]].get("percentile") is not None]
        ok = {}
        for c in self.gate().checks:
            ok[c.case_id] = ok.get(c.case_id, True) and c.passed
        thr = [th[r["case_id"]]["max_error_percent"] for r in rows]
        ids = [r["case_id"] for r in rows]
        return (ids, np.array([float(r["max_error_percent"]) for r in rows], dtype=float),
                np.array([ok.get(i, False) for i in ids], dtype=bool), max(set(thr), key=thr.count) if thr else None)

    def timeseries(self, case_id):
        """pandas DataFrame with the timeseries columns of one case."""
        if case_id not in self._checks:
            import difflib
            near = difflib.get_close_matches(str(case_id), self.case_ids, n=1)
            raise InputError(f"no case {case_id!r} in this run" + (f" (did you mean {near[0]!r}?)" if near else ""))
        if self._results is not None:
            from vtxo_validate.store import timeseries_table
            return timeseries_table(self._results[case_id]).to_pandas()
        from vtxo_validate.store import read_timeseries
        return read_timeseries(self.path, case_id, self.manifest)

    def gate(self):
        """The :class:`Verdict`: every check recomputed from the summary and
        the resolved thresholds (once; the covariance groups' moments are read
        from disk)."""
        if self._verdict is None:
            from vtxo_validate.store import MODEL_COLUMN
            fams = {r["case_id"]: r["family"] for r in self._rows}
            errs = {r["case_id"]: float(r["max_error_percent"]) for r in self._rows}
            models = {r["case_id"]: r.get(MODEL_COLUMN) for r in self._rows}
            times = {r["case_id"]: _time(r) for r in self._rows}
            v = _verdict(self.run_id, self.case_ids, self._checks, fams, self.manifest.get("thresholds"), errs,
                         models, times)
            self._verdict = _with_covariance(v, self)
        return self._verdict


def _time(row):
    """A summary row's compute time (s), NaN where the run did not record it."""
    try:
        return float(row.get("compute_s", "nan"))
    except (TypeError, ValueError):
        return float("nan")


def _with_covariance(verdict, run):
    """The verdict with the run's covariance groups ([gate.covariance]), read
    from its manifest and moments files."""
    if run.path is None or not run.manifest.get("covariance"):
        return verdict
    from vtxo_validate.verdicts.covariance import run_statistics
    return dataclasses.replace(verdict, covariance=run_statistics(run.path, run.manifest))


def open_run(path):
    """The :class:`Run` in a run directory. Raises
    :class:`vtxo_validate.errors.RunError` for a missing, incomplete or
    altered run (a file whose digest differs from the manifest's, a check
    that does not match its case's thresholds)."""
    from vtxo_validate.store import load_run, read_manifest, verify_files
    man = read_manifest(path)
    if man["case_ids"] is None:  # a streamed run of more than CSV_MAX_ROWS cases
        verify_files(path, man)
        return DatasetRun(path, man)
    man, summary, checks = load_run(path)
    return Run(path, man, summary, checks)


class DatasetRun(Run):
    """A streamed run of more than :data:`~vtxo_validate.pipeline.dataset.CSV_MAX_ROWS`
    cases, read from its summary dataset (Parquet, one file per batch) by
    columns: ``summary`` and ``checks`` are DataFrames, ``gate()`` is
    computed on the columns (:func:`vtxo_validate.pipeline.dataset.load`).
    It keeps no time series (such a run is summary-only)."""

    def __init__(self, path, manifest):
        from vtxo_validate.pipeline import dataset
        super().__init__(path, manifest, None, {})
        self._cols = dataset.load(path, manifest)

    @property
    def case_ids(self):
        """The run's case ids, in order: a sequence over their Arrow column
        (no Python string per case until one is asked for)."""
        return Ids(self._cols["summary"]["case_id"])

    @property
    def summary_rows(self):
        return self.summary.to_dict("records")

    def _read(self, sub):
        import pandas as pd
        import pyarrow.parquet as pq
        rels = [sub + r[len("summary"):] for r in self._cols["rels"]]
        return pd.concat([pq.read_table(self.path / r).to_pandas() for r in rels], ignore_index=True)

    @property
    def summary(self):
        if self._summary is None:
            from vtxo_validate.store import RTN_SUMMARY_COLUMNS, TIME_COLUMN, summary_columns
            df = self._read("summary")
            self._summary = df[summary_columns(True, all(c in df.columns for c in RTN_SUMMARY_COLUMNS),
                                               TIME_COLUMN in df.columns)]
        return self._summary

    @property
    def checks(self):
        if self._checks_df is None:
            self._checks_df = self._read("checks")
        return self._checks_df

    def gate_rows(self):
        import numpy as np
        import pyarrow as pa
        s = self._cols["summary"]
        plain = ~np.isfinite(s["percentile"])
        if not plain.any():
            return []
        ids = set(s["case_id"].filter(pa.array(plain)).to_pylist())
        return [r for r in self.summary_rows if r["case_id"] in ids]

    def family_cases(self, family, model=None):
        # On the columns: no Python object per case but the group's ids'
        # Arrow slice, so a 10^6-case family costs its arrays alone.
        import pyarrow as pa
        s = self._cols["summary"]
        sel = (s["family"] == family) & np.isfinite(s["percentile"])
        if model is not None:
            sel &= s["model"] == model
        rows = np.flatnonzero(sel)
        if not len(rows):
            return [], np.zeros(0), np.zeros(0, dtype=bool), None
        vals, counts = np.unique(s["threshold_percent"][rows], return_counts=True)
        return (Ids(s["case_id"].take(pa.array(rows))), np.asarray(s["max_error_percent"][rows], dtype=float),
                np.asarray(self._cols["ok"][rows], dtype=bool), float(vals[np.argmax(counts)]))

    def timeseries(self, case_id):
        raise InputError(f"{self.path}: a streamed run of {len(self._cols['ok']):,} cases is summary-only; run "
                         f"the case on its own for its time series (vtxo-validate run {case_id})")

    def gate(self):
        """The verdict on the columns: each statistical family on its
        statistics, each other case on its checks."""
        if self._verdict is None:
            self._verdict = _with_covariance(_column_verdict(self.run_id, self._cols), self)
        return self._verdict


def _column_verdict(run_id, cols):
    """The Verdict of a DatasetRun, on its columns: each statistical group
    (family and model variant) by
    :func:`~vtxo_validate.verdicts.statistics.family_statistics` on its
    rows, each other case by its checks (materialized for those cases only)."""
    import numpy as np

    from vtxo_validate.verdicts.statistics import family_statistics, groups
    s, ok = cols["summary"], cols["ok"]
    stat = np.isfinite(s["percentile"])
    fams = []
    rows = np.flatnonzero(stat)
    if len(rows) and len(rows) == len(stat) and one_group(s):
        # The common run, one family of one model at one setting, is grouped
        # from its first row (the general grouping's sorts held 8 bytes a
        # case several times over): every row is the group's.
        g = groups([s["family"].values[s["family"].codes[0]]], [s["model"].values[s["model"].codes[0]]],
                   [s["percentile"][0]], [None if np.isnan(s["confidence"][0]) else s["confidence"][0]])
        members = {key: None for key in g}
    elif len(rows):
        # Group the statistical rows by (family code, model code, percentile,
        # confidence), in first-seen order, without a Python object per row:
        # one int64 key a row (the codes and the settings' ranks), so the
        # grouping sorts 8 bytes a case (a row-wise unique of four floats
        # a case took 100 MB at 10^6 cases).
        f, m = s["family"].codes[rows].astype(np.int64), s["model"].codes[rows].astype(np.int64)
        pu, pi = np.unique(s["percentile"][rows], return_inverse=True)
        cu, ci = np.unique(np.nan_to_num(s["confidence"][rows], nan=-1.0), return_inverse=True)
        key = ((f * (int(m.max()) + 1) + m) * len(pu) + pi.reshape(-1)) * len(cu) + ci.reshape(-1)
        del f, m, pi, ci
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        del key
        order = np.argsort(first, kind="stable")
        at = rows[first[order]]                          # each group's first row
        g = groups([s["family"].values[c] for c in s["family"].codes[at]],
                   [s["model"].values[c] for c in s["model"].codes[at]], list(s["percentile"][at]),
                   [None if np.isnan(c) else c for c in s["confidence"][at]])
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        member = rank[inv.reshape(-1)]
        members = {k: rows if len(ks) == len(order) else rows[np.isin(member, ks)] for k, (_, _, ks) in g.items()}
    else:
        g, members = {}, {}
    for (fam, model), (pct, conf, _) in g.items():
        sel = members[(fam, model)]
        if sel is None:    # every row: views, no copies
            ids, sel = Ids(s["case_id"]), slice(None)
            first_row = 0
        else:
            ids, first_row = Rows(s["case_id"], sel), sel[0]
        fams.append(family_statistics(fam, pct, conf, ids, ok[sel], s["max_error_percent"][sel], model,
                                      str(s["kind"][first_row:first_row + 1][0]),
                                      float(np.sum(s["compute_s"][sel]))))
    # The checks of the cases judged one by one (a statistical family's are in checks()).
    pl = cols["plain"]
    owner = pl["owner"]
    family, kind = (s[k][owner] if len(owner) else [] for k in ("family", "kind"))
    checks = [Check(pl["case_id"][i], str(family[i]), str(pl["check"][i]), float(pl["t_s"][i]),
                    float(pl["value_percent"][i]), float(pl["threshold_percent"][i]),
                    bool(pl["value_percent"][i] <= pl["threshold_percent"][i]), False, str(kind[i]))
              for i in range(len(owner))]
    return Verdict(run_id, tuple(checks), Ids(s["case_id"]), tuple(fams))

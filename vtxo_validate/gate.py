"""``vtxo-validate gate``: check a finished run against its thresholds.

The gate reads ``<run>/manifest.json`` (present only when the run finished),
``summary.csv`` and ``checks.csv``, recomputes every verdict from the value
and the threshold (it does not trust a stored pass flag), and writes an
optional JUnit XML report (one testcase per case id, the form GitLab's and
GitHub's JUnit reporters read) and a markdown table for a CI step summary.
"""

import csv
import json
import math
from pathlib import Path
from xml.etree import ElementTree as ET

from .comparator import describe_check
from .results import CHECK_COLUMNS, SUMMARY_COLUMNS, atomic_write_text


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


def evaluate(summary, checks):
    """[(case_id, family, passed, [(passed, description)], max_error)] in run order."""
    out = []
    for r in summary:
        cs = [(ch["value"] <= ch["threshold"], describe_check(ch["check"], ch["t"], ch["value"], ch["threshold"]))
              for ch in checks[r["case_id"]]]
        out.append((r["case_id"], r["family"], all(p for p, _ in cs), cs, float(r["max_error_percent"])))
    return out


def junit_xml(verdicts, run_id):
    n_fail = sum(not v[2] for v in verdicts)
    suites = ET.Element("testsuites", name="vtxo-validate", tests=str(len(verdicts)),
                        failures=str(n_fail), errors="0")
    suite = ET.SubElement(suites, "testsuite", name=f"vtxo-validate gate {run_id}",
                          tests=str(len(verdicts)), failures=str(n_fail), errors="0", skipped="0")
    for case_id, family, passed, cs, _ in verdicts:
        tc = ET.SubElement(suite, "testcase", classname=f"vtxo_validate.{family}", name=case_id, time="0")
        if not passed:
            bad = [d for p, d in cs if not p]
            f = ET.SubElement(tc, "failure", message=f"{case_id}: " + "; ".join(bad), type="ThresholdExceeded")
            f.text = "\n".join(("FAIL " if not p else "ok   ") + d for p, d in cs)
        else:
            so = ET.SubElement(tc, "system-out")
            so.text = "\n".join(d for _, d in cs)
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def markdown(verdicts, run_id):
    n_fail = sum(not v[2] for v in verdicts)
    lines = [f"### vtxo-validate gate: {'PASSED' if not n_fail else 'FAILED'} "
             f"({len(verdicts) - n_fail}/{len(verdicts)} cases pass)", "",
             f"Run `{run_id}`", "",
             "| case | result | max error (%) | checks |", "| --- | --- | ---: | --- |"]
    for case_id, _, passed, cs, mx in verdicts:
        lines.append(f"| `{case_id}` | {'pass' if passed else '**FAIL**'} | {mx:.4f} | "
                     + "<br>".join(d for _, d in cs) + " |")
    return "\n".join(lines) + "\n"


def gate(run_dir, junit=None, summary_md=None, stream=None):
    """Run the gate; returns the number of failing cases. RunError on bad input."""
    import sys
    stream = stream or sys.stdout
    man, summary, checks = load_run(run_dir)
    verdicts = evaluate(summary, checks)
    run_id = man.get("run_id", "?")
    if junit:
        atomic_write_text(junit, junit_xml(verdicts, run_id))
    if summary_md:
        atomic_write_text(summary_md, markdown(verdicts, run_id))
    w = max(len(v[0]) for v in verdicts)
    for case_id, _, passed, cs, _ in verdicts:
        print(f"{'pass' if passed else 'FAIL'}  {case_id:<{w}}  " + "; ".join(d for _, d in cs), file=stream)
    n_fail = sum(not v[2] for v in verdicts)
    print(f"gate: {len(verdicts) - n_fail} of {len(verdicts)} cases pass"
          + (f", {n_fail} fail" if n_fail else ""), file=stream)
    return n_fail

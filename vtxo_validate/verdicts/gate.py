"""``vtxo-validate gate``: check a finished run against its thresholds.

The gate opens the run through the API (:func:`vtxo_validate.api.open_run`,
which verifies the manifest's digests and every check against the resolved
thresholds), takes its :class:`~vtxo_validate.api.Verdict` (every check
recomputed by the one pass rule), prints it, and writes an optional JUnit
XML report (one testcase per case id, the form GitLab's and GitHub's JUnit
reporters read) and a markdown table for a CI step summary.
"""

from xml.etree import ElementTree as ET

from vtxo_validate.store import RunError, atomic_write_text  # noqa: F401 (RunError re-exported)
from vtxo_validate.terminal import num, pct


def evaluate(verdict, summary):
    """[(case_id, family, passed, [(passed, description)], max_error, statistical)]
    in run order, from a :class:`vtxo_validate.api.Verdict` and the summary
    rows; ``statistical``: the case is judged on its family's statistics
    (its own thresholds carry a percentile), so its checks alone never fail
    the gate."""
    by_case, stat, kind = {}, {}, {}
    for c in verdict.checks:
        by_case.setdefault(c.case_id, []).append((c.passed, c.description))
        stat[c.case_id] = c.statistical
        kind[c.case_id] = c.kind
    return [(r["case_id"], r["family"], all(p for p, _ in by_case[r["case_id"]]), by_case[r["case_id"]],
             float(r["max_error_percent"]), stat[r["case_id"]], kind[r["case_id"]]) for r in summary]


#: How a verdict reads, by (passed, judged on its family's statistics, kind):
#: a regression ceiling never reads as a plain pass.
def mark(passed, statistical=False, kind="requirement"):
    if kind == "regression":
        return "ceiling" if passed else ("over ceiling" if statistical else "REGRESSED")
    if statistical:
        return "pass" if passed else "fail"
    return "pass" if passed else "FAIL"


CEILING_NOTE = "regression ceiling: it catches change and claims no validity"


def covariance_mark(c):
    """How a covariance group's verdict reads: ``consistent`` or
    ``INCONSISTENT``, and ``ceiling`` for a consistent group of a family
    under a regression ceiling (which claims no validity)."""
    if not c.passed:
        return "INCONSISTENT"
    return "ceiling" if c.kind == "regression" else "consistent"


def _kind_property(tc, kind):
    if kind == "regression":
        ET.SubElement(ET.SubElement(tc, "properties"), "property", name="kind", value="regression")


def _gate_label(f):
    from vtxo_validate.verdicts.statistics import ordinal
    return f"{ordinal(f.percentile)} percentile" + (f", {pct(f.confidence)} % confidence"
                                                     if f.confidence is not None else "")


def rejected_text(f, rejections):
    """What a family (or one model of it) lost, for its block: "6 of 20
    draws rejected as invalid (not counted)" (for every model), "3 of 20
    draws refused by model X (left out of its statistics): draw 4: ..."
    (that model's only), or ""."""
    r = (rejections or {}).get(f.family) or {}
    parts = [f"{r['rejected']:,} of {r['draws']:,} draws rejected as invalid (not counted)"] if r.get("rejected") \
        else []
    for model, m in (r.get("refused") or {}).items():
        if f.model is None or f.model == model:
            parts.append(f"{m['count']:,} of {r['draws']:,} draws refused by model {model} (left out of its "
                         f"statistics only): draw {m['first'][0]}: {m['first'][1]}")
    return "; ".join(parts)


def _rejected(f, rejections):
    t = rejected_text(f, rejections)
    return f"; {t}" if t else ""


def _failures(verdicts, families, covariance=()):
    return sum(not v[2] for v in verdicts if not v[5]) + sum(not f.passed for f in families) \
        + sum(not c.passed for c in covariance)


def covariance_label(c):
    """What a covariance group is gated on, in words."""
    st = c.settings
    parts = ([f"NEES at {pct(st['nees_confidence'])} %"] if "nees_confidence" in st else []) \
        + ([f"eigenvalues within {num(st['max_eigen_ratio'])}x"] if "max_eigen_ratio" in st else []) \
        + ([f"from orbit {num(st['from_orbit'])}"] if st.get("from_orbit") else [])
    return "covariance: " + ", ".join(parts)


def _seconds(x):
    """JUnit's ``time``: seconds, or "0" where the run did not record it."""
    return f"{x:.6f}" if x == x else "0"


def _group_time(c, times):
    """A covariance group's compute time: its draws' (``<prefix>-mc<i>``, of
    its model), summed where the run lists every one of them; else NaN."""
    from vtxo_validate.models import DEFAULT
    prefix, model = c.group.rsplit("@", 1)
    got = [t for i, t in (times or {}).items() if i.startswith(prefix + "-mc")
           and (i.rsplit("@", 1)[1] if "@" in i else DEFAULT) == model]
    return sum(got) if got and len(got) >= c.draws else float("nan")


def junit_xml(verdicts, run_id, families=(), rejections=None, covariance=(), times=None):
    """One testcase per case id, one per statistical family and model
    variant (whose cases then report without failing: the family's
    testcase is the verdict), and one per covariance group."""
    n_fail = _failures(verdicts, families, covariance)
    n = len(verdicts) + len(families) + len(covariance)
    suites = ET.Element("testsuites", name="vtxo-validate", tests=str(n), failures=str(n_fail), errors="0")
    suite = ET.SubElement(suites, "testsuite", name=f"vtxo-validate gate {run_id}",
                          tests=str(n), failures=str(n_fail), errors="0", skipped="0")
    for f in families:
        tc = ET.SubElement(suite, "testcase", classname=f"vtxo_validate.{f.family}",
                           name=f"{f.name} ({_gate_label(f)})", time=_seconds(f.compute_s))
        _kind_property(tc, f.kind)
        note = f"{CEILING_NOTE}\n" if f.kind == "regression" else ""
        text = f.description + _rejected(f, rejections)
        if not f.passed:
            ET.SubElement(tc, "failure", message=f"{f.name}: {text}",
                          type="RegressionCeilingExceeded" if f.kind == "regression" else "PercentileGate").text = \
                note + text
        else:
            ET.SubElement(tc, "system-out").text = note + text
    for c in covariance:
        kind = c.kind
        tc = ET.SubElement(suite, "testcase", classname=f"vtxo_validate.{c.family}",
                           name=f"{c.name} ({covariance_label(c)})", time=_seconds(_group_time(c, times)))
        _kind_property(tc, kind)
        note = f"{CEILING_NOTE}\n" if kind == "regression" else ""
        if not c.passed:
            ET.SubElement(tc, "failure", message=f"{c.name}: {c.why}", type="CovarianceInconsistent").text = \
                note + c.description
        else:
            ET.SubElement(tc, "system-out").text = note + c.description
    for case_id, family, passed, cs, _, stat, kind in verdicts:
        tc = ET.SubElement(suite, "testcase", classname=f"vtxo_validate.{family}", name=case_id,
                           time=_seconds((times or {}).get(case_id, float("nan"))))
        _kind_property(tc, kind)
        note = f"{CEILING_NOTE}\n" if kind == "regression" else ""
        if not passed and not stat:
            bad = [d for p, d in cs if not p]
            f = ET.SubElement(tc, "failure", message=f"{case_id}: " + "; ".join(bad),
                              type="RegressionCeilingExceeded" if kind == "regression" else "ThresholdExceeded")
            f.text = note + "\n".join(("FAIL " if not p else "ok   ") + d for p, d in cs)
        else:
            so = ET.SubElement(tc, "system-out")
            so.text = note + "\n".join(d for _, d in cs)
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def markdown(verdicts, run_id, verdict, rejections=None):
    """The step summary: its heading is the verdict's word (PASSED, FAILED
    or NO CLAIM) and its counts, as every surface says them."""
    families, covariance = verdict.families, verdict.covariance
    lines = [f"### vtxo-validate gate: {verdict.word} ({verdict.text})", "", f"Run `{run_id}`", ""]
    ceiling = " (regression ceiling, no claim of validity)"
    if families:
        lines += ["| family | gate | result | statistics |", "| --- | --- | --- | --- |"]
        for f in families:
            word = mark(f.passed, False, f.kind)
            word = (f"**{word}**" if not f.passed else word) + (ceiling if f.kind == "regression" else "")
            lines.append(f"| `{f.name}` | {_gate_label(f)} | {word} | {f.description}{_rejected(f, rejections)} |")
        lines.append("")
    if covariance:
        lines += ["| covariance group | gate | result | statistics |", "| --- | --- | --- | --- |"]
        for c in covariance:
            word = covariance_mark(c)
            word = (f"**{word}**" if not c.passed else word) + (ceiling if c.kind == "regression" else "")
            lines.append(f"| `{c.name}` | {covariance_label(c)} | {word} | {c.description}"
                         + ("" if c.passed else f"; {c.why}") + " |")
        lines.append("")
    lines += ["| case | result | max error (%) | checks |", "| --- | --- | ---: | --- |"]
    for case_id, _, passed, cs, mx, stat, kind in verdicts:
        word = mark(passed, stat, kind)
        word = f"**{word}**" if word in ("FAIL", "REGRESSED") else word
        if kind == "regression":
            word += " (regression ceiling, no claim of validity)"
        lines.append(f"| `{case_id}` | {word} | {mx:.4f} | " + "<br>".join(d for _, d in cs) + " |")
    return "\n".join(lines) + "\n"


def gate(run_dir, junit=None, summary_md=None, stream=None, verbose=False):
    """Run the gate; returns the number of failing cases. RunError on bad input.

    It prints the failing cases first, each with its checks, then the
    statistical families, then one line that sums up the rest; ``verbose``
    lists every case."""
    import sys
    stream = stream or sys.stdout
    from vtxo_validate.store import check_output_file
    for path, flag in ((junit, "--junit"), (summary_md, "--summary-md")):
        if path:
            check_output_file(path, flag)
    from vtxo_validate.verdicts.run import open_run
    run = open_run(run_dir)
    from vtxo_validate.store import guard_case_files
    for path, flag in ((junit, "--junit"), (summary_md, "--summary-md")):
        if path:
            guard_case_files(path, flag, run.manifest)
    verdict = run.gate()
    rows = run.gate_rows()
    verdicts = evaluate(verdict, rows)
    run_id = run.run_id
    rejections = run.manifest.get("families")
    if junit:
        times = {r["case_id"]: float(r["compute_s"]) for r in rows if r.get("compute_s") not in (None, "")}
        atomic_write_text(junit, junit_xml(verdicts, run_id, verdict.families, rejections, verdict.covariance, times))
    if summary_md:
        atomic_write_text(summary_md, markdown(verdicts, run_id, verdict, rejections))
    from vtxo_validate import terminal
    on = terminal.colour_enabled(stream)
    shown = verdicts if verbose else [v for v in verdicts if not v[2] and not v[5]]
    shown = sorted(shown, key=lambda v: (v[2], v[5]))          # the failures first, in run order
    width = terminal.width(stream)
    for case_id, _, passed, cs, _, stat, kind in shown:
        for line in terminal.wrap(f"{case_id}: " + "; ".join(d for _, d in cs), width,
                                  first=terminal.word(mark(passed, stat, kind), on, 12) + "  "):
            print(line, file=stream)
    if not verbose:
        ok = [v for v in verdicts if v[2] and not v[5]]
        held = [v[0] for v in ok if v[6] == "regression"]
        if ok:
            from vtxo_validate.terminal import count
            n = len(ok) - len(held)
            lines = terminal.wrap(f"{count(n, 'case')} within {'its' if n == 1 else 'their'} thresholds"
                                  + (f"; {count(len(held), 'case')} within regression ceilings, which claim no "
                                     "validity" if held else "")
                                  + " (--verbose lists every case)", width,
                                  first=terminal.word('ceiling' if held and len(held) == len(ok) else 'pass', on, 12)
                                  + "  ")
            for line in lines:
                print(line, file=stream)
    for line in family_lines(verdict, rejections, on):
        print(line, file=stream)
    from vtxo_validate.verdicts import hints
    for line in hints.lines(run.manifest, terminal.width(stream)):
        print(line, file=stream)
    for line in terminal.wrap(f"{verdict.word}: {verdict.text}", terminal.width(stream), first="gate: "):
        print(line, file=stream)
    return len(verdict.failed_cases) + len(verdict.failed_families) + len(verdict.failed_covariance)


def family_lines(verdict, rejections=None, on=False, width=None):
    """The block of each statistical family and covariance group, the
    failing first: a head line (its verdict word, the group and its gate),
    then its statistics a phrase a line, indented, each within the
    terminal's width (:func:`vtxo_validate.terminal.wrap`)."""
    from vtxo_validate import terminal
    width = width or terminal.width()
    out = []
    blocks = [(mark(f.passed, False, f.kind), f"family {f.name}, gated at the "
               + _gate_label(f).replace(", ", " with ")
               + (" (a regression ceiling, no claim of validity)" if f.kind == "regression" else ""),
               f.parts + [t for t in [rejected_text(f, rejections)] if t], f.passed)
              for f in verdict.families]
    blocks += [(covariance_mark(c), f"covariance {c.name}, {covariance_label(c)[len('covariance: '):]}"
                + (" (a regression ceiling, no claim of validity)" if c.kind == "regression" else ""),
                ([] if c.passed else [c.why]) + c.parts, c.passed) for c in verdict.covariance]
    for w, head, parts, _ in sorted(blocks, key=lambda b: b[3]):
        out += terminal.wrap(head, width, first=terminal.word(w, on, 12) + "  ")
        for p in parts:
            out += terminal.wrap(p, width, first=" " * 14)
    return out


def run_table(rows, verdict):
    """run's table: the verdict first, then the max error against its
    threshold, the model and the case (its id without the model's suffix);
    80 columns in a pipe, and the final separation and error beside them on
    a terminal wide enough."""
    from vtxo_validate import terminal
    from vtxo_validate.models import DEFAULT
    kinds = {c.case_id: (c.kind, c.statistical) for c in verdict.checks} if verdict is not None else {}
    cols = terminal.width()
    on = terminal.colour_enabled()
    wide = cols >= 112
    models = [x["case_id"].split("@", 1)[1] if "@" in x["case_id"] else DEFAULT for x in rows]
    mw = max([len(m) for m in models] + [5])
    head = f"{'result':<9} {'max err %':>9} {'gate %':>7}  " + (f"{'final sep km':>12} {'final err %':>11}  "
                                                                 if wide else "") + f"{'model':<{mw}}  "
    room = max(12, cols - len(head) - 1)
    ids = [terminal.clip(x["case_id"].split("@", 1)[0], room) for x in rows]
    print(head + "case")
    for x, cid, m in zip(rows, ids, models):
        kind, stat = kinds.get(x["case_id"], ("requirement", False))
        w = terminal.word(mark(bool(x["passed"]), stat, kind), on, 9)
        extra = (f"{float(x['final_separation_km']):12.3f} {float(x['final_error_percent']):11.4f}  " if wide else "")
        print(f"{w} {float(x['max_error_percent']):9.4f} {float(x['threshold_percent']):7g}  {extra}{m:<{mw}}  {cid}")


def next_steps(out):
    """What to do next, with the report's address."""
    from pathlib import Path
    page = (Path(out).resolve() / "report.html").as_uri()
    print(f"next: vtxo-validate gate {out}      (exit 0 when every threshold holds; --junit FILE for CI)\n"
          f"      vtxo-validate report {out}    (then open {page})")

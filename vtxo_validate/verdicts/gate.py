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


def evaluate(verdict, summary):
    """[(case_id, family, passed, [(passed, description)], max_error)] in run
    order, from a :class:`vtxo_validate.api.Verdict` and the summary rows."""
    by_case = {}
    for c in verdict.checks:
        by_case.setdefault(c.case_id, []).append((c.passed, c.description))
    return [(r["case_id"], r["family"], all(p for p, _ in by_case[r["case_id"]]), by_case[r["case_id"]],
             float(r["max_error_percent"])) for r in summary]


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
    from vtxo_validate.store import check_output_file
    for path, flag in ((junit, "--junit"), (summary_md, "--summary-md")):
        if path:
            check_output_file(path, flag)
    from vtxo_validate.api import open_run
    run = open_run(run_dir)
    from vtxo_validate.store import guard_case_files
    for path, flag in ((junit, "--junit"), (summary_md, "--summary-md")):
        if path:
            guard_case_files(path, flag, run.manifest)
    verdicts = evaluate(run.gate(), run.summary_rows)
    run_id = run.run_id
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

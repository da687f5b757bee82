"""``vtxo-validate report``: write a finished run's page.

The page itself (verdict, provenance, scoreboard, cases, curves,
statistical families) is :mod:`vtxo_validate.verdicts.page`; this module
checks where it may go and writes it atomically.
"""

from pathlib import Path

from vtxo_validate.store import atomic_write_text


def write_report(run_dir, out=None):
    """Write the page (``RUN_DIR/report.html`` unless ``out``); returns
    (path, the run's :class:`~vtxo_validate.verdicts.run.Verdict`)."""
    from vtxo_validate.store import check_output_file, guard_case_files, read_manifest
    if out:
        # A report owns one name inside a run: its own run's report.html.
        check_output_file(out, "--out", owns=("report.html",), run_dir=run_dir)
        guard_case_files(out, "--out", read_manifest(run_dir))
    from vtxo_validate.verdicts.page import render
    page, verdict = render(run_dir)
    out = Path(out) if out else Path(run_dir) / "report.html"
    atomic_write_text(out, page)
    return out, verdict

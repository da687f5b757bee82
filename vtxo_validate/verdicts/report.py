"""``vtxo-validate report``: one self-contained HTML page for a finished run.

The page holds the gate's verdict per case (every threshold check, with its
margin), the summary table, the run's figures embedded as base64 PNG (no
file beside the page is needed), and the manifest's provenance: tool version,
git commit, library versions, platform, case-file hashes and settings.
"""

import base64
import html
from pathlib import Path

from vtxo_validate.store import SUMMARY_COLUMNS, atomic_write_text, read_verified
from vtxo_validate.verdicts.gate import CEILING_NOTE, evaluate, mark
from vtxo_validate.verdicts.statistics import ordinal

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
tr.fail td { background: #fde2e2; } .pass { color: #11702f; font-weight: bold; }
.failtxt { color: #b00020; font-weight: bold; }
tr.ceiling td { background: #f3f0e6; color: #6b5a1e; font-style: italic; }  /* a regression ceiling: no claim */
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
code { font-size: 0.9em; }
"""


def _fmt(v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return html.escape(str(v))
    return f"{f:.6g}"


def render(run_dir):
    from vtxo_validate.verdicts.run import open_run
    run_dir = Path(run_dir)
    run = open_run(run_dir)
    man, summary = run.manifest, run.gate_rows()
    verdict = run.gate()
    verdicts = evaluate(verdict, summary)
    n_fail = len(verdict.failed_cases) + len(verdict.failed_families)
    e = html.escape
    n_held = sum(v[2] and not v[5] and v[6] == "regression" for v in verdicts)
    n_pass = sum(v[2] and not v[5] and v[6] != "regression" for v in verdicts)
    held = (f"; {n_held} more within regression ceilings, which claim no validity" if n_held else "")
    fams = (f" {len(verdict.families) - len(verdict.failed_families)} of {len(verdict.families)} statistical "
            "families pass." if verdict.families else "")
    parts = [f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
             "<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>vtxo-validate report {e(man.get('run_id', ''))}</title><style>{_CSS}</style></head><body>",
             f"<h1>vtxo-validate report: run <code>{e(man.get('run_id', '?'))}</code></h1>",
             f"<p id='verdict' class='{'pass' if not n_fail else 'failtxt'}'>"
             f"{'PASSED' if not n_fail else 'FAILED'}: {n_pass} of {sum(not v[5] for v in verdicts)} cases within "
             f"their thresholds{held}.{fams}</p>"
             if any(not v[5] for v in verdicts) else
             f"<p id='verdict' class='{'pass' if not n_fail else 'failtxt'}'>{'PASSED' if not n_fail else 'FAILED'}:"
             f"{fams}</p>"]
    if verdict.families:
        parts.append("<h2>Statistical families</h2>")
        for f in verdict.families:
            png = _ecdf_png(f, *run.family_errors(f.family, f.model))
            parts.append(f"<p class='{'pass' if f.passed else 'failtxt'}'>{e(f.name)}: "
                         f"{'pass' if f.passed else 'FAIL'} at the {ordinal(f.percentile)} percentile"
                         + (f" with {100 * f.confidence:g} % confidence" if f.confidence is not None else "")
                         + f"</p><p>{e(f.description)}</p><figure><img alt='{e(f.name)} ECDF' "
                         f"src='data:image/png;base64,{base64.b64encode(png).decode('ascii')}'>"
                         f"<figcaption>{e(f.name)}: the empirical CDF of the cases' max error</figcaption></figure>")
    parts.append("<h2>Gate</h2><table id='gate'><tr><th class='l'>case</th><th class='l'>result</th>"
                 "<th class='l'>checks</th></tr>")
    for case_id, _, passed, cs, _, stat, kind in verdicts:
        word = mark(passed, stat, kind) + (" (judged with its family)" if stat and not passed else "")
        cls = ("ceiling" if passed else "fail") if kind == "regression" else ("pass" if passed else "fail")
        title = f" title='{e(CEILING_NOTE)}'" if kind == "regression" else ""
        parts.append(f"<tr class='{cls}'{title}><td class='l'>{e(case_id)}</td>"
                     f"<td class='l'>{e(word)}</td><td class='l'>"
                     + "<br>".join(e(d) for _, d in cs) + "</td></tr>")
    parts.append("</table>")
    parts.append("<h2>Summary</h2><table id='summary'><tr>"
                 + "".join(f"<th>{e(c)}</th>" for c in SUMMARY_COLUMNS) + "</tr>")
    for r in summary:
        cls = "" if str(r["passed"]) == "True" else " class='fail'"
        parts.append(f"<tr{cls}>" + "".join(
            f"<td class='l'>{e(r[c])}</td>" if c in ("case_id", "family", "orbit", "passed")
            else f"<td>{_fmt(r[c])}</td>" for c in SUMMARY_COLUMNS) + "</tr>")
    parts.append("</table>")
    figs = [f for f in man.get("settings", {}).get("figures", []) if f in man["files"]]
    parts.append("<h2>Figures</h2>")
    if not figs:
        parts.append("<p>No figures in this run (it ran with --summary-only or --no-figures).</p>")
    for f in figs:
        data = base64.b64encode(read_verified(run_dir, f, man)).decode("ascii")
        parts.append(f"<figure><img alt='{e(Path(f).stem)}' src='data:image/png;base64,{data}'>"
                     f"<figcaption>{e(Path(f).name)}</figcaption></figure>")
    parts.append("<h2>Provenance</h2><table id='provenance'>")
    for k in ("run_id", "started_utc", "finished_utc", "tool_version", "git_commit", "git_dirty",
              "python", "numpy", "scipy", "platform"):
        parts.append(f"<tr><th class='l'>{e(k)}</th><td class='l'>{e(str(man.get(k)))}</td></tr>")
    for cf in man.get("case_files", []):
        parts.append(f"<tr><th class='l'>case file</th><td class='l'>{e(cf['path'])}<br>"
                     f"<code>sha256 {e(cf['sha256'])}</code></td></tr>")
    for k, v in man.get("settings", {}).items():
        if k != "figures":
            parts.append(f"<tr><th class='l'>settings.{e(k)}</th><td class='l'>{e(str(v))}</td></tr>")
    # Records on <body> how many embedded figures decoded (checked by
    # tools/check_report_chromium.sh); the page needs no script to read.
    parts.append("</table><script>window.addEventListener('load',function(){var i=[].slice.call("
                 "document.images);document.body.setAttribute('data-images',i.filter(function(x)"
                 "{return x.complete&&x.naturalWidth>0;}).length+'/'+i.length);});</script>"
                 "</body></html>\n")
    return "".join(parts), n_fail


def _ecdf_png(f, errors, threshold):
    """PNG bytes: a statistical family's empirical CDF of max error, with
    its threshold, its percentile and the pass fraction's interval."""
    import io

    import numpy as np

    from vtxo_validate.plots import plt
    x = np.sort(np.where(np.isfinite(errors), errors, np.nan))
    x = x[np.isfinite(x)]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if len(x):
        ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], np.arange(1, len(x) + 1) / len(errors)]),
                where="post", label=f"empirical CDF ({len(errors)} cases)")
    lo, hi = f.interval
    ax.axhspan(lo, hi, color="C1", alpha=0.25, label="pass fraction's interval")
    ax.axvline(threshold, color="C3", ls="--", label=f"threshold {threshold:g} %")
    ax.axhline(f.percentile / 100.0, color="k", ls=":", label=f"{ordinal(f.percentile)} percentile")
    if f.lower_bound is not None:
        ax.axhline(f.lower_bound, color="C2", ls="-.", label=f"lower bound at {100 * f.confidence:g} %")
    ax.set_xlabel("max error over the run (% of separation)")
    ax.set_ylabel("fraction of cases")
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def write_report(run_dir, out=None):
    from vtxo_validate.store import check_output_file, guard_case_files, read_manifest
    if out:
        # A report owns one name inside a run: its own run's report.html.
        check_output_file(out, "--out", owns=("report.html",), run_dir=run_dir)
        guard_case_files(out, "--out", read_manifest(run_dir))
    from vtxo_validate.verdicts.page import render as render_page
    page, n_fail = render_page(run_dir)
    out = Path(out) if out else Path(run_dir) / "report.html"
    atomic_write_text(out, page)
    return out, n_fail

"""Sections of the report's page (:mod:`vtxo_validate.verdicts.page`): a
statistical family's failing and worst cases with the search over its
failing ids, and the covariance-realism section ([gate.covariance]: each
group's verdict in words, its NEES and eigenvalue figures and its 3-sigma
ellipses, from :func:`vtxo_validate.verdicts.charts.covariance_figures`)."""

import html
import json
import math

import numpy as np


def e(x):
    """HTML-escaped text (every page of the harness escapes through it)."""
    return html.escape(str(x), quote=True)


def _anchor(s):
    """An element id made of ``s``: letters, digits, - and _ kept, the rest _."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(s))


def _fmt(x, digits=4):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return e(x)
    return "nan" if math.isnan(v) else f"{v:.{digits}g}"


#: Covariance groups drawn at most (the inconsistent first); every group
#: is listed in the section's table.
MAX_COVARIANCE_DRAWN = 24


def rerun_command(case_id, cases_opt=""):
    """The command that reruns one case alone, as it means: only its model
    (``--model``, from its id), into its own ``--out`` (never over the last
    run), a draw of a statistical family judged by its own thresholds (the
    run says it is one draw of its family)."""
    import shlex

    from vtxo_validate.models import DEFAULT
    model = case_id.split("@", 1)[1] if "@" in case_id else DEFAULT
    return (f"vtxo-validate run {shlex.quote(case_id)}{cases_opt} --model {shlex.quote(model)} "
            f"--out {shlex.quote('results/rerun-' + case_id)}")


def case_lists(f, ids, errs, bad, worst, rerun, index_left, max_listed):
    """(HTML parts, ids left to index) of a statistical family's failing
    and worst cases: ``bad`` and ``worst`` index ``ids`` and ``errs``, the
    worst first; past ``max_listed`` failing cases, up to ``index_left``
    more ride in the page as JSON for its search (vvFind)."""
    parts = []
    for title, idx in (("failing", bad), ("worst", worst)):
        if not len(idx):
            continue
        parts.append(f"<p><b>{len(idx):,} {title} cases</b>" + (f" (the first {max_listed} listed, the worst "
                                                                 "first)" if len(idx) > max_listed else "") + ":</p>")
        if title == "failing" and len(idx) > max_listed:
            key, ix = _anchor(f.name), idx[:max(max_listed, index_left)]
            index_left -= len(ix)
            data = json.dumps({"ids": [str(ids[int(i)]) for i in ix], "err": [_fmt(errs[int(i)]) for i in ix],
                               "cmd": [rerun_command(str(ids[int(i)]), rerun) for i in ix]},
                              separators=(",", ":")).replace("</", "<\\/")
            parts.append(f"<div class='controls'><label>find a failing case by id <input type='search' "
                         f"id='find-{key}' oninput=\"vvFind(this,'{key}')\" placeholder='e.g. mc123'></label>"
                         f"<span id='nfound-{key}'></span></div><p class='note'>"
                         + (f"The page holds the {len(ix):,} worst failing cases' ids of {len(idx):,}; "
                            "every one is in the run's summary (<code>vtxo_validate.open_run(RUN).family_cases"
                            f"({f.family!r}{', ' + repr(f.model) if f.model else ''})</code>)."
                            if len(idx) > len(ix) else f"All {len(idx):,} failing cases can be found by id.")
                         + "</p><div class='wrap'><table><tbody id='found-" + key + "'></tbody></table></div>"
                         f"<script type='application/json' id='idx-{key}'>{data}</script>")
        parts.append("<div class='wrap'><table><thead><tr><th class='l'>case</th><th>max err %</th>"
                     f"<th class='l'>rerun it alone (one draw of {e(f.name)}, judged by its own thresholds)</th>"
                     "</tr></thead><tbody>"
                     + "".join(f"<tr><td class='l'><code>{e(ids[int(i)])}</code></td><td>"
                               f"{_fmt(errs[int(i)])}</td><td class='l'><code>"
                               f"{e(rerun_command(str(ids[int(i)]), rerun))}</code></td></tr>"
                               for i in idx[:max_listed]) + "</tbody></table></div>")
    return parts, index_left


def covariance_section(covariance, divs, n_ells):
    """The section's HTML parts: ``divs`` holds the embedded figures by
    name (``nees|G``, ``eig|G``, ``ell|G|k``), ``n_ells`` the ellipse
    figures of each group G."""
    parts = []
    if covariance:
        from vtxo_validate.verdicts.gate import covariance_label
        parts.append("<h2 id='covariance'>Covariance realism</h2><p class='note'>Each model's propagated "
                     "covariance P = &Phi; P0 &Phi;<sup>T</sup> about the family's nominal case against the sample "
                     "covariance S of the truth's draws. A consistent model's average NEES stays near 3, inside "
                     "its chi-square band; the eigenvalues of P<sup>-1</sup>S stay near 1 (above: the truth spreads "
                     "more than the model says).</p>")
        ordered = sorted(covariance, key=lambda c: c.passed)
        if len(ordered) > MAX_COVARIANCE_DRAWN:
            parts.append(f"<p class='note'>The first {MAX_COVARIANCE_DRAWN} of {len(ordered)} groups are drawn "
                         "below, the inconsistent first; the table lists them all.</p>")
        parts.append("<div class='wrap'><table id='covariance-groups'><thead><tr><th class='l'>group</th>"
                     "<th class='l'>verdict</th><th>draws</th><th>NEES in band</th><th class='l'>why</th></tr>"
                     "</thead><tbody>" + "".join(
                         f"<tr class='{'' if c.passed else 'fail'}'><td class='l'>{e(c.name)}</td><td class='l'>"
                         f"{'consistent' if c.passed else 'INCONSISTENT'}</td><td>{c.draws:,}</td><td>"
                         f"{100 * c.nees_share:.1f} %</td><td class='l' style='white-space:normal;min-width:16em'>"
                         f"{e(c.why)}</td></tr>" for c in ordered)
                     + "</tbody></table></div>")
    for c in [c for c in sorted(covariance, key=lambda c: c.passed) if f"nees|{c.name}" in divs]:
        a = _anchor(c.name)
        worst = ""
        if c.used.any():
            # The epoch whose eigenvalue lies farthest from 1, and its axis in RTN.
            with np.errstate(divide="ignore", invalid="ignore"):
                far = np.fmax(np.abs(np.log(c.eig_max[c.used])), np.abs(np.log(c.eig_min[c.used])))
            k = int(np.nanargmax(far)) if np.any(np.isfinite(far)) else 0
            ax = c.worst_axis_rtn[c.used][k]
            worst = (f" The worst axis (at {c.t_orbits[c.used][k]:.2f} orbits, eigenvalue farthest from 1): "
                     f"radial {ax[0]:+.2f}, along-track {ax[1]:+.2f}, cross-track {ax[2]:+.2f}.")
        parts.append(f"<h3 id='cov-{a}' class='{'' if c.passed else 'failtxt'}'>{e(c.name)}: "
                     f"{'consistent' if c.passed else 'INCONSISTENT'} ({e(covariance_label(c))})</h3>"
                     f"<p>{e(c.description)}" + ("" if c.passed else f". <b>{e(c.why)}</b>") + f".{e(worst)}</p>"
                     + divs[f"nees|{c.name}"] + divs[f"eig|{c.name}"]
                     + "<p class='note'>3-sigma ellipses in the leader's radial / along-track plane: the "
                     "truth's draws (black) and the model's covariance (red, dashed).</p><div class='ells'>"
                     + "".join(divs[f"ell|{c.name}|{k}"] for k in range(n_ells[c.name])) + "</div>")
    return parts

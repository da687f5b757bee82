"""``compare A B``'s page, ``<out>/compare.html``: one self-contained file
(BokehJS inlined, as the report's) that puts the cases that moved most
first, with each one's two error curves overlaid and their difference
beneath, and the cases found in one run only."""

import numpy as np

from vtxo_validate.verdicts.charts import bokeh_resources, thin
from vtxo_validate.verdicts.page import _CSS, _JS, _fmt, e

#: Cases drawn (those that moved most), and samples kept per curve.
MAX_DRAWN = 12


def common_grid(ta, ea, tb, eb):
    """(t, B - A, note) of two error curves on A's grid over the span both
    cover: the difference where the grids agree, B interpolated onto A's
    samples where they do not (said in ``note``), or (None, None, note)
    when the spans do not overlap."""
    if len(ta) == len(tb) and np.allclose(ta, tb, rtol=0.0, atol=1e-6 * max(1.0, float(ta[-1]))):
        return ta, eb - ea, ""
    end = min(float(ta[-1]), float(tb[-1]))
    k = ta <= end * (1 + 1e-12)
    if k.sum() < 2 or len(tb) < 2:
        return None, None, "grids differ and do not overlap: no difference curve"
    return ta[k], np.interp(ta[k], tb, eb) - ea[k], ("grids differ: B interpolated linearly onto A's samples "
                                                     f"over the span both flew (to {end:.6g} s)")


def _curve(p, t_orb, err, colour, label, cid, **kw):
    """A line with its samples' own values for the hover (never the pointer's)."""
    from bokeh.models import ColumnDataSource
    src = ColumnDataSource({"t": t_orb, "e": err, "run": [label] * len(t_orb), "case": [cid] * len(t_orb)})
    return p.line("t", "e", source=src, color=colour, legend_label=label, **kw)


def write_page(path, run_a, run_b, rows, only_a, only_b, series, periods=None):
    """``series``: {case_id: (t_a, err_a, t_b, err_b)} of the cases whose
    curves both runs keep; ``periods``: {case_id: A's period (s)}, for time
    in orbits as on the report. A case defined differently in the two runs
    (``differs``) is named before any number, with the window compared."""
    from bokeh.embed import components
    from bokeh.layouts import column
    from bokeh.models import HoverTool
    from bokeh.plotting import figure

    from vtxo_validate.store import atomic_write_text
    periods = periods or {}
    moved = sorted(rows, key=lambda r: -abs(r["max_error_diff"]) if np.isfinite(r["max_error_diff"]) else -np.inf)
    figs, notes = {}, {}
    for r in [r for r in moved if r["case_id"] in series][:MAX_DRAWN]:
        cid = r["case_id"]
        ta, ea, tb, eb = series[cid]
        per = periods.get(cid) or float(ta[-1]) or 1.0
        p = figure(height=240, sizing_mode="stretch_width", title=f"{cid}: max error {r['max_error_percent_a']:.4g} %"
                   f" (A) -> {r['max_error_percent_b']:.4g} % (B) over 0-{r.get('window_orbits', ta[-1] / per):.4g}"
                   " orbits", x_axis_label="t (orbits)", y_axis_label="error (% of separation)",
                   tools="pan,wheel_zoom,box_zoom,reset,save", name=f"cmp|{cid}")
        ka, kb = thin(ta, ea), thin(tb, eb)
        la = _curve(p, ta[ka] / per, ea[ka], "#1f77b4", "A", cid, line_width=1.6, name=f"a|{cid}")
        lb = _curve(p, tb[kb] / per, eb[kb], "#d62728", "B", cid, line_width=1.4, line_dash="dashed",
                    name=f"b|{cid}")
        p.legend.click_policy = "hide"
        p.add_tools(HoverTool(renderers=[la, lb], tooltips=[("case", "@case"), ("run", "@run"),
                                                            ("t", "@t{0.000} orbits"), ("error", "@e{0.0000} %")]))
        t, diff, note = common_grid(ta, ea, tb, eb)
        notes[cid] = note
        if t is None:
            figs[cid] = p
            continue
        d = figure(height=140, sizing_mode="stretch_width", x_range=p.x_range, x_axis_label="t (orbits)",
                   y_axis_label="B - A (points)", tools="pan,wheel_zoom,box_zoom,reset,save")
        kd = thin(t, np.abs(diff))
        from bokeh.models import ColumnDataSource
        src = ColumnDataSource({"t": t[kd] / per, "d": diff[kd], "case": [cid] * len(kd)})
        ld = d.line("t", "d", source=src, color="#555", name=f"diff|{cid}")
        d.add_tools(HoverTool(renderers=[ld], tooltips=[("case", "@case"), ("t", "@t{0.000} orbits"),
                                                        ("B - A", "@d{+0.0000} points")]))
        figs[cid] = column(p, d, sizing_mode="stretch_width")
    script, divs = components(figs) if figs else ("", {})
    differing = [r for r in rows if r.get("differs")]
    parts = [f"<h1>vtxo-validate compare</h1><p id='verdict' class='note'>A = <code>{e(run_a)}</code>, B = "
             f"<code>{e(run_b)}</code>: {len(rows)} shared cases, {len(only_a)} only in A, {len(only_b)} only in B; "
             "the cases that moved most first.</p>"]
    if differing:
        parts.append("<div id='differs' class='bad'><p><b>Defined differently in A and B</b> "
                     f"({len(differing)}): their numbers answer different questions; each is compared over the "
                     "window named.</p><ul>" + "".join(
                         f"<li><code>{e(r['case_id'])}</code>: {e(r['differs'])}; compared over 0-"
                         f"{r['window_orbits']:.4g} orbits"
                         + ("" if np.isfinite(r["max_error_diff"]) else " (no curves to cut: no number compared)")
                         + "</li>" for r in differing) + "</ul></div>")
    parts.append("<div class='wrap'><table id='moved'><thead><tr>"
                 + "".join(f"<th class='sort{' l' if k == 0 else ''}' onclick='vvSort(this)'>{h}</th>" for k, h in
                           enumerate(["case", "window (orbits)", "max A %", "max B %", "B - A", "final A %",
                                      "final B %", "B - A"]))
                 + "</tr></thead><tbody>")
    for r in moved:
        link = f"<a href='#cmp-{e(r['case_id'])}'>{e(r['case_id'])}</a>" if r["case_id"] in divs else e(r["case_id"])
        mark = " <span class='c-ceil'>defined differently</span>" if r.get("differs") else ""
        parts.append(f"<tr class='{'differs' if r.get('differs') else ''}'><td class='l'>{link}{mark}</td>"
                     f"<td data-v='{r.get('window_orbits', float('nan'))!r}'>{_fmt(r.get('window_orbits'))}</td>"
                     + "".join(f"<td data-v='{r[k]!r}'>{_fmt(r[k])}</td>"
                               for k in ("max_error_percent_a", "max_error_percent_b", "max_error_diff",
                                         "final_error_percent_a", "final_error_percent_b", "final_error_diff"))
                     + "</tr>")
    parts.append("</tbody></table></div>")
    for name, ids in (("Only in A", only_a), ("Only in B", only_b)):
        if ids:
            parts.append(f"<p><b>{name}</b> ({len(ids)}): " + ", ".join(f"<code>{e(i)}</code>" for i in ids) + "</p>")
    for cid, div in divs.items():
        parts.append(f"<h3 id='cmp-{e(cid)}'>{e(cid)}</h3>"
                     + (f"<p class='note'>{e(notes[cid])}</p>" if notes.get(cid) else "") + div)
    page = (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><meta name='viewport' "
            f"content='width=device-width, initial-scale=1'><title>vtxo-validate compare</title><style>{_CSS}"
            f"</style>{bokeh_resources() if figs else ''}<script>{_JS}</script></head><body>" + "".join(parts)
            + script + "</body></html>\n")
    atomic_write_text(path, page)
    return path


def write_baseline_page(path, run_dir, base, rows, missing, series, periods=None):
    """``compare --baseline``'s page: every case against its reference, the
    regressions first and then by how much of its tolerance it moved, the
    curves of the MAX_DRAWN that moved most overlaid (reference solid,
    obtained dashed), their difference beneath with the tolerance band."""
    from bokeh.embed import components
    from bokeh.layouts import column
    from bokeh.models import BoxAnnotation, HoverTool
    from bokeh.plotting import figure

    from vtxo_validate.store import atomic_write_text

    def share(r):
        return r["change"] / r["tolerance"] if r["tolerance"] else float("inf")
    order = sorted(rows, key=lambda r: (not r["regressed"], -share(r)))
    figs = {}
    periods = periods or {}
    for r in order[:MAX_DRAWN]:
        cid = r["case_id"]
        tb, eb, t, e_ = series[cid]
        per = periods.get(cid) or float(t[-1]) or 1.0
        p = figure(height=220, sizing_mode="stretch_width", title=f"{cid}: {r['why']}",
                   x_axis_label="t (orbits)", y_axis_label="error (% of separation)",
                   tools="pan,wheel_zoom,box_zoom,reset,save")
        kb, k = thin(tb, eb), thin(t, e_)
        lr = _curve(p, tb[kb] / per, eb[kb], "#1f77b4", "reference", cid, line_width=1.6)
        lo = _curve(p, t[k] / per, e_[k], "#d62728", "this run", cid, line_dash="dashed", line_width=1.4)
        p.legend.click_policy = "hide"
        p.add_tools(HoverTool(renderers=[lr, lo], tooltips=[("case", "@case"), ("curve", "@run"),
                                                            ("t", "@t{0.000} orbits"), ("error", "@e{0.0000} %")]))
        tg, diff, note = common_grid(tb, eb, t, e_)
        if tg is None:
            figs[cid] = p
            continue
        d = figure(height=140, sizing_mode="stretch_width", x_range=p.x_range, x_axis_label="t (orbits)",
                   y_axis_label="change (points)", tools="pan,wheel_zoom,box_zoom,reset,save",
                   title=note or None)
        kd = thin(tg, np.abs(diff))
        d.line(tg[kd] / per, diff[kd], color="#555")
        d.add_layout(BoxAnnotation(bottom=-r["tolerance"], top=r["tolerance"], fill_color="#2ca02c", fill_alpha=0.12))
        figs[cid] = column(p, d, sizing_mode="stretch_width")
    script, divs = components(figs) if figs else ("", {})
    n_bad = sum(r["regressed"] for r in rows)
    parts = [f"<h1>vtxo-validate compare --baseline</h1><p id='verdict' class='{'bad' if n_bad or missing else 'ok'}'>"
             f"{len(rows) - n_bad} of {len(rows) + len(missing)} curves within their tolerance, {n_bad} regressed, "
             f"{len(missing)} without a baseline</p><p class='note'>Run <code>{e(run_dir)}</code> against "
             f"<code>{e(base)}</code>; the regressions first, then by the share of its tolerance each curve moved."
             "</p><div class='wrap'><table id='baseline'><thead><tr>"
             + "".join(f"<th class='sort{' l' if k in (0, 1) else ''}' onclick='vvSort(this)'>{h}</th>" for k, h in
                       enumerate(["case", "result", "max |change| (points)", "tolerance (points)", "share"]))
             + "</tr></thead><tbody>"]
    for r in order:
        link = f"<a href='#b-{e(r['case_id'])}'>{e(r['case_id'])}</a>" if r["case_id"] in divs else e(r["case_id"])
        parts.append(f"<tr class='{'fail' if r['regressed'] else ''}'><td class='l'>{link}</td><td class='l'>"
                     f"{'REGRESSED' if r['regressed'] else 'ok'}</td><td data-v='{r['change']!r}'>{_fmt(r['change'])}"
                     f"</td><td>{r['tolerance']:g}</td><td data-v='{share(r)!r}'>{_fmt(share(r), 3)}</td></tr>")
    parts.append("</tbody></table></div>")
    if missing:
        parts.append(f"<p><b>Without a baseline</b> ({len(missing)}): "
                     + ", ".join(f"<code>{e(i)}</code>" for i in missing) + "</p>")
    for cid, div in divs.items():
        parts.append(f"<h3 id='b-{e(cid)}'>{e(cid)}</h3>{div}")
    page = (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><meta name='viewport' "
            f"content='width=device-width, initial-scale=1'><title>vtxo-validate compare --baseline</title>"
            f"<style>{_CSS}</style>{bokeh_resources() if figs else ''}<script>{_JS}</script></head><body>"
            + "".join(parts) + script + "</body></html>\n")
    atomic_write_text(path, page)
    return path

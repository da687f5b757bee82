"""The validity map's page, ``<out>/map.html``: one self-contained file
(BokehJS inlined, as the report's) with, per inclination,

- a heat map per model of the max error over eccentricity x separation,
  each cell labelled with its value, and marked where even the best model
  of that point is above the largest threshold;
- the best-model map: which model errs least at each point, and by what
  factor the second best errs more;
- the breakdown table, where a separation that holds past the grid reads
  "> 10 km" and one above the threshold already at the grid's start
  "< 1 m".
"""

import math

import numpy as np

from vtxo_validate.maps.scale import (
    MODEL_COLOURS,
    band_colour,
    colour_bar_html,
    distinct_labels,
    scale_range,
    text_colour,
    threshold_palette,
)
from vtxo_validate.verdicts.charts import bokeh_resources
from vtxo_validate.verdicts.page import _CSS, e

_SCALE_CSS = """
.scale{max-width:640px;margin:6px 0 28px} .scale-bar{height:14px;border:1px solid #999;border-radius:2px}
.scale-ticks,.scale-ends{position:relative;height:18px;font-size:.8em;color:#333}
.scale-ticks .tick{position:absolute;bottom:2px;transform:translateX(-50%);white-space:nowrap}
.scale-ticks .tick:after{content:"";position:absolute;left:50%;bottom:-6px;height:6px;border-left:1px solid #333}
.scale-ends .end{position:absolute;top:2px;white-space:nowrap}
"""


def _sep_text(s_km, digits=3):
    return f"{s_km * 1000:.{digits}g} m" if s_km < 1.0 else f"{s_km:.{digits}g} km"


def breakdown_text(row, seps):
    """What a breakdown row says, for a reader: the separation, "> 10 km"
    past the grid's end, "< 1 m" above the threshold already at its start."""
    s = row["separation_km"]
    if isinstance(s, float) and math.isnan(s):
        return f"< {_sep_text(seps[0])} (above the threshold at the grid's start)"
    if "the grid's end" in str(row.get("note", "")):
        return f"> {_sep_text(seps[-1])} (holds past the grid)"
    return _sep_text(float(s))


def write_page(path, rows, brk, names, ecc, inc, seps, thresholds, elapsed_s):
    from bokeh.embed import components
    from bokeh.models import ColumnDataSource, HoverTool, LogColorMapper
    from bokeh.plotting import figure

    from vtxo_validate.store import atomic_write_text
    E = {(r["ecc"], r["inc_deg"], r["model"], r["separation_km"]): r["max_error_percent"] for r in rows}
    ecc_s = sorted(ecc)
    # Labels that tell every grid value apart (two eccentricities 1e-7 apart
    # shared "e 0.3", and Bokeh's categorical axis threw "duplicate factor").
    xs = distinct_labels(seps, _sep_text)
    ys = ["e " + x for x in distinct_labels(ecc_s)]
    top = max(thresholds)
    figs, blocks = {}, []
    # One colour scale for every model's map, anchored on the thresholds.
    low, high = scale_range(list(E.values()), thresholds)
    mapper = LogColorMapper(palette=threshold_palette(low, high, thresholds), low=low, high=high,
                            nan_color="#dddddd")
    for i in inc:
        best = {}
        for a in ecc_s:
            for s in seps:
                errs = {m: E[(a, i, m, s)] for m in names}
                ok = {m: v for m, v in errs.items() if np.isfinite(v)}
                best[(a, s)] = min(ok, key=ok.get) if ok else None
        for m in names:
            d = {"x": [], "y": [], "v": [], "text": [], "fails": [], "ink": [], "within": []}
            for a, y in zip(ecc_s, ys):
                for s, x in zip(seps, xs):
                    v = E[(a, i, m, s)]
                    b = best[(a, s)]
                    d["x"].append(x)
                    d["y"].append(y)
                    d["v"].append(float(v) if np.isfinite(v) and v > 0 else float("nan"))
                    d["text"].append(f"{v:.3g}" if np.isfinite(v) else "nan")
                    d["fails"].append("\u2716" if b is None or not (E[(a, i, b, s)] <= top) else "")
                    d["ink"].append(text_colour(band_colour(float(v), low, high, thresholds))
                                    if np.isfinite(v) and v > 0 else "#111111")
                    held = [t for t in sorted(thresholds) if v <= t]
                    d["within"].append(f"within {held[0]:g} %" + (" (and every larger threshold)" if len(held) > 1
                                                                     else "") if held else
                                       f"above every threshold ({top:g} %)")
            src = ColumnDataSource(d)
            p = figure(x_range=xs, y_range=ys, height=60 + 34 * len(ys), sizing_mode="stretch_width",
                       title=f"{m}, inc {i:g} deg: max error %", tools="hover,save",
                       x_axis_label="separation (radial, at perigee)", name=f"map|{m}|{i:g}")
            p.rect("x", "y", 1, 1, source=src, fill_color={"field": "v", "transform": mapper}, line_color="white")
            p.text("x", "y", text="text", source=src, text_align="center", text_baseline="middle",
                   text_font_size="8pt", text_color="ink")
            p.text("x", "y", text="fails", source=src, text_align="right", text_baseline="top", x_offset=14,
                   y_offset=-12, text_font_size="8pt", text_color="#ff6b6b")
            p.select_one(HoverTool).tooltips = [("model", m), ("eccentricity", "@y"), ("separation", "@x"),
                                                ("max error", "@text %"), ("thresholds", "@within")]
            p.xaxis.major_label_orientation = 0.9
            figs[f"{m}|{i:g}"] = p
        if len(names) > 1:
            d = {"x": [], "y": [], "model": [], "colour": [], "factor": [], "ink": []}
            for a, y in zip(ecc_s, ys):
                for s, x in zip(seps, xs):
                    b = best[(a, s)]
                    srt = sorted(v for v in (E[(a, i, m, s)] for m in names) if np.isfinite(v))
                    d["x"].append(x)
                    d["y"].append(y)
                    d["model"].append(b or "none")
                    d["colour"].append(MODEL_COLOURS[names.index(b) % len(MODEL_COLOURS)] if b else "#cccccc")
                    d["ink"].append(text_colour(d["colour"][-1]))
                    f = srt[1] / srt[0] if len(srt) > 1 and srt[0] > 0 else None
                    d["factor"].append("" if f is None else (f"x{f:.0f}" if f >= 10 else f"x{f:.2g}"))
            src = ColumnDataSource(d)
            p = figure(x_range=xs, y_range=ys, height=100 + 34 * len(ys), sizing_mode="stretch_width",
                       title=f"best model, inc {i:g} deg (x: 2nd best / best)",
                       tools="hover,save", name=f"best|{i:g}")
            p.rect("x", "y", 1, 1, source=src, fill_color="colour", line_color="white", legend_field="model")
            p.text("x", "y", text="factor", source=src, text_align="center", text_baseline="middle",
                   text_font_size="8pt", text_color="ink")
            p.select_one(HoverTool).tooltips = [("eccentricity", "@y"), ("separation", "@x"), ("best", "@model"),
                                                ("second best errs", "@factor")]
            p.xaxis.major_label_orientation = 0.9
            p.legend.orientation = "horizontal"
            p.add_layout(p.legend[0], "below")  # under the cells, never over them, and narrow screens keep them
            figs[f"best|{i:g}"] = p
    script, divs = components(figs)
    for i in inc:
        blocks.append(f"<h2>Inclination {i:g} deg</h2>")
        if len(names) > 1:
            blocks.append(divs[f"best|{i:g}"])
        blocks += [divs[f"{m}|{i:g}"] for m in names]
    table = ["<h2>Breakdown separations</h2><p class='note'>The largest separation whose max error is at or below "
             "each threshold, bisected to 0.1 %.</p><div class='wrap'><table id='breakdown'><thead><tr>"
             "<th class='l'>eccentricity</th><th>inclination</th><th class='l'>model</th><th>threshold %</th>"
             "<th class='l'>separation</th></tr></thead><tbody>"]
    for r in brk:
        table.append(f"<tr><td class='l'>{r['ecc']:g}</td><td>{r['inc_deg']:g}</td><td class='l'>{e(r['model'])}</td>"
                     f"<td>{r['threshold_percent']:g}</td><td class='l'>{e(breakdown_text(r, seps))}</td></tr>")
    table.append("</tbody></table></div>")
    n_fail = sum(1 for (a, s) in {(k[0], k[3]) for k in E}
                 if not any(E.get((a, i, m, s), math.inf) <= top for i in inc for m in names))
    text = (f"{len(rows):,} grid points x models in {elapsed_s:.1f} s; \u2716 marks a cell where even the best "
            f"model is above {top:g} % ({n_fail} of {len(ecc_s) * len(seps)} eccentricity x separation points fail "
            "at every inclination).")
    thr_text = ", ".join(f"{t:g} %" for t in sorted(thresholds))
    page = (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><meta name='viewport' "
            f"content='width=device-width, initial-scale=1'><title>vtxo-validate map</title><style>{_CSS}{_SCALE_CSS}"
            "</style>"
            f"{bokeh_resources()}</head><body><h1>vtxo-validate map: where each model holds</h1>"
            f"<p id='verdict' class='note'>{e(text)}</p><p class='note'>Every model's map is coloured on one log "
            f"scale of its max error, its bands changing at the thresholds ({thr_text}): greens within the "
            "tightest, reds above every one. The best-model map's colours name models only."
            f"</p>{colour_bar_html(low, high, thresholds)}" + "".join(blocks) + "".join(table) + script
            + "<script>function vvNames(){var out=[];Bokeh.documents[0]._all_models.forEach(function(m){"
            "if(m.name)out.push(m.name)});return out}window.addEventListener('load',function(){"
            "document.body.setAttribute('data-ready','1')});</script></body></html>\n")
    atomic_write_text(path, page)
    return path

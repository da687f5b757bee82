"""The report's page: one self-contained HTML file that answers "does it
hold, which model, where does it fail" on its first screen.

- **The verdict**, then **the provenance** in one block (truth backend,
  integrator and tolerance, forces, each model with its options, the
  command, the version, the run id).
- **The scoreboard**: case (or statistical family) x model, each cell the
  max error against its threshold coloured by their ratio, failures first,
  the best model of each row starred, regression ceilings apart.
- **The cases**: one table, failures first, sortable by any column and
  filterable (text, failures only), each row linked to its family's curves;
  labels that say what a sweep point is ("100 m", not ``_km0``).
- **The error curves** of each family (Bokeh, the one chart library,
  inlined): coloured and named by model, the threshold drawn, time in
  orbits, linear or log, total or RTN components, zoom, hover, legend
  toggles and a case picker. Each curve is thinned to at most
  :data:`~vtxo_validate.verdicts.charts.CURVE_POINTS` samples, its maximum kept.
- **Each statistical family**: the pass fraction with its Clopper-Pearson
  interval against the required percentile, the ECDF of max error with the
  threshold and a tail view, and the worst and failing cases by id (at any
  size: the list is capped, the count is not), each with the command that
  reruns it alone.

No request leaves the file: the library's code and the data are inlined.
"""

import shlex

import numpy as np

from vtxo_validate.terminal import num, pct
from vtxo_validate.verdicts.charts import (
    SCATTER_POINTS,
    bokeh_resources,
    dispersed_inputs,
    ecdf,
    scatter,
    thin,
)
from vtxo_validate.verdicts.charts import curves as curve_figures
from vtxo_validate.verdicts.page_sections import _anchor, _fmt, case_lists, covariance_section, e

#: Curves drawn per family at most (the failing and worst first).
MAX_CURVES = 60
#: Cases listed in the cases table at most (failures first), and failing
#: cases listed per statistical family.
MAX_TABLE_ROWS = 2000
MAX_LISTED = 200
#: Failing cases of the page's statistical families whose ids it carries,
#: all families together (the worst of each first), to be found by id past
#: the MAX_LISTED shown: about 30 bytes each, 1.5 MB in all at most.
MAX_INDEXED = 50_000
#: Matches a search of those ids shows at most.
MAX_FOUND = 50
#: Rows of the scoreboard at most (failures first; the cases table holds more).
MAX_BOARD_ROWS = 300

_CSS = """
.ells{display:flex;flex-wrap:wrap;gap:8px}
*{box-sizing:border-box} body{font-family:system-ui,sans-serif;margin:0 auto;padding:12px;max-width:1200px;
color:#222;line-height:1.35} h1{font-size:1.35em;margin:.2em 0} h2{font-size:1.15em;margin-top:1.6em}
.wrap{overflow-x:auto;max-width:100%} table{border-collapse:collapse;font-size:.85em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right;white-space:nowrap} th{background:#f2f2f2}
td.l,th.l{text-align:left} th.sort{cursor:pointer} th.sort:after{content:" \\2195";color:#999}
#verdict{font-size:1.2em;font-weight:bold;padding:.5em .7em;border-radius:4px}
.ok{background:#e3f4e8;color:#11702f} .bad{background:#fde2e2;color:#9b0018}
.c-good{background:#cdebd6} .c-near{background:#fff1bf} .c-fail{background:#f7b9b9;font-weight:bold}
.c-ceil{background:#ece8dc;color:#6b5a1e;font-style:italic} .best:before{content:"\\2605 ";color:#b8860b}
tr.fail td{background:#fde2e2} tr.ceiling td{background:#f3f0e6;color:#6b5a1e;font-style:italic}
dl.prov{display:grid;grid-template-columns:max-content 1fr;gap:2px 12px;font-size:.85em;margin:.5em 0}
dl.prov dt{font-weight:bold} dl.prov dd{margin:0;overflow-wrap:anywhere}
.controls{display:flex;flex-wrap:wrap;gap:8px;align-items:center;margin:.4em 0;font-size:.9em}
.bar{position:relative;height:16px;background:#eee;border-radius:3px;max-width:600px}
.bar .ci{position:absolute;top:0;bottom:0;background:#9cc3e6}
.bar .need{position:absolute;top:-3px;bottom:-3px;width:2px;background:#b00020}
.bar .frac{position:absolute;top:-3px;bottom:-3px;width:2px;background:#111}
code{font-size:.9em;overflow-wrap:anywhere} .note{color:#555;font-size:.85em}
"""

_JS = r"""
function vvDoc(){return Bokeh.documents.length?Bokeh.documents[0]:null}
function vvRenderers(fam){var d=vvDoc();if(!d)return[];var out=[];
 d._all_models.forEach(function(m){if(m.name&&m.name.indexOf('curve|'+fam+'|')===0)out.push(m)});return out}
function vvPick(fam,sel){var v=sel.value;vvRenderers(fam).forEach(function(r){
 r.visible=v===''||r.name.split('|')[2]===v})}
function vvComp(fam,sel){var f=sel.value;vvRenderers(fam).forEach(function(r){r.glyph.y={field:f}})}
function vvScale(fam,sel){var d=vvDoc();if(!d)return;var to=sel.value,from=to==='lin'?'log':'lin',
 a=d.get_model_by_name('fig|'+fam+'|'+from),b=d.get_model_by_name('fig|'+fam+'|'+to),m={};if(!a||!b)return;
 a.renderers.forEach(function(r){if(r.name)m[r.name]=r.muted});
 b.renderers.forEach(function(r){if(r.name in m)r.muted=m[r.name]});a.visible=false;b.visible=true}
function vvSort(th){var t=th.closest('table'),i=[].indexOf.call(th.parentNode.children,th),b=t.tBodies[0];
 var asc=th.dataset.asc!=='1';th.dataset.asc=asc?'1':'0';var rows=[].slice.call(b.rows);
 rows.sort(function(x,y){var a=x.cells[i].dataset.v||x.cells[i].textContent,
  c=y.cells[i].dataset.v||y.cells[i].textContent;
  var p=parseFloat(a),q=parseFloat(c);var r=(!isNaN(p)&&!isNaN(q))?p-q:a.localeCompare(c);return asc?r:-r});
 rows.forEach(function(r){b.appendChild(r)})}
function vvFilter(){var q=document.getElementById('case-filter').value.toLowerCase(),
 f=document.getElementById('fail-only').checked,n=0;
 [].forEach.call(document.querySelectorAll('#cases tbody tr'),function(r){
  var show=(!f||r.dataset.fail==='1')&&(q===''||r.textContent.toLowerCase().indexOf(q)>=0);
  r.style.display=show?'':'none';if(show)n++});document.getElementById('case-count').textContent=n}
var vvIdx={},vvMaxFound=MAX_FOUND;
function vvEsc(t){return String(t).replace(/[&<>"']/g,function(c){return '&#'+c.charCodeAt(0)+';'})}
function vvFind(inp,key){var d=vvIdx[key];if(!d){d=vvIdx[key]=JSON.parse(
 document.getElementById('idx-'+key).textContent)}
 var q=inp.value.trim().toLowerCase(),h=[],n=0;
 if(q!==''){d.ids.forEach(function(id,i){if(id.toLowerCase().indexOf(q)<0)return;n++;
  if(h.length<vvMaxFound)h.push('<tr><td class="l"><code>'+vvEsc(id)+'</code></td><td>'+vvEsc(d.err[i])
   +'</td><td class="l"><code>'+vvEsc(d.cmd[i])+'</code></td></tr>')})}
 document.getElementById('found-'+key).innerHTML=h.join('');
 document.getElementById('nfound-'+key).textContent=q===''?'':n+' of '+d.ids.length+' match'
  +(n>h.length?' (the first '+h.length+' shown)':'')}
function vvGo(fam,cid){var s=document.getElementById('pick-'+fam);if(s){s.value=cid;vvPick(fam,s)}}
window.addEventListener('load',function(){document.body.setAttribute('data-ready','1');
 var i=[].slice.call(document.images);document.body.setAttribute('data-images',
 i.filter(function(x){return x.complete&&x.naturalWidth>0}).length+'/'+i.length)});
"""
_JS = _JS.replace("MAX_FOUND", str(MAX_FOUND))


def sweep_label(sweep):
    """What a sweep point is, for a reader: ``{"formation.separation_km":
    [0.1, 0, 0]}`` is "100 m"; other keys "inc_deg 30"."""
    parts = []
    for k, v in (sweep or {}).items():
        leaf = k.split(".")[-1]
        if leaf == "separation_km" and isinstance(v, (list, tuple)):
            d = float(np.linalg.norm(v))
            parts.append(f"{d * 1000:.4g} m" if d < 1.0 else f"{d:.4g} km")
        elif isinstance(v, (list, tuple)):
            parts.append(f"{leaf} [{', '.join(f'{x:g}' for x in v)}]")
        else:
            parts.append(f"{leaf} {v:g}" if isinstance(v, (int, float)) else f"{leaf} {v}")
    return ", ".join(parts)


def _ratio_class(value, threshold, kind):
    if kind == "regression":
        return "c-ceil"
    if not (value <= threshold):
        return "c-fail"
    return "c-near" if value > 0.5 * threshold else "c-good"


def provenance(man, cases_json):
    """(label, value) pairs of the provenance block."""
    lib = man.get("libraries") or {}
    truths = {}
    # The run's case.json records, or (a summary-only run keeps none) the
    # manifest's record of what flew each family.
    records = list(cases_json.values()) or list(man.get("provenance") or [])
    for cj in records:
        tr = cj.get("truth") or {}
        if tr.get("backend") == "encke":
            desc = f"encke: {tr.get('force_model')}"
        elif tr:
            fo = tr.get("forces") or {}
            on = [k for k in ("sun", "moon", "srp", "drag") if fo.get(k) is True]
            field = f"{fo.get('gravity_model', '')} {fo.get('gravity_degree', '?')}x{fo.get('gravity_order', '?')}"
            desc = (f"{tr.get('backend')} {tr.get('version', '')} at {tr.get('epoch_utc')}: {field.strip()}"
                    + (" + " + ", ".join(on) if on else ""))
        else:
            continue
        truths[desc] = truths.get(desc, 0) + 1
    models = {}
    for cj in records:
        m = cj.get("model") or {}
        opts = ", ".join(f"{k} = {v}" for k, v in sorted((m.get("options") or {}).items()))
        models.setdefault(m.get("name"), set()).add(opts)
    st = man.get("settings") or {}
    out = [("run", man.get("run_id")), ("verdict by", f"vtxo-validate {man.get('tool_version')}, git "
                                                   f"{(man.get('git_commit') or 'unknown')[:12]}"
                                                   + (" (dirty)" if man.get("git_dirty") else "")),
           ("command", st.get("command") or "not recorded (a run of an earlier version)"),
           ("truth integrator", lib.get("truth", "not recorded")),
           ("truth", "; ".join(f"{k}" + (f" ({n} cases)" if cases_json else "") for k, n in truths.items())
            or "not recorded (a summary-only run of an earlier version)"),
           ("models", "; ".join(f"{name}" + (f" ({'; '.join(sorted(o for o in opts if o))})" if any(opts) else "")
                                for name, opts in models.items())
            or "not recorded (a summary-only run of an earlier version)"),
           ("cases", f"{len(man.get('case_ids') or []) or man.get('case_count')} from "
                     f"{', '.join(cf['path'].rsplit('/', 1)[-1] for cf in man.get('case_files', []))}"),
           ("executor", f"{st.get('executor')}, batches of {st.get('batch_size')}"),
           ("when", f"{man.get('started_utc')} to {man.get('finished_utc')}"),
           ("platform", f"Python {man.get('python')}, numpy {man.get('numpy')}, scipy {man.get('scipy')}, "
                        f"{man.get('platform')}")]
    return out


def render(run_dir):
    """The page of a run directory: (html text, its
    :class:`~vtxo_validate.verdicts.run.Verdict`)."""
    from bokeh.embed import components

    from vtxo_validate.store import MODEL_COLUMN, read_case_json, read_timeseries
    from vtxo_validate.verdicts.gate import CEILING_NOTE, evaluate, mark, rejected_text
    from vtxo_validate.verdicts.run import open_run
    from vtxo_validate.verdicts.statistics import ordinal
    run = open_run(run_dir)
    man = run.manifest
    verdict = run.gate()
    rows = run.gate_rows()
    ver = {v[0]: v for v in evaluate(verdict, rows)}
    has_cases = any(rel.startswith("cases/") for rel in man.get("files", {}))
    cj = {}
    if has_cases:
        for r in rows[:MAX_TABLE_ROWS]:
            try:
                cj[r["case_id"]] = read_case_json(run_dir, r["case_id"], man)
            except Exception:  # noqa: BLE001 (a summary-only run has no case.json)
                pass

    def label(r):
        c = cj.get(r["case_id"]) or {}
        s = sweep_label(c.get("sweep"))
        base = r["orbit"].split("-")[0] if s else r["orbit"]
        return f"{r['family']}: {base}" + (f", {s}" if s else "")

    def model_of(r):
        m = r.get(MODEL_COLUMN)
        return m if isinstance(m, str) and m else (r["case_id"].split("@")[1] if "@" in r["case_id"]
                                                   else "calhoun-shah")

    plain = [r for r in rows if not ver[r["case_id"]][5]]
    e_ = e
    parts = []
    # 1. The verdict and the provenance.
    # The verdict's word and counts, as every surface says them: FAILED,
    # NO CLAIM (every pass within a regression ceiling, which claims no
    # validity: not the green of a requirement met) or PASSED.
    word = verdict.word
    text = f"{word}: {verdict.text}." + (" Regression ceilings catch change and claim no validity; no requirement "
                                         "is judged here." if word == "NO CLAIM" else "")
    cls = {"FAILED": "bad", "NO CLAIM": "c-ceil"}.get(word, "ok")
    parts.append(f"<h1>vtxo-validate report <code>{e_(man.get('run_id', '?'))}</code></h1>"
                 f"<p id='verdict' class='{cls}'>{e_(text)}</p>")
    from vtxo_validate.verdicts import hints
    fam_hints = hints.family_hints(man)
    if fam_hints:
        parts.append("<div id='hints' class='note'><b>Hints: results that rest on an assumption</b><ul>" + "".join(
            f"<li>{e_(', '.join(fams))}: {e_(h)}</li>" for h, fams in hints.run_hints(man)) + "</ul></div>")
    parts.append("<dl class='prov' id='provenance'>" + "".join(f"<dt>{e_(k)}</dt><dd>{e_(v)}</dd>"
                                                              for k, v in provenance(man, cj)) + "</dl>")
    # 2. The scoreboard.
    models_ = list(dict.fromkeys(model_of(r) for r in rows))
    board = {}
    for r in plain:
        board.setdefault(r["case_id"].split("@")[0], {})[model_of(r)] = r
    pos = {b: k for k, b in enumerate(board)}  # run order, for a stable sort without a search per row
    order = sorted(board, key=lambda b: (all(ver[x["case_id"]][2] for x in board[b].values()), pos[b]))
    shown_board = order[:MAX_BOARD_ROWS]
    sb = ["<h2>Scoreboard</h2><p class='note'>Max error over the run against its threshold (% of the separation), "
          "by case and model; \u2605 the model that errs least; failures first; "
          "<span class='c-ceil'>a regression ceiling</span> claims no validity."
          + (f" The first {MAX_BOARD_ROWS:,} of {len(order):,} rows; the cases table below holds the rest."
             if len(order) > MAX_BOARD_ROWS else "") + "</p><div class='wrap'>"
          "<table id='scoreboard'><thead><tr><th class='l'>case</th>"
          + "".join(f"<th>{e_(m)}</th>" for m in models_) + "</tr></thead><tbody>"]
    for b in shown_board:
        cells = board[b]
        errs = {m: float(x["max_error_percent"]) for m, x in cells.items()}
        finite = {m: v for m, v in errs.items() if np.isfinite(v)}
        best = min(finite, key=finite.get) if len(finite) > 1 else None
        r0 = next(iter(cells.values()))
        sb.append(f"<tr><td class='l'><a href='#c-{_anchor(r0['case_id'])}'>{e_(label(r0))}</a></td>")
        for m in models_:
            x = cells.get(m)
            if x is None:
                sb.append("<td></td>")
                continue
            v, thr, kind = float(x["max_error_percent"]), float(x["threshold_percent"]), ver[x["case_id"]][6]
            cls = _ratio_class(v, thr, kind) + (" best" if m == best else "")
            word = mark(ver[x["case_id"]][2], False, kind)
            h = fam_hints.get((x["family"], m), "")
            sb.append(f"<td class='{cls}' data-case='{e_(x['case_id'])}' data-v='{v!r}' "
                      f"title='{e_(word)}; {e_(CEILING_NOTE) if kind == 'regression' else ''}"
                      f"{('; hint: ' + e_(h)) if h else ''}'>"
                      f"{_fmt(v)} / {thr:g}{' <a class=hint href=#hints>hint</a>' if h else ''}</td>")
        sb.append("</tr>")
    for f in verdict.families:
        sb.append(f"<tr><td class='l'><a href='#f-{_anchor(f.name)}'>{e_(f.name)} (statistical, "
                  f"{ordinal(f.percentile)} percentile)</a></td><td colspan='{len(models_)}' "
                  f"class='{'c-good' if f.passed else 'c-fail'}' data-family='{e_(f.name)}'>{f.passing:,} of "
                  f"{f.cases:,} pass ({100 * f.fraction:.2f} %)</td></tr>")
    sb.append("</tbody></table></div>")
    parts.append("".join(sb))
    # 3. The cases.
    listed = sorted(plain, key=lambda r: ver[r["case_id"]][2])[:MAX_TABLE_ROWS]
    if not plain:
        parts.append("<h2 id='cases'>Cases</h2><p class='note'>No case of this run is judged on its own: each "
                     "belongs to a statistical family, below.</p><input id='case-filter' type='hidden'>"
                     "<input id='fail-only' type='hidden'><span id='case-count' hidden>0</span>")
    ct = ["<h2>Cases</h2><div class='controls'><label>filter <input id='case-filter' type='search' "
          "oninput='vvFilter()' placeholder='id, family, model'></label><label><input id='fail-only' "
          "type='checkbox' onchange='vvFilter()'> failures only</label><span><span id='case-count'>"
          f"{len(listed)}</span> shown</span></div>"
          + (f"<p class='note'>The first {MAX_TABLE_ROWS:,} of {len(plain):,} cases, failures first.</p>"
             if len(plain) > len(listed) else "")
          + "<div class='wrap'><table id='cases'><thead><tr>"
          + "".join(f"<th class='sort{' l' if k < 4 else ''}' onclick='vvSort(this)'>{h}</th>" for k, h in enumerate(
              ["result", "case", "model", "id", "max err %", "gate %", "final err %", "max radial km",
               "max along km", "max cross km"])) + "</tr></thead><tbody>"]
    for r in listed:
        v = ver[r["case_id"]]
        word = mark(v[2], v[5], v[6])
        cls = "ceiling" if v[6] == "regression" and v[2] else ("" if v[2] else "fail")
        fam = _anchor(r["family"])
        ct.append(f"<tr id='c-{_anchor(r['case_id'])}' class='{cls}' data-fail='{0 if v[2] else 1}'>"
                  f"<td class='l'>{e_(word)}</td><td class='l'><a href='#curves-{fam}' "
                  f"onclick=\"vvGo('{fam}','{e_(r['case_id'])}')\">{e_(label(r))}</a></td>"
                  f"<td class='l'>{e_(model_of(r))}</td><td class='l'><code>{e_(r['case_id'])}</code></td>"
                  + "".join(f"<td data-v='{_fmt(r.get(k), 17)}'>{_fmt(r.get(k))}</td>" for k in (
                      "max_error_percent", "threshold_percent", "final_error_percent", "max_error_radial_km",
                      "max_error_along_km", "max_error_cross_km")) + "</tr>")
    ct.append("</tbody></table></div>")
    if plain:
        parts.append("".join(ct))
    # 4. The curves, per family.
    models_bokeh = {}
    if has_cases:
        fams = {}
        for r in listed:
            fams.setdefault(r["family"], []).append(r)
        for fam, rs in fams.items():
            rs = sorted(rs, key=lambda r: (ver[r["case_id"]][2], -float(r["max_error_percent"])))[:MAX_CURVES]
            curves = []
            for r in sorted(rs, key=lambda r: pos[r["case_id"].split("@")[0]]):
                try:
                    ts = read_timeseries(run_dir, r["case_id"], man)
                except Exception:  # noqa: BLE001 (summary-only: no curve)
                    continue
                per = float((cj.get(r["case_id"]) or {}).get("period_s") or 0.0) or float(ts["t_s"].iloc[-1])
                t = ts["t_s"].to_numpy() / per
                tot = ts["error_percent"].to_numpy()
                sep = ts["separation_km"].to_numpy()
                with np.errstate(invalid="ignore", divide="ignore"):
                    comp = [np.abs(ts[c].to_numpy()) / sep * 100.0 if c in ts else np.full_like(tot, np.nan)
                            for c in ("error_radial_km", "error_along_km", "error_cross_km")]
                k = thin(t, tot)
                curves.append((r["case_id"], label(r), model_of(r), t[k], tot[k], *(x[k] for x in comp),
                               float(r["threshold_percent"]), ver[r["case_id"]][6]))
            if curves:
                drawn = {c[0] for c in curves}
                thr = [(float(r["threshold_percent"]), ver[r["case_id"]][6]) for r in rs if r["case_id"] in drawn]
                models_bokeh[fam] = (curve_figures(_anchor(fam), curves, thr), curves)
    # 5. The statistical families.
    stat_figs, scatters, members = {}, {}, {}
    for f in verdict.families:
        ids, errs, ok, thr = members[f.name] = run.family_cases(f.family, f.model)
        stat_figs[f.name] = (ecdf(f, errs, thr), thr)
        inputs = dispersed_inputs(man, f.family, ids, errs, ok)
        scatters[f.name] = {k: scatter(f.name, k, *v, thr) for k, v in inputs.items()}
    cov_figs = {}
    from vtxo_validate.verdicts.charts import covariance_figures
    from vtxo_validate.verdicts.page_sections import MAX_COVARIANCE_DRAWN
    for c in sorted(verdict.covariance, key=lambda c: c.passed)[:MAX_COVARIANCE_DRAWN]:
        cov_figs[c.name] = covariance_figures(c)
    figs = {}
    for name, (a, b, els) in cov_figs.items():
        figs[f"nees|{name}"], figs[f"eig|{name}"] = a, b
        for k, el in enumerate(els):
            figs[f"ell|{name}|{k}"] = el
    for fam, (fs, _) in models_bokeh.items():
        figs[f"lin|{fam}"], figs[f"log|{fam}"] = fs
    for name, ((a, b), _) in stat_figs.items():
        figs[f"ecdf|{name}"], figs[f"tail|{name}"] = a, b
        for k, p in scatters[name].items():
            figs[f"scatter|{name}|{k}"] = p
    script, divs = components(figs) if figs else ("", {})
    if models_bokeh:
        parts.append("<h2>Error curves</h2>")
    for fam, (_, curves) in models_bokeh.items():
        a = _anchor(fam)
        opts = "".join(f"<option value='{e_(c)}'>{e_(lbl)}</option>"
                       for c, lbl in dict.fromkeys((c[0], f"{c[1]} \u00b7 {c[2]}") for c in curves))
        parts.append(f"<h3 id='curves-{a}'>{e_(fam)}</h3><div class='controls'>"
                     f"<label>case <select id='pick-{a}' onchange=\"vvPick('{a}',this)\"><option value=''>all "
                     f"cases</option>{opts}</select></label><label>scale <select id='scale-{a}' "
                     f"onchange=\"vvScale('{a}',this)\">"
                     "<option value='lin'>linear</option><option value='log'>log</option></select></label>"
                     f"<label>error <select onchange=\"vvComp('{a}',this)\"><option value='total'>total</option>"
                     "<option value='radial'>radial</option><option value='along'>along-track</option>"
                     "<option value='cross'>cross-track</option></select></label><span class='note'>"
                     "click a model or an orbit in the legend to hide its curves</span></div>"
                     f"{divs[f'lin|{fam}']}{divs[f'log|{fam}']}")
    if verdict.families:
        parts.append("<h2>Statistical families</h2>")
    cases_dir = (man.get("settings") or {}).get("cases_dir")
    index_left = MAX_INDEXED
    for f in verdict.families:
        lo, hi = f.interval
        need = f.percentile / 100.0
        parts.append(
            f"<h3 id='f-{_anchor(f.name)}' class='{'' if f.passed else 'failtxt'}'>{e_(f.name)}: "
            f"{e_(mark(f.passed, False, f.kind))} at the {ordinal(f.percentile)} percentile"
            + (f" with {pct(f.confidence)} % confidence" if f.confidence is not None else "") + "</h3>"
            f"<p>{e_(f.description)}</p>"
            + (f"<p class='note rejected'>{e_(rejected_text(f, man.get('families')))}</p>"
               if rejected_text(f, man.get('families')) else "")
            + f"<div class='bar' title='pass fraction {100 * f.fraction:.2f} %, interval "
            f"{100 * lo:.2f}-{100 * hi:.2f} %, required {num(f.percentile)} %'><div class='ci' style='left:"
            f"{100 * lo:.3f}%;width:{100 * (hi - lo):.3f}%'></div><div class='frac' style='left:"
            f"{100 * f.fraction:.3f}%'></div><div class='need' style='left:{100 * need:.3f}%'></div></div>"
            "<p class='note'>The bar: the pass fraction (black), its interval (blue) and the required share "
            "(red).</p>" + divs[f"ecdf|{f.name}"] + divs[f"tail|{f.name}"]
            + ("<p class='note'>Max error against each dispersed input (the failing cases first, at most "
               f"{SCATTER_POINTS:,}; each draw recomputed from its case file):</p>" if scatters[f.name] else
               "<p class='note'>Max error against dispersed inputs is not drawn: no case file of this family "
               "that draws them is at hand unchanged since the run (each draw is recomputed from it).</p>")
            + "".join(divs[f"scatter|{f.name}|{k}"] for k in scatters[f.name]))
        ids, errs, ok, _ = members[f.name]
        # Worst first, a NaN error the worst of all (as the statistics count it).
        rank = np.argsort(-np.where(np.isfinite(errs), errs, np.inf), kind="stable")
        bad = rank[~ok[rank]]
        worst = rank[:10]
        rerun = f" --cases {shlex.quote(cases_dir)}" if cases_dir and cases_dir != "built-in" else ""
        listed, index_left = case_lists(f, ids, errs, bad, worst, rerun, index_left, MAX_LISTED)
        parts += listed
    parts += covariance_section(verdict.covariance, divs, {k: len(v[2]) for k, v in cov_figs.items()})
    figs_png = [p for p in (man.get("settings") or {}).get("figures", []) if p in man.get("files", {})]
    if figs_png:
        parts.append("<h2>Figures</h2><p class='note'>The paper's figures of each family, in the run directory: "
                     + ", ".join(f"<a href='{e_(p)}'>{e_(p)}</a>" for p in figs_png) + "</p>")
    head = (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><meta name='viewport' "
            f"content='width=device-width, initial-scale=1'><title>vtxo-validate report {e_(man.get('run_id'))}"
            f"</title><style>{_CSS}</style>" + (bokeh_resources() if figs else "") + f"<script>{_JS}</script>"
            "</head><body>")
    return head + "".join(parts) + script + "</body></html>\n", verdict

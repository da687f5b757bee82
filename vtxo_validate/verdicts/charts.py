"""The report's charts (Bokeh, the one chart library of the pages): the
error curves of a family, a statistical family's ECDF, tail and scatter of
max error against its dispersed inputs, and the library's code to inline.
Every chart is built from data thinned in Python first, so a page stays
small at any number of cases."""

import numpy as np

#: Samples kept per curve (its maximum and the ends always among them).
CURVE_POINTS = 400
#: Quantile points of a statistical family's ECDF.
ECDF_POINTS = 1000
PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22"]
#: The orbits of a one-model family: the palette without its red, which
#: would read as a failure beside the page's verdict colours.
CASE_PALETTE = [c for c in PALETTE if c != "#d62728"]


def thin(t, y, n=CURVE_POINTS):
    """Indices of at most n samples of a curve: evenly spaced, plus its
    maximum and both ends (so a thinned curve never hides its worst point)."""
    T = len(t)
    if T <= n:
        return np.arange(T)
    idx = np.unique(np.concatenate([np.linspace(0, T - 1, n - 2).astype(int), [0, T - 1],
                                    [int(np.nanargmax(np.where(np.isfinite(y), y, -np.inf)))]]))
    return idx


def bokeh_resources():
    """The one chart library's code, inlined: BokehJS core alone (1.27 MB;
    its widgets and tables bundles are left out: the page's controls are a
    few lines of its own script)."""
    from bokeh.resources import Resources
    # At "warn", BokehJS keeps its start-up chatter ("document idle") off
    # the console; a warning or an error still shows. Its own
    # Bokeh.set_log_level logs that it did, so the logger's level is set
    # directly.
    js = Resources(mode="inline", components=["bokeh"], log_level="warn").render_js()
    call = 'Bokeh.set_log_level("warn");'
    return js.replace(call, 'Bokeh.logger.set_level("warn");')   # (the browser tests see a console line)


#: How a threshold line is drawn, by its kind: a requirement (the model is
#: claimed valid within it) solid and dark, a regression ceiling (it only
#: catches change) dotted, in the ceiling's colour of the page.
THRESHOLD_STYLE = {"requirement": ("#222222", "solid", "requirement {v:g} %"),
                   "regression": ("#b8860b", "dotted", "regression ceiling {v:g} % (no claim)")}


def log_floor(curves):
    """The log scale's lower end: half the smallest error of any curve after
    its first sample (at t = 0 the model starts on the truth, and its error
    there is round-off, 1e-14 % or 0, which would stretch the axis over
    twelve empty decades)."""
    lows = [float(np.nanmin(c[4][1:][c[4][1:] > 0])) for c in curves if np.any(c[4][1:] > 0)]
    return 0.5 * min(lows) if lows else 1e-6


def curves(fam, curves, thresholds):
    """(lin, log) Bokeh figures of one family's curves: [(case_id, label,
    model, t_orbits, total %, radial %, along %, cross %, threshold %,
    its kind)],
    with a line at each distinct max-error threshold among ``thresholds``
    ([(value %, kind)]), a requirement and a regression ceiling drawn and
    labelled apart (THRESHOLD_STYLE).

    Each curve is named in the legend (its orbit or sweep point, and its
    model where the family has several); its hover gives the sample's own
    values (never the pointer's position): the case, the model, the time,
    the error and its components, and the margin to the case's threshold.
    A click on the legend hides a curve by muting it (drawn at zero alpha),
    so the legend and the page's case picker (which sets ``visible``)
    never undo each other; the page carries the muting over when the scale
    is switched. The log scale starts at the data (:func:`log_floor`)."""
    from bokeh.models import ColumnDataSource, CustomJS, HoverTool, Legend, LegendItem, Range1d
    from bokeh.plotting import figure
    models_ = list(dict.fromkeys(c[2] for c in curves))
    colour = {m: PALETTE[k % len(PALETTE)] for k, m in enumerate(models_)}
    dashes = ["solid", "dashed", "dotted", "dotdash", "dashdot"]
    figs = []
    sources = []
    for c in curves:
        t, tot, r, a, n = c[3:8]
        thr = float(c[8]) if len(c) > 8 else float("nan")
        limit = f"{thr:g} % " + ("regression ceiling" if len(c) > 9 and c[9] == "regression" else "requirement")
        k = len(t)
        sources.append(ColumnDataSource({"t": t.astype(np.float32), "total": tot.astype(np.float32),
                                         "radial": r.astype(np.float32), "along": a.astype(np.float32),
                                         "cross": n.astype(np.float32), "case": [c[1]] * k, "model": [c[2]] * k,
                                         "margin": (thr - tot).astype(np.float32), "limit": [limit] * k}))
    t_end = max(float(c[3][-1]) for c in curves)
    top = max([float(np.nanmax(c[4])) for c in curves if np.any(np.isfinite(c[4]))] + [v for v, _ in thresholds]
              + [1e-6])
    cases_ = list(dict.fromkeys(c[0].split("@")[0] for c in curves))
    for scale in ("lin", "log"):
        # The log figure starts hidden: BokehJS cannot measure a hidden
        # figure's data ranges (it warns on the console), so its ranges are set.
        extra = {"y_range": Range1d(log_floor(curves), 2.0 * top), "x_range": Range1d(0.0, t_end)} \
            if scale == "log" else {}
        n_legend = (len(models_) if len(models_) > 1 else 0) + len(cases_) + len(set(thresholds))
        rows = n_legend if n_legend <= 8 else -(-n_legend // 2)
        p = figure(height=300 + 19 * rows, sizing_mode="stretch_width",
                   y_axis_type="linear" if scale == "lin" else "log",
                   x_axis_label="time (orbits of the leader)", y_axis_label="error (% of separation)",
                   tools="pan,wheel_zoom,box_zoom,reset,save", active_scroll=None, name=f"fig|{fam}|{scale}",
                   visible=scale == "lin", **extra)
        by_model, by_case, drawn = {}, {}, []
        for c, src in zip(curves, sources):
            j = cases_.index(c[0].split("@")[0])
            # One model: each orbit its colour; several: each model its colour, each orbit its dash.
            col, dash = (CASE_PALETTE[j % len(CASE_PALETTE)], "solid") if len(models_) == 1 else \
                (colour[c[2]], dashes[j % len(dashes)])
            rr = p.line("t", "total", source=src, color=col, line_width=1.6, line_dash=dash,
                        muted_alpha=0.0, name=f"curve|{fam}|{c[0]}|{c[2]}|{c[1]}")
            drawn.append(rr)
            by_model.setdefault(c[2], []).append(rr)
            by_case.setdefault(c[0].split("@")[0], (c[1].split(": ", 1)[-1], []))[1].append(rr)
        # The models by colour (where there are several), each orbit or sweep
        # point of the family by its dash: a click hides a model's or an orbit's curves.
        # With several models an orbit's entry shows its dash in grey, never
        # one model's colour (a legend draws every renderer of its entry): its
        # renderer is an empty grey line, whose muting mutes the orbit's curves.
        def key(base, v, p=p):
            if len(models_) == 1:
                return v
            proxy = p.line([0.0], [np.nan], color="#666666", line_width=1.6, muted_alpha=0.0,
                           line_dash=dashes[cases_.index(base) % len(dashes)], name=f"orbit|{fam}|{base}")
            proxy.js_on_change("muted", CustomJS(args={"rs": v}, code="for (const r of rs) r.muted = cb_obj.muted"))
            return [proxy]
        items = ([LegendItem(label=m, renderers=by_model[m]) for m in models_] if len(models_) > 1 else []) \
            + [LegendItem(label=text, renderers=key(base, v)) for base, (text, v) in by_case.items()]
        thr_items = []
        for v, kind in sorted(set((float(v), kind) for v, kind in thresholds)):
            col, dash, text = THRESHOLD_STYLE.get(kind, THRESHOLD_STYLE["requirement"])
            tr = p.line([0.0, t_end], [v, v], color=col, line_dash=dash, line_width=1.6 if kind == "regression"
                        else 1.4, muted_alpha=0.0, name=f"threshold|{fam}|{kind}|{v!r}")
            thr_items.append(LegendItem(label=text.format(v=v), renderers=[tr]))
        all_items = items + thr_items
        legend = Legend(items=all_items, click_policy="mute", location="top_left",
                        ncols=1 if len(all_items) <= 8 else 2, label_text_font_size="8pt" if len(all_items) > 8
                        else "10pt", spacing=0, padding=4, glyph_width=26)
        p.add_layout(legend, "below")
        p.add_tools(HoverTool(tooltips=[("case", "@case"), ("model", "@model"), ("t", "@t{0.000} orbits"),
                                        ("error", "@total{0.0000} % of the separation"),
                                        ("radial, along, cross", "@radial{0.0000}, @along{0.0000}, "
                                         "@cross{0.0000} %"),
                                        ("margin", "@margin{+0.0000} points to its @limit")],
                              renderers=drawn))
        figs.append(p)
    return figs


def ecdf(f, errors, threshold):
    """(ECDF figure, tail figure) of a statistical family's max errors."""
    from bokeh.models import Span
    from bokeh.plotting import figure
    x = np.sort(np.where(np.isfinite(errors), errors, np.inf))
    n = len(x)
    q = np.unique(np.linspace(0, n - 1, min(n, ECDF_POINTS)).astype(int))
    xs, ys = x[q], (q + 1) / n
    finite = np.isfinite(xs)
    p = figure(height=260, sizing_mode="stretch_width", x_axis_label="max error over the run (% of separation)",
               y_axis_label="fraction of cases at or below", tools="pan,wheel_zoom,box_zoom,reset,save",
               name=f"ecdf|{f.name}")
    p.step(xs[finite], ys[finite], mode="after", line_width=2, legend_label=f"ECDF of {n:,} cases")
    p.add_layout(Span(location=threshold, dimension="height", line_color="#b00020", line_dash="dashed"))
    p.add_layout(Span(location=f.percentile / 100.0, dimension="width", line_color="#111", line_dash="dotted"))
    p.legend.location = "bottom_right"
    tail = figure(height=220, sizing_mode="stretch_width", y_axis_type="log",
                  x_axis_label="max error over the run (% of separation)", y_axis_label="fraction of cases above",
                  tools="pan,wheel_zoom,box_zoom,reset,save", name=f"tail|{f.name}")
    above = 1.0 - ys
    ok = finite & (above > 0)
    tail.step(xs[ok], above[ok], mode="after", line_width=2, color="#d62728")
    tail.add_layout(Span(location=threshold, dimension="height", line_color="#b00020", line_dash="dashed"))
    tail.add_layout(Span(location=max(1e-9, 1.0 - f.percentile / 100.0), dimension="width", line_color="#111",
                         line_dash="dotted"))
    return p, tail


#: Cases a statistical family's scatter of max error against its dispersed
#: inputs draws at most (every failing case among them first).
SCATTER_POINTS = 2000


def dispersed_inputs(man, family, ids, errors, passed):
    """{key: (values, max errors, passed)} of a dispersed family's cases,
    at most SCATTER_POINTS of them (the failing first), each case's drawn
    values recomputed from its case file and draw index (a draw depends on
    (seed, index) alone), so a summary-only run of 10^6 cases draws them
    too. A vector key gives its magnitude. {} when the case file is gone or
    changed since the run (its sha256 is the manifest's, or nothing)."""
    from vtxo_validate.cases.draws import _MC_ID, _parsed, is_draws
    from vtxo_validate.cases.registry import _file_cases
    files = [cf for cf in man.get("case_files", []) if isinstance(cf, dict)]
    draws = []
    for cf in files:
        try:
            got, _ = _file_cases(cf["path"], lazy=True)
        except Exception:  # noqa: BLE001 (a file gone or unreadable: nothing to draw)
            continue
        draws += [d for d in got if is_draws(d) and d.family == family and d.source_sha256 == cf["sha256"]]
    if not draws:
        return {}
    errors, passed = np.asarray(errors, dtype=float), np.asarray(passed, dtype=bool)
    order = np.concatenate([np.flatnonzero(~passed), np.flatnonzero(passed)])
    rng = np.random.default_rng(0)
    keep = order
    if len(order) > SCATTER_POINTS:
        # Half the points for failing cases (more when too few pass), the rest
        # a seeded sample of the passing ones: never more than either holds.
        bad_i, ok_i = np.flatnonzero(~passed), np.flatnonzero(passed)
        n_bad = min(len(bad_i), max(SCATTER_POINTS // 2, SCATTER_POINTS - len(ok_i)))
        keep = np.concatenate([bad_i[:n_bad], rng.choice(ok_i, min(len(ok_i), SCATTER_POINTS - n_bad),
                                                         replace=False)])
    by_prefix = {f"{d.family}-{o}": d for d in draws for o in d.orbits}
    # Each case's draw index, grouped by the case file that drew it: one
    # draw call a file (scipy's inverse CDFs built once, not per point).
    todo = {}
    for k in keep:
        m = _MC_ID.fullmatch(ids[int(k)])
        d = by_prefix.get(m["prefix"]) if m else None
        if d is not None:
            todo.setdefault(id(d), (d, []))[1].append((int(k), int(m["index"])))
    out = {}
    for d, ks in todo.values():
        disp = _parsed(d.source_file, d.text, d.suffix)[2]
        for (k, _), values in zip(ks, disp.draw([i for _, i in ks])):
            for key, v in values:
                x = float(np.linalg.norm(v)) if isinstance(v, tuple) else float(v)
                name = f"|{key}|" if isinstance(v, tuple) else key
                a = out.setdefault(name, ([], [], []))
                a[0].append(x)
                a[1].append(float(errors[k]))
                a[2].append(bool(passed[k]))
    return {k: tuple(np.asarray(x) for x in v) for k, v in out.items()}


def scatter(fname, key, xs, ys, ok, threshold):
    from bokeh.models import ColumnDataSource, HoverTool, Span
    from bokeh.plotting import figure
    p = figure(height=220, sizing_mode="stretch_width", x_axis_label=key, y_axis_label="max error (%)",
               tools="pan,wheel_zoom,box_zoom,reset,save", name=f"scatter|{fname}|{key}")
    for sel, colour, label in ((ok, "#1f77b4", "pass"), (~ok, "#d62728", "fail")):
        if sel.any():
            r = p.scatter(x="x", y="y", source=ColumnDataSource({"x": xs[sel].astype(np.float32),
                                                                 "y": ys[sel].astype(np.float32)}),
                          size=4, color=colour, alpha=0.6, legend_label=label)
            p.add_tools(HoverTool(renderers=[r], tooltips=[(key, "@x"), ("max error", "@y %")]))
    p.add_layout(Span(location=threshold, dimension="width", line_color="#b00020", line_dash="dashed"))
    p.legend.click_policy = "hide"
    return p




def covariance_figures(c, n_epochs=4):
    """(NEES figure, eigenvalue figure, [ellipse figures]) of a covariance
    group (:class:`vtxo_validate.verdicts.covariance.CovarianceStatistics`):
    the draws' average NEES against time with its chi-square band, the
    extreme eigenvalues of P^-1 S with the allowed band, and the truth's
    and the model's 3-sigma ellipses in the leader's radial/along-track
    plane at a few epochs, one small figure each (metres, about each one's
    mean)."""
    from bokeh.models import Band, ColumnDataSource, Span
    from bokeh.plotting import figure
    t = c.t_orbits
    u = c.used
    src = ColumnDataSource({"t": t[u], "nees": c.nees[u], "lo": c.nees_bounds[u, 0], "hi": c.nees_bounds[u, 1],
                            "emin": c.eig_min[u], "emax": c.eig_max[u], "inside": 100 * c.inside_3sigma[u]})
    p = figure(height=240, sizing_mode="stretch_width", y_axis_type="log", x_axis_label="time (orbits)",
               y_axis_label="average NEES", tools="pan,wheel_zoom,box_zoom,reset,save,hover",
               tooltips=[("t", "@t{0.000} orbits"), ("NEES", "@nees{0.000}"), ("band", "@lo{0.000}-@hi{0.000}"),
                         ("inside 3 sigma", "@inside{0.0} %")], name=f"nees|{c.name}")
    p.add_layout(Band(base="t", lower="lo", upper="hi", source=src, fill_alpha=0.25, fill_color="#2ca02c"))
    p.line("t", "nees", source=src, line_width=2, color="#1f77b4", legend_label="average NEES")
    p.add_layout(Span(location=3.0, dimension="width", line_color="#111", line_dash="dotted"))
    p.legend.location = "top_left"
    e = figure(height=220, sizing_mode="stretch_width", y_axis_type="log", x_axis_label="time (orbits)",
               y_axis_label="eigenvalues of P\u207b\u00b9S", tools="pan,wheel_zoom,box_zoom,reset,save",
               name=f"eig|{c.name}")
    e.line("t", "emax", source=src, color="#d62728", line_width=2, legend_label="largest (truth spreads more)")
    e.line("t", "emin", source=src, color="#9467bd", line_width=2, legend_label="smallest (truth spreads less)")
    r = c.settings.get("max_eigen_ratio")
    for v in ((r, 1.0 / r) if r else ()):
        e.add_layout(Span(location=v, dimension="width", line_color="#111", line_dash="dashed"))
    e.add_layout(Span(location=1.0, dimension="width", line_color="#111", line_dash="dotted"))
    e.legend.location = "top_left"
    idx = np.flatnonzero(u)
    pick = idx[np.unique(np.linspace(0, len(idx) - 1, min(n_epochs, len(idx))).round().astype(int))] \
        if len(idx) else []
    els = []
    ang = np.linspace(0, 2 * np.pi, 120)
    for k in pick:
        el = figure(height=260, width=260, match_aspect=True, x_axis_label="along-track (m)",
                    y_axis_label="radial (m)", title=f"{t[k]:.2f} orbits", tools="pan,wheel_zoom,reset,save",
                    name=f"ell|{c.name}|{int(k)}")
        for mat, colour, who, dash in ((c.truth_cov[k], "#111111", "truth", "solid"),
                                       (c.model_cov[k], "#d62728", "model", "dashed")):
            sub = mat[np.ix_([1, 0], [1, 0])]           # (along, radial) block of the RTN covariance
            w, V = np.linalg.eigh(sub)
            xy = V @ (np.sqrt(np.maximum(w, 0))[:, None] * np.stack([np.cos(ang), np.sin(ang)])) * 3000.0
            el.line(xy[0], xy[1], color=colour, line_dash=dash, line_width=1.8, legend_label=who)
        el.legend.location = "top_left"
        els.append(el)
    return p, e, els

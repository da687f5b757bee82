"""``vtxo-validate compare``: two runs side by side, and baseline regression.

``compare RUN_A RUN_B``: for the cases both runs hold, max and final error in
each and the difference (B - A), overlay figures of the error curves per
family, and the cases found in one run only. Writes ``compare.csv``,
``compare.md``, ``compare.html`` (the page: :mod:`vtxo_validate.verdicts.compare_page`)
and ``figures/<family>-compare.png`` into ``--out``.

``compare --baseline RUN``: each case's error curve against the committed
reference ``<baseline-dir>/<case_id>.csv`` (columns ``t_s, error_percent``
on the case grid). A curve that moved by more than the case's
``gate.baseline_tolerance_percent`` (percentage points, anywhere on the
grid), or whose grid changed, is a regression: the obtained curve is written
beside the reference as ``<case_id>.obtained.csv`` and the command exits 1.
``--update-baseline`` rewrites the references from the run, on purpose.
A case with no reference curve fails the check (exit 1, named); a check
that finds no reference at all is an error (exit 2): a regression gate over
zero curves has compared nothing.
"""

import csv
import io
from pathlib import Path

import numpy as np

from vtxo_validate.store import RunError, atomic_write_text, read_case_json, read_timeseries, write_csv
from vtxo_validate.terminal import count

COMPARE_COLUMNS = ["case_id", "family", "max_error_percent_a", "max_error_percent_b",
                   "max_error_diff", "final_error_percent_a", "final_error_percent_b",
                   "final_error_diff", "window_orbits", "differs"]
BASELINE_COLUMNS = ["t_s", "error_percent"]


def _has_series(man, case_id):
    return f"cases/{case_id}/timeseries.parquet" in man["files"]


#: What defines a case's question, as compare names it: two runs whose case
#: differs in one of these answer different questions, and are said to
#: before any number. (A changed separation or orbit is the what-if a
#: comparison is for: its numbers, in % of the separation, stay comparable.)
DEFINITION = (("orbits", "orbits", ""), ("sample_step_s", "sample step", " s"), ("truth", "truth", ""),
              ("epoch", "epoch", ""), ("model_options", "model options", ""))


def definition(run_dir, man, row):
    """A case's definition in one run: its orbits and span from the summary,
    and (where the run keeps case.json) its step, truth, epoch and model
    options, and its period."""
    cid = row["case_id"]
    d = {"orbits": float(row["orbits"]), "duration_s": float(row["duration_s"])}
    d["period_s"] = d["duration_s"] / d["orbits"] if d["orbits"] > 0 else float("nan")
    if f"cases/{cid}/case.json" in man["files"]:
        cj = read_case_json(run_dir, cid, man)
        truth = dict(cj.get("truth") or {})
        d.update(sample_step_s=cj["sample_step_s"], epoch=truth.pop("epoch_utc", None), truth=truth,
                 model_options=(cj.get("model") or {}).get("options") or {}, period_s=float(cj["period_s"]))
    return d


def _same(x, y):
    if isinstance(x, float) and isinstance(y, float):
        return x == y or abs(x - y) <= 1e-12 * max(abs(x), abs(y))
    return x == y


def _show(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def differences(da, db):
    """["orbits 2 -> 1", ...]: the keys of DEFINITION that both runs record
    and that differ."""
    out = []
    for key, label, unit in DEFINITION:
        if key in da and key in db and not _same(da[key], db[key]):
            out.append(f"{label} {_show(da[key])} -> {_show(db[key])}{unit}")
    return out


def _window(t, e, t_end):
    """(max, final) of an error curve over [0, t_end] (a NaN counts as the worst)."""
    k = t <= t_end * (1 + 1e-12)
    w = e[k]
    mx = float(np.nanmax(w)) if len(w) and not np.any(np.isnan(w)) else float("nan")
    return mx, (float(w[-1]) if len(w) else float("nan"))


def compare_runs(run_a, run_b, out, stream=None):
    """Compare two runs into ``out`` (see the module); a refused comparison
    leaves no folder it created."""
    from vtxo_validate.store import undo_new_dir
    with undo_new_dir(out):
        return _compare_runs(run_a, run_b, out, stream)


def _compare_runs(run_a, run_b, out, stream=None):
    import sys
    stream = stream or sys.stdout
    from vtxo_validate.store import check_output_dir
    check_output_dir(out, "--out")
    from vtxo_validate.verdicts.run import open_run
    ra, rb = open_run(run_a), open_run(run_b)
    ma_, sa, mb_, sb = ra.manifest, ra.summary_rows, rb.manifest, rb.summary_rows
    a = {r["case_id"]: r for r in sa}
    b = {r["case_id"]: r for r in sb}
    shared = [i for i in a if i in b]
    only_a = [i for i in a if i not in b]
    only_b = [i for i in b if i not in a]
    rows, series, defs = [], {}, {}
    from vtxo_validate.verdicts.compare_page import MAX_DRAWN
    for i in shared:
        da, db = definition(run_a, ma_, a[i]), definition(run_b, mb_, b[i])
        defs[i] = (da, db)
        ma, mb = float(a[i]["max_error_percent"]), float(b[i]["max_error_percent"])
        fa, fb = float(a[i]["final_error_percent"]), float(b[i]["final_error_percent"])
        diff = differences(da, db)
        t_end = min(da["duration_s"], db["duration_s"])
        window = t_end / da["period_s"]
        curves = _has_series(ma_, i) and _has_series(mb_, i)
        if diff and curves and da["duration_s"] != db["duration_s"]:
            # The numbers over the span both runs flew, never a shorter run read as an improvement.
            ta, tb = read_timeseries(run_a, i, ma_), read_timeseries(run_b, i, mb_)
            series[i] = (ta["t_s"].to_numpy(), ta["error_percent"].to_numpy(), tb["t_s"].to_numpy(),
                         tb["error_percent"].to_numpy())
            (ma, fa), (mb, fb) = _window(*series[i][:2], t_end), _window(*series[i][2:], t_end)
        elif da["duration_s"] != db["duration_s"]:
            ma = mb = fa = fb = float("nan")   # over different spans, with no curves to cut: not comparable
        rows.append({"case_id": i, "family": a[i]["family"], "max_error_percent_a": ma,
                     "max_error_percent_b": mb, "max_error_diff": mb - ma,
                     "final_error_percent_a": fa, "final_error_percent_b": fb,
                     "final_error_diff": fb - fa, "window_orbits": window, "differs": "; ".join(diff)})
    out = Path(out)
    write_csv(out / "compare.csv", COMPARE_COLUMNS, rows)
    figures = []
    fams = {}
    for r in rows:
        if _has_series(ma_, r["case_id"]) and _has_series(mb_, r["case_id"]):
            fams.setdefault(r["family"], []).append(r["case_id"])
    if fams:
        from vtxo_validate.plots import compare_figure
        for fam, ids in fams.items():
            figures.append(compare_figure(fam, ids, run_a, run_b, out / "figures",
                                          {i: defs[i][0]["period_s"] for i in ids}))
    differing = [r for r in rows if r["differs"]]

    def said(r):
        return (f"{r['case_id']}: {r['differs']}; compared over 0-{r['window_orbits']:.4g} orbits"
                + (" (the span both runs flew)" if np.isfinite(r["max_error_diff"]) else
                   ": the spans differ and the runs keep no curves to cut, so no number is compared"))
    md = [f"### vtxo-validate compare: A = `{run_a}`, B = `{run_b}`", "",
          f"{len(shared)} shared cases, {len(only_a)} only in A, {len(only_b)} only in B.", ""]
    if differing:
        md += [f"**Defined differently in A and B** ({len(differing)}): their numbers answer different "
               "questions.", ""] + [f"- `{r['case_id']}`: " + said(r)[len(r["case_id"]) + 2:] for r in differing] \
            + [""]
    if rows:
        md += ["| case | window (orbits) | max A (%) | max B (%) | B - A | final A (%) | final B (%) | B - A |",
               "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        md += [f"| `{r['case_id']}`{' (defined differently)' if r['differs'] else ''} | {r['window_orbits']:.4g} | "
               f"{r['max_error_percent_a']:.4f} | {r['max_error_percent_b']:.4f} | "
               f"{r['max_error_diff']:+.2e} | {r['final_error_percent_a']:.4f} | "
               f"{r['final_error_percent_b']:.4f} | {r['final_error_diff']:+.2e} |" for r in rows]
    for name, ids in (("only in A", only_a), ("only in B", only_b)):
        if ids:
            md += ["", f"**{name}** ({len(ids)}): " + ", ".join(f"`{i}`" for i in ids)]
    atomic_write_text(out / "compare.md", "\n".join(md) + "\n")
    from vtxo_validate.verdicts.compare_page import write_page
    moved = sorted(rows, key=lambda r: -abs(r["max_error_diff"]) if np.isfinite(r["max_error_diff"]) else -np.inf)
    for r in moved:
        if len(series) >= MAX_DRAWN and r["case_id"] not in series:
            continue
        if r["case_id"] not in series and _has_series(ma_, r["case_id"]) and _has_series(mb_, r["case_id"]):
            ta, tb = read_timeseries(run_a, r["case_id"], ma_), read_timeseries(run_b, r["case_id"], mb_)
            series[r["case_id"]] = (ta["t_s"].to_numpy(), ta["error_percent"].to_numpy(), tb["t_s"].to_numpy(),
                                    tb["error_percent"].to_numpy())
    write_page(out / "compare.html", run_a, run_b, rows, only_a, only_b, series,
               {i: d[0]["period_s"] for i, d in defs.items()})

    from vtxo_validate import terminal
    width = terminal.width(stream)
    if differing:
        for line in terminal.wrap(f"compare: {count(len(differing), 'case')} defined differently in A "
                                  "and B (their numbers answer different questions):", width):
            print(line, file=stream)
        for r in differing:
            for line in terminal.wrap(said(r), width, first="  ", rest="    "):
                print(line, file=stream)
    if rows:
        print(f"{'max A %':>9} {'max B %':>9} {'B - A':>10} {'orbits':>7}  case", file=stream)
        room = max(12, width - 41)
        for r in rows:
            cid = ("* " if r["differs"] else "") + r["case_id"]
            print(f"{r['max_error_percent_a']:9.4f} {r['max_error_percent_b']:9.4f} {r['max_error_diff']:+10.2e} "
                  f"{r['window_orbits']:7.4g}  {terminal.clip(cid, room)}", file=stream)
        if differing:
            for line in terminal.wrap("(* defined differently, above; max error over the orbits shown, final "
                                      "errors in compare.csv)", width):
                print(line, file=stream)
    for name, ids in (("only in A", only_a), ("only in B", only_b)):
        if ids:
            for line in terminal.wrap(f"{name} ({len(ids)}): {', '.join(ids)}", width):
                print(line, file=stream)
    print(f"compare: {len(shared)} shared cases, {len(only_a)} only in A, {len(only_b)} only in B; "
          f"tables and {count(len(figures), 'figure')} in {out}/, and the page "
          f"{(out / 'compare.html').resolve().as_uri()}", file=stream)
    return {"shared": shared, "only_a": only_a, "only_b": only_b, "rows": rows, "figures": figures}


def _curve_csv(t, e):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(BASELINE_COLUMNS)
    w.writerows((repr(float(x)), repr(float(y))) for x, y in zip(t, e))
    return buf.getvalue()


def read_baseline(path):
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
        if not rows or rows[0] != BASELINE_COLUMNS:
            raise ValueError(f"header is {rows[0] if rows else 'missing'}, expected {BASELINE_COLUMNS}")
        a = np.array(rows[1:], dtype=float)
        if a.ndim != 2 or a.shape[1] != 2 or not len(a):
            raise ValueError("expected rows of two numbers")
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if len(bad):  # a reference that is not a number compares as within any tolerance: refuse it
            k = int(bad[0])
            raise ValueError(f"line {k + 2} holds a non-finite value ({rows[k + 1][0]}, {rows[k + 1][1]}), "
                             f"{count(len(bad), 'line')} in all; a baseline is a finite curve")
    except (ValueError, UnicodeDecodeError, csv.Error) as exc:
        raise RunError(f"{path}: not a baseline curve ({exc}); rewrite it with "
                       "`vtxo-validate compare --baseline RUN --update-baseline`") from None
    return a[:, 0], a[:, 1]


def baseline_check(run_dir, baseline_dir, update=False, stream=None, out=None):
    """Returns (regressions, missing): lists of case ids. RunError on bad input.
    With ``out`` (a directory), the check's page ``<out>/baseline.html``
    too: the regressions first, each curve against its reference. A refused
    check leaves no folder it created."""
    from vtxo_validate.store import undo_new_dir
    with undo_new_dir(out if not update else None):
        return _baseline_check(run_dir, baseline_dir, update, stream, out)


def _baseline_check(run_dir, baseline_dir, update=False, stream=None, out=None):
    import sys
    stream = stream or sys.stdout
    if out is not None and not update:
        from vtxo_validate.store import check_output_dir
        out = check_output_dir(out, "--out")
    rows, series = [], {}
    from vtxo_validate.verdicts.run import open_run
    run = open_run(run_dir)
    man, summary = run.manifest, run.summary_rows
    ids = [r["case_id"] for r in summary]
    no_series = [i for i in ids if not _has_series(man, i)]
    if no_series:
        raise RunError(f"{run_dir}: no time series for {count(len(no_series), 'case')} (e.g. {no_series[0]}); "
                       "baselines compare error curves: re-run without --summary-only (a dispersed family keeps its "
                       "failing and worst draws' curves only: add --every-draw)")
    base = Path(baseline_dir)
    # It writes <case_id>.obtained.csv there on a regression, and the curves
    # with --update-baseline: never inside a run but in its baseline folder.
    from vtxo_validate.store import guard_output
    guard_output(base, "--baseline-dir", owns=("baseline",))
    cjs = {i: read_case_json(run_dir, i, man) for i in ids}
    tols = {i: cjs[i]["thresholds"].get("baseline_tolerance_percent") for i in ids}
    if update:
        from vtxo_validate.store import check_output_dir
        check_output_dir(base, "--baseline-dir", guard=False)  # guarded above
    if not update:
        no_tol = [i for i in ids if tols[i] is None]
        if no_tol:
            raise RunError(f"{count(len(no_tol), 'case')} without a tolerance (e.g. {no_tol[0]}): add "
                           "`baseline_tolerance_percent = <percentage points>` to [gate] in the case file")
    if not base.is_dir():
        raise RunError(f"--baseline-dir {base}: no such directory; give the folder of <case_id>.csv curves, "
                       "or create it with `vtxo-validate compare --baseline RUN --update-baseline`")
    regressions, missing = [], []
    for i in ids:
        ts = read_timeseries(run_dir, i, man)
        t, e = ts["t_s"].to_numpy(), ts["error_percent"].to_numpy()
        ref_p, got_p = base / f"{i}.csv", base / f"{i}.obtained.csv"
        if update:
            atomic_write_text(ref_p, _curve_csv(t, e))
            got_p.unlink(missing_ok=True)
            print(f"updated   {i}  ({len(t)} samples)", file=stream)
            continue
        if not ref_p.is_file():
            missing.append(i)
            print(f"no baseline  {i}  (add it with --update-baseline)", file=stream)
            continue
        tb, eb = read_baseline(ref_p)
        # Times are written with repr, so a reread grid is exact; 1e-6 of the
        # duration only forgives a grid rebuilt by other arithmetic.
        if len(tb) != len(t) or np.max(np.abs(tb - t)) > 1e-6 * max(1.0, float(t[-1])):
            why = f"grid changed ({len(tb)} samples to {tb[-1]:.1f} s -> {len(t)} to {t[-1]:.1f} s)"
            bad = True
        elif not np.all(np.isfinite(e)):
            # A NaN is never within a tolerance (nan > tol is false, and
            # argmax would stop at the first NaN): a non-finite curve regressed.
            k = int(np.flatnonzero(~np.isfinite(e))[0])
            why = (f"the error curve is not finite at {int(np.sum(~np.isfinite(e)))} of {len(e)} samples "
                   f"(first at t = {t[k]:.1f} s: {e[k]})")
            bad = True
        else:
            d = np.abs(e - eb)
            k = int(np.argmax(d))
            why = (f"max |change| {d[k]:.3e} pp at t = {t[k]:.1f} s "
                   f"({eb[k]:.6f} -> {e[k]:.6f} %), tolerance {tols[i]:g} pp")
            bad = not bool(d[k] <= tols[i])
        if bad:
            atomic_write_text(got_p, _curve_csv(t, e))
            regressions.append(i)
            print(f"REGRESSED {i}  {why}; obtained curve in {got_p}", file=stream)
        else:
            got_p.unlink(missing_ok=True)
            print(f"ok        {i}  {why}", file=stream)
        if out is not None:
            change = float(np.nanmax(np.abs(e - eb))) if len(tb) == len(t) else float("inf")
            rows.append({"case_id": i, "regressed": bad, "change": change, "tolerance": tols[i], "why": why})
            series[i] = (tb, eb, t, e)
    if not update:
        print(f"baseline: {len(ids) - len(regressions) - len(missing)} within tolerance, "
              f"{len(regressions)} regressed, {len(missing)} without baseline ({base}/)", file=stream)
        if len(missing) == len(ids):
            raise RunError(f"--baseline-dir {base}: no baseline curve for any of the run's {count(len(ids), 'case')}; "
                           "a regression check over zero curves cannot pass; write them with "
                           "`vtxo-validate compare --baseline RUN --update-baseline`")
        if out is not None:
            from vtxo_validate.verdicts.compare_page import write_baseline_page
            page = write_baseline_page(out / "baseline.html", run_dir, base, rows, missing, series,
                                       {i: float(cjs[i]["period_s"]) for i in ids})
            print(f"baseline: the page {page.resolve().as_uri()}", file=stream)
    return regressions, missing

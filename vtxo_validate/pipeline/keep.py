"""What a campaign keeps of its batches: each case's share of its batch's
compute time, a dispersed family's rejected and refused draws counted per
model, and the time series a dispersed family keeps (its failing draws and
its DRAW_SERIES_WORST worst per model, unless every draw is asked for)."""

from vtxo_validate.pipeline.limits import DRAW_SERIES_WORST


def share_time(results, seconds):
    """Each result's ``compute_s``: the batch's engine time shared among its
    cases by their samples (a batch is one array program)."""
    n = [len(r["t_s"]) for r in results]
    total = sum(n) or 1
    for r, k in zip(results, n):
        r["compute_s"] = seconds * k / total


def series_kept(results):
    """The indices of a dispersed batch's results whose time series are kept:
    every failing draw, and the DRAW_SERIES_WORST worst of each model (a
    NaN the worst). The family's own K worst are among the batches' K worst,
    and the campaign keeps those only (:func:`prune_series`)."""
    by_model = {}
    for k, r in enumerate(results):
        by_model.setdefault(r["case"].model, []).append(k)
    kept = {k for k, r in enumerate(results) if not r["passed"]}
    for ks in by_model.values():
        err = [results[k]["summary"]["max_error_percent"] for k in ks]
        order = sorted(range(len(ks)), key=lambda j: -(err[j] if err[j] == err[j] else float("inf")))
        kept |= {ks[j] for j in order[:DRAW_SERIES_WORST]}
    return kept



def count_rejections(f, draws, rejected):
    """Add one part's draws and rejections to its family's record ``f``:
    ``rejected`` and ``first_rejection`` count the draws left out for every
    model (an invalid case, a runaway size), ``refused[model]`` (``count``,
    ``first``) the draws one model refused, which leave its statistics
    only. A part written before refusals were per model holds pairs."""
    f["draws"] += draws
    for r in rejected:
        i, why, model = (*r, None)[:3]
        if model is None:
            f["rejected"] += 1
            if f["first_rejection"] is None:
                f["first_rejection"] = [i, why]
        else:
            m = f.setdefault("refused", {}).setdefault(model, {"count": 0, "first": None})
            m["count"] += 1
            if m["first"] is None:
                m["first"] = [i, why]


def prune_series(parts, files):
    """Keep, of each dispersed family and model, the case files of its
    failing draws and of its DRAW_SERIES_WORST worst (the batches kept their
    own worst): the others' entries leave ``files`` (the run's
    ``remove_stale`` then removes their folders). Returns {family@model:
    {"failing", "worst", "kept"}}: its failing draws, K, and the draws
    whose series are kept."""
    groups = {}
    for part in parts:
        fam = part.get("family")
        for cid, model, err, ok in part.get("series", []):
            groups.setdefault((fam, model), []).append((cid, err, ok))
    out_ = {}
    for (fam, model), rows in groups.items():
        worst = sorted(rows, key=lambda x: -(x[1] if x[1] == x[1] else float("inf")))[:DRAW_SERIES_WORST]
        keep = {c for c, _, ok in rows if not ok} | {c for c, _, _ in worst}
        for c, _, _ in rows:
            if c not in keep:
                for name in ("timeseries.parquet", "case.json"):
                    files.pop(f"cases/{c}/{name}", None)
        out_[f"{fam}@{model}"] = {"failing": sum(not ok for _, _, ok in rows), "worst": DRAW_SERIES_WORST,
                                  "kept": len(keep)}
    return out_

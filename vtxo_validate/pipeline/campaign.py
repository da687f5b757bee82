"""Campaigns: many cases, split into batches, run through an Executor, resumable.

A campaign is a list of cases cut into fixed batches (consecutive cases in
registry order, ``batch_size`` each). Each batch is one array program
(:func:`vtxo_validate.engine.run_batch`) and runs wherever the executor puts
it: in this process (``jobs = 1``), in a local process pool (``jobs > 1``),
or on a Dask cluster (any ``concurrent.futures.Executor``). The batch
membership never depends on the executor or on what is already done, so a
case's numbers are bit-identical however the campaign is run or resumed.

Results store (design.md) plus the campaign's own bookkeeping::

    <out>/.campaign/batch-<index>-<key>.json   one per finished batch: its
                                               summary rows and threshold checks
    <out>/checks.csv                           one row per threshold check
                                               (the gate reads it)

A batch is finished when its part file exists; the part file is written
atomically, and only after the batch's case files, so a killed campaign never
leaves a batch that looks finished but is not. ``<key>`` is a hash of the
batch's resolved inputs, the mode (summary-only or not) and a hash of the source,
so changed inputs or code are recomputed, never reused. ``manifest.json`` is
removed when a campaign starts and written when it ends: a run directory
without it is incomplete.
"""

import hashlib
import json
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path

from vtxo_validate.cases.draws import is_draws
from vtxo_validate.pipeline.comparator import check_rows, summary_row
from vtxo_validate.pipeline.engine import BATCH_SIZE
from vtxo_validate.pipeline.keep import count_rejections, prune_series, series_kept, share_time
from vtxo_validate.provenance import code_fingerprint
from vtxo_validate.store import (
    PARTS_DIR,
    RunError,
    atomic_write_text,
    check_columns,
    clear_temporaries,
    csv_writer,
    multi_model,
    sha256_hex,
    summary_columns,
    write_case,
)


def _case_inputs(c):
    d = c.to_json()
    d.pop("source_file")  # where the file lies does not change the numbers
    d.pop("description")
    return d




def batch_key(batch, summary_only, code, every_draw=False):
    h = hashlib.sha256()
    if is_draws(batch):  # the draws' identity: their cases are built from it, where they run
        h.update(json.dumps({**batch.identity(), "start": batch.start, "stop": batch.stop}, sort_keys=True).encode())
    else:
        h.update(json.dumps([_case_inputs(c) for c in batch], sort_keys=True).encode())
    h.update(f"|summary_only={bool(summary_only)}|code={code}".encode())
    if is_draws(batch) and every_draw:
        h.update(b"|every_draw")
    return h.hexdigest()[:16]


def plan(cases, batch_size=BATCH_SIZE):
    """Fixed batches: runs of consecutive cases, ``batch_size`` each, and
    each :class:`~vtxo_validate.cases.draws.Draws` cut into slices of
    ``batch_size`` cases (whole draws, each draw's orbits and models
    together). A batch never depends on what is done or where it runs."""
    if batch_size < 1:
        raise ValueError("batch_size must be >= 1")
    out, run = [], []
    for c in cases:
        if is_draws(c):
            out += [run[i:i + batch_size] for i in range(0, len(run), batch_size)]
            run = []
            out += c.slices(max(1, batch_size // c.per_draw))
        else:
            run.append(c)
    return out + [run[i:i + batch_size] for i in range(0, len(run), batch_size)]


def streams(cases):
    """Whether a campaign streams: it holds dispersed families built where they run."""
    return any(is_draws(c) for c in cases)


def _built(batch, max_steps):
    """(cases, rejected) of a batch: its cases, or its draws built here,
    a draw whose estimated work exceeds ``max_steps`` rejected with the rest."""
    if not is_draws(batch):
        return list(batch), []
    cases, rejected = batch.build()
    if max_steps is not None and cases:
        from vtxo_validate.errors import InputError
        from vtxo_validate.pipeline.limits import check_work
        ok, bad = [], set()
        for c in cases:
            try:
                check_work([c], max_steps)
                ok.append(c)
            except InputError as exc:
                if c.mc[0] not in bad:
                    rejected.append((c.mc[0], str(exc), None))
                bad.add(c.mc[0])
        cases = [c for c in ok if c.mc[0] not in bad]
        rejected.sort(key=lambda r: (r[0], "" if r[2] is None else r[2]))
    return cases, rejected


def compute_batch(batch, summary_only, write_to=None, keep=(), max_steps=None, covariance=None, every_draw=False):
    """Run one batch; the unit of work an executor receives (picklable in and out).

    ``batch`` is a list of cases or a Draws slice, whose cases are built
    here. Returns ``{"results": [...], "rejected": [(index, problem, model)]}``
    (``model`` None for a draw left out for every model),
    one result per case: ``row`` (summary.csv), ``checks``, ``record`` (its
    row of a streamed run's dataset, with the case's resolved thresholds)
    and, unless ``summary_only``, ``result`` (the arrays for the case files).
    With ``write_to`` (a run directory on a file system this worker shares,
    as a local pool does), the worker writes the case files itself, in
    parallel with the other workers, and returns their digests under
    ``files`` instead of the arrays (kept only for the case ids in ``keep``).
    ``covariance``: {group: prediction} of the batch's covariance groups
    ([gate.covariance]); their truth draws' moments are returned under
    ``moments`` (:mod:`vtxo_validate.pipeline.covariance`). A dispersed
    batch keeps the case files of its failing and worst draws only
    (:func:`series_kept`), unless ``every_draw``; each kept draw is listed
    under ``series`` as (case id, model, max error, passed).
    """
    from vtxo_validate.pipeline.dataset import summary_record
    from vtxo_validate.pipeline.engine import run_batch
    cases, rejected = _built(batch, max_steps)
    out = []
    t0 = time.perf_counter()
    results = run_batch(cases) if cases else []
    share_time(results, time.perf_counter() - t0)
    moments = {}
    if covariance:
        from vtxo_validate.pipeline.covariance import results_moments
        moments = results_moments(results, covariance)
    thin = is_draws(batch) and not every_draw and not summary_only
    kept = series_kept(results) if thin else set(range(len(results)))
    series = [[r["case"].case_id, r["case"].model, float(r["summary"]["max_error_percent"]), bool(r["passed"])]
              for k, r in enumerate(results) if k in kept] if thin else []   # what prune_series reads
    for k, r in enumerate(results):
        has = not summary_only and k in kept
        res = {"row": summary_row(r), "checks": check_rows(r), "result": r if has else None}
        res["record"] = summary_record(r["case"], res["row"], res["checks"])
        if write_to is not None and has:
            res["files"] = write_case(write_to, r)
            if r["case"].case_id not in keep:
                res["result"] = None
        out.append(res)
    return {"results": out, "rejected": rejected, "moments": moments, "series": series}


def progress_bar(total, enabled, stream=None):
    """A tqdm bar of cases on stderr (or ``stream``); silent unless enabled
    (see :func:`progress_default`)."""
    from tqdm import tqdm
    return tqdm(total=total, disable=not enabled, file=stream or sys.stderr, unit="case",
                dynamic_ncols=True, smoothing=0.1)


def progress_default():
    """On for a terminal, off in CI (the CI variable, set by GitHub and GitLab) or a pipe."""
    return sys.stderr.isatty() and not os.environ.get("CI")


def _part_path(out, index, key):
    return Path(out) / PARTS_DIR / f"batch-{index:06d}-{key}.json"


def _seal_part(part):
    """A part's text with its own sha256 (of the part without it) as its last key."""
    body = json.dumps(part, sort_keys=True)
    return json.dumps({**part, "sha256": sha256_hex(body.encode())}, sort_keys=True) + "\n"


def read_part(path):
    """A finished batch's part, or None when it is missing or damaged (its
    seal does not match: a flipped bit, a truncation, a hand edit), so that
    the batch is computed again rather than its rows trusted."""
    try:
        part = json.loads(Path(path).read_text(encoding="utf-8"))
        seal = part.pop("sha256")
        if sha256_hex(json.dumps(part, sort_keys=True).encode()) != seal:
            return None
        return part if all(k in part for k in ("rows", "files")) and ("checks" in part or "tables" in part) else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        return None


def run_campaign(cases, out, executor=None, workers=1, batch_size=BATCH_SIZE, summary_only=False,
                 progress=False, keep=(), on_result=None, max_steps=None, every_draw=False):
    """Run (or resume) a campaign into ``out``. Returns a dict of counts.

    ``executor``: a concurrent.futures.Executor, or None to run in this
    process. The results of the case ids in ``keep`` (the ones the figures
    draw) are handed to ``on_result(case_id, result)`` as their batch
    finishes. Finished batches of an earlier, interrupted campaign with the
    same inputs are kept and not recomputed. A campaign with dispersed
    families streams (:func:`streams`): its batches' rows go to the summary
    dataset (:mod:`vtxo_validate.pipeline.dataset`) as they finish, and
    nothing in this process grows with the number of cases.
    """
    from vtxo_validate.cases.draws import count
    from vtxo_validate.pipeline import dataset
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "manifest.json").unlink(missing_ok=True)  # incomplete until the end
    (out / "report.html").unlink(missing_ok=True)    # describes an earlier run
    clear_temporaries(out)  # what a killed run left under temporary names
    stream = streams(cases)
    code = code_fingerprint()
    batches = plan(cases, batch_size)
    keys = [batch_key(b, summary_only, code, every_draw) for b in batches]
    todo = [i for i, k in enumerate(keys) if not _finished(out, i, k)]
    reused = len(batches) - len(todo)
    bar = progress_bar(count(cases), progress)
    todo_set = set(todo)
    bar.update(sum(len(b) for i, b in enumerate(batches) if i not in todo_set))

    keep = set(keep)
    # The models' covariance predictions, once per covariance group, here.
    from vtxo_validate.pipeline import covariance as cov
    preds = cov.predictions(cases) if stream else {}

    def batch_preds(b):
        if not preds or not is_draws(b) or not b.centre[0].gate_covariance:
            return None
        names = {cov.group_name(cov.group_key(c)) for c in b.centre}
        return {n: preds[n] for n in names if n in preds}

    def finish(i, done):
        results = done["results"]
        files = {}
        for res in results:
            if "files" in res:
                files.update(res["files"])
            elif res["result"] is not None:
                files.update(write_case(out, res["result"]))
            if res["result"] is not None and res["row"]["case_id"] in keep and on_result is not None:
                on_result(res["row"]["case_id"], res["result"])
        part = {"batch": i, "key": keys[i], "code": code, "summary_only": bool(summary_only), "files": files}
        if stream:
            name = _part_path(out, i, keys[i]).stem
            part.update(tables=dataset.write_batch(out, name, [r["record"] for r in results],
                                                   [ch for r in results for ch in r["checks"]]),
                        cases=len(results), failed=sum(not r["row"]["passed"] for r in results),
                        draws=(batches[i].stop - batches[i].start) if is_draws(batches[i]) else 0,
                        family=batches[i].family if is_draws(batches[i]) else None,
                        rejected=[list(x) for x in done["rejected"]], rows=[r["row"] for r in results[:61]],
                        series=done.get("series", []))
            if done.get("moments"):
                part.update(covariance=dataset.write_moments(out, name, done["moments"]))
                files.update(part["covariance"])
        else:
            part.update(case_ids=[c.case_id for c in batches[i]], rows=[r["row"] for r in results],
                        checks=[ch for r in results for ch in r["checks"]])
        atomic_write_text(_part_path(out, i, keys[i]), _seal_part(part))
        bar.update(len(batches[i]))

    t0 = time.perf_counter()
    if executor is None:
        for i in todo:
            finish(i, compute_batch(batches[i], summary_only, max_steps=max_steps, covariance=batch_preds(batches[i]),
                                    every_draw=every_draw))
    else:
        # A local pool shares this file system: its workers write their own
        # case files. A cluster's workers may not: they send the arrays back.
        from concurrent.futures import ProcessPoolExecutor
        write_here = str(out) if isinstance(executor, ProcessPoolExecutor) else None
        # At most two batches in flight per worker: memory stays flat.
        pending, queue = {}, list(todo)
        queue.reverse()
        limit = max(1, 2 * workers)
        while queue or pending:
            while queue and len(pending) < limit:
                i = queue.pop()
                ids = set() if is_draws(batches[i]) else {c.case_id for c in batches[i]}
                pending[executor.submit(compute_batch, batches[i], summary_only, write_here,
                                        sorted(keep & ids), max_steps, batch_preds(batches[i]), every_draw)] = i
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for f in done:
                finish(pending.pop(f), f.result())
    compute_s = time.perf_counter() - t0
    bar.close()
    assemble = _assemble_stream if stream else _assemble
    stats = assemble(out, cases, keys, dataset)
    if stream and not summary_only and not every_draw:
        stats["series"] = prune_series(_parts(out, keys), stats["files"])
    if stream and preds:
        stats["covariance"] = {"predictions": cov.to_json(preds), "moments": stats.pop("moments")}
    stats.update(batches=len(batches), computed_batches=len(todo), reused_batches=reused, compute_s=compute_s,
                 parts=[_part_path(out, i, k).name for i, k in enumerate(keys)], stream=stream)
    return stats


def _finished(out, i, key):
    """Whether batch ``i`` is finished: its part is whole, and so is each
    summary dataset file it lists (a streamed batch whose file was lost or
    damaged is computed again)."""
    part = read_part(_part_path(out, i, key))
    if part is None:
        return False
    for rel, want in {**part.get("tables", {}), **part.get("covariance", {})}.items():
        try:
            if sha256_hex((Path(out) / rel).read_bytes()) != want:
                return False
        except OSError:
            return False
    return True


def _parts(out, keys):
    """Each finished part, in plan order, read once (streaming)."""
    for i, k in enumerate(keys):
        part = read_part(_part_path(out, i, k))
        if part is None:  # damaged while this run ran: its rows are not to be trusted
            raise RunError(f"{_part_path(out, i, k)}: a campaign part changed while the run ran; "
                           "re-run the same command (it recomputes that batch)")
        yield part


def _assemble(out, cases, keys, dataset):
    """summary.csv and checks.csv from the parts, in plan order, streaming."""
    n_fail, files, rows = 0, {}, []
    multi = multi_model(cases)
    with csv_writer(out / "summary.csv", summary_columns(multi)) as w_sum, \
            csv_writer(out / "checks.csv", check_columns(multi)) as w_chk:
        for part in _parts(out, keys):
            files.update(part["files"])
            for row in part["rows"]:
                w_sum(row)
                n_fail += not row["passed"]
                if len(rows) <= 60:
                    rows.append(row)
            for row in part["checks"]:
                w_chk(row)
    for name in ("summary.csv", "checks.csv"):
        files[name] = sha256_hex((out / name).read_bytes())
    return {"cases": len(cases), "failed": n_fail, "files": files, "first_rows": rows}


def _assemble_stream(out, cases, keys, dataset):
    """A streamed campaign's counts, per family and in all, from its parts;
    with at most CSV_MAX_ROWS cases, summary.csv and checks.csv from the
    dataset, and the case ids and thresholds the manifest records."""
    n, n_fail, files, rows, fams, tables, moments = 0, 0, {}, [], {}, [], []
    for part in _parts(out, keys):
        files.update(part["files"])
        files.update(part["tables"])
        files.update(part.get("covariance", {}))
        moments += sorted(part.get("covariance", {}))
        tables.append(sorted(part["tables"]))
        n += part["cases"]
        n_fail += part["failed"]
        rows += part["rows"][:max(0, 61 - len(rows))]
        if part["family"] is not None:
            count_rejections(fams.setdefault(part["family"], {"draws": 0, "rejected": 0, "first_rejection": None,
                                                              "refused": {}}), part["draws"], part["rejected"])
    ids, thresholds = None, None
    if n <= dataset.CSV_MAX_ROWS:
        multi = True
        ids, thresholds = [], {}
        with csv_writer(out / "summary.csv", summary_columns(multi)) as w_sum, \
                csv_writer(out / "checks.csv", check_columns(multi)) as w_chk:
            for s_rel, c_rel in ((t[1], t[0]) for t in tables):
                checks = {}
                for ch in dataset.read_rows(out, c_rel):
                    w_chk(ch)
                    checks.setdefault(ch["case_id"], []).append(ch)
                for r in dataset.read_rows(out, s_rel):
                    w_sum(r)
                    ids.append(r["case_id"])
                    thresholds[r["case_id"]] = {
                        "max_error_percent": r["threshold_percent"],
                        "final_error_percent": r["final_threshold_percent"],
                        "error_at": [[ch["t_s"], ch["threshold_percent"]] for ch in checks.get(r["case_id"], [])
                                     if ch["check"] == "error_at"]}
                    if r["percentile"] is not None:
                        thresholds[r["case_id"]].update(percentile=r["percentile"], confidence=r["confidence"])
                    if r.get("kind", "requirement") != "requirement":
                        thresholds[r["case_id"]]["kind"] = r["kind"]
        for name in ("summary.csv", "checks.csv"):
            files[name] = sha256_hex((out / name).read_bytes())
    return {"cases": n, "failed": n_fail, "files": files, "first_rows": rows, "families": fams,
            "case_ids": ids, "thresholds": thresholds, "tables": [t[1] for t in tables], "moments": moments}

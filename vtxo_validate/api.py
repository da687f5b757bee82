"""The Python API: load cases, run them, read a run back, gate it.

.. code-block:: python

    import vtxo_validate as vv
    cases = vv.load_cases()                      # the built-in registry
    run = vv.run(cases, out="results/x", jobs=2)  # the CLI's files, manifest included
    run.summary                                  # DataFrame, summary.csv's columns
    run.gate().passed                            # the verdict
    vv.open_run("results/x")                     # the same Run, read back and verified

The CLI is a thin layer over these functions. A run written here is complete
(``manifest.json`` with the digest of every file it vouches for), so
``vtxo-validate gate`` accepts it; ``out=None`` keeps everything in memory.
"""

from __future__ import annotations

import math
from pathlib import Path

from vtxo_validate.errors import InputError
from vtxo_validate.pipeline.limits import MAX_STEPS_PER_CASE, check_jobs, check_memory, check_work


def load_cases(path=None, ids=None, analysis=False, lazy=False):
    """The validated cases of a directory of case files (default: the
    built-in registry), optionally only the given ids, in registry order.

    Raises :class:`vtxo_validate.errors.RegistryError` listing every problem
    of every file. ``analysis=True`` returns the analysis families instead.
    ``lazy=True``: each dispersed family comes back as
    :class:`~vtxo_validate.cases.draws.Draws` (one per sweep point), whose
    cases are built where they run; :func:`run` then streams (what
    ``vtxo-validate run`` does, up to 10^7 cases a file).
    """
    from vtxo_validate.cases.registry import load_registry, select
    return select(load_registry(path, analysis=analysis, lazy=lazy), list(ids or []))


from vtxo_validate.verdicts.run import Check, DatasetRun, Run, Verdict, open_run  # noqa: E402, F401  (the API's)


def run(cases, out=None, *, jobs=None, scheduler=None, batch_size=None, summary_only=False,
        figures=True, progress=False, max_steps=MAX_STEPS_PER_CASE, selected=(), cases_dir=None, models=None,
        command=None, every_draw=False):
    """Run cases through truth, the linear model and the comparator.

    Parameters
    ----------
    cases : list of Case (from :func:`load_cases`)
    out : directory to write (the results layout of the README), or None to
        keep the run in memory. A directory is locked for the run, resumes an
        interrupted run of the same inputs, and afterwards holds this run's
        files only.
    jobs : local worker processes (default: the CPU count, or 1 for a small
        campaign, see :func:`auto_jobs`; always capped at the CPU count).
    scheduler : a Dask scheduler address; the batches run on that cluster.
    batch_size : cases per batch (default 100), the unit of work and resume.
    summary_only : write summary.csv and checks.csv only.
    every_draw : keep every dispersed draw's time series; by default a
        dispersed family keeps its summary, and the series of its failing
        draws and of its DRAW_SERIES_WORST (10) worst per model only.
    figures : draw the per-family figures (with ``out``, not summary-only).
    max_steps : refuse a case whose estimated truth steps exceed this.
    command : the command line that asked for the run, recorded in the
        manifest's settings (the report shows it); the CLI passes its own.
    models : model names (or "module:attribute") to run on every case in
        place of the case files' [model] names; each case then runs once per
        model (ids ``<case>`` for the paper's model, ``<case>@<model>``
        otherwise), the truth once per case.

    Returns a :class:`Run`.
    """
    from vtxo_validate.cases.draws import is_draws
    from vtxo_validate.pipeline.campaign import plan, run_campaign
    from vtxo_validate.pipeline.dataset import CSV_MAX_ROWS
    from vtxo_validate.pipeline.engine import BATCH_SIZE
    from vtxo_validate.pipeline.executors import make_executor
    from vtxo_validate.store import manifest, now_utc
    cases = list(cases)
    if not cases:
        raise InputError("no cases to run: give at least one (vv.load_cases() lists the registry)")
    eager_cov = sorted({c.family for c in cases if not is_draws(c) and c.gate_covariance})
    if eager_cov:
        # Its prediction is made about the family's nominal case, which only
        # the lazily loaded family carries: run nothing rather than skip the check.
        raise InputError(f"family {eager_cov[0]}: [gate.covariance] runs on a streamed family; load it with "
                         "vv.load_cases(path, lazy=True) (the CLI does)")
    if models is not None:
        from vtxo_validate.cases.variants import with_models
        if isinstance(models, str) or not models:
            raise InputError(f"models = {models!r}: give a non-empty list of model names")
        out_ = []
        for c in cases:  # the plain cases re-expanded together, each Draws on its own, in order
            if is_draws(c):
                out_.append(c.with_models(list(models)))
            elif out_ and isinstance(out_[-1], list):
                out_[-1].append(c)
            else:
                out_.append([c])
        cases = [y for x in out_ for y in (with_models(x, list(models)) if isinstance(x, list) else [x])]
    from vtxo_validate.cases.draws import count
    if any(is_draws(c) for c in cases) and not summary_only and count(cases) > CSV_MAX_ROWS:
        raise InputError(f"{count(cases):,} cases with dispersed families: a run of more than {CSV_MAX_ROWS:,} "
                         "streamed cases keeps its summary only; give --summary-only (API: summary_only=True), "
                         "or fewer [dispersion] samples")
    if not isinstance(max_steps, (int, float)) or isinstance(max_steps, bool) or not max_steps > 0 \
            or not math.isfinite(max_steps):
        raise InputError(f"max_steps = {max_steps!r}: give a positive number")
    check_work(cases, max_steps)
    jobs = check_jobs(jobs, cases, summary_only)
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int)
                                   or batch_size < 1):
        raise InputError(f"batch_size = {batch_size!r}: give a whole number >= 1")
    batch_size = batch_size or BATCH_SIZE
    check_memory(cases, batch_size)
    started = now_utc()
    if out is None:
        return _run_in_memory(cases, jobs, scheduler, batch_size, started)

    from vtxo_validate.store import prepare_out, remove_stale, run_lock, sha256_hex, write_manifest
    out = prepare_out(out)
    n_batches = len(plan(cases, batch_size))
    draw = figures and not summary_only
    fams = {}
    for c in cases:  # the families drawn: a dispersed family's picture is the report's CDF
        if not is_draws(c):
            fams.setdefault(c.family, []).append(c.case_id)
    draw = draw and bool(fams)
    with run_lock(out):
        executor, workers, close = make_executor(jobs, scheduler, n_batches=n_batches)
        drawer = None
        if draw:
            from vtxo_validate.figures_worker import FigureDrawer
            from vtxo_validate.pipeline.limits import cpu_count
            # A spawned drawer when the numerics run here and a CPU is free.
            drawer = FigureDrawer(out, fams, parallel=executor is None and not scheduler and cpu_count() >= 2)
        try:
            stats = run_campaign(cases, out, executor=executor, workers=workers, batch_size=batch_size,
                                 summary_only=summary_only, progress=progress,
                                 keep=drawer.keep if drawer else (),
                                 on_result=drawer.offer if drawer else None, max_steps=max_steps,
                                 every_draw=every_draw)
            figs = []
            files = dict(stats["files"])
            if drawer:
                from vtxo_validate.store import load_result
                figs = drawer.finish(lambda i: load_result(out, i, {"files": files}))
                for f in figs:
                    files[f] = sha256_hex((out / f).read_bytes())
        except BaseException as exc:
            _kill(executor)
            if drawer:
                drawer.abort()
            from vtxo_validate.pipeline.executors import lost_scheduler, lost_scheduler_error
            if scheduler and lost_scheduler(exc):
                raise lost_scheduler_error(scheduler) from None
            raise
        finally:
            _close_quietly(close, scheduler)
        written = {rel.split("/")[1] for rel in files if rel.startswith("cases/")}
        remove_stale(out, written, figs, set(stats["parts"]), keep_csv="summary.csv" in files)
        settings = {"command": command or "the Python API (vv.run)",
                    "cases_dir": str(Path(cases_dir).resolve()) if cases_dir else "built-in",
                    "selected": list(selected), "figures": figs,
                    "summary_only": bool(summary_only), "batch_size": batch_size,
                    "draw_series": "every draw" if every_draw else stats.get("series"),
                    "jobs_requested": jobs,
                    "executor": f"dask:{scheduler}" if scheduler else
                    ("in-process" if executor is None else f"process-pool:{workers}"),
                    "batches": stats["batches"], "computed_batches": stats["computed_batches"],
                    "reused_batches": stats["reused_batches"], "compute_s": round(stats["compute_s"], 3)}
        srcs = [c.centre[0] if is_draws(c) else c for c in cases]
        write_manifest(out / "manifest.json", manifest(srcs, started, now_utc(), settings, files,
                                                       stream=stats if stats["stream"] else None))
        _all_rejected(stats)
    r = open_run(out)
    r.stats = stats
    return r


def _all_rejected(stats):
    """A dispersed family whose every draw was rejected is an input error
    (exit 2) naming the first problem; the run's files stand as written."""
    from vtxo_validate.cases.dispersion import all_rejected
    for fam, f in (stats.get("families") or {}).items():
        if f["draws"] and f["rejected"] == f["draws"]:
            raise InputError(all_rejected(f"family {fam}", f["draws"], tuple(f["first_rejection"])))
        for model, m in (f.get("refused") or {}).items():
            # A model that refused every valid draw has no statistics: a gate over zero cases.
            if m["count"] >= f["draws"] - f["rejected"]:
                raise InputError(all_rejected(f"family {fam}, model {model}", f["draws"] - f["rejected"],
                                              tuple(m["first"])))


def _close_quietly(close, scheduler):
    """Close the executor; a cluster that is already gone cannot be closed
    cleanly, and that is no second error."""
    try:
        close()
    except Exception:
        if not scheduler:
            raise


def _kill(executor):
    """Stop a process pool's workers now (an interrupted run does not wait
    for the batches in flight)."""
    procs = getattr(executor, "_processes", None) or {}
    for p in list(procs.values()):
        try:
            p.kill()
        except (OSError, AttributeError):
            pass
    if procs:
        executor._killed = True  # close() must not wait for the killed workers
        executor.shutdown(wait=False, cancel_futures=True)


def _run_in_memory(cases, jobs, scheduler, batch_size, started):
    from concurrent.futures import FIRST_COMPLETED, wait

    from vtxo_validate.pipeline.campaign import compute_batch, plan
    from vtxo_validate.pipeline.executors import make_executor
    from vtxo_validate.store import manifest, now_utc
    batches = plan(cases, batch_size)
    executor, workers, close = make_executor(jobs, scheduler, n_batches=len(batches))
    done = {}
    try:
        if executor is None:
            for i, b in enumerate(batches):
                done[i] = compute_batch(b, False)["results"]
        else:
            pending = {executor.submit(compute_batch, b, False): i for i, b in enumerate(batches)}
            while pending:
                fin, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for f in fin:
                    done[pending.pop(f)] = f.result()["results"]
    except BaseException as exc:
        _kill(executor)
        from vtxo_validate.pipeline.executors import lost_scheduler
        if scheduler and lost_scheduler(exc):
            raise InputError(f"--scheduler {scheduler}: the Dask scheduler was lost mid-run; start it and its "
                             "workers again and run again (a run kept in memory saves no batches)") from None
        raise
    finally:
        _close_quietly(close, scheduler)
    rows, checks, results = [], {}, {}
    for i in range(len(batches)):
        for res in done[i]:
            cid = res["row"]["case_id"]
            rows.append(res["row"])
            checks[cid] = [{"check": ch["check"], "value": ch["value_percent"],
                            "threshold": ch["threshold_percent"], "t": ch["t_s"]} for ch in res["checks"]]
            results[cid] = res["result"]
    settings = {"in_memory": True, "batch_size": batch_size,
                "executor": "in-process" if executor is None else f"process-pool:{workers}"}
    man = manifest([r["case"] for r in results.values()], started, now_utc(), settings)
    r = Run(None, man, rows, checks, results)
    r.stats = {"cases": len(rows), "failed": sum(not x["passed"] for x in rows), "batches": len(batches),
               "computed_batches": len(batches), "reused_batches": 0, "compute_s": float("nan"),
               "first_rows": rows[:61]}
    return r


def budget(run_dir, out=None):
    """The error budget of a finished run (see :mod:`vtxo_validate.verdicts.budget`):
    a pandas DataFrame with budget.csv's columns (case_id, model, part,
    max_percent, final_percent); with ``out``, budget.csv and the figures
    are written there too."""
    import pandas as pd

    from vtxo_validate.verdicts.budget import COLUMNS, write_budget
    from vtxo_validate.verdicts.budget import budget as _budget
    rows = write_budget(run_dir, out)[1] if out is not None else _budget(run_dir)[1]
    return pd.DataFrame(rows, columns=COLUMNS)


def breakdown(cases, threshold_percent, *, models=None, directions=("case",), orbits=4.0, max_steps=1e8):
    """The breakdown separations (see :mod:`vtxo_validate.verdicts.breakdown`)
    of ``cases`` for ``models`` (default the paper's): a pandas DataFrame
    with breakdown.csv's columns."""
    import pandas as pd

    from vtxo_validate import models as zoo
    from vtxo_validate.verdicts.breakdown import COLUMNS
    from vtxo_validate.verdicts.breakdown import breakdown as _breakdown
    bases = list({c.base_case_id: c for c in cases}.values())
    if not bases:
        raise InputError("breakdown: no cases; give at least one")
    rows, _ = _breakdown(bases, list(models or [zoo.DEFAULT]), list(directions), threshold_percent, orbits,
                         max_steps=max_steps)
    return pd.DataFrame(rows, columns=COLUMNS)


def report(run_dir, out=None):
    """Write the report of a finished run (``RUN_DIR/report.html`` unless
    ``out`` names another file) and return its path: the page of
    :mod:`vtxo_validate.verdicts.page`, self-contained, written atomically.
    RunError for a missing or altered run."""
    from vtxo_validate.verdicts.report import write_report
    return write_report(run_dir, out)[0]


def compare(run_a, run_b, out="compare"):
    """Compare two finished runs, as ``vtxo-validate compare A B --out OUT``
    does: ``OUT/compare.csv``, ``compare.md``, the figures and the page
    ``compare.html`` (the cases that moved most first, each one's two error
    curves overlaid with their difference). Returns a pandas DataFrame of
    the shared cases' rows (max and final error in A and B, B - A), with
    ``.attrs`` holding ``only_a``, ``only_b`` and ``page``. RunError for a
    missing or altered run or an unusable ``out``."""
    import io

    import pandas as pd

    from vtxo_validate.verdicts.compare import compare_runs
    got = compare_runs(run_a, run_b, out, stream=io.StringIO())
    df = pd.DataFrame(got["rows"])
    df.attrs.update(only_a=list(got["only_a"]), only_b=list(got["only_b"]),
                    page=str(Path(out) / "compare.html"))
    return df


def baseline_check(run_dir, baseline_dir=None, out=None, update=False):
    """Check a run's error curves against the baseline curves (the committed
    ones shipped with the package unless ``baseline_dir`` names others), as
    ``vtxo-validate compare --baseline RUN`` does; with ``out``, the page
    ``OUT/baseline.html``; with ``update``, rewrite the baselines from the
    run. Returns (regressions, missing): lists of case ids (both empty when
    the check passes)."""
    import io

    from vtxo_validate._data import baseline_dir as shipped
    from vtxo_validate.verdicts.compare import baseline_check as check
    return check(run_dir, baseline_dir or shipped(), update=update, stream=io.StringIO(), out=out)


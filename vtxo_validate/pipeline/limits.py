"""What a campaign may ask for, checked before anything runs: the work of
each case (truth integrator steps), the memory of a batch, and the number
of local workers (the default, and what a user gives)."""

import math  # noqa: F401
import os

from vtxo_validate.errors import InputError

#: Largest estimated number of truth integrator steps per case (see
#: :func:`vtxo_validate.pipeline.engine.work_estimate`); about a minute of compute
#: for one case on one core. ``max_steps=`` / ``--max-steps`` raises it.
MAX_STEPS_PER_CASE = 2_000_000


#: For the default number of workers: a local pool costs about 1.0 s to
#: start and feed (spawn, numpy, heyoka, pyarrow), and a case costs about 4 us per
#: sample with its files written, 1.5 us summary-only (bench_command.py).
_WORKER_START_S = 1.0
_S_PER_SAMPLE = {False: 4e-6, True: 1.5e-6}


def _weighted(cases):
    """(case, how many cases it stands for) of a campaign: each case once,
    and each Draws' median cases (:mod:`vtxo_validate.cases.draws`) for its
    draws, what the up-front estimates look at."""
    from vtxo_validate.cases.draws import is_draws
    for c in cases:
        if is_draws(c):
            for m in c.centre:
                yield m, len(c) / c.per_draw
        else:
            yield c, 1


def auto_jobs(cases, summary_only=False):
    """The default number of local workers: the CPU count, or 1 when the
    campaign's estimated compute is under two worker start-ups, where a pool
    would cost more than it saves (about 280 four-orbit cases with files)."""
    work = sum(k * (c.duration_s / c.sample_step_s + 2) for c, k in _weighted(cases)) \
        * _S_PER_SAMPLE[bool(summary_only)]
    return 1 if work < 2 * _WORKER_START_S else cpu_count()


def check_jobs(jobs, cases=(), summary_only=False):
    if jobs is None:
        return auto_jobs(cases, summary_only)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError(f"jobs = {jobs!r}: give a whole number >= 1 (1 runs in this process)")
    return jobs


#: Peak memory of one batch, per sample of its longest case: the truth's
#: states (12 floats), the model's (6), the engine's curves and temporaries
#: (about 20): 320 bytes. A batch above MAX_BATCH_BYTES is refused.
_BYTES_PER_SAMPLE = 320
MAX_BATCH_BYTES = 4 * 2 ** 30


def check_memory(cases, batch_size):
    """Refuse a batch whose estimated peak memory exceeds MAX_BATCH_BYTES,
    with the estimate and the batch size that fits. A dispersed family is
    estimated on its draws: on a bound that holds for every draw
    (:meth:`vtxo_validate.cases.draws.Draws.max_samples`), not on its
    median, so a dispersed step or number of orbits cannot escape it."""
    from vtxo_validate.cases.draws import count, is_draws
    samples, why, where = 0.0, "", ""
    for c in cases:
        for n, drives in (c.max_samples() if is_draws(c) else [(c.duration_s / c.sample_step_s + 2, "")]):
            if n > samples:
                samples, why, where = n, drives, c.source_file
    per_case = samples * _BYTES_PER_SAMPLE
    need = min(batch_size, count(cases)) * per_case
    if need > MAX_BATCH_BYTES:
        fit = max(1, int(MAX_BATCH_BYTES // per_case))
        drawn = f" (the draws of {where}: {why})" if why else ""
        raise InputError(f"--batch-size {batch_size}: batches of cases with up to {samples:,.0f} samples{drawn} need "
                         f"about {need / 2 ** 30:.1f} GiB each, more than the {MAX_BATCH_BYTES / 2 ** 30:.0f} GiB "
                         f"limit; give --batch-size {fit} or less (API: batch_size=), or raise run.sample_step_s"
                         + (" or bound its distribution (truncnorm, uniform)" if why else ""))


def check_work(cases, max_steps=MAX_STEPS_PER_CASE):
    """Refuse, before anything runs, cases whose estimated work exceeds the
    limit; the message gives the estimate, the file and key, and the option
    that raises the limit."""
    from vtxo_validate import models
    from vtxo_validate.pipeline.engine import work_estimate
    bad = []
    for c, _ in _weighted(cases):
        w = work_estimate(c)
        if w["steps"] > max_steps:
            bad.append(f"{c.source_file}: case {c.case_id}: an estimated {w['steps']:.3g} truth integrator "
                       f"steps ({w['why']}) exceed the limit of {max_steps:.3g} per case; lower run.orbits"
                       + (" or the gains in [control]" if w["controlled"] else "")
                       + ", or raise the limit with --max-steps (API: max_steps=)")
        if c.model != models.DEFAULT:  # a model that counts its own steps (e.g. ode45's max_step_s)
            est = getattr(models.get(c.model_spec or c.model), "steps_estimate", None)
            m_steps = est(c.duration_s, c.model_options) if est else 0.0
            if m_steps > max_steps:
                bad.append(f"{c.source_file}: case {c.case_id}: model {c.model} would take at least "
                           f"{m_steps:.3g} steps ({c.duration_s:.3g} s at its max_step_s), more than the limit of "
                           f"{max_steps:.3g} per case; raise [model.{c.model}] max_step_s, or raise the limit with "
                           "--max-steps (API: max_steps=)")
    if bad:
        raise InputError("\n".join(bad))


def cpu_count():
    """CPUs this process may use (the affinity mask, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


#: A dispersed family keeps, besides its summary, the time series of its
#: failing draws and of its DRAW_SERIES_WORST worst draws per model (the ones
#: the report lists and a user reruns), unless asked for every draw
#: (``every_draw``, ``run --every-draw``): 3,000 draws x 2 models wrote 903 MB
#: that no page reads.
DRAW_SERIES_WORST = 10

#: What a run's files take on disk, for the note a large run prints before
#: it starts: a time series' sample is 19 float64 columns, 152 bytes raw
#: (Parquet measured 112 a sample on the registry's 2,541-sample cases and
#: 156 on 509-sample draws, whose footer weighs more), and a case.json and
#: the file's footer about 4 kB: an upper estimate, within 35 % on both.
SERIES_BYTES_PER_SAMPLE = 152
CASE_FILE_BYTES = 4_000
#: A run that will write more than this says so before it starts.
DISK_NOTE_BYTES = 100e6


def disk_estimate(cases, summary_only=False, every_draw=False):
    """(bytes, what) a run of ``cases`` will write in case files, before it
    runs: each kept case's samples (its duration over its step) at
    SERIES_BYTES_PER_SAMPLE. A dispersed family's draws count at their
    median case's samples: all of them with ``every_draw``, else its
    DRAW_SERIES_WORST worst per model (its failing draws come on top, and
    are not known before the run)."""
    if summary_only:
        return 0.0, "summaries only"
    from vtxo_validate.cases.draws import is_draws

    def one(c):
        return (c.duration_s / c.sample_step_s + 2) * SERIES_BYTES_PER_SAMPLE + CASE_FILE_BYTES
    total, n, draws = 0.0, 0, 0
    for c in cases:
        if is_draws(c):
            per = sum(one(x) for x in c.centre) / max(1, len(c.centre))
            k = len(c) if every_draw else min(len(c), DRAW_SERIES_WORST * len({x.model for x in c.centre}))
            total += k * per
            n += k
            draws += len(c)
        else:
            total += one(c)
            n += 1
    what = f"the time series of {n:,} cases at up to {SERIES_BYTES_PER_SAMPLE} bytes a sample"
    if draws and not every_draw:
        what += f", a dispersed family's failing and {DRAW_SERIES_WORST} worst draws only (plus any failing)"
    return total, what

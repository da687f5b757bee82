"""``vtxo-validate run --last-failed RUN`` (pytest's ``--lf``): exactly RUN's
failing cases, rerun from RUN's case files into a new directory.

A failing case is a case judged one by one that fails a check, or a draw of
a statistical family whose own checks fail; each is rerun as itself (its
model only, a draw alone, judged by its own thresholds). A covariance group
is not a case: a failing one is named with the command that reruns its
family."""

from pathlib import Path

from vtxo_validate.errors import InputError


def failing_ids(run):
    """The ids of a finished run's failing cases, in run order: the failing
    cases judged one by one, then each failing statistical family's failing
    draws."""
    v = run.gate()
    ids = list(v.failed_cases)
    for f in v.families:
        if not f.passed:
            got, _, ok, _ = run.family_cases(f.family, f.model)
            ids += [str(got[i]) for i in range(len(ok)) if not ok[i]]
    return ids, v


def last_failed(run_dir, out, case_ids, cases_opt, models_opt):
    """(cases to run, their --out, what to say): RUN's failing cases loaded
    from its case files (its manifest's ``cases_dir``), each variant exactly,
    for ``out`` (default ``RUN-last-failed``, never RUN itself)."""
    import shlex

    from vtxo_validate.cases.draws import is_draws
    from vtxo_validate.cases.registry import load_registry, select
    from vtxo_validate.cases.variants import with_models
    from vtxo_validate.models import DEFAULT
    from vtxo_validate.terminal import count
    for given, flag in ((case_ids, "CASE_ID"), (cases_opt, "--cases"), (models_opt, "--model")):
        if given:
            raise InputError(f"--last-failed takes its cases, case files and models from the run; drop {flag}")
    from vtxo_validate.verdicts.run import open_run
    run = open_run(run_dir)
    out = out or f"{str(run_dir).rstrip('/')}-last-failed"
    if Path(out).resolve() == Path(run_dir).resolve():
        raise InputError(f"--out {out}: is the run being rerun ({run_dir}); give a new directory")
    ids, v = failing_ids(run)
    where = (run.manifest.get("settings") or {}).get("cases_dir")
    cov = [c.name for c in v.covariance if not c.passed]
    cov_note = "".join(f"\ncovariance group {g} failed: it is its family's, not a case's; rerun the family with "
                       f"`vtxo-validate run --cases {shlex.quote(str(where))}`" for g in cov) if cov else ""
    if not ids:
        return [], out, f"--last-failed {run_dir}: no failing case to rerun ({v.word}: {v.text}){cov_note}"
    cases_dir = None if where in (None, "built-in") else where
    if cases_dir is not None and not Path(cases_dir).is_dir():
        raise InputError(f"--last-failed {run_dir}: its case files' folder {cases_dir} is gone; restore it, or "
                         "rerun the cases by id with --cases")
    models = sorted({i.split("@", 1)[1] if "@" in i else DEFAULT for i in ids})
    # The failing cases' base cases first (so a model is never applied to a family it cannot fly), then each
    # failing model over them, then each failing variant exactly.
    bases = list(dict.fromkeys(i.split("@", 1)[0] for i in ids))
    loaded = select(load_registry(cases_dir, lazy=True), bases)
    expanded, plain = [], []
    for c in loaded:   # each model a failing case ran, with the files' own options and gates for it
        if is_draws(c):
            expanded += with_models(plain, models) if plain else []
            plain = []
            expanded.append(c.with_models(models))
        else:
            plain.append(c)
    expanded += with_models(plain, models) if plain else []
    picked = select(expanded, ids, exact=True)
    return picked, out, (f"--last-failed {run_dir}: rerunning its {count(len(ids), 'failing case')} exactly "
                         f"({', '.join(ids[:5])}{', ...' if len(ids) > 5 else ''}) into {out}/{cov_note}")

"""pytest plugin (entry point ``pytest11``): case files as tests.

``pytest cases/`` (or ``pytest --vtxo-cases DIR``) collects one test item
per case of every case file, runs the file's cases as one batch through
truth, the linear model and the comparator, and fails an item with its
threshold message. A team gates CI with the pytest it already runs, and
pytest's own ``--junitxml`` gives the JUnit report.

Every ``*.toml`` under a collected directory is a case file, except the
configuration files of known tools (``pyproject.toml``, ``ruff.toml`` and
the like, :data:`NOT_CASE_FILES`): it is either collected or a collection
error that lists every problem, as ``vtxo-validate run`` reports them. A
malformed file is never skipped in silence.
"""

from pathlib import Path

import pytest


def pytest_addoption(parser):
    g = parser.getgroup("vtxo-validate")
    g.addoption("--vtxo-cases", metavar="DIR", action="append", default=[],
                help="collect the case files of DIR as tests (repeatable)")


def pytest_configure(config):
    for d in config.getoption("vtxo_cases"):
        if not Path(d).is_dir():
            raise pytest.UsageError(f"--vtxo-cases {d}: no such directory; "
                                    "give a directory of *.toml case files")


def pytest_collection_modifyitems(session, config, items):
    """Add the items of every --vtxo-cases directory not already collected,
    then make one item of each statistical family and model variant across
    every collected file (the grouping of ``vtxo-validate gate``), refusing
    a family whose files disagree on its gate."""
    have = {str(getattr(i, "path", "")) for i in items}
    for d in config.getoption("vtxo_cases"):
        for f in sorted(Path(d).resolve().glob("*.toml")):
            if str(f) in have or not _looks_like_case_file(f):
                continue
            cf = CaseFile.from_parent(session, path=f)
            try:
                items.extend(cf.collect())
            except CaseFileError as exc:
                raise pytest.UsageError(f"bad case file {f}:\n{exc}") from None
    _merge_families(items)


def _merge_families(items):
    from vtxo_validate.cases.registry import gate_conflicts
    from vtxo_validate.verdicts.statistics import groups, ordinal
    fam_items = [i for i in items if isinstance(i, FamilyItem)]
    cases = [c for i in items if isinstance(i, (CaseItem, FamilyItem)) for _, c in i.members]
    problems = gate_conflicts(cases)
    if problems:
        raise pytest.UsageError("\n".join(problems))
    if not fam_items:
        return
    members = [m for i in fam_items for m in i.members]
    g = groups([c.family for _, c in members], [c.model for _, c in members],
               [c.gate_percentile for _, c in members], [c.gate_confidence for _, c in members])
    keep = []
    for (fam, model), (pct, _, rows) in g.items():
        first = next(i for i in fam_items if i.members[0][1].family == fam
                     and (model is None or i.members[0][1].model == model))
        name = fam if model is None else f"{fam}@{model}"
        item = FamilyItem.from_parent(first.parent, name=f"{name} ({ordinal(pct)} percentile)",
                                      members=[members[r] for r in rows], model=model)
        keep.append((first, item))
    firsts = {id(f): it for f, it in keep}
    out = []
    for i in items:
        if isinstance(i, FamilyItem):
            if id(i) in firsts:
                out.append(firsts.pop(id(i)))
            continue
        out.append(i)
    out += list(firsts.values())
    items[:] = out


#: TOML files of other tools, never taken for case files.
NOT_CASE_FILES = {"pyproject.toml", "ruff.toml", ".ruff.toml", "uv.toml", "pixi.toml", "tox.toml",
                  "Cargo.toml", "poetry.toml", "pdm.toml", ".taplo.toml", "taplo.toml", "mypy.toml"}


def _looks_like_case_file(path):
    return path.suffix == ".toml" and path.name not in NOT_CASE_FILES


def pytest_collect_file(file_path, parent):
    if _looks_like_case_file(file_path):
        return CaseFile.from_parent(parent, path=file_path)
    return None


class CaseFileError(Exception):
    pass


class ThresholdFailure(Exception):
    pass


class CaseFile(pytest.File):
    """One case file: its cases are the items, run together on first use."""

    def collect(self):
        from vtxo_validate.cases.registry import _file_cases
        cases, problems = _file_cases(self.path)
        if problems:
            raise CaseFileError("\n".join(problems))
        cases = [c for c in cases if c.analysis is None]  # analysis families are not gated
        self._cases = cases
        self._results = None
        families = {}
        for c in cases:
            if c.gate_percentile is None:
                yield CaseItem.from_parent(self, name=c.case_id, case=c)
            else:  # a statistical family ([gate] percentile) is one item: its statistics are the verdict
                families.setdefault((c.family, c.model), []).append((self, c))
        # Provisional: pytest_collection_modifyitems makes one item per family
        # and model variant across every collected file.
        for (fam, model), members in families.items():
            yield FamilyItem.from_parent(self, name=f"{fam}@{model}", members=members, model=model)
        # One item per covariance group ([gate.covariance]) of the file.
        from vtxo_validate.pipeline.covariance import group_key, group_name
        for g in dict.fromkeys(group_name(group_key(c)) for c in cases if c.gate_covariance):
            yield CovarianceItem.from_parent(self, name=f"{g} (covariance)", group=g)

    def results(self):
        if self._results is None:
            from vtxo_validate.pipeline.engine import run_cases
            self._results = {r["case"].case_id: r for r in run_cases(self._cases)}
        return self._results

    def repr_failure(self, excinfo):
        if excinfo.errisinstance(CaseFileError):
            return f"bad case file {self.path}:\n{excinfo.value}"
        return super().repr_failure(excinfo)


class _Item(pytest.Item):
    """A gated item: a threshold failure is reported as its one line."""

    def repr_failure(self, excinfo):
        if excinfo.errisinstance(ThresholdFailure):
            return str(excinfo.value)
        return super().repr_failure(excinfo)


class CaseItem(_Item):
    def __init__(self, *, case, **kw):
        super().__init__(**kw)
        self.case = case

    @property
    def members(self):
        return [(self.parent, self.case)]

    def runtest(self):
        from vtxo_validate.pipeline.comparator import describe_check, passes
        r = self.parent.results()[self.case.case_id]
        bad = [describe_check(name, t, v, thr) for name, t, v, thr in r["checks"] if not passes(v, thr)]
        self.user_properties.append(("max_error_percent", r["summary"]["max_error_percent"]))
        self.user_properties.append(("kind", self.case.gate_kind))
        if bad:
            what = "over its regression ceiling: " if self.case.gate_kind == "regression" else ""
            raise ThresholdFailure(f"{self.case.case_id}: {what}" + "; ".join(bad))

    def reportinfo(self):
        ceiling = " (a regression ceiling, no claim of validity)" if self.case.gate_kind == "regression" else ""
        return self.path, None, f"vtxo case {self.case.case_id}{ceiling}"


def pytest_report_teststatus(report, config):
    """A case within a regression ceiling reads as such, never as a plain
    pass: ``c`` in the progress line and ``CEILING`` under -v (it counts
    as passed, and pytest's summary says so: "N passed")."""
    if report.when == "call" and report.passed and ("kind", "regression") in report.user_properties:
        return "passed", "c", ("CEILING", {"yellow": True})
    return None


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """pytest's "N passed" counts a case, family or covariance group within
    a regression ceiling as passed: say how many of them claim nothing, in
    the words every surface uses."""
    held = [r for r in terminalreporter.stats.get("passed", [])
            if r.when == "call" and ("kind", "regression") in r.user_properties]
    if held:
        n = len(held)
        terminalreporter.write_line(f"vtxo-validate: of the passed, {n:,} within "
                                    f"{'a regression ceiling' if n == 1 else 'regression ceilings'} "
                                    "(no claim of validity)", yellow=True)


class FamilyItem(_Item):
    """A statistical family (or one model variant of it): its cases judged
    together (:mod:`vtxo_validate.verdicts.statistics`), from every file of
    the family that pytest collected. ``members``: (case file, case)."""

    def __init__(self, *, members, model, **kw):
        super().__init__(**kw)
        self.members = members
        self.model = model  # None for a family of one model

    def runtest(self):
        from vtxo_validate.pipeline.comparator import passes
        from vtxo_validate.verdicts.statistics import family_statistics
        c0 = self.members[0][1]
        rs = [f.results()[c.case_id] for f, c in self.members]
        st = family_statistics(c0.family, c0.gate_percentile, c0.gate_confidence,
                               [c.case_id for _, c in self.members],
                               [all(passes(v, thr) for _, _, v, thr in r["checks"]) for r in rs],
                               [float(r["summary"]["max_error_percent"]) for r in rs], self.model)
        self.user_properties.append(("pass_fraction", st.fraction))
        self.user_properties.append(("kind", c0.gate_kind))   # a ceiling family reads CEILING, as gate says
        if not st.passed:
            what = "over its regression ceiling: " if c0.gate_kind == "regression" else ""
            raise ThresholdFailure(f"{st.name}: {what}{st.description}")

    def reportinfo(self):
        c0 = self.members[0][1]
        return self.path, None, f"vtxo family {c0.family if self.model is None else f'{c0.family}@{self.model}'}"


class CovarianceItem(_Item):
    """A covariance group ([gate.covariance]): the model's propagated
    covariance about the file's nominal case against the spread of the
    file's truth draws (:mod:`vtxo_validate.verdicts.covariance`), as
    ``vtxo-validate gate`` judges it."""

    def __init__(self, *, group, **kw):
        super().__init__(**kw)
        self.group = group

    @property
    def members(self):
        return []

    def runtest(self):
        from vtxo_validate.cases.registry import _file_cases
        from vtxo_validate.pipeline import covariance as cov
        from vtxo_validate.verdicts.covariance import statistics
        lazy, _ = _file_cases(self.path, lazy=True)   # the family's nominal case, where the prediction is made
        preds = {k: v for k, v in cov.predictions(lazy).items() if k == self.group}
        moments = cov.results_moments(list(self.parent.results().values()), preds)
        st = statistics(preds[self.group], moments[self.group])
        self.user_properties.append(("nees_share", st.nees_share))
        self.user_properties.append(("kind", st.kind))   # a ceiling family's group reads CEILING, as gate says
        if not st.passed:
            what = " (over its regression ceiling)" if st.kind == "regression" else ""
            raise ThresholdFailure(f"{st.name}: covariance INCONSISTENT{what}: {st.why}; {st.description}")

    def reportinfo(self):
        return self.path, None, f"vtxo covariance {self.group}"

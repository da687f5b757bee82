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
    """Add the items of every --vtxo-cases directory not already collected."""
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
                families.setdefault(c.family, []).append(c)
        for fam, members in families.items():
            yield FamilyItem.from_parent(self, name=f"{fam} (percentile {members[0].gate_percentile:g})",
                                         cases=members)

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

    def runtest(self):
        from vtxo_validate.pipeline.comparator import describe_check, passes
        r = self.parent.results()[self.case.case_id]
        bad = [describe_check(name, t, v, thr) for name, t, v, thr in r["checks"] if not passes(v, thr)]
        self.user_properties.append(("max_error_percent", r["summary"]["max_error_percent"]))
        if bad:
            raise ThresholdFailure(f"{self.case.case_id}: " + "; ".join(bad))

    def reportinfo(self):
        return self.path, None, f"vtxo case {self.case.case_id}"


class FamilyItem(_Item):
    """A statistical family: its cases judged together
    (:mod:`vtxo_validate.verdicts.statistics`)."""

    def __init__(self, *, cases, **kw):
        super().__init__(**kw)
        self.cases = cases

    def runtest(self):
        from vtxo_validate.pipeline.comparator import passes
        from vtxo_validate.verdicts.statistics import family_statistics
        res = self.parent.results()
        c0 = self.cases[0]
        rs = [res[c.case_id] for c in self.cases]
        st = family_statistics(c0.family, c0.gate_percentile, c0.gate_confidence, [c.case_id for c in self.cases],
                               [all(passes(v, thr) for _, _, v, thr in r["checks"]) for r in rs],
                               [float(r["summary"]["max_error_percent"]) for r in rs])
        self.user_properties.append(("pass_fraction", st.fraction))
        if not st.passed:
            raise ThresholdFailure(f"{c0.family}: {st.description}")

    def reportinfo(self):
        return self.path, None, f"vtxo family {self.cases[0].family}"

"""The small faults of issue 31, item 11, each with the test that failed
before its fix."""

import hashlib
import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vtxo_validate.cli import main
from vtxo_validate.pipeline import dataset
from vtxo_validate.store.manifest import SEAL, write_manifest

from .campaign_cases import PAIR, write_cases
from .test_dispersion import DISP, _file


def _reseal(run, rel):
    """The manifest resealed over a file altered by hand: its digests and its
    own seal agree again, as an adversary would leave them."""
    m = json.loads((run / "manifest.json").read_text())
    m.pop(SEAL)
    m["files"][rel] = hashlib.sha256((run / rel).read_bytes()).hexdigest()
    write_manifest(run / "manifest.json", m)


@pytest.fixture
def dataset_run(tmp_path, monkeypatch):
    """A streamed run read by columns (past CSV_MAX_ROWS, lowered here)."""
    monkeypatch.setattr(dataset, "CSV_MAX_ROWS", 5)
    d = _file(tmp_path, DISP, extra="percentile = 50")
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--summary-only", "--no-progress"]) == 0
    return out


@pytest.mark.parametrize("column", ["max_error_percent", "percentile"])
def test_a_resealed_file_whose_column_has_the_wrong_type_is_exit_2_naming_it(dataset_run, capsys, column):
    rel = "summary/" + sorted(p.name for p in (dataset_run / "summary").iterdir())[0]
    t = pq.read_table(dataset_run / rel)
    t = t.set_column(t.schema.get_field_index(column), column, pa.array(["abc"] * t.num_rows))
    pq.write_table(t, dataset_run / rel)
    _reseal(dataset_run, rel)
    assert main(["gate", str(dataset_run)]) == 2          # it was a numpy TypeError, exit 3
    err = capsys.readouterr().err
    assert rel in err and f"column {column!r} holds string, not numbers" in err


def test_permuted_summary_rows_are_blamed_on_the_summary(dataset_run, capsys):
    rel = "summary/" + sorted(p.name for p in (dataset_run / "summary").iterdir())[0]
    t = pq.read_table(dataset_run / rel)
    pq.write_table(t.take(pa.array(list(range(t.num_rows))[::-1])), dataset_run / rel)
    _reseal(dataset_run, rel)
    assert main(["gate", str(dataset_run)]) == 2
    err = capsys.readouterr().err
    assert rel in err and "the summary's rows are altered (out of run order" in err
    assert "checks are out of order" not in err


def test_permuted_summary_csv_rows_are_blamed_on_the_summary(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--no-figures"])
    lines = (out / "summary.csv").read_text().splitlines(True)
    (out / "summary.csv").write_text(lines[0] + "".join(lines[1:][::-1]))
    _reseal(out, "summary.csv")
    assert main(["gate", str(out)]) == 2
    assert "summary.csv: its rows are out of the run's order (line 2 holds pair-gto-tight" in capsys.readouterr().err


def test_labels_print_the_digits_that_tell_the_parameter():
    from vtxo_validate.verdicts.gate import covariance_label
    from vtxo_validate.verdicts.statistics import ordinal

    class C:
        settings = {"nees_confidence": 0.9999999999, "max_eigen_ratio": 1.0000001}
    label = covariance_label(C)
    assert "NEES at 99.99999999 %" in label and "eigenvalues within 1.0000001x" in label   # "100 %", "1x"
    assert ordinal(99.99999) == "99.99999th" and ordinal(90.0) == "90th"


def test_the_checkers_hint_for_max_eigen_ratio_gives_a_value_it_accepts(tmp_path, capsys):
    from .test_covariance import _bounded
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(_bounded(samples=20, extra_gate='max_eigen_ratio = "two"\n'))
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "write it as e.g. `max_eigen_ratio = 2.0`" in err, err
    (d / "cov.toml").write_text(_bounded(samples=20, extra_gate="max_eigen_ratio = 2.0\n"))
    assert main(["cases", "--cases", str(d)]) == 0


def test_a_refused_compare_baseline_out_leaves_no_empty_folder(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--summary-only"])
    page = tmp_path / "page"
    assert main(["compare", "--baseline", str(out), "--out", str(page)]) == 2     # no curves: refused
    assert not page.exists()
    other = tmp_path / "cmp"
    assert main(["compare", str(out), str(tmp_path / "missing"), "--out", str(other)]) == 2
    assert not other.exists()

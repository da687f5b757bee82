"""Several models in one campaign: selection from case files, the CLI and
the API; one truth per case; per-model gates; the results layout, gate,
compare, baselines, report and pytest plugin with model variants; a user's
model from a package or a module:attribute."""

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.pipeline import engine

from .campaign_cases import write_cases

EXAMPLE = Path(__file__).resolve().parent / "example_model"
PAIR = """\
family = "pair"
description = "an eccentric inclined orbit, skew offset, several models"
[formation]
separation_km = [0.06, -0.05, 0.055]
[run]
orbits = 2
sample_step_s = 120.0
[gate]
max_error_percent = 5.0
baseline_tolerance_percent = 1e-9
[gate.model.hcw]
max_error_percent = 500.0
[model]
names = ["calhoun-shah", "hcw", "yamanaka-ankersen", "calhoun-shah-ode45"]
[model.calhoun-shah-ode45]
rel_tol = 1e-6
[[orbit]]
name = "heo"
perigee_radius_km = 7100.0
apogee_radius_km = 30000.0
inc_deg = 28.5
raan_deg = 40.0
aop_deg = 70.0
ta_deg = 20.0
[[orbit]]
name = "leo"
sma_km = 7000.0
ecc = 0.001
inc_deg = 51.6
raan_deg = 10.0
aop_deg = 20.0
ta_deg = 30.0
"""


def test_a_case_file_selects_models_options_and_gates(tmp_path):
    cases = vv.load_cases(write_cases(tmp_path / "c", pair=PAIR))
    ids = [c.case_id for c in cases]
    assert ids[:4] == ["pair-heo", "pair-heo@hcw", "pair-heo@yamanaka-ankersen", "pair-heo@calhoun-shah-ode45"]
    by = {c.case_id: c for c in cases}
    assert dict(by["pair-heo@calhoun-shah-ode45"].model_options)["rel_tol"] == 1e-6
    assert by["pair-heo@hcw"].max_error_percent == 500.0 and by["pair-heo"].max_error_percent == 5.0
    assert all(c.base_case_id == "pair-heo" for c in cases[:4])


def test_the_truth_runs_once_per_case_whatever_the_models(tmp_path, monkeypatch):
    cases = vv.load_cases(write_cases(tmp_path / "c", pair=PAIR))
    calls = []
    real = engine.truth.propagate

    def counting(leader0, *a, **k):
        calls.append(len(leader0))
        return real(leader0, *a, **k)
    monkeypatch.setattr(engine.truth, "propagate", counting)
    res = engine.run_batch(cases)
    assert calls == [2]  # two orbits, one call, eight results
    assert len(res) == 8
    by = {r["case"].case_id: r for r in res}
    alone = engine.run_batch([cases[0]])[0]  # the paper's model: bit-identical to a run of its own
    assert np.array_equal(alone["error_percent"], by["pair-heo"]["error_percent"])
    # The same first-order theory in another frame: YA = eqs. 1-4 (to 1e-9 of the separation).
    d = np.abs(by["pair-heo@yamanaka-ankersen"]["rho_linear_km"] - by["pair-heo"]["rho_linear_km"]).max()
    assert d < 1e-9 * by["pair-heo"]["separation_km"].max()


def test_a_multi_model_run_reads_everywhere(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "run"
    assert main(["run", "--cases", str(d), "--out", str(out), "--no-figures"]) in (0, 1)
    head = (out / "summary.csv").read_text().splitlines()[0].split(",")
    assert head[:4] == ["case_id", "family", "orbit", "model"]
    assert (out / "checks.csv").read_text().splitlines()[0].split(",")[:3] == ["case_id", "family", "model"]
    r = vv.open_run(out)
    assert set(r.summary["model"]) == {"calhoun-shah", "hcw", "yamanaka-ankersen", "calhoun-shah-ode45"}
    assert len(r.timeseries("pair-leo@hcw")) == len(r.timeseries("pair-leo"))
    v = r.gate()
    assert "pair-heo@hcw" not in v.failed_cases  # its own, looser gate
    capsys.readouterr()
    assert main(["gate", str(out)]) == (1 if v.failed_cases else 0)
    base = tmp_path / "base"
    assert main(["compare", "--baseline", str(out), "--baseline-dir", str(base), "--update-baseline"]) == 0
    assert (base / "pair-heo@hcw.csv").is_file() and (base / "pair-heo.csv").is_file()
    assert main(["compare", "--baseline", str(out), "--baseline-dir", str(base)]) == 0
    assert main(["report", str(out)]) in (0, 1) and "pair-heo@yamanaka-ankersen" in (out / "report.html").read_text()
    assert main(["compare", str(out), str(out), "--out", str(tmp_path / "cmp")]) == 0


def test_run_model_flag_replaces_the_files_models(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    out = tmp_path / "run"
    assert main(["run", "--cases", str(d), "--out", str(out), "--no-figures", "--model", "yamanaka-ankersen",
                 "--model", "calhoun-shah-ode45"]) in (0, 1)
    r = vv.open_run(out)
    assert r.case_ids == ["pair-heo@yamanaka-ankersen", "pair-heo@calhoun-shah-ode45",
                          "pair-leo@yamanaka-ankersen", "pair-leo@calhoun-shah-ode45"]
    # The file's options for a model it names carry over to --model.
    assert "rel_tol" in (out / "cases" / "pair-heo@calhoun-shah-ode45" / "case.json").read_text()
    capsys.readouterr()
    assert main(["run", "--cases", str(d), "--out", str(out), "--model", "hwc"]) == 2
    assert "unknown model 'hwc'" in capsys.readouterr().err


@pytest.mark.parametrize("model_table,message", [
    ('names = ["calhoun-shah", "nope"]', "model.names: unknown model 'nope'"),
    ('names = "hcw"', "model.names: expected a non-empty list of model names"),
    ('names = ["hcw", "hcw"]', "model.names: names a model twice"),
    ('names = ["calhoun-shah-ode45"]\n[model.calhoun-shah-ode45]\nreltol = 1e-4',
     "model.calhoun-shah-ode45.reltol: model 'calhoun-shah-ode45': unknown option reltol"),
    ('names = ["calhoun-shah"]\n[model.hcw]\nfoo = 1', "model.hcw: is not a table of options of a model"),
])
def test_bad_model_tables_exit_2(tmp_path, capsys, model_table, message):
    text = PAIR.replace('names = ["calhoun-shah", "hcw", "yamanaka-ankersen", "calhoun-shah-ode45"]\n'
                        '[model.calhoun-shah-ode45]\nrel_tol = 1e-6', model_table)
    text = text.replace("[gate.model.hcw]\nmax_error_percent = 500.0\n", "")
    d = write_cases(tmp_path / "c", pair=text)
    capsys.readouterr()
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "pair.toml" in err, err


def test_a_model_without_control_is_refused_on_a_controlled_case(tmp_path, capsys):
    text = PAIR.replace("[gate]", "[control]\nkp_s2 = 1.0\nkd_s = 1.0\n[gate]")
    d = write_cases(tmp_path / "c", pair=text)
    capsys.readouterr()
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    assert "model 'hcw' has no PD control" in capsys.readouterr().err


def test_a_users_model_as_module_attribute(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    cases = vv.load_cases(write_cases(tmp_path / "c", pair=PAIR))
    r = vv.run(cases, models=["calhoun-shah", "vv_example_model:RigidFormation"])
    assert "pair-heo@rigid" in r.case_ids
    s = r.summary.set_index("case_id")
    assert s.loc["pair-heo@rigid", "max_error_percent"] > s.loc["pair-heo", "max_error_percent"]


def test_a_users_model_installed_as_a_package_is_found_by_its_entry_point(tmp_path, capsys):
    """CI installs tests/example_model and sets VTXO_REQUIRE_EXAMPLE_MODEL, so
    there a missing package fails instead of skipping."""
    try:
        importlib.metadata.distribution("vv-example-model")
    except importlib.metadata.PackageNotFoundError:
        if os.environ.get("VTXO_REQUIRE_EXAMPLE_MODEL"):
            pytest.fail("VTXO_REQUIRE_EXAMPLE_MODEL is set but tests/example_model is not installed")
        pytest.skip("the example model package is not installed (pip install tests/example_model)")
    from vtxo_validate import models
    assert models.available()["rigid"] == "vv_example_model:RigidFormation"
    d = write_cases(tmp_path / "c", pair=PAIR)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--model", "rigid", "--no-figures"]) == 1
    assert "pair-heo@rigid" in (tmp_path / "o" / "summary.csv").read_text()


@pytest.mark.slow
def test_the_pytest_plugin_collects_every_model_variant(tmp_path):
    d = write_cases(tmp_path / "c", pair=PAIR.replace("max_error_percent = 5.0", "max_error_percent = 500.0"))
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", str(d), "-v"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert "pair.toml::pair-heo@yamanaka-ankersen PASSED" in r.stdout, r.stdout + r.stderr
    assert "pair.toml::pair-leo@calhoun-shah-ode45" in r.stdout


def test_a_reader_that_stops_early_gets_no_traceback():
    """`vtxo-validate models | grep -q NAME` closes the pipe on the first
    match; the command then exits quietly."""
    r = subprocess.run(f"{sys.executable} -m vtxo_validate models | head -c 10 > /dev/null; "
                       f"{sys.executable} -m vtxo_validate cases | grep -q drift", shell=True,
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(EXAMPLE.parent.parent)})
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr


def test_the_builtins_are_declared_as_entry_points_too():
    """pyproject registers each built-in under vtxo_validate.models, as a
    user's package would, with the same target as the fallback table."""
    import tomllib

    from vtxo_validate import models
    root = Path(__file__).resolve().parent.parent
    eps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["entry-points"]["vtxo_validate.models"]
    assert eps == models.BUILTINS


class _Broken:
    name = "broken"
    description = "returns the wrong shape"
    source = "tests"

    def propagate(self, batch):
        return batch.sep0  # (N, 3): no time axis


class _Unbuildable:
    def __init__(self):
        raise RuntimeError("needs a licence file")


def test_a_users_model_that_misbehaves_is_an_input_error(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--model", f"{__name__}:_Broken"]) == 2
    assert "propagate returned an array of shape (2, 3), not (2, 421, 3)" in capsys.readouterr().err
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o2"), "--model", f"{__name__}:_Unbuildable"]) == 2
    assert "could not be built (RuntimeError: needs a licence file)" in capsys.readouterr().err


def test_option_kinds_duplicates_and_non_names_are_input_errors(tmp_path, capsys):
    """An option of the wrong kind, one model named twice (by two spellings),
    a model that is not a name: exit 2 before any work, not a traceback."""
    text = PAIR.replace('names = ["calhoun-shah", "hcw", "yamanaka-ankersen", "calhoun-shah-ode45"]\n'
                        '[model.calhoun-shah-ode45]\nrel_tol = 1e-6',
                        'names = ["calhoun-shah-ode45", "hcw", "vtxo_validate.models.hcw:HCW"]\n'
                        '[model.calhoun-shah-ode45]\nrel_tol = "tight"')
    d = write_cases(tmp_path / "c", pair=text)
    capsys.readouterr()
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "option rel_tol must be a number, got 'tight'" in err
    assert "'vtxo_validate.models.hcw:HCW' is model 'hcw' again" in err
    d2 = write_cases(tmp_path / "c2", pair=PAIR)
    assert main(["run", "--cases", str(d2), "--out", str(tmp_path / "o2"), "--model", "hcw", "--model",
                 "vtxo_validate.models.hcw:HCW"]) == 2
    assert "model 'hcw' is selected twice" in capsys.readouterr().err
    with pytest.raises(vv.InputError, match="give a model's name"):
        vv.run(vv.load_cases(d2), models=[1])
    assert not (tmp_path / "o2").exists()

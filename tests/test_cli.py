"""`vtxo-validate run` and `cases`: results layout, exit codes, user case files."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import truth
from vtxo_validate.cli import main
from vtxo_validate.store import RTN_SUMMARY_COLUMNS, SUMMARY_COLUMNS, TIMESERIES_COLUMNS

from .test_linear import _stm_response

USER_CASE = """\
family = "user"
description = "written from the README: skewed offset, eccentric inclined orbits"
[formation]
separation_km = [0.25, -0.4, 0.15]
[run]
orbits = 2
sample_step_s = 120.0
[gate]
max_error_percent = 5.0
[[orbit]]
name = "heo"
perigee_radius_km = 7200.0
apogee_radius_km = 50000.0
inc_deg = 35.0
raan_deg = 75.0
aop_deg = 130.0
ta_deg = 20.0
[[orbit]]
name = "meo"
sma_km = 26560.0
ecc = 0.02
inc_deg = 55.0
raan_deg = 10.0
aop_deg = 40.0
ta_deg = 300.0
"""


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("u")
    (d / "cases").mkdir()
    (d / "cases" / "user.toml").write_text(USER_CASE)
    out = d / "out"
    code = main(["run", "--cases", str(d / "cases"), "--out", str(out)])
    return code, out


def test_results_layout(user_run):
    code, out = user_run
    assert code == 0
    man = json.loads((out / "manifest.json").read_text())
    for k in ("run_id", "started_utc", "finished_utc", "tool_version", "git_commit", "git_dirty",
              "python", "numpy", "scipy", "platform", "case_files", "settings"):
        assert k in man
    assert len(man["case_files"][0]["sha256"]) == 64
    summ = pd.read_csv(out / "summary.csv")
    # design.md's columns first, in order; the RTN errors and the case's compute time after them
    assert list(summ.columns) == SUMMARY_COLUMNS + RTN_SUMMARY_COLUMNS + ["compute_s"]
    assert list(summ.case_id) == ["user-heo", "user-meo"]
    for cid in summ.case_id:
        case = json.loads((out / "cases" / cid / "case.json").read_text())
        for k in ("mu_km3_s2", "leader_state0_km_kms", "follower_state0_km_kms", "separation_km",
                  "duration_s", "sample_step_s", "gains", "thresholds"):
            assert k in case
        ts = pd.read_parquet(out / "cases" / cid / "timeseries.parquet")
        assert list(ts.columns) == TIMESERIES_COLUMNS
        assert ts.t_s.iloc[0] == 0.0 and ts.t_s.iloc[-1] == pytest.approx(case["duration_s"], abs=1e-9)
        assert np.all(np.diff(ts.t_s) > 0)
    assert (out / "figures" / "user-error.png").stat().st_size > 10_000
    assert (out / "figures" / "user-paths.png").stat().st_size > 10_000
    assert not list(out.rglob("*.tmp"))


def test_user_case_results_are_correct(user_run):
    """Check the written numbers from the files alone, against the oracles."""
    _, out = user_run
    for cid in ("user-heo", "user-meo"):
        case = json.loads((out / "cases" / cid / "case.json").read_text())
        ts = pd.read_parquet(out / "cases" / cid / "timeseries.parquet")
        t = ts.t_s.to_numpy()
        l0 = np.array([case["leader_state0_km_kms"]])
        f0 = np.array([case["follower_state0_km_kms"]])
        mu = case["mu_km3_s2"]
        exact = truth.kepler_propagate(f0, t, mu)[0] - truth.kepler_propagate(l0, t, mu)[0]
        rho_t = ts[["rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km"]].to_numpy()
        rho_l = ts[["rho_linear_x_km", "rho_linear_y_km", "rho_linear_z_km"]].to_numpy()
        assert np.linalg.norm(rho_t - exact[:, :3], axis=1).max() < 1e-6  # 1 mm truth floor
        stm = _stm_response(l0, f0 - l0, t)[:, :3]
        sep = np.linalg.norm(stm, axis=1)
        assert np.max(np.linalg.norm(rho_l - stm, axis=1) / sep) < 1e-8  # see test_linear.TOL_REL
        pct = 100 * np.linalg.norm(rho_l - rho_t, axis=1) / np.linalg.norm(rho_t, axis=1)
        assert ts.error_percent.to_numpy() == pytest.approx(pct, rel=1e-12, abs=1e-15)


def test_threshold_violation_exits_1(tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "u.toml").write_text(USER_CASE.replace("max_error_percent = 5.0",
                                                             "max_error_percent = 0.0001"))
    assert main(["run", "--cases", str(tmp_path / "c"), "--out", str(tmp_path / "o"),
                 "--no-figures"]) == 1
    summ = pd.read_csv(tmp_path / "o" / "summary.csv")
    assert not summ.passed.any()


def test_run_selected_ids_and_module_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vtxo_validate", "run", "drift-100m-gto", "--out",
                        str(tmp_path / "o"), "--no-figures"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "drift-100m-gto" in r.stdout and "1 of 1 case passes" in r.stdout
    summ = pd.read_csv(tmp_path / "o" / "summary.csv")
    assert list(summ.case_id) == ["drift-100m-gto"]


def test_cases_lists_the_registry(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    assert "drift-100m-gto" in out and "drift-1000m-leo" in out


def test_usage_errors_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:
        main(["frobnicate"])
    assert ei.value.code == 2
    assert main(["run", "no-such-case", "--out", str(tmp_path / "o")]) == 2
    assert "no case 'no-such-case'" in capsys.readouterr().err
    assert main(["cases", "--cases", str(tmp_path / "nowhere")]) == 2

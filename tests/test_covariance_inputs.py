"""Covariance inputs said as what they are (issue 31, item 3): each is
refused at load naming its keys, or said as what it is at the gate."""

import numpy as np

from vtxo_validate.cli import main

from .test_covariance import _bounded, _run


def _load(tmp_path, text):
    d = tmp_path / "c"
    d.mkdir(parents=True, exist_ok=True)
    (d / "cov.toml").write_text(text)
    return d


def test_from_orbit_past_the_runs_end_is_refused_at_load_naming_both_keys(tmp_path, capsys):
    d = _load(tmp_path, _bounded(samples=20, extra_gate="nees_confidence = 0.9\nfrom_orbit = 5\n"))
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "gate.covariance.from_orbit: is 5, past the run's end (run.orbits = 1)" in err, err
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert not (tmp_path / "o").exists()
    # At the run's end exactly, one epoch is left: taken.
    d2 = _load(tmp_path / "b", _bounded(samples=20, extra_gate="nees_confidence = 0.9\nfrom_orbit = 1\n"))
    assert main(["cases", "--cases", str(d2)]) == 0


def test_a_group_of_one_draw_is_refused_as_such(tmp_path, capsys):
    d = _load(tmp_path, _bounded(samples=1))
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "dispersion.samples: is 1: a covariance group of one draw has no spread" in err, err


def test_a_non_normal_law_is_its_own_problem_only(tmp_path, capsys):
    import re
    text = re.sub(r'"formation.separation_km" = \{ normal = .*\n', '"formation.separation_km" = { uniform = '
                  '[[-0.01, 0.09, -0.01], [0.01, 0.11, 0.01]] }\n', _bounded(samples=20))
    text = text.replace('"formation.relative_velocity_km_s" = {', '# ')
    d = _load(tmp_path, text)
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "propagates a normal initial spread; it is drawn from uniform" in err, err
    assert "standard deviations are all zero" not in err


def test_a_spread_below_the_truths_resolution_is_refused(tmp_path, capsys):
    """1e-13 km is a tenth of the truth's rho floor: the truth ensemble's
    covariance would be the integrator's round-off, charged to the model."""
    text = _bounded(samples=20).replace("[1e-3, 1e-3, 1e-3]", "[1e-13, 1e-3, 1e-3]")
    d = _load(tmp_path, text)
    assert main(["cases", "--cases", str(d)]) == 2
    err = capsys.readouterr().err
    assert "a standard deviation of 1e-13 km is below what the truth resolves (1e-10 km" in err, err
    # A held component (0) is a choice, not a resolution problem.
    ok = _load(tmp_path / "b", _bounded(samples=20).replace("[1e-3, 1e-3, 1e-3]", "[0.0, 1e-3, 1e-3]"))
    assert main(["cases", "--cases", str(ok)]) == 0


def test_no_negative_eigenvalue_and_a_rank_deficient_spread_is_said(tmp_path, capsys):
    """Three draws span a plane: S is singular, its smallest eigenvalue
    round-off that printed as -1e-17. It is clipped to 0 and the
    description says S is rank-deficient."""
    code, run, out = _run(tmp_path, _bounded(samples=3), "--summary-only")
    (c,) = run.gate().covariance
    assert np.all(c.eig_min[c.used] >= 0.0) and c.rank_deficient[c.used].all()
    assert "rank-deficient" in c.description and "e-1" not in c.description.split("eigenvalues of P^-1 S ")[1][:12]
    main(["gate", str(out)])
    said = capsys.readouterr().out
    assert "P^-1 S -" not in said and "rank-deficient" in " ".join(said.split())


class NanModel:
    """A user's model whose rho is NaN off its nominal initial state."""
    name = "nan-map"

    def propagate(self, batch):
        from vtxo_validate.models import get
        rho = np.asarray(get("calhoun-shah").propagate(batch), dtype=float)
        rho[1:] = np.nan
        return rho


def test_a_user_models_non_finite_map_is_a_model_error_naming_it(tmp_path, capsys, monkeypatch):
    import sys
    import types
    mod = types.ModuleType("nanmodel_for_test")
    mod.Model = NanModel
    monkeypatch.setitem(sys.modules, "nanmodel_for_test", mod)
    text = _bounded(samples=20, models=("nanmodel_for_test:Model",))
    d = _load(tmp_path, text)
    code = main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "model 'nan-map': its covariance map is not finite" in err, err

"""The figures users paste into reviews (issue 31, item 13): legends name
models and orbits within a family, each threshold is drawn with its kind,
time is in orbits, and the paths are in the leader's RTN frame."""

import numpy as np

from vtxo_validate import plots
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases

TWO = PAIR.replace("[gate]\n", '[model]\nnames = ["calhoun-shah", "hcw"]\n[gate.model.hcw]\nkind = "regression"\n'
                   "max_error_percent = 500.0\n[gate]\n", 1)


def _drawn(tmp_path, monkeypatch):
    """The family's figures, drawn here from the run's stored results (the
    run's own drawer is a process of its own)."""
    import vtxo_validate as vv
    from vtxo_validate.store import load_result
    figs = {}
    real = plots._save

    def keep(fig, path):
        figs[path.name] = fig
        real(fig, path)
    d = write_cases(tmp_path / "c", pair=TWO)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--jobs", "1"])
    monkeypatch.setattr(plots, "_save", keep)
    results = [load_result(out, i) for i in vv.open_run(out).case_ids]
    plots.family_figures("pair", results, tmp_path / "figs")
    return figs, out


def test_the_error_figure_names_models_orbits_and_thresholds_in_orbits(tmp_path, monkeypatch):
    figs, out = _drawn(tmp_path, monkeypatch)
    assert (out / "figures" / "pair-error.png").stat().st_size > 10_000
    ax1, ax2 = figs["pair-error.png"].axes
    labels = [t.get_text() for t in ax1.get_legend().get_texts()]
    for want in ("meo \u00b7 calhoun-shah", "meo \u00b7 hcw", "gto-tight \u00b7 calhoun-shah", "gto-tight \u00b7 hcw",
                 "requirement 5 %", "requirement 0.01 %", "regression ceiling 500 % (no claim)"):
        assert want in labels, labels
    styles = {ln.get_label(): ln.get_linestyle() for ln in ax1.get_lines()}
    assert styles["requirement 5 %"] != styles["regression ceiling 500 % (no claim)"]
    assert ax2.get_xlabel() == "time (orbits of the leader)"
    t = ax1.get_lines()[0].get_xdata()
    assert abs(t[-1] - 2.0) < 0.02          # two orbits of the leader (the last sample within a step)


def test_the_paths_figure_is_in_the_leaders_rtn_frame(tmp_path, monkeypatch):
    figs, out = _drawn(tmp_path, monkeypatch)
    ax = figs["pair-paths.png"].axes[0]
    assert ax.get_xlabel() == "along-track T (km)" and ax.get_ylabel() == "radial R (km)"
    truth = next(ln for ln in ax.get_lines() if ln.get_label() == "truth")
    # At t = 0 the follower sits at the initial separation, in RTN: |rho| = 0.539 km, its (T, R) part of it.
    T0, R0 = truth.get_xdata()[0], truth.get_ydata()[0]
    assert 0.0 < np.hypot(T0, R0) <= np.linalg.norm([0.3, -0.2, 0.4]) + 1e-9
    assert {ln.get_label() for ln in ax.get_lines()} >= {"truth", "calhoun-shah", "hcw", "LeaderSat"}


def test_rtn_is_the_leaders_frame():
    r = np.array([[7000.0, 0.0, 0.0]])
    v = np.array([[0.0, 7.5, 0.0]])
    assert np.allclose(plots.rtn(np.array([[1.0, 2.0, 3.0]]), r, v), [[1.0, 2.0, 3.0]])
    r2 = np.array([[0.0, 7000.0, 0.0]])
    v2 = np.array([[-7.5, 0.0, 0.0]])
    assert np.allclose(plots.rtn(np.array([[0.0, 1.0, 0.0]]), r2, v2), [[1.0, 0.0, 0.0]])

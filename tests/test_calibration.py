"""The covariance test at a stated false-alarm rate (issue 32, item 1):
thresholds by simulation under the model's own linear-Gaussian law."""

import numpy as np
import pytest
from scipy import stats

import vtxo_validate as vv
from vtxo_validate.verdicts import calibration as cal

from .test_covariance import _bounded


def _brute(P, phi, sd, n, bounds, name, sims):
    """The same statistics, draw by draw (each draw's NEES and the sample
    covariance of its group's deviations): the simulation's oracle."""
    rng = np.random.default_rng(cal._seed(name))
    shares, spreads = [], []
    for _ in range(sims):
        dx = rng.standard_normal((n, 6)) * sd
        e = np.einsum("kij,nj->kni", phi, dx)                                # (K, n, 3) deviations
        q = np.einsum("kni,kij,knj->kn", e, np.linalg.inv(P), e)
        avg = q.mean(axis=1)
        shares.append(np.mean((avg >= bounds[:, 0]) & (avg <= bounds[:, 1])))
        S = np.stack([np.cov(e[k].T) for k in range(len(P))])
        w = np.linalg.eigvals(np.linalg.solve(P, S)).real
        spreads.append(np.max(np.maximum(w.max(axis=1), 1.0 / w.min(axis=1))))
    return np.array(shares), np.array(spreads)


def test_the_fast_simulation_equals_its_draw_by_draw_oracle():
    rng = np.random.default_rng(3)
    K, n = 12, 40
    phi = rng.standard_normal((K, 3, 6))
    sd = np.array([1e-3, 2e-3, 1.5e-3, 1e-6, 3e-6, 2e-6])
    P = phi @ np.diag(sd ** 2) @ np.swapaxes(phi, 1, 2)
    b = np.array([stats.chi2.ppf(0.025, 3 * n), stats.chi2.ppf(0.975, 3 * n)]) / n
    bounds = np.tile(b, (K, 1))
    fast = cal.simulate(P, phi, sd, np.full(K, n), np.full(K, n), bounds, "g", sims=30)
    slow = _brute(P, phi, sd, n, bounds, "g", 30)
    assert np.array_equal(fast[0], slow[0])
    assert np.allclose(fast[1], slow[1], rtol=1e-9)       # the eigenvalues of one matrix by two routes


def test_the_thresholds_hold_their_false_alarm_rate_under_the_null():
    """Groups drawn from the law itself (fresh seeds) pass at the stated
    rate: 600 groups, each test at 2.5 %; both pass at >= 95 %, within the
    binomial band."""
    rng = np.random.default_rng(11)
    K, n = 30, 60
    phi = np.cumsum(rng.standard_normal((K, 3, 6)), axis=0)               # epochs correlated, as on an orbit
    sd = np.array([1e-3] * 3 + [1e-6] * 3)
    P = phi @ np.diag(sd ** 2) @ np.swapaxes(phi, 1, 2)
    b = np.array([stats.chi2.ppf(0.025, 3 * n), stats.chi2.ppf(0.975, 3 * n)]) / n
    bounds = np.tile(b, (K, 1))
    shares, spreads = cal.simulate(P, phi, sd, np.full(K, n), np.full(K, n), bounds, "calibrated")
    need, bound = cal.thresholds(shares, spreads, 0.025)
    test_s, test_e = cal.simulate(P, phi, sd, np.full(K, n), np.full(K, n), bounds, "fresh groups", sims=600)
    passed = np.sum((test_s >= need) & (test_e <= bound))
    lo = stats.binom.ppf(0.001, 600, 0.95)            # the band's lower end, at 1e-3
    assert passed >= lo, (passed, lo)
    # Uncalibrated (the share against 95 %), the same null groups fail far more often.
    assert np.mean(test_s >= 0.95) < np.mean(test_s >= need)


@pytest.mark.slow
def test_the_positive_control_passes_at_the_stated_rate_over_200_seeds(tmp_path):
    """The paper's model on the two-body truth, the bounded 100 m GTO
    formation, 1 m and 1 mm/s spread, one orbit, 200 draws, at
    nees_confidence 0.95 and max_eigen_ratio 2: over 200 independent seeds
    it passed 86 % of them uncalibrated. Calibrated, the pass count lies in
    the binomial band of 0.95 (at least its 0.1 % quantile); HCW, the
    negative control, fails every seed."""
    passed, hcw_passed = 0, 0
    seeds = range(1, 201)
    for seed in seeds:
        text = _bounded(models=("calhoun-shah", "hcw"), samples=200,
                        extra_gate="nees_confidence = 0.95\nmax_eigen_ratio = 2.0\n").replace("seed = 7",
                                                                                          f"seed = {seed}")
        d = tmp_path / f"c{seed}"
        d.mkdir()
        (d / "cov.toml").write_text(text)
        run = vv.run(vv.load_cases(d, lazy=True), out=tmp_path / f"o{seed}", summary_only=True, jobs=1)
        st = {c.model: c for c in run.gate().covariance}
        passed += st["calhoun-shah"].passed
        hcw_passed += st["hcw"].passed
    lo = stats.binom.ppf(0.001, len(seeds), 0.95)
    print(f"positive control: {passed} of {len(seeds)} seeds pass (band >= {lo:g}); hcw {hcw_passed}")
    assert passed >= lo and hcw_passed == 0

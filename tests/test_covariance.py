"""Covariance realism ([gate.covariance]): the model's map, the moments,
the statistics and the gate, each against an independent oracle.

Reference numbers: chi-square(3) quantiles from scipy.stats.chi2; the
bounded formation of the positive control is the leader's perigee state
turned by 100 m of arc about the orbit normal (follower on an orbit of the
leader's energy, so rho stays near 100 m at perigee and grows to about
100 m x r_a / r_p at apogee)."""

import json

import numpy as np
import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main
from vtxo_validate.pipeline import covariance as cov

MU = 398600.4418
RP, RA = 6778.0, 42164.0


def _bounded(models=("calhoun-shah",), truth="", samples=300, orbits=1, extra_gate="nees_confidence = 0.9\n"
             "max_eigen_ratio = 2.0\n", inc=0.0, aop=0.0):
    from vtxo_validate.orbital.formation import turned_perigee
    sep, relv = turned_perigee(RP, RA, 0.1, MU)
    if inc or aop:  # the same formation, turned with the orbit (every component nonzero)
        from scipy.spatial.transform import Rotation
        rot = Rotation.from_euler("zx", [aop, inc], degrees=True)
        sep, relv = list(rot.apply(sep)), list(rot.apply(relv))
    f = "[" + ", ".join(repr(float(x)) for x in sep) + "]"
    v = "[" + ", ".join(repr(float(x)) for x in relv) + "]"
    return f'''family = "cov"
description = "a bounded 100 m formation on the paper's GTO, 1 m and 1 mm/s initial spread"
[formation]
separation_km = {f}
relative_velocity_km_s = {v}
[run]
orbits = {orbits}
sample_step_s = 120.0
{truth}[model]
names = {json.dumps(list(models))}
[gate]
max_error_percent = 1000.0
[gate.covariance]
{extra_gate}[dispersion]
samples = {samples}
seed = 7
[dispersion.keys]
"formation.separation_km" = {{ normal = [{f}, [1e-3, 1e-3, 1e-3]] }}
"formation.relative_velocity_km_s" = {{ normal = [{v}, [1e-6, 1e-6, 1e-6]] }}
[[orbit]]
name = "gto"
perigee_radius_km = {RP}
apogee_radius_km = {RA}
inc_deg = {inc}
raan_deg = 0.0
aop_deg = {aop}
ta_deg = 0.0
'''


def _run(tmp_path, text, *args, name="o"):
    d = tmp_path / f"c-{name}"
    d.mkdir()
    (d / "cov.toml").write_text(text)
    out = tmp_path / name
    code = main(["run", "--cases", str(d), "--out", str(out), "--no-progress", *args])
    return code, vv.open_run(out), out


# --- the model's map ---------------------------------------------------------------------------------

def _gto_case():
    cases = vv.load_cases(ids=["drift-100m-gto-inclined"])   # eccentric, inclined; separation on every axis below
    return cases[0]


@pytest.mark.parametrize("name", ["calhoun-shah", "hcw", "yamanaka-ankersen"])
def test_a_linear_models_map_by_superposition_is_its_central_differences(name):
    """Superposition (six unit initial states) and central differences of
    the same model agree: the 1-sigma response within 1e-9 km (1 um; both
    are exact for a model linear in its initial state, and differ by the
    round-off of rho, about 1e2 km x 1e-16 / 2e-3 km per column)."""
    import dataclasses

    from vtxo_validate import models
    from vtxo_validate.pipeline.engine import model_batch
    c = dataclasses.replace(_gto_case(), separation_km=(0.06, -0.05, 0.04), relative_velocity_km_s=(1e-6, -2e-6, 3e-6))
    b = model_batch([c])
    sd = np.array([1e-3, 2e-3, 3e-3, 1e-6, 2e-6, 3e-6])
    m = models.get(name)
    mean, phi, rows = cov.linear_map(m, b, {}, sd)
    assert rows == 7

    class Plain:   # the same model, not declared linear: central differences
        propagate = staticmethod(m.propagate)
    mean2, phi2, rows2 = cov.linear_map(Plain(), b, {}, sd)
    assert rows2 == 13
    assert np.nanmax(np.abs((phi - phi2) * sd)) < 1e-9
    np.testing.assert_array_equal(mean, mean2)
    # And Phi x0 is the model's own rho (the model is linear and homogeneous).
    x0 = np.concatenate([b.sep0[0], b.relv0[0]])
    assert np.nanmax(np.abs(phi[0] @ x0 - mean[0])) < 1e-9


def test_a_nonlinear_models_central_differences_converge():
    """koenig-j2 (nonlinear in its initial state through the mean elements):
    its map at steps of 1 sigma and 0.1 sigma agree to 1e-3 of the 1-sigma
    response (central differences err by O(h^2))."""
    from vtxo_validate import models
    from vtxo_validate.pipeline.engine import model_batch
    c = _gto_case()
    b = model_batch([c])
    sd = np.array([1e-3] * 3 + [1e-6] * 3)
    m = models.get("koenig-j2")
    _, phi1, rows = cov.linear_map(m, b, {}, sd)
    _, phi2, _ = cov.linear_map(m, b, {}, sd / 10)
    assert rows == 13
    resp = np.abs(phi1 * sd).max()
    assert np.nanmax(np.abs((phi1 - phi2) * sd)) < 1e-3 * resp


def test_the_paper_models_map_is_the_two_body_truths_to_its_linearization(tmp_path):
    """An independent oracle for Phi: central differences of the two-body
    truth (Taylor integration to 1e-15) about the bounded formation, on the
    paper's GTO inclined 28.5 deg. The separation stays within about 0.6 km,
    where the model's linearization about the leader differs from the
    follower's own map by O(rho / r) < 1e-4: the 1-sigma responses agree
    to 1e-3 of their size over one orbit."""
    import truth
    from vtxo_validate import models
    from vtxo_validate.pipeline.engine import model_batch
    text = _bounded(inc=28.5, aop=30.0)
    (tmp_path / "b.toml").write_text(text.split("[gate.covariance]")[0] + "[[orbit]]" + text.split("[[orbit]]")[1])
    (c,) = vv.load_cases(str(tmp_path))
    b = model_batch([c])
    sd = np.array([1e-3] * 3 + [1e-6] * 3)
    _, phi, _ = cov.linear_map(models.get("calhoun-shah"), b, {}, sd)
    l0 = np.array([c.leader_state0_km_kms] * 12)
    f0 = np.array([c.follower_state0_km_kms] * 12)
    for j in range(6):
        f0[2 * j, j] += sd[j]
        f0[2 * j + 1, j] -= sd[j]
    t = np.repeat(b.t, 12, axis=0)
    _, rho, _ = truth.propagate(l0, f0, t, np.full(12, c.mu_km3_s2), n_eval=np.repeat(b.n, 12))
    phi_t = np.stack([(rho[2 * j, :, 0:3] - rho[2 * j + 1, :, 0:3]) / (2 * sd[j]) for j in range(6)], axis=-1)
    k = int(b.n[0])
    resp = np.abs(phi_t[:k] * sd).max()
    assert np.abs((phi[0, :k] - phi_t[:k]) * sd).max() < 1e-3 * resp


# --- the moments -----------------------------------------------------------------------------------

def _direct(rho, n, leader, pred):
    """The statistics of every draw at once, by plain numpy (the oracle of
    the batched, merged moments)."""
    k = pred["epochs"]
    X = rho[:, k]
    valid = k[None, :] < n[:, None]
    out = []
    for j in range(len(k)):
        x = X[valid[:, j], j]
        e = x - pred["mean"][j]
        q = np.einsum("bi,ij,bj->b", e, np.linalg.inv(pred["P"][j]), e)
        out.append((len(x), x.mean(axis=0), np.cov(x.T), q.mean(), (q <= cov.CHI2_3_9973).sum()))
    return out


def test_the_3_sigma_bound_is_scipys_chi_square_quantile():
    from scipy import stats
    assert cov.CHI2_3_9973 == pytest.approx(stats.chi2.ppf(0.9973, 3), rel=1e-14)


def test_batched_moments_merged_in_any_order_equal_the_direct_statistics():
    rng = np.random.default_rng(3)
    B, T = 257, 40
    rho = rng.normal(size=(B, T, 3)) * [1.0, 2.0, 0.5] + 100.0   # a large mean: the scatter must not cancel
    leader = rng.normal(size=(B, T, 6)) + [7000, 0, 0, 0, 7.5, 0]
    n = rng.integers(30, T + 1, size=B)                            # draws of different lengths
    for i in range(B):
        rho[i, n[i]:] = np.nan
    A = rng.normal(size=(T, 3, 3))
    pred = {"epochs": cov.epochs(T, 25), "mean": np.full((T, 3), 100.0)[:25], "P": None}
    k = pred["epochs"]
    pred["mean"] = 100.0 + rng.normal(size=(len(k), 3)) * 0.1
    pred["P"] = A[k] @ np.swapaxes(A[k], 1, 2) + np.eye(3)
    want = _direct(rho, n, leader, pred)
    for cuts in ([0, B], [0, 1, 2, 100, 101, 256, B], list(range(0, B, 37)) + [B]):
        parts = [cov.batch_moments(rho[a:b], n[a:b], leader[a:b], pred) for a, b in zip(cuts[:-1], cuts[1:])]
        for order in (parts, parts[::-1]):
            acc = order[0]
            for p in order[1:]:
                acc = cov.merge(acc, p)
            S = cov.scatter_matrix(acc) / (acc[:, 0] - 1)[:, None, None]
            for j, (cnt, mu, C, nees, inside) in enumerate(want):
                assert acc[j, 0] == cnt and acc[j, 12] == inside
                np.testing.assert_allclose(acc[j, 1:4], mu, rtol=1e-13, atol=1e-12)
                np.testing.assert_allclose(S[j], C, rtol=1e-10, atol=1e-12)
                assert acc[j, 10] / acc[j, 11] == pytest.approx(nees, rel=1e-12)


def test_the_average_nees_is_the_trace_identity_of_the_moments(tmp_path):
    """(1/n) sum e^T P^-1 e = trace(P^-1 (S_b + d d^T)) with S_b the biased
    scatter and d the mean's offset from the model: the NEES summed draw by
    draw in the workers equals the one computed from the moments alone."""
    code, run, _ = _run(tmp_path, _bounded(samples=60), "--summary-only", "--batch-size", "17")
    c = run.gate().covariance[0]
    rec = run.manifest["covariance"]
    pred = cov.from_json(rec["predictions"])[c.group]
    from vtxo_validate.pipeline.dataset import read_moments
    acc = None
    for rel in rec["moments"]:
        m = read_moments(run.path, rel)[c.group]
        acc = m if acc is None else cov.merge(acc, m)
    n = acc[:, 0]
    Sb = cov.scatter_matrix(acc) / n[:, None, None]
    d = acc[:, 1:4] - pred["mean"]
    ident = np.einsum("kij,kji->k", np.linalg.inv(pred["P"]), Sb + d[:, :, None] * d[:, None, :])
    np.testing.assert_allclose(c.nees[c.used], ident[c.used], rtol=1e-9)


# --- the controls, end to end ----------------------------------------------------------------------

def test_positive_control_the_papers_model_on_the_two_body_truth_is_consistent(tmp_path, capsys):
    """The paper's model, a bounded 100 m formation on the paper's GTO, 1 m
    and 1 mm/s initial spread, 300 draws, one orbit: consistent, its
    average NEES near 3 (within 0.3: the 90 % chi-square bounds of 900
    degrees of freedom are 2.77-3.24), and about 99.73 % inside 3 sigma."""
    code, run, _ = _run(tmp_path, _bounded(), "--summary-only")
    assert code == 0, capsys.readouterr().out
    (c,) = run.gate().covariance
    assert c.passed and c.draws == 300 and c.used.sum() >= 150
    assert abs(np.mean(c.nees[c.used]) - 3.0) < 0.3
    assert np.mean(c.inside_3sigma[c.used]) > 0.99
    assert 0.5 < np.min(c.eig_min[c.used]) and np.max(c.eig_max[c.used]) < 2.0
    said = " ".join(capsys.readouterr().out.split())   # the terminal's block, its lines joined
    assert "consistent covariance cov-gto@calhoun-shah, NEES at 90 %, eigenvalues within 2x" in said


def test_negative_controls_hcw_on_the_gto_and_the_papers_model_under_j2(tmp_path, capsys):
    code, run, out = _run(tmp_path, _bounded(models=("calhoun-shah", "hcw")), "--summary-only", name="a")
    assert code == 1
    st = {c.model: c for c in run.gate().covariance}
    assert st["calhoun-shah"].passed and not st["hcw"].passed
    assert st["hcw"].nees_share < 0.1 and np.nanmax(st["hcw"].eig_max) > 100
    assert main(["gate", str(out)]) == 1
    said = " ".join(capsys.readouterr().out.split())   # the terminal's blocks, their lines joined
    assert "INCONSISTENT covariance cov-gto@hcw" in said and "1 of 2 covariance groups consistent" in said
    code, run, _ = _run(tmp_path, _bounded(truth='[truth]\nperturbations = ["j2"]\n'), "--summary-only", name="b")
    assert code == 1
    (c,) = run.gate().covariance
    assert not c.passed and np.nanmax(c.eig_max) > 10


@pytest.mark.slow
def test_streamed_statistics_are_the_same_whatever_the_batches_and_jobs(tmp_path):
    """The same 120 draws at batch sizes 120, 7 and 50 with two local
    workers: the statistics agree to round-off (the merge is exact
    arithmetic up to a few ulps)."""
    text = _bounded(samples=120, inc=28.5, aop=30.0)   # inclined, every component nonzero
    base = None
    for k, args in enumerate((["--batch-size", "120"], ["--batch-size", "7"], ["--batch-size", "50", "--jobs", "2"])):
        _, run, _ = _run(tmp_path, text, "--summary-only", *args, name=f"o{k}")
        (c,) = run.gate().covariance
        if base is None:
            base = c
            continue
        np.testing.assert_allclose(c.nees, base.nees, rtol=1e-10)
        # An off-diagonal element near zero is judged against the matrix's size.
        scale = np.abs(base.truth_cov).max(axis=(1, 2))[:, None, None]
        assert np.all(np.abs(c.truth_cov - base.truth_cov) <= 1e-9 * scale)
        np.testing.assert_array_equal(c.inside_3sigma, base.inside_3sigma)


def test_the_statistics_equal_an_independent_computation_from_the_time_series(tmp_path):
    """A run that keeps every draw's time series: mean, sample covariance
    and NEES at each epoch recomputed here from the files with numpy, on the
    inclined GTO (every component of the separation nonzero)."""
    code, run, out = _run(tmp_path, _bounded(samples=40, inc=28.5, aop=30.0), "--batch-size", "9", "--every-draw")
    (c,) = run.gate().covariance
    pred = cov.from_json(run.manifest["covariance"]["predictions"])[c.group]
    k = pred["epochs"]
    X = np.stack([run.timeseries(cid)[["rho_truth_x_km", "rho_truth_y_km", "rho_truth_z_km"]].to_numpy()[k]
                  for cid in run.case_ids])
    mu = X.mean(axis=0)
    S = np.stack([np.cov(X[:, j].T) for j in range(len(k))])
    e = X - pred["mean"][None]
    nees = np.einsum("bki,kij,bkj->bk", e, np.linalg.inv(pred["P"]), e).mean(axis=0)
    from vtxo_validate.verdicts.covariance import rtn_axes
    L = np.stack([run.timeseries(cid)[["leader_x_km", "leader_y_km", "leader_z_km", "leader_vx_km_s",
                                        "leader_vy_km_s", "leader_vz_km_s"]].to_numpy()[k] for cid in run.case_ids])
    A = rtn_axes(L.mean(axis=0))
    np.testing.assert_allclose(c.nees[c.used], nees[c.used], rtol=1e-9)
    np.testing.assert_allclose(c.spread_km, np.sqrt(np.trace(S, axis1=1, axis2=2)), rtol=1e-9)
    np.testing.assert_allclose(c.truth_cov, np.einsum("kij,kjl,kml->kim", A, S, A), rtol=1e-8, atol=1e-16)
    np.testing.assert_allclose(c.mean_error_km, np.linalg.norm(mu - pred["mean"], axis=1), rtol=1e-8, atol=1e-15)


# --- the case file ------------------------------------------------------------------------------------

@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace("[dispersion]", "[x]").split("[x]")[0], "the file has no [dispersion]"),
    (lambda t: t.replace('"formation.relative_velocity_km_s" = { normal', '"formation.relative_velocity_km_s" = '
                         '{ uniform'), "propagates a normal initial spread"),
    (lambda t: t.replace("nees_confidence = 0.9", "nees_confidence = 1.5"), "must be below 1"),
    (lambda t: t.replace("max_eigen_ratio = 2.0", "max_eigen_ratio = 0.5"), "must exceed 1"),
    (lambda t: t.replace("nees_confidence = 0.9\nmax_eigen_ratio = 2.0\n", "from_orbit = 1\n"), "sets neither test"),
    (lambda t: t.replace("nees_confidence = 0.9", "nees_confidense = 0.9"), "unknown key"),
    (lambda t: t.replace("nees_confidence = 0.9", 'nees_confidence = "high"'), "nees_confidence = 0.95"),
])
def test_case_file_errors_name_the_key_and_the_fix(tmp_path, capsys, edit, message):
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(edit(_bounded()))
    assert main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and "cov.toml" in err and "gate.covariance" in err, err


def test_the_pytest_plugin_judges_each_covariance_group(tmp_path):
    import subprocess
    import sys
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(_bounded(models=("calhoun-shah", "hcw"), samples=80))
    r = subprocess.run([sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(d)], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "cov-gto@calhoun-shah (covariance) PASSED" in r.stdout, r.stdout
    assert "cov-gto@hcw (covariance) FAILED" in r.stdout and "covariance INCONSISTENT" in r.stdout


def test_the_report_draws_each_covariance_group(tmp_path):
    """The page's covariance section: each group's verdict, its NEES and
    eigenvalue figures and its ellipses, the inconsistent group first."""
    code, run, out = _run(tmp_path, _bounded(models=("calhoun-shah", "hcw"), samples=40), "--summary-only")
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "1 of 2 covariance groups consistent" in page
    assert page.index("cov-gto@hcw: INCONSISTENT") < page.index("cov-gto@calhoun-shah: consistent")
    for name in ("nees|cov-gto@hcw", "eig|cov-gto@hcw", "ell|cov-gto@calhoun-shah|0"):
        assert name in page, name


def test_the_api_runs_a_covariance_family_loaded_lazily_and_refuses_one_loaded_eagerly(tmp_path):
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(_bounded(samples=20))
    with pytest.raises(vv.InputError, match="lazy=True"):
        vv.run(vv.load_cases(str(d)), out=str(tmp_path / "eager"), summary_only=True)
    run = vv.run(vv.load_cases(str(d), lazy=True), out=str(tmp_path / "lazy"), summary_only=True)
    (c,) = run.gate().covariance
    assert c.draws == 20 and c.group == "cov-gto@calhoun-shah"


def test_a_resumed_run_recomputes_a_batch_whose_moments_were_lost(tmp_path, capsys):
    """A moments file removed after the run: the same command recomputes
    that batch alone (the part vouches for the file's digest) and the
    statistics are bit for bit the first run's; gate on the damaged run
    refuses it."""
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(_bounded(samples=60))
    argv = ["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only", "--no-progress",
            "--batch-size", "20"]
    assert main(argv) == 0
    first = vv.open_run(tmp_path / "o").gate().covariance[0]
    victim = sorted((tmp_path / "o" / "covariance").iterdir())[1]
    victim.unlink()
    assert main(["gate", str(tmp_path / "o")]) == 2
    capsys.readouterr()
    assert main(argv) == 0
    assert "2 of 3 batches reused" in capsys.readouterr().out
    again = vv.open_run(tmp_path / "o").gate().covariance[0]
    np.testing.assert_array_equal(again.nees, first.nees)
    np.testing.assert_array_equal(again.truth_cov, first.truth_cov)


def test_a_model_whose_map_is_not_finite_is_a_model_error(tmp_path, capsys, monkeypatch):
    """A model returning NaN for a perturbed state (its map then holds NaN)
    failed its group as "no epoch to judge", as if the truth were at fault:
    it is the model's error (exit 2, naming it; issue 31, item 3), never an
    internal error (numpy's SVD raises on a NaN)."""
    from vtxo_validate.models.calhoun_shah import CalhounShah
    real = CalhounShah.propagate

    def nan_when_perturbed(self, batch):
        rho = real(self, batch)
        if len(batch) > 1:      # the map's batch: the nominal and its perturbed states
            rho[1:] = np.nan
        return rho
    monkeypatch.setattr(CalhounShah, "propagate", nan_when_perturbed)
    d = tmp_path / "c"
    d.mkdir()
    (d / "cov.toml").write_text(_bounded(samples=10))
    code = main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--summary-only", "--no-progress",
                 "--batch-size", "1"])
    assert code == 2 and "model 'calhoun-shah': its covariance map is not finite" in capsys.readouterr().err


def test_the_report_draws_at_most_its_cap_of_groups_and_lists_them_all(tmp_path, monkeypatch):
    from vtxo_validate.verdicts import page_sections
    monkeypatch.setattr(page_sections, "MAX_COVARIANCE_DRAWN", 1)
    text = _bounded(models=("calhoun-shah", "hcw"), samples=40, extra_gate="nees_confidence = 0.9\n")
    code, run, out = _run(tmp_path, text, "--summary-only")
    assert [c.passed for c in run.gate().covariance] == [True, False]
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "nees|cov-gto@hcw" in page and "nees|cov-gto@calhoun-shah" not in page   # the inconsistent one drawn
    table = page.split("id='covariance-groups'")[1].split("</table>")[0]
    assert "cov-gto@hcw" in table and "cov-gto@calhoun-shah" in table

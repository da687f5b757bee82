"""Covariance realism's statistics and gate ([gate.covariance]): does a
model's propagated uncertainty match the spread of the truth's draws?

For each covariance group (a dispersed family on one orbit, and one model)
and each of its epochs t_k, from the campaign's merged moments
(:mod:`vtxo_validate.pipeline.covariance`):

- the model's mean m (the model on the nominal case) and its covariance
  P = Phi P0 Phi^T;
- the truth ensemble's mean mu and sample covariance S (n - 1 divisor);
- the mean error |m - mu| against the ensemble's spread sqrt(trace S);
- the draws' average NEES, (1/n) sum_i (x_i - m)^T P^-1 (x_i - m), with
  its two-sided chi-square bounds at the gate's confidence: for a
  consistent model n times the average is chi-square with 3n degrees of
  freedom, so it lies in [chi2(a/2, 3n), chi2(1 - a/2, 3n)] / n at about
  that confidence (Bar-Shalom, Li and Kirubarajan, *Estimation with
  Applications to Tracking and Navigation*, 2001, sec. 5.4);
- the 3-sigma containment: the share of draws inside the model's 99.73 %
  ellipsoid (a consistent model holds 99.73 %);
- the extreme eigenvalues of P^-1 S (the generalized problem S v = l P v):
  how many times the truth's variance exceeds (l > 1) or falls short of
  (l < 1) the model's along its worst axis, that axis in the leader's RTN
  frame (radial, along-track, cross-track; the truth leader's ensemble
  mean).

The gate: with ``nees_confidence = c``, the average NEES lies inside its
bounds at no fewer than the share c of the epochs; with ``max_eigen_ratio
= r``, every eigenvalue lies in [1/r, r] at every epoch. Epochs before
``from_orbit`` (orbits of the nominal case) and epochs where P is
degenerate (its condition number past 1e12) are left out; a group left
with no epoch fails.
"""

import dataclasses

import numpy as np

from vtxo_validate.terminal import num, pct


@dataclasses.dataclass(frozen=True)
class CovarianceStatistics:
    group: str                # "<family>-<orbit>@<model>"
    family: str
    model: str
    draws: int                # draws at the first epoch
    settings: dict            # [gate.covariance]
    t_orbits: np.ndarray      # (K,) the epochs, in orbits of the nominal case
    used: np.ndarray          # (K,) bool: epochs the gate looks at
    nees: np.ndarray          # (K,) average NEES
    nees_bounds: np.ndarray   # (K, 2)
    inside_3sigma: np.ndarray  # (K,) share of draws inside the model's 99.73 % ellipsoid
    eig_min: np.ndarray       # (K,) extreme eigenvalues of P^-1 S
    eig_max: np.ndarray
    worst_axis_rtn: np.ndarray  # (K, 3) unit axis of the eigenvalue farthest from 1, in RTN
    mean_error_km: np.ndarray   # (K,) |m - mu|
    spread_km: np.ndarray       # (K,) sqrt(trace S)
    model_sigma_km: np.ndarray  # (K,) sqrt(trace P)
    truth_cov: np.ndarray       # (K, 3, 3) S in RTN, km^2
    model_cov: np.ndarray       # (K, 3, 3) P in RTN, km^2
    nees_share: float         # share of the used epochs inside the bounds
    passed: bool
    why: str                  # the verdict in words
    kind: str = "requirement"  # "regression": the family's gate is a ceiling, a pass claims no validity
    rank_deficient: np.ndarray = None  # (K,) bool: S singular there (fewer than 4 draws, or a flat spread)
    share_threshold: float = None  # the NEES share the group must reach (calibrated, verdicts/calibration.py)
    eigen_bound_calibrated: float = None  # the eigenvalue spread a consistent model stays within, calibrated
    false_alarm: float = None      # the stated rate at which a consistent model fails the gate

    @property
    def name(self):
        return self.group

    @property
    def description(self):
        return "; ".join(self.parts)

    @property
    def parts(self):
        """The statistics, a phrase each (the terminal prints one a line)."""
        used = self.used
        k = int(used.sum())
        parts = [f"{self.draws:,} draws, {k} epochs"]
        if not k:
            return parts
        if "nees_confidence" in self.settings:
            q = self.nees[used]
            need = (f", at least {100 * self.share_threshold:.1f} % needed" if self.share_threshold is not None
                    else "")
            parts.append(f"average NEES inside its {pct(self.settings['nees_confidence'])} % bounds at "
                         f"{100 * self.nees_share:.1f} % of the epochs{need} (NEES {np.nanmin(q):.3g}-"
                         f"{np.nanmax(q):.3g}, mean {np.nanmean(q):.3g}; 3 when consistent)")
        r = self.settings.get("max_eigen_ratio")
        allowed = max(r, self.eigen_bound_calibrated or 0.0) if r else None
        parts.append(f"eigenvalues of P^-1 S {np.min(self.eig_min[used]):.3g}-{np.max(self.eig_max[used]):.3g}"
                     + (f" (allowed 1/{allowed:.3g}-{allowed:.3g})" if r else "")
                     + (f"; a consistent model's spread stays within {self.eigen_bound_calibrated:.3g}"
                        if self.eigen_bound_calibrated else ""))
        if self.false_alarm is not None:
            parts.append(f"thresholds calibrated by simulation under the model's law: a consistent model fails "
                         f"this gate with probability at most {100 * self.false_alarm:.3g} %")
        if self.rank_deficient is not None and self.rank_deficient[used].any():
            parts.append(f"the truth's spread S is rank-deficient at {int(self.rank_deficient[used].sum())} of {k} "
                         "epochs (its smallest eigenvalues, 0, are round-off: fewer than 4 draws, or a spread "
                         "in a plane)")
        parts.append(f"inside 3 sigma {100 * np.min(self.inside_3sigma[used]):.1f}-"
                     f"{100 * np.max(self.inside_3sigma[used]):.1f} % (99.73 % when consistent)")
        parts.append(f"mean error up to {np.max(self.mean_error_km[used] / self.spread_km[used]):.3g} of the "
                     "truth's spread")
        return parts


#: An eigenvalue of P^-1 S at or below this share of the largest is zero:
#: S is positive semi-definite, and the generalized eigensolver's round-off
#: (about 1e-16 of the largest) gives a singular S's zero eigenvalues as
#: +-1e-17; 1e-12 leaves four orders of margin.
RANK_TOL = 1e-12


def rtn_axes(leader):
    """(K, 3, 3) rows R, T, N of the leader's local frame at each epoch
    (position and velocity (K, 6))."""
    r, v = leader[:, 0:3], leader[:, 3:6]
    R = r / np.linalg.norm(r, axis=1, keepdims=True)
    h = np.cross(r, v)
    N = h / np.linalg.norm(h, axis=1, keepdims=True)
    T = np.cross(N, R)
    return np.stack([R, T, N], axis=1)


def statistics(pred, m):
    """The :class:`CovarianceStatistics` of one group: its prediction (the
    manifest's record) and its merged moments (K, C)."""
    from scipy import linalg, stats

    from vtxo_validate.pipeline.covariance import MAX_CONDITION, condition, scatter_matrix
    from vtxo_validate.terminal import count
    st = dict(pred["settings"])
    n = m[:, 0]
    mu = m[:, 1:4]
    with np.errstate(invalid="ignore", divide="ignore"):
        S = scatter_matrix(m) / np.where(n > 1, n - 1, np.nan)[:, None, None]
        nees = m[:, 10] / m[:, 11]
        inside = m[:, 12] / m[:, 11]
    P = np.asarray(pred["P"], dtype=float)
    mean = np.asarray(pred["mean"], dtype=float)
    t_orb = np.asarray(pred["t_s"], dtype=float) / float(pred["period_s"])
    good_p = condition(P) < MAX_CONDITION
    used = good_p & (n > 1) & (t_orb >= st.get("from_orbit", 0.0) - 1e-12) & (m[:, 11] > 0)
    conf = st.get("nees_confidence", 0.95)
    dof = 3 * np.maximum(m[:, 11], 1)
    bounds = np.stack([stats.chi2.ppf((1 - conf) / 2, dof), stats.chi2.ppf(1 - (1 - conf) / 2, dof)], axis=1) \
        / np.maximum(m[:, 11], 1)[:, None]
    K = len(n)
    eig_min, eig_max = np.full(K, np.nan), np.full(K, np.nan)
    axis = np.full((K, 3), np.nan)
    A = rtn_axes(m[:, 13:19])
    deficient = np.zeros(K, dtype=bool)
    for k in np.flatnonzero(used):
        w, V = linalg.eigh(S[k], P[k])          # S v = w P v, ascending
        # S is positive semi-definite: an eigenvalue below round-off of the
        # largest (negative ones among them) is zero, S rank-deficient there.
        deficient[k] = w[0] <= RANK_TOL * max(w[-1], 0.0)
        w = np.where(w <= RANK_TOL * max(w[-1], 0.0), 0.0, w)
        eig_min[k], eig_max[k] = w[0], w[-1]
        # The eigenvalue farthest from 1 by ratio (a zero one, S singular along it, the farthest).
        with np.errstate(divide="ignore", invalid="ignore"):
            j = 0 if abs(np.log(w[0])) > abs(np.log(w[-1])) else -1
        v = V[:, j] / np.linalg.norm(V[:, j])
        axis[k] = A[k] @ v
    Srtn = np.einsum("kij,kjl,kml->kim", A, S, A)
    Prtn = np.einsum("kij,kjl,kml->kim", A, P, A)
    k_used = int(used.sum())
    inb = (nees >= bounds[:, 0]) & (nees <= bounds[:, 1])
    share = float(inb[used].mean()) if k_used else 0.0
    # The thresholds at a stated false-alarm rate (verdicts/calibration.py): each test at
    # (1 - c) / 2 when both are set, so that a consistent model passes both with probability >= c.
    tests = ("nees_confidence" in st) + ("max_eigen_ratio" in st)
    alpha = (1.0 - conf) / max(1, tests)
    share_need, eig_cal = st.get("nees_confidence", conf), None
    if k_used and pred.get("phi") is not None and pred.get("sd") is not None:
        from vtxo_validate.verdicts.calibration import simulate, thresholds
        shares, spreads = simulate(P[used], np.asarray(pred["phi"], dtype=float)[used],
                                   np.asarray(pred["sd"], dtype=float), m[used, 11], n[used], bounds[used],
                                   f"{pred['prefix']}@{pred['model']}")
        share_need, eig_cal = thresholds(shares, spreads, alpha)
    reasons, ok = [], k_used > 0
    if not k_used and np.nanmax(n, initial=0) < 2:
        reasons.append(f"a group of {count(int(np.nanmax(n, initial=0)), 'draw')} has no spread to compare (draw at "
                       "least 2)")
    elif not k_used:
        reasons.append("no epoch to judge (every epoch before from_orbit, or P degenerate)")
    if "nees_confidence" in st and k_used:
        if share < share_need:
            ok = False
            reasons.append(f"NEES inside its bounds at {100 * share:.1f} % of the epochs < {100 * share_need:.1f} % "
                           f"(a consistent model's share at a {100 * alpha:.3g} % false-alarm rate)")
    if "max_eigen_ratio" in st and k_used:
        r = max(st["max_eigen_ratio"], eig_cal or 0.0)
        lo, hi = float(np.min(eig_min[used])), float(np.max(eig_max[used]))
        if lo < 1.0 / r or hi > r:
            ok = False
            rt = num(r) if r == st["max_eigen_ratio"] else f"{r:.3g}"
            reasons.append(f"eigenvalues of P^-1 S reach {lo:.3g}-{hi:.3g}, outside [1/{rt}, {rt}]"
                           + (f" (the calibrated {eig_cal:.3g} at {100 * alpha:.3g} %, or the given "
                              f"{num(st['max_eigen_ratio'])}, the larger)" if eig_cal else ""))
    return CovarianceStatistics(
        group=f"{pred['prefix']}@{pred['model']}", family=pred["family"], model=pred["model"], draws=int(n[0]),
        settings=st, t_orbits=t_orb, used=used, nees=nees, nees_bounds=bounds, inside_3sigma=inside,
        eig_min=eig_min, eig_max=eig_max, worst_axis_rtn=axis, mean_error_km=np.linalg.norm(mean - mu, axis=1),
        spread_km=np.sqrt(np.trace(S, axis1=1, axis2=2)), model_sigma_km=np.sqrt(np.trace(P, axis1=1, axis2=2)),
        truth_cov=Srtn, model_cov=Prtn, nees_share=share, passed=bool(ok), rank_deficient=deficient,
        share_threshold=share_need, eigen_bound_calibrated=eig_cal, false_alarm=alpha * max(1, tests),
        why="consistent" if ok else "; ".join(reasons), kind=pred.get("kind", "requirement"))


def run_statistics(run_dir, man):
    """The :class:`CovarianceStatistics` of every covariance group of a run
    (its manifest's ``covariance`` record and moments files, merged in plan
    order), in the manifest's group order; () without one."""
    from vtxo_validate.pipeline.covariance import from_json, merge
    from vtxo_validate.pipeline.dataset import read_moments
    rec = man.get("covariance")
    if not rec:
        return ()
    preds = from_json(rec["predictions"])
    acc = {}
    for rel in rec["moments"]:
        for g, mo in read_moments(run_dir, rel).items():
            acc[g] = mo if g not in acc else merge(acc[g], mo)
    out = []
    for g, pred in preds.items():
        if g not in acc:
            from vtxo_validate.errors import RunError
            raise RunError(f"{run_dir}: covariance group {g} has no moments in the run; re-run it")
        out.append(statistics(pred, acc[g]))
    return tuple(out)

"""The covariance test's thresholds at a stated false-alarm rate, by
simulation under the model's own linear-Gaussian law (issue 32, item 1).

The gate's two statistics are taken over a group's epochs together, and the
epochs of one ensemble are strongly correlated: the share of epochs whose
average NEES lies inside its chi-square band is far more variable than a
binomial of independent epochs, and a threshold of ``nees_confidence`` on
it passed a consistent model only 86-88 % of the time at 95 %
(../shared/notes/decisions.md). So the thresholds are taken from the null
distribution of the statistics themselves: draw x0 ~ N(mu0, P0) (the
family's dispersed initial state), push it through the model's own map
(rho(t) = mean(t) + Phi(t) (x0 - mu0)), draw as many draws as the group
has at each epoch, and compute the same statistics on the same epochs;
repeat, and take the thresholds from the quantiles. Under the null (the
truth is the model's linear-Gaussian law) this is exact, up to the
simulation's own sampling error; it keeps the correlation between epochs,
costs matrix products and runs no truth.

- **NEES**: the group passes when its share of epochs inside their bands
  is at least the (1 - a)-quantile's share of the simulated ones, a the
  false-alarm rate of this decision; so a consistent model fails it with
  probability at most a.
- **Eigenvalues**: the simulated groups' largest spread of P^-1 S, max over
  the epochs of max(lambda_max, 1/lambda_min), gives the calibrated bound
  at 1 - a. The decision bound is the larger of it and the user's
  ``max_eigen_ratio`` (which stays a user's tolerance on top of sampling).
- With both tests set, each runs at a = (1 - c) / 2 (Bonferroni), so that
  the group passes a consistent model with probability at least c =
  ``nees_confidence`` (0.95 by default).

The simulation is seeded by the group's name: the same run always gets the
same thresholds, in ``run``, ``gate`` and the report alike.
"""

import hashlib

import numpy as np

#: Simulated groups per calibration. The 5 % quantile of 500 draws of a
#: statistic is within about +-1 % of its true level (binomial sd of the
#: 25th order statistic, sqrt(500 * 0.05 * 0.95) = 4.9 of 500).
SIMULATIONS = 500


def _seed(name):
    return int.from_bytes(hashlib.sha256(f"vtxo-validate calibration|{name}".encode()).digest()[:8], "little")


_CACHE = {}


def simulate(P, phi, sd, n_nees, n_cov, bounds, name, sims=SIMULATIONS):
    """:func:`simulate_group`, once per process for the same inputs (a run,
    its gate and its report judge the same group)."""
    h = hashlib.sha256(name.encode())
    for a in (P, phi, sd, n_nees, n_cov, bounds):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    key = (h.hexdigest(), sims)
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = simulate_group(P, phi, sd, n_nees, n_cov, bounds, name, sims)
    return _CACHE[key]


def simulate_group(P, phi, sd, n_nees, n_cov, bounds, name, sims=SIMULATIONS):
    """(shares (sims,), eigen spreads (sims,)) of ``sims`` groups drawn under
    the model's law, on the epochs given: P (K, 3, 3), phi (K, 3, 6), sd
    (6,) the initial standard deviations, ``n_nees`` and ``n_cov`` (K,) the
    draws the group's NEES and its spread have at each epoch (the first that
    many of a simulated group's draws), ``bounds`` (K, 2) each epoch's band
    of the average NEES.

    Whitened by P = L L^T (W = L^-1 Phi), a draw's NEES is |W dx|^2 and
    P^-1 S has the eigenvalues of W S0 W^T, S0 the draws' own 6 x 6 sample
    covariance of dx = x0 - mu0. So each simulated group costs its draws'
    running moments (n x 36) and three 6 x 6 products an epoch, not a
    propagation of every draw."""
    rng = np.random.default_rng(_seed(name))
    L = np.linalg.cholesky(P)                                   # P = L L^T
    W = np.linalg.solve(L, phi)                                 # (K, 3, 6)
    G = np.einsum("kai,kaj->kij", W, W)                         # W^T W (K, 6, 6): NEES = dx^T G dx
    n_nees = np.asarray(n_nees, dtype=np.int64)
    n_cov = np.asarray(n_cov, dtype=np.int64)
    n_max = int(max(n_nees.max(), n_cov.max()))
    nn = np.maximum(n_nees, 1)[:, None, None]
    nc = np.maximum(n_cov, 2)[:, None, None]
    shares, spreads = np.empty(sims), np.empty(sims)
    for s in range(sims):
        dx = rng.standard_normal((n_max, 6)) * sd               # x0 - mu0 of each draw
        # Running sums over the draws: sum of dx dx^T and of dx, the first j draws at row j.
        outer = np.concatenate([np.zeros((1, 6, 6)), np.cumsum(dx[:, :, None] * dx[:, None, :], axis=0)])
        first = np.concatenate([np.zeros((1, 6)), np.cumsum(dx, axis=0)])
        M = outer[n_nees] / nn                                  # (K, 6, 6) second moments about mu0
        avg = np.einsum("kij,kij->k", G, M)                     # the average NEES at each epoch
        shares[s] = np.mean((avg >= bounds[:, 0]) & (avg <= bounds[:, 1]))
        m1 = first[n_cov]                                       # (K, 6)
        S0 = (outer[n_cov] - m1[:, :, None] * m1[:, None, :] / nc[:, :, 0][:, :, None]) / (nc - 1)
        S = np.einsum("kai,kij,kbj->kab", W, S0, W)             # L^-1 S L^-T, whose eigenvalues are P^-1 S's
        w = np.linalg.eigvalsh(S)
        with np.errstate(divide="ignore"):
            spreads[s] = np.max(np.maximum(w[:, -1], 1.0 / w[:, 0]))
    return shares, spreads


def thresholds(shares, spreads, alpha):
    """(the NEES share a group must reach, the calibrated eigenvalue bound)
    at false-alarm rate ``alpha`` from the simulated statistics: a
    consistent model's share falls below the first, and its spread exceeds
    the second, each with probability at most alpha."""
    share = float(np.quantile(shares, alpha, method="lower"))
    bound = float(np.quantile(spreads, 1.0 - alpha, method="higher"))
    return share, bound

"""Nonlinear truth: both spacecraft under the full (not linearized) gravity field.

The pair is integrated as one 12-component system with shared steps: the
LeaderSat's absolute state and the FollowerSat's state relative to it,

.. math::

    \\ddot{\\mathbf r} = -\\frac{\\mu}{r^3}\\mathbf r, \\qquad
    \\ddot{\\boldsymbol\\rho} = \\frac{\\mu}{r^3}\\left[f(q)\\,\\mathbf r
        - (1 - f(q))\\,\\boldsymbol\\rho\\right],

    q = \\frac{\\boldsymbol\\rho\\cdot(\\boldsymbol\\rho + 2\\mathbf r)}{r^2},\\qquad
    f(q) = 1 - (1+q)^{-3/2}
         = \\frac{q\\,(3 + 3q + q^2)}{(1+q)^{3/2}\\,\\left(1 + (1+q)^{3/2}\\right)},

the Encke-type form of the difference of the two exact accelerations (Battin,
*An Introduction to the Mathematics and Methods of Astrodynamics*, rev. ed.,
sec. 8.3, eq. 8.60 and the f(q) of eq. 8.61). It is exact, not linearized: it
only avoids subtracting two nearly equal accelerations, so the relative state
keeps its full precision at 100 m as at 2,000 km.

Options per case, added to both spacecraft: the Earth's J2 (``j2``, EGM2008;
the relative term is a plain difference, see :func:`encke_rhs`) and the
FollowerSat's PD thrust (``control``, :func:`pd_thrust`), which closes the
formation-keeping loop on the truth.

The integrator is Dormand and Prince's explicit Runge-Kutta 8(5,3) with its
7th-order dense output (Hairer, Norsett and Wanner, *Solving Ordinary
Differential Equations I*, sec. II.10), vectorized over a batch of cases: each
case keeps its own adaptive step size, all cases advance in one array program.
The Butcher tableau is Hairer's, kept as data in :mod:`truth._dop853_tableau`;
the stepping and sampling are ours. Every operation that mixes cases is
elementwise (no matrix product or reduction across the case axis), so a
case's numbers are bit-identical whichever cases share its batch.
"""

import numpy as np

from . import _dop853_tableau as _dop

_NS = _dop.N_STAGES  # 12 stages, plus the FSAL stage
_A = _dop.A[:_NS, :_NS]
_B = _dop.B
_E3 = _dop.E3
_E5 = _dop.E5
_D = _dop.D
_A_EXTRA = _dop.A[_NS + 1:]

_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / 8.0

#: Default tolerances. The relative state is held to 1e-13 of its size plus
#: 1e-12 km; with these the error against exact Kepler stays below 1 mm over
#: four orbits on every registry case (tests/test_truth.py measures it).
RTOL = 1e-13
ATOL_LEADER_KM = 1e-9
ATOL_RHO_KM = 1e-12
_SAMPLE_WINDOW = 64
_MAX_STEPS = 2_000_000


def pd_thrust(y, ctl):
    """The FollowerSat's commanded acceleration, component-major (3, n):
    u = -Kd rho_dot - Kp (rho - R_ref), the stabilizing PD law, fed with the
    true relative state. ctl = (Kp (3, 3, n), Kd (3, 3, n), R_ref (3, n))."""
    kp, kd, r_ref = ctl
    e = y[6:9] - r_ref
    v = y[9:12]
    # Written out, not einsum: elementwise in the case axis (see the module docstring).
    return -np.stack([(kd[i, 0] * v[0] + kd[i, 1] * v[1] + kd[i, 2] * v[2])
                      + (kp[i, 0] * e[0] + kp[i, 1] * e[1] + kp[i, 2] * e[2]) for i in range(3)])


def j2_terms(x, y, z, mu, j2re2, sqrt):
    """The three components of the Earth's J2 acceleration at (x, y, z) km;
    z is the Earth's polar axis, j2re2 = J2 R_e^2 (km^2), ``sqrt`` the square
    root of the arithmetic (numpy's, or heyoka's for its expressions):

    a = -(3/2) J2 mu R_e^2 / r^5 [x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2)]
    (Vallado, eq. 8-30), the gradient of the J2 part of the geopotential.
    """
    r2 = x * x + y * y + z * z
    k = -1.5 * j2re2 * mu / (r2 * r2 * sqrt(r2))
    s = 5.0 * z * z / r2
    return [k * x * (1.0 - s), k * y * (1.0 - s), k * z * (3.0 - s)]


def j2_acceleration(r, mu, j2re2):
    """:func:`j2_terms` component-major: r (3, n) km, mu (n,), j2re2 (n,)."""
    return np.stack(j2_terms(r[0], r[1], r[2], mu, j2re2, np.sqrt))


def encke_terms(x, y, z, px, py, pz, mu, sqrt):
    """The leader's and the relative acceleration of the module docstring's
    equations, component by component: ([a_x, a_y, a_z], [ddrho_x, ...]) for
    the leader at (x, y, z) and the follower at rho = (px, py, pz) from it;
    ``sqrt`` the square root of the arithmetic (numpy's, or heyoka's for its
    expressions), so that both integrators fly the same formulas."""
    r2 = x * x + y * y + z * z
    q = (px * (px + 2.0 * x) + py * (py + 2.0 * y) + pz * (pz + 2.0 * z)) / r2
    s32 = (1.0 + q) * sqrt(1.0 + q)
    f = q * (3.0 + 3.0 * q + q * q) / (s32 * (1.0 + s32))
    k = mu / (r2 * sqrt(r2))
    kf = k * f
    ks = k - kf
    return [-k * x, -k * y, -k * z], [kf * x - ks * px, kf * y - ks * py, kf * z - ks * pz]


def encke_rhs(y, mu, ctl=None, j2re2=None):
    """Time derivative of the pair state, component-major: y is (12, n) with
    rows [r (3), v (3), rho (3), rho_dot (3)]; mu is (n,). With ``ctl`` the
    follower also feels the PD thrust of :func:`pd_thrust`; with ``j2re2``
    (n,) both spacecraft feel the Earth's J2. The relative J2 term is a plain
    difference a_J2(r + rho) - a_J2(r): |a_J2| <= 1.3e-5 km/s^2, so its
    round-off is 3e-21 km/s^2, 1e-11 of the differential J2 at 100 m."""
    a_l, a_r = encke_terms(y[0], y[1], y[2], y[6], y[7], y[8], mu, np.sqrt)
    out = np.empty_like(y)
    out[0:3] = y[3:6]
    out[3:6] = a_l
    out[6:9] = y[9:12]
    out[9:12] = a_r
    if ctl is not None:
        out[9:12] += pd_thrust(y, ctl)
    if j2re2 is not None:
        a_l = j2_acceleration(y[0:3], mu, j2re2)
        out[3:6] += a_l
        out[9:12] += j2_acceleration(y[0:3] + y[6:9], mu, j2re2) - a_l
    return out


def _sumsq(a):
    """Sum of squares over the first axis, row by row in a fixed order (numpy's
    own reduction changes its order with the array's shape)."""
    acc = a[0] * a[0]
    for row in a[1:]:
        acc = acc + row * row
    return acc


def _combine(coef, K, s, n):
    """sum_j coef[j] K[j] over the first s stages, on (12, n) stage arrays,
    accumulated in stage order, elementwise (zero coefficients skipped)."""
    acc = None
    for j in range(s):
        c = coef[j]
        if c != 0.0:
            acc = c * K[j] if acc is None else acc + c * K[j]
    return np.zeros((12, n)) if acc is None else acc


def _sample_dense(grid, nxt, out, acc, sel, t_old, t_new, h_acc, K, ya, y_new, mua, ctla, j2a):
    """Write the samples of ``grid`` inside (t_old, t_new] of the accepted
    steps from DOP853's 7th-order dense output (three extra stages per
    step that holds a sample); advances ``nxt``. Returns the evaluations spent."""
    nfev = 0
    # Samples inside (t_old, t_new] come from the dense output.
    hs = np.flatnonzero(grid[acc, nxt[acc]] <= t_new)
    if hs.size:
        m = hs.size
        Kd = K[:, :, sel[hs]]
        yo, hh = ya[:, sel[hs]], h_acc[hs]
        for s_, a in enumerate(_A_EXTRA, start=_NS + 1):  # autonomous: no stage times
            Kd[s_] = encke_rhs(yo + _combine(a, Kd, s_, m) * hh, mua[sel[hs]],
                               None if ctla is None else tuple(c[..., sel[hs]] for c in ctla),
                               None if j2a is None else j2a[sel[hs]])
        nfev += 3
        dlt = y_new[:, sel[hs]] - yo
        F = np.empty((_dop.INTERPOLATOR_POWER, 12, m))
        F[0] = dlt
        F[1] = hh * Kd[0] - dlt
        F[2] = 2.0 * dlt - hh * (Kd[_NS] + Kd[0])
        for q in range(_D.shape[0]):
            F[3 + q] = hh * _combine(_D[q], Kd, Kd.shape[0], m)
        while True:
            rows = acc[hs]
            cols = nxt[rows][:, None] + np.arange(_SAMPLE_WINDOW)[None, :]
            ins = np.take_along_axis(grid[rows], cols, axis=1) <= t_new[hs][:, None]
            r_i, c_i = np.nonzero(ins)
            k_i = cols[r_i, c_i]
            x = (grid[rows[r_i], k_i] - t_old[hs][r_i]) / hh[r_i]
            yy = np.zeros((12, r_i.size))
            for i, Fi in enumerate(F[::-1]):
                yy += Fi[:, r_i]
                yy *= x if i % 2 == 0 else (1.0 - x)
            out[rows[r_i], k_i] = (yy + yo[:, r_i]).T
            cnt = ins.sum(axis=1)
            nxt[rows] += cnt
            full = cnt == _SAMPLE_WINDOW
            if not np.any(full):
                break
            hs, F, yo, hh = hs[full], F[:, :, full], yo[:, full], hh[full]
    return nfev


def propagate(leader0, follower0, t_eval, mu, n_eval=None, rtol=RTOL,
              atol_leader_km=ATOL_LEADER_KM, atol_rho_km=ATOL_RHO_KM, control=None, j2=None):
    """Propagate a batch of leader/follower pairs under point-mass gravity.

    Parameters
    ----------
    leader0, follower0 : (N, 6) arrays, km and km/s, ECI at t = 0.
    t_eval : (N, T) array, s
        Sample times of each case, increasing from 0; the last sample of case
        i, ``t_eval[i, n_eval[i] - 1]``, is where its integration stops.
        Entries past ``n_eval[i]`` are ignored.
    mu : float or (N,) array, km^3/s^2
    n_eval : (N,) int array, optional; default every column.
    control : optional (Kp (N, 3, 3) s^-2, Kd (N, 3, 3) s^-1, R_ref (N, 3) km)
        Close the PD loop on the truth: the follower thrusts
        u = -Kd rho_dot - Kp (rho - R_ref) (see :func:`pd_thrust`). Steps
        are capped at 2 / |fastest PD pole| (2 s for Kp = Kd = I): fine for
        hours, slow for many orbits.
    j2 : optional bool or (N,) bools
        Add the Earth's J2 (EGM2008) to both spacecraft, for the cases where
        it is true.

    Returns
    -------
    leader : (N, T, 6) array
        Leader ECI state at the samples (NaN past ``n_eval``).
    rho : (N, T, 6) array
        Follower minus leader state at the samples (NaN past ``n_eval``).
    stats : dict
        ``steps`` and ``rejected`` per case, ``nfev`` for the batch.
    """
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    follower0 = np.atleast_2d(np.asarray(follower0, dtype=float))
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    N, T = t_eval.shape
    if n_eval is None:
        n_eval = np.full(N, T, dtype=int)
    n_eval = np.asarray(n_eval, dtype=int)
    mu_all = np.broadcast_to(np.asarray(mu, dtype=float), (N,)).copy()
    t_end = t_eval[np.arange(N), n_eval - 1]
    # Padded grid: +inf past the last sample so the sampler never picks it.
    grid = np.where(np.arange(T)[None, :] < n_eval[:, None], t_eval, np.inf)
    grid = np.concatenate([grid, np.full((N, _SAMPLE_WINDOW), np.inf)], axis=1)

    y = np.ascontiguousarray(np.concatenate([leader0, follower0 - leader0], axis=1).T)
    out = np.full((N, T, 12), np.nan)
    at0 = grid[:, 0] <= 0.0  # samples at t = 0 are the initial state itself
    out[at0, 0] = y[:, at0].T
    nxt = at0.astype(int)

    atol = np.array([atol_leader_km] * 3 + [atol_leader_km * 1e-3] * 3
                    + [atol_rho_km] * 3 + [atol_rho_km * 1e-3] * 3)[:, None]
    if control is not None:
        kp, kd, r_ref = (np.broadcast_to(np.asarray(a, dtype=float), s) for a, s in
                         zip(control, ((N, 3, 3), (N, 3, 3), (N, 3))))
        ctl_all = (np.ascontiguousarray(np.moveaxis(kp, 0, -1)), np.ascontiguousarray(np.moveaxis(kd, 0, -1)),
                   np.ascontiguousarray(r_ref.T))
        # The PD poles (s^2 + Kd s + Kp = 0) make the problem stiff against the
        # orbit. An explicit step near its stability limit lets the step-size
        # controller feed a parasitic oscillation (seen: 3 % noise on |u|);
        # steps within 2/|lambda_max| resolve the loop and keep it clean.
        Z = np.zeros((N, 3, 3))
        lam = np.abs(np.linalg.eigvals(np.block([[Z, np.broadcast_to(np.eye(3), (N, 3, 3))], [-kp, -kd]])))
        h_max = np.where(lam.max(axis=1) > 0, 2.0 / np.maximum(lam.max(axis=1), 1e-300), np.inf)
    else:
        ctl_all = None
        h_max = np.full(N, np.inf)

    if j2 is not None and np.any(j2):
        from .constants import J2_EARTH_EGM2008, R_EARTH_EGM2008_km
        j2_all = np.where(np.broadcast_to(np.asarray(j2, dtype=bool), (N,)),
                          J2_EARTH_EGM2008 * R_EARTH_EGM2008_km ** 2, 0.0)
    else:
        j2_all = None

    def ctl_of(idx):
        return None if ctl_all is None else tuple(a[..., idx] for a in ctl_all)

    def j2_of(idx):
        return None if j2_all is None else j2_all[idx]

    t = np.zeros(N)
    f = encke_rhs(y, mu_all, ctl_all, j2_all)
    # First step: a fraction of the local orbital time scale sqrt(r^3/mu);
    # the controller corrects it within a step or two.
    h = 0.01 * np.sqrt(np.sum(y[0:3] ** 2, axis=0) ** 1.5 / mu_all)
    rejected_last = np.zeros(N, dtype=bool)
    steps = np.zeros(N, dtype=int)
    rejected = np.zeros(N, dtype=int)
    nfev = 1
    active = np.flatnonzero(t_end > 0.0)

    for _ in range(_MAX_STEPS):
        if active.size == 0:
            break
        n = active.size
        ya, ta, mua, ctla, j2a = y[:, active], t[active], mu_all[active], ctl_of(active), j2_of(active)
        ha = np.minimum(np.minimum(h[active], h_max[active]), t_end[active] - ta)
        K = np.empty((_dop.N_STAGES_EXTENDED, 12, n))
        K[0] = f[:, active]
        for s in range(1, _NS):
            K[s] = encke_rhs(ya + _combine(_A[s], K, s, n) * ha, mua, ctla, j2a)
        y_new = ya + _combine(_B, K, _NS, n) * ha
        K[_NS] = encke_rhs(y_new, mua, ctla, j2a)
        nfev += _NS
        scale = atol + np.maximum(np.abs(ya), np.abs(y_new)) * rtol
        err5 = _combine(_E5, K, _NS + 1, n) / scale
        err3 = _combine(_E3, K, _NS + 1, n) / scale
        e5, e3 = _sumsq(err5), _sumsq(err3)
        denom = e5 + 0.01 * e3
        err = np.where(denom > 0.0, ha * e5 / np.sqrt(np.where(denom > 0, denom, 1.0) * 12), 0.0)
        ok = err < 1.0
        with np.errstate(divide="ignore"):
            factor = np.where(err > 0.0, _SAFETY * err ** _ERR_EXP, _MAX_FACTOR)
        factor_ok = np.minimum(_MAX_FACTOR, factor)
        factor_ok = np.where(rejected_last[active], np.minimum(1.0, factor_ok), factor_ok)
        factor_bad = np.maximum(_MIN_FACTOR, factor)
        h[active] = ha * np.where(ok, factor_ok, factor_bad)
        rejected_last[active] = ~ok
        rejected[active[~ok]] += 1
        if np.any(h[active] < 1e-9 * (1.0 + t[active])):
            i = active[np.argmin(h[active])]
            raise RuntimeError(f"truth.propagate: step size underflow in case {i} at "
                               f"t = {t[i]:.3f} s; does the orbit pass through the Earth?")
        if not np.any(ok):
            continue
        sel = np.flatnonzero(ok)
        acc = active[sel]
        t_old = ta[sel]
        h_acc = ha[sel]
        t_new = t_old + h_acc
        t_new = np.where(t_end[acc] - t_new < 1e-12 * t_end[acc], t_end[acc], t_new)
        nfev += _sample_dense(grid, nxt, out, acc, sel, t_old, t_new, h_acc, K, ya, y_new, mua, ctla, j2a)
        t[acc] = t_new
        y[:, acc] = y_new[:, sel]
        f[:, acc] = K[_NS][:, sel]
        steps[acc] += 1
        active = active[t[active] < t_end[active]]
    else:
        raise RuntimeError(f"truth.propagate: more than {_MAX_STEPS} steps")

    return out[..., 0:6], out[..., 6:12], {"steps": steps, "rejected": rejected, "nfev": nfev}

"""The linearized inertial-frame relative-motion model: VTXO paper, eqs. 1-4.

"The VTXO paper" throughout this project: K. Rankin, S. Stochaj, N. Shah,
J. Krizmanic and A. Naseri, *VTXO – Virtual Telescope for X-ray
Observations* (conference paper; the project's copy names no venue), whose
eqs. 1-4 this module implements. For a batch of cases (leading axis N) it
integrates

.. math::

    \\ddot{\\boldsymbol\\delta} = \\Gamma_{GG}\\,\\boldsymbol\\delta
        + \\Gamma_{GG}\\,\\mathbf R_{ref} + \\mathbf u,
    \\qquad \\text{(eq. 1)}

    \\Gamma_{GG} = -\\frac{\\mu}{\\lVert\\mathbf r\\rVert^3}
        \\left(I - 3\\,\\hat{\\mathbf r}\\hat{\\mathbf r}^T\\right),
    \\qquad \\text{(eq. 2)}

    \\mathbf u = -K_d\\,\\dot{\\boldsymbol\\delta} - K_p\\,\\boldsymbol\\delta,
    \\qquad \\text{(eq. 4, stabilizing sign)}

with the state ordered [delta, delta_dot] (eq. 3 orders it [delta_dot,
delta]; the matrix is the same). Sign convention: eqs. 3-4 as printed add
``+[K_d K_p] x``; with positive-definite gains that is unstable, so the code
uses the stabilizing ``u = -K_d delta_dot - K_p delta`` of design.md. A case
that gives gains gives them as the positive matrices K_p (s^-2), K_d (s^-1).

Gamma_GG is evaluated on the LeaderSat's Keplerian position (the reference
orbit), so that with zero gains and delta(0) = 0 the model is exactly the
two-body variational equation and rho_lin = R_ref + delta.

Free drift (no gains) has a closed form: w = R_ref + delta obeys the two-body
variational equation, so w(t) = Phi(t, 0) w(0) (:func:`free_drift_exact`).

Integrators, for any gains: three-stage collocation, Gauss-Legendre (order 6,
A-stable; Hairer, Norsett and Wanner, *Solving ODEs I*, sec. II.7, Table 7.4)
or Radau IIA (order 5, L-stable; Hairer and Wanner, *Solving ODEs II*, sec.
IV.5), the default with gains. The system is linear, so each step is one
batched 9x9 linear system for the stage accelerations (:func:`_stage_matrices`),
solved by a fixed-point sweep when the step is non-stiff and directly when the
gains make it stiff. Steps are evenly spaced in the leader's eccentric
anomaly, which follows the time scale of Gamma_GG along an eccentric orbit;
with gains the first steps grow geometrically from a fraction of the PD
loop's time constant, so its start-up transient is resolved. Samples between
nodes come from quintic Hermite interpolation on delta, delta_dot and
delta_ddot at the two nodes.
"""

import numpy as np

from vtxo_validate.orbital import jit
from vtxo_validate.orbital.hermite import quintic_on_panels
from vtxo_validate.orbital.kepler import anomaly_constants, anomaly_guess, kepler_increment, kepler_tangent

_S15 = np.sqrt(15.0)
#: Gauss-Legendre s = 3 Butcher tableau (Hairer-Norsett-Wanner, Table 7.4).
GL3_A = np.array([
    [5 / 36, 2 / 9 - _S15 / 15, 5 / 36 - _S15 / 30],
    [5 / 36 + _S15 / 24, 2 / 9, 5 / 36 - _S15 / 24],
    [5 / 36 + _S15 / 30, 2 / 9 + _S15 / 15, 5 / 36],
])
GL3_B = np.array([5 / 18, 4 / 9, 5 / 18])
GL3_C = np.array([0.5 - _S15 / 10, 0.5, 0.5 + _S15 / 10])

_S6 = np.sqrt(6.0)
#: Radau IIA s = 3 Butcher tableau (order 5, L-stable, stiffly accurate;
#: Hairer and Wanner, *Solving ODEs II*, sec. IV.5, Table 5.6).
RADAU_A = np.array([
    [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
    [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
    [(16 - _S6) / 36, (16 + _S6) / 36, 1 / 9],
])
RADAU_B = RADAU_A[2].copy()
RADAU_C = np.array([(4 - _S6) / 10, (4 + _S6) / 10, 1.0])
_TABLEAUS = {"gl3": (GL3_A, GL3_B, GL3_C), "radau": (RADAU_A, RADAU_B, RADAU_C)}

#: Default steps per orbit, evenly spaced in eccentric anomaly. With 480 the
#: integration error over four orbits of an e = 0.72 GTO is 3e-10 of the
#: separation (self-convergence against 4,000 steps per orbit, whose own
#: round-off floor is 7e-10), seven orders of magnitude under the model error
#: the harness measures; tests/test_linear.py checks it against the two-body
#: state transition matrix.
STEPS_PER_ORBIT = 480
#: Growth factor of the graded start-up steps of a run with gains: 1.1
#: holds the start-up transient to 2e-6 of |u| against SciPy's Radau (1.5: 1.5e-3).
_GROWTH = 1.1
#: First start-up step, as a fraction of the fastest PD time scale.
_H0_FRACTION = 0.025


def fastest_pd_pole(kp, kd):
    """|fastest pole| (1/s) of the PD loop delta'' = -Kd delta' - Kp delta,
    the largest |eigenvalue| of [[0, I], [-Kp, -Kd]], for gains (..., 3, 3)."""
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    Z = np.zeros(kp.shape)
    eye = np.broadcast_to(np.eye(3), kp.shape)
    return np.abs(np.linalg.eigvals(np.block([[Z, eye], [-kp, -kd]]))).max(axis=-1)


def gravity_gradient(r, mu):
    """Gamma_GG of eq. 2 for positions r (..., 3); mu broadcasts against r[..., 0]."""
    rn2 = np.sum(r * r, axis=-1)
    rn = np.sqrt(rn2)
    k = -np.asarray(mu) / (rn2 * rn)
    rhat = r / rn[..., None]
    G = 3.0 * rhat[..., :, None] * rhat[..., None, :]
    G = np.eye(3) - G
    return k[..., None, None] * G


def _leader_at_dE(consts, dE):
    """Leader position and dt/dE at eccentric-anomaly increments dE (N, ...).

    Closed form, no Kepler solve: Lagrange's f and g in the eccentric-anomaly
    increment (Curtis, eqs. 3.69-3.70), and Kepler's equation read from E to t.
    """
    r0v, v0v, r0, a, n, sig = consts
    ex = (1,) * (dE.ndim - 1)
    shp = (-1,) + ex
    r0, a, n, sig = (x.reshape(shp) for x in (r0, a, n, sig))
    s, c = np.sin(dE), np.cos(dE)
    one_m_c = 2.0 * np.sin(0.5 * dE) ** 2  # 1 - cos dE without cancellation
    t = (dE + sig * one_m_c - (1.0 - r0 / a) * s) / n
    f = 1.0 - a / r0 * one_m_c
    g = (sig * one_m_c + r0 / a * s) / n
    r = a + (r0 - a) * c + sig * a * s
    pos = f[..., None] * r0v.reshape((-1,) + ex + (3,)) + g[..., None] * v0v.reshape((-1,) + ex + (3,))
    return pos, t, r / (n * a)


def propagate_linear(leader0, R_ref, delta0, t_eval, mu, n_eval=None, kp=None, kd=None,
                     steps_per_orbit=STEPS_PER_ORBIT, velocity=True, method="auto"):
    """Solve eqs. 1-4 for a batch of cases.

    ``method``: "exact" (free drift only: the closed-form solution
    ``delta = Phi(t, 0) [R_ref + delta0_p; delta0_v] - [R_ref; 0]``, see
    :func:`free_drift_exact`), "gl3" (Gauss-Legendre, order 6, A-stable),
    "radau" (Radau IIA, order 5, L-stable), or "auto": exact when there are
    no gains, else radau. With gains of 1 the PD poles (s^2 + s + 1 = 0, time
    constant 2 s) are far faster than any step in E; an L-stable method damps
    their unresolved transient, while Gauss-Legendre (|R(inf)| = 1) would
    carry it along undamped.

    Parameters
    ----------
    leader0 : (N, 6) leader ECI state at t = 0, km and km/s
    R_ref : (N, 3) desired follower-minus-leader vector, km (fixed in ECI)
    delta0 : (N, 6) initial [delta, delta_dot], km and km/s
    t_eval : (N, T) sample times from 0, s; entries past n_eval are ignored
    mu : (N,) or float, km^3/s^2
    kp, kd : (N, 3, 3) gains (s^-2, s^-1); None for free drift
    velocity : bool, interpolate delta_dot too (else its columns are NaN)

    Returns
    -------
    (N, T, 6) array: [delta, delta_dot] at the samples (NaN past n_eval).
    """
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    N = leader0.shape[0]
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    T = t_eval.shape[1]
    n_eval = np.full(N, T) if n_eval is None else np.asarray(n_eval, dtype=int)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,)).copy()
    R_ref = np.broadcast_to(np.asarray(R_ref, dtype=float), (N, 3))
    delta0 = np.broadcast_to(np.asarray(delta0, dtype=float), (N, 6))
    zero = np.zeros((N, 3, 3))
    kp = zero if kp is None else np.broadcast_to(np.asarray(kp, dtype=float), (N, 3, 3))
    kd = zero if kd is None else np.broadcast_to(np.asarray(kd, dtype=float), (N, 3, 3))
    has_kd = bool(np.any(kd))
    free = not (has_kd or np.any(kp))
    if method == "auto":
        method = "exact" if free else "radau"
    if method == "exact":
        if not free:
            raise ValueError("propagate_linear: method 'exact' holds for free drift only (zero gains)")
        return free_drift_exact(leader0, R_ref, delta0, t_eval, mu, n_eval, velocity)
    if method not in _TABLEAUS:
        raise ValueError(f"propagate_linear: unknown method {method!r}; "
                         "use 'auto', 'exact', 'gl3' or 'radau'")
    t_end = t_eval[np.arange(N), n_eval - 1]

    # The independent variable is the leader's eccentric-anomaly increment
    # (a Sundman transformation, dt = r/(n a) dE): even steps in E are short
    # at perigee, where Gamma_GG changes fastest, and long at apogee.
    r0v, v0v = leader0[:, 0:3], leader0[:, 3:6]
    ac = anomaly_constants(leader0, mu, "propagate_linear")
    r0, a, n = ac.r0, ac.a, ac.n
    consts = (r0v, v0v, r0, a, n, ac.esinE0)
    dE_end = _dE_at_time(consts, t_end)
    H = 2.0 * np.pi / steps_per_orbit
    # Steps of size H, the last one partial, zero-length steps as padding so
    # that the whole batch moves in lockstep. With gains, the first steps
    # grow geometrically from 1/40 of the PD loop's fastest time scale, so
    # that the start-up transient is resolved, not just damped.
    if free:
        pre = np.zeros((N, 0))
    else:
        rate = fastest_pd_pole(kp, kd)  # 1/s
        h0 = np.minimum(_H0_FRACTION / np.maximum(rate, 1e-300) * n * a / r0, H)  # in E
        K = int(np.ceil(np.log(H / h0.min()) / np.log(_GROWTH))) + 1
        pre = np.minimum(h0[:, None] * _GROWTH ** np.arange(K)[None, :], H)
        before = np.concatenate([np.zeros((N, 1)), np.cumsum(pre, axis=1)[:, :-1]], axis=1)
        pre = np.clip(dE_end[:, None] - before, 0.0, pre)
    rest = dE_end - pre.sum(axis=1)
    L2 = int(np.ceil(max(rest.max(), 0.0) / H * (1.0 - 1e-14)))
    Hs = np.concatenate([pre, np.clip(rest[:, None] - H * np.arange(L2)[None, :], 0.0, H)], axis=1)
    L = Hs.shape[1]
    E_nodes = np.concatenate([np.zeros((N, 1)), np.cumsum(Hs, axis=1)], axis=1)
    last = np.count_nonzero(Hs, axis=1)  # real steps come first, padding after
    E_nodes = np.where(np.arange(L + 1)[None, :] >= last[:, None], dE_end[:, None], E_nodes)
    pos_n, t_nodes, _ = _leader_at_dE(consts, E_nodes)
    t_nodes[:, 0] = 0.0
    t_nodes[np.arange(N), last] = t_end
    G_nodes = gravity_gradient(pos_n, mu[:, None])

    A, B, C = _TABLEAUS[method]
    xp = delta0[:, 0:3].copy()
    xv = delta0[:, 3:6].copy()
    Xp = np.empty((N, L + 1, 3))
    Xv = np.empty((N, L + 1, 3))
    Xp[:, 0], Xv[:, 0] = xp, xv
    eye9 = np.eye(9)
    chunk = 128
    for j0 in range(0, L, chunk):
        j1 = min(L, j0 + chunk)
        J, P, q, U, Hb = _stage_matrices(consts, mu, kp, kd, R_ref, (A, B, C), E_nodes[:, j0:j1],
                                         Hs[:, j0:j1], has_kd)
        nl = j1 - j0
        rho_c = np.abs(J).sum(axis=-1).max(axis=(0, 2))  # contraction bound per step
        x = np.concatenate([xp, xv], axis=1)[..., None]  # (N, 6, 1)
        for jj in range(nl):
            rhs = P[:, jj] @ x + q[:, jj]
            if rho_c[jj] < 0.1:
                m = int(np.ceil(np.log(1e-17) / np.log(max(rho_c[jj], 1e-300)))) - 1
                Ka = rhs
                for _ in range(max(m, 0)):
                    Ka = rhs + J[:, jj] @ Ka
            else:  # stiff step (large gains): direct solve of (I - J) Ka = rhs
                Ka = np.linalg.solve(eye9 - J[:, jj], rhs)
            dx = U[:, jj] @ Ka
            dx[:, 0:3] += Hb[:, jj, None, None] * x[:, 3:6]
            x = x + dx
            Xp[:, j0 + jj + 1] = x[:, 0:3, 0]
            Xv[:, j0 + jj + 1] = x[:, 3:6, 0]
        xp, xv = x[:, 0:3, 0], x[:, 3:6, 0]

    Xa = (np.einsum("nlab,nlb->nla", G_nodes - kp[:, None], Xp)
          - np.einsum("nab,nlb->nla", kd, Xv)
          + np.einsum("nlab,nb->nla", G_nodes, R_ref))
    return _hermite_samples(t_nodes, Xp, Xv, Xa, t_eval, n_eval, velocity)


#: Samples per chunk of the closed form: 16k doubles, 128 kB per temporary.
_CHUNK_SAMPLES = 16_384


def free_drift_exact(leader0, R_ref, delta0, t_eval, mu, n_eval=None, velocity=True, compiled=True):
    """Eq. 1 with u = 0, solved in closed form.

    With Gamma_GG on the leader's Keplerian position and R_ref fixed in ECI,
    w = R_ref + delta obeys w'' = Gamma_GG w, the two-body variational
    equation, so w(t) = Phi(t, 0) w(0) with Phi the two-body state transition
    matrix and w(0) = [R_ref + delta0_p; delta0_v]. Phi w(0) comes from
    :func:`vtxo_validate.orbit.kepler_tangent` on the sample times directly:
    no steps, no interpolation, exact to round-off. Arguments and return as
    :func:`propagate_linear`. With ``velocity`` false and heyoka installed,
    the positions come from a compiled kernel of the same closed form
    (:mod:`vtxo_validate.orbital.tangent_kernel`, Lagrange's f and g in the
    eccentric anomaly, to round-off of this one); ``compiled = False``
    keeps this numpy form, the kernel's oracle.
    """
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    N = leader0.shape[0]
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    T = t_eval.shape[1]
    n_eval = np.full(N, T) if n_eval is None else np.asarray(n_eval, dtype=int)
    R_ref = np.broadcast_to(np.asarray(R_ref, dtype=float), (N, 3))
    delta0 = np.broadcast_to(np.asarray(delta0, dtype=float), (N, 6))
    w0 = np.concatenate([R_ref + delta0[:, 0:3], delta0[:, 3:6]], axis=1)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,))
    todo = np.arange(N)
    if not velocity and compiled and jit.available():
        # Positions by the compiled kernel; the cases it hands back, and only
        # those, by the numpy form below (tangent_kernel.py).
        from vtxo_validate.orbital.tangent_kernel import free_drift_positions
        w = np.empty((N, T, 6))
        w[..., 3:6] = np.nan
        ok = free_drift_positions(leader0, w0, t_eval, mu, n_eval, w[..., 0:3].transpose(2, 0, 1), R_ref)
        todo = np.flatnonzero(~ok)
    else:
        w = np.full((N, T, 6), np.nan)
    # In chunks of cases whose temporaries stay in the CPU cache (the
    # tangent is ~80 elementwise operations; on whole batches they ran from
    # memory at 2-3x the cost). Elementwise, so chunking changes no bit.
    step = max(1, _CHUNK_SAMPLES // max(T, 1))
    ac = anomaly_constants(leader0, mu)
    for a in range(0, len(todo), step):
        b = todo[a:a + step]
        # Kepler's equation on the dense grid, from a quintic start (round-off only).
        guess = anomaly_guess(ac.n[b, None] * t_eval[b], ac.esinE0[b], ac.ecosE0[b])
        if velocity:
            w[b] = kepler_tangent(leader0[b], w0[b], t_eval[b], mu[b], anomaly_guess=guess)[1]
        else:
            w[b, :, 0:3] = kepler_tangent(leader0[b], w0[b], t_eval[b], mu[b], positions_only=True,
                                          anomaly_guess=guess)[1]
        w[b, :, 0:3] -= R_ref[b, None, :]
    w[np.arange(T)[None, :] >= n_eval[:, None]] = np.nan
    return w


def free_drift_rho(leader0, sep0, relv0, t_eval, mu, n_eval):
    """The paper's model's rho_lin = R_ref + delta (N, T, 3), NaN past each
    case's n_eval samples, for free drift with R_ref = sep0 and delta(0) =
    [0, relv0]: w's positions, straight from the compiled kernel, as a
    view of a component-major (3, N, T) array (the comparator kernel's
    layout); :func:`free_drift_exact` without it, and for a case it hands back."""
    leader0 = np.asarray(leader0, dtype=float)
    N, T = np.shape(t_eval)
    n_eval = np.asarray(n_eval, dtype=int)
    delta0 = np.concatenate([np.zeros_like(sep0), relv0], axis=1)
    if not jit.available():
        return sep0[:, None, :] + free_drift_exact(leader0, sep0, delta0, t_eval, mu, n_eval, velocity=False)[..., 0:3]
    from vtxo_validate.orbital.tangent_kernel import free_drift_positions
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,))
    cm = np.empty((3, N, T))
    ok = free_drift_positions(leader0, np.concatenate([sep0, relv0], axis=1), t_eval, mu, n_eval, cm)
    rho = cm.transpose(1, 2, 0)
    if not ok.all():
        b = np.flatnonzero(~ok)
        rho[b] = sep0[b, None, :] + free_drift_exact(leader0[b], sep0[b], delta0[b], t_eval[b], mu[b], n_eval[b],
                                                     velocity=False, compiled=False)[..., 0:3]
    rho[np.arange(T)[None, :] >= n_eval[:, None]] = np.nan
    return rho


def _stage_matrices(consts, mu, kp, kd, R_ref, tableau, E0, Hc, has_kd):
    """The linear maps of one chunk of collocation steps, for every case.

    Steps start at eccentric-anomaly offsets E0 (N, l) with sizes Hc (N, l).
    With stage accelerations Ka (9 = 3 stages x 3 axes), each step solves
    Ka = P [xp; xv] + q + J Ka and advances x by U Ka (+ Hb xv on the
    position). Returns J (N, nl, 9, 9), P (N, nl, 9, 6), q (N, nl, 9, 1),
    U (N, nl, 6, 9), Hb (N, l).
    """
    A, B, C = tableau
    N, nl = Hc.shape
    E_st = E0[..., None] + Hc[..., None] * C  # (N, nl, 3)
    pos_s, _, tau = _leader_at_dE(consts, E_st)
    Gs = gravity_gradient(pos_s, mu[:, None, None])  # (N, nl, 3, 3, 3)
    Gi = Gs - kp[:, None, None]
    tG = tau[..., None, None] * Gi
    At = np.einsum("ij,nlj,jk->nlik", A, tau, A)  # A diag(tau) A
    ct = np.einsum("ij,nlj->nli", A, tau)
    btau = np.einsum("j,nlj->nl", B, tau)
    bta = np.einsum("j,nlj,jk->nlk", B, tau, A)
    J = (Hc[..., None, None, None, None] ** 2 * At[:, :, :, None, :, None] * tG[:, :, :, :, None, :])
    if has_kd:
        J = J - (Hc[..., None, None, None, None] * (tau[..., None] * A)[:, :, :, None, :, None]
                 * kd[:, None, None, :, None, :])
    J = J.reshape(N, nl, 9, 9)
    P = np.empty((N, nl, 3, 3, 6))
    P[..., 0:3] = tG
    P[..., 3:6] = (Hc[..., None] * ct)[..., None, None] * tG
    if has_kd:
        P[..., 3:6] -= tau[..., None, None] * kd[:, None, None]
    P = P.reshape(N, nl, 9, 6)
    q = (tau[..., None] * np.einsum("nlsab,nb->nlsa", Gs, R_ref)).reshape(N, nl, 9, 1)
    U = np.empty((N, nl, 6, 3, 3))
    U[:, :, 0:3] = (Hc[..., None] ** 2 * bta)[..., None, :, None] * np.eye(3)[:, None, :]
    U[:, :, 3:6] = (Hc[..., None] * B)[..., None, :, None] * np.eye(3)[:, None, :]
    U = U.reshape(N, nl, 6, 9)
    Hb = Hc * btau
    return J, P, q, U, Hb


def _dE_at_time(consts, t):
    """Eccentric-anomaly increment reached at time t (N,) (whole periods apart)."""
    r0v, v0v, r0, a, n, sig = consts
    P = 2.0 * np.pi / n
    k = np.floor(t / P)
    return kepler_increment(n * (t - k * P), sig, 1.0 - r0 / a) + 2.0 * np.pi * k


def _hermite_samples(tn, Xp, Xv, Xa, t_eval, n_eval, velocity=True):
    """The quintic Hermite (:func:`vtxo_validate.orbital.hermite.quintic_on_panels`)
    of (p, v, a) node data onto the samples: (N, T, 6), positions and, with
    ``velocity``, their derivative; NaN past each case's samples."""
    N, T = t_eval.shape
    # Padded zero-length steps sit at the end: each case's panels are its
    # strictly increasing part.
    panels = np.array([int(np.searchsorted(tn[i], tn[i, -1], side="left")) for i in range(N)])
    out = np.full((N, T, 6), np.nan)
    res = quintic_on_panels(tn, panels, Xp, Xv, Xa, t_eval, derivative=velocity)
    pos, vel = res if velocity else (res, None)
    out[..., 0:3] = np.moveaxis(pos, 1, 2)
    if velocity:
        out[..., 3:6] = np.moveaxis(vel, 1, 2)
    out[np.arange(T)[None, :] >= n_eval[:, None]] = np.nan
    return out

"""Orbit set-up and the LeaderSat's Keplerian motion, for the linear model.

Element conversion follows GMAT's Keplerian set (sma, ecc, inc, raan, aop,
ta) in the EarthMJ2000Eq frame. The propagation uses universal variables with
Stumpff functions (Vallado, *Fundamentals of Astrodynamics and Applications*,
4th ed., Algorithm 8), a different formulation from the eccentric-anomaly
oracle in ``truth.kepler`` so that one bug cannot hide in both.
"""

import numpy as np

_MAX_NEWTON = 60  # universal-variable Newton converges in < 10 steps once the period is removed


def elements_to_state(sma_km, ecc, inc, raan, aop, ta, mu):
    """ECI state (..., 6) in km, km/s from Keplerian elements (angles in rad).

    .. math:: p = a(1-e^2),\\; r = p/(1 + e\\cos\\nu),\\;
       \\mathbf r = R_3(-\\Omega) R_1(-i) R_3(-\\omega)\\,[r\\cos\\nu, r\\sin\\nu, 0]

    (Vallado, Algorithm 10, COE2RV).
    """
    a, e, i, O, w, nu = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                              (sma_km, ecc, inc, raan, aop, ta)))
    p = a * (1.0 - e * e)
    r = p / (1.0 + e * np.cos(nu))
    sq = np.sqrt(mu / p)
    r_pf = np.stack([r * np.cos(nu), r * np.sin(nu), np.zeros_like(r)], axis=-1)
    v_pf = np.stack([-sq * np.sin(nu), sq * (e + np.cos(nu)), np.zeros_like(r)], axis=-1)
    cO, sO, ci, si, cw, sw = np.cos(O), np.sin(O), np.cos(i), np.sin(i), np.cos(w), np.sin(w)
    Q = np.stack([
        np.stack([cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si], axis=-1),
        np.stack([sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si], axis=-1),
        np.stack([sw * si, cw * si, ci], axis=-1),
    ], axis=-2)
    return np.concatenate([np.einsum("...ij,...j->...i", Q, r_pf),
                           np.einsum("...ij,...j->...i", Q, v_pf)], axis=-1)


def period_s(state, mu):
    """Keplerian period (s) of ECI states (..., 6)."""
    r = np.linalg.norm(state[..., 0:3], axis=-1)
    v2 = np.sum(state[..., 3:6] ** 2, axis=-1)
    a = 1.0 / (2.0 / r - v2 / mu)
    return 2.0 * np.pi * np.sqrt(a ** 3 / mu)


def _stumpff(psi):
    """c2, c3 for psi >= 0 (elliptic); half-angle form avoids cancellation."""
    sp = np.sqrt(np.maximum(psi, 0.0))
    small = psi < 1e-8
    psi_safe = np.where(small, 1.0, psi)
    sp_safe = np.where(small, 1.0, sp)
    c2 = np.where(small, 0.5 - psi / 24.0,
                  2.0 * np.sin(0.5 * sp_safe) ** 2 / psi_safe)
    c3 = np.where(small, 1.0 / 6.0 - psi / 120.0,
                  (sp_safe - np.sin(sp_safe)) / (psi_safe * sp_safe))
    return c2, c3


def kepler_states(state0, t, mu):
    """Leader states on its Keplerian orbit at times t.

    Parameters
    ----------
    state0 : (N, 6) array, km, km/s, at t = 0
    t : (N, ...) array of times, s (any trailing shape)
    mu : (N,) array or float, km^3/s^2

    Returns
    -------
    (N, ..., 6) array of states.
    """
    state0 = np.asarray(state0, dtype=float)
    t = np.asarray(t, dtype=float)
    N = state0.shape[0]
    extra = (1,) * (t.ndim - 1)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,)).reshape((N,) + extra)
    r0v = state0[:, 0:3].reshape((N,) + extra + (3,))
    v0v = state0[:, 3:6].reshape((N,) + extra + (3,))
    r0 = np.linalg.norm(r0v, axis=-1)
    v0sq = np.sum(v0v ** 2, axis=-1)
    sig0 = np.sum(r0v * v0v, axis=-1) / np.sqrt(mu)
    alpha = 2.0 / r0 - v0sq / mu
    if np.any(alpha <= 0.0):
        raise ValueError("kepler_states: the leader orbit is not elliptic")
    P = 2.0 * np.pi / np.sqrt(mu * alpha ** 3)
    tr = t - P * np.floor(t / P)  # whole periods removed: chi stays in [0, 2 pi sqrt(a))
    smu = np.sqrt(mu)
    chi = smu * alpha * tr
    for _ in range(_MAX_NEWTON):
        psi = alpha * chi * chi
        c2, c3 = _stumpff(psi)
        chi2 = chi * chi
        r = chi2 * c2 + sig0 * chi * (1.0 - psi * c3) + r0 * (1.0 - psi * c2)
        F = sig0 * chi2 * c2 + (1.0 - r0 * alpha) * chi2 * chi * c3 + r0 * chi - smu * tr
        d = F / r
        chi = chi - d
        if np.all(np.abs(d) < 1e-13 * (1.0 + np.abs(chi))):
            break
    else:
        raise RuntimeError(f"kepler_states: universal-variable Newton did not converge in {_MAX_NEWTON} steps")
    psi = alpha * chi * chi
    c2, c3 = _stumpff(psi)
    chi2 = chi * chi
    r = chi2 * c2 + sig0 * chi * (1.0 - psi * c3) + r0 * (1.0 - psi * c2)
    f = 1.0 - chi2 * c2 / r0
    g = tr - chi2 * chi * c3 / smu
    fd = smu / (r * r0) * chi * (psi * c3 - 1.0)
    gd = 1.0 - chi2 * c2 / r
    out = np.empty(t.shape + (6,))
    out[..., 0:3] = f[..., None] * r0v + g[..., None] * v0v
    out[..., 3:6] = fd[..., None] * r0v + gd[..., None] * v0v
    return out

"""Exact two-body motion: the oracle of the truth integrator.

The state is propagated with Lagrange's f and g functions written in the
eccentric-anomaly difference, with Kepler's equation solved by a bounded
Newton iteration (Curtis, *Orbital Mechanics for Engineering Students*,
3rd ed., eqs. 3.14 and 3.69-3.70 in eccentric-anomaly form). The formulation
has no singularity for circular or equatorial orbits, only for non-elliptic
ones, which are refused.

All functions take arrays with a leading case axis.
"""

import numpy as np

_MAX_NEWTON = 50  # Newton on Kepler's equation converges in < 10 steps for e < 0.99


def _solve_kepler(M, e):
    """Eccentric anomaly E with E - e sin E = M, for M in [-pi, pi]."""
    # Danby's starter keeps Newton monotone for every e < 1.
    E = M + 0.85 * e * np.sign(np.sin(M))
    for _ in range(_MAX_NEWTON):
        f = E - e * np.sin(E) - M
        dE = f / (1.0 - e * np.cos(E))
        E = E - dE
        if np.all(np.abs(dE) < 1e-15 * (1.0 + np.abs(E))):
            return E
    raise RuntimeError("Kepler's equation did not converge in "
                       f"{_MAX_NEWTON} Newton steps (e up to {np.max(e):.6f})")


def kepler_propagate(state0, t, mu):
    """States on exact two-body orbits.

    Parameters
    ----------
    state0 : (N, 6) array, km and km/s
        Initial ECI states at t = 0.
    t : (N, T) or (T,) array, s
        Times since the initial state.
    mu : float or (N,) array, km^3/s^2

    Returns
    -------
    (N, T, 6) array of states, km and km/s.
    """
    state0 = np.asarray(state0, dtype=float)
    N = state0.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=float), (N, np.shape(t)[-1]))
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,))[:, None]
    r0 = state0[:, None, 0:3]
    v0 = state0[:, None, 3:6]
    r0n = np.linalg.norm(state0[:, 0:3], axis=1)[:, None]
    v0sq = np.sum(state0[:, 3:6] ** 2, axis=1)[:, None]
    rv = np.sum(state0[:, 0:3] * state0[:, 3:6], axis=1)[:, None]
    inv_a = 2.0 / r0n - v0sq / mu
    if np.any(inv_a <= 0.0):
        raise ValueError("kepler_propagate: orbit is not elliptic "
                         "(specific energy >= 0)")
    a = 1.0 / inv_a
    n = np.sqrt(mu * inv_a ** 3)
    ecosE0 = 1.0 - r0n * inv_a
    esinE0 = rv / np.sqrt(mu * a)
    e = np.hypot(ecosE0, esinE0)
    E0 = np.arctan2(esinE0, ecosE0)
    M0 = E0 - esinE0
    # Whole revolutions are taken out of n*t before Newton: keeps M small.
    nt = n * t
    k = np.floor(nt / (2.0 * np.pi))
    M = nt - 2.0 * np.pi * k
    Mt = np.remainder(M0 + M + np.pi, 2.0 * np.pi) - np.pi
    E = _solve_kepler(Mt, np.broadcast_to(e, Mt.shape))
    dE = E - E0
    # E - E0 equals M - e(sin E - sin E0) only modulo 2 pi: bring it back.
    dE = dE + 2.0 * np.pi * np.round((M - (dE - e * np.sin(E) + esinE0)) / (2.0 * np.pi))
    s, c = np.sin(dE), np.cos(dE)
    f = 1.0 - a / r0n * (1.0 - c)
    g = (M - (dE - s)) / n
    r = a + (r0n - a) * c + esinE0 * a * s
    fdot = -np.sqrt(mu * a) / (r * r0n) * s
    gdot = 1.0 - a / r * (1.0 - c)
    out = np.empty((N, t.shape[1], 6))
    out[..., 0:3] = f[..., None] * r0 + g[..., None] * v0
    out[..., 3:6] = fdot[..., None] * r0 + gdot[..., None] * v0
    return out


def state_to_elements(state, mu):
    """Classical elements (a, e, i, raan, aop, ta) in km and radians, (N, 6).

    Used by the tests to check the harness's element conversion from the
    other side. raan and aop are set to 0 where undefined (equatorial,
    circular); the true anomaly is then measured from the node or the x axis.
    """
    state = np.asarray(state, dtype=float)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), state.shape[:1])
    r, v = state[:, 0:3], state[:, 3:6]
    rn = np.linalg.norm(r, axis=1)
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=1)
    nvec = np.cross(np.array([0.0, 0.0, 1.0]), h)
    nn = np.linalg.norm(nvec, axis=1)
    evec = np.cross(v, h) / mu[:, None] - r / rn[:, None]
    e = np.linalg.norm(evec, axis=1)
    a = 1.0 / (2.0 / rn - np.sum(v * v, axis=1) / mu)
    inc = np.arccos(np.clip(h[:, 2] / hn, -1.0, 1.0))
    tiny = 1e-11
    raan = np.where(nn > tiny * hn, np.arctan2(nvec[:, 1], nvec[:, 0]), 0.0)
    node = np.where((nn > tiny * hn)[:, None], nvec / np.maximum(nn, 1e-300)[:, None],
                    np.array([1.0, 0.0, 0.0]))
    hhat = h / hn[:, None]
    # Angles in the orbit plane measured from the node direction.
    def _angle_from_node(x):
        return np.arctan2(np.sum(np.cross(node, x) * hhat, axis=1), np.sum(node * x, axis=1))
    u = _angle_from_node(r)
    aop = np.where(e > tiny, _angle_from_node(evec), 0.0)
    ta = u - aop
    wrap = lambda x: np.remainder(x, 2.0 * np.pi)  # noqa: E731
    return np.stack([a, e, inc, wrap(raan), wrap(aop), wrap(ta)], axis=1)

"""Orbit set-up and the LeaderSat's Keplerian motion, for the model under test.

The one home of the model side's two-body arithmetic: element conversion
(GMAT's Keplerian set, sma, ecc, inc, raan, aop, ta, in EarthMJ2000Eq), the
vis-viva semi-major axis, the eccentric-anomaly constants and Kepler's
equation in the anomaly's increment (:func:`kepler_increment`), and the
universal-variable propagation with Stumpff functions (Vallado,
*Fundamentals of Astrodynamics and Applications*, 4th ed., Algorithm 8)
with its exact tangent.

Independence from the truth: the free-drift model (:func:`kepler_tangent`)
and :func:`kepler_states` use universal variables, a formulation apart from
the eccentric-anomaly solver of ``truth.kepler``. The controlled model's
collocation grid (:mod:`vtxo_validate.orbital.linear`) steps the leader in
its eccentric anomaly, the same formulation as the truth's oracle, so there
the independence is of code only; its tests use SciPy's integrators and a
leader from the truth as the oracle instead.
"""

from typing import NamedTuple

import numpy as np

from vtxo_validate.orbital.hermite import quintic_on_panels
from vtxo_validate.orbital.newton import FLOOR, newton


def elements_to_state(sma_km, ecc, inc, raan, aop, ta, mu):
    """ECI state (..., 6) in km, km/s from Keplerian elements (angles in rad).

    .. math:: p = a(1-e^2),\\; r = p/(1 + e\\cos\\nu),\\;
       \\mathbf r = R_3(-\\Omega) R_1(-i) R_3(-\\omega)\\,[r\\cos\\nu, r\\sin\\nu, 0]

    (Vallado, Algorithm 10, COE2RV).
    """
    a, e, i, Om, w, nu = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                              (sma_km, ecc, inc, raan, aop, ta)))
    p = a * (1.0 - e * e)
    r = p / (1.0 + e * np.cos(nu))
    sq = np.sqrt(mu / p)
    r_pf = np.stack([r * np.cos(nu), r * np.sin(nu), np.zeros_like(r)], axis=-1)
    v_pf = np.stack([-sq * np.sin(nu), sq * (e + np.cos(nu)), np.zeros_like(r)], axis=-1)
    cO, sO, ci, si, cw, sw = np.cos(Om), np.sin(Om), np.cos(i), np.sin(i), np.cos(w), np.sin(w)
    Q = np.stack([
        np.stack([cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si], axis=-1),
        np.stack([sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si], axis=-1),
        np.stack([sw * si, cw * si, ci], axis=-1),
    ], axis=-2)
    return np.concatenate([np.einsum("...ij,...j->...i", Q, r_pf),
                           np.einsum("...ij,...j->...i", Q, v_pf)], axis=-1)


def semi_major_axis(r, v, mu):
    """Vis-viva semi-major axis (km) of position/velocity arrays (..., 3):
    1/a = 2/|r| - |v|^2/mu; negative for an unbound state."""
    return 1.0 / (2.0 / np.linalg.norm(r, axis=-1) - np.sum(v * v, axis=-1) / mu)


def period_s(state, mu):
    """Keplerian period (s) of ECI states (..., 6)."""
    a = semi_major_axis(state[..., 0:3], state[..., 3:6], mu)
    return 2.0 * np.pi * np.sqrt(a ** 3 / mu)


class AnomalyConstants(NamedTuple):
    """Eccentric-anomaly constants of initial states (N, 6): |r0|, a, the
    mean motion n, e sin E0 and e cos E0 (all (N,))."""

    r0: np.ndarray
    a: np.ndarray
    n: np.ndarray
    esinE0: np.ndarray
    ecosE0: np.ndarray


def anomaly_constants(state0, mu, who="anomaly_constants"):
    """:class:`AnomalyConstants` of elliptic states (N, 6); ValueError otherwise.

    e cos E0 = 1 - r0/a and e sin E0 = r0 . v0 / sqrt(mu a) (Vallado, eqs. 2-9)."""
    r0v, v0v = state0[..., 0:3], state0[..., 3:6]
    a = semi_major_axis(r0v, v0v, mu)
    if np.any(a <= 0.0):
        raise ValueError(f"{who}: the leader orbit is not elliptic")
    r0 = np.linalg.norm(r0v, axis=-1)
    return AnomalyConstants(r0, a, np.sqrt(mu / a ** 3), np.sum(r0v * v0v, axis=-1) / np.sqrt(mu * a),
                            1.0 - r0 / a)


def kepler_increment(M, esinE0, ecosE0, iterations=None, start=None):
    """The eccentric-anomaly increment dE reached after a mean-anomaly
    increment M, from Kepler's equation written in the increment,

    .. math:: \\Delta E + e\\sin E_0\\,(1 - \\cos\\Delta E) - e\\cos E_0 \\sin\\Delta E = M,

    by :func:`~vtxo_validate.orbital.newton.newton` from Danby's start
    E = M_abs + 0.85 e sgn(sin M_abs) (Vallado, sec. 2.2), on M less its
    whole revolutions (each adds 2 pi to dE exactly). With ``iterations``
    it takes exactly that many steps (a starter); otherwise each element
    stops at its root, its residual at the round-off of its evaluation,
    8 eps (1 + |dE| + |M|) (near perigee of e >~ 0.9 orbits the step cannot
    get below 1e-15: it is the residual over 1 - e cos E). ``start``, an
    increment near the root (shaped as M), replaces Danby's.
    """
    M = np.asarray(M, dtype=float)
    k = np.floor(M / (2.0 * np.pi))
    M = M - 2.0 * np.pi * k
    E0 = np.arctan2(esinE0, ecosE0)
    e = np.hypot(esinE0, ecosE0)
    if start is None:
        M_abs = E0 - esinE0 + M
        x = M_abs + 0.85 * e * np.sign(np.sin(M_abs)) - E0
    else:
        x = np.asarray(start, dtype=float) - 2.0 * np.pi * k

    bound = FLOOR * (1.0 + np.abs(M))

    def evaluate(x):
        s, c = np.sin(x), np.cos(x)
        f = x + esinE0 * (1.0 - c) - ecosE0 * s - M
        return f / (1.0 + esinE0 * s - ecosE0 * c), np.abs(f) <= bound + FLOOR * np.abs(x), ()
    x = newton(x, evaluate, "kepler_increment", iterations)[0]
    return x + 2.0 * np.pi * k


#: Panels an orbit of :func:`anomaly_guess` (and of the second-order model's
#: quadrature), uniform in eccentric anomaly, up to e = 0.724. Past it the
#: functions of the anomaly have poles at E = +-i acosh(1/e) closing in on
#: the real axis, and panels grow as 1 / acosh(1/e): 87 an orbit at
#: e = 0.9, 127 at 0.95.
PANELS_PER_ORBIT = 48
_E_PANELS = 0.724


def panels_per_orbit(e, base=PANELS_PER_ORBIT):
    """Panels an orbit for eccentricities e (N,): ``base`` up to e = 0.724,
    then base acosh(1/0.724) / acosh(1/e)."""
    e = np.clip(np.asarray(e, dtype=float), 0.0, 1.0 - 1e-12)
    scale = np.arccosh(1.0 / _E_PANELS) / np.arccosh(1.0 / np.maximum(e, _E_PANELS))
    return np.ceil(base * np.maximum(scale, 1.0) - 1e-6).astype(int)


def anomaly_panels(dE_end, e, base=PANELS_PER_ORBIT):
    """Panel ends uniform in the eccentric-anomaly increment, from 0 to
    dE_end (N,), :func:`panels_per_orbit` of eccentricities e (N,) an orbit:
    (J (N,) panels, dEb (N, max J + 1)), each case's ends past its own J
    repeating its last (padding)."""
    J = np.maximum(1, np.ceil(dE_end * panels_per_orbit(e, base) / (2 * np.pi))).astype(int)
    Jm = int(J.max())
    return J, np.minimum(np.arange(Jm + 1)[None, :] / J[:, None], 1.0) * dE_end[:, None]


def anomaly_guess(M, esinE0, ecosE0, base=PANELS_PER_ORBIT):
    """A start for Kepler's equation on dense grids: the eccentric-anomaly
    increment at mean-anomaly increments M (N, T) >= 0, by a quintic Hermite
    in M on panels uniform in the anomaly, where M(dE) is explicit (Kepler's
    equation evaluated) with dE' = 1 / (1 - e cos E) and
    dE'' = -e sin E dE'^3. Within 6e-8 rad at e = 0.724, 3e-8 at 0.9 and 0.95
    (with the panels of :func:`panels_per_orbit`) and 1e-12 at 0.01, so
    Newton's method from it converges in two or three steps.
    Any M is taken (outside [0, max M] the end values are held); it is a
    start only, never the answer. Each case reads its own panels only, so
    the start, and with it the root's last bits, never depend on the batch."""
    M = np.asarray(M, dtype=float)
    N, T = M.shape
    if N == 0 or T == 0:
        return np.zeros((N, T))
    esinE0 = np.broadcast_to(np.asarray(esinE0, dtype=float), (N,))
    ecosE0 = np.broadcast_to(np.asarray(ecosE0, dtype=float), (N,))
    dE_max = kepler_increment(np.maximum(np.max(M, axis=1), 0.0), esinE0, ecosE0)
    J, Eb = anomaly_panels(dE_max, np.hypot(esinE0, ecosE0), base)       # (N, Jm+1)
    sd, cd = np.sin(Eb), np.cos(Eb)
    es, ec = esinE0[:, None], ecosE0[:, None]
    Mb = Eb + es * (1.0 - cd) - ec * sd
    d1 = 1.0 / (1.0 - (ec * cd - es * sd))
    d2 = -(es * cd + ec * sd) * d1 ** 3
    return quintic_on_panels(Mb, J, Eb[..., None], d1[..., None], d2[..., None], M)[:, 0]


#: Below this |psi| the Stumpff functions come from their Taylor series, which
#: has no cancellation; six terms leave a truncation error under 1e-20.
_PSI_SERIES = 1e-2


def _stumpff(psi):
    """c2(psi), c3(psi) for elliptic psi >= 0 (Vallado, eqs. 2-52 and 2-53).

    Real or complex psi (complex for the complex-step tangent): the branch is
    chosen on the real part, and every operation is analytic in psi.
    """
    small = np.real(psi) < _PSI_SERIES
    ps = np.where(small, 1.0, psi)
    sp = np.sqrt(ps)
    c2 = 2.0 * np.sin(0.5 * sp) ** 2 / ps  # half-angle form of (1 - cos sqrt(psi)) / psi
    c3 = (sp - np.sin(sp)) / (ps * sp)
    if np.any(small):
        z = np.where(small, psi, 0.0)
        c2s = 1 / 2 - z * (1 / 24 - z * (1 / 720 - z * (1 / 40320 - z * (1 / 3628800 - z / 479001600))))
        c3s = 1 / 6 - z * (1 / 120 - z * (1 / 5040 - z * (1 / 362880 - z * (1 / 39916800 - z / 6227020800))))
        c2 = np.where(small, c2s, c2)
        c3 = np.where(small, c3s, c3)
    return c2, c3


def _starter(r0, sig0, alpha, mu, tr):
    """Starting universal anomaly chi = sqrt(a) (E - E0) from four Newton steps
    of :func:`kepler_increment`; the universal-variable Newton iteration then
    needs one or two steps to converge."""
    dE = kepler_increment(np.sqrt(mu * alpha ** 3) * tr, sig0 * np.sqrt(alpha), 1.0 - r0 * alpha, iterations=4)
    return dE / np.sqrt(alpha)


class _Orbit(NamedTuple):
    """The universal-variable set-up of a batch of initial states, shaped to
    broadcast against the sample times t (N, ...)."""

    r0v: np.ndarray
    v0v: np.ndarray
    r0: np.ndarray
    smu: np.ndarray
    sig0: np.ndarray
    alpha: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    k: np.ndarray     # whole periods removed from t
    tr: np.ndarray    # t - k P: chi stays in [0, 2 pi sqrt(a))


def _orbit(state0, t, mu, who="kepler_states"):
    N = state0.shape[0]
    extra = (1,) * (t.ndim - 1)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,)).reshape((N,) + extra)
    r0v = state0[:, 0:3].reshape((N,) + extra + (3,))
    v0v = state0[:, 3:6].reshape((N,) + extra + (3,))
    r0 = np.sqrt(np.sum(r0v * r0v, axis=-1))  # no conjugate: analytic for complex step
    smu = np.sqrt(mu)
    sig0 = np.sum(r0v * v0v, axis=-1) / smu
    alpha = 2.0 / r0 - np.sum(v0v * v0v, axis=-1) / mu  # 1/a by vis-viva, with no norm: analytic for complex step
    if np.any(np.real(alpha) <= 0.0):
        raise ValueError(f"{who}: the leader orbit is not elliptic")
    P = 2.0 * np.pi / np.sqrt(mu * alpha ** 3)
    k = np.floor(np.real(t / P))
    return _Orbit(r0v, v0v, r0, smu, sig0, alpha, mu, P, k, t - P * k)


def _solve_chi(o, chi=None, steps=None):
    """Universal anomaly at the times of ``o`` by Newton's method.

    With ``chi`` given (the converged root of the real problem), ``steps``
    Newton steps refine it in the arithmetic of ``o``, which is how the
    complex-step tangent gets the implicit derivative of Kepler's equation.
    """
    if chi is None:
        chi = _starter(o.r0, o.sig0, o.alpha, o.mu, o.tr)
    t_term = o.smu * o.tr

    def evaluate(x):
        psi = o.alpha * x * x
        c2, c3 = _stumpff(psi)
        x2 = x * x
        terms = (o.sig0 * x2 * c2, (1.0 - o.r0 * o.alpha) * x2 * x * c3, o.r0 * x)
        r = x2 * c2 + o.sig0 * x * (1.0 - psi * c3) + o.r0 * (1.0 - psi * c2)
        F = terms[0] + terms[1] + terms[2] - t_term
        floor = np.abs(F) <= FLOOR * (np.abs(terms[0]) + np.abs(terms[1]) + np.abs(terms[2]) + np.abs(t_term))
        return F / r, floor, ()
    return newton(chi, evaluate, "kepler_states: universal-variable", steps)[0]


def _fg(o, chi, positions_only=False, stumpff=None):
    """psi, c2, c3, r and the Lagrange coefficients f, g, f_dot, g_dot at chi
    (f_dot and g_dot None with ``positions_only``); ``stumpff``, (c2, c3)
    already evaluated at chi, is used as given."""
    chi2 = chi * chi
    psi = o.alpha * chi2
    c2, c3 = _stumpff(psi) if stumpff is None else stumpff
    r = chi2 * c2 + o.sig0 * chi * (1.0 - psi * c3) + o.r0 * (1.0 - psi * c2)
    f = 1.0 - chi2 * c2 / o.r0
    g = o.tr - chi2 * chi * c3 / o.smu
    if positions_only:
        return psi, c2, c3, r, f, g, None, None
    fd = o.smu / (r * o.r0) * chi * (psi * c3 - 1.0)
    gd = 1.0 - chi2 * c2 / r
    return psi, c2, c3, r, f, g, fd, gd


def _combine_fg(f, g, fd, gd, a, b):
    """[f a + g b, fd a + gd b] (..., 6) for vectors a, b (..., 3)."""
    out = np.empty(f.shape + (6,), dtype=np.result_type(f, a))
    out[..., 0:3] = f[..., None] * a + g[..., None] * b
    out[..., 3:6] = fd[..., None] * a + gd[..., None] * b
    return out


def _kepler(state0, t, mu, chi=None, steps=None):
    """f and g propagation in universal variables; real or complex state0.
    Returns (states (N, ..., 6), chi); ``chi`` and ``steps`` as :func:`_solve_chi`."""
    o = _orbit(state0, t, mu)
    chi = _solve_chi(o, chi, steps)
    _, _, _, _, f, g, fd, gd = _fg(o, chi)
    return _combine_fg(f, g, fd, gd, o.r0v, o.v0v), chi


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
    return _kepler(np.asarray(state0, dtype=float), np.asarray(t, dtype=float), mu)[0]


def _stumpff_prime(psi, c2, c3):
    """dc2/dpsi and dc3/dpsi (Vallado, eq. 2-54 differentiated; series near 0)."""
    small = np.real(psi) < _PSI_SERIES
    ps = np.where(small, 1.0, psi)
    d2 = (1.0 - ps * c3 - 2.0 * c2) / (2.0 * ps)
    d3 = (c2 - 3.0 * c3) / (2.0 * ps)
    if np.any(small):
        z = np.where(small, psi, 0.0)
        d2s = -1 / 24 + z * (2 / 720 - z * (3 / 40320 - z * (4 / 3628800 - z * 5 / 479001600)))
        d3s = -1 / 120 + z * (2 / 5040 - z * (3 / 362880 - z * (4 / 39916800 - z * 5 / 6227020800)))
        d2 = np.where(small, d2s, d2)
        d3 = np.where(small, d3s, d3)
    return d2, d3


def kepler_tangent(state0, dstate0, t, mu, positions_only=False, anomaly_guess=None):
    """Keplerian states and their exact directional derivative.

    Returns ``(x(t), Phi(t, 0) dstate0)``, both (N, ..., 6): the two-body
    state transition matrix applied to the initial perturbations ``dstate0``
    (N, 6), without forming the matrix. It is the forward-mode derivative of
    the universal-variable solution above, term by term: Kepler's equation is
    solved once, the anomaly's derivative comes from the implicit-function
    theorem, d chi = -(dF at fixed chi) / (dF/d chi) with dF/d chi = r, and
    f, g, f_dot, g_dot are differentiated through chi, psi = alpha chi^2 and
    the Stumpff functions. Exact to round-off; tests compare it with a
    complex-step derivative and with finite differences of truth's Kepler.

    ``positions_only=True`` returns ``(None, position part (N, ..., 3))`` and
    skips the velocity terms: the free-drift model needs no more. With
    ``dstate0`` of shape (N, M, 6) and t (N, K), Kepler's equation is solved
    once for all M directions: the derivatives come out (N, K, M, 6) (or
    (N, K, M, 3)), e.g. the matrix's columns with M = 6 and the identity.

    ``anomaly_guess`` (shaped as t), an eccentric-anomaly increment from the
    initial state within ~1e-6 rad of the one at t, replaces the starter and
    the universal-variable iteration: Kepler's equation in the eccentric
    anomaly is solved from it by :func:`kepler_increment` (two or three
    steps), which changes the answer by round-off only (tested).
    """
    state0 = np.asarray(state0, dtype=float)
    dstate0 = np.asarray(dstate0, dtype=float)
    t = np.asarray(t, dtype=float)
    many = dstate0.ndim == 3  # (N, M, 6): M directions at once, t (N, K) -> (N, K, M, 6)
    o = _orbit(state0, t[..., None] if many else t, mu, "kepler_tangent")
    if anomaly_guess is None:
        chi = _solve_chi(o)
    else:
        # Kepler's equation in the eccentric anomaly, from the guess, on the
        # time less its whole periods; chi = sqrt(a) dE is then its root.
        dE = np.asarray(anomaly_guess, dtype=float)
        dE = (dE[..., None] if many else dE) - 2.0 * np.pi * o.k
        sa = np.sqrt(o.alpha)
        dE = kepler_increment(o.smu * o.alpha * sa * o.tr, o.sig0 * sa, 1.0 - o.r0 * o.alpha, start=dE)
        chi = dE / sa
    return _tangent(o, chi, dstate0, many, positions_only)


def kepler_tangent_at_anomaly(state0, dstate0, dE, mu, positions_only=False):
    """:func:`kepler_tangent` at given eccentric-anomaly increments instead
    of given times: Kepler's equation is not solved but evaluated.

    dE (N, K) >= 0 is the anomaly reached from the initial state, in rad.
    With chi = sqrt(a) (dE - 2 pi k), k the whole orbits in dE, the time is
    t = k P + (sig0 chi^2 c2 + (1 - r0 alpha) chi^3 c3 + r0 chi) / sqrt(mu),
    Kepler's equation in universal variables, so chi is its root at t to
    round-off and the tangent is the one at fixed t. Returns ``(t (N, K),
    x, d)`` with x and d as :func:`kepler_tangent` returns them.
    """
    state0 = np.asarray(state0, dtype=float)
    dstate0 = np.asarray(dstate0, dtype=float)
    dE = np.asarray(dE, dtype=float)
    many = dstate0.ndim == 3
    o, chi, stumpff = _orbit_at_anomaly(state0, dE[..., None] if many else dE, mu, "kepler_tangent_at_anomaly")
    t = o.tr + o.k * o.P
    x, d = _tangent(o, chi, dstate0, many, positions_only, stumpff)
    return (t[..., 0] if many else t), x, d


def _orbit_at_anomaly(state0, dE, mu, who):
    """:func:`_orbit` and chi at anomaly increments dE instead of times:
    k = the whole orbits in dE, chi = sqrt(a) (dE - 2 pi k), and the reduced
    time tr from Kepler's equation in universal variables, evaluated."""
    o = _orbit(state0, np.zeros_like(dE), mu, who)
    k = np.floor(dE / (2.0 * np.pi))
    chi = (dE - 2.0 * np.pi * k) / np.sqrt(o.alpha)
    psi = o.alpha * chi * chi
    c2, c3 = _stumpff(psi)
    tr = (o.sig0 * chi * chi * c2 + (1.0 - o.r0 * o.alpha) * chi ** 3 * c3 + o.r0 * chi) / o.smu
    return o._replace(k=k, tr=tr), chi, (c2, c3)


def _sum_of_products(scalars, vectors):
    """sum_i scalars[i] vectors[i] (..., 3), one component at a time, summed
    in order: elementwise, so each sample's bits never depend on the batch."""
    out = []
    for j in range(3):
        acc = scalars[0] * vectors[0][..., j]
        for a, v in zip(scalars[1:], vectors[1:]):
            acc = acc + a * v[..., j]
        out.append(acc)
    return np.stack(out, axis=-1)


def _tangent(o, chi, dstate0, many, positions_only, stumpff=None):
    """The body of :func:`kepler_tangent` at the converged anomaly chi of ``o``."""
    r0v, v0v, r0, smu = o.r0v, o.v0v, o.r0, o.smu
    if many:
        dr0v, dv0v = dstate0[:, None, :, 0:3], dstate0[:, None, :, 3:6]
    else:
        dr0v = dstate0[:, 0:3].reshape(r0v.shape[:1] + (1,) * (chi.ndim - 1) + (3,))
        dv0v = dstate0[:, 3:6].reshape(dr0v.shape)
    dot = lambda a, b: np.sum(a * b, axis=-1)
    d_r0 = dot(r0v, dr0v) / r0
    d_sig0 = (dot(dr0v, v0v) + dot(r0v, dv0v)) / smu
    d_alpha = -2.0 * d_r0 / (r0 * r0) - 2.0 * dot(v0v, dv0v) / o.mu
    (f, g, fd, gd), (d_f, d_g, d_fd, d_gd) = _partials(o, chi, d_r0, d_sig0, d_alpha, positions_only,
                                                       stumpff=stumpff)
    if not many:
        # d(f r0 + g v0) = df r0 + dg v0 + f dr0 + g dv0, and the same for the
        # velocity, a component at a time on contiguous arrays (a (..., 1) x
        # (..., 3) broadcast costs 4x as much; a matrix product per case
        # would be BLAS, whose summation order changes with the batch size).
        pos = _sum_of_products((d_f, d_g, f, g), (r0v, v0v, dr0v, dv0v))
        if positions_only:
            return None, pos
        vel = _sum_of_products((d_fd, d_gd, fd, gd), (r0v, v0v, dr0v, dv0v))
        return _combine_fg(f, g, fd, gd, r0v, v0v), np.concatenate([pos, vel], axis=-1)
    if positions_only:
        return None, (d_f[..., None] * r0v + d_g[..., None] * v0v) + (f[..., None] * dr0v + g[..., None] * dv0v)
    # d(f r0 + g v0) = df r0 + f dr0 + dg v0 + g dv0, and the same for the velocity.
    if many:
        e = lambda x: x[..., None]  # noqa: E731
        dpos = e(d_f) * r0v + e(d_g) * v0v + e(f) * dr0v + e(g) * dv0v
        dvel = e(d_fd) * r0v + e(d_gd) * v0v + e(fd) * dr0v + e(gd) * dv0v
        return _combine_fg(f, g, fd, gd, r0v, v0v)[..., 0, :], np.concatenate([dpos, dvel], axis=-1)
    return (_combine_fg(f, g, fd, gd, r0v, v0v),
            _combine_fg(d_f, d_g, d_fd, d_gd, r0v, v0v) + _combine_fg(f, g, fd, gd, dr0v, dv0v))


def _partials(o, chi, d_r0, d_sig0, d_alpha, positions_only=False, extra=False, stumpff=None):
    """f, g, f_dot, g_dot at chi and their changes for changes d_r0, d_sig0,
    d_alpha of the three invariants of the initial state (|r0|, r0.v0 /
    sqrt(mu), 1/a) at fixed time: through chi by the implicit-function
    theorem, d chi = -(dF at fixed chi) / r, and through psi = alpha chi^2
    and the Stumpff functions. With ``extra`` the changes carry one more
    trailing axis than chi (several at once); ``positions_only`` skips
    d f_dot and d g_dot (returned as None)."""
    r0, smu, sig0, alpha, P, k = o.r0, o.smu, o.sig0, o.alpha, o.P, o.k
    chi2 = chi * chi
    psi, c2, c3, r, f, g, fd, gd = _fg(o, chi, positions_only, stumpff)
    c2p, c3p = _stumpff_prime(psi, c2, c3)
    base = (f, g, fd, gd)
    if extra:
        chi, chi2, psi, c2, c3, r, c2p, c3p, r0, smu, sig0, alpha, P, k = (
            x[..., None] for x in (chi, chi2, psi, c2, c3, r, c2p, c3p, r0, smu, sig0, alpha, P, k))
    d_tr = 1.5 * k * P * d_alpha / alpha  # -k dP, with dP = -1.5 P d_alpha / alpha
    # Kepler's equation F = sig0 chi^2 c2 + (1 - r0 alpha) chi^3 c3 + r0 chi - sqrt(mu) tr = 0.
    dpsi_a = d_alpha * chi2  # psi's change at fixed chi
    dF = (d_sig0 * chi2 * c2 + sig0 * chi2 * c2p * dpsi_a
          - (d_r0 * alpha + r0 * d_alpha) * chi2 * chi * c3
          + (1.0 - r0 * alpha) * chi2 * chi * c3p * dpsi_a + d_r0 * chi - smu * d_tr)
    d_chi = -dF / r
    d_psi = dpsi_a + 2.0 * alpha * chi * d_chi
    d_c2, d_c3 = c2p * d_psi, c3p * d_psi
    d_chi2c2 = 2.0 * chi * d_chi * c2 + chi2 * d_c2
    d_f = -d_chi2c2 / r0 + chi2 * c2 * d_r0 / (r0 * r0)
    d_g = d_tr - (3.0 * chi2 * d_chi * c3 + chi2 * chi * d_c3) / smu
    if positions_only:
        return base, (d_f, d_g, None, None)
    d_r = (d_chi2c2 + d_sig0 * chi * (1.0 - psi * c3) + sig0 * d_chi * (1.0 - psi * c3)
           - sig0 * chi * (d_psi * c3 + psi * d_c3) + d_r0 * (1.0 - psi * c2)
           - r0 * (d_psi * c2 + psi * d_c2))
    A = smu / (r * r0)
    d_A = -A * (d_r / r + d_r0 / r0)
    d_fd = (d_A * chi + A * d_chi) * (psi * c3 - 1.0) + A * chi * (d_psi * c3 + psi * d_c3)
    d_gd = -d_chi2c2 / r + chi2 * c2 * d_r / (r * r)
    return base, (d_f, d_g, d_fd, d_gd)


class FactoredSTM(NamedTuple):
    """The two-body state transition matrix in factored form, at K anomalies
    of N orbits. With x(t) = f r0 + g v0 and f, g, f_dot, g_dot depending on
    the initial state only through its three invariants q = (|r0|,
    r0.v0 / sqrt(mu), 1/a), with gradients G (3 x 6),

        Phi[0:3] = [f I, g I] + r0 (df/dq G) + v0 (dg/dq G),
        Phi[3:6] = [f_dot I, g_dot I] + r0 (df_dot/dq G) + v0 (dg_dot/dq G).

    Applying it, or its position rows' transpose, costs a few products of
    3-vectors instead of a 6 x 6 matrix, and forming it costs three
    derivatives of f, g, f_dot, g_dot instead of six tangents."""

    t: np.ndarray       # (N, K) s
    x: np.ndarray       # (N, K, 6) the Keplerian states
    fg: np.ndarray      # (N, K, 4) f, g, f_dot, g_dot
    dfg: np.ndarray     # (N, K, 4, 3) their partials in q
    r0v: np.ndarray     # (N, 1, 3)
    v0v: np.ndarray     # (N, 1, 3)
    G: np.ndarray       # (N, 1, 3, 6)

    def apply(self, d):
        """Phi d for d (N, 6) or (N, K, 6): (N, K, 6), or (N, K, 3) from a
        positions-only factorization. Elementwise sums in a fixed order, a
        component at a time (each sample's bits never depend on the batch)."""
        m = self.fg.shape[-1] // 2                                                 # 1: positions, 2: both
        G = self.G[:, 0]                                                           # (N, 3, 6)
        if d.ndim == 2:
            d = d[:, None, :]                                                      # (N, 1, 6)
        q = [_ordered(tuple(G[:, None, i, j] * d[..., j] for j in range(6))) for i in range(3)]   # dq (N, K)
        r0, v0 = self.r0v[:, 0], self.v0v[:, 0]                                    # (N, 3)
        blocks = []
        for i in range(m):
            c_f = _ordered(tuple(self.dfg[..., 2 * i, k] * q[k] for k in range(3)))
            c_g = _ordered(tuple(self.dfg[..., 2 * i + 1, k] * q[k] for k in range(3)))
            f, g = self.fg[..., 2 * i], self.fg[..., 2 * i + 1]
            blocks += [f * d[..., j] + g * d[..., 3 + j] + c_f * r0[:, None, j] + c_g * v0[:, None, j]
                       for j in range(3)]
        return np.stack(blocks, axis=-1)

    def at(self, k):
        """The factorization at the anomalies k (a slice of the K axis)."""
        return self._replace(t=self.t[:, k], x=self.x[:, k], fg=self.fg[:, k], dfg=self.dfg[:, k])

    def transpose_positions(self, a):
        """Phi[0:3]^T a for a (N, K, 3): (N, K, 6)."""
        r0, v0, G = self.r0v[:, 0], self.v0v[:, 0], self.G[:, 0]
        ra = _ordered(tuple(r0[:, None, j] * a[..., j] for j in range(3)))
        va = _ordered(tuple(v0[:, None, j] * a[..., j] for j in range(3)))
        c = [self.dfg[..., 0, i] * ra + self.dfg[..., 1, i] * va for i in range(3)]   # (N, K) each
        f, g = self.fg[..., 0], self.fg[..., 1]
        return np.stack([(f if j < 3 else g) * a[..., j % 3]
                         + _ordered(tuple(c[i] * G[:, None, i, j] for i in range(3))) for j in range(6)], axis=-1)


def _ordered(terms):
    """The sum of the terms, left to right."""
    acc = terms[0]
    for x in terms[1:]:
        acc = acc + x
    return acc


def kepler_stm_at_anomaly(state0, dE, mu, positions_only=False):
    """The two-body state transition matrix at eccentric-anomaly increments
    dE (N, K) >= 0, as a :class:`FactoredSTM`; the times as
    :func:`kepler_tangent_at_anomaly`. ``positions_only`` factors the
    position rows alone (``fg`` (N, K, 2), ``x`` the positions), about half
    the work. Tests compare it with the columns of :func:`kepler_tangent`."""
    state0 = np.asarray(state0, dtype=float)
    dE = np.asarray(dE, dtype=float)
    o, chi, stumpff = _orbit_at_anomaly(state0, dE, mu, "kepler_stm_at_anomaly")
    eye = np.eye(3)
    base, parts = _partials(o, chi, eye[0], eye[1], eye[2], positions_only, extra=True, stumpff=stumpff)
    f, g, fd, gd = base
    if positions_only:
        base, parts = base[:2], parts[:2]
        x = f[..., None] * o.r0v + g[..., None] * o.v0v
    else:
        x = _combine_fg(f, g, fd, gd, o.r0v, o.v0v)
    r0v, v0v, r0 = o.r0v, o.v0v, o.r0[..., None]
    # Gradients of q = (|r0|, r0.v0 / sqrt(mu), 1/a = 2/|r0| - |v0|^2/mu) in [r0, v0].
    z = np.zeros_like(r0v)
    G = np.stack([np.concatenate([r0v / r0, z], axis=-1),
                  np.concatenate([v0v, r0v], axis=-1) / o.smu[..., None],
                  np.concatenate([-2.0 * r0v / r0 ** 3, -2.0 * v0v / o.mu[..., None]], axis=-1)], axis=-2)
    return FactoredSTM(o.tr + o.k * o.P, x, np.stack(base, axis=-1), np.stack(parts, axis=-2), r0v, v0v, G)


def kepler_tangent_complex_step(state0, dstate0, t, mu, h=1e-100):
    """The same derivative by complex step (Squire and Trapp, SIAM Review 40,
    1998): Im x(state0 + i h s dstate0) / (h s), every operation analytic, no
    subtraction. Slower than :func:`kepler_tangent`; kept as its cross-check.
    Kepler's equation is solved in real arithmetic, then two complex Newton
    steps from that root carry its implicit derivative."""
    state0 = np.asarray(state0, dtype=float)
    dstate0 = np.asarray(dstate0, dtype=float)
    t = np.asarray(t, dtype=float)
    x, chi = _kepler(state0, t, mu)
    nr = lambda v: np.sqrt(np.sum(v * v, axis=1, keepdims=True))  # noqa: E731
    s = np.maximum(nr(dstate0[:, 0:3]) / nr(state0[:, 0:3]), nr(dstate0[:, 3:6]) / nr(state0[:, 3:6]))
    hs = h / np.where(s > 0.0, s, 1.0)  # (N, 1): the perturbation is h of the state
    xc, _ = _kepler(state0 + 1j * hs * dstate0, t, mu, chi=chi.astype(complex), steps=2)
    return x, xc.imag / hs.reshape((-1,) + (1,) * (t.ndim - 1) + (1,))

"""The first-order theory of the J2 problem shared by the J2 state
transition matrices (``gim-alfriend``, ``koenig-j2``): Brouwer's mean
elements, their secular drift, and Lyddane's nonsingular map from mean to
osculating elements.

Elements are equinoctial, ``(a, lam, ex, ey, ix, iy)``: a in km, the mean
longitude lam = M + omega + Omega (rad, unwrapped), the eccentricity
vector ex + i ey = e exp(i (omega + Omega)) and the inclination vector
ix + i iy = tan(i/2) exp(i Omega), all about the J2 pole (the frame's z
axis; the models rotate a case into it). They are defined on circular and
on equatorial orbits, where the classical elements are not.

- **Mean to osculating** (:func:`mean_to_osc`): the first-order
  Brouwer-Lyddane map with its short- and long-period terms, as restated
  in Schaub and Junkins, *Analytical Mechanics of Space Systems*
  (2003), Appendix F, eqs. F.1-F.22 (from Brouwer, AJ 64, 1959, and
  Lyddane, AJ 68, 1963), the form Gim and Alfriend (JGCD 26(6), 2003)
  build their D matrix on. Lyddane's recombination (F.14-F.22) is kept and
  read out straight into equinoctial elements, so no angle is ever taken
  of a zero vector. Two of F's terms are written without their removable
  singularities: 1 - 11 c^2 - 40 c^4 / (1 - 5 c^2) = s^2 (1 - 15 c^2) / (1 -
  5 c^2) (c = cos i, s = sin i), and with it F.10's e delta_e1 / tan i.
  The long-period terms carry 1 / (1 - 5 c^2): the theory fails at the
  critical inclination, 63.43 deg (``long_period = false`` drops them).
- **Osculating to mean** (:func:`osc_to_mean`): the map inverted by fixed
  point iteration (each step shrinks the residual by a factor of order
  J2), to 1e-13 of each element.
- **Secular drift** (:func:`secular_rates`, :func:`propagate_mean`):
  Brouwer's first-order rates, with kappa = (3/4) J2 Re^2 sqrt(mu) /
  (a^(7/2) eta^4) (Koenig, Guffanti and D'Amico, JGCD 40(7), 2017, eq.
  14), P = 3 c^2 - 1, Q = 5 c^2 - 1:

      dOmega/dt = -2 kappa c,  domega/dt = kappa Q,  dM/dt = n + kappa eta P.

J2 and Re are EGM2008's (:mod:`vtxo_validate.constants`); every array
has any leading shape and its elements on the last axis.
"""

from types import SimpleNamespace

import numpy as np

from vtxo_validate.constants import J2_EARTH, R_EARTH_J2_km
from vtxo_validate.orbital.newton import FLOOR, newton

#: |1 - 5 cos^2 i| below which the long-period terms are refused (within
#: 1.3 deg of 63.43 deg, where they are amplified more than twentyfold).
CRITICAL_MARGIN = 0.05
TWO_PI = 2.0 * np.pi


def wrap(x):
    """Angles into [-pi, pi)."""
    return (x + np.pi) % TWO_PI - np.pi


def eccentric_anomaly(M, e, start=None, trig=False):
    """E of Kepler's equation M = E - e sin E by
    :func:`~vtxo_validate.orbital.newton.newton`, safeguarded by the
    bracket [M - e, M + e], to round-off, from ``start`` (any branch: M is
    moved by whole turns to the start's, so E lands on it; a start outside
    the bracket is clipped into it) or from M + e sin M (pi for e > 0.8). ``trig``: also sin E
    and cos E of the E returned, carried from the solver's last evaluation
    through its last step d to second order in d (the error is |d|^3 / 6, and
    the last step is at round-off), not evaluated again."""
    M = np.asarray(M, dtype=float)
    if start is None:
        M = wrap(M)
        E = np.where(e > 0.8, np.pi * np.sign(M + 1e-300), M + e * np.sin(M))
    else:
        E = np.array(start, dtype=float)
        M = M + np.round((E - e * np.sin(E) - M) / TWO_PI) * TWO_PI  # the start's branch
    bound = FLOOR * (1.0 + np.abs(M))
    # E - M = e sin E: the root lies in [M - e, M + e] on M's branch, and a
    # start outside it (another craft's anomaly, radians away after a drift)
    # is brought into it; Newton is safeguarded by the bracket.
    lo, hi = M - e, M + e
    E = np.clip(E, lo, hi)

    def evaluate(x):
        sE, cE = np.sin(x), np.cos(x)
        res = x - e * sE - M
        return res / (1.0 - e * cE), np.abs(res) <= bound + FLOOR * np.abs(x), (sE, cE)
    E, (sE, cE), d = newton(E, evaluate, "eccentric_anomaly", bracket=(lo, hi))
    if not trig:
        return E
    h = 1.0 - 0.5 * d * d
    return E, sE * h - cE * d, cE * h + sE * d


def true_from_mean(M, e):
    """The true anomaly of mean anomaly M (wrapped first), in [-pi, pi)."""
    E = eccentric_anomaly(wrap(M), e)
    return np.arctan2(np.sqrt(1.0 - e * e) * np.sin(E), np.cos(E) - e)


#: The functions the map's formulas call, on numpy arrays; the compiled
#: kernels (:mod:`vtxo_validate.orbital.jit`) pass heyoka's, so the
#: formulas of App. F are written once.
NUMPY = SimpleNamespace(sqrt=np.sqrt, sin=np.sin, cos=np.cos, atan2=np.arctan2, where=np.where,
                        positive=lambda x: x > 0)


def center(E, e, sE=None, cE=None, ops=NUMPY):
    """f - E, branch-free: 2 atan(beta sin E / (1 - beta cos E)), beta = e /
    (1 + sqrt(1 - e^2))."""
    sE = ops.sin(E) if sE is None else sE
    cE = ops.cos(E) if cE is None else cE
    beta = e / (1.0 + ops.sqrt(1.0 - e * e))
    return 2.0 * ops.atan2(beta * sE, 1.0 - beta * cE)


def mean_from_true(f, e):
    E = np.arctan2(np.sqrt(1.0 - e * e) * np.sin(f), e + np.cos(f))
    return E - e * np.sin(E)


def _basis(ix, iy):
    """The equinoctial frame's in-plane axes f^ (towards Omega's origin,
    turned by the inclination) and g^, (..., 3) each."""
    d = 1.0 + ix * ix + iy * iy
    f = np.stack([1.0 - iy * iy + ix * ix, 2.0 * ix * iy, -2.0 * iy], axis=-1) / d[..., None]
    g = np.stack([2.0 * ix * iy, 1.0 + iy * iy - ix * ix, 2.0 * ix], axis=-1) / d[..., None]
    return f, g


def to_equinoctial(r, v, mu):
    """Equinoctial elements (..., 6) of Cartesian r, v (..., 3) km, km/s;
    mu km^3/s^2 broadcast against the leading shape. Prograde orbits."""
    mu = np.asarray(mu, dtype=float)
    h = np.cross(r, v)
    w = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ix = -w[..., 1] / (1.0 + w[..., 2])
    iy = w[..., 0] / (1.0 + w[..., 2])
    fh, gh = _basis(ix, iy)
    rn = np.linalg.norm(r, axis=-1)
    evec = np.cross(v, h) / mu[..., None] - r / rn[..., None]
    ex, ey = np.sum(evec * fh, axis=-1), np.sum(evec * gh, axis=-1)
    a = 1.0 / (2.0 / rn - np.sum(v * v, axis=-1) / mu)
    L = np.arctan2(np.sum(r * gh, axis=-1), np.sum(r * fh, axis=-1))
    e = np.hypot(ex, ey)
    varpi = np.arctan2(ey, ex)
    lam = mean_from_true(wrap(L - varpi), e) + varpi
    return np.stack([a, lam, ex, ey, ix, iy], axis=-1)


def from_equinoctial(el, mu):
    """Cartesian r, v (..., 3) of equinoctial elements (..., 6)."""
    mu = np.asarray(mu, dtype=float)
    a, lam, ex, ey, ix, iy = np.moveaxis(el, -1, 0)
    e = np.hypot(ex, ey)
    varpi = np.arctan2(ey, ex)
    L = true_from_mean(lam - varpi, e) + varpi
    p = a * (1.0 - e * e)
    cL, sL = np.cos(L), np.sin(L)
    rr = p / (1.0 + ex * cL + ey * sL)
    fh, gh = _basis(ix, iy)
    r = (rr * cL)[..., None] * fh + (rr * sL)[..., None] * gh
    k = np.sqrt(mu / p)
    v = (-k * (ey + sL))[..., None] * fh + (k * (ex + cL))[..., None] * gh
    return r, v


def classical(el):
    """(a, e, i, Omega, omega, M) of equinoctial elements; Omega = 0 on an
    equatorial orbit, omega = -Omega on a circular one."""
    a, lam, ex, ey, ix, iy = np.moveaxis(el, -1, 0)
    e = np.hypot(ex, ey)
    varpi = np.arctan2(ey, ex)
    Om = np.arctan2(iy, ix)
    inc = 2.0 * np.arctan(np.hypot(ix, iy))
    return a, e, inc, Om, varpi - Om, lam - varpi


def critical(el):
    """(...,) bool: within :data:`CRITICAL_MARGIN` of the critical inclination."""
    t2 = el[..., 4] ** 2 + el[..., 5] ** 2
    c = (1.0 - t2) / (1.0 + t2)
    return np.abs(1.0 - 5.0 * c * c) < CRITICAL_MARGIN


def _short_period(el, E, trig, long_period, j2, re):
    """The map's pieces at mean elements el (..., 6) whose eccentric anomaly
    is E, with (sin E, cos E) ``trig``: a', lam' and Lyddane's d1..d4
    (Schaub and Junkins, F.1-F.19)."""
    a, lam, ex, ey, ix, iy = np.moveaxis(np.asarray(el, dtype=float), -1, 0)
    return short_period_terms((a, lam, ex, ey, ix, iy), E, trig, long_period, j2, re)[:6]


def short_period_terms(el, E, trig, long_period, j2, re, ops=NUMPY):
    """:func:`_short_period` on the elements' components ``el`` = (a, lam,
    ex, ey, ix, iy), numpy arrays or (``ops``) compiled expressions;
    returns a', lam', d1..d4 and sin M, cos M of M = E - e sin E."""
    a, lam, ex, ey, ix, iy = el
    e2 = ex * ex + ey * ey
    e = ops.sqrt(e2)
    pos = ops.positive(e)
    safe_e = ops.where(pos, e, 1.0)
    cv, sv = ops.where(pos, ex / safe_e, 1.0), ops.where(pos, ey / safe_e, 0.0)
    t2 = ix * ix + iy * iy
    tn = ops.sqrt(t2)
    inc = ops.positive(tn)
    safe_t = ops.where(inc, tn, 1.0)
    cO, sO = ops.where(inc, ix / safe_t, 1.0), ops.where(inc, iy / safe_t, 0.0)
    c = (1.0 - t2) / (1.0 + t2)
    s = 2.0 * tn / (1.0 + t2)
    c2, s2 = c * c, s * s
    cw, sw = cv * cO + sv * sO, sv * cO - cv * sO                     # omega = varpi - Omega
    c2w, s2w = cw * cw - sw * sw, 2.0 * sw * cw
    sE, cE = trig
    eta2 = 1.0 - e2
    eta = ops.sqrt(eta2)
    den = 1.0 - e * cE
    cf, sf = (cE - e) / den, eta * sE / den
    g2 = 0.5 * j2 * (re / a) ** 2                                                          # F.1
    eta3, eta6 = eta2 * eta, eta2 ** 3
    g2p = g2 / (eta2 * eta2)                                                               # F.3
    aor = (1.0 + e * cf) / eta2                                                            # F.6
    eoc = center(E, e, sE, cE, ops) + e * sE + e * sf                                          # f - M + e sin f
    cf2, sf2 = cf * cf - sf * sf, 2.0 * sf * cf
    cf3, sf3 = cf * (4.0 * cf * cf - 3.0), sf * (3.0 - 4.0 * sf * sf)
    c1f, s1f = c2w * cf - s2w * sf, s2w * cf + c2w * sf                                    # 2 omega + f
    c2f, s2f = c2w * cf2 - s2w * sf2, s2w * cf2 + c2w * sf2                                # 2 omega + 2 f
    c3f, s3f = c2w * cf3 - s2w * sf3, s2w * cf3 + c2w * sf3                                # 2 omega + 3 f
    P = 3.0 * c2 - 1.0
    aor3 = aor * aor * aor
    a_o = a + a * g2 * (P * (aor3 - 1.0 / eta3) + 3.0 * s2 * aor3 * c2f)                   # F.7
    cube = 3.0 * cf + 3.0 * e * cf * cf + e2 * cf * cf * cf
    de = 0.5 * eta2 * (g2 * (P / eta6 * (e * eta + e / (1.0 + eta) + cube)
                             + 3.0 * s2 / eta6 * (e + cube) * c2f)
                       - g2p * s2 * (3.0 * c1f + c3f))                                   # F.9
    di = 0.5 * g2p * c * s * (3.0 * c2f + 3.0 * e * c1f + e * c3f)                        # F.10
    q = aor * aor * eta2 + aor
    edM = -0.25 * g2p * eta3 * (2.0 * P * (q + 1.0) * sf
                                + 3.0 * s2 * ((1.0 - q) * s1f + (q + 1.0 / 3.0) * s3f))  # F.12
    sp = 3.0 * s2f + 3.0 * e * s1f + e * s3f
    dOm = -0.5 * g2p * c * (6.0 * eoc - sp)                                               # F.13, short period
    dlam = 0.25 * g2p * (-6.0 * (1.0 - 5.0 * c2) * eoc + (3.0 - 5.0 * c2) * sp) + dOm    # F.11, short period
    if long_period:
        k = 1.0 - 5.0 * c2
        B = s2 * (1.0 - 15.0 * c2) / k                     # 1 - 11 c^2 - 40 c^4 / k
        de1 = g2p / 8.0 * e * eta2 * B * c2w                                              # F.8
        de = de + de1
        di = di - g2p / 8.0 * e2 * s * c * (1.0 - 15.0 * c2) / k * c2w                   # F.10: -e de1 / (eta^2 tan i)
        lp_Om = -g2p / 8.0 * e2 * c * (11.0 + 80.0 * c2 / k + 200.0 * c2 * c2 / (k * k)) * s2w
        dlam = dlam + (g2p / 8.0 * eta3 * B * s2w
                       - g2p / 16.0 * (2.0 + e2 - 11.0 * (2.0 + 3.0 * e2) * c2
                                       - 40.0 * (2.0 + 5.0 * e2) * c2 * c2 / k
                                       - 400.0 * e2 * c2 ** 3 / (k * k)) * s2w
                       + lp_Om)                                                            # F.11, long period
        edM = edM + g2p / 8.0 * e * eta3 * B * s2w                                        # F.12, long period
        dOm = dOm + lp_Om                                                                  # F.13, long period
    # sin M, cos M of M = varpi-relative mean anomaly: M = E - e sin E.
    Mv = E - e * sE
    sM, cM = ops.sin(Mv), ops.cos(Mv)
    d1 = (e + de) * sM + edM * cM                                                          # F.14
    d2 = (e + de) * cM - edM * sM                                                          # F.15
    ch = 1.0 / ops.sqrt(1.0 + t2)                                                           # cos(i/2)
    sh = tn * ch                                                                           # sin(i/2)
    d3 = (sh + 0.5 * ch * di) * sO + sh * dOm * cO                                         # F.18
    d4 = (sh + 0.5 * ch * di) * cO - sh * dOm * sO                                         # F.19
    return a_o, lam + dlam, d1, d2, d3, d4, sM, cM


def _mean_anomaly(el):
    """M = lam - varpi of equinoctial elements (varpi = 0 on a circle)."""
    return el[..., 1] - np.arctan2(el[..., 3], el[..., 2])


def mean_to_osc(el, mu, long_period=True, j2=J2_EARTH, re=R_EARTH_J2_km, E=None):
    """Osculating equinoctial elements of mean ones (Schaub and Junkins,
    App. F, eqs. F.1-F.22, first order in J2); ``j2 = 0`` is the identity.
    ``E``: a start for the mean eccentric anomaly (any branch)."""
    el = np.asarray(el, dtype=float)
    e = np.hypot(el[..., 2], el[..., 3])
    E, sE, cE = eccentric_anomaly(_mean_anomaly(el), e, start=E, trig=True)
    a_o, lam_o, d1, d2, d3, d4 = _short_period(el, E, (sE, cE), long_period, j2, re)
    # e' exp(i M') = d2 + i d1 (F.16-F.17) and varpi' = lam' - M' (F.22);
    # sin(i'/2) exp(i Omega') = d4 + i d3 (F.20-F.21).
    cl, sl = np.cos(lam_o), np.sin(lam_o)
    ch_o = np.sqrt(1.0 - d3 * d3 - d4 * d4)
    return np.stack([a_o, lam_o, d2 * cl + d1 * sl, d2 * sl - d1 * cl, d4 / ch_o, d3 / ch_o], axis=-1)


#: Elements per block in :func:`osc_position`: its ~200 elementwise steps
#: then work in cache (measured 2.2x faster than on 566,000 at once).
BLOCK = 4096


def osc_position(el, long_period=True, j2=J2_EARTH, re=R_EARTH_J2_km, E=None):
    """The osculating position (..., 3) km of mean elements el (..., 6): the
    map and the Cartesian position in one pass, each Kepler solve started
    from the last (``E``: a start for the mean eccentric anomaly), in blocks
    of :data:`BLOCK` elements (each element's numbers do not depend on its
    block). The same as ``from_equinoctial(mean_to_osc(el))[0]`` to
    round-off, at a fifth of its cost."""
    el = np.asarray(el, dtype=float)
    shape = el.shape[:-1]
    flat = el.reshape(-1, 6)
    Ef = None if E is None else np.broadcast_to(E, shape).reshape(-1)
    out = np.empty((flat.shape[0], 3))
    for i in range(0, flat.shape[0], BLOCK):
        out[i:i + BLOCK] = _osc_position(flat[i:i + BLOCK], long_period, j2, re,
                                         None if Ef is None else Ef[i:i + BLOCK])
    return out.reshape(shape + (3,))


def _osc_position(el, long_period, j2, re, E):
    e = np.hypot(el[..., 2], el[..., 3])
    E, sE, cE = eccentric_anomaly(_mean_anomaly(el), e, start=E, trig=True)
    a_o, lam_o, d1, d2, d3, d4 = _short_period(el, E, (sE, cE), long_period, j2, re)
    e_o = np.hypot(d1, d2)
    M_o = np.arctan2(d1, d2)                          # e' exp(i M') = d2 + i d1 (F.16-F.17)
    # E' from E: dM = dE (1 - e cos E) - de sin E, then Newton.
    E_o, sEo, cEo = eccentric_anomaly(M_o, e_o, start=E + (wrap(M_o - (E - e * sE)) + (e_o - e) * sE)
                                      / (1.0 - e * cE), trig=True)
    # The true longitude L' = lam' - M' + f' = lam' + (f' - E') + e' sin E'.
    L = lam_o + center(E_o, e_o, sEo, cEo) + e_o * sEo
    ch_o = np.sqrt(1.0 - d3 * d3 - d4 * d4)
    fh, gh = _basis(d4 / ch_o, d3 / ch_o)
    rr = a_o * (1.0 - e_o * cEo)
    return (rr * np.cos(L))[..., None] * fh + (rr * np.sin(L))[..., None] * gh


def osc_to_mean(el, mu, long_period=True, j2=J2_EARTH, re=R_EARTH_J2_km, tol=1e-13, floor=1e-10):
    """Mean equinoctial elements whose :func:`mean_to_osc` is ``el``, by
    the fixed-point iteration mean += el - mean_to_osc(mean).

    Each set of elements stops on its own (as in eccentric_anomaly), when
    its residual, each component scaled by its own size (a by a, the others
    by 1 + |element|: ix, iy = tan(i/2) (cos, sin) Omega reach 25 near the
    retrograde equator, and their round-off with them), is below ``tol``;
    or, once below ``floor``, when three more iterations have not lowered
    it: it is then at the round-off of the map's own evaluation, and the
    best iterate is kept (each with its last correction taken, as where
    the tolerance is met). An absolute 1e-13 on ix, iy of 10-25 was never
    met between 170 and 176 deg, and those valid orbits were refused.
    ArithmeticError if a set is still above ``floor`` after 40 iterations."""
    el = np.asarray(el, dtype=float)
    mean = el.copy()
    shape = el.shape[:-1]
    scale = np.concatenate([np.abs(el[..., :1]), 1.0 + np.abs(el[..., 1:])], axis=-1)
    live = np.ones(shape, dtype=bool)
    best, best_err = mean.copy(), np.full(shape, np.inf)
    stale = np.zeros(shape, dtype=int)
    for _ in range(40):
        r = el - mean_to_osc(mean, mu, long_period, j2, re)
        r[..., 1] = wrap(r[..., 1])
        err = np.max(np.abs(r) / scale, axis=-1)
        better = live & (err < best_err)
        best = np.where(better[..., None], mean + r, best)   # the iterate, with its last correction taken
        best_err = np.where(better, err, best_err)
        stale = np.where(better, 0, stale + live)
        live &= ~((err < tol) | ((best_err < floor) & (stale >= 3)))
        if not live.any():
            return best
        mean = np.where(live[..., None], mean + r, mean)
    if np.all(best_err < floor):
        return best
    raise ArithmeticError("the osculating-to-mean iteration did not converge")


def factors(el, mu, j2=J2_EARTH, re=R_EARTH_J2_km):
    """n, kappa, eta and c = cos i of mean elements (KGD eqs. 9, 14)."""
    a = el[..., 0]
    e2 = el[..., 2] ** 2 + el[..., 3] ** 2
    t2 = el[..., 4] ** 2 + el[..., 5] ** 2
    eta = np.sqrt(1.0 - e2)
    n = np.sqrt(mu / a ** 3)
    kappa = 0.75 * j2 * re * re * n / (a * a * eta ** 4)
    return n, kappa, eta, (1.0 - t2) / (1.0 + t2)


def secular_rates(el, mu, j2=J2_EARTH, re=R_EARTH_J2_km):
    """d lam/dt, d varpi/dt, d Omega/dt (rad/s) of mean elements."""
    n, kappa, eta, c = factors(el, mu, j2, re)
    P, Q = 3.0 * c * c - 1.0, 5.0 * c * c - 1.0
    return n + kappa * (eta * P + Q - 2.0 * c), kappa * (Q - 2.0 * c), -2.0 * kappa * c


def rotate(x, y, ang):
    ca, sa = np.cos(ang), np.sin(ang)
    return x * ca - y * sa, x * sa + y * ca


def propagate_mean(el0, mu, tau, j2=J2_EARTH, re=R_EARTH_J2_km):
    """Mean elements (N, T, 6) at times tau (N, T) s from el0 (N, 6)."""
    dl, dw, dO = (r[:, None] for r in secular_rates(el0, mu, j2, re))
    ex, ey = rotate(el0[:, None, 2], el0[:, None, 3], dw * tau)
    ix, iy = rotate(el0[:, None, 4], el0[:, None, 5], dO * tau)
    return np.stack([np.broadcast_to(el0[:, None, 0], tau.shape), el0[:, None, 1] + dl * tau, ex, ey, ix, iy],
                    axis=-1)

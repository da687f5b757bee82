"""The Earth's J2 about any unit pole k: its acceleration, its gradient
(the Hessian of its potential) and the gradient applied to a vector, for
batches of positions (N, 3) km and GMs (N,) km^3/s^2.

    a_J2 = -(3/2) J2 mu Re^2 / r^5 [ (1 - 5 (r.k)^2 / r^2) r + 2 (r.k) k ]

(Vallado, *Fundamentals of Astrodynamics*, 4th ed., eq. 8-31, written for
any axis), J2 and Re of EGM2008 (``vtxo_validate.constants``). Used by the
models under test (``calhoun-shah-j2`` about the case's pole,
``calhoun-shah-perturbed`` about z); the truth keeps its own (``truth``
shares no code with the models).
"""

import numpy as np

from vtxo_validate.constants import J2_EARTH, R_EARTH_J2_km


def _terms(r, k, mu):
    """s = r.r, u = r.k, C = -(3/2) J2 mu Re^2 and s^-5/2, s^-7/2, s^-9/2."""
    s = np.sum(r * r, axis=-1)
    u = np.sum(r * k, axis=-1)
    C = -1.5 * J2_EARTH * np.asarray(mu) * R_EARTH_J2_km ** 2
    s52 = s ** -2.5
    s72 = s52 / s
    return s, u, C, s52, s72, s72 / s


def j2_accel(r, k, mu):
    """a_J2 (N, 3) km/s^2 at r (N, 3) km about unit poles k (N, 3); mu (N,)."""
    s, u, C, s52, _, _ = _terms(r, k, mu)
    return (C * s52)[:, None] * ((1.0 - 5.0 * u * u / s)[:, None] * r + 2.0 * u[:, None] * k)


def j2_gradient(r, k, mu):
    """G_J2 = d a_J2 / d r (N, 3, 3), the Hessian of the J2 potential:

    C [ (s^-5/2 - 5 u^2 s^-7/2) I + (35 u^2 s^-9/2 - 5 s^-7/2) r r^T
        - 10 u s^-7/2 (r k^T + k r^T) + 2 s^-5/2 k k^T ],

    s = r.r, u = r.k, C = -(3/2) J2 mu Re^2 (the derivative of a_J2 term by
    term; symmetric, as a Hessian is)."""
    _, u, C, s52, s72, s92 = _terms(r, k, mu)
    eye = np.eye(3)[None]
    rr = r[:, :, None] * r[:, None, :]
    rk = r[:, :, None] * k[:, None, :]
    kk = k[:, :, None] * k[:, None, :]
    G = ((s52 - 5.0 * u * u * s72)[:, None, None] * eye + (35.0 * u * u * s92 - 5.0 * s72)[:, None, None] * rr
         - (10.0 * u * s72)[:, None, None] * (rk + rk.transpose(0, 2, 1)) + (2.0 * s52)[:, None, None] * kk)
    return C[:, None, None] * G


def j2_gradient_times(r, k, mu, w):
    """G_J2 w (N, 3) without forming G: :func:`j2_gradient`'s terms applied
    to w one by one (equal to G @ w to round-off, tested)."""
    _, u, C, s52, s72, s92 = _terms(r, k, mu)
    rw = np.sum(r * w, axis=-1)
    kw = np.sum(k * w, axis=-1)
    a = s52 - 5.0 * u * u * s72
    b = (35.0 * u * u * s92 - 5.0 * s72) * rw - 10.0 * u * s72 * kw
    c = 2.0 * s52 * kw - 10.0 * u * s72 * rw
    return C[:, None] * (a[:, None] * w + b[:, None] * r + c[:, None] * k)

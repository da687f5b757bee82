"""``second-order`` and ``second-order-truncated``: the relative motion about
a Keplerian leader to second order in the separation, the next term after
the paper's eqs. 1-2.

With w = R_ref + delta the follower-minus-leader position, the two-body
gravity difference expanded to second order in w is

    w'' = Gamma w + a2(w),   a2(w) = -(3 mu / (2 r^4)) [(5 (r^.w)^2 - |w|^2) r^
                                                        - 2 (r^.w) w],

(r^ the leader's unit radius; Gamma of eq. 2). Two second-order models of it:

- ``second-order``: the flow expanded to second order (the second-order
  state transition tensor's term, as in Park and Scheeres, JGCD 29(6),
  2006): w = w1 + w2 with w1 = Phi(t) w(0) the first-order solution and w2
  the response of the first-order dynamics to a2(w1): by variation of
  constants, [w2; w2'](t) = Phi(t) int_0^t Phi(s)^-1 [0; a2(w1(s))] ds, with
  Phi the exact two-body state transition matrix (closed form, its inverse
  by symplecticity) and the integral by three-point Gauss-Legendre on each
  output interval;
- ``second-order-truncated``: the truncated equation itself integrated
  (Dormand-Prince 5(4), the leader alongside, RelTol 1e-12).

They differ from the third order on (docs/models.md measures both).
"""

import numpy as np

from vtxo_validate.orbital import kepler
from vtxo_validate.orbital.hermite import quintic_on_panels
from vtxo_validate.orbital.kepler import (
    anomaly_constants,
    anomaly_guess,
    anomaly_panels,
    kepler_increment,
    kepler_stm_at_anomaly,
    kepler_tangent,
)

#: Three-point Gauss-Legendre nodes on [-1, 1] and weights (exact to degree 5).
_GL_X = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_W = np.array([5.0, 8.0, 5.0]) / 9.0
#: Output samples a chunk of the flow model holds (about 16 four-orbit
#: cases; 2-32 cases measured within 25 % of each other, best at 16).
_CHUNK_SAMPLES = 45_000


def quadratic_accel(r, w, mu):
    """a2(w) (..., 3) at leader positions r (..., 3); mu broadcasts."""
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    rh = r / rn
    rw = np.sum(rh * w, axis=-1, keepdims=True)
    ww = np.sum(w * w, axis=-1, keepdims=True)
    k = -1.5 * np.asarray(mu)[..., None] / rn ** 4 if np.ndim(mu) else -1.5 * mu / rn ** 4
    return k * ((5.0 * rw * rw - ww) * rh - 2.0 * rw * w)


def _flow(leader0, x0, t, n, mu):
    """Second-order flow on (N, T) grids; x0 (N, 6) = [w(0), w'(0)]."""
    N, T = t.shape
    # Output intervals as panels; three Gauss nodes each.
    h = np.diff(t, axis=1)                                           # (N, T-1); 0 on padding
    tau = (t[:, :-1, None] + 0.5 * h[..., None] * (1.0 + _GL_X)).reshape(N, -1)
    lead, x1 = kepler_tangent(leader0, x0, tau, mu)                  # leader and w1 at the nodes
    mu_b = np.asarray(mu)[:, None]
    a = quadratic_accel(lead[..., :3], x1[..., :3], mu_b)            # (N, 3(T-1), 3)
    eye = np.broadcast_to(np.eye(6), (N, 6, 6))
    # Phi(tau): the six columns from one Kepler solve, (N, K, 6 rows, 6 cols).
    cols = np.swapaxes(kepler_tangent(leader0, eye, tau, mu)[1], -1, -2)
    v = np.einsum("nkij,nki->nkj", cols[:, :, :3, :], a)             # Phi_pos^T a (N, K, 6)
    g = np.concatenate([-v[..., 3:], v[..., :3]], axis=-1)           # Phi^-1 [0; a] = -J Phi^T J [0; a]
    panel = np.einsum("npj,npjc->npc", 0.5 * h[..., None] * _GL_W, g.reshape(N, T - 1, 3, 6))
    acc = np.concatenate([np.zeros((N, 1, 6)), np.cumsum(panel, axis=1)], axis=1)  # the integral at t (N, T, 6)
    colt = np.swapaxes(kepler_tangent(leader0, eye, t, mu, positions_only=True)[1], -1, -2)  # (N, T, 3, 6)
    w2 = np.einsum("ntij,ntj->nti", colt, acc)
    _, w1 = kepler_tangent(leader0, x0, t, mu, positions_only=True)
    return w1 + w2


#: Quadrature panels per orbit for the fast flow: 48 up to e = 0.724, more
#: past it (:func:`vtxo_validate.orbital.kepler.panels_per_orbit`). Measured
#: against 3,072 panels an orbit, at 60 m over two orbits: 1.3e-8 of the
#: separation at e = 0.724; 48 panels left 1e-4 at e = 0.9 and 0.31 at
#: e = 0.95, the scaled count 1.6e-7 and 1.8e-6.
PANELS_PER_ORBIT = kepler.PANELS_PER_ORBIT


def _flow_panels(leader0, x0, t, n, mu, base=PANELS_PER_ORBIT):
    """The same second-order flow as :func:`_flow`, with the integral on
    panels uniform in eccentric anomaly (three Gauss nodes each) instead of
    on the output intervals, and w2 brought to the output times by quintic
    Hermite interpolation in time of w2, its rate and its acceleration
    (Gamma w2 + a2(w1), exact) at the panel ends.

    The nodes and ends are given by their anomaly, so Kepler's equation is
    evaluated there, not solved, and the matrix comes factored
    (:func:`kepler_stm_at_anomaly`): about 800 matrix evaluations for four
    orbits instead of 10,000 tangents, each a few products of 3-vectors.
    """
    N, T = t.shape
    ac = anomaly_constants(leader0, mu)
    real = np.arange(T)[None, :] < n[:, None]
    t_end = np.max(np.where(real, t, 0.0), axis=1)                         # any order of samples
    # The anomaly reached at t_end: Kepler's equation, by the model's own solver.
    dE_end = kepler_increment(ac.n * t_end, ac.esinE0, ac.ecosE0)
    J, dEb = anomaly_panels(dE_end, np.hypot(ac.esinE0, ac.ecosE0), base)   # (N, Jm+1): padding repeats the end
    Jm = dEb.shape[1] - 1
    dEp = np.diff(dEb, axis=1)                                            # (N, Jm)
    dEn = (dEb[:, :-1, None] + 0.5 * dEp[..., None] * (1.0 + _GL_X)).reshape(N, -1)   # Gauss nodes
    mu_b = np.asarray(mu)[:, None]
    # At the nodes: the position rows of Phi, w1 and a2(w1); the integrand
    # Phi^-1 [0; a2] = -J Phi^T J [0; a2] = [-Phi_pos^T a2 (velocity part); Phi_pos^T a2 (position part)].
    Fn = kepler_stm_at_anomaly(leader0, dEn, mu, positions_only=True)
    rn = np.linalg.norm(Fn.x, axis=-1)
    a = quadratic_accel(Fn.x, Fn.apply(x0), mu_b)
    wts = (0.5 * dEp[..., None] * _GL_W).reshape(N, -1) * rn / (ac.a * ac.n)[:, None]   # dt = r/(a n) dE
    v = Fn.transpose_positions(a * wts[..., None])
    g = np.concatenate([-v[..., 3:], v[..., :3]], axis=-1)
    acc = np.concatenate([np.zeros((N, 1, 6)), np.cumsum(g.reshape(N, Jm, 3, 6).sum(axis=2), axis=1)], axis=1)
    # At the panel ends: [w2, w2'] = Phi times the integral, and
    # w2'' = Gamma w2 + a2(w1), for a quintic Hermite in time.
    Fb = kepler_stm_at_anomaly(leader0, dEb, mu)
    x2b = Fb.apply(acc)
    w1b = Fb.apply(x0)[..., :3]
    rb = Fb.x[..., :3]
    rbn = np.linalg.norm(rb, axis=-1, keepdims=True)
    rh = rb / rbn
    w2b = x2b[..., :3]
    a2b = (-mu_b[..., None] / rbn ** 3 * (w2b - 3.0 * rh * np.sum(rh * w2b, axis=-1, keepdims=True))
           + quadratic_accel(rb, w1b, mu_b))
    tb = np.minimum(Fb.t, t_end[:, None])
    tb[:, 0] = 0.0
    # Onto the output times, each case on its own panels.
    w2 = quintic_on_panels(tb, J, x2b[..., :3], x2b[..., 3:], a2b, t)
    # w1, exact on the output times (Kepler's equation solved from a quintic start).
    guess = anomaly_guess(ac.n[:, None] * t, ac.esinE0, ac.ecosE0)
    _, w = kepler_tangent(leader0, x0, t, mu, positions_only=True, anomaly_guess=guess)
    w += np.swapaxes(w2, 1, 2)
    return w


class SecondOrder:
    name = "second-order"
    description = "second-order flow about a Keplerian leader (first order + the second-order STT term)"
    source = "the paper's eqs. 1-2 to second order; Park and Scheeres, JGCD 29(6), 2006"
    supports_control = False
    options = {}

    def propagate(self, batch):
        x0 = np.concatenate([batch.sep0, batch.relv0], axis=1)
        out = np.empty(batch.t.shape + (3,))
        step = max(1, _CHUNK_SAMPLES // max(batch.t.shape[1], 1))
        for i in range(0, len(batch), step):
            s = slice(i, i + step)
            out[s] = _flow_panels(batch.leader0[s], x0[s], batch.t[s], batch.n[s], batch.mu[s])
        return batch.mask_padding(out)


class SecondOrderTruncated:
    name = "second-order-truncated"
    description = "the gravity difference truncated after its quadratic term, integrated (Dormand-Prince 5(4))"
    source = "the paper's eqs. 1-2 to second order, integrated"
    supports_control = False
    options = {"rel_tol": 1e-12}
    option_ranges = {"rel_tol": (0.0, 1.0)}  # checked when the case file loads; 0 would never finish

    def propagate(self, batch, rel_tol=1e-12):
        from vtxo_validate.models.ode45 import ode45
        mu = batch.mu

        def fun(t, y, idx):
            r = y[:, 0:3]
            rn = np.linalg.norm(r, axis=1, keepdims=True)
            k = mu[idx][:, None] / rn ** 3
            rh = r / rn
            w = y[:, 6:9]
            gw = -k * (w - 3.0 * rh * np.sum(rh * w, axis=1, keepdims=True))
            return np.concatenate([y[:, 3:6], -k * r, y[:, 9:12], gw + quadratic_accel(r, w, mu[idx])], axis=1)
        y0 = np.concatenate([batch.leader0, batch.sep0, batch.relv0], axis=1)
        # The truncated equation can blow up in finite time (a quadratic ODE;
        # at 1 km over GTO perigees it does): such a case ends there, NaN.
        with np.errstate(over="ignore", invalid="ignore"):
            rho, _, _ = ode45(fun, y0, batch.t, batch.n, rel_tol=rel_tol, abs_tol=rel_tol * 1e-3,
                              components=slice(6, 9), on_failure="nan")
        return batch.mask_padding(rho)

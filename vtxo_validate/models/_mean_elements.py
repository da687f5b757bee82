"""What the J2 state transition matrices (``koenig-j2``, ``gim-alfriend``)
share: a batch in its J2 pole's frame, both craft's mean elements there,
and the mean secular state transition matrix in nonsingular relative
elements.

The relative state is d alpha = (da / a, d lam, d ex, d ey, d ix, d iy),
deputy minus chief equinoctial elements (:mod:`vtxo_validate.orbital.brouwer`),
a's difference scaled by the chief's a: Koenig, Guffanti and D'Amico's
nonsingular relative orbital elements (JGCD 40(7), 2017, Sec. II), defined
on circular and on equatorial orbits. Its matrix (their Appendix A, the
nonsingular J2 STM) is the linearization of Brouwer's secular drift
(:func:`vtxo_validate.orbital.brouwer.secular_rates`), written out below:
each rate Z (of lam, varpi = omega + Omega, Omega) depends on a, eta and c
= cos i, whose variations in this state are

    d a / a,   d eta = -(ex d ex + ey d ey) / eta,   d c = -4 W^2 (ix d ix + iy d iy),

W = cos^2(i/2); lam moves by tau dZ, and the two vectors turn by the
chief's rate and by tau dZ across: d ex(t) = cos d ex0 - sin d ey0 -
ey(t) tau d varpi_dot, and likewise. Its oracle (tests/test_model_stm.py)
is the finite-difference Jacobian of the exact secular drift.
"""

import numpy as np

from vtxo_validate.errors import InputError
from vtxo_validate.models._pole import pole_frames, poles
from vtxo_validate.orbital import brouwer

#: Most inclination (deg) the equinoctial elements take: tan(i/2) grows
#: without bound towards the retrograde equator (measured: the models hold at
#: 175 deg, the mean-element iteration fails at 179).
MAX_INC_DEG = 176.0


def _cid(batch, i):
    return batch.case_ids[i] if batch.case_ids else str(i)


def _pole_states(batch, model, axis, j2):
    """(R, chief, deputy) of a batch in its J2 pole's frame."""
    k = poles(batch, axis, model) if j2 else np.tile([0.0, 0.0, 1.0], (len(batch), 1))
    R = pole_frames(k)
    x0 = batch.leader0

    def rot(x):
        return np.einsum("nij,nj->ni", R, x)
    chief = np.concatenate([rot(x0[:, :3]), rot(x0[:, 3:])], axis=1)
    deputy = chief + np.concatenate([rot(batch.sep0), rot(batch.relv0)], axis=1)
    return R, chief, deputy


def start_problems(batch, model, axis="auto", j2=True, long_period=False, states=None):
    """[(case index, problem, fix)] of the cases this batch's mean-element
    start cannot take: a craft's orbit not elliptic, a craft inclined past
    MAX_INC_DEG, or (with ``long_period``) a leader within 1.3 deg of the
    critical inclination. The models call it on each case at load
    (``case_problems``), so a case they refuse is refused, or a draw
    rejected, before any truth runs; ``propagate`` raises the first."""
    R, chief, deputy = states or _pole_states(batch, model, axis, j2)
    out = []
    oc = brouwer.to_equinoctial(chief[:, :3], chief[:, 3:], batch.mu)
    od = brouwer.to_equinoctial(deputy[:, :3], deputy[:, 3:], batch.mu)
    bad = np.zeros(len(batch), dtype=bool)
    for el, who in ((oc, "leader"), (od, "follower")):
        ell = ~((el[:, 0] > 0) & (np.hypot(el[:, 2], el[:, 3]) < 1.0))
        retro = 2.0 * np.degrees(np.arctan(np.hypot(el[:, 4], el[:, 5]))) > MAX_INC_DEG
        for i in np.flatnonzero((ell | retro) & ~bad):
            if ell[i]:
                out.append((int(i), f"model {model}: case {_cid(batch, i)}: the {who}'s orbit is not elliptic",
                            "give a bound orbit"))
            else:
                out.append((int(i), f"model {model}: case {_cid(batch, i)}: the {who} is inclined more than "
                            f"{MAX_INC_DEG:g} deg, near the retrograde equator, where the model's equinoctial "
                            "elements are singular", "use calhoun-shah-j2 for this case"))
        bad |= ell | retro
    if long_period and j2:
        crit = brouwer.critical(oc) & ~bad
        for i in np.flatnonzero(crit):
            out.append((int(i), f"model {model}: case {_cid(batch, i)} is within 1.3 deg of the critical inclination "
                        "(63.43 deg), where Brouwer's long-period terms diverge",
                        f"set long_period = false in [model.{model}]"))
    return sorted(out), (oc, od)


class MeanStart:
    """A batch's chief and deputy in the pole frame: ``R`` (N, 3, 3),
    ``chief``/``deputy`` (N, 6) Cartesian, their mean equinoctial elements
    ``mc``/``md`` (N, 6), the time since the start ``tau`` (N, T) and the
    map's settings."""

    def __init__(self, batch, model, axis, j2, long_period):
        self.mu = batch.mu
        self.j2 = brouwer.J2_EARTH if j2 else 0.0
        self.long_period = bool(long_period) and bool(j2)
        self.R, self.chief, self.deputy = _pole_states(batch, model, axis, j2)
        problems, (oc, od) = start_problems(batch, model, axis, j2, self.long_period,
                                            (self.R, self.chief, self.deputy))
        if problems:  # checked at load (case_problems): reached only by a batch built by hand
            raise InputError(f"{problems[0][1]}; {problems[0][2]}")
        self.mc = brouwer.osc_to_mean(oc, self.mu, self.long_period, self.j2)
        self.md = brouwer.osc_to_mean(od, self.mu, self.long_period, self.j2)
        self.tau = batch.t - batch.t[:, :1]

    def rotate(self, x):
        """Inertial (N, ..., 3) into the pole frame."""
        R = self.R.reshape(self.R.shape[:1] + (1,) * (x.ndim - 2) + (3, 3))
        return np.einsum("...ij,...j->...i", R, x)

    def unrotate(self, x, rows=slice(None)):
        """The pole frame's (n, T, 3) of cases ``rows`` back to inertial: x
        R, written out elementwise (numpy's einsum took 4x as long; a
        batched matmul's BLAS kernel, and with it the last bits, depends
        on the batch)."""
        R = self.R[rows][:, None]
        return x[..., 0:1] * R[..., 0, :] + x[..., 1:2] * R[..., 1, :] + x[..., 2:3] * R[..., 2, :]

    def chief_anomaly(self):
        """The chief's mean eccentric anomaly (N, T) on the grid: Kepler's
        equation on the secular mean anomaly M0 + (dlam/dt - dvarpi/dt) tau,
        solved from the harness's quintic start for dense grids
        (:func:`vtxo_validate.orbital.kepler.anomaly_guess`)."""
        from vtxo_validate.orbital.kepler import anomaly_guess, kepler_increment
        mc = self.mc
        e = np.hypot(mc[:, 2], mc[:, 3])
        E0 = brouwer.eccentric_anomaly(mc[:, 1] - np.arctan2(mc[:, 3], mc[:, 2]), e)
        dl, dw, _ = brouwer.secular_rates(mc, self.mu, self.j2)
        dM = (dl - dw)[:, None] * self.tau
        es, ec = e * np.sin(E0), e * np.cos(E0)
        return E0[:, None] + kepler_increment(dM, es[:, None], ec[:, None], start=anomaly_guess(dM, es, ec))

    def chief_mean(self, rows, ts):
        """The chief's mean elements (n, w, 6) of cases ``rows`` at the
        samples ``ts``, drifting secularly."""
        return brouwer.propagate_mean(self.mc[rows], self.mu[rows], self.tau[rows, ts], self.j2)

    def position(self, mean, E):
        """Osculating positions (N, T, 3) of mean elements (N, T, 6) whose
        eccentric anomaly is near E."""
        return brouwer.osc_position(mean, self.long_period, self.j2, E=E)


def time_blocks(N, T):
    """Slices of the time axis holding about :data:`brouwer.BLOCK` of the
    batch's N x T samples each: the models' elementwise work then stays in
    cache, and a sample's numbers do not depend on its block."""
    w = max(1, brouwer.BLOCK // max(N, 1))
    return [slice(j, min(j + w, T)) for j in range(0, T, w)]


def relative(md, mc):
    """Nonsingular relative elements of deputy md about chief mc (..., 6)."""
    d = md - mc
    d[..., 0] = d[..., 0] / mc[..., 0]
    d[..., 1] = brouwer.wrap(d[..., 1])
    return d


def absolute(d, mc):
    """The deputy's elements of relative elements d about chief mc."""
    md = mc + d
    md[..., 0] = mc[..., 0] * (1.0 + d[..., 0])
    return md


def _rate_partials(mc, mu, j2):
    """Each secular rate (lam, varpi, Omega) and its partials in a / a, eta
    and c: arrays (N, 3) of value, d/d(da/a), d/d eta, d/dc."""
    n, kap, eta, c = brouwer.factors(mc, mu, j2)
    P, Q = 3.0 * c * c - 1.0, 5.0 * c * c - 1.0
    L, V, Om = eta * P + Q - 2.0 * c, Q - 2.0 * c, -2.0 * c     # rate / kappa (lam without n)
    val = np.stack([n + kap * L, kap * V, kap * Om], axis=1)
    d_a = np.stack([-1.5 * n - 3.5 * kap * L, -3.5 * kap * V, -3.5 * kap * Om], axis=1)
    d_eta = np.stack([kap * P - 4.0 * kap * L / eta, -4.0 * kap * V / eta, -4.0 * kap * Om / eta], axis=1)
    d_c = np.stack([kap * (6.0 * eta * c + 10.0 * c - 2.0), kap * (10.0 * c - 2.0), -2.0 * kap * np.ones_like(c)],
                   axis=1)
    return val, d_a, d_eta, d_c, eta, c


def nonsingular_apply(mc, mu, tau, d0, j2=brouwer.J2_EARTH):
    """nonsingular_stm(mc, mu, tau) @ d0 (N, T, 6) without the matrices: each
    rate's change (the gradient times d0, per case), then the drift."""
    val, grad = _rate_gradient(mc, mu, j2)
    dz = np.einsum("nkj,nj->nk", grad, d0)                           # (N, 3) changes of the rates
    out = np.empty(tau.shape + (6,))
    out[..., 0] = d0[:, None, 0]
    out[..., 1] = d0[:, None, 1] + tau * dz[:, None, 0]
    for row, rate, (x, y) in ((2, 1, (mc[:, 2], mc[:, 3])), (4, 2, (mc[:, 4], mc[:, 5]))):
        ang = val[:, None, rate] * tau
        xf, yf = brouwer.rotate(x[:, None], y[:, None], ang)
        dx, dy = brouwer.rotate(d0[:, None, row], d0[:, None, row + 1], ang)
        out[..., row] = dx - yf * tau * dz[:, None, rate]
        out[..., row + 1] = dy + xf * tau * dz[:, None, rate]
    return out


def _rate_gradient(mc, mu, j2):
    """Each secular rate (N, 3) and its gradient (N, 3, 6) in the relative state."""
    val, d_a, d_eta, d_c, eta, c = _rate_partials(mc, mu, j2)
    ex, ey, ix, iy = (mc[:, j] for j in (2, 3, 4, 5))
    W2 = ((1.0 + c) / 2.0) ** 2
    grad = np.zeros(val.shape + (6,))
    grad[..., 0] = d_a
    grad[..., 2] = d_eta * (-ex / eta)[:, None]
    grad[..., 3] = d_eta * (-ey / eta)[:, None]
    grad[..., 4] = d_c * (-4.0 * W2 * ix)[:, None]
    grad[..., 5] = d_c * (-4.0 * W2 * iy)[:, None]
    return val, grad


def nonsingular_stm(mc, mu, tau, j2=brouwer.J2_EARTH):
    """The mean secular STM (N, T, 6, 6) of the nonsingular relative
    elements about chief mean elements mc (N, 6), at times tau (N, T)."""
    val, grad = _rate_gradient(mc, mu, j2)
    ex, ey, ix, iy = (mc[:, j] for j in (2, 3, 4, 5))
    N, T = tau.shape
    phi = np.zeros((N, T, 6, 6))
    phi[..., 0, 0] = 1.0
    phi[..., 1, :] = tau[..., None] * grad[:, None, 0]
    phi[..., 1, 1] += 1.0
    for row, rate, (x, y) in ((2, 1, (ex, ey)), (4, 2, (ix, iy))):
        ang = val[:, None, rate] * tau
        ca, sa = np.cos(ang), np.sin(ang)
        xf, yf = brouwer.rotate(x[:, None], y[:, None], ang)
        g = tau[..., None] * grad[:, None, rate]
        phi[..., row, :] = -yf[..., None] * g
        phi[..., row + 1, :] = xf[..., None] * g
        phi[..., row, row] += ca
        phi[..., row, row + 1] -= sa
        phi[..., row + 1, row] += sa
        phi[..., row + 1, row + 1] += ca
    return phi

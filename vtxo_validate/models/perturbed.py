"""``calhoun-shah-perturbed``: the paper's eqs. 1-2 linearized about the
truth's own (perturbed) leader ephemeris instead of a Keplerian leader.

    w'' = Gamma(r_L(t)) w   [+ G_J2(r_L(t)) w with the option j2 = true]

w = R_ref + delta; r_L the leader's position from the truth, sampled on the
case's grid and, between samples, the Kepler arc from each sample plus a
cubic blend of the perturbations' drift to the next (exact on a Kepler
truth; about 1 mm from J2 at a 60 s grid at the GTO perigee); G_J2 the
gradient of J2's acceleration (about the inertial z axis, as the encke
truth's J2; the analytic Hessian of :mod:`vtxo_validate.orbital.j2`). Integrated
by classical Runge-Kutta, eight steps an output interval. The model under
test then carries the reference orbit's perturbations but not the
differential ones: what remains is the linearization and the differential
forces (the error budget's parts).
"""

import numpy as np

from vtxo_validate.orbital.j2 import j2_gradient
from vtxo_validate.orbital.linear import gravity_gradient

#: Runge-Kutta steps per output interval (60 s at the registry's grid: 7.5 s
#: steps, a 1e-12 local error at the GTO perigee's 1.6e-3 rad/s).
SUBSTEPS = 8
_Z = np.array([0.0, 0.0, 1.0])


class CalhounShahPerturbed:
    name = "calhoun-shah-perturbed"
    description = "eqs. 1-2 linearized about the truth's own perturbed leader, point-mass (+ J2) gradient"
    source = "the paper's eqs. 1-2; the J2 gradient"
    supports_control = False
    needs_leader_truth = True
    options = {"j2": False}

    def propagate(self, batch, j2=False):
        if batch.leader_truth is None:
            from vtxo_validate.errors import InputError
            raise InputError("model calhoun-shah-perturbed needs the truth's leader ephemeris (run it in a campaign)")
        N, T = batch.t.shape
        pos = leader_between_samples(batch.leader_truth, batch.t, batch.n, batch.mu)   # (N, T-1, 2S+1, 3)

        def f(r, y):
            G = gravity_gradient(r, batch.mu)
            if j2:
                G = G + j2_gradient(r, np.broadcast_to(_Z, r.shape), batch.mu)
            return np.concatenate([y[:, 3:], np.einsum("nij,nj->ni", G, y[:, :3])], axis=1)
        y = np.concatenate([batch.sep0, batch.relv0], axis=1)
        out = np.full((N, T, 3), np.nan)
        out[:, 0] = y[:, :3]
        for k in range(T - 1):
            live = k + 1 < batch.n
            if not np.any(live):
                break
            h = np.where(live, batch.t[:, k + 1] - batch.t[:, k], 0.0) / SUBSTEPS
            for j in range(SUBSTEPS):
                r0, rm, r1 = pos[:, k, 2 * j], pos[:, k, 2 * j + 1], pos[:, k, 2 * j + 2]
                k1 = f(r0, y)
                k2 = f(rm, y + 0.5 * h[:, None] * k1)
                k3 = f(rm, y + 0.5 * h[:, None] * k2)
                k4 = f(r1, y + h[:, None] * k3)
                y = y + (h / 6.0)[:, None] * (k1 + 2 * k2 + 2 * k3 + k4)
            out[live, k + 1] = y[live, :3]
        return batch.mask_padding(out)


def leader_between_samples(L, t, n, mu):
    """The truth's leader at the Runge-Kutta nodes of each output interval
    (fractions 0, 1/2S, ..., 1): the Kepler arc from the sample at its start
    plus a cubic Hermite blend of what the perturbations add by the next
    sample (zero at the start, the truth's own state at the end). The blend
    is the small, smooth part: on a Kepler truth it vanishes and the leader
    is exact. (N, T-1, 2S+1, 3)."""
    from vtxo_validate.orbital.kepler import kepler_states
    N, T = t.shape
    live = np.arange(T - 1)[None, :] + 1 < np.asarray(n)[:, None]     # intervals with samples at both ends
    h = np.where(live, np.diff(t, axis=1), 0.0)                       # (N, T-1)
    sampled = np.arange(T)[None, :] < np.asarray(n)[:, None]
    L = np.where(sampled[..., None], L, L[:, :1])                     # padding: the first state, never used
    s = np.arange(2 * SUBSTEPS + 1) / (2 * SUBSTEPS)          # fractions of the interval
    s1 = np.concatenate([s, [1.0]])                           # and the interval's end
    x0 = L[:, :-1].reshape(-1, 6)
    tau = (h[..., None] * s1).reshape(-1, len(s1))
    mu_r = np.repeat(np.asarray(mu), T - 1)
    arc = kepler_states(x0, tau, mu_r).reshape(N, T - 1, len(s1), 6)
    d = L[:, 1:] - arc[:, :, -1]                             # the perturbation's drift by the next sample
    dp, dv = d[..., :3], d[..., 3:]
    hh = h[..., None, None]
    sv = s[None, None, :, None]
    h01 = 3 * sv ** 2 - 2 * sv ** 3
    h11 = sv ** 3 - sv ** 2
    return arc[:, :, :-1, :3] + h01 * dp[:, :, None] + h11 * hh * dv[:, :, None]

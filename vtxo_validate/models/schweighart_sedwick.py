"""``schweighart-sedwick``: Schweighart and Sedwick's linearized J2
equations for near-circular orbits ("High-Fidelity Linearized J2 Model for
Satellite Formation Flight", JGCD 25(6), 2002), in the frame of a circular
reference orbit (x radial, y along-track, z cross-track):

    x'' = 2 (n c) y' + (5 c^2 - 2) n^2 x
    y'' = -2 (n c) x'
    z'' = -q^2 z + 2 l q cos(q t + phi)

with s = 3 J2 Re^2 / (8 r_ref^2) (1 + 3 cos 2 i_ref), c = sqrt(1 + s), n
= sqrt(mu / r_ref^3) and the reference's argument of latitude turning at k
= n c + 3 n J2 Re^2 / (2 r_ref^2) cos^2 i_ref, its node at dOmega/dt = -3 n
J2 Re^2 / (2 r_ref^2) cos i_ref. The J2 forcing of the reference's own
motion acts alike on both craft and drops out of their difference.

The cross-track motion is the paper's: the follower's orbit plane, of
inclination i_2 = i_1 + z'(0) / (k r_ref) and node dOmega(0) = z(0) /
(r_ref sin i_1) from the leader's, precesses at its own rate, which sets

    gamma_0 = arccot[(cot i_2 sin i_1 - cos i_1 cos dOmega(0)) / sin dOmega(0)],
    Phi_0 = arccos[cos i_1 cos i_2 + sin i_1 sin i_2 cos dOmega(0)],
    q = n c - (cos gamma_0 sin gamma_0 cot dOmega(0) - sin^2 gamma_0 cos i_1)
        (dOmega_1/dt - dOmega_2/dt) - dOmega_1/dt cos i_1,
    l = -r_ref sin i_1 sin i_2 sin dOmega(0) / sin Phi_0 (dOmega_1/dt - dOmega_2/dt),

and z(t) = (m + l t) sin(q t + phi) with m and phi from z(0) and z'(0).
On an equatorial leader dOmega(0) is undefined; there l = 0 and the gamma
term, which multiplies the two planes' equal precession, is dropped.

Here: the leader is the reference. i_ref is its inclination about the
case's J2 pole (option ``axis``, as ``calhoun-shah-j2``'s); the frame
starts on its position and normal and turns at k about its normal and
dOmega/dt about the pole. The paper's r_ref is the radius of a circular
orbit, which a leader from a case is not, even when it starts circular
(J2's extra pull leaves a Keplerian circular start eccentric). r_ref is
taken where the reference keeps pace with the leader
(:func:`reference_radius`). Measured on a J2 truth, four orbits of a
circular LEO (6878 km) with a 100 m radial offset, at 51.6 deg and at 0
deg: the osculating semi-major axis (the initial radius is the same here)
errs 2.9 % and 5.4 %, Brouwer's mean semi-major axis 0.56 % and 5.4 %, the
paced radius 0.41 % and 0.45 %. The in-plane
equations are solved in closed form: y' = -2 n c x + C, x oscillating at
n sqrt(2 - c^2) about 2 n c C / (n^2 (2 - c^2)). ``j2 = false`` is
Clohessy-Wiltshire (s = 0, c = 1, k = n), equal to ``hcw`` on a circular
orbit (its oracle).
"""

import numpy as np

from vtxo_validate.constants import J2_EARTH, R_EARTH_J2_km
from vtxo_validate.models._mean_elements import MAX_INC_DEG
from vtxo_validate.models._pole import AXES, pole_frames, poles, requires_epoch


def _frame(Om, u, inc):
    """Rows x (radial), y (along-track), z (normal) of the circular
    reference at node Om, argument of latitude u, inclination inc."""
    cO, sO, cu, su, ci, si = np.cos(Om), np.sin(Om), np.cos(u), np.sin(u), np.cos(inc), np.sin(inc)
    x = np.stack([cO * cu - sO * su * ci, sO * cu + cO * su * ci, su * si], axis=-1)
    y = np.stack([-cO * su - sO * cu * ci, -sO * su + cO * cu * ci, cu * si], axis=-1)
    z = np.stack([sO * si * np.ones_like(u), -cO * si * np.ones_like(u), ci * np.ones_like(u)], axis=-1)
    return x, y, z


def reference_radius(r0, v0, mu, j2):
    """r_ref (N,) km: the circular reference's radius at which its in-plane
    rate n c (the frame's turn about its normal, k + dOmega/dt cos i)
    equals the leader's mean one, Brouwer's dlam/dt - dOmega/dt (1 - cos i)
    = n + kappa (eta P + Q) - 2 kappa cos^2 i (:mod:`vtxo_validate.orbital.brouwer`),
    by fixed point from the leader's mean semi-major axis."""
    from vtxo_validate.orbital import brouwer
    el = brouwer.osc_to_mean(brouwer.to_equinoctial(r0, v0, mu), mu, False, j2)
    n_b, kap, eta, c = brouwer.factors(el, mu, j2)
    target = n_b + kap * (eta * (3.0 * c * c - 1.0) + 5.0 * c * c - 1.0) - 2.0 * kap * c * c
    cos2i = 2.0 * c * c - 1.0
    r = el[:, 0].copy()
    for _ in range(8):  # each step shrinks the mismatch by a factor of order J2
        s = 3.0 * j2 * R_EARTH_J2_km ** 2 / (8.0 * r ** 2) * (1.0 + 3.0 * cos2i)
        r = r * (np.sqrt(mu / r ** 3) * np.sqrt(1.0 + s) / target) ** (2.0 / 3.0)
    return r


class SchweighartSedwick:
    name = "schweighart-sedwick"
    description = "Schweighart-Sedwick linearized J2 equations about a circular reference (self-contained)"
    source = "Schweighart and Sedwick, JGCD 25(6), 2002"
    supports_control = False
    options = {"j2": True, "axis": "auto"}
    option_choices = {"axis": AXES}
    requires_epoch = staticmethod(requires_epoch)

    def case_problems(self, batch, j2=True, axis="auto"):
        """[(case index, problem, fix)] of the cases this model refuses,
        checked at load: a leader inclined past MAX_INC_DEG (its reference's
        mean elements are singular there)."""
        R = pole_frames(poles(batch, axis, self.name) if j2 else np.tile([0.0, 0.0, 1.0], (len(batch), 1)))
        r0, v0 = (np.einsum("nij,nj->ni", R, x) for x in (batch.leader0[:, :3], batch.leader0[:, 3:]))
        hn = np.cross(r0, v0)
        inc = np.degrees(np.arccos(np.clip(hn[:, 2] / np.linalg.norm(hn, axis=1), -1.0, 1.0)))
        return [(int(i), f"model {self.name}: case {batch.case_ids[i] if batch.case_ids else i}: the leader is "
                 f"inclined more than {MAX_INC_DEG:g} deg, near the retrograde equator, where its reference's mean "
                 "elements are singular", "use calhoun-shah-j2 for this case")
                for i in np.flatnonzero(inc > MAX_INC_DEG)]

    def propagate(self, batch, j2=True, axis="auto"):
        N = len(batch)
        if N == 0:
            return np.zeros((0,) + batch.t.shape[1:] + (3,))
        R = pole_frames(poles(batch, axis, self.name) if j2 else np.tile([0.0, 0.0, 1.0], (N, 1)))
        rot = (lambda x: np.einsum("nij,nj->ni", R, x))
        r0, v0 = rot(batch.leader0[:, :3]), rot(batch.leader0[:, 3:])
        rho, rhod = rot(batch.sep0), rot(batch.relv0)
        mu = batch.mu
        J = J2_EARTH if j2 else 0.0
        hv = np.cross(r0, v0)
        hn = hv / np.linalg.norm(hv, axis=1, keepdims=True)
        inc = np.arccos(np.clip(hn[:, 2], -1.0, 1.0))
        bad = self.case_problems(batch, j2, axis)
        if bad:  # checked at load: reached only by a batch built by hand
            from vtxo_validate.errors import InputError
            raise InputError(f"{bad[0][1]}; {bad[0][2]}")
        r_ref = reference_radius(r0, v0, mu, J)
        n = np.sqrt(mu / r_ref ** 3)
        g = 1.5 * n * J * R_EARTH_J2_km ** 2 / r_ref ** 2            # 3 n J2 Re^2 / (2 r_ref^2)
        s = 3.0 * J * R_EARTH_J2_km ** 2 / (8.0 * r_ref ** 2) * (1.0 + 3.0 * np.cos(2.0 * inc))
        c = np.sqrt(1.0 + s)
        k = n * c + g * np.cos(inc) ** 2
        Om_dot = -g * np.cos(inc)
        # The reference's node and argument of latitude at t = 0.
        node = np.cross(np.array([0.0, 0.0, 1.0]), hn)
        nn = np.linalg.norm(node, axis=1)
        eq = nn < 1e-12
        node = np.where(eq[:, None], np.array([1.0, 0.0, 0.0]), node / np.where(eq, 1.0, nn)[:, None])
        Om0 = np.arctan2(node[:, 1], node[:, 0])
        rh = r0 / np.linalg.norm(r0, axis=1, keepdims=True)
        u0 = np.arctan2(np.sum(np.cross(node, rh) * hn, axis=1), np.sum(node * rh, axis=1))
        x0v, y0v, z0v = _frame(Om0, u0, inc)
        C0 = np.stack([x0v, y0v, z0v], axis=1)
        w = k[:, None] * hn + Om_dot[:, None] * np.array([0.0, 0.0, 1.0])
        p0 = np.einsum("nij,nj->ni", C0, rho)
        q0 = np.einsum("nij,nj->ni", C0, rhod - np.cross(w, rho))
        t = batch.t - batch.t[:, :1]
        X = self._in_plane(p0, q0, n, c, t)
        Z = self._cross_track(p0[:, 2], q0[:, 2], n, c, k, g, inc, r_ref, t)
        xr, yr, zr = _frame(Om0[:, None] + Om_dot[:, None] * t, u0[:, None] + k[:, None] * t, inc[:, None])
        out = X[0][..., None] * xr + X[1][..., None] * yr + Z[..., None] * zr
        return batch.mask_padding(np.einsum("nji,ntj->nti", R, out))

    @staticmethod
    def _in_plane(p0, q0, n, c, t):
        nu = (n * c)[:, None]
        wf = (n * np.sqrt(2.0 - c * c))[:, None]
        x0, y0, vx0, vy0 = p0[:, 0, None], p0[:, 1, None], q0[:, 0, None], q0[:, 1, None]
        C = vy0 + 2.0 * nu * x0
        xp = 2.0 * nu * C / wf ** 2
        sn, cs = np.sin(wf * t), np.cos(wf * t)
        x = xp + (x0 - xp) * cs + vx0 / wf * sn
        y = y0 + (C - 2.0 * nu * xp) * t - 2.0 * nu * ((x0 - xp) * sn / wf + vx0 * (1.0 - cs) / wf ** 2)
        return x, y

    @staticmethod
    def _cross_track(z0, vz0, n, c, k, g, i1, r_ref, t):
        i2 = i1 + vz0 / (k * r_ref)
        s1 = np.sin(i1)
        has_node = np.abs(s1) > 1e-9
        dO = np.where(has_node, z0 / (r_ref * np.where(has_node, s1, 1.0)), 0.0)
        d_rate = -g * np.cos(i1) + g * np.cos(i2)                     # dOmega_1/dt - dOmega_2/dt
        s2 = np.sin(i2)
        num = np.cos(i2) / np.where(s2 != 0, s2, np.inf) * s1 - np.cos(i1) * np.cos(dO)
        gam = np.arctan2(np.sin(dO), num)                             # cot gamma_0 = num / sin dOmega(0)
        hyp = np.hypot(num, np.sin(dO))
        cross = np.where(hyp > 0, np.cos(gam) * np.cos(dO) / np.where(hyp > 0, hyp, 1.0), 0.0)  # cos g sin g cot dO
        cross = np.where(has_node, cross - np.sin(gam) ** 2 * np.cos(i1), 0.0)
        q = n * c - cross * d_rate - (-g * np.cos(i1)) * np.cos(i1)
        Phi = np.arccos(np.clip(np.cos(i1) * np.cos(i2) + s1 * np.sin(i2) * np.cos(dO), -1.0, 1.0))
        sP = np.sin(Phi)
        l_ = np.where(has_node & (sP > 0), -r_ref * s1 * np.sin(i2) * np.sin(dO) / np.where(sP > 0, sP, 1.0)
                      * d_rate, 0.0)
        # m sin(phi) = z0, l sin(phi) + q m cos(phi) = z0' (m > 0): m by fixed point.
        m = np.hypot(z0, vz0 / q)
        live = np.ones(m.shape, dtype=bool)
        for _ in range(60):  # each case stops on its own: its value never depends on its batch
            wcos = (vz0 - l_ * np.where(m > 0, z0 / np.where(m > 0, m, 1.0), 0.0)) / q
            m_new = np.hypot(z0, wcos)
            step = np.abs(m_new - m)
            m = np.where(live, m_new, m)
            live &= step > 1e-15 * np.maximum(m_new, 1e-300)
            if not live.any():
                break
        wcos = (vz0 - l_ * np.where(m > 0, z0 / np.where(m > 0, m, 1.0), 0.0)) / q
        sphi = np.where(m > 0, z0 / np.where(m > 0, m, 1.0), 0.0)
        cphi = np.where(m > 0, wcos / np.where(m > 0, m, 1.0), 0.0)
        qt = q[:, None] * t
        return (m[:, None] + l_[:, None] * t) * (sphi[:, None] * np.cos(qt) + cphi[:, None] * np.sin(qt))

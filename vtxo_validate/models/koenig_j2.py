"""``koenig-j2``: Koenig, Guffanti and D'Amico's J2 state transition
matrix in relative orbital elements for eccentric orbits ("New State
Transition Matrices for Spacecraft Relative Motion in Perturbed Orbits",
JGCD 40(7), 2017), with first-order Brouwer-Lyddane mean elements.

The model, from the case's initial states alone:

1. both craft's osculating states, in the frame of the case's J2 pole
   (option ``axis``, as ``calhoun-shah-j2``'s), become mean elements by the
   inverse of the first-order Brouwer-Lyddane map (Schaub and Junkins,
   App. F; :mod:`vtxo_validate.orbital.brouwer`);
2. their mean relative orbital elements d alpha(0) are propagated by the
   J2 STM: d alpha(t) = Phi(t) d alpha(0);
3. the chief's mean elements drift secularly; the deputy's are the chief's
   plus d alpha(t), each craft's become osculating again by the map, and
   the output is the difference of their positions.

Steps 1 and 3 are nonlinear (each craft's own elements); the one
linearization is step 2's, in elements, which holds farther out than a
Cartesian one. The state (option ``state``):

- ``"quasi-nonsingular"``: d alpha = (da / a, du + dOmega cos i, d ex, d
  ey, d i, dOmega sin i), u = M + omega, (ex, ey) = e (cos omega, sin
  omega) (KGD eq. 2), propagated by the paper's eq. A6 with its factors
  (eqs. 14-16) eta = sqrt(1 - e^2), kappa = 3/4 J2 Re^2 sqrt(mu) /
  (a^(7/2) eta^4), E = 1 + eta, F = 4 + 3 eta, G = 1 / eta^2, P = 3 cos^2
  i - 1, Q = 5 cos^2 i - 1, S = sin 2i, T = sin^2 i. It is singular on an
  equatorial orbit (dOmega is undefined there), and refused on one;
- ``"nonsingular"``: KGD's nonsingular relative elements, differences of
  equinoctial elements (:mod:`vtxo_validate.models._mean_elements`, their
  App. A's nonsingular STM), defined on equatorial and circular orbits;
- ``"auto"`` (default): quasi-nonsingular where the chief's mean
  inclination is 1 deg or more, nonsingular below (the paper's GTO is
  equatorial).

``j2 = false`` is the Keplerian parent (mean = osculating, only the
Keplerian drift -3/2 n tau da / a), which equals Yamanaka-Ankersen to first
order in the separation.

``compiled`` (default true): steps 1's and 3's per-sample work (the drift,
the STM applied, both element sets' osculating positions with their Kepler
solves) runs as one compiled kernel (:mod:`vtxo_validate.models._j2_kernel`,
heyoka's ``cfunc``; the same formulas, to 1e-9 of the separation); false,
or ``VTXO_JIT=0``, runs the numpy path, the kernel's oracle, which also
takes any case whose Kepler solves the kernel's fixed steps miss.

``long_period`` (default false) adds Brouwer's long-period terms to the
map. Over a few orbits they move both craft alike: on six orbits from LEO
to HEO (tests/test_model_stm.py's) they changed either STM's error by at
most 0.02 of a percentage point, and they diverge at the critical
inclination (63.43 deg), where a case with them is refused.
"""

import numpy as np

from vtxo_validate.errors import InputError
from vtxo_validate.models import _j2_kernel
from vtxo_validate.models._mean_elements import (
    MeanStart,
    _rate_gradient,
    absolute,
    nonsingular_apply,
    relative,
    start_problems,
    time_blocks,
)
from vtxo_validate.models._pole import AXES, requires_epoch
from vtxo_validate.orbital import brouwer, jit

STATES = ("auto", "quasi-nonsingular", "nonsingular")
#: Below this mean inclination ``state = "auto"`` takes the nonsingular state.
#: The quasi-nonsingular state rebuilds the follower's node as dOmega = d iy /
#: sin i: at 1 deg a 1 km offset on the GTO is dOmega ~ 1 / (24,471 sin 1
#: deg) = 2.3e-3 rad, small enough for its linearization; below, dOmega
#: grows as 1 / sin i and the state is singular at i = 0.
AUTO_MIN_INC_DEG = 1.0


def qns_relative(md, mc):
    """Quasi-nonsingular relative elements (KGD eq. 2) from equinoctial ones."""
    a_c, e_c, i_c, O_c, w_c, M_c = brouwer.classical(mc)
    a_d, e_d, i_d, O_d, w_d, M_d = brouwer.classical(md)
    dO = brouwer.wrap(O_d - O_c)
    return np.stack([(a_d - a_c) / a_c,
                     brouwer.wrap(M_d + w_d - M_c - w_c) + dO * np.cos(i_c),
                     e_d * np.cos(w_d) - e_c * np.cos(w_c), e_d * np.sin(w_d) - e_c * np.sin(w_c),
                     i_d - i_c, dO * np.sin(i_c)], axis=-1)


def qns_absolute(d, mc):
    """The deputy's equinoctial elements of quasi-nonsingular d about chief mc."""
    a_c, e_c, i_c, O_c, w_c, M_c = brouwer.classical(mc)
    O_d = O_c + d[..., 5] / np.sin(i_c)
    i_d = i_c + d[..., 4]
    exd, eyd = e_c * np.cos(w_c) + d[..., 2], e_c * np.sin(w_c) + d[..., 3]
    u_d = M_c + w_c + d[..., 1] - (O_d - O_c) * np.cos(i_c)
    e_d = np.hypot(exd, eyd)
    varpi = np.arctan2(eyd, exd) + O_d
    t = np.tan(i_d / 2.0)
    return np.stack([a_c * (1.0 + d[..., 0]), u_d + O_d, e_d * np.cos(varpi), e_d * np.sin(varpi),
                     t * np.cos(O_d), t * np.sin(O_d)], axis=-1)


def _qns_gradients(mc, mu, j2):
    """KGD eq. A6 as rates: the chief's apsidal rate omega_dot = kappa Q, its
    initial (ex, ey), and the gradients (N, 6) in d alpha of the three rates
    that move d alpha (of lam, of omega, and of Omega sin i), e.g. row 2 of
    A6 is e2 + tau g_lam: [-(3/2 n + 7/2 kappa E P), 0, kappa ex F G P,
    kappa ey F G P, -kappa F S, 0] tau."""
    n, kap, eta, c = brouwer.factors(mc, mu, j2)
    _, e, inc, _, w, _ = brouwer.classical(mc)
    E, F, G = 1.0 + eta, 4.0 + 3.0 * eta, 1.0 / eta ** 2
    P, Q = 3.0 * c * c - 1.0, 5.0 * c * c - 1.0
    S, T = np.sin(2.0 * inc), np.sin(inc) ** 2
    exi, eyi = e * np.cos(w), e * np.sin(w)
    z = np.zeros_like(n)
    g_lam = np.stack([-(1.5 * n + 3.5 * kap * E * P), z, kap * exi * F * G * P, kap * eyi * F * G * P,
                      -kap * F * S, z], axis=1)
    g_w = np.stack([-3.5 * kap * Q, z, 4.0 * kap * exi * G * Q, 4.0 * kap * eyi * G * Q, -5.0 * kap * S, z], axis=1)
    g_iy = np.stack([3.5 * kap * S, z, -4.0 * kap * exi * G * S, -4.0 * kap * eyi * G * S, 2.0 * kap * T, z], axis=1)
    return kap * Q, exi, eyi, g_lam, g_w, g_iy


def qns_stm(mc, mu, tau, j2=brouwer.J2_EARTH):
    """KGD eq. A6: the quasi-nonsingular J2 STM (N, T, 6, 6) about chief mean
    elements mc (N, 6) at times tau (N, T), assembled from
    :func:`_qns_gradients`: the e vector turns by omega_dot tau and moves by
    (-ey(t), ex(t)) tau g_omega."""
    wdot, exi, eyi, g_lam, g_w, g_iy = _qns_gradients(mc, mu, j2)
    t = tau[..., None]
    ang = wdot[:, None] * tau
    exf, eyf = brouwer.rotate(exi[:, None], eyi[:, None], ang)
    ca, sa = np.cos(ang), np.sin(ang)
    phi = np.zeros(tau.shape + (6, 6))
    phi[..., 1, :] = t * g_lam[:, None]
    phi[..., 2, :] = -eyf[..., None] * t * g_w[:, None]
    phi[..., 3, :] = exf[..., None] * t * g_w[:, None]
    phi[..., 5, :] = t * g_iy[:, None]
    for k in (0, 1, 4, 5):
        phi[..., k, k] += 1.0
    phi[..., 2, 2] += ca
    phi[..., 2, 3] -= sa
    phi[..., 3, 2] += sa
    phi[..., 3, 3] += ca
    return phi


def qns_apply(mc, mu, tau, d0, j2=brouwer.J2_EARTH):
    """qns_stm(mc, mu, tau) @ d0 (N, T, 6) without the matrices: the change of
    each rate per case, then the drift."""
    wdot, exi, eyi, g_lam, g_w, g_iy = _qns_gradients(mc, mu, j2)
    d_lam, d_w, d_iy = (np.sum(g * d0, axis=1)[:, None] for g in (g_lam, g_w, g_iy))
    ang = wdot[:, None] * tau
    exf, eyf = brouwer.rotate(exi[:, None], eyi[:, None], ang)
    dx, dy = brouwer.rotate(d0[:, None, 2], d0[:, None, 3], ang)
    out = np.empty(tau.shape + (6,))
    out[..., 0] = d0[:, None, 0]
    out[..., 1] = d0[:, None, 1] + tau * d_lam
    out[..., 2] = dx - eyf * tau * d_w
    out[..., 3] = dy + exf * tau * d_w
    out[..., 4] = d0[:, None, 4]
    out[..., 5] = d0[:, None, 5] + tau * d_iy
    return out


def _kernel_rho(st, sel, use_qns, d0, n):
    """The compiled kernel's rho (:mod:`vtxo_validate.models._j2_kernel`)
    for cases ``sel``, and which cases it served."""
    mc, mu = st.mc[sel], st.mu[sel]
    if use_qns:
        wdot, exi, eyi, g_lam, g_w, g_iy = _qns_gradients(mc, mu, st.j2)
        z = [np.sum(g * d0, axis=1) for g in (g_lam, g_w, g_iy)]
        percase = np.column_stack([d0, wdot, exi, eyi] + z)
    else:
        _, grad = _rate_gradient(mc, mu, st.j2)
        percase = np.column_stack([d0, np.einsum("nkj,nj->nk", grad, d0)])
    return _j2_kernel.rho(st, sel, "qns" if use_qns else "ns", "koenig", percase, n)


class KoenigJ2:
    name = "koenig-j2"
    description = ("Koenig-Guffanti-D'Amico J2 STM in relative orbital elements, Brouwer-Lyddane mean elements "
                   "(self-contained)")
    source = ("Koenig, Guffanti and D'Amico, JGCD 40(7), 2017, eqs. 2, 14-16, A6; Schaub and Junkins, "
              "Analytical Mechanics of Space Systems, App. F")
    supports_control = False
    options = {"j2": True, "axis": "auto", "state": "auto", "long_period": False, "compiled": True}
    option_choices = {"axis": AXES, "state": STATES}
    requires_epoch = staticmethod(requires_epoch)

    def case_problems(self, batch, j2=True, axis="auto", state="auto", long_period=False, compiled=True):
        """[(case index, problem, fix)] of the cases this model refuses,
        checked at load (:func:`vtxo_validate.cases.variants.refusals`):
        the mean-element start's (:func:`~vtxo_validate.models._mean_elements.start_problems`)
        and, with ``state = "quasi-nonsingular"``, an equatorial leader."""
        out, (oc, _) = start_problems(batch, self.name, axis, j2, bool(long_period) and bool(j2))
        if state == "quasi-nonsingular":
            bad = {i for i, _, _ in out}
            ok = np.array([i not in bad for i in range(len(batch))])
            if ok.any():
                mc = brouwer.osc_to_mean(oc[ok], batch.mu[ok], bool(long_period) and bool(j2),
                                         brouwer.J2_EARTH if j2 else 0.0)
                flat = np.sin(2.0 * np.arctan(np.hypot(mc[:, 4], mc[:, 5]))) < 1e-9
                for i in np.flatnonzero(ok)[flat]:
                    out.append((int(i), f"model {self.name}: case {batch.case_ids[i] if batch.case_ids else i} is "
                                "equatorial, where the quasi-nonsingular state is singular",
                                'use state = "nonsingular" or "auto"'))
        return sorted(out)

    def propagate(self, batch, j2=True, axis="auto", state="auto", long_period=False, compiled=True):
        N = len(batch)
        if N == 0:
            return np.zeros((0,) + batch.t.shape[1:] + (3,))
        st = MeanStart(batch, self.name, axis, j2, long_period)
        E = None
        inc = 2.0 * np.degrees(np.arctan(np.hypot(st.mc[:, 4], st.mc[:, 5])))
        qns = np.full(N, state == "quasi-nonsingular") | ((state == "auto") & (inc >= AUTO_MIN_INC_DEG))
        if state == "quasi-nonsingular" and np.any(np.sin(np.radians(inc)) < 1e-9):
            # Checked at load (case_problems): reached only by a batch built by hand.
            i = int(np.flatnonzero(np.sin(np.radians(inc)) < 1e-9)[0])
            raise InputError(f"model {self.name}: case {batch.case_ids[i] if batch.case_ids else i} is equatorial, "
                             "where the quasi-nonsingular state is singular; use state = \"nonsingular\" or \"auto\"")
        rho = np.empty(st.tau.shape + (3,))
        inertial = np.empty(st.tau.shape + (3,))
        for use_qns, rel, ab, apply in ((True, qns_relative, qns_absolute, qns_apply),
                                        (False, relative, absolute, nonsingular_apply)):
            sel = np.flatnonzero(qns == use_qns)
            if not len(sel):
                continue
            d0 = rel(st.md[sel], st.mc[sel])
            if compiled and jit.available():
                fast, ok = _kernel_rho(st, sel, use_qns, d0, batch.n)
                inertial[sel[ok]] = fast[ok]     # the kernel's rho is inertial already
                sel, d0 = sel[~ok], d0[~ok]      # the numpy path for the cases the kernel handed back
                if not len(sel):
                    continue
            mc = st.mc[sel]
            if E is None:
                E = st.chief_anomaly()
            for ts in time_blocks(len(sel), E.shape[1]):
                mct, Et = st.chief_mean(sel, ts), E[sel, ts]
                md_t = ab(apply(mc, st.mu[sel], st.tau[sel, ts], d0, st.j2), mct)
                rho[sel, ts] = st.position(md_t, Et) - st.position(mct, Et)
            inertial[sel] = st.unrotate(rho[sel], sel)
        return batch.mask_padding(inertial)

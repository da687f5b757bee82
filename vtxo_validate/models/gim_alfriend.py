"""``gim-alfriend``: Gim and Alfriend's state transition matrix of relative
motion about a J2-perturbed eccentric reference orbit ("State Transition
Matrix of Relative Motion for the Perturbed Noncircular Reference Orbit",
JGCD 26(6), 2003; restated in Alfriend, Vadali, Gurfil, How and Breger,
*Spacecraft Formation Flying*, 2010, sec. 7.3 and App. A).

Their geometric method maps the relative state through element
differences:

    dx(t) = Sigma(t) D(t) phi_bar(t, t0) D(t0)^-1 Sigma(t0)^-1 dx(t0),

phi_bar the mean elements' secular J2 STM, D = d(osculating elements) /
d(mean elements) the Jacobian of the first-order Brouwer-Lyddane map, and
Sigma = d(Cartesian state) / d(osculating elements). Here:

- the elements are equinoctial (:mod:`vtxo_validate.orbital.brouwer`), not
  GA's (a, theta, i, q1, q2, Omega): by the chain rule the product is the
  same matrix wherever GA's elements are defined, and it stays defined on
  an equatorial orbit (the paper's GTO), where theta and Omega are not;
- phi_bar is the nonsingular mean STM of
  :mod:`vtxo_validate.models._mean_elements` (Brouwer's secular rates
  linearized);
- Sigma(t) D(t), as one Jacobian of mean elements to the osculating
  position, is taken by central differences of the map (a step of 1e-6 in
  the scaled elements, ~25 m at GTO: truncation and round-off both near
  1e-10 of the separation), not from App. A's closed forms of Sigma and D,
  which are not in the material reachable here. At t0 the full 6 x 6
  (position and velocity) is taken and solved; at every later time only
  its product with phi_bar d(mean), one direction, two evaluations.

Everything is linear in dx(t0): the model is the linearization of the
first-order J2 theory about the leader, and ``j2 = false`` leaves the
linearized Kepler problem, Yamanaka-Ankersen's (its oracle).
Options as ``koenig-j2``'s: ``axis``, ``j2``, ``long_period`` (default
false, the long-period terms left out, as there).
Option ``compiled`` as ``koenig-j2``'s (the kernel's central difference is
the numpy path's to 1e-7 of the separation: the numpy solver's round-off
over the 1e-6 step).
"""

import numpy as np

from vtxo_validate.models import _j2_kernel
from vtxo_validate.models._mean_elements import (
    MeanStart,
    _rate_gradient,
    absolute,
    nonsingular_apply,
    start_problems,
    time_blocks,
)
from vtxo_validate.models._pole import AXES, requires_epoch
from vtxo_validate.orbital import brouwer, jit

#: Central-difference step in the scaled elements (da / a, d lam, ...).
STEP = 1e-6


def _state(st, mean):
    """Osculating Cartesian states (N, 6, 6) of mean elements (N, 6, 6)."""
    mu = st.mu.reshape((-1,) + (1,) * (mean.ndim - 2))
    r, v = brouwer.from_equinoctial(brouwer.mean_to_osc(mean, mu, st.long_period, st.j2), mu)
    return np.concatenate([r, v], axis=-1)


class GimAlfriend:
    name = "gim-alfriend"
    description = "Gim-Alfriend J2 STM about an eccentric reference, Brouwer-Lyddane mean elements (self-contained)"
    source = ("Gim and Alfriend, JGCD 26(6), 2003; Alfriend et al., Spacecraft Formation Flying, 2010, sec. 7.3; "
              "Schaub and Junkins, App. F")
    supports_control = False
    options = {"j2": True, "axis": "auto", "long_period": False, "compiled": True}
    option_choices = {"axis": AXES}
    requires_epoch = staticmethod(requires_epoch)

    def case_problems(self, batch, j2=True, axis="auto", long_period=False, compiled=True):
        """[(case index, problem, fix)] of the cases this model refuses,
        checked at load: the mean-element start's."""
        return start_problems(batch, self.name, axis, j2, bool(long_period) and bool(j2))[0]

    def propagate(self, batch, j2=True, axis="auto", long_period=False, compiled=True):
        N = len(batch)
        if N == 0:
            return np.zeros((0,) + batch.t.shape[1:] + (3,))
        st = MeanStart(batch, self.name, axis, j2, long_period)
        # Sigma(t0) D(t0): columns d(state) / d(scaled element j), (N, 6, 6).
        steps = STEP * np.eye(6)
        plus = absolute(np.broadcast_to(steps, (N, 6, 6)), st.mc[:, None, :])
        minus = absolute(np.broadcast_to(-steps, (N, 6, 6)), st.mc[:, None, :])
        J0 = np.swapaxes((_state(st, plus) - _state(st, minus)) / (2.0 * STEP), 1, 2)
        dx0 = st.deputy - st.chief
        dm0 = np.linalg.solve(J0, dx0[..., None])[..., 0]
        rho = np.empty(st.tau.shape + (3,))
        idx = np.arange(N)
        if compiled and jit.available():
            _, grad = _rate_gradient(st.mc, st.mu, st.j2)
            fast, ok = _j2_kernel.rho(st, idx, "ns", "gim",
                                      np.column_stack([dm0, np.einsum("nkj,nj->nk", grad, dm0)]), batch.n)
            rho[ok] = fast[ok]                   # the kernel's rho is inertial already
            idx = idx[~ok]                       # the numpy path for the cases the kernel handed back
        if len(idx):
            E = st.chief_anomaly()
            for ts in time_blocks(len(idx), E.shape[1]):
                dm = nonsingular_apply(st.mc[idx], st.mu[idx], st.tau[idx, ts], dm0[idx], st.j2)
                size = np.linalg.norm(dm, axis=-1, keepdims=True)
                u = dm / np.where(size > 0, size, 1.0)
                mct, Et = st.chief_mean(idx, ts), E[idx, ts]
                rho[idx, ts] = (st.position(absolute(STEP * u, mct), Et)
                                - st.position(absolute(-STEP * u, mct), Et)) * (size / (2.0 * STEP))
            rho[idx] = st.unrotate(rho[idx], idx)
        return batch.mask_padding(rho)

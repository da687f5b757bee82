"""``calhoun-shah-ode45``: the paper's eqs. 1-4 integrated the way its
MATLAB code most likely was, by ode45.

ode45 is the Dormand-Prince 5(4) pair with MATLAB's documented step control
(Shampine and Reichelt, "The MATLAB ODE Suite", SIAM J. Sci. Comput. 18(1),
1997, and ode45's reference page), reproduced here step for step:

- error estimate err = h * || (f E) / max(|y|, |y_new|, AbsTol / RelTol) ||_inf,
  a step accepted when err <= RelTol (RelTol no smaller than 100 eps);
- after a rejection h *= max(0.1, 0.8 (RelTol / err)^(1/5)), after a second
  one h /= 2; after an accepted step with no rejection h /= 1.25
  (err / RelTol)^(1/5), at most a fivefold increase;
- initial step min(MaxStep, first output interval), cut to 1 / rh with
  rh = || f0 / max(|y0|, threshold) ||_inf / (0.8 RelTol^(1/5));
- MaxStep 0.1 |tfinal - t0|; a step within 10 % of tfinal is stretched to it;
- output at the requested times by ode45's continuous extension (ntrp45).

The state is what the paper's equations are written in, in metres and
seconds: the leader's two-body orbit integrated alongside (its position and
velocity, the "Keplerian leader" of eqs. 1-2) and [delta, delta_dot] of eq.
3, twelve components under one error control, as one call of ode45 with
RelTol and AbsTol (defaults 1e-3 and 1e-6, ode45's) would integrate them.
Each case steps on its own; the batch moves in lockstep arrays.
"""

import numpy as np

#: Dormand-Prince 5(4): nodes, stage weights, fifth-order weights (FSAL) and
#: the error weights E = b5 - b4 (Dormand and Prince, J. Comput. Appl. Math.
#: 6(1), 1980; ode45's tableau).
C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
A = [[], [1 / 5], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
     [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
     [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
     [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]]
E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
#: ntrp45's continuous extension: y(t + s h) = y + h sum_j f_j (BI[j] . [s, s^2, s^3, s^4]).
BI = np.array([[1.0, -183 / 64, 37 / 12, -145 / 128],
               [0.0, 0.0, 0.0, 0.0],
               [0.0, 1500 / 371, -1000 / 159, 1000 / 371],
               [0.0, -125 / 32, 125 / 12, -375 / 64],
               [0.0, 9477 / 3392, -729 / 106, 25515 / 6784],
               [0.0, -11 / 7, 11 / 3, -55 / 28],
               [0.0, 3 / 2, -4.0, 5 / 2]])
POW = 1.0 / 5.0
EPS = np.finfo(float).eps
#: Most steps a case may take (a runaway tolerance or gain is refused).
MAX_STEPS = 2_000_000


def _rhs(y, mu, R, kp, kd):
    """d/dt of [r_L, v_L, delta, delta_dot] (N, 12), metres and seconds."""
    r = y[:, 0:3]
    rn2 = np.sum(r * r, axis=1)
    rn = np.sqrt(rn2)
    k = (mu / (rn2 * rn))[:, None]
    rhat = r / rn[:, None]
    d = y[:, 6:9]
    w = d + R  # Gamma (delta + R_ref), eq. 1: Gamma w = -mu/r^3 (w - 3 rhat (rhat . w))
    gw = -k * (w - 3.0 * rhat * np.sum(rhat * w, axis=1)[:, None])
    u = -(np.einsum("nij,nj->ni", kd, y[:, 9:12]) + np.einsum("nij,nj->ni", kp, d))
    return np.concatenate([y[:, 3:6], -k * r, y[:, 9:12], gw + u], axis=1)


def ode45(fun, y0, t_out, n_out, rel_tol=1e-3, abs_tol=1e-6, max_step=None, components=None,
          on_failure="raise"):
    """MATLAB's ode45 on a batch of N problems, each on its own steps.

    ``fun(t, y, idx)`` gives dy/dt (M, d) at times t (M,) and states y (M, d)
    of the cases ``idx`` (M,). ``y0`` (N, d) at t = 0; ``t_out`` (N, T)
    output times from 0 (a case uses its first ``n_out`` of them; with two,
    0 and tfinal, ode45's initial step and MaxStep follow from tfinal alone,
    as with a two-element tspan). ``components``: the state columns to
    output (default all). Where ode45 gives up (the step falls below 16
    eps(t), as when the solution blows up), ``on_failure="raise"`` raises
    FloatingPointError and ``"nan"`` ends that case there, its later output
    NaN. Returns (Y (N, T, k) at t_out, steps (N,), rejected (N,)).
    """
    y = np.array(y0, dtype=float)
    N, d = y.shape
    T = t_out.shape[1]
    comp = np.arange(d) if components is None else np.arange(d)[components]
    rtol = max(rel_tol, 100.0 * EPS)
    threshold = abs_tol / rtol
    out = np.full((N, T, len(comp)), np.nan)
    out[:, 0] = y[:, comp]
    idx = np.arange(N)
    tf = t_out[idx, n_out - 1]
    hmax = 0.1 * tf if max_step is None else np.minimum(max_step, tf)
    htspan = np.where(n_out > 1, t_out[:, 1] - t_out[:, 0], tf)
    t = np.zeros(N)
    f1 = fun(t, y, idx)
    absh = np.minimum(hmax, htspan)
    rh = np.max(np.abs(f1) / np.maximum(np.abs(y), threshold), axis=1) / (0.8 * rtol ** POW)
    with np.errstate(divide="ignore"):
        absh = np.where(absh * rh > 1.0, 1.0 / rh, absh)
    absh = np.maximum(absh, 16.0 * EPS * np.abs(t))
    # The output grid as one sorted row, each case its own span, for one search.
    span = np.nanmax(t_out) + 1.0
    valid = np.arange(T)[None, :] < n_out[:, None]
    flat = (np.where(valid, t_out, span) + (np.arange(N) * 2.0 * span)[:, None]).ravel()
    nxt = np.ones(N, dtype=int)  # next output sample of each case
    active = tf > 0.0
    retry = np.zeros(N, dtype=bool)  # inside ode45's inner loop, after a rejection
    nofailed = np.ones(N, dtype=bool)
    steps = np.zeros(N, dtype=int)
    rejected = np.zeros(N, dtype=int)
    while np.any(active):
        a = np.nonzero(active)[0]
        ta = t[a]
        hmin = 16.0 * EPS * np.abs(ta)
        fresh = ~retry[a]
        ab = absh[a]
        # The outer loop's clamp and stretch happen only before a fresh step;
        # a retry takes the shrunken step as it is (ode45: done = false).
        ab = np.where(fresh, np.minimum(hmax[a], np.maximum(hmin, ab)), ab)
        fin = fresh & (1.1 * ab >= tf[a] - ta)
        h = np.where(fin, tf[a] - ta, ab)
        ab = np.abs(h)
        ya, ks = y[a], [f1[a]]
        for s in range(1, 6):
            ys = ya + h[:, None] * sum(A[s][j] * ks[j] for j in range(s) if A[s][j] != 0.0)
            ks.append(fun(ta + C[s] * h, ys, a))
        tnew = np.where(fin, tf[a], ta + h)
        h = tnew - ta  # purify h, as ode45 does
        ynew = ya + h[:, None] * sum(A[6][j] * ks[j] for j in range(6) if A[6][j] != 0.0)
        ks.append(fun(tnew, ynew, a))
        fE = sum(E[j] * ks[j] for j in range(7) if E[j] != 0.0)
        err = ab * np.max(np.abs(fE) / np.maximum(np.maximum(np.abs(ya), np.abs(ynew)), threshold), axis=1)
        ok = err <= rtol
        bad = a[~ok]
        if len(bad):
            stuck = ab[~ok] <= hmin[~ok]
            if np.any(stuck):
                if on_failure == "raise":
                    raise FloatingPointError("ode45: the tolerance could not be met (step below 16 eps(t))")
                active[bad[stuck]] = False
            e_bad, ab_bad, hmin_bad = err[~ok], ab[~ok], hmin[~ok]
            absh[bad] = np.where(nofailed[bad],
                                 np.maximum(hmin_bad, ab_bad * np.maximum(0.1, 0.8 * (rtol / e_bad) ** POW)),
                                 np.maximum(hmin_bad, 0.5 * ab_bad))
            nofailed[bad] = False
            retry[bad] = True
            rejected[bad] += 1
        good = a[ok]
        if len(good):
            hg, tg, yg, yn = h[ok], ta[ok], ya[ok], ynew[ok]
            kg = [k[ok] for k in ks]
            # Output at the samples in (t, tnew], by ode45's ntrp45.
            hi = np.minimum(np.searchsorted(flat, tnew[ok] + good * 2.0 * span, side="right") - good * T,
                            n_out[good])
            # The offsets round: settle the sample at the step's end by an
            # exact comparison, so which step outputs it never depends on
            # the batch (its span sets the offsets).
            tn = tnew[ok]
            back = (hi > nxt[good]) & (t_out[good, np.maximum(hi - 1, 0)] > tn)
            hi = hi - back
            fwd = (hi < n_out[good]) & (t_out[good, np.minimum(hi, T - 1)] <= tn)
            hi = hi + fwd
            cnt = np.maximum(hi - nxt[good], 0)
            if cnt.sum():
                rows = np.repeat(np.arange(len(good)), cnt)
                cols = np.concatenate([np.arange(nxt[i], e) for i, e in zip(good, hi) if e > nxt[i]])
                who = good[rows]
                tt = t_out[who, cols]
                hh = hg[rows]
                sv = (tt - tg[rows]) / hh
                # Elementwise sums in a fixed order: a matrix product's
                # summation order may change with the number of rows.
                pw = (sv, sv * sv, sv ** 3, sv ** 4)
                acc = 0.0
                for j in range(7):
                    if BI[j].any():
                        wj = ((BI[j, 0] * pw[0] + BI[j, 1] * pw[1]) + BI[j, 2] * pw[2]) + BI[j, 3] * pw[3]
                        acc = acc + wj[:, None] * kg[j][rows][:, comp]
                yi = yg[rows][:, comp] + hh[:, None] * acc
                exact = tt == tnew[ok][rows]
                yi[exact] = yn[rows][exact][:, comp]
                out[who, cols] = yi
                nxt[good] = np.maximum(nxt[good], hi)
            temp = 1.25 * (err[ok] / rtol) ** POW
            grow = np.where(temp > 0.2, ab[ok] / np.where(temp > 0.2, temp, 1.0), 5.0 * ab[ok])
            absh[good] = np.where(nofailed[good], grow, ab[ok])
            t[good], y[good], f1[good] = tnew[ok], yn, kg[6]
            nofailed[good] = True
            retry[good] = False
            steps[good] += 1
            active[good[fin[ok]]] = False
            if np.any(steps[good] > MAX_STEPS):
                raise FloatingPointError(f"ode45: more than {MAX_STEPS:,} steps in a case; loosen the tolerances")
    return out, steps, rejected


def ode45_relative(leader0_m, R_m, relv_m, t_out, n_out, mu_m, kp, kd, rel_tol=1e-3, abs_tol=1e-6,
                   max_step=None):
    """Eqs. 1-4 by ode45 for a batch (metres, seconds): the state [r_L, v_L,
    delta, delta_dot]. Returns (rho (N, T, 3) m at t_out, steps, rejected)."""
    N = len(leader0_m)
    y0 = np.concatenate([leader0_m, np.zeros((N, 3)), relv_m], axis=1)

    def fun(t, y, idx):
        return _rhs(y, mu_m[idx], R_m[idx], kp[idx], kd[idx])
    d, steps, rejected = ode45(fun, y0, t_out, n_out, rel_tol, abs_tol, max_step, components=slice(6, 9))
    return R_m[:, None, :] + d, steps, rejected


class CalhounShahOde45:
    name = "calhoun-shah-ode45"
    description = "the paper's eqs. 1-4 integrated by ode45 (Dormand-Prince 5(4), MATLAB's step control), m and s"
    source = "VTXO paper, eqs. 1-4; MATLAB ode45 (Shampine and Reichelt, 1997)"
    supports_control = True
    options = {"rel_tol": 1e-3, "abs_tol": 1e-6, "max_step_s": None}
    #: Checked when the case file loads (bounds excluded): a step of zero,
    #: or a tolerance of zero or below, would never finish.
    option_ranges = {"rel_tol": (0.0, 1.0), "abs_tol": (0.0, float("inf")), "max_step_s": (0.0, float("inf"))}

    @staticmethod
    def steps_estimate(duration_s, options):
        """Integrator steps a case takes at least: a max_step_s caps each step."""
        h = dict(options).get("max_step_s")
        return 0.0 if h is None else float(duration_s) / float(h)

    def propagate(self, batch, rel_tol=1e-3, abs_tol=1e-6, max_step_s=None):
        for k, v in (("rel_tol", rel_tol), ("abs_tol", abs_tol)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                from vtxo_validate.errors import InputError
                raise InputError(f"model calhoun-shah-ode45: option {k} must be a positive number, got {v!r}")
        rho, self.last_steps, self.last_rejected = ode45_relative(
            batch.leader0 * 1e3, batch.sep0 * 1e3, batch.relv0 * 1e3, batch.t, batch.n, batch.mu * 1e9,
            batch.kp, batch.kd, rel_tol=float(rel_tol), abs_tol=float(abs_tol), max_step=max_step_s)
        return batch.mask_padding(rho / 1e3)

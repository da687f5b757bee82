"""The paper's free-drift closed form (eq. 1 with u = 0: w(t) = Phi(t, 0)
w(0), :func:`vtxo_validate.orbital.linear.free_drift_exact`) on positions,
as one compiled kernel per sample (:mod:`vtxo_validate.orbital.jit`).

The two-body state transition matrix applied to w(0) = (dr, dv) is the
derivative of the Keplerian position along w(0), here in Lagrange's f and g
in the eccentric-anomaly increment x (Curtis, eqs. 3.69-3.70; the form of
``linear._leader_at_dE``):

    n t = x + e sin E0 (1 - cos x) - e cos E0 sin x          (Kepler)
    f = 1 - (a / r0) (1 - cos x),   g = t - (x - sin x) / n,   r = f r0 + g v0

At fixed t the increment moves by dx = -(d(e sin E0) (1 - cos x) - d(e cos
E0) sin x - dn t) / (r / a), r / a = 1 + e sin E0 sin x - e cos E0 cos x
(the implicit-function theorem on Kepler's equation), and

    df = -(da / r0 - a dr0 / r0^2) (1 - cos x) - (a / r0) sin x dx
    dg = -(1 - cos x) dx / n + (x - sin x) dn / n^2
    Phi w(0) = df r0 + f dr + dg v0 + g dv,

where the constants' derivatives along w(0) are per case: dr0 = r0 . dr /
r0, d(1/a) = -2 dr0 / r0^2 - 2 v0 . dv / mu, dn = -(3/2) n da / a, d(e sin
E0) = (dr . v0 + r0 . dv) / sqrt(mu a) - (1/2) e sin E0 da / a, d(e cos E0)
= -dr0 / a + r0 da / a^2. Kepler's equation is solved in the absolute
anomaly by Danby's start and five Halley steps (at round-off to e = 0.99;
residual-checked, the numpy closed form taking any case that misses). The
numpy closed form, in universal variables, is the kernel's oracle
(tests/test_linear.py).
"""

import numpy as np

from vtxo_validate.orbital import jit
from vtxo_validate.orbital.kepler import anomaly_constants

#: Largest scaled Kepler residual a sample may leave (jit's).
MAX_RESIDUAL = jit.MAX_RESIDUAL
STEPS = 5
#: Cases the kernel handed back to the numpy closed form in this process.
fallbacks = 0

NAMES = ("t", "r0x", "r0y", "r0z", "v0x", "v0y", "v0z", "drx", "dry", "drz", "dvx", "dvy", "dvz",
         "n", "es", "ec", "E0", "a_r0", "d_es", "d_ec", "d_n", "q")


def _build(hy, ops):
    v = dict(zip(NAMES, hy.make_vars(*NAMES)))
    t, n, es, ec, E0 = v["t"], v["n"], v["es"], v["ec"], v["E0"]
    e = hy.sqrt(es * es + ec * ec)
    M = E0 - es + n * t
    E, _, _, res = jit.halley_kepler(hy, jit.danby(hy, M, e), e, M, STEPS)
    x = E - E0
    s, c = hy.sin(x), hy.cos(x)
    omc = hy.select(hy.gt(c, 0.0), s * s / (1.0 + c), 1.0 - c)     # 1 - cos x without cancellation
    D = 1.0 + es * s - ec * c
    dx = -(v["d_es"] * omc - v["d_ec"] * s - v["d_n"] * t) / D
    f = 1.0 - v["a_r0"] * omc
    g = t - (x - s) / n
    df = -v["q"] * omc - v["a_r0"] * s * dx
    dg = -omc * dx / n + (x - s) * v["d_n"] / (n * n)
    out = [df * v[f"r0{k}"] + f * v[f"dr{k}"] + dg * v[f"v0{k}"] + g * v[f"dv{k}"] for k in "xyz"]
    return [v[k] for k in NAMES], out + [hy.sqrt(res * res)]


def free_drift_positions(leader0, w0, t_eval, mu, n_eval, into, less=None):
    """The position part of Phi(t, 0) w0, less ``less`` (N, 3) if given,
    written into ``into``, component-major (3, N, T) (a transposed view of
    an (N, T, 3) array serves), on the grids t_eval (each case's first
    n_eval samples are its own; the caller masks the rest); returns ``ok``
    (N,), false for a case the kernel hands back (a Kepler solve off
    round-off)."""
    global fallbacks
    N, T = t_eval.shape
    ac = anomaly_constants(leader0, mu)
    r0v, v0v, dr, dv = leader0[:, :3], leader0[:, 3:], w0[:, :3], w0[:, 3:]
    r0, a, n = ac.r0, ac.a, ac.n
    d_r0 = np.sum(r0v * dr, axis=1) / r0
    d_inv_a = -2.0 * d_r0 / (r0 * r0) - 2.0 * np.sum(v0v * dv, axis=1) / mu
    d_a = -a * a * d_inv_a
    d_n = -1.5 * n * d_a / a
    d_es = (np.sum(dr * v0v, axis=1) + np.sum(r0v * dv, axis=1)) / np.sqrt(mu * a) - 0.5 * ac.esinE0 * d_a / a
    d_ec = -d_r0 / a + r0 * d_a / (a * a)
    q = d_a / r0 - a * d_r0 / (r0 * r0)
    cols = np.column_stack([r0v, v0v, dr, dv, n, ac.esinE0, ac.ecosE0, np.arctan2(ac.esinE0, ac.ecosE0), a / r0,
                            d_es, d_ec, d_n, q])
    # A few cases at a time, each on its own samples (jit.Kernel.by_cases).
    k = jit.kernel(("free-drift", STEPS), _build)
    miss = np.zeros((N, T))
    percase = np.ascontiguousarray(cols.T)
    less = None if less is None else np.asarray(less)

    def fill(buf, cs, w):
        buf[0] = t_eval[cs, :w]
        buf[1:] = percase[:, cs, None]

    def emit(out, cs, w):
        if less is None:
            into[:, cs, :w] = out[:3]
        else:
            np.subtract(out[:3], less[cs].T[:, :, None], out=into[:, cs, :w])
        miss[cs, :w] = out[3]
    k.by_cases(N, T, fill, emit, n_eval)
    live = np.arange(T)[None, :] < np.asarray(n_eval)[:, None]
    ok = ~(~(miss <= MAX_RESIDUAL) & live).any(axis=1)
    fallbacks += int((~ok).sum())
    return ok

"""The J2 state transition matrices' per-sample work (``koenig-j2``,
``gim-alfriend``) as one compiled kernel (:mod:`vtxo_validate.orbital.jit`).

Per sample the models take the chief's mean elements along their secular
drift, the relative state along the STM, the two element sets whose
osculating positions they difference, and Brouwer-Lyddane's map of each to
an osculating position with its two Kepler solves. In numpy that is about
200 array passes a sample; here it is one compiled pass, with the same
formulas: the map's are :func:`vtxo_validate.orbital.brouwer.short_period_terms`
itself, evaluated on heyoka expressions, and the drift and the STMs are
those of :mod:`vtxo_validate.models._mean_elements` and
:mod:`vtxo_validate.models.koenig_j2` written per sample:

- chief (propagate_mean): lam = lam0 + lam' tau, (ex, ey) and (ix, iy)
  turned by varpi' tau and Omega' tau;
- ``ns`` (nonsingular_apply): d(t) = d0 + rows turned with the chief, plus
  tau times the rates' changes dz;
- ``qns`` (qns_apply, then qns_absolute, rewritten without angles: the
  deputy's Omega and i are the chief's turned by dOmega = d5 / sin i and d4).

Kepler's equation is solved by fixed Halley steps (:data:`CHIEF_STEPS`
and the rest, below), and the kernel returns the largest scaled residual
left; :func:`rho` checks it against :data:`MAX_STEP` and hands a case that
misses it back to the numpy path, case by case. The numpy path is the
kernel's oracle (tests/test_model_stm.py).
"""

import numpy as np

from vtxo_validate.constants import R_EARTH_J2_km
from vtxo_validate.orbital import brouwer, jit

#: Largest scaled residual a sample's Kepler solves may leave (jit's).
MAX_STEP = jit.MAX_RESIDUAL
#: Halley steps: the chief's from Danby's start (at round-off to e = 0.99
#: after five); another element set's mean anomaly, and each osculating
#: one, from a start linearized about a solved anomaly and then put once
#: through E = M + e sin E. The linearization is off by the square of the
#: anomalies' difference (1e-4 rad for craft 200 km apart on a GTO; O(J2^2)
#: between mean and osculating), and on a near-circular orbit, where the
#: perigee is ill-defined, by O(e); the fixed-point pass multiplies either
#: by e cos E < 1 (by e on a near-circular orbit), so two steps and one
#: step reach round-off.
CHIEF_STEPS, MEAN_STEPS, OSC_STEPS = 5, 2, 1
#: Cases the kernel handed back to the numpy path in this process.
fallbacks = 0
TWO_PI = 2.0 * np.pi


def _rot(x, y, c, s):
    return x * c - y * s, x * s + y * c


def _wrap1(hy, d):
    """d into (-pi, pi] for |d| < 3 pi (a difference of two atan2)."""
    return hy.select(hy.gt(d, np.pi), d - TWO_PI, hy.select(hy.lt(d, -np.pi), d + TWO_PI, d))


def _position(hy, ops, el, M, E_start, e, long_period, j2, solved=None):
    """Osculating position of mean elements el whose mean anomaly (from
    varpi, on E_start's branch) is M; brouwer._osc_position's steps.
    ``solved``: (E, sin E, cos E, residual) already at the root. Returns
    the position and the solves' residuals."""
    E, sE, cE, r1 = solved or jit.halley_kepler(hy, M + e * hy.sin(E_start), e, M, MEAN_STEPS)
    a_o, lam_o, d1, d2, d3, d4, sM, cM = brouwer.short_period_terms(el, E, (sE, cE), long_period, j2,
                                                                    R_EARTH_J2_km, ops)
    e_o = hy.sqrt(d1 * d1 + d2 * d2)
    dMo = hy.atan2(d1 * cM - d2 * sM, d2 * cM + d1 * sM)          # M' - M, branch-free
    E_lin = E + (dMo + (e_o - e) * sE) / (1.0 - e * cE)
    Eo, sEo, cEo, r2 = jit.halley_kepler(hy, M + dMo + e_o * hy.sin(E_lin), e_o, M + dMo, OSC_STEPS)
    L = lam_o + brouwer.center(Eo, e_o, sEo, cEo, ops) + e_o * sEo
    ch_o = hy.sqrt(1.0 - d3 * d3 - d4 * d4)
    ix, iy = d4 / ch_o, d3 / ch_o
    den = 1.0 + ix * ix + iy * iy
    f = ((1.0 - iy * iy + ix * ix) / den, 2.0 * ix * iy / den, -2.0 * iy / den)
    g = (2.0 * ix * iy / den, (1.0 + iy * iy - ix * ix) / den, 2.0 * ix / den)
    rr = a_o * (1.0 - e_o * cEo)
    x, y = rr * hy.cos(L), rr * hy.sin(L)
    return [x * fi + y * gi for fi, gi in zip(f, g)], [r1, r2]


#: Each kernel's per-case inputs after the common ones (the chief's mean
#: elements a, lam, ex, ey, ix, iy, its secular rates lam', varpi', Omega',
#: its mean anomaly M0, the J2 coefficient and the rows of the pole frame R,
#: whose transpose turns the output back to inertial).
COMMON = ("a", "lam", "ex", "ey", "ix", "iy", "dl", "dw", "dO", "M0", "j2",
          "R00", "R01", "R02", "R10", "R11", "R12", "R20", "R21", "R22")
STATE = {"ns": ("d0", "d1", "d2", "d3", "d4", "d5", "z0", "z1", "z2"),
         "qns": ("d0", "d1", "d2", "d3", "d4", "d5", "wdot", "exi", "eyi", "zl", "zw", "zi")}


def _build(state, mode, long_period):
    def build(hy, ops):
        names = ("tau",) + COMMON + STATE[state]
        v = dict(zip(names, hy.make_vars(*names)))
        tau, j2 = v["tau"], v["j2"]
        # The chief's mean elements at tau (brouwer.propagate_mean).
        cw, sw = hy.cos(v["dw"] * tau), hy.sin(v["dw"] * tau)
        cO, sO = hy.cos(v["dO"] * tau), hy.sin(v["dO"] * tau)
        ex, ey = _rot(v["ex"], v["ey"], cw, sw)
        ix, iy = _rot(v["ix"], v["iy"], cO, sO)
        a, lam = v["a"], v["lam"] + v["dl"] * tau
        chief = (a, lam, ex, ey, ix, iy)
        e_c = hy.sqrt(ex * ex + ey * ey)
        # Its mean anomaly from varpi: M0 + (lam' - varpi') tau (varpi = 0 on a circle).
        Mc = v["M0"] + (v["dl"] - ops.where(ops.positive(e_c), v["dw"], 0.0)) * tau
        Ec, sEc, cEc, r0 = jit.halley_kepler(hy, jit.danby(hy, Mc, e_c), e_c, Mc, CHIEF_STEPS)
        d = [v[f"d{k}"] for k in range(6)]
        if state == "ns":     # _mean_elements.nonsingular_apply, then absolute
            q = [d[0], d[1] + tau * v["z0"]]
            dx, dy = _rot(d[2], d[3], cw, sw)
            q += [dx - ey * tau * v["z1"], dy + ex * tau * v["z1"]]
            dx, dy = _rot(d[4], d[5], cO, sO)
            q += [dx - iy * tau * v["z2"], dy + ix * tau * v["z2"]]
        else:                 # koenig_j2.qns_apply
            cwq, swq = hy.cos(v["wdot"] * tau), hy.sin(v["wdot"] * tau)
            exf, eyf = _rot(v["exi"], v["eyi"], cwq, swq)
            dx, dy = _rot(d[2], d[3], cwq, swq)
            q = [d[0], d[1] + tau * v["zl"], dx - eyf * tau * v["zw"], dy + exf * tau * v["zw"], d[4],
                 d[5] + tau * v["zi"]]
        # The two element sets whose positions are differenced (None: the chief).
        if mode == "koenig":
            sets, scale = [q, None], 1.0
        else:                 # gim-alfriend: the central difference along d(t), STEP on each side
            size = hy.sqrt(sum(x * x for x in q))
            u = [x / ops.where(ops.positive(size), size, 1.0) for x in q]
            sets, scale = [[STEP * x for x in u], [-STEP * x for x in u]], size / (2.0 * STEP)
        pos, res = [], [r0]
        for dq in sets:
            if dq is None:    # the chief itself, its anomaly solved
                p, r = _position(hy, ops, chief, Mc, Ec, e_c, long_period, j2, (Ec, sEc, cEc, r0))
                pos.append(p)
                res += r[1:]
                continue
            el = ((a * (1.0 + dq[0]),) + tuple(c + x for c, x in zip(chief[1:], dq[1:])) if state == "ns"
                  else _qns_absolute(hy, chief, dq))
            ed = hy.sqrt(el[2] * el[2] + el[3] * el[3])
            # Its mean anomaly on the chief's branch: Mc + its lam's and varpi's changes.
            dv = _wrap1(hy, hy.atan2(el[3], el[2]) - hy.atan2(ey, ex))
            Md = Mc + (el[1] - lam) - dv
            Es = Ec + (Md - Mc + (ed - e_c) * sEc) / (1.0 - e_c * cEc)
            p, r = _position(hy, ops, el, Md, Es, ed, long_period, j2)
            pos.append(p)
            res += r
        rho = [(pa - pb) * scale for pa, pb in zip(*pos)]
        rho = [rho[0] * v[f"R0{k}"] + rho[1] * v[f"R1{k}"] + rho[2] * v[f"R2{k}"] for k in range(3)]
        big = res[0] * res[0]
        for r in res[1:]:
            big = hy.select(hy.gt(r * r, big), r * r, big)
        return [v[k] for k in names], rho + [hy.sqrt(big)]
    return build


#: gim-alfriend's central-difference step in the scaled elements (its STEP).
STEP = 1e-6


def _qns_absolute(hy, chief, dq):
    """koenig_j2.qns_absolute without angles: the deputy's node and
    inclination are the chief's turned by dOmega = d5 / sin i and d4."""
    a, lam, ex, ey, ix, iy = chief
    t2 = ix * ix + iy * iy
    tn = hy.sqrt(t2)
    cO, sO = ix / tn, iy / tn                      # qns is refused on an equatorial chief
    ci, si = (1.0 - t2) / (1.0 + t2), 2.0 * tn / (1.0 + t2)
    dOm = dq[5] / si
    ecw, esw = ex * cO + ey * sO, ey * cO - ex * sO  # e (cos omega, sin omega)
    exd, eyd = ecw + dq[2], esw + dq[3]
    cOd, sOd = _rot(cO, sO, hy.cos(dOm), hy.sin(dOm))
    th = hy.tan(0.5 * dq[4])
    td = (tn + th) / (1.0 - tn * th)                # tan((i + d4) / 2)
    return (a * (1.0 + dq[0]), lam + dq[1] + dOm * (1.0 - ci), exd * cOd - eyd * sOd, exd * sOd + eyd * cOd,
            td * cOd, td * sOd)


def kernel(state, mode, long_period):
    key = ("j2-stm", state, mode, bool(long_period), CHIEF_STEPS, MEAN_STEPS, OSC_STEPS)
    return jit.kernel(key, _build(state, mode, bool(long_period)))


def rho(st, sel, state, mode, percase, n):
    """(rho, ok): rho (len(sel), T, 3), inertial, of cases ``sel`` of
    MeanStart ``st`` by the compiled kernel, NaN past each case's n
    samples, and ``ok`` (len(sel),), false for a case one of whose Kepler
    solves missed :data:`MAX_STEP` (the caller takes the numpy path for
    it: case by case, so no case's numbers depend on its batch).
    ``percase``: the state's inputs (len(sel), k)."""
    global fallbacks
    mc = st.mc[sel]
    dl, dw, dO = brouwer.secular_rates(mc, st.mu[sel], st.j2)
    M0 = mc[:, 1] - np.arctan2(mc[:, 3], mc[:, 2])
    cols = np.column_stack([mc, dl, dw, dO, M0, np.full(len(sel), st.j2), st.R[sel].reshape(-1, 9), percase])
    N, T = len(sel), st.tau.shape[1]
    counts = np.asarray(n)[sel]
    tau = st.tau[sel]
    percase = np.ascontiguousarray(cols.T)
    out_rho = np.empty((N, T, 3))
    res = np.zeros((N, T))

    def fill(buf, cs, w):
        buf[0] = tau[cs, :w]
        buf[1:] = percase[:, cs, None]

    def emit(out, cs, w):
        out_rho[cs, :w] = np.moveaxis(out[:3], 0, -1)
        res[cs, :w] = out[3]
    kernel(state, mode, st.long_period).by_cases(N, T, fill, emit, counts)
    live = np.arange(T)[None, :] < counts[:, None]
    out_rho[~live] = np.nan
    ok = ~(~(res <= MAX_STEP) & live).any(axis=1)
    fallbacks += int((~ok).sum())
    return out_rho, ok

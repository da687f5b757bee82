"""Formation-keeping Delta-V: the VTXO paper's ANALYSIS section (Figs. 6-11,
"Mission Lifetime"), on the linear model, checked on the truth.

The FollowerSat holds R_ref (fixed in ECI) with the PD law of eq. 4,
u = -Kd delta_dot - Kp delta (stabilizing sign), from delta(0) = 0; the
commanded acceleration u(t) is what the propulsion delivers, and
Delta-V over a window is the integral of |u| over it.

Telescope axis and sign: the axis ``a`` is the unit vector from the
telescope to the source, by right ascension and declination in ECI. The
lens flies on the LeaderSat and the detector on the FollowerSat behind it,
so R_ref = follower - leader = -focal * a. |u| is odd-symmetric in R_ref
(the model is linear), so a source and its antipode cost the same.

Speed: the controlled linear response is linear in R_ref (delta(0) = 0), so
three runs (R_ref = x, y, z, one batch) give the acceleration matrix U(t)
with u(t) = U(t) R_ref for every axis and focal length at once; a whole-sky
map is a matrix product.

Named axes (the paper's Fig. 6), in the leader orbit's perifocal frame: P
towards perigee along the apse line, Q in the plane normal to it, W normal
to the orbit plane:

- ``apse`` P, ``inplane`` Q, ``normal`` W,
- ``apse_inplane`` (P+Q)/sqrt 2, ``apse_normal`` (P+W)/sqrt 2,
  ``inplane_normal`` (Q+W)/sqrt 2, ``diagonal`` (P+Q+W)/sqrt 3.
"""

import dataclasses
import math

import numpy as np

from vtxo_validate.errors import InputError
from vtxo_validate.orbital.kepler import anomaly_constants, kepler_tangent
from vtxo_validate.orbital.linear import propagate_linear

AXIS_NAMES = ["apse", "inplane", "normal", "apse_inplane", "apse_normal", "inplane_normal", "diagonal"]
_AXIS_WEIGHTS = {"apse": (1, 0, 0), "inplane": (0, 1, 0), "normal": (0, 0, 1),
                 "apse_inplane": (1, 1, 0), "apse_normal": (1, 0, 1), "inplane_normal": (0, 1, 1),
                 "diagonal": (1, 1, 1)}
KM_S_TO_MM_S = 1e6
KM_S2_TO_M_S2 = 1e3


@dataclasses.dataclass
class Setup:
    """What an analysis needs, from an analysis family's case."""

    case_id: str
    leader0: np.ndarray       # (6,) km, km/s
    mu: float
    period_s: float
    orbits: float
    kp: np.ndarray            # (3, 3) s^-2
    kd: np.ndarray            # (3, 3) s^-1
    focal_m: float
    window_h: float
    sample_step_s: float
    apogee: int
    search_h: float

    @classmethod
    def from_case(cls, c, **override):
        a = dict(c.analysis)
        a.update({k: v for k, v in override.items() if v is not None})
        return cls(case_id=c.case_id, leader0=np.array(c.leader_state0_km_kms), mu=c.mu_km3_s2,
                   period_s=c.period_s, orbits=c.orbits, kp=np.reshape(c.kp_s2, (3, 3)),
                   kd=np.reshape(c.kd_s, (3, 3)), focal_m=a["focal_m"], window_h=a["window_h"],
                   sample_step_s=a["sample_step_s"], apogee=int(a["apogee"]), search_h=a["search_h"])

    def grid(self):
        T = self.orbits * self.period_s
        t = np.arange(0.0, T, self.sample_step_s)
        return np.append(t, T) if T - t[-1] > 1e-9 * T else t

    def apogee_time(self, k=None):
        """Time of the k-th apogee passage after t = 0 (k = 1, 2, ...)."""
        k = self.apogee if k is None else k
        ac = anomaly_constants(self.leader0, self.mu, "apogee_time")
        M0 = np.arctan2(ac.esinE0, ac.ecosE0) - ac.esinE0  # Kepler's equation at t = 0
        return float(((np.pi - M0) % (2.0 * np.pi)) / ac.n) + (k - 1) * self.period_s

    def check_window(self, t_lo, t_hi):
        if t_lo < 0.0 or t_hi > self.orbits * self.period_s:
            raise InputError(f"the window [{t_lo:.0f} s, {t_hi:.0f} s] around apogee {self.apogee} falls "
                             f"outside the run (0 to {self.orbits * self.period_s:.0f} s); shorten the "
                             "window or the search, or pick a later apogee or more orbits")


def perifocal_axes(leader0, mu):
    """P, Q, W unit vectors (rows) of the leader's orbit."""
    r, v = np.asarray(leader0[:3]), np.asarray(leader0[3:])
    h = np.cross(r, v)
    W = h / np.linalg.norm(h)
    e = np.cross(v, h) / mu - r / np.linalg.norm(r)
    if np.linalg.norm(e) < 1e-10:  # circular: no apse line, take the initial radius
        e = r
    P = e / np.linalg.norm(e)
    return np.array([P, np.cross(W, P), W])


def named_axes(leader0, mu):
    """{name: unit vector in ECI} for AXIS_NAMES."""
    pqw = perifocal_axes(leader0, mu)
    out = {}
    for name in AXIS_NAMES:
        w = np.array(_AXIS_WEIGHTS[name], dtype=float)
        out[name] = w @ pqw / np.linalg.norm(w)
    return out


def radec_axis(ra_deg, dec_deg):
    """Unit vectors (..., 3) towards right ascension / declination (ECI)."""
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    return np.stack([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)], axis=-1)


def axis_radec(axis):
    """(RA, Dec) in degrees of unit vectors (..., 3): the inverse of :func:`radec_axis`."""
    a = np.asarray(axis)
    return (np.degrees(np.arctan2(a[..., 1], a[..., 0])) % 360.0,
            np.degrees(np.arcsin(np.clip(a[..., 2], -1.0, 1.0))))


def r_ref_km(axis, focal_m):
    """R_ref = -focal * axis (detector behind the lens), km."""
    return -np.asarray(axis) * focal_m / 1000.0


def controlled_response(setup, t):
    """(U (T, 3, 3) km/s^2 per km, D (T, 6, 3) km, km/s per km) of R_ref:
    u(t) = U(t) @ R_ref and [delta, delta_dot](t) = D(t) @ R_ref.

    Three controlled linear runs in one batch (R_ref = unit x, y, z km),
    L-stable Radau IIA (see vtxo_validate.linear), from delta(0) = 0.
    """
    t = np.asarray(t, dtype=float)
    l0 = np.repeat(setup.leader0[None], 3, axis=0)
    kp = np.repeat(setup.kp[None], 3, axis=0)
    kd = np.repeat(setup.kd[None], 3, axis=0)
    d = propagate_linear(l0, np.eye(3), np.zeros((3, 6)), np.repeat(t[None], 3, axis=0), setup.mu,
                         kp=kp, kd=kd, method="radau")
    u = -(np.einsum("ij,ctj->cti", setup.kd, d[..., 3:]) + np.einsum("ij,ctj->cti", setup.kp, d[..., :3]))
    return np.moveaxis(u, 0, -1), np.moveaxis(d, 0, -1)  # columns last


def acceleration_matrix(setup, t):
    """U (T, 3, 3), km/s^2 per km of R_ref: u(t) = U(t) @ R_ref (see :func:`controlled_response`)."""
    return controlled_response(setup, t)[0]


def accel_norm(U, R):
    """|u| (..., T) for R_ref (..., 3) km."""
    return np.linalg.norm(np.einsum("tij,...j->...ti", U, R), axis=-1)


def cumulative(t, f):
    """Cumulative trapezoid of f (..., T) on t (T,), starting at 0."""
    inc = 0.5 * (f[..., 1:] + f[..., :-1]) * np.diff(t)
    return np.concatenate([np.zeros(f.shape[:-1] + (1,)), np.cumsum(inc, axis=-1)], axis=-1)


def window_dv(t, C, lo, hi):
    """Integral over [lo, hi] from the cumulative C (..., T), by linear
    interpolation of C; lo and hi scalars or (K,) arrays, giving (...) or (..., K)."""
    def at(x):
        k = np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2)
        w = (x - t[k]) / (t[k + 1] - t[k])
        return C[..., k] * (1.0 - w) + C[..., k + 1] * w
    return at(hi) - at(lo)


def sky_grid_size(step_deg):
    """How many directions :func:`sky_grid` gives, counted without building it
    (np.arange's length, ceil((stop - start) / step), on both axes)."""
    return math.ceil((360.0 - 1e-9) / step_deg) * math.ceil((180.0 + 1e-9) / step_deg)


def sky_grid(step_deg):
    """RA in [0, 360) and Dec in [-90, 90] at step_deg: 72 x 37 = 2,664 at 5 deg."""
    ra = np.arange(0.0, 360.0 - 1e-9, step_deg)
    dec = np.arange(-90.0, 90.0 + 1e-9, step_deg)
    RA, DEC = np.meshgrid(ra, dec, indexing="xy")
    return RA.ravel(), DEC.ravel()


def pointing(setup, step_deg=5.0):
    """Delta-V over the apogee-centred window for every direction of the sky
    grid, and the best window centre within +-search_h of apogee.

    Returns a dict of arrays: ra_deg, dec_deg, dv_mm_s, dv_per_hour_mm_s,
    best_center_offset_s, best_dv_per_hour_mm_s.
    """
    H = setup.window_h * 3600.0
    ta = setup.apogee_time()
    S = setup.search_h * 3600.0
    setup.check_window(ta - S - H / 2, ta + S + H / 2)
    t_all = setup.grid()
    U = acceleration_matrix(setup, t_all)
    keep = (t_all >= ta - S - H / 2 - setup.sample_step_s) & (t_all <= ta + S + H / 2 + setup.sample_step_s)
    t, U = t_all[keep], U[keep]
    ra, dec = sky_grid(step_deg)
    R = r_ref_km(radec_axis(ra, dec), setup.focal_m)
    out = {"ra_deg": ra, "dec_deg": dec}
    dv = np.empty(len(ra))
    best_off = np.empty(len(ra))
    best = np.empty(len(ra))
    offsets = np.arange(-S, S + 1e-9, setup.sample_step_s)
    for i0 in range(0, len(ra), 256):  # 256 directions at a time: memory stays small
        C = cumulative(t, accel_norm(U, R[i0:i0 + 256]))
        dv[i0:i0 + 256] = window_dv(t, C, ta - H / 2, ta + H / 2)
        cand = window_dv(t, C, ta + offsets - H / 2, ta + offsets + H / 2)  # (dirs, centres)
        k = np.argmin(cand, axis=1)
        best_off[i0:i0 + 256] = offsets[k]
        best[i0:i0 + 256] = cand[np.arange(len(k)), k]
    h = setup.window_h
    out.update(dv_mm_s=dv * KM_S_TO_MM_S, dv_per_hour_mm_s=dv * KM_S_TO_MM_S / h,
               best_center_offset_s=best_off, best_dv_per_hour_mm_s=best * KM_S_TO_MM_S / h)
    return out


def windows(setup, windows_h, axes=None):
    """Delta-V per hour for apogee-centred windows: {axis: array over windows_h}."""
    axes = named_axes(setup.leader0, setup.mu) if axes is None else axes
    ta = setup.apogee_time()
    wmax = max(windows_h) * 3600.0
    setup.check_window(ta - wmax / 2, ta + wmax / 2)
    t = setup.grid()
    U = acceleration_matrix(setup, t)
    R = np.array([r_ref_km(a, setup.focal_m) for a in axes.values()])
    C = cumulative(t, accel_norm(U, R))
    w = np.asarray(windows_h, dtype=float) * 3600.0
    dv = window_dv(t, C, ta - w / 2, ta + w / 2)  # (axes, windows)
    return {name: dv[k] * KM_S_TO_MM_S / np.asarray(windows_h) for k, name in enumerate(axes)}


_J6 = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.eye(3), np.zeros((3, 3))]])


def stm(leader0, mu, t):
    """Phi(t, 0) (T, 6, 6) of the free relative motion (the linear model with
    no gains), column by column from the exact Kepler tangent."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    l0 = np.repeat(np.asarray(leader0)[None], 6, axis=0)
    _, cols = kepler_tangent(l0, np.eye(6), np.repeat(t[None], 6, axis=0), mu)
    return np.moveaxis(cols, 0, -1)  # (T, 6 rows, 6 columns)


def stm_inverse(Phi):
    """Phi^-1 = -J Phi^T J: the two-body flow is symplectic (exact, no solve)."""
    return -_J6 @ np.swapaxes(Phi, -1, -2) @ _J6


def reconfiguration(setup, x1, t1, t2, target, n_burn_times=240, min_transfer_s=600.0):
    """Cheapest two-impulse return to the formation between windows.

    The follower leaves the window at t1 with relative state x1 = [rho,
    rho_dot] (km, km/s) and coasts (no control); at t_b it burns dv1, coasts
    to the next window's start t2 and burns dv2 to arrive in the state
    ``target`` (rho = R_ref, zero relative velocity). For each t_b on a grid
    over [t1, t2 - min_transfer_s] the two burns come from the linear
    model's state transition matrix Phi(t2, t_b) = Phi(t2, 0) Phi(t_b, 0)^-1;
    the cheapest |dv1| + |dv2| wins. Returns a dict (km, km/s, s).

    The grid: on the paper's GTO, 240 burn times over the 9.6 h between
    windows are 2.4 min apart, under the ~11 min the leader takes to turn a
    radian at perigee. min_transfer_s keeps the transfer away from zero
    length, where the position block of Phi(t2, t_b) that the burn solves
    with goes singular.
    """
    tb = np.linspace(t1, t2 - min_transfer_s, n_burn_times)
    P = stm(setup.leader0, setup.mu, np.concatenate([[t1], tb, [t2]]))
    Phi_b = P[1:-1]
    xb = np.einsum("bij,jk,k->bi", Phi_b, stm_inverse(P[0]), x1)  # coast t1 -> tb
    M = np.einsum("ij,bjk->bik", P[-1], stm_inverse(Phi_b))       # Phi(t2, tb)
    miss = target[:3] - np.einsum("bij,bj->bi", M[:, :3, :], xb)
    dv1 = np.linalg.solve(M[:, :3, 3:], miss[..., None])[..., 0]
    xb_plus = xb.copy()
    xb_plus[:, 3:] += dv1
    x2 = np.einsum("bij,bj->bi", M, xb_plus)
    dv2 = target[3:] - x2[:, 3:]
    cost = np.linalg.norm(dv1, axis=1) + np.linalg.norm(dv2, axis=1)
    k = int(np.argmin(cost))
    return {"burn_time_s": float(tb[k]), "dv1_km_s": dv1[k], "dv2_km_s": dv2[k],
            "cost_km_s": float(cost[k]), "transfer_s": float(t2 - tb[k]), "coast_s": float(tb[k] - t1)}


def truth_window_dv(setup, R, lo, hi, settle_s=120.0):
    """Delta-V (km/s) over [lo, hi] with the same PD law closed on the
    nonlinear truth, for R_ref rows R (M, 3) km.

    The truth starts settle_s before the window in the nominal formation
    (rho = R_ref, zero relative velocity, leader on its exact Kepler orbit);
    the loop's start-up transient (time constant 2 s at Kp = Kd = I) has died
    out by lo. u = -Kd rho_dot - Kp (rho - R_ref) at truth's dense samples
    every sample_step_s, integrated by the trapezoid rule.
    """
    import truth
    R = np.atleast_2d(R)
    M = len(R)
    t0 = lo - settle_s
    L0 = np.repeat(truth.kepler_propagate(setup.leader0[None], np.array([t0]), setup.mu)[0], M, axis=0)
    F0 = L0 + np.concatenate([R, np.zeros((M, 3))], axis=1)
    ts = np.arange(lo, hi, setup.sample_step_s)
    ts = np.append(ts, hi) if hi - ts[-1] > 1e-9 else ts
    grid = np.concatenate([[0.0], ts - t0])
    kp = np.repeat(setup.kp[None], M, axis=0)
    kd = np.repeat(setup.kd[None], M, axis=0)
    _, rho, _ = truth.propagate(L0, F0, np.repeat(grid[None], M, axis=0), setup.mu, control=(kp, kd, R))
    rho = rho[:, 1:]
    u = -(np.einsum("mij,mtj->mti", kd, rho[..., 3:]) + np.einsum("mij,mtj->mti", kp, rho[..., :3] - R[:, None]))
    a = np.linalg.norm(u, axis=-1)
    return np.sum(0.5 * (a[:, 1:] + a[:, :-1]) * np.diff(ts), axis=1)


def _window_grid(setup, lo, hi):
    """The sample grid up to the last window's end, with every window edge on it."""
    t = setup.grid()
    return np.union1d(t[t <= np.max(hi) + setup.sample_step_s], np.concatenate([np.atleast_1d(lo),
                                                                                   np.atleast_1d(hi)]))


def linear_window_dv(setup, R, lo, hi):
    """Delta-V (km/s) over [lo, hi] of the controlled linear model, R (M, 3) km;
    lo, hi scalars or (K,) arrays of windows, giving (M,) or (M, K)."""
    t = _window_grid(setup, lo, hi)
    C = cumulative(t, accel_norm(acceleration_matrix(setup, t), np.atleast_2d(R)))
    return window_dv(t, C, lo, hi)


def truth_coast(setup, x_start, t_start, t_burn, dv1, t_end):
    """Apply a two-impulse plan on the truth (free drift, no control): start
    at t_start with relative state x_start, burn dv1 at t_burn, arrive at
    t_end. Returns the truth's relative state at t_end (6,)."""
    import truth
    L0 = truth.kepler_propagate(setup.leader0[None], np.array([t_start]), setup.mu)[0]
    F0 = L0 + x_start[None]
    if t_burn > t_start:
        L1, r1, _ = truth.propagate(L0, F0, np.array([[0.0, t_burn - t_start]]), setup.mu)
        L1, x_b = L1[:, -1], r1[0, -1].copy()
    else:  # burn at once
        L1, x_b = L0, x_start.copy()
    x_b[3:] += dv1
    _, r2, _ = truth.propagate(L1, L1 + x_b[None], np.array([[0.0, t_end - t_burn]]), setup.mu)
    return r2[0, -1]


def resolve_axis(setup, spec):
    """(label, unit vector) for a named axis or "RA,DEC" in degrees (ECI)."""
    named = named_axes(setup.leader0, setup.mu)
    if spec in named:
        return spec, named[spec]
    try:
        ra, dec = (float(x) for x in spec.split(","))
    except ValueError:
        raise InputError(f"axis {spec!r}: give a named axis ({', '.join(AXIS_NAMES)}) or RA,DEC "
                         "in degrees, e.g. 83.63,22.01") from None
    if not (np.isfinite(ra) and np.isfinite(dec) and -90.0 <= dec <= 90.0):
        raise InputError(f"axis {spec!r}: declination must be within [-90, 90] degrees")
    return f"ra{ra:g}_dec{dec:g}".replace("-", "m"), radec_axis(ra, dec)


def lifetime(setup, budget_m_s, axis="normal"):
    """Observation hours a Delta-V budget buys, with and without the
    reconfiguration between windows; one window per orbit at apogee.
    ``axis``: a named axis or "RA,DEC" (see :func:`resolve_axis`)."""
    axis, ax = resolve_axis(setup, axis)
    R = r_ref_km(ax, setup.focal_m)
    H = setup.window_h * 3600.0
    ta = setup.apogee_time()
    t1, t2 = ta + H / 2, ta + setup.period_s - H / 2
    setup.check_window(ta - H / 2, t2)
    # One controlled run gives the keeping Delta-V, the Delta-V of holding the
    # formation between the windows too (for comparison), and the state at t1.
    lo, hi = np.array([ta - H / 2, t1]), np.array([t1, t2])
    t = _window_grid(setup, lo, hi)
    U, D = controlled_response(setup, t)
    keep, hold = window_dv(t, cumulative(t, accel_norm(U, R)), lo, hi)
    d1 = D[np.searchsorted(t, t1)] @ R
    x1 = np.concatenate([R + d1[:3], d1[3:]])
    target = np.concatenate([R, np.zeros(3)])
    rec = reconfiguration(setup, x1, t1, t2, target)
    x_truth = truth_coast(setup, x1, t1, rec["burn_time_s"], rec["dv1_km_s"], t2)
    x_lin_arrival = target.copy()
    x_lin_arrival[3:] -= rec["dv2_km_s"]  # the linear plan's arrival, before dv2
    miss_m = float(np.linalg.norm(x_truth[:3] - target[:3]) * 1000.0)
    resid_mm_s = float(np.linalg.norm(x_truth[3:] - x_lin_arrival[3:]) * KM_S_TO_MM_S)
    budget_mm_s = budget_m_s * 1000.0
    keep_mm, rec_mm = float(keep) * KM_S_TO_MM_S, rec["cost_km_s"] * KM_S_TO_MM_S
    return {
        "case_id": setup.case_id, "axis": axis, "axis_eci": ax.tolist(), "focal_m": setup.focal_m,
        "window_h": setup.window_h, "budget_m_s": budget_m_s,
        "keeping_dv_per_window_mm_s": keep_mm,
        "keeping_dv_per_hour_mm_s": keep_mm / setup.window_h,
        "reconfiguration_dv_per_orbit_mm_s": rec_mm,
        "holding_between_windows_dv_mm_s": float(hold) * KM_S_TO_MM_S,
        "reconfiguration": {
            "coast_after_window_s": rec["coast_s"], "burn1_time_s": rec["burn_time_s"],
            "transfer_s": rec["transfer_s"], "burn2_time_s": t2,
            "dv1_mm_s": float(np.linalg.norm(rec["dv1_km_s"]) * KM_S_TO_MM_S),
            "dv2_mm_s": float(np.linalg.norm(rec["dv2_km_s"]) * KM_S_TO_MM_S),
            "truth_arrival_miss_m": miss_m,
            "truth_arrival_velocity_error_mm_s": resid_mm_s,
        },
        "hours_without_reconfiguration": budget_mm_s / (keep_mm / setup.window_h),
        "hours_with_reconfiguration": budget_mm_s / (keep_mm + rec_mm) * setup.window_h,
        "paper": {"assumed_dv_per_hour_mm_s": 100.0, "hours": budget_mm_s / 100.0},
    }


#: Settling time before the window of a closed-loop truth: the loop starts in
#: the nominal formation and its transient (time constant 2 s at Kp = Kd = I)
#: has died out, to 1e-26 of itself, long before the window opens.
SETTLE_S = 120.0
_POINT_MASS = {"gravity_degree": 0, "gravity_order": 0, "sun": False, "moon": False, "srp": False, "drag": False}


def environment_steps(forces):
    """[(label, forces)]: the point-mass Earth, then each force of ``forces``
    (a satkit case's) switched on in turn, as the env-gto family does
    (point mass, + J2, + the full field, + Sun and Moon, + SRP, + drag);
    a force the family leaves off is skipped."""
    f = dict(forces)
    steps = [("point mass", dict(f, **_POINT_MASS))]
    deg, order = int(f["gravity_degree"]), int(f["gravity_order"])
    if deg >= 2:
        steps.append(("+ J2", dict(steps[-1][1], gravity_degree=2, gravity_order=0)))
    if deg > 2 or order > 0:
        steps.append((f"{deg}x{order} {f['gravity_model']}", dict(steps[-1][1], gravity_degree=deg,
                                                                  gravity_order=order)))
    for key, label in (("sun", "+ Sun"), ("moon", "+ Moon"), ("srp", "+ SRP"), ("drag", "+ drag")):
        if f[key]:
            if key == "moon" and f["sun"]:
                steps[-1] = ("+ Sun and Moon", dict(steps[-1][1], moon=True))
                continue
            steps.append((label, dict(steps[-1][1], **{key: True})))
    return steps


def sunlit_fraction(epoch_utc, t_s, states_km):
    """Mean of satkit's shadow function (1 lit, 0 umbra; Montenbruck and
    Gill 3.4.2) over the GCRF positions ``states_km`` (T, >= 3) at t_s."""
    from truth import satkit_backend
    sk = satkit_backend._setup()
    t0 = sk.time.from_string(epoch_utc)
    return float(np.mean([sk.sun.shadowfunc(np.asarray(sk.sun.pos_gcrf(t0 + sk.duration(seconds=float(t)))),
                                            np.asarray(x[:3]) * 1e3) for t, x in zip(t_s, states_km)]))


def environment_window_dv(setup, epoch_utc, forces, leader_props, follower_props, R, lo, hi,
                          control_step_s=None, settle_s=SETTLE_S):
    """The PD loop closed on the satkit truth with ``forces``, over [lo, hi]
    for R_ref rows R (M, 3) km: the leader flies free from the case's state
    at ``epoch_utc`` (GCRF, t = 0); the follower joins it in the nominal
    formation settle_s before lo. Returns a dict: dv_km_s (M,) (the held
    thrust's exact integral over the window), mean_u_km_s2 (M, 3) and the
    leader's sunlit fraction over the window."""
    from truth import satkit_backend
    step = satkit_backend.CONTROL_STEP_S if control_step_s is None else control_step_s
    k_w = max(1, math.ceil((hi - lo) / step - 1e-9))
    arc = (hi - lo) / k_w  # equal arcs, lo and hi on their edges
    start = lo - math.ceil(settle_s / arc - 1e-9) * arc
    R = np.atleast_2d(R)
    t, lead, rho, u = satkit_backend.fly_pd(setup.leader0, epoch_utc, start, hi, forces, leader_props,
                                            follower_props, R, setup.kp, setup.kd, control_step_s=arc)
    w = np.arange(len(t) - 1) >= len(t) - 1 - k_w  # the window's arcs
    dts = np.diff(t)
    dv = np.sum(np.linalg.norm(u[:, w], axis=-1) * dts[w], axis=1)
    mean_u = np.sum(u[:, w] * dts[w, None], axis=1) / (hi - lo)
    every = max(1, int(round(60.0 / arc)))  # the shadow sampled each minute
    lit = sunlit_fraction(epoch_utc, t[-k_w - 1::every], lead[-k_w - 1::every])
    return {"dv_km_s": dv, "mean_u_km_s2": mean_u, "arc_s": arc, "sunlit_fraction": lit,
            "t_s": t[-k_w - 1:], "u_km_s2": u[:, w]}

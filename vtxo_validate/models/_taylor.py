"""``calhoun-shah-j2``'s equations integrated by heyoka's adaptive Taylor
method in SIMD batches (Biscani and Izzo, MNRAS 497(2), 2020), in place of
the Python-stepped Dormand-Prince of :mod:`vtxo_validate.models.ode45`.

The state is the model's own, [r_L, v_L, w, w'] (km, km/s):

    r_L'' = -mu r_L / |r_L|^3 + a_J2(r_L)
    w''   = Gamma_GG(r_L) w + G_J2(r_L) w

with a_J2 and G_J2 w about the case's unit pole k written out here from
:mod:`vtxo_validate.orbital.j2`'s formulas (Vallado eq. 8-31 and its
derivative), as heyoka expressions; the parameters of a lane are mu, the
J2 switch's coefficient -(3/2) J2 Re^2 (0 for ``j2 = false``) and k.

Independence from the truth: the truth (``truth/taylor.py``) integrates
other equations (the nonlinear Encke pair of two spacecraft, its own J2
terms) with the same library; no code is shared, and the oracles of the two
differ (exact Kepler for the truth; for this model its closed form at
``j2 = false``, ``calhoun-shah``, and scipy's DOP853 on its equations,
tests/test_model_j2.py). What the two share is heyoka's Taylor stepper.

Each lane integrates to its own last sample plus 1 s and no lane reads
another's, so a case's numbers do not depend on its batch (tested). heyoka
compiles the system once per process and keeps the machine code on disk
(``~/.cache/heyoka``), so a machine pays the compile once.
"""

import numpy as np

from vtxo_validate.constants import J2_EARTH, R_EARTH_J2_km

_CACHE = {}


def _heyoka():
    from vtxo_validate.orbital import jit
    hy = jit.heyoka()
    if hy is None:
        raise ModuleNotFoundError('calhoun-shah-j2: integrator = "taylor" needs heyoka (Linux wheels); '
                                  'use integrator = "ode45"')
    return hy


def _integrator(lanes, tol):
    key = (lanes, float(tol))
    if key in _CACHE:
        return _CACHE[key]
    hy = _heyoka()
    x, y, z, vx, vy, vz, wx, wy, wz, ux, uy, uz = hy.make_vars(
        "x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "ux", "uy", "uz")
    mu, C1 = hy.par[0], hy.par[1]           # C1 = -(3/2) J2 Re^2 (times mu below), 0 without J2
    kx, ky, kz = hy.par[2], hy.par[3], hy.par[4]
    r = (x, y, z)
    w = (wx, wy, wz)
    k = (kx, ky, kz)
    s = x * x + y * y + z * z
    u = x * kx + y * ky + z * kz
    rw = x * wx + y * wy + z * wz
    kw = kx * wx + ky * wy + kz * wz
    s12 = hy.sqrt(s)
    s32 = s * s12
    s52 = s32 * s
    s72 = s52 * s
    s92 = s72 * s
    C = C1 * mu
    # Point mass and J2 on the leader (orbital/j2.j2_accel's formula).
    a_pm = [-mu * ri / s32 for ri in r]
    a_j2 = [C / s52 * ((1.0 - 5.0 * u * u / s) * ri + 2.0 * u * ki) for ri, ki in zip(r, k)]
    # Gamma_GG w (eq. 2) and G_J2 w (orbital/j2.j2_gradient_times's terms).
    g_pm = [-mu / s32 * (wi - 3.0 * rw / s * ri) for wi, ri in zip(w, r)]
    a = 1.0 / s52 - 5.0 * u * u / s72
    b = (35.0 * u * u / s92 - 5.0 / s72) * rw - 10.0 * u / s72 * kw
    c = 2.0 / s52 * kw - 10.0 * u / s72 * rw
    g_j2 = [C * (a * wi + b * ri + c * ki) for wi, ri, ki in zip(w, r, k)]
    sys_ = [(x, vx), (y, vy), (z, vz),
            (vx, a_pm[0] + a_j2[0]), (vy, a_pm[1] + a_j2[1]), (vz, a_pm[2] + a_j2[2]),
            (wx, ux), (wy, uy), (wz, uz),
            (ux, g_pm[0] + g_j2[0]), (uy, g_pm[1] + g_j2[1]), (uz, g_pm[2] + g_j2[2])]
    ta = hy.taylor_adaptive_batch(sys_, np.zeros((12, lanes)), pars=np.zeros((5, lanes)), tol=tol)
    _CACHE[key] = ta
    return ta


def propagate(leader0, sep0, relv0, t, n, mu, poles, j2, tol):
    """w(t) (N, T, 3) of the model's equations for N cases on grids t (N, T)
    (case i uses its first n[i] samples, the rest NaN)."""
    hy = _heyoka()
    N, T = t.shape
    y0 = np.concatenate([leader0, sep0, relv0], axis=1).T            # (12, N)
    c1 = np.full(N, -1.5 * J2_EARTH * R_EARTH_J2_km ** 2 if j2 else 0.0)
    pars = np.vstack([mu, c1, np.asarray(poles, dtype=float).T])       # (5, N)
    t_end = t[np.arange(N), n - 1]
    B = hy.recommended_simd_size()
    ta = _integrator(B, tol)
    out = np.full((N, T, 3), np.nan)
    order = np.argsort(t_end, kind="stable")                           # lanes of similar length together
    grids = [np.unique(t[i, :n[i]], return_inverse=True) for i in range(N)]
    for c0 in range(0, N, B):
        idx = order[c0:c0 + B]
        lanes = np.concatenate([idx, np.full(B - len(idx), idx[-1])])
        rows = max(len(grids[i][0]) for i in lanes) + 1
        grid = np.empty((rows, B))
        for j, i in enumerate(lanes):
            g = grids[i][0]
            grid[:len(g), j] = g
            # Past its last sample each lane runs to its own end + 1 s, whatever the others need.
            grid[len(g):, j] = t_end[i] + np.arange(1, rows - len(g) + 1) / (rows - len(g))
        ta.set_time(np.zeros(B))
        ta.state[:] = y0[:, lanes]
        ta.pars[:] = pars[:, lanes]
        _, res = ta.propagate_grid(grid)
        for j, res_j in enumerate(ta.propagate_res):
            if res_j[0] != hy.taylor_outcome.time_limit and j < len(idx):
                raise FloatingPointError(f"calhoun-shah-j2: the Taylor integrator stopped ({res_j[0]}) at "
                                         f"t = {ta.time[j]:.3f} s; does the orbit pass through the Earth?")
        for j, i in enumerate(idx):
            out[i, :n[i]] = res[grids[i][1], 6:9, j]
    return out

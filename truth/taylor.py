"""The truth's fast integrator: the same Encke-form pair equations as
:mod:`truth.propagate`, integrated by heyoka's adaptive Taylor method in SIMD
batch mode (Biscani and Izzo, MNRAS 497(2), 2020; PyPI ``heyoka``).

heyoka compiles the equations with LLVM once per process (and caches the
machine code on disk, ``~/.cache/heyoka`` or ``HEYOKA_CACHE_DIR``), then steps
4 cases at once per SIMD register. Each lane keeps its own step size and its
own grid, and a lane's computation never reads another lane's, so a case's
numbers do not depend on which cases share its batch. To make that hold at
the end of the run too, every lane integrates to its own final instant plus
1 s (a grid point the case alone fixes), whatever the other lanes need.

The equations (Battin, sec. 8.3, eqs. 8.60-8.61), with the options of
:func:`truth.propagate.propagate`: the Earth's J2 on both spacecraft
(EGM2008, about the inertial z axis) and the follower's PD thrust
``u = -Kd rho_dot - Kp (rho - R_ref)``. Tolerance 1e-15 (relative to the
state's size): over four orbits rho stays within 0.02 mm of exact Kepler
(tests/test_truth.py measures it on every registry case).
"""

import numpy as np

from .constants import J2_EARTH_EGM2008, R_EARTH_EGM2008_km
from .propagate import encke_terms, j2_terms

#: heyoka's tolerance: with it rho is within 0.02 mm of exact Kepler over four
#: GTO orbits (tests/test_truth.py); 1e-14 lets it drift to ~0.1 mm.
TOL = 1e-15
#: Each lane integrates to its last sample plus this, so its final step never
#: depends on the other lanes' grids (see the module docstring).
_END_PAD_S = 1.0

_INTEGRATORS = {}


def _import_heyoka():
    """Import heyoka without its optional sympy bridge, which this module
    never uses and which costs 0.27 s of start-up where sympy is installed.
    The block is lifted at once: a later ``import sympy`` works as usual."""
    import sys
    if "heyoka" in sys.modules or "sympy" in sys.modules:
        import heyoka
        _disk_cache(heyoka)
        return heyoka
    sys.modules["sympy"] = None  # makes `import sympy` fail inside heyoka's import
    try:
        import heyoka
    finally:
        if sys.modules.get("sympy", 0) is None:
            del sys.modules["sympy"]
    _disk_cache(heyoka)
    return heyoka


def _disk_cache(hy):
    """``VTXO_HEYOKA_DISKCACHE=0`` (set by a caller that found heyoka's
    on-disk cache unusable, and inherited by its worker processes) turns the
    cache off, so heyoka never logs a warning for it on stdout at each
    compile; a usable cache is left as it is."""
    import os
    if os.environ.get("VTXO_HEYOKA_DISKCACHE") == "0":
        hy.llvm_state.set_diskcache_enabled(False)


def available():
    try:
        _import_heyoka()
    except ImportError:
        return False
    return True


def _integrator(control, j2, batch):
    """A compiled batch integrator of the pair system, cached per process.

    Parameters (per lane): mu, J2 R_e^2 (if j2), Kp (9, row-major), Kd (9)
    and R_ref (3) (if control).
    """
    key = (control, j2, batch)
    if key in _INTEGRATORS:
        return _INTEGRATORS[key]
    hy = _import_heyoka()
    x, y, z, vx, vy, vz, px, py, pz, qx, qy, qz = hy.make_vars(
        "x", "y", "z", "vx", "vy", "vz", "px", "py", "pz", "qx", "qy", "qz")
    mu = hy.par[0]
    a_l, a_r = encke_terms(x, y, z, px, py, pz, mu, hy.sqrt)
    n_par = 1
    if j2:
        j2re2 = hy.par[1]
        n_par = 2

        jl = j2_terms(x, y, z, mu, j2re2, hy.sqrt)
        jf = j2_terms(x + px, y + py, z + pz, mu, j2re2, hy.sqrt)
        a_l = [a + b for a, b in zip(a_l, jl)]
        # A plain difference, as in truth.propagate.encke_rhs (its docstring
        # bounds the round-off: 1e-11 of the differential J2 at 100 m).
        a_r = [a + (b - c) for a, b, c in zip(a_r, jf, jl)]
    if control:
        kp = [hy.par[n_par + i] for i in range(9)]
        kd = [hy.par[n_par + 9 + i] for i in range(9)]
        rr = [hy.par[n_par + 18 + i] for i in range(3)]
        n_par += 21
        e = [px - rr[0], py - rr[1], pz - rr[2]]
        v = [qx, qy, qz]
        a_r = [a_r[i] - ((kd[3 * i] * v[0] + kd[3 * i + 1] * v[1] + kd[3 * i + 2] * v[2])
                         + (kp[3 * i] * e[0] + kp[3 * i + 1] * e[1] + kp[3 * i + 2] * e[2]))
               for i in range(3)]
    sys_ = [(x, vx), (y, vy), (z, vz), (vx, a_l[0]), (vy, a_l[1]), (vz, a_l[2]),
            (px, qx), (py, qy), (pz, qz), (qx, a_r[0]), (qy, a_r[1]), (qz, a_r[2])]
    ta = hy.taylor_adaptive_batch(sys_, np.zeros((12, batch)), pars=np.zeros((n_par, batch)), tol=TOL)
    _INTEGRATORS[key] = ta
    return ta


def propagate(leader0, follower0, t_eval, mu, n_eval=None, control=None, j2=None):
    """Same contract as :func:`truth.propagate.propagate` (its docstring),
    integrated by heyoka. ``stats`` holds ``steps`` per case."""
    hy = _import_heyoka()
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    follower0 = np.atleast_2d(np.asarray(follower0, dtype=float))
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    N, T = t_eval.shape
    n_eval = np.full(N, T, dtype=int) if n_eval is None else np.asarray(n_eval, dtype=int)
    mu_all = np.broadcast_to(np.asarray(mu, dtype=float), (N,))
    j2_on = None if j2 is None else np.broadcast_to(np.asarray(j2, dtype=bool), (N,))
    use_j2 = j2_on is not None and bool(np.any(j2_on))
    if use_j2 and not np.all(j2_on):
        raise ValueError("truth.taylor.propagate: J2 on some cases only; propagate the groups apart")
    pars = [mu_all]
    if use_j2:
        pars.append(np.full(N, J2_EARTH_EGM2008 * R_EARTH_EGM2008_km ** 2))
    if control is not None:
        kp, kd, r_ref = (np.broadcast_to(np.asarray(a, dtype=float), s) for a, s in
                         zip(control, ((N, 3, 3), (N, 3, 3), (N, 3))))
        pars += list(kp.reshape(N, 9).T) + list(kd.reshape(N, 9).T) + list(r_ref.T)
    pars = np.array(pars)  # (n_par, N)
    y0 = np.concatenate([leader0, follower0 - leader0], axis=1).T  # (12, N)
    t_end = t_eval[np.arange(N), n_eval - 1]

    B = hy.recommended_simd_size()
    ta = _integrator(control is not None, use_j2, B)
    out = np.full((N, T, 12), np.nan)
    steps = np.zeros(N, dtype=int)
    # Lanes of similar length share a register: no lane waits long for another.
    order = np.argsort(t_end, kind="stable")
    # heyoka wants strictly increasing grids: each case's distinct times, mapped back after.
    uniq = [np.unique(t_eval[i, :n_eval[i]], return_inverse=True) for i in range(N)]
    n_u = np.array([len(u[0]) for u in uniq])
    if np.any(t_eval[np.arange(N), 0] < 0) or any(np.any(np.diff(t_eval[i, :n_eval[i]]) < 0) for i in range(N)):
        raise ValueError("truth.taylor.propagate: sample times must start at or after 0 and not decrease")
    for c0 in range(0, N, B):
        idx = order[c0:c0 + B]
        lanes = np.concatenate([idx, np.full(B - len(idx), idx[-1])])  # pad with a copy
        rows = int(n_u[lanes].max()) + 1
        grid = np.empty((rows, B))
        for j, i in enumerate(lanes):
            k = n_u[i]
            grid[:k, j] = uniq[i][0]
            # Fill points up to the lane's own end, t_end + 1 s, strictly increasing.
            grid[k:, j] = t_end[i] + _END_PAD_S * np.arange(1, rows - k + 1) / (rows - k)
        ta.set_time(np.zeros(B))
        ta.state[:] = y0[:, lanes]
        ta.pars[:] = pars[:, lanes]
        _, res = ta.propagate_grid(grid)
        for j, (outcome, *_rest, n_steps) in enumerate(ta.propagate_res):
            if outcome != hy.taylor_outcome.time_limit:
                raise RuntimeError(f"truth.taylor.propagate: case {lanes[j]} stopped with {outcome} at "
                                   f"t = {ta.time[j]:.3f} s; does the orbit pass through the Earth?")
            if j < len(idx):
                steps[lanes[j]] = n_steps
        for j, i in enumerate(idx):
            out[i, :n_eval[i]] = res[uniq[i][1], :, j]
    return out[..., 0:6], out[..., 6:12], {"steps": steps}

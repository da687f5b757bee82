"""Real-environment truth on satkit (PyPI ``satkit``, ``satkit-data``; MIT or
Apache-2.0): the Earth's gravity field to degree and order 70 (EGM2008,
EGM96, JGM3, JGM2, ITU GRACE16), Sun and Moon from JPL's DE440, cannonball
radiation pressure with a conical Earth shadow, and NRLMSISE-00 drag with
satkit's shipped space weather. Force models and data are satkit's; this
module only sets them up and samples the result.

Conventions, and where they differ from the encke truth:

- satkit propagates each spacecraft on its own steps, so rho is the
  difference of two independent solutions: its floor is measured in
  tests/test_satkit.py (tolerance tightening, exact Kepler, and a fixed-step
  integrator on shared steps), not assumed.
- States are taken to be GCRF; the harness's axes are J2000 (EME2000). The
  frame bias between them, 23 mas, rotates a 1 km separation by 0.1 mm.
- The GM is the gravity model's (3.986004415e14 m^3/s^2 for every model
  shipped, each file's ``earth_gravity_constant``), not the harness default:
  satkit takes no user GM, so a satkit case uses this GM on both sides.
- Solid tides and relativity are off (GMAT's defaults), so that a force
  switched on is exactly what the case file names.
- Works offline: satkit's search path is set to the data of the installed
  ``satkit_data`` and ``astropy_iers_data`` packages (DE440, space weather,
  Earth orientation); nothing is downloaded.
"""

import functools

import numpy as np

#: Gravity models satkit ships, by the names a case file uses.
GRAVITY_MODELS = ("EGM2008", "EGM96", "JGM3", "JGM2", "ITU_GRACE16")
#: Highest degree and order satkit evaluates (its own limit, for every model).
MAX_DEGREE = 70
#: GM of every shipped model (their files' ``earth_gravity_constant``), km^3/s^2.
GM_GRAVITY_MODEL_km3_s2 = 398600.4415
#: Integrator tolerances. Each craft is stepped on its own, so a shadow entry
#: or a density change falls in different steps for the two; at 1e-13 that
#: left rho 0.17 m off over four orbits with every force on. At 1e-15 rho
#: moves by 0.19 mm when the tolerance is tightened threefold and agrees with
#: satkit's fixed-step Gauss-Jackson 8 at 1.25 s to 4 mm (tests/test_satkit.py),
#: at twice the cost (0.12 s a four-orbit GTO pair on one thread).
REL_ERROR = 1e-15
ABS_ERROR_M = 1e-11
#: DE440's span, the ephemeris file shipped (linux_p1550p2650.440).
EPHEMERIS_YEARS = (1550, 2650)
#: Highest altitude at which satkit applies drag (where its NRLMSISE-00 stops).
DRAG_CEILING_KM = 1000.0
#: The harness's name for GM_GRAVITY_MODEL_km3_s2, as every backend module has it.
GM_km3_s2 = GM_GRAVITY_MODEL_km3_s2

#: Threads :func:`propagate` uses when not told (None: the usable CPUs). A
#: campaign's pool workers set it to 1, so that workers x threads fit the CPUs.
THREADS = None

_READY = False


def usable_cpus():
    """CPUs this process may run on."""
    import os
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def available():
    """Whether satkit and its data packages import."""
    try:
        import astropy_iers_data  # noqa: F401
        import satkit  # noqa: F401
        import satkit_data  # noqa: F401
    except ImportError:
        return False
    return True


def _setup():
    """Offline, with the installed data packages on satkit's search path."""
    global _READY
    import os

    import astropy_iers_data
    import satkit as sk
    import satkit_data
    if not _READY:
        sk.utils.set_offline(True)
        sk.utils.add_search_dir(os.path.join(os.path.dirname(satkit_data.__file__), "data"))
        sk.utils.add_search_dir(os.path.join(os.path.dirname(astropy_iers_data.__file__), "data"))
        _READY = True
    return sk


def version():
    import satkit as sk
    return f"satkit {sk.__version__}"


@functools.lru_cache(maxsize=1)
def space_weather_span():
    """(first, last) dates (YYYY-MM-DD) of the shipped space-weather table,
    observed and predicted; drag outside it has no flux to use."""
    import os

    import satkit_data
    path = os.path.join(os.path.dirname(satkit_data.__file__), "data", "SW-All.csv")
    with open(path, "rb") as fh:
        fh.readline()
        first = fh.readline().split(b",", 1)[0].decode()
        fh.seek(max(0, os.path.getsize(path) - 4096))
        last = fh.read().splitlines()[-1].split(b",", 1)[0].decode()
    return first, last


def data_files():
    """The data files a run uses, for provenance."""
    return ["linux_p1550p2650.440 (DE440)", "SW-All.csv (space weather)", "EOP-All.csv, finals2000A.all (EOP)",
            "the gravity model's coefficients"]


def propagate(leader0, follower0, t_eval, n_eval, epochs_utc, forces, leader_props, follower_props,
              rel_error=REL_ERROR, abs_error_m=ABS_ERROR_M, gauss_jackson_step_s=None, threads=None):
    """Propagate each pair on satkit. Arrays as :func:`truth.propagate.propagate`
    (km, km/s, (N, 6), (N, T) grids, (N,) sample counts); per case: an epoch
    (ISO 8601 UTC), ``forces`` (dict: gravity_model, gravity_degree,
    gravity_order, sun, moon, srp, drag) and the two spacecraft's properties
    (dicts: mass_kg, srp_area_m2, cr, drag_area_m2, cd). ``rel_error`` and
    ``abs_error_m`` set the integrator (the tests tighten them to show the
    floor); ``gauss_jackson_step_s`` switches to satkit's fixed-step
    Gauss-Jackson 8 at that step, the same steps for both craft (the tests'
    second opinion). Each spacecraft of each case is one satkit propagation;
    they run in ``threads`` threads (default :data:`THREADS`, else the usable
    CPUs), the results bit-identical to one thread. Returns (leader (N, T, 6),
    rho (N, T, 6), stats) with NaN past each case's samples."""
    sk = _setup()
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    follower0 = np.atleast_2d(np.asarray(follower0, dtype=float))
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    N, T = t_eval.shape
    out = np.full((N, T, 12), np.nan)
    fixed = {} if gauss_jackson_step_s is None else {
        "integrator": sk.integrator.gauss_jackson8, "gj_step_seconds": float(gauss_jackson_step_s)}

    def one(job):
        """One spacecraft of one case: satkit releases the GIL while it
        integrates, so the jobs run side by side in threads."""
        i, craft = job
        f = forces[i]
        ps = _settings(sk, f, rel_error, abs_error_m, **fixed)
        t0 = sk.time.from_string(epochs_utc[i])
        k = int(n_eval[i])
        s0, props = (leader0[i], leader_props[i]) if craft == 0 else (follower0[i], follower_props[i])
        r = sk.propagate(np.asarray(s0) * 1e3, t0, duration_secs=float(t_eval[i, k - 1]), propsettings=ps,
                         satproperties=_satprops(sk, f, props))
        return np.asarray(r.interp([t0 + sk.duration(seconds=float(x)) for x in t_eval[i, :k]])) / 1e3

    jobs = [(i, craft) for i in range(N) for craft in (0, 1)]
    n_threads = max(1, min(len(jobs), threads or THREADS or usable_cpus()))
    # Always in worker threads, one thread or many: this thread only waits,
    # so a signal (SIGTERM, Ctrl-C) is handled at once, not when a long
    # satkit call returns; the calls in flight are abandoned, not waited for.
    from concurrent.futures import ThreadPoolExecutor
    ex = ThreadPoolExecutor(n_threads, thread_name_prefix="satkit")
    try:
        states = list(ex.map(one, jobs))
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    for i in range(N):
        k = int(n_eval[i])
        lead, foll = states[2 * i], states[2 * i + 1]
        out[i, :k, 0:6] = lead
        out[i, :k, 6:12] = foll - lead
    return out[..., 0:6], out[..., 6:12], {}


def _settings(sk, f, rel_error, abs_error_m, **extra):
    """satkit's propagator settings for a case's forces (tides and relativity off)."""
    return sk.propsettings(
        **extra, abs_error=abs_error_m, rel_error=rel_error,
        gravity_model=getattr(sk.gravmodel, f["gravity_model"].lower()),
        gravity_degree=int(f["gravity_degree"]), gravity_order=int(f["gravity_order"]),
        use_sun_gravity=bool(f["sun"]), use_moon_gravity=bool(f["moon"]),
        use_spaceweather=bool(f["drag"]), tide_model=sk.tidemodel.none,
        use_relativistic_correction=False)


def _satprops(sk, f, props, thrusts=()):
    """satkit's spacecraft properties; a force off is a zero coefficient
    (satkit applies drag and SRP whenever the coefficient is nonzero)."""
    return sk.satproperties(
        cdaoverm=props["cd"] * props["drag_area_m2"] / props["mass_kg"] if f["drag"] else 0.0,
        craoverm=props["cr"] * props["srp_area_m2"] / props["mass_kg"] if f["srp"] else 0.0,
        thrusts=list(thrusts))


#: The PD law's sample-and-hold period on satkit, s: 1 Hz, a flight
#: computer's rate. At the paper's Kp = Kd = I the held loop's poles are
#: |z| = 0.71 a step (stable; the continuous loop's are 0.61), and the
#: settled thrust, which cancels the slowly varying differential
#: acceleration, differs from the continuous loop's by ~1e-5 of itself
#: (tests/test_satkit_loop.py measures it against the encke truth's
#: continuous loop).
CONTROL_STEP_S = 1.0


def fly_pd(leader0, epoch_utc, t_start_s, t_end_s, forces, leader_props, follower_props, r_ref_km, kp, kd,
           control_step_s=CONTROL_STEP_S, rel_error=REL_ERROR, abs_error_m=ABS_ERROR_M):
    """Close the follower's PD loop on satkit (eq. 4 of the VTXO paper,
    u = -Kd rho_dot - Kp (rho - R_ref)), every force of the case on both
    spacecraft.

    The leader flies free from ``leader0`` (km, km/s, GCRF) at ``epoch_utc``
    (t = 0) to ``t_end_s``. At ``t_start_s`` the follower is put in the
    nominal formation, rho = R_ref (row of ``r_ref_km`` (M, 3)) with the
    leader's velocity; from there the law is sampled every arc (the span
    cut into equal arcs of at most ``control_step_s``) from the two states
    and held over the arc as a constant GCRF thrust acceleration of the
    follower, which satkit integrates with the forces (radiation pressure
    and drag with each craft's own coefficients). ``kp``, ``kd`` (3, 3).

    Returns (t (K + 1,) s, leader (K + 1, 6) and rho (M, K + 1, 6) km, km/s
    at the arc edges, u (M, K, 3) km/s^2, the thrust held over each arc). The Delta-V of arcs
    a..b is the exact integral sum(|u|) * arc for held thrust.
    """
    sk = _setup()
    f = forces
    R = np.atleast_2d(np.asarray(r_ref_km, dtype=float))
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    K = max(1, int(np.ceil((t_end_s - t_start_s) / control_step_s - 1e-9)))
    t = t_start_s + (t_end_s - t_start_s) * np.arange(K + 1) / K
    ps = _settings(sk, f, rel_error, abs_error_m)
    t0 = sk.time.from_string(epoch_utc)
    lp = _satprops(sk, f, leader_props)
    x = np.asarray(leader0, dtype=float) * 1e3
    if t_start_s > 0.0:
        x = np.asarray(sk.propagate(x, t0, duration_secs=float(t_start_s), propsettings=ps, satproperties=lp).state)
    # Both craft on the same arcs: the leader restarted at every arc edge as
    # the follower is, so rho is a difference of like solutions. (Sampling a
    # single leader arc by dense output instead leaves a micrometre jitter
    # in rho, which the loop's Kp = 1 s^-2 turns into thrust noise: |u| 2 %
    # high at 1 s arcs.)
    times = [t0 + sk.duration(seconds=float(v)) for v in t]
    L = np.empty((K + 1, 6))
    L[0] = x
    for k in range(K):
        L[k + 1] = sk.propagate(L[k], times[k], end=times[k + 1], propsettings=ps, satproperties=lp).state
    M = len(R)
    rho = np.empty((M, K + 1, 6))
    u = np.empty((M, K, 3))
    for m in range(M):
        xf = L[0] + np.concatenate([R[m] * 1e3, np.zeros(3)])
        for k in range(K):
            d = (xf - L[k]) / 1e3
            rho[m, k] = d
            u[m, k] = -(kd @ d[3:] + kp @ (d[:3] - R[m]))
            arc = sk.thrust.constant(u[m, k] * 1e3, times[k], times[k + 1], frame=sk.frame.GCRF)
            xf = np.asarray(sk.propagate(xf, times[k], end=times[k + 1], propsettings=ps,
                                         satproperties=_satprops(sk, f, follower_props, [arc])).state)
        rho[m, K] = (xf - L[K]) / 1e3
    return t, L / 1e3, rho, u

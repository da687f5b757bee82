"""``vtxo-validate analyze``: the paper's ANALYSIS figures and the mission
lifetime, each subcommand writing a CSV, a figure and a headline to stdout.

Settings come from an analysis family (a case file with an [analysis]
table, default ``cases/analysis-gto.toml``); command-line options override
its focal length, window and gains.
"""

import json
import sys
from pathlib import Path

import numpy as np

from vtxo_validate.deltav import analysis as an
from vtxo_validate.errors import InputError
from vtxo_validate.orbital.linear import fastest_pd_pole
from vtxo_validate.store import RunError, atomic_write_text, write_csv

#: Most sky directions ``analyze pointing`` computes: at 5 deg (2,664
#: directions) the map takes 0.8 s, so 100,000 is about 30 s.
MAX_DIRECTIONS = 100_000
#: Most truth steps a closed-loop analysis may take (about a minute).
MAX_TRUTH_STEPS = 2e7


def _family_case(args):
    """The analysis family's case (its first orbit, or --orbit)."""
    from vtxo_validate.cases.registry import load_registry
    every = load_registry(args.cases, analysis=True)
    cases = [c for c in every if c.family == args.family]
    if not cases:
        fams = sorted({c.family for c in every})
        raise RunError(f"no analysis family {args.family!r} (an analysis family is a case file with an "
                       f"[analysis] table); found: {', '.join(fams) or 'none'}")
    if args.orbit:
        cases = [c for c in cases if c.orbit == args.orbit]
        if not cases:
            raise RunError(f"family {args.family!r} has no orbit {args.orbit!r}")
    return cases[0]


def _setup(args, case=None):
    cases = [case if case is not None else _family_case(args)]
    for k in ("focal_m", "window_h", "kp", "kd"):
        v = getattr(args, k, None)
        if v is not None and (not np.isfinite(v) or v <= 0):
            raise RunError(f"--{k.replace('_', '-')} must be a positive number, got {v}")
    s = an.Setup.from_case(cases[0], focal_m=getattr(args, "focal_m", None),
                           window_h=getattr(args, "window_h", None))
    from vtxo_validate.cases.schema import MIN_WINDOW_SAMPLES
    for h in [s.window_h] + list(getattr(args, "windows_h", None) or []):
        if s.sample_step_s > h * 3600.0 / MIN_WINDOW_SAMPLES:
            raise InputError(f"--window{'s' if getattr(args, 'windows_h', None) else ''}-h {h:g}: a {h:g} h window "
                             f"holds fewer than {MIN_WINDOW_SAMPLES} samples of the family's analysis.sample_step_s "
                             f"({s.sample_step_s:g} s); give a window of at least "
                             f"{MIN_WINDOW_SAMPLES * s.sample_step_s / 3600.0:g} h")
    if args.kp is not None:
        s.kp = args.kp * np.eye(3)
    if args.kd is not None:
        s.kd = args.kd * np.eye(3)
    if not (np.any(s.kp) or np.any(s.kd)):
        raise RunError(f"{cases[0].source_file}: the analysis needs gains; add [control] kp_s2 and kd_s")
    # The truth flies the loop at steps of at most 2/|fastest pole| over the
    # search range and the windows (at most 2 search_h + the longest window).
    lam = float(fastest_pd_pole(s.kp, s.kd))
    span_s = (2.0 * s.search_h + max(getattr(args, "windows_h", None) or [s.window_h])) * 3600.0
    steps = span_s * lam / 2.0
    windows = getattr(args, "windows_h", None) or ([args.window_h] if getattr(args, "window_h", None) else [])
    if steps > MAX_TRUTH_STEPS and windows and 2.0 * s.search_h * 3600.0 * lam / 2.0 <= MAX_TRUTH_STEPS / 2:
        # The gains alone fit (the search range takes at most half the
        # limit): it is the window that runs away.
        flag = "--windows-h" if getattr(args, "windows_h", None) else "--window-h"
        fit_h = (2.0 * MAX_TRUTH_STEPS / lam - 2.0 * s.search_h * 3600.0) / 3600.0
        raise InputError(f"{flag} {max(windows):g}: a {max(windows):g} h window needs about {steps:.3g} truth steps "
                         f"at the PD gains' fastest pole ({lam:.3g} rad/s), more than {MAX_TRUTH_STEPS:.0e}; give a "
                         f"window of at most {fit_h:,.0f} h (VTXO observes for 1-3 h)")
    if steps > MAX_TRUTH_STEPS:
        raise InputError(f"--kp/--kd: the fastest PD pole, {lam:.3g} rad/s, needs about {steps:.3g} truth steps "
                         f"over the {span_s / 3600.0:g} h the analysis flies, more than {MAX_TRUTH_STEPS:.0e}; "
                         "give gains of order 1 (the paper's Kp = Kd = 1)")
    return s


def _axes(args, s):
    """{label: unit vector}: the --axis values, or the seven named axes."""
    if not getattr(args, "axis", None):
        return an.named_axes(s.leader0, s.mu)
    return dict(an.resolve_axis(s, spec) for spec in args.axis)


def _plt():
    from vtxo_validate.plots import plt  # the project's matplotlib, on the Agg backend
    return plt


def _finish(fig, ax, path, legend=None, grid=True):
    """Legend (keyword arguments, or None for none), grid, layout, atomic save."""
    from vtxo_validate.plots import _save
    if legend is not None:
        ax.legend(fontsize=8, **legend)
    if grid:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    return path


def cmd_accel(args):
    s = _setup(args)
    t = s.grid()
    axes = _axes(args, s)
    U = an.acceleration_matrix(s, t)
    acc = {n: an.accel_norm(U, an.r_ref_km(a, s.focal_m)) * an.KM_S2_TO_M_S2 for n, a in axes.items()}
    out = Path(args.out)
    cols = ["t_s"] + [f"accel_{n}_m_s2" for n in axes]
    rows = ({"t_s": t[k], **{f"accel_{n}_m_s2": acc[n][k] for n in axes}} for k in range(len(t)))
    write_csv(out / "accel.csv", cols, rows)
    ta = s.apogee_time()
    per = s.period_s
    # Perigee passes at whole periods from the first perigee; skip the
    # start-up transient (the first 60 s) when taking maxima.
    tp = (ta - 0.5 * per) % per
    near_p = (np.abs(((t - tp + 0.5 * per) % per) - 0.5 * per) < 600.0) & (t > 60.0)
    k_a = int(np.argmin(np.abs(t - ta)))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for n in axes:
        ax.semilogy(t / 3600.0, np.maximum(acc[n], 1e-30), lw=1.0, label=n)
    ax.set_xlabel("time (h)")
    ax.set_ylabel("|u| (m/s^2)")
    ax.set_title(f"{s.case_id}: commanded acceleration, focal {s.focal_m:g} m, Kp = Kd = "
                 f"{s.kp[0, 0]:g}, {s.orbits:g} orbits (paper Fig. 7)")
    f1 = _finish(fig, ax, out / "accel-orbits.png", legend=dict(ncol=4))
    fig, ax = plt.subplots(figsize=(9, 4.5))
    m = np.abs(t - ta) <= 3 * 3600
    for n in axes:
        ax.plot((t[m] - ta) / 3600.0, acc[n][m] * 1e9, lw=1.2, label=n)
    ax.set_xlabel(f"time from apogee {s.apogee} (h)")
    ax.set_ylabel("|u| (nm/s^2)")
    ax.set_title(f"{s.case_id}: acceleration near apogee (paper Fig. 8)")
    f2 = _finish(fig, ax, out / "accel-apogee.png", legend=dict(ncol=4))
    print(f"accel: {s.case_id}, focal {s.focal_m:g} m; |u| at apogee {s.apogee} and its largest near perigee:")
    for n in axes:
        print(f"  {n:<15} apogee {acc[n][k_a]:.3e} m/s^2   perigee {acc[n][near_p].max():.3e} m/s^2   "
              f"ratio {acc[n][near_p].max() / acc[n][k_a]:6.1f}")
    print(f"accel: wrote {out / 'accel.csv'}, {f1}, {f2}")
    return 0


def cmd_pointing(args):
    s = _setup(args)
    if not 0 < args.step_deg <= 90:
        raise RunError(f"--step-deg must be in (0, 90], got {args.step_deg}")
    n_dir = an.sky_grid_size(args.step_deg)
    if n_dir > args.max_directions:
        raise InputError(f"--step-deg {args.step_deg:g}: {n_dir:,} sky directions (about "
                         f"{n_dir * 0.8 / 2664:,.0f} s at 0.3 ms each) exceed the limit of {args.max_directions:,}; "
                         "give a coarser --step-deg or raise --max-directions")
    p = an.pointing(s, args.step_deg)
    out = Path(args.out)
    cols = ["ra_deg", "dec_deg", "dv_mm_s", "dv_per_hour_mm_s", "best_center_offset_s", "best_dv_per_hour_mm_s"]
    write_csv(out / "pointing.csv", cols, ({c: p[c][k] for c in cols} for k in range(len(p["ra_deg"]))))
    ra = np.unique(p["ra_deg"])
    dec = np.unique(p["dec_deg"])
    Z = p["dv_per_hour_mm_s"].reshape(len(dec), len(ra))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.8))
    im = ax.pcolormesh(ra, dec, Z, shading="nearest", cmap="viridis")
    fig.colorbar(im, ax=ax, label="Delta-V per hour (mm/s/h)")
    named = an.named_axes(s.leader0, s.mu)
    for n, a in named.items():
        for sign in (1, -1):
            ax.plot(*an.axis_radec(sign * a), "w+", ms=7)
        ax.annotate(n, an.axis_radec(a), color="w", fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("right ascension of the telescope axis (deg)")
    ax.set_ylabel("declination (deg)")
    ax.set_title(f"{s.case_id}: Delta-V per hour, {s.window_h:g} h window at apogee, focal {s.focal_m:g} m "
                 "(paper Fig. 9)", fontsize=9)
    f = _finish(fig, ax, out / "pointing.png", grid=False)
    k = int(np.argmin(p["dv_per_hour_mm_s"]))
    j = int(np.argmax(p["dv_per_hour_mm_s"]))
    ra_n, dec_n = an.axis_radec(named["normal"])
    off = np.abs(p["best_center_offset_s"])
    print(f"pointing: {len(ra) * len(dec)} directions, {s.window_h:g} h window at apogee, focal {s.focal_m:g} m")
    print(f"  minimum {p['dv_per_hour_mm_s'][k]:.4f} mm/s/h at RA {p['ra_deg'][k]:g}, Dec {p['dec_deg'][k]:g} "
          f"(orbit normal, or its antipode at the same cost: RA {ra_n:.4g}, Dec {dec_n:.4g})")
    print(f"  maximum {p['dv_per_hour_mm_s'][j]:.4f} mm/s/h at RA {p['ra_deg'][j]:g}, Dec {p['dec_deg'][j]:g}")
    # The paper's grouping: axes in the plane normal to the apse line are the
    # near-optimum ones. Bands by the angle out of that plane.
    d = an.radec_axis(p["ra_deg"], p["dec_deg"])
    off_plane = np.degrees(np.arcsin(np.clip(np.abs(d @ named["apse"]), 0, 1)))
    for lo_, hi_ in ((0, 1), (1, 10), (10, 30), (30, 60), (60, 90.01)):
        m = (off_plane >= lo_) & (off_plane < hi_)
        if m.any():
            v = p["dv_per_hour_mm_s"][m]
            print(f"  {lo_:2g}-{min(hi_, 90):2.0f} deg out of the plane normal to the apse line: "
                  f"{v.min():.3f} - {v.max():.3f} mm/s/h ({m.sum()} directions)")
    print(f"  best window centre off apogee in {np.count_nonzero(off > 0)} of {len(off)} directions "
          f"(largest offset {off.max():.0f} s; best Delta-V up to "
          f"{100 * np.max(1 - p['best_dv_per_hour_mm_s'] / p['dv_per_hour_mm_s']):.2f} % below centred)")
    print(f"pointing: wrote {out / 'pointing.csv'}, {f}")
    return 0


def cmd_window(args):
    s = _setup(args)
    w = an.windows(s, args.windows_h, _axes(args, s))
    out = Path(args.out)
    rows = [{"axis": n, "window_h": h, "dv_per_hour_mm_s": v[k]} for n, v in w.items()
            for k, h in enumerate(args.windows_h)]
    write_csv(out / "window.csv", ["axis", "window_h", "dv_per_hour_mm_s"], rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for n, v in w.items():
        ax.plot(args.windows_h, v, "o-", ms=3, label=n)
    ax.set_xlabel("observation window, centred at apogee (h)")
    ax.set_ylabel("Delta-V per hour (mm/s/h)")
    ax.set_title(f"{s.case_id}: Delta-V per hour of observation, focal {s.focal_m:g} m (paper Fig. 10)")
    f = _finish(fig, ax, out / "window.png", legend=dict(ncol=2))
    ws = np.asarray(args.windows_h)
    print(f"window: Delta-V per hour against window length, focal {s.focal_m:g} m")
    ref = int(np.argmin(np.abs(ws - 1.0)))
    for n, v in w.items():
        print(f"  {n:<15} " + "  ".join(f"{h:g} h {x:.3f}" for h, x in zip(ws, v))
              + f"   (vs {ws[ref]:g} h: " + ", ".join(f"{h:g} h {100 * (x / v[ref] - 1):+.1f} %"
                                                     for h, x in zip(ws, v) if h > ws[ref]) + ")")
    print(f"window: wrote {out / 'window.csv'}, {f}")
    return 0


def cmd_focal(args):
    s = _setup(args)
    fl = np.asarray(args.focal_list, dtype=float)
    ax = an.named_axes(s.leader0, s.mu)["normal"]
    H = s.window_h * 3600.0
    ta = s.apogee_time()
    R = np.array([an.r_ref_km(ax, f) for f in fl])
    lin = an.linear_window_dv(s, R, ta - H / 2, ta + H / 2) * an.KM_S_TO_MM_S / s.window_h
    tru = None if args.no_truth else an.truth_window_dv(s, R, ta - H / 2, ta + H / 2) * an.KM_S_TO_MM_S / s.window_h
    slope, icpt = np.polyfit(fl, lin, 1)
    resid = lin - (slope * fl + icpt)
    out = Path(args.out)
    cols = ["focal_m", "dv_per_hour_mm_s"] + ([] if tru is None else ["dv_per_hour_truth_mm_s"])
    rows = [{"focal_m": f, "dv_per_hour_mm_s": lin[k], **({} if tru is None else {"dv_per_hour_truth_mm_s": tru[k]})}
            for k, f in enumerate(fl)]
    write_csv(out / "focal.csv", cols, rows)
    fit = {"slope_mm_s_per_h_per_m": slope, "intercept_mm_s_per_h": icpt,
           "max_abs_residual_mm_s_per_h": float(np.abs(resid).max()),
           "max_relative_residual": float(np.max(np.abs(resid) / lin))}
    if tru is not None:
        st, it = np.polyfit(fl, tru, 1)
        rt = tru - (st * fl + it)
        fit.update(truth_slope_mm_s_per_h_per_m=st, truth_max_relative_residual=float(np.max(np.abs(rt) / tru)),
                   truth_vs_linear_max_relative=float(np.max(np.abs(tru - lin) / lin)))
    atomic_write_text(out / "focal-fit.json", json.dumps(fit, indent=2) + "\n")
    plt = _plt()
    fig, axp = plt.subplots(figsize=(7, 4.5))
    axp.plot(fl, lin, "o", label="linear model")
    if tru is not None:
        axp.plot(fl, tru, "x", ms=8, label="truth, closed loop")
    axp.plot(fl, slope * fl + icpt, "k-", lw=0.8,
             label=f"fit {slope * 1000:.4f} mm/s/h per km, max residual {fit['max_relative_residual']:.1e}")
    axp.set_xlabel("focal length (m)")
    axp.set_ylabel("Delta-V per hour (mm/s/h)")
    axp.set_title(f"{s.case_id}: orbit-normal axis, {s.window_h:g} h at apogee (paper Fig. 11)")
    f = _finish(fig, axp, out / "focal.png", legend={})
    print(f"focal: Delta-V per hour, orbit-normal axis, {s.window_h:g} h window at apogee")
    for k, x in enumerate(fl):
        print(f"  {x:7.1f} m  {lin[k]:.5f} mm/s/h" + ("" if tru is None else f"   truth {tru[k]:.5f}"))
    print(f"  linear fit: {slope * 1000:.5f} mm/s/h per km + {icpt:.2e}, max relative residual "
          f"{fit['max_relative_residual']:.1e}"
          + ("" if tru is None else f"; truth's max relative residual {fit['truth_max_relative_residual']:.1e}, "
             f"truth vs linear {fit['truth_vs_linear_max_relative']:.1e}"))
    print(f"focal: wrote {out / 'focal.csv'}, {out / 'focal-fit.json'}, {f}")
    return 0


def cmd_lifetime(args):
    s = _setup(args)
    if not np.isfinite(args.budget_m_s) or args.budget_m_s <= 0:
        raise RunError(f"--budget-m-s must be a positive number, got {args.budget_m_s}")
    axis = args.axis or "normal"
    res = an.lifetime(s, args.budget_m_s, axis)
    out = Path(args.out)
    atomic_write_text(out / "lifetime.json", json.dumps(res, indent=2) + "\n")
    # The same for a range of window lengths: which window buys the most hours.
    rows = []
    for h in sorted({0.5, 1.0, 1.5, 2.0, 3.0, 4.0, s.window_h}):
        sh = an.Setup(**{**s.__dict__, "window_h": h})
        try:
            r = res if h == s.window_h else an.lifetime(sh, args.budget_m_s, axis)
        except InputError as exc:
            print(f"lifetime: window {h:g} h skipped: {exc}", file=sys.stderr)
            continue
        rows.append({"window_h": h, "keeping_dv_per_window_mm_s": r["keeping_dv_per_window_mm_s"],
                     "reconfiguration_dv_per_orbit_mm_s": r["reconfiguration_dv_per_orbit_mm_s"],
                     "hours_without_reconfiguration": r["hours_without_reconfiguration"],
                     "hours_with_reconfiguration": r["hours_with_reconfiguration"]})
    cols = list(rows[0])
    write_csv(out / "lifetime.csv", cols, rows)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    x = [r["window_h"] for r in rows]
    ax.plot(x, [r["hours_without_reconfiguration"] for r in rows], "o-", label="keeping only")
    ax.plot(x, [r["hours_with_reconfiguration"] for r in rows], "s-", label="keeping + reconfiguration")
    ax.axhline(res["paper"]["hours"], color="k", ls="--", lw=0.8, label="paper: 100 mm/s per hour assumed")
    ax.set_xlabel("observation window per orbit (h)")
    ax.set_ylabel(f"observation hours on {args.budget_m_s:g} m/s")
    ax.set_title(f"{s.case_id}: mission lifetime, axis {res['axis']}, focal {s.focal_m:g} m", fontsize=9)
    f = _finish(fig, ax, out / "lifetime.png", legend={})
    rc = res["reconfiguration"]
    print(f"lifetime: {args.budget_m_s:g} m/s, axis {res['axis']}, focal {s.focal_m:g} m, "
          f"one {s.window_h:g} h window per orbit at apogee")
    print(f"  keeping {res['keeping_dv_per_window_mm_s']:.3f} mm/s per window; reconfiguration "
          f"{res['reconfiguration_dv_per_orbit_mm_s']:.3f} mm/s per orbit (dv1 {rc['dv1_mm_s']:.3f} after "
          f"{rc['coast_after_window_s']:.0f} s of coast, dv2 {rc['dv2_mm_s']:.3f} at the next window; on truth "
          f"the plan arrives {rc['truth_arrival_miss_m'] * 1000:.2f} mm off)")
    print(f"  (holding the formation between windows instead would cost "
          f"{res['holding_between_windows_dv_mm_s']:.1f} mm/s per orbit)")
    print(f"  {res['hours_without_reconfiguration']:,.0f} h without reconfiguration, "
          f"{res['hours_with_reconfiguration']:,.0f} h with it (paper: about {res['paper']['hours']:,.0f} h "
          f"assuming 100 mm/s per hour)")
    print(f"lifetime: wrote {out / 'lifetime.json'}, {out / 'lifetime.csv'}, {f}")
    return 0


def _env_case(args):
    """The family's case, which must be a satkit one (the truth that flies the loop)."""
    c = _family_case(args)
    if c.truth_backend != "satkit":
        raise InputError(f"{c.source_file}: [truth] backend is {c.truth_backend!r}; `analyze environment` closes the "
                         'loop on the satkit truth: set [truth] backend = "satkit" with its forces (see '
                         "cases/analysis-gto-env.toml)")
    return c


def cmd_environment(args):
    """Delta-V per hour of an apogee window with the PD loop closed on the
    satkit truth, each force of the family switched on in turn, beside the
    linear model and the encke truth (no environment)."""
    import time

    from vtxo_validate.cases.environment import check_epoch
    c = _env_case(args)
    s = _setup(args, c)
    epoch = c.epoch_utc
    if args.epoch is not None:
        epoch, problem, fix = check_epoch(args.epoch, "satkit")
        if problem:
            raise InputError(f"--epoch: {problem}; {fix}")
    hold_max = 2.0 / fastest_pd_pole(s.kp, s.kd)
    if not (np.isfinite(args.control_step_s) and 0.01 <= args.control_step_s <= hold_max):
        raise InputError(f"--control-step-s {args.control_step_s:g}: give 0.01 s to {hold_max:.3g} s "
                         "(2 / the fastest PD pole; longer holds destabilise the loop)")
    label, ax = an.resolve_axis(s, args.axis or "normal")
    R = an.r_ref_km(ax, s.focal_m)[None]
    H = s.window_h * 3600.0
    ta = s.apogee_time()
    lo, hi = ta - H / 2, ta + H / 2
    s.check_window(lo - an.SETTLE_S, hi)
    # The same span checks as `run`: the ephemeris to the window's end, and
    # with drag the measured or predicted space weather over all of it.
    from vtxo_validate.cases.environment import span_problems
    span = span_problems(epoch, hi, "satkit", dict(c.forces).get("drag"))
    if span:
        flag = "--epoch" if args.epoch is not None else f"{c.source_file}: truth.epoch_utc"
        raise InputError("\n".join(f"{flag} {epoch}: {problem} ({key}); {fix}" for key, problem, fix in span))
    arcs = 2 * (H + an.SETTLE_S) / args.control_step_s
    if arcs > MAX_TRUTH_STEPS / 100:  # each arc is two satkit calls, ~0.3 ms each
        raise InputError(f"--window-h/--control-step-s: {arcs:.3g} satkit arcs a force step, more than "
                         f"{MAX_TRUTH_STEPS / 100:.0e}; shorten the window or lengthen the step")
    forces, lp, fp = dict(c.forces), dict(c.leader_props), dict(c.follower_props)
    per_h = an.KM_S_TO_MM_S / s.window_h
    rows = [{"step": "none: linear model", "truth": "linear model (eqs. 1-4, Keplerian leader)",
             "dv_per_hour_mm_s": float(an.linear_window_dv(s, R, lo, hi)[0] * per_h)},
            {"step": "none: encke truth", "truth": "encke, point mass, continuous loop",
             "dv_per_hour_mm_s": float(an.truth_window_dv(s, R, lo, hi)[0] * per_h)}]
    curves = {}
    for name, f in an.environment_steps(forces):
        tic = time.perf_counter()
        r = an.environment_window_dv(s, epoch, f, lp, fp, R, lo, hi, control_step_s=args.control_step_s)
        mu = r["mean_u_km_s2"][0] * an.KM_S2_TO_M_S2
        rows.append({"step": name, "truth": f"satkit, {args.control_step_s:g} s held loop",
                     "dv_per_hour_mm_s": float(r["dv_km_s"][0] * per_h), "mean_u_x_m_s2": mu[0],
                     "mean_u_y_m_s2": mu[1], "mean_u_z_m_s2": mu[2], "sunlit_fraction": r["sunlit_fraction"],
                     "seconds": time.perf_counter() - tic})
        curves[name] = (r["t_s"], np.linalg.norm(r["u_km_s2"][0], axis=-1) * an.KM_S2_TO_M_S2)
    ref = rows[0]["dv_per_hour_mm_s"]
    for row in rows:
        row["vs_no_environment_percent"] = 100.0 * (row["dv_per_hour_mm_s"] / ref - 1.0)
    out = Path(args.out)
    cols = ["step", "truth", "dv_per_hour_mm_s", "vs_no_environment_percent", "mean_u_x_m_s2", "mean_u_y_m_s2",
            "mean_u_z_m_s2", "sunlit_fraction", "seconds"]
    write_csv(out / "environment.csv", cols, ({k: r.get(k, "") for k in cols} for r in rows))
    meta = {"case_id": c.case_id, "source_file": str(c.source_file), "epoch_utc": epoch, "axis": label,
            "axis_eci": ax.tolist(), "focal_m": s.focal_m, "window_h": s.window_h, "apogee": s.apogee,
            "window_s": [lo, hi], "control_step_s": args.control_step_s, "kp_s2": s.kp.tolist(),
            "kd_s": s.kd.tolist(), "forces": forces, "leader": lp, "follower": fp, "rows": rows}
    atomic_write_text(out / "environment.json", json.dumps(meta, indent=2) + "\n")
    plt = _plt()
    fig, axp = plt.subplots(figsize=(9, 4.5))
    for name, (t, a) in curves.items():
        axp.plot((t[:-1] - ta) / 3600.0, a * 1e6, lw=1.0, label=name, drawstyle="steps-post")
    axp.set_xlabel(f"time from apogee {s.apogee} (h)")
    axp.set_ylabel("|u| (micro m/s^2)")
    axp.set_title(f"{c.case_id}: PD thrust closed on the satkit truth, {label} axis, focal {s.focal_m:g} m, "
                  f"epoch {epoch[:10]}", fontsize=9)
    f = _finish(fig, axp, out / "environment.png", legend=dict(ncol=2))
    print(f"environment: {s.window_h:g} h window at apogee {s.apogee}, {label} axis, focal {s.focal_m:g} m, "
          f"epoch {epoch}; Delta-V per hour:")
    for row in rows:
        lit = f"   sunlit {row['sunlit_fraction']:.2f}" if "sunlit_fraction" in row else ""
        print(f"  {row['step']:<22} {row['dv_per_hour_mm_s']:.5f} mm/s/h  {row['vs_no_environment_percent']:+.3f} %"
              f"{lit}")
    print(f"environment: wrote {out / 'environment.csv'}, {out / 'environment.json'}, {f}")
    return 0


COMMANDS = {"accel": cmd_accel, "pointing": cmd_pointing, "window": cmd_window, "focal": cmd_focal,
            "lifetime": cmd_lifetime, "environment": cmd_environment}


def run(args):
    """Run one subcommand. Input errors (InputError, RunError) reach the CLI
    as exit 2; any other exception is a bug, exit 3."""
    from vtxo_validate.store import check_output_dir
    # The default --out, results/analysis, sits beside the default run
    # directory, results/latest; inside a run at results (the default of
    # versions before 0.3) analyze owns that one folder.
    check_output_dir(args.out, "--out", owns=("analysis",))
    return COMMANDS[args.analysis](args)

"""The comparator: the linear model's error as a percent of the separation.

.. math:: \\epsilon(t) = 100\\,\\frac{\\lVert\\boldsymbol\\rho_{lin}(t) -
   \\boldsymbol\\rho_{truth}(t)\\rVert}{\\lVert\\boldsymbol\\rho_{truth}(t)\\rVert}

the quantity of the VTXO paper's Figures 2 and 4 ("magnitude of the distance
between the truth model and the simulation", as a percent of the distance
between the two spacecraft, section "Validation").
"""

import numpy as np

from vtxo_validate.orbital import jit
from vtxo_validate.store import MODEL_COLUMN, RTN_SUMMARY_COLUMNS


def error_curves(rho_truth_km, rho_linear_km):
    """separation_km, error_km, error_percent for (..., 3) position arrays."""
    # Written out: a norm over a trailing axis of 3 costs numpy a strided
    # reduction (15 against 4 ms on 100 four-orbit cases), for the same sum.
    def norm3(v):
        x, y, z = v[..., 0], v[..., 1], v[..., 2]
        return np.sqrt(x * x + y * y + z * z)
    sep = norm3(rho_truth_km)
    err = norm3(rho_linear_km - rho_truth_km)
    with np.errstate(invalid="ignore", divide="ignore"):
        pct = 100.0 * err / sep
    return sep, err, pct


#: Samples per block of :func:`rtn_error`: its two dozen temporaries then
#: stay in cache (measured on 200 x 2,541 samples: 68 ms whole, 25 ms in
#: blocks of 4,096). A sample's numbers do not depend on its block.
RTN_BLOCK = 4096


def rtn_error(leader_state, rho_truth_km, rho_linear_km):
    """:func:`_rtn_error` over blocks of RTN_BLOCK samples."""
    shape = leader_state.shape[:-1]
    L, a, b = leader_state.reshape(-1, 6), rho_truth_km.reshape(-1, 3), rho_linear_km.reshape(-1, 3)
    out = np.empty((L.shape[0], 3))
    for i in range(0, L.shape[0], RTN_BLOCK):
        out[i:i + RTN_BLOCK] = _rtn_error(L[i:i + RTN_BLOCK], a[i:i + RTN_BLOCK], b[i:i + RTN_BLOCK])
    return out.reshape(shape + (3,))


def _rtn_error(leader_state, rho_truth_km, rho_linear_km):
    """The error vector rho_linear - rho_truth (..., 3) in the truth
    leader's local orbital frame: radial R = r / |r|, cross-track N = (r x v)
    / |r x v|, along-track T = N x R, from the leader's states (..., 6).
    How guidance and navigation engineers read relative-motion error.

    Written out component by component, as error_curves' norms are: numpy's
    cross products and norms over a trailing axis of 3 are strided and cost
    as much as the rest of the comparator."""
    rx, ry, rz = (leader_state[..., k] for k in range(3))
    vx, vy, vz = (leader_state[..., k] for k in range(3, 6))
    ex, ey, ez = (rho_linear_km[..., k] - rho_truth_km[..., k] for k in range(3))
    hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.sqrt(rx * rx + ry * ry + rz * rz)
        h = np.sqrt(hx * hx + hy * hy + hz * hz)
        radial = (ex * rx + ey * ry + ez * rz) / r
        cross = (ex * hx + ey * hy + ez * hz) / h
        # T = N x R = (h x r) / (|h| |r|), so e . T = e . (h x r) / (|h| |r|).
        tx, ty, tz = hy * rz - hz * ry, hz * rx - hx * rz, hx * ry - hy * rx
        along = (ex * tx + ey * ty + ez * tz) / (h * r)
    out = np.empty(radial.shape + (3,))
    out[..., 0], out[..., 1], out[..., 2] = radial, along, cross
    return out


def _compare_kernel(hy, ops):
    """error_curves and _rtn_error per sample, as one compiled pass
    (:mod:`vtxo_validate.orbital.jit`), their formulas in their order."""
    v = hy.make_vars("rx", "ry", "rz", "vx", "vy", "vz", "ax", "ay", "az", "bx", "by", "bz")
    rx, ry, rz, vx, vy, vz, ax, ay, az, bx, by, bz = v
    sep = hy.sqrt(ax * ax + ay * ay + az * az)
    ex, ey, ez = bx - ax, by - ay, bz - az
    err = hy.sqrt(ex * ex + ey * ey + ez * ez)
    hx, hy_, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
    r = hy.sqrt(rx * rx + ry * ry + rz * rz)
    h = hy.sqrt(hx * hx + hy_ * hy_ + hz * hz)
    tx, ty, tz = hy_ * rz - hz * ry, hz * rx - hx * rz, hx * ry - hy_ * rx
    return list(v), [sep, err, 100.0 * err / sep, (ex * rx + ey * ry + ez * rz) / r,
                     (ex * tx + ey * ty + ez * tz) / (h * r), (ex * hx + ey * hy_ + ez * hz) / h]


def compare(leader_state, rho_truth_km, rho_linear_km, lengths=None, compiled=True):
    """(separation_km, error_km, error_percent, error_rtn_km) of (N, T, ...)
    arrays: :func:`error_curves` and :func:`rtn_error` together, in one
    compiled pass where heyoka is installed (to round-off of theirs: 3e-16
    relative for the first three, 1e-15 of the error for RTN; numpy's are
    the oracle, ``compiled = False``). With ``lengths`` (N,), case i's
    samples past lengths[i] are NaN (not computed)."""
    if not (compiled and jit.available()):
        return error_curves(rho_truth_km, rho_linear_km) + (rtn_error(leader_state, rho_truth_km, rho_linear_km),)
    N, T = rho_truth_km.shape[:2]
    k = jit.kernel(("comparator",), _compare_kernel)
    sep, err, pct, rtn = np.empty((N, T)), np.empty((N, T)), np.empty((N, T)), np.empty((N, T, 3))
    srcs = [np.moveaxis(a, -1, 0) for a in (leader_state[..., 0:6], rho_truth_km, rho_linear_km)]

    def fill(buf, cs, w):
        buf[0:6], buf[6:9], buf[9:12] = (a[:, cs, :w] for a in srcs)

    def emit(out, cs, w):
        sep[cs, :w], err[cs, :w], pct[cs, :w] = out[0], out[1], out[2]
        rtn[cs, :w] = np.moveaxis(out[3:6], 0, -1)
        sep[cs, w:], err[cs, w:], pct[cs, w:], rtn[cs, w:] = np.nan, np.nan, np.nan, np.nan
    k.by_cases(N, T, fill, emit, lengths)
    return sep, err, pct, rtn


def summarize(separation_km, error_percent, error_rtn_km=None):
    """Per-case figures of one error curve (1-D arrays on the case grid),
    and of its RTN components (T, 3): each one's largest magnitude and its
    final value."""
    out = {
        "final_separation_km": float(separation_km[-1]),
        "max_separation_km": float(np.max(separation_km)),
        "final_error_percent": float(error_percent[-1]),
        "max_error_percent": float(np.max(error_percent)),
    }
    if error_rtn_km is not None:
        for k, a in enumerate(("radial", "along", "cross")):
            out[f"max_error_{a}_km"] = float(np.max(np.abs(error_rtn_km[:, k])))
            out[f"final_error_{a}_km"] = float(error_rtn_km[-1, k])
    return out


def passes(value_percent, threshold_percent):
    """The one rule for a pass: the error is a number at or below the
    threshold (a NaN error never passes). Every verdict of the harness (run,
    gate, reports, pytest plugin) is this function."""
    return bool(value_percent <= threshold_percent)


def passes_array(values_percent, thresholds_percent):
    """:func:`passes` elementwise, on arrays (the same comparison: a NaN never passes)."""
    import numpy as np
    return np.asarray(values_percent, dtype=float) <= np.asarray(thresholds_percent, dtype=float)


def threshold_checks(case, t_s, error_percent):
    """The case's threshold checks on one error curve.

    Returns a list of (check, t_s, value_percent, threshold_percent):
    ``max_error`` (always; t_s where the maximum is), ``final_error`` (when
    the case sets gate.final_error_percent) and ``error_at`` (one per
    [[gate.at]], the curve interpolated linearly between samples).
    """
    k = int(np.argmax(error_percent))
    out = [("max_error", float(t_s[k]), float(error_percent[k]), case.max_error_percent)]
    if case.final_error_percent is not None:
        out.append(("final_error", float(t_s[-1]), float(error_percent[-1]), case.final_error_percent))
    for t, thr in case.error_at:
        out.append(("error_at", float(t), float(np.interp(t, t_s, error_percent)), thr))
    return out


def describe_check(name, t_s, value, threshold):
    """One line for a threshold check: the figure, the threshold and the
    margin (threshold - value, percentage points); used by the gate, its
    JUnit and markdown reports, the HTML report and the pytest plugin."""
    what = {"max_error": "max error", "final_error": "final error",
            "error_at": f"error at t = {t_s:.1f} s"}.get(name, name)
    margin = threshold - value
    return (f"{what} {value:.4f} % {'<=' if margin >= 0 else '>'} threshold "
            f"{threshold:g} % (margin {margin:+.4f} percentage points)")


def summary_row(result):
    c, s = result["case"], result["summary"]
    return {
        "case_id": c.case_id, "family": c.family, "orbit": c.orbit, MODEL_COLUMN: c.model,
        "separation0_km": float(np.linalg.norm(c.separation_km)),
        "orbits": c.orbits, "duration_s": c.duration_s,
        "final_separation_km": s["final_separation_km"],
        "max_separation_km": s["max_separation_km"],
        "final_error_percent": s["final_error_percent"],
        "max_error_percent": s["max_error_percent"],
        "threshold_percent": c.max_error_percent,
        "passed": result["passed"],
        **{k: s[k] for k in RTN_SUMMARY_COLUMNS},
        "compute_s": float(result.get("compute_s", float("nan"))),
    }


def check_rows(result):
    """checks.csv rows of one case; margin = threshold - value (negative fails)."""
    c = result["case"]
    return [{"case_id": c.case_id, "family": c.family, MODEL_COLUMN: c.model, "check": name, "t_s": t,
             "value_percent": v, "threshold_percent": thr, "margin_percent": thr - v,
             "passed": passes(v, thr)} for name, t, v, thr in result["checks"]]

"""The paper's validation figures, per case family.

- ``<family>-error.png``: error magnitude over time for every orbit of the
  family (VTXO paper, Figures 2 and 4), as a percent of separation and in km.
- ``<family>-paths.png``: the FollowerSat's path relative to the LeaderSat,
  truth against the linear model, one panel per orbit (Figures 3 and 5).
"""

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the analyses' figures; the run's use Figure directly)
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from vtxo_validate.constants import FIGURE_CASES  # noqa: E402
from vtxo_validate.store import atomic_write_bytes  # noqa: E402

#: Resolution of every figure: 100 dpi gives 800 x 700 px for the error figure.
DPI = 100


def _save(fig, path):
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    if plt.fignum_exists(getattr(fig, "number", -1)):
        plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _figure(**kw):
    """A figure outside pyplot's registry (nothing to close, no global state)."""
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


#: Most cases drawn in a family's error figure (a sweep family may hold
#: thousands), and most panels of its paths figure.
MAX_CASES_PER_FIGURE = FIGURE_CASES
MAX_PATH_PANELS = 4
MAX_LEGEND = 10


#: How a threshold is drawn, by its kind: a requirement (the model is claimed
#: valid within it) solid and dark, a regression ceiling (it only catches
#: change) dotted in the page's ceiling colour: as on the report.
THRESHOLD_STYLE = {"requirement": ("#222222", "-", "requirement {v:g} %"),
                   "regression": ("#b8860b", ":", "regression ceiling {v:g} % (no claim)")}
#: Each model its line style in a family's figures (colours name the orbits).
MODEL_STYLES = ("-", "--", "-.", ":")


def rtn(rho, leader_r, leader_v):
    """rho (T, 3) in the leader's RTN frame at each sample: R = r/|r|,
    N = (r x v)/|r x v|, T = N x R (as the comparator's RTN error)."""
    R = leader_r / np.linalg.norm(leader_r, axis=1, keepdims=True)
    h = np.cross(leader_r, leader_v)
    N = h / np.linalg.norm(h, axis=1, keepdims=True)
    T = np.cross(N, R)
    return np.stack([np.sum(rho * R, axis=1), np.sum(rho * T, axis=1), np.sum(rho * N, axis=1)], axis=1)


def family_figures(family, results, out_dir, n_total=None):
    """Draw both figures of a family from its result dicts; returns the paths.

    ``results`` holds at most MAX_CASES_PER_FIGURE cases; ``n_total`` is the
    family's size when more exist (the title says how many are drawn). The
    error figure names each orbit (and each model, where the family has
    several) in its legend, draws each distinct threshold with its kind,
    and runs in orbits of the leader, as the report does. The paths figure
    shows the first MAX_PATH_PANELS orbits in the leader's RTN frame
    (along-track against radial), truth against each model.
    """
    out_dir = Path(out_dir)
    results = list(results)[:MAX_CASES_PER_FIGURE]
    n_all = n_total or len(results)
    note = f" (first {len(results)} of {n_all})" if n_all > len(results) else ""
    models = list(dict.fromkeys(r["case"].model for r in results))
    bases = list(dict.fromkeys(r["case"].base_case_id for r in results))
    fig = _figure(figsize=(8, 7))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for r in results:
        c = r["case"]
        t = r["t_s"] / c.period_s
        colour = f"C{bases.index(c.base_case_id) % 10}"
        style = MODEL_STYLES[models.index(c.model) % len(MODEL_STYLES)]
        label = c.orbit + (f" \u00b7 {c.model}" if len(models) > 1 else "")
        ax1.plot(t, r["error_percent"], style, color=colour, label=label, lw=1.2)
        ax2.semilogy(t[1:], r["error_km"][1:], style, color=colour, lw=1.2)
    for v, kind in sorted({(float(r["case"].max_error_percent), r["case"].gate_kind) for r in results}):
        col, ls, text = THRESHOLD_STYLE.get(kind, THRESHOLD_STYLE["requirement"])
        ax1.axhline(v, color=col, ls=ls, lw=1.2, label=text.format(v=v))
    ax1.set_ylabel("|rho_model - rho_truth| / |rho_truth| (%)")
    ax2.set_ylabel("|rho_model - rho_truth| (km)")
    ax2.set_xlabel("time (orbits of the leader)")
    ax1.set_title(f"{family}: model error against truth{note}")
    if len(results) <= MAX_LEGEND:  # beyond, a legend is clutter (and 0.25 s of text layout)
        ax1.legend(fontsize=7, ncol=2)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.08, top=0.95, hspace=0.08)
    p_err = out_dir / f"{family}-error.png"
    _save(fig, p_err)

    shown = bases[:MAX_PATH_PANELS]
    n = len(shown)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig = _figure(figsize=(4.5 * cols, 4.0 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, base in zip(axes.flat, shown):
        rs = [r for r in results if r["case"].base_case_id == base]
        r0 = rs[0]
        lead, vel = r0["leader_km"], r0.get("leader_v_km_s")
        if vel is None:   # a run of an earlier version keeps no leader velocity: its positions differentiated
            vel = np.gradient(lead, r0["t_s"], axis=0)
        rt = rtn(r0["rho_truth_km"], lead, vel)
        ax.plot(rt[:, 1], rt[:, 0], "k-", lw=1.4, label="truth")
        for k, r in enumerate(rs):
            rl = rtn(r["rho_linear_km"], lead, vel)
            ax.plot(rl[:, 1], rl[:, 0], MODEL_STYLES[(k + 1) % len(MODEL_STYLES)], color=f"C{3 + k}", lw=1.0,
                    label=r["case"].model)
        ax.plot([0.0], [0.0], "b*", ms=8, label="LeaderSat")
        ax.set_title(r0["case"].orbit, fontsize=9)
        ax.set_xlabel("along-track T (km)")
        ax.set_ylabel("radial R (km)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    more = f" (first {n} of {len(bases)})" if len(bases) > n else ""
    fig.suptitle(f"{family}: FollowerSat path relative to the LeaderSat, in the leader's RTN frame{more}",
                 fontsize=9)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.1, top=0.88, wspace=0.35, hspace=0.4)
    p_path = out_dir / f"{family}-paths.png"
    _save(fig, p_path)
    return [p_err, p_path]


def compare_figure(family, case_ids, run_a, run_b, out_dir, periods=None):
    """Error curves of run A (solid) and run B (dashed) for a family's shared
    cases, against time in orbits (``periods``: {case_id: period (s)}, as on
    the page)."""
    from vtxo_validate.store import load_result
    ids = list(case_ids)[:MAX_CASES_PER_FIGURE]
    periods = periods or {}
    fig = _figure(figsize=(8, 4.5))
    ax = fig.subplots()
    for k, i in enumerate(ids):
        a, b = load_result(run_a, i), load_result(run_b, i)
        per = periods.get(i) or 3600.0
        col = f"C{k % 10}"
        ax.plot(a["t_s"] / per, a["error_percent"], "-", color=col, lw=1.3, label=a["case"].orbit)
        ax.plot(b["t_s"] / per, b["error_percent"], "--", color=col, lw=1.0)
    ax.set_xlabel("time (orbits)" if periods else "time (h)")
    ax.set_ylabel("error (% of separation)")
    more = f" (first {len(ids)} of {len(case_ids)})" if len(case_ids) > len(ids) else ""
    ax.set_title(f"{family}: run A (solid) against run B (dashed){more}")
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.12, top=0.92)
    path = Path(out_dir) / f"{family}-compare.png"
    _save(fig, path)
    return path

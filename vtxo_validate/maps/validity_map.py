"""``vtxo-validate map``: where each model holds, over eccentricity x
inclination x separation, as Sullivan, Grimberg and D'Amico compared the
relative-motion models against a nonlinear truth by hand ("Comprehensive
Survey and Assessment of Spacecraft Relative Motion Dynamics Models",
JGCD 40(8), 2017), in one command.

The grid: the leader on an orbit of perigee radius ``perigee_km`` (default
6,778 km, the paper's GTO: 400 km altitude) for every eccentricity, at
every inclination, with RAAN, argument of perigee and true anomaly zero
(it starts at perigee on the ECI x axis); the follower at rest relative to
it, ``s`` km along ECI x (radially out at the start) for every separation
s. Each grid point is one case of a generated case file
(``<out>/cases/map.toml``, kept for provenance), run as one campaign with
every model (:func:`vtxo_validate.api.run`): the truth once per point,
resumable (the same command reuses finished batches), on ``jobs`` local
workers or a Dask ``scheduler``, batch invariant.

From the run (``<out>/run``, a run directory like any other, which
``gate``, ``compare`` and ``report`` read) it writes:

- ``map.csv``: one row per grid point and model (:data:`COLUMNS`);
- ``breakdown.csv``: per (eccentricity, inclination, model, threshold), the
  largest separation whose max error is at or below the threshold, bracketed
  on the separation grid and bisected to ``REL_TOL`` on the same truth and
  model as ``breakdown`` does (:data:`BREAKDOWN_COLUMNS`);
- ``map.html``: the page of all of it (:mod:`vtxo_validate.maps.page`):
  a heat map per model with readable cells, the cells where even the best
  model fails marked, the best-model map and the breakdown table;
- ``figures/<model>-map.png``: the max error over eccentricity x separation
  (log axes, log colour), one panel per inclination, the thresholds as
  contours; ``figures/best-model.png``: which model errs least at each
  point, and by what factor the second best errs more.
"""

import math
from pathlib import Path

import numpy as np

from vtxo_validate.errors import InputError
from vtxo_validate.maps.scale import MODEL_COLOURS, distinct_labels, scale_range, threshold_palette

COLUMNS = ["case_id", "ecc", "inc_deg", "separation_km", "model", "max_error_percent", "final_error_percent"]
BREAKDOWN_COLUMNS = ["ecc", "inc_deg", "model", "threshold_percent", "separation_km", "bracket_low_km",
                     "bracket_high_km", "note"]
PERIGEE_KM = 6778.0
#: Most grid points x models one map may hold.
MAX_POINTS = 20_000


def parse_separations(spec, num=13):
    """Separations in km from "A..B" (``num`` points, log-spaced) or a comma list."""
    try:
        if ".." in spec:
            a, b = (float(x) for x in spec.split(".."))
            if not (0 < a < b and math.isfinite(b)):
                raise ValueError
            return [float(x) for x in np.logspace(math.log10(a), math.log10(b), num)]
        v = [float(x) for x in spec.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--separation {spec!r}: give A..B (0 < A < B, km, {num} log-spaced points) or a comma "
                         "list of positive km") from None
    if not v or not all(math.isfinite(x) and x > 0 for x in v):
        raise InputError(f"--separation {spec!r}: give positive, finite separations in km")
    return sorted(set(v))


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        import json
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise InputError(f"a [truth] value {v!r} cannot be carried into the map's case file")


def _truth_tables(truth):
    """TOML text of the map cases' [truth] (and [leader], [follower]) tables."""
    if truth == "two-body":
        return ""
    if truth == "j2":
        return '[truth]\nperturbations = ["j2"]\n'
    import tomllib
    p = Path(truth)
    if not p.is_file():
        raise InputError(f"--truth {truth}: give two-body, j2, or a case file whose [truth] table the map uses")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"--truth {truth}: not a readable TOML case file ({exc})") from None
    if not isinstance(doc.get("truth"), dict):
        raise InputError(f"--truth {truth}: the file has no [truth] table; give a case file with one")
    out = []
    for sec in ("truth", "leader", "follower"):
        if isinstance(doc.get(sec), dict):
            out.append(f"[{sec}]")
            # Every key quoted (a TOML basic string is JSON's): a key with a
            # quote, a dot or a bracket stays one key of this table.
            out += [f"{_value(str(k))} = {_value(v)}" for k, v in doc[sec].items()]
    return "\n".join(out) + "\n"


def _name(e, i):
    """An orbit name of the grid: the shortest text that round-trips each
    value, so eccentricities that agree to six digits stay apart."""
    from vtxo_validate.cases.sweep import value_label
    return f"e{value_label(e, 0)}-i{value_label(i, 0)}"


def case_file(ecc, inc, seps, orbits, truth, perigee_km=PERIGEE_KM, sample_step_s=60.0, threshold=1e3):
    """The generated case file of a map (text)."""
    lines = ['family = "map"', 'description = "the validity map\'s grid (vtxo-validate map)"', "[formation]",
             f"separation_km = [{seps[0]!r}, 0.0, 0.0]", "[run]", f"orbits = {orbits!r}",
             f"sample_step_s = {sample_step_s!r}", "[gate]", f"max_error_percent = {threshold!r}",
             _truth_tables(truth).rstrip(), "[sweep]",
             '"formation.separation_km" = [' + ", ".join(f"[{s!r}, 0.0, 0.0]" for s in seps) + "]"]
    for e in ecc:
        for i in inc:
            lines += ["[[orbit]]", f'name = "{_name(e, i)}"', f"sma_km = {perigee_km / (1.0 - e)!r}",
                      f"ecc = {e!r}", f"inc_deg = {i!r}", "raan_deg = 0.0", "aop_deg = 0.0", "ta_deg = 0.0"]
    return "\n".join(x for x in lines if x) + "\n"


def _check(models, ecc, inc, seps, orbits, thresholds):
    def fin(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
    if not ecc or not all(fin(e) and 0 <= e < 1 for e in ecc):
        raise InputError(f"--ecc {ecc!r}: give eccentricities in [0, 1)")
    if not inc or not all(fin(i) and 0 <= i <= 180 for i in inc):
        raise InputError(f"--inc {inc!r}: give inclinations in [0, 180] degrees")
    if not seps or not all(fin(s) and s > 0 for s in seps):
        raise InputError(f"--separation {seps!r}: give positive separations in km")
    if not (fin(orbits) and 0 < orbits <= 100):
        raise InputError(f"--orbits {orbits!r}: give a number of orbits in (0, 100]")
    if not thresholds or not all(fin(t) and t > 0 for t in thresholds):
        raise InputError(f"--threshold-percent {thresholds!r}: give positive thresholds")
    for flag, vals in (("--ecc", ecc), ("--inc", inc), ("--separation", seps)):
        twice = sorted({v for v in vals if list(vals).count(v) > 1})
        if twice:
            raise InputError(f"{flag}: {', '.join(repr(v) for v in twice)} given twice; a grid lists each value "
                             "once")
    n = len(ecc) * len(inc) * len(seps) * len(models)
    if n > MAX_POINTS:
        raise InputError(f"the map holds {n:,} grid points x models, more than {MAX_POINTS:,}; give fewer "
                         "eccentricities, inclinations, separations or models")


def work_estimate(n_ecc, n_inc, seps, n_models, n_thresholds, orbits):
    """(propagations, truth steps) a map takes at most, before it runs, on
    the estimate ``breakdown`` uses (engine._FREE_STEPS_PER_ORBIT steps an
    orbit): the truth once per grid point, then for every (eccentricity,
    inclination, model, threshold) the bisection of its bracket on the
    separation grid down to breakdown.REL_TOL, one truth and model run a
    step."""
    from vtxo_validate.pipeline.engine import _FREE_STEPS_PER_ORBIT
    from vtxo_validate.verdicts.breakdown import REL_TOL
    ratio = max([b / a for a, b in zip(seps[:-1], seps[1:])] or [1.0])
    bisect = math.ceil(math.log2(math.log(ratio) / math.log1p(REL_TOL))) if ratio > 1 + REL_TOL else 0
    runs = n_ecc * n_inc * len(seps) + n_ecc * n_inc * n_models * n_thresholds * bisect
    return runs, runs * _FREE_STEPS_PER_ORBIT * orbits


def check_work(ecc, inc, seps, models, thresholds, orbits, max_steps):
    runs, steps = work_estimate(len(ecc), len(inc), seps, len(models), len(thresholds), orbits)
    if steps > max_steps:
        raise InputError(f"the map takes an estimated {runs:,} runs of {orbits:g} orbits, {steps:.3g} truth integrator "
                         f"steps in all, more than the limit of {max_steps:.3g}; give fewer eccentricities, "
                         "inclinations, separations, models or thresholds, fewer --orbits, or raise the limit "
                         "with --max-steps")
    return runs, steps


#: Where a problem of the generated case file comes from: the map's flags.
_FLAGS = (("run.sample_step_s", "--sample-step-s"), ("run.orbits", "--orbits"),
          ("formation.separation_km", "--separation"), ("perigee", "--perigee-km"), ("sma_km", "--perigee-km/--ecc"),
          (".ecc", "--ecc"), ("inc_deg", "--inc"), ("truth", "--truth"), ("leader", "--truth"),
          ("follower", "--truth"))


def _flag_problems(exc, cfile):
    """A RegistryError on the generated case file, told as the flags that
    made it (the user wrote no case file)."""
    lines = []
    for p in exc.problems:
        flags = sorted({f for key, f in _FLAGS if key in p})
        text = p.replace(f"{cfile}: ", "").replace(str(cfile), "the map's grid")
        lines.append(f"the map's grid: {text}" + (f" (from {', '.join(flags)})" if flags else ""))
    return InputError("vtxo-validate map: the flags give an invalid grid:\n  " + "\n  ".join(lines))


def validity_map(models, out, *, truth="two-body", ecc=(0.0, 0.3, 0.6, 0.724), inc=(0.0, 28.5),
                 separation_km=(0.001, 0.01, 0.1, 1.0, 10.0), orbits=4.0, thresholds=(1.0, 2.0, 10.0),
                 perigee_km=PERIGEE_KM, sample_step_s=60.0, jobs=None, scheduler=None, batch_size=None,
                 progress=False, max_steps=None):
    """Run the map into ``out`` and write its tables and figures; returns
    (map rows, breakdown rows) as lists of dicts. ``max_steps`` (default
    breakdown.MAX_STEPS) bounds the estimated truth steps of the whole map
    (:func:`work_estimate`), checked before anything runs."""
    import time

    from vtxo_validate import api
    from vtxo_validate import models as zoo
    from vtxo_validate.pipeline import limits
    from vtxo_validate.store import atomic_write_text, check_output_dir, write_csv
    tic = time.perf_counter()
    models = list(models or [zoo.DEFAULT])
    names = [zoo.get(m).name for m in models]
    ecc, inc = [float(e) for e in ecc], [float(i) for i in inc]
    seps = sorted({float(s) for s in separation_km})
    thresholds = sorted({float(t) for t in thresholds})
    _check(models, ecc, inc, seps, orbits, thresholds)
    from vtxo_validate.verdicts.breakdown import MAX_STEPS
    max_steps = MAX_STEPS if max_steps is None else max_steps
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, float)) or not max_steps > 0 \
            or not math.isfinite(max_steps):
        raise InputError(f"--max-steps {max_steps!r}: give a positive number")
    check_work(ecc, inc, seps, models, thresholds, float(orbits), max_steps)
    out = check_output_dir(out, "--out")
    cdir = out / "cases"
    text = case_file(ecc, inc, seps, float(orbits), truth, perigee_km, sample_step_s, threshold=max(thresholds))
    if not (cdir / "map.toml").is_file() or (cdir / "map.toml").read_text() != text:
        atomic_write_text(cdir / "map.toml", text)
    from vtxo_validate.errors import RegistryError
    try:
        cases = api.load_cases(cdir)
    except RegistryError as exc:  # the user wrote no case file: name the flags that made it
        raise _flag_problems(exc, cdir / "map.toml") from None
    run = api.run(cases, out=out / "run", models=models, jobs=jobs, scheduler=scheduler, batch_size=batch_size,
                  summary_only=True, figures=False, progress=progress, cases_dir=cdir)
    # The grid's own values, bit for bit, by case.
    point = {c.base_case_id: (float(c.elements["ecc"]), float(c.elements["inc_deg"]), c.separation_km[0])
             for c in cases}
    rows = []
    for r in run.summary_rows:
        cid = r["case_id"]
        base, _, model = cid.partition("@")
        e, i, s = point[base]
        rows.append({"case_id": cid, "ecc": e, "inc_deg": i, "separation_km": s,
                     "model": model or zoo.DEFAULT, "max_error_percent": float(r["max_error_percent"]),
                     "final_error_percent": float(r["final_error_percent"])})
    bases = {}
    for c in cases:
        bases.setdefault(point[c.base_case_id][:2], c)
    errors = _Errors(limits.check_jobs(jobs, cases), scheduler)
    try:
        brk = _breakdowns(rows, bases, models, names, seps, thresholds, float(orbits), errors)
    finally:
        errors.shutdown()
    write_csv(out / "map.csv", COLUMNS, rows)
    write_csv(out / "breakdown.csv", BREAKDOWN_COLUMNS, brk)
    _figures(rows, names, ecc, inc, seps, thresholds, out / "figures")
    from vtxo_validate.maps.page import write_page
    write_page(out / "map.html", rows, brk, names, ecc, inc, seps, thresholds, time.perf_counter() - tic)
    return rows, brk


class _Errors:
    """``max_errors(items, orbits)`` in chunks on the map's workers, one pool
    for every bisection step (a case's numbers do not depend on its chunk)."""

    def __init__(self, jobs, scheduler):
        self.jobs, self.scheduler = jobs, scheduler
        self.ex = self.close = None

    def __call__(self, items, orbits):
        from vtxo_validate.pipeline.engine import BATCH_SIZE
        from vtxo_validate.verdicts.breakdown import max_errors
        size = max(1, min(BATCH_SIZE, math.ceil(len(items) / max(1, self.jobs))))  # every worker busy
        chunks = [items[i:i + size] for i in range(0, len(items), size)]
        if len(chunks) < 2 or (self.jobs <= 1 and not self.scheduler):
            return max_errors(items, orbits)
        if self.ex is None:
            from vtxo_validate.pipeline.executors import make_executor
            self.ex, _, self.close = make_executor(self.jobs, self.scheduler, n_batches=self.jobs)
        if self.ex is None:
            return max_errors(items, orbits)
        return np.concatenate([f.result() for f in [self.ex.submit(max_errors, c, orbits) for c in chunks]])

    def shutdown(self):
        if self.close is not None:
            self.close()


def _breakdowns(rows, bases, specs, names, seps, thresholds, orbits, errors=None):
    """Per (ecc, inc, model, threshold): the bracket on the grid, bisected."""
    from vtxo_validate.verdicts.breakdown import REL_TOL, max_errors
    errors = errors or max_errors
    err = {(r["ecc"], r["inc_deg"], r["model"], r["separation_km"]): r["max_error_percent"] for r in rows}
    spec_of = dict(zip(names, specs))
    items, out = [], []
    for (e, i), base in bases.items():
        for m in names:
            curve = np.array([err[(e, i, m, s)] for s in seps])
            for p in thresholds:
                above = ~(curve <= p)
                row = {"ecc": e, "inc_deg": i, "model": m, "threshold_percent": p, "separation_km": math.nan,
                       "bracket_low_km": math.nan, "bracket_high_km": math.nan, "note": ""}
                if not above.any():
                    row.update(separation_km=seps[-1], bracket_low_km=seps[-1],
                               note=f"at or below the threshold up to {seps[-1]:g} km, the grid's end")
                elif above[0]:
                    row.update(bracket_high_km=seps[0], note=f"above the threshold already at {seps[0]:g} km")
                else:
                    k = int(np.argmax(above))
                    row.update(bracket_low_km=seps[k - 1], bracket_high_km=seps[k])
                    if np.any(~above[k:]):
                        row["note"] = "non-monotone: the error comes back below the threshold further out"
                    items.append((len(out), base, spec_of[m]))
                out.append(row)
    d = np.array([1.0, 0.0, 0.0])
    act = items
    while act:
        mid = [math.sqrt(out[j]["bracket_low_km"] * out[j]["bracket_high_km"]) for j, _, _ in act]
        e = errors([(c, m, d, s) for (_, c, m), s in zip(act, mid)], orbits)
        for (j, _, _), s, v in zip(act, mid, e):
            key = "bracket_low_km" if v <= out[j]["threshold_percent"] else "bracket_high_km"
            out[j][key] = s
        act = [(j, c, m) for j, c, m in act if out[j]["bracket_high_km"] / out[j]["bracket_low_km"] - 1.0 > REL_TOL]
    for j, _, _ in items:
        out[j]["separation_km"] = out[j]["bracket_low_km"]
    return out


def _figures(rows, names, ecc, inc, seps, thresholds, fdir):
    from vtxo_validate.plots import _save, plt
    E = {(r["ecc"], r["inc_deg"], r["model"], r["separation_km"]): r["max_error_percent"] for r in rows}
    ecc_s = sorted(ecc)
    grid = {m: np.array([[[E[(e, i, m, s)] for s in seps] for e in ecc_s] for i in inc]) for m in names}
    finite = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grid.values()] or [np.array([1.0])])
    from matplotlib.colors import ListedColormap, LogNorm
    low, high = scale_range(finite, thresholds)
    norm, heat = LogNorm(vmin=low, vmax=high), ListedColormap(threshold_palette(low, high, thresholds))
    xs = np.array(seps)
    ys = np.arange(len(ecc_s))
    # Cell edges: geometric midpoints along the (log) separation axis,
    # half-way between rows along the eccentricity rows.
    lx = np.log(xs)
    mids = (lx[1:] + lx[:-1]) / 2 if len(xs) > 1 else np.array([])
    half = (lx[1] - lx[0]) / 2 if len(xs) > 1 else math.log(2.0)
    xe = np.exp(np.concatenate([[lx[0] - half], mids, [lx[-1] + half]]))
    ye = np.arange(len(ecc_s) + 1) - 0.5
    for m in names:
        fig, axes = plt.subplots(1, len(inc), figsize=(4.6 * len(inc) + 1.2, 3.8), squeeze=False, layout="constrained")
        for ax, i, g in zip(axes[0], inc, grid[m]):
            pc = ax.pcolormesh(xe, ye, np.where(np.isfinite(g) & (g > 0), g, np.nan), norm=norm, shading="flat",
                               cmap=heat)
            if len(seps) > 1 and len(ecc_s) > 1:
                cs = ax.contour(xs, ys, np.where(np.isfinite(g), g, 1e9), levels=thresholds, colors="w",
                                linewidths=0.8)
                ax.clabel(cs, fmt="%g %%", fontsize=6)
            ax.set_xscale("log")
            ax.set_yticks(ys, distinct_labels(ecc_s))
            ax.set_xlabel("separation (km)")
            ax.set_ylabel("eccentricity" if ax is axes[0][0] else "")
            ax.set_title(f"{m}, inclination {i:g} deg", fontsize=8)
        cb = fig.colorbar(pc, ax=axes[0].tolist(), label="max error over the run (% of separation)")
        cb.set_ticks(sorted(thresholds))
        cb.set_ticklabels([f"{t:g} %" for t in sorted(thresholds)])
        _save(fig, fdir / f"{m}-map.png")
    if len(names) > 1:
        fig, axes = plt.subplots(1, len(inc), figsize=(4.6 * len(inc), 3.8), squeeze=False)
        stack = np.stack([np.where(np.isfinite(grid[m]), grid[m], np.inf) for m in names])  # (M, I, E, S)
        best = np.argmin(stack, axis=0)
        srt = np.sort(stack, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = srt[1] / srt[0]
        from matplotlib.colors import ListedColormap
        cmap = ListedColormap([MODEL_COLOURS[j % len(MODEL_COLOURS)] for j in range(len(names))])
        for ax, k, i in zip(axes[0], range(len(inc)), inc):
            ax.pcolormesh(xe, ye, best[k], cmap=cmap, vmin=-0.5, vmax=len(names) - 0.5, shading="flat")
            for a in range(len(ecc_s)):
                for b, s in enumerate(seps):
                    f = factor[k, a, b]
                    ax.text(s, a, f"x{f:.2g}" if np.isfinite(f) else "-", ha="center", va="center", fontsize=5)
            ax.set_xscale("log")
            ax.set_yticks(ys, distinct_labels(ecc_s))
            ax.set_xlabel("separation (km)")
            ax.set_ylabel("eccentricity")
            ax.set_title(f"best model, inclination {i:g} deg (x: the second best's error over the best's)",
                         fontsize=7)
        handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(j)) for j in range(len(names))]
        fig.legend(handles, names, fontsize=7, loc="lower center", ncol=min(len(names), 4))
        fig.tight_layout(rect=(0, 0.08, 1, 1))
        _save(fig, fdir / "best-model.png")

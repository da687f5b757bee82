"""The breakdown separation: for each orbit and model, the largest
separation at which the model's max error over N orbits stays at or below
a threshold P.

Along a direction d, the case's follower is put at s d from the leader (at
rest relative to it) for separations s on a logarithmic scan, 1 m to
1,000 km at ``SCAN_PER_DECADE`` points a decade; the last scan point at or
below P before the first one above it brackets the crossing, and
bisection (geometric, on the same truth and model) narrows it to 0.1 % of
the separation. The error grows with the separation only approximately: a
scan that goes above P and comes back below it further out is reported as
non-monotone (``monotone`` False, with the first crossing given) rather
than hidden. Directions: ``case`` (the case's own separation), a named axis
of the leader's orbit (``apse``, ``inplane``, ``normal``, ...; see
vtxo_validate.deltav.analysis.named_axes), a vector ``x,y,z`` (ECI), or
``sphere:K`` (K directions spread over the sphere; the minimum over them is
reported).
"""

import dataclasses
import math

import numpy as np

from vtxo_validate.errors import InputError

SCAN_KM = (1e-3, 1e3)
SCAN_PER_DECADE = 8
REL_TOL = 1e-3
COLUMNS = ["case_id", "model", "direction", "threshold_percent", "orbits", "separation_km", "monotone",
           "bracket_low_km", "bracket_high_km", "note"]


def sphere(k):
    """k unit vectors spread over the sphere (a Fibonacci lattice)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = np.pi * (1.0 + 5 ** 0.5) * i
    rr = np.sqrt(1.0 - z * z)
    return np.stack([rr * np.cos(phi), rr * np.sin(phi), z], axis=1)


def directions(case, spec):
    """[(label, unit vector)] for a --direction spec."""
    from vtxo_validate.deltav.analysis import AXIS_NAMES, named_axes
    if spec == "case":
        d = np.asarray(case.separation_km, dtype=float)
        return [("case", d / np.linalg.norm(d))]
    if spec in AXIS_NAMES:
        return [(spec, named_axes(np.array(case.leader_state0_km_kms), case.mu_km3_s2)[spec])]
    if spec.startswith("sphere:"):
        try:
            k = int(spec.split(":", 1)[1])
        except ValueError:
            k = 0
        if not 1 <= k <= 1000:
            raise InputError(f"--direction {spec}: give sphere:K with 1 <= K <= 1000 directions")
        return [(f"sphere:{k}#{j}", v) for j, v in enumerate(sphere(k))]
    try:
        v = np.array([float(x) for x in spec.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.linalg.norm(v) > 0:
        raise InputError(f"--direction {spec!r}: give case, a named axis ({', '.join(AXIS_NAMES)}), a nonzero "
                         "vector x,y,z or sphere:K")
    return [(spec, v / np.linalg.norm(v))]


def _variant(case, model, d, s, orbits):
    from vtxo_validate import models
    from vtxo_validate.cases.variants import model_variant
    sep = tuple(float(x) for x in s * d)
    f0 = tuple(np.array(case.leader_state0_km_kms) + np.concatenate([sep, [0.0, 0.0, 0.0]]))
    c = dataclasses.replace(case, base_id=None, case_id=f"{case.base_case_id}~{s:.9g}", separation_km=sep,
                            relative_velocity_km_s=(0.0, 0.0, 0.0), follower_state0_km_kms=f0, orbits=orbits,
                            duration_s=orbits * case.period_s, error_at=(), final_error_percent=None,
                            max_error_percent=math.inf, file_gate=())
    return model_variant(c, models.get(model).name, spec=model)


def _name(spec):
    from vtxo_validate import models
    return models.get(spec).name


def max_errors(items, orbits):
    """Max error (%) over the run for items [(case, model, direction, s)],
    in batches of the engine's size (memory stays flat; a case's numbers do
    not depend on its batch)."""
    from vtxo_validate.pipeline.engine import BATCH_SIZE, run_batch
    out = []
    for i in range(0, len(items), BATCH_SIZE):
        cases = [_variant(c, m, d, s, orbits) for c, m, d, s in items[i:i + BATCH_SIZE]]
        out += [r["summary"]["max_error_percent"] for r in run_batch(cases)]
    return np.array(out, dtype=float)


#: Bisection steps from a scan bracket (a ratio of 10**(1/SCAN_PER_DECADE))
#: down to REL_TOL: log2(log(1.334) / log(1.001)) = 8.2, so 9.
BISECTION_STEPS = 9
#: Default limit of :func:`work_estimate`'s truth steps: the registry's 14
#: orbits over 4 orbits at one direction are 1.3e6 steps (2.4 s measured),
#: so 1e8 is a few minutes.
MAX_STEPS = 1e8


def work_estimate(cases, models, direction_specs, orbits):
    """(propagations, truth steps) a breakdown takes at most, before it runs:
    every (case, model, direction) scans SCAN points and bisects
    BISECTION_STEPS times, each a run of ``orbits`` orbits at about
    engine._FREE_STEPS_PER_ORBIT steps an orbit (the registry's truth)."""
    from vtxo_validate.pipeline.engine import _FREE_STEPS_PER_ORBIT
    lo_e, hi_e = (math.log10(x) for x in SCAN_KM)
    n_scan = int(round((hi_e - lo_e) * SCAN_PER_DECADE)) + 1
    n_dir = sum(len(directions(c, spec)) for c in cases for spec in direction_specs)
    runs = n_dir * len(models) * (n_scan + BISECTION_STEPS)
    return runs, runs * _FREE_STEPS_PER_ORBIT * orbits


def check_work(cases, models, direction_specs, orbits, max_steps=MAX_STEPS):
    """Refuse, before anything runs, a breakdown whose estimate exceeds ``max_steps``."""
    runs, steps = work_estimate(cases, models, direction_specs, orbits)
    if steps > max_steps:
        raise InputError(f"an estimated {runs:,} runs of {orbits:g} orbits, {steps:.3g} truth integrator "
                         f"steps in all, exceed the limit of {max_steps:.3g}; give fewer cases, models or "
                         "directions (a smaller sphere:K), fewer --orbits, or raise the limit with --max-steps")
    return runs, steps


def breakdown(cases, models, direction_specs, threshold, orbits, max_steps=MAX_STEPS):
    """Rows of breakdown.csv and the scans {(case_id, model, label): (s, err)};
    ``models`` are names or "module:attribute" specs."""
    def real(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
    if not (real(threshold) and threshold > 0):
        raise InputError(f"--threshold-percent {threshold!r}: give a positive number")
    if not (real(orbits) and 0 < orbits <= 100):
        raise InputError(f"--orbits {orbits!r}: give a number of orbits in (0, 100]")
    if not (real(max_steps) and max_steps > 0):
        raise InputError(f"--max-steps {max_steps!r}: give a positive number")
    check_work(cases, models, direction_specs, orbits, max_steps)
    lo_e, hi_e = (math.log10(x) for x in SCAN_KM)
    scan = np.logspace(lo_e, hi_e, int(round((hi_e - lo_e) * SCAN_PER_DECADE)) + 1)
    items = [(c, m, lab, d) for c in cases for m in models for spec in direction_specs
             for lab, d in directions(c, spec)]
    errs = max_errors([(c, m, d, s) for c, m, lab, d in items for s in scan], orbits).reshape(len(items), len(scan))
    scans, state = {}, []
    for (c, m, lab, _d), e in zip(items, errs):
        scans[(c.base_case_id, _name(m), lab)] = (scan, e)
        above = ~(e <= threshold)  # NaN (diverged) counts as above
        if not above.any():
            state.append((None, None, True, f"at or below the threshold up to {scan[-1]:g} km"))
            continue
        k = int(np.argmax(above))
        if k == 0:
            state.append((None, None, True, f"above the threshold already at {scan[0]:g} km"))
            continue
        monotone = not np.any(~above[k:])
        state.append((scan[k - 1], scan[k], monotone, "" if monotone else
                      "non-monotone: the error comes back below the threshold further out; the first crossing"))
    lo = np.array([s[0] if s[0] is not None else np.nan for s in state])
    hi = np.array([s[1] if s[1] is not None else np.nan for s in state])
    live = np.isfinite(lo)
    while np.any(live & (hi / lo - 1.0 > REL_TOL)):
        act = np.nonzero(live & (hi / lo - 1.0 > REL_TOL))[0]
        mid = np.sqrt(lo[act] * hi[act])
        e = max_errors([(items[i][0], items[i][1], items[i][3], s) for i, s in zip(act, mid)], orbits)
        ok = e <= threshold
        lo[act[ok]] = mid[ok]
        hi[act[~ok]] = mid[~ok]
    rows = []
    for i, (c, m, lab, _d) in enumerate(items):
        _, _, monotone, note = state[i]
        rows.append({"case_id": c.base_case_id, "model": _name(m), "direction": lab, "threshold_percent": threshold,
                     "orbits": orbits, "separation_km": lo[i], "monotone": monotone, "bracket_low_km": lo[i],
                     "bracket_high_km": hi[i], "note": note})
    # A sphere sample reports its minimum over the directions (a finite
    # separation below any NaN one: none found is not a smaller limit).
    out, best = [], {}
    for r in rows:
        if not r["direction"].startswith("sphere:"):
            out.append(r)
            continue
        spec, j = r["direction"].split("#")
        key = (r["case_id"], r["model"], spec)
        if key not in best:
            best[key] = len(out)
            out.append(None)
        cur = out[best[key]]
        s = r["separation_km"]
        if cur is None or (np.isfinite(s) and not s >= cur["separation_km"]):
            v = sphere(int(spec.split(":")[1]))[int(j)]
            out[best[key]] = dict(r, direction=f"{spec} (min at {v[0]:.3f},{v[1]:.3f},{v[2]:.3f})")
    return out, scans

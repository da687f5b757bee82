"""One checked document to its cases: each ``[[orbit]]``'s size and angles,
the follower's state, the duration and grid, resolved into :class:`Case`."""

import math

import numpy as np

from vtxo_validate.cases.checker import BOUNDS, Checker
from vtxo_validate.cases.environment import span_problems
from vtxo_validate.cases.schema import (
    ANGLE_KEYS,
    DRAG_FLOOR_KM,
    MAX_SAMPLES,
    MIN_DURATION_S,
    NAME_RE,
    ORBIT_KEYS,
    TEMPLATE,
    Case,
    backend_lib,
)
from vtxo_validate.cases.settings import doc_settings
from vtxo_validate.cases.variants import model_variant, refused
from vtxo_validate.constants import R_EARTH_EQ_km
from vtxo_validate.orbital.kepler import elements_to_state, period_s, semi_major_axis


def follower_problem(state, mu):
    """Why the follower's initial state cannot be propagated, or None: inside
    the Earth, unbound, or on an orbit whose perigee is inside the Earth."""
    r, v = np.asarray(state[:3]), np.asarray(state[3:])
    rn = float(np.linalg.norm(r))
    if rn <= R_EARTH_EQ_km:
        return f"the FollowerSat starts {rn:.1f} km from the Earth's centre, inside the Earth"
    a = float(semi_major_axis(r, v, mu))
    if not a > 0.0:  # vis-viva: negative (or infinite) for an unbound state
        return "the FollowerSat starts on an unbound (parabolic or hyperbolic) orbit"
    h = np.cross(r, v)
    e = math.sqrt(max(0.0, 1.0 - float(h @ h) / (mu * a)))
    if a * (1.0 - e) <= R_EARTH_EQ_km:
        return f"the FollowerSat's perigee radius {a * (1.0 - e):.1f} km is inside the Earth"
    return None


def orbit_size(chk, ot, where):
    """(sma_km, ecc) of an orbit table, checked: either pair of keys, a bound
    orbit, a perigee above the Earth; None for what is bad."""
    has_ae = ("sma_km" in ot) or ("ecc" in ot)
    has_pa = ("perigee_radius_km" in ot) or ("apogee_radius_km" in ot)
    sma = ecc = None
    if has_ae and has_pa:
        chk.bad(where, "gives both sma_km/ecc and perigee_radius_km/apogee_radius_km",
                "keep one pair")
    elif has_pa:
        rp = chk.number(ot, "perigee_radius_km", where, positive=True)
        ra = chk.number(ot, "apogee_radius_km", where, positive=True)
        if rp is not None and ra is not None:
            if ra < rp:
                chk.bad(f"{where}.apogee_radius_km", f"apogee {ra} km is below perigee {rp} km",
                        "swap the two values")
            else:
                sma, ecc = 0.5 * (rp + ra), (ra - rp) / (ra + rp)
    elif has_ae:
        sma = chk.number(ot, "sma_km", where, positive=True)
        ecc = chk.number(ot, "ecc", where, nonneg=True)
        if ecc is not None and ecc >= 1.0:
            chk.bad(f"{where}.ecc", f"ecc = {ecc} is not an ellipse",
                    "give 0 <= ecc < 1 (the harness models bound orbits only)")
            ecc = None
    else:
        chk.bad(where, "no orbit size", "add perigee_radius_km + apogee_radius_km, or sma_km + ecc")
    if sma is not None and ecc is not None:
        rp = sma * (1.0 - ecc)
        if rp <= R_EARTH_EQ_km:
            key = "perigee_radius_km" if has_pa else "sma_km"
            chk.bad(f"{where}.{key}", f"perigee radius {rp:.1f} km is inside the Earth "
                    f"(equatorial radius {R_EARTH_EQ_km} km)",
                    "raise the perigee (radii are from the Earth's centre, not altitudes)")
            sma = None
    return sma, ecc


def doc_cases(path, sha, doc, suffix="", given=()):
    """Check one (sweep-expanded) document and resolve its cases: (cases,
    problems), a model's refusal of a case among the problems."""
    cases, problems, by_model = doc_cases_refused(path, sha, doc, suffix, given)
    return cases, problems + [line for lines in by_model.values() for line in lines]


def doc_cases_refused(path, sha, doc, suffix="", given=()):
    """(cases, problems, {model: its refusals}) of one document: the
    cases no model refuses, the document's problems, and each model's
    refusal apart (a dispersed draw that one model refuses leaves that
    model's statistics only)."""
    chk = Checker(path)
    st = doc_settings(chk, doc)
    family, desc, analysis, perturbations = st["family"], st["desc"], st["analysis"], st["perturbations"]
    sep, relv, kp, kd, orbits, step, mu = (st[k] for k in ("sep", "relv", "kp", "kd", "orbits", "step", "mu"))
    thr, final_thr, base_tol, at = st["thr"], st["final_thr"], st["base_tol"], st["at"]
    backend, epoch, forces, props = st["backend"], st["epoch"], st["forces"], st["props"]

    orbit_tables = doc.get("orbit")
    if orbit_tables is None:
        chk.bad("orbit", "no [[orbit]] table", f"add at least one, e.g.\n{TEMPLATE[TEMPLATE.index('[[orbit]]'):]}")
        orbit_tables = []
    elif not isinstance(orbit_tables, list):
        chk.bad("orbit", "must be an array of tables", "write each orbit as `[[orbit]]`")
        orbit_tables = []

    cases, names = [], set()
    for k, ot in enumerate(orbit_tables):
        where = f"orbit[{k}]"
        if not isinstance(ot, dict):
            chk.bad(where, f"expected a table, got {ot!r}", "write each orbit as an `[[orbit]]` table of keys")
            continue
        name = ot.get("name")
        if name is None:
            chk.bad(f"{where}.name", "missing", 'add `name = "<orbit name>"`')
        elif not isinstance(name, str) or not NAME_RE.fullmatch(name):
            chk.bad(f"{where}.name", f"{name!r} is not a valid name",
                    "use lower-case letters, digits, '-', '_' or '.'")
            name = None
        elif name in names:
            chk.bad(f"{where}.name", f"orbit name {name!r} appears twice", "give each orbit its own name")
        else:
            names.add(name)
        if name and suffix:
            name = f"{name}-{suffix}"
        if name:
            where = f"orbit[{k}] ({name})"
        chk.unknown(ot, ORBIT_KEYS, where)
        sma, ecc = orbit_size(chk, ot, where)
        hill = BOUNDS["apogee_radius_km"][0]
        if sma is not None and ecc is not None and sma * (1.0 + ecc) > hill:
            # sma_km alone is bounded by the Hill sphere, but its apogee can lie beyond it.
            chk.bad(f"{where}.ecc", f"the apogee radius sma_km (1 + ecc) = {sma * (1.0 + ecc):.4g} km is beyond "
                    f"{hill:.3g} km, {BOUNDS['apogee_radius_km'][1]}", "lower sma_km or ecc")
            continue
        ceiling = backend_lib(backend).DRAG_CEILING_KM if backend != "encke" else None
        if forces and dict(forces).get("drag") and sma is not None and ecc is not None \
                and sma * (1.0 - ecc) - R_EARTH_EQ_km < DRAG_FLOOR_KM:
            chk.bad("truth.drag", f"orbit {ot.get('name')!r} has its perigee {sma * (1.0 - ecc) - R_EARTH_EQ_km:.0f} "
                    f"km above the ground, below the {DRAG_FLOOR_KM:.0f} km entry interface: it re-enters, and the "
                    "drag truth would integrate the fall", "raise the perigee, or switch drag off")
            continue
        if forces and dict(forces).get("drag") and sma is not None and ecc is not None \
                and sma * (1.0 - ecc) - R_EARTH_EQ_km > ceiling:
            chk.bad("truth.drag", f"orbit {ot.get('name')!r} never comes below {ceiling:.0f} km altitude "
                    f"(perigee {sma * (1.0 - ecc) - R_EARTH_EQ_km:.0f} km), where the {backend} atmosphere stops",
                    "switch drag off for this family, or lower the perigee")
        ang = [chk.number(ot, key, where) for key in ANGLE_KEYS]
        ang_ok = all(a is not None for a in ang)
        if ang_ok and not 0.0 <= ang[0] <= 180.0:
            chk.bad(f"{where}.inc_deg", f"{ang[0]} is outside [0, 180]", "give 0 <= inc_deg <= 180")
            ang_ok = False
        case_thr = chk.number(ot, "max_error_percent", where, required=False, default=thr,
                              positive=True)
        ready = (name and family and sma is not None and ecc is not None and ang_ok
                 and sep is not None and relv is not None and orbits is not None
                 and step is not None and mu is not None and case_thr is not None)
        if not ready:
            continue
        inc, raan, aop, ta = (math.radians(a) for a in ang)
        leader = elements_to_state(sma, ecc, inc, raan, aop, ta, mu)
        follower = leader + np.concatenate([sep, relv])
        bad_f = follower_problem(follower, mu)
        if bad_f:
            chk.bad("formation.separation_km", f"{bad_f} on orbit {name}",
                    "give a separation (and relative velocity) that keeps the FollowerSat on a bound orbit "
                    "above the Earth")
            continue
        per = float(period_s(leader, mu))
        duration = orbits * per
        if duration < MIN_DURATION_S:
            chk.bad("run.orbits", f"{orbits:g} orbits of {name} last {duration:.3g} s, less than "
                    f"{MIN_DURATION_S:g} s: no truth integrates that", "give a run of at least a second")
            continue
        if backend != "encke" and epoch is not None:
            span = span_problems(epoch, duration, backend, dict(forces).get("drag"))
            for key, problem, fix in span:
                chk.bad(key, f"{problem} (orbit {name}, {orbits:g} orbits)", fix)
            if span:
                continue
        if duration / step + 2 > MAX_SAMPLES:
            chk.bad("run.sample_step_s", f"{duration / step:.0f} samples over {orbits} orbits of "
                    f"{name} is more than {MAX_SAMPLES}", "raise sample_step_s or lower orbits")
            continue
        if analysis is not None:  # the analyses' own grid: the run, and the window search around an apogee
            a_step = analysis["sample_step_s"]
            n_a = max(duration, 2.0 * analysis["search_h"] * 3600.0 + analysis["window_h"] * 3600.0) / a_step
            if n_a + 2 > MAX_SAMPLES:
                chk.bad("analysis.sample_step_s", f"{n_a:.3g} samples of the analyses' grid over {orbits:g} orbits "
                        f"of {name} (or its window search) are more than {MAX_SAMPLES}",
                        "raise analysis.sample_step_s (default 10 s), or lower run.orbits, search_h or window_h")
                continue
        error_at = []
        for t_at, o_at, m_at, w_at in at:
            t_at = o_at * per if t_at is None else t_at
            if t_at > duration * (1 + 1e-12):
                chk.bad(f"{w_at}", f"time {t_at:.1f} s is past the run's end ({duration:.1f} s for "
                        f"{name})", "give a time within run.orbits")
            else:
                error_at.append((float(min(t_at, duration)), m_at))
        elements = {k: ot[k] for k in ot if k != "name"}
        elements.update(sma_km=sma, ecc=ecc)
        cases.append(Case(
            case_id=f"{family}-{name}", family=family, orbit=name,
            description=str(ot.get("description", desc)), source_file=str(path),
            source_sha256=sha, elements=elements, mu_km3_s2=mu,
            leader_state0_km_kms=tuple(float(x) for x in leader),
            follower_state0_km_kms=tuple(float(x) for x in follower),
            separation_km=sep, relative_velocity_km_s=relv, orbits=orbits, period_s=per,
            duration_s=duration, sample_step_s=step, kp_s2=kp, kd_s=kd,
            max_error_percent=case_thr, final_error_percent=final_thr, error_at=tuple(error_at),
            baseline_tolerance_percent=base_tol, sweep=tuple(given), analysis=analysis,
            perturbations=perturbations, truth_backend=backend, epoch_utc=epoch,
            forces=tuple(sorted(dict(forces).items())),
            leader_props=tuple(sorted(props.get("leader", {}).items())),
            follower_props=tuple(sorted(props.get("follower", {}).items())),
            model_settings=st["model_settings"], file_gate=(case_thr, final_thr, st["kind"]),
            gate_percentile=st["percentile"], gate_confidence=st["confidence"], gate_kind=st["kind"],
            gate_covariance=st["covariance"]))
    if st["model_settings"] and analysis is None:
        cases = [model_variant(c, name, opts, gate, spec) for c in cases
                 for name, opts, gate, spec in st["model_settings"]]
        if not chk.problems:
            bad = refused(cases)
            by_model = {}
            for k in sorted(bad):
                by_model.setdefault(cases[k].model, []).append(f"{path}: {bad[k][0]}: {bad[k][1]}; {bad[k][2]}")
            cases = [c for k, c in enumerate(cases) if k not in bad]
            return cases, chk.problems, by_model
    return cases, chk.problems, {}

"""A case document's shared settings: formation, control, run, gate (with its
statistical gate) and analysis, checked."""

import numpy as np

from vtxo_validate.cases.checker import MAX_GAIN
from vtxo_validate.cases.environment import truth_settings
from vtxo_validate.cases.schema import (
    ANALYSIS_DEFAULTS,
    AT_KEYS,
    MIN_WINDOW_SAMPLES,
    NAME_RE,
    PERTURBATIONS,
    SECTION_KEYS,
    TOP_KEYS,
    backend_lib,
)
from vtxo_validate.cases.variants import resolve_models
from vtxo_validate.constants import MU_EARTH_km3_s2


def gate_at(chk, gate):
    """[[gate.at]] entries as [(t_s or None, orbits or None, threshold)]."""
    at = gate.get("at", [])
    if not isinstance(at, list):
        chk.bad("gate.at", "must be an array of tables", "write each as `[[gate.at]]` with t_s or orbits")
        return []
    out = []
    for k, tab in enumerate(at):
        where = f"gate.at[{k}]"
        if not isinstance(tab, dict):
            chk.bad(where, "must be a table", "write `{t_s = 3600.0, max_error_percent = 1.0}`")
            continue
        chk.unknown(tab, AT_KEYS, where)
        if ("t_s" in tab) == ("orbits" in tab):
            chk.bad(where, "needs exactly one of t_s and orbits", "give the time as t_s or as orbits")
            continue
        t = chk.number(tab, "t_s", where, required=False, nonneg=True)
        o = chk.number(tab, "orbits", where, required=False, nonneg=True)
        m = chk.number(tab, "max_error_percent", where, positive=True)
        if (t is not None or o is not None) and m is not None:
            out.append((t, o, m, where))
    return out




def analysis_settings(chk, doc):
    """The [analysis] table with defaults filled in, or None when absent."""
    if "analysis" not in doc:
        return None
    a = doc["analysis"] if isinstance(doc["analysis"], dict) else {}
    out = dict(ANALYSIS_DEFAULTS)
    for k in ("focal_m", "window_h", "sample_step_s"):
        v = chk.number(a, k, "analysis", required=False, default=ANALYSIS_DEFAULTS[k], positive=True)
        out[k] = ANALYSIS_DEFAULTS[k] if v is None else v
    v = chk.number(a, "search_h", "analysis", required=False, default=ANALYSIS_DEFAULTS["search_h"],
                   nonneg=True)
    out["search_h"] = ANALYSIS_DEFAULTS["search_h"] if v is None else v
    if out["sample_step_s"] > out["window_h"] * 3600.0 / MIN_WINDOW_SAMPLES:
        chk.bad("analysis.sample_step_s", f"{out['sample_step_s']:g} s gives fewer than {MIN_WINDOW_SAMPLES} samples "
                f"in the {out['window_h']:g} h window, too few for its Delta-V integrals",
                f"give at most {out['window_h'] * 3600.0 / MIN_WINDOW_SAMPLES:g} s (default 10 s)")
    ap = a.get("apogee", ANALYSIS_DEFAULTS["apogee"])
    if isinstance(ap, bool) or not isinstance(ap, int) or ap < 1:
        chk.bad("analysis.apogee", f"expected a whole number >= 1, got {ap!r}",
                "give which apogee of the run the windows centre on, e.g. `apogee = 2`")
    else:
        out["apogee"] = ap
    return out



def gain_problems(kp, kd):
    """[(key, problem)] of a PD law u = -Kd delta' - Kp delta (3x3 row-major
    tuples): free drift (both zero) is none; otherwise each gain's
    symmetric part must be positive definite and the loop delta'' = -Kd
    delta' - Kp delta asymptotically stable (every eigenvalue of [[0, I],
    [-Kp, -Kd]] in the left half-plane). The gravity gradient, at most
    2 mu/r^3 = 2.7e-6 s^-2 at a 300 km perigee, is left out of the check."""
    P, D = np.reshape(np.asarray(kp, float), (3, 3)), np.reshape(np.asarray(kd, float), (3, 3))
    if not (P.any() or D.any()):
        return []
    out = []
    for key, K in (("control.kp_s2", P), ("control.kd_s", D)):
        if np.max(np.abs(K)) > MAX_GAIN:
            out.append((key, f"has an entry of {np.max(np.abs(K)):.3g}, above {MAX_GAIN:.0e} (a pole faster than "
                        "a microsecond; the paper's gains are 1)"))
            continue
        lam = np.linalg.eigvalsh(0.5 * (K + K.T))
        if not lam.min() > 0:
            out.append((key, f"is not positive definite (its symmetric part's smallest eigenvalue is "
                        f"{lam.min():.3g}), so the PD loop does not hold the formation"))
    if not out:
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [-P, -D]])
        re = float(np.max(np.linalg.eigvals(A).real))
        if not re < 0:
            out.append(("control", f"the PD loop is not stable (a closed-loop pole at real part {re:.3g} s^-1)"))
    return out


def doc_settings(chk, doc):
    """The settings a document shares across its orbits, checked (None where bad)."""
    chk.unknown(doc, TOP_KEYS, "")
    for sec, keys in SECTION_KEYS.items():
        if sec in doc:
            if not isinstance(doc[sec], dict):
                chk.bad(sec, "must be a table", f"write it as `[{sec}]`")
                doc[sec] = {}
            chk.unknown(doc[sec], keys, sec)
    family = doc.get("family")
    if family is None:
        chk.bad("family", "missing", 'add `family = "<name>"` at the top of the file')
    elif not isinstance(family, str) or not NAME_RE.fullmatch(family):
        chk.bad("family", f"{family!r} is not a valid name",
                "use lower-case letters, digits, '-', '_' or '.'")
        family = None
    desc = doc.get("description", "")
    analysis = analysis_settings(chk, doc)
    backend, epoch, forces, props = truth_settings(chk, doc)
    perturbations = ()
    pert = doc.get("truth", {}).get("perturbations", []) if isinstance(doc.get("truth", {}), dict) else []
    if not isinstance(pert, list) or any(p not in PERTURBATIONS for p in pert):
        chk.bad("truth.perturbations", f"{pert!r} is not a list of known perturbations",
                f"give a list drawn from {list(PERTURBATIONS)}, e.g. `perturbations = [\"j2\"]`")
    else:
        perturbations = tuple(dict.fromkeys(pert))
    form = doc.get("formation", {})
    if "formation" not in doc and analysis is None:
        chk.bad("formation", "missing", "add a [formation] table with separation_km = [x, y, z]")
    if analysis is not None and "formation" not in doc:
        # An analysis family's R_ref: the focal length along the orbit normal
        # of an equatorial orbit (the analyses set their own axes).
        form = {"separation_km": [0.0, 0.0, analysis["focal_m"] / 1000.0]}
    sep = chk.vector3(form, "separation_km", "formation")
    if sep is not None and not any(sep):
        chk.bad("formation.separation_km", "zero separation: the error percent is undefined",
                "give a nonzero follower-minus-leader vector in km, e.g. [0.1, 0.0, 0.0]")
        sep = None
    relv = chk.vector3(form, "relative_velocity_km_s", "formation", required=False,
                       default=(0.0, 0.0, 0.0))
    ctl = doc.get("control", {})
    kp, kd = chk.gain(ctl, "kp_s2"), chk.gain(ctl, "kd_s")
    for key, problem in gain_problems(kp, kd):
        chk.bad(key, problem, "give positive gains (a scalar > 0 times I, three positive diagonal values, or a "
                "positive definite 3x3 matrix), e.g. the paper's kp_s2 = 1.0 and kd_s = 1.0, or remove [control] "
                "for free drift")
    run = doc.get("run", {})
    if "run" not in doc:
        chk.bad("run", "missing", "add a [run] table with orbits and sample_step_s")
    orbits = chk.number(run, "orbits", "run", positive=True)
    step = chk.number(run, "sample_step_s", "run", positive=True)
    mu = chk.number(run, "mu_km3_s2", "run", required=False, default=MU_EARTH_km3_s2, positive=True)
    if backend in ("satkit", "gmat"):
        gm = backend_lib(backend).GM_km3_s2
        if "mu_km3_s2" in run:
            chk.bad("run.mu_km3_s2", f"the {backend} backend uses its gravity model's GM "
                    f"({gm} km^3/s^2) and takes no other",
                    "remove run.mu_km3_s2 (the model under test uses the same GM)")
        mu = gm
    gate = doc.get("gate", {})
    if "gate" not in doc and analysis is None:
        chk.bad("gate", "missing", "add a [gate] table with max_error_percent")
    if analysis is not None and "max_error_percent" not in gate:
        gate = dict(gate, max_error_percent=100.0)  # analysis families are not gated
    thr = chk.number(gate, "max_error_percent", "gate", positive=True)
    final_thr = chk.number(gate, "final_error_percent", "gate", required=False, positive=True)
    base_tol = chk.number(gate, "baseline_tolerance_percent", "gate", required=False, positive=True)
    at = gate_at(chk, gate)
    pct, conf = gate_statistics(chk, gate)
    kind = chk.gate_kind(gate, "gate")
    covariance = gate_covariance(chk, gate)
    if backend == "gmat" and (any(kp) or any(kd)):
        chk.bad("control", "the gmat backend cannot fly the PD loop (GMAT's thrust is fixed arcs or "
                "impulses, not feedback)", 'remove [control], or use backend = "satkit" or "encke"')
    elif backend == "satkit" and (any(kp) or any(kd)) and analysis is None:
        chk.bad("control", "the satkit backend flies the PD loop in `vtxo-validate analyze environment` only "
                "(sampled at 1 Hz, two satkit calls a second: a four-orbit controlled run would take minutes)",
                'add an [analysis] table (an analysis family), or use backend = "encke" for a controlled case')
    if backend != "encke" and perturbations:
        chk.bad("truth.perturbations", f"is the encke backend's J2; the {backend} backend sets its field with "
                "gravity_model/gravity_degree/gravity_order", "remove perturbations (e.g. gravity_degree = 2)")
    model_settings = () if analysis is not None else tuple(resolve_models(chk, doc, any(kp) or any(kd), backend))
    return dict(family=family, desc=desc, analysis=analysis, perturbations=perturbations, sep=sep, relv=relv,
                kp=kp, kd=kd, orbits=orbits, step=step, mu=mu, thr=thr, final_thr=final_thr, base_tol=base_tol,
                at=at, backend=backend, epoch=epoch, forces=forces, props=props, model_settings=model_settings,
                percentile=pct, confidence=conf, kind=kind, covariance=covariance)


#: [gate.covariance]'s keys: the NEES test's confidence, the largest ratio
#: of the truth's spread to the model's along any axis, and the orbits left
#: out at the start.
COVARIANCE_KEYS = ("nees_confidence", "max_eigen_ratio", "from_orbit")


def gate_covariance(chk, gate):
    """[gate.covariance]: ((key, value), ...) sorted, or () without it.
    ``nees_confidence`` (0 < c < 1): the draws' average NEES inside its
    two-sided chi-square bounds at that confidence at no fewer than that
    share of the epochs; ``max_eigen_ratio`` (> 1): every eigenvalue of
    P^-1 S within [1/r, r]; ``from_orbit`` (>= 0, default 0): epochs before
    it are left out. At least one of the first two."""
    cov = gate.get("covariance") if isinstance(gate, dict) else None
    if cov is None:
        return ()
    if not isinstance(cov, dict):
        chk.bad("gate.covariance", f"must be a table, got {type(cov).__name__}",
                "write [gate.covariance] with nees_confidence = 0.95 and/or max_eigen_ratio = 2.0")
        return ()
    for k in cov:
        if k not in COVARIANCE_KEYS:
            chk.bad(f"gate.covariance.{k}", "unknown key", f"use one of {', '.join(COVARIANCE_KEYS)}")
    out = {}
    c = chk.number(cov, "nees_confidence", "gate.covariance", required=False, positive=True, example=0.95)
    if c is not None and not c < 1.0:
        chk.bad("gate.covariance.nees_confidence", f"must be below 1, got {c:g}", "give e.g. 0.95")
    elif c is not None:
        out["nees_confidence"] = float(c)
    r = chk.number(cov, "max_eigen_ratio", "gate.covariance", required=False, positive=True, example=2.0)
    if r is not None and not r > 1.0:
        chk.bad("gate.covariance.max_eigen_ratio", f"must exceed 1, got {r:g}", "give e.g. 2.0")
    elif r is not None:
        out["max_eigen_ratio"] = float(r)
    f = chk.number(cov, "from_orbit", "gate.covariance", required=False, nonneg=True)
    if f is not None:
        out["from_orbit"] = float(f)
    if not ({"nees_confidence", "max_eigen_ratio"} & set(out)) and not chk.problems:
        chk.bad("gate.covariance", "sets neither test", "add nees_confidence = 0.95 and/or max_eigen_ratio = 2.0")
    return tuple(sorted(out.items()))


def gate_statistics(chk, gate):
    """[gate] percentile (0 < p <= 100) and confidence (0 < c < 1, with a
    percentile): the family's statistical gate, or (None, None)."""
    pct = chk.number(gate, "percentile", "gate", required=False, positive=True) if isinstance(gate, dict) else None
    conf = chk.number(gate, "confidence", "gate", required=False, positive=True) if isinstance(gate, dict) else None
    if pct is not None and pct > 100.0:
        chk.bad("gate.percentile", f"must be at most 100, got {pct:g}", "give e.g. `percentile = 99`")
        pct = None
    if conf is not None and conf >= 1.0:
        chk.bad("gate.confidence", f"must be below 1, got {conf:g}", "give e.g. `confidence = 0.95`")
        conf = None
    if conf is not None and pct is None and "percentile" not in gate:
        chk.bad("gate.confidence", "a confidence needs a percentile", "add e.g. `percentile = 99` to [gate]")
        conf = None
    return pct, conf

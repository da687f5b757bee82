"""The real-environment keys: ``[truth]`` (backend, epoch_utc, the force
model), ``[leader]`` and ``[follower]`` (the spacecraft), and the checks of
an epoch and a run's span against the backends' data."""

import difflib

from vtxo_validate.cases.schema import BACKENDS, SPACECRAFT_DEFAULTS, backend_lib


def check_epoch(epoch, backend):
    """(normalised epoch or None, problem or None, fix) of an ISO 8601 UTC
    epoch for a real-environment backend: one spelling for every equal
    instant (3.11's fromisoformat also takes the basic "20260320T000000Z",
    which the backends' parsers do not), within the backend's ephemeris."""
    import datetime as dt
    if not isinstance(epoch, str):
        return None, f"expected an ISO 8601 UTC string, got {epoch!r}", \
            'write e.g. epoch_utc = "2026-03-20T00:00:00Z" (quoted)'
    try:
        when = dt.datetime.fromisoformat(epoch.replace("Z", "+00:00"))
        if when.tzinfo is None or when.utcoffset() != dt.timedelta(0):
            raise ValueError("not UTC")
    except ValueError:
        return None, f"{epoch!r} is not an ISO 8601 UTC time", 'write e.g. "2026-03-20T00:00:00Z"'
    epoch = when.strftime("%Y-%m-%dT%H:%M:%S") + (f".{when.microsecond:06d}" if when.microsecond else "") + "Z"
    years = backend_lib(backend).EPHEMERIS_YEARS
    if not years[0] <= when.year < years[1]:
        return None, f"{epoch} is outside the {backend} ephemeris's span ({years[0]}-{years[1]})", \
            "give an epoch within it"
    return epoch, None, None

def span_problems(epoch, duration_s, backend, drag):
    """[(key, problem, fix)] of a real-environment run from ``epoch`` (as
    :func:`check_epoch` normalises it) over ``duration_s``: its end within
    the backend's ephemeris and, with drag on satkit, every day of it within
    the space-weather table (past its last row NRLMSISE-00 would fly on the
    row held, a flux nobody measured or predicted)."""
    import datetime as dt
    start = dt.datetime.fromisoformat(epoch.replace("Z", "+00:00"))
    try:
        end = start + dt.timedelta(seconds=float(duration_s))
    except OverflowError:
        end = dt.datetime.max.replace(tzinfo=dt.UTC)
    out = []
    years = backend_lib(backend).EPHEMERIS_YEARS
    if end.year >= years[1]:
        out.append(("run.orbits", f"the run ends {end:%Y-%m-%d}, past the {backend} ephemeris's span "
                    f"({years[0]}-{years[1]})", "give an earlier epoch_utc or fewer orbits"))
    if drag and backend == "satkit":
        first, last = backend_lib(backend).space_weather_span()
        if f"{start:%Y-%m-%d}" < first:
            out.append(("truth.drag", f"the run starts {start:%Y-%m-%d}, before the space-weather table ({first} to "
                        f"{last}): NRLMSISE-00 would fly on a made-up flux",
                        "switch drag off or give a later epoch_utc"))
        elif f"{end:%Y-%m-%d}" > last:
            out.append(("truth.drag", f"the run ends {end:%Y-%m-%d}, past the space-weather table ({first} to "
                        f"{last}): NRLMSISE-00 would fly on its last row held",
                        "switch drag off, give an earlier epoch_utc or fewer orbits"))
    return out


def truth_settings(chk, doc):
    """(backend, epoch_utc, forces, {"leader": props, "follower": props}) of
    [truth], [leader] and [follower], checked; every problem reported."""
    tab = doc.get("truth", {}) if isinstance(doc.get("truth", {}), dict) else {}
    backend = tab.get("backend", "encke")
    if backend not in BACKENDS:
        chk.bad("truth.backend", f"unknown backend {backend!r}", f"use one of {', '.join(BACKENDS)}")
        return "encke", None, (), {}
    sat_keys = [k for k in ("epoch_utc", "gravity_model", "gravity_degree", "gravity_order", "sun", "moon",
                            "srp", "drag") if k in tab]
    if backend == "encke":
        for k in sat_keys:
            chk.bad(f"truth.{k}", "is a setting of the satkit backend; the encke truth is a point-mass Earth "
                    "(with [truth] perturbations = [\"j2\"])", 'add backend = "satkit" or remove the key')
        for sec in ("leader", "follower"):
            if sec in doc:
                chk.bad(sec, "spacecraft properties are used by the satkit backend only (the encke truth "
                        "has no radiation pressure or drag)", f'add [truth] backend = "satkit" or remove [{sec}]')
        return "encke", None, (), {}
    if backend == "gmat":
        from truth import gmat_backend as lib
        ok, why = lib.available()
        if not ok:
            chk.bad("truth.backend", "GMAT is not available", why)
            return "encke", None, (), {}
        models = lib.GRAVITY_MODELS  # name -> highest degree
        default_model = "EGM96"
    else:
        from truth import satkit_backend as lib
        if not lib.available():
            chk.bad("truth.backend", "the satkit backend needs satkit, satkit-data and astropy-iers-data, which "
                    "are not installed", "python3 -m pip install satkit satkit-data astropy-iers-data "
                    "(dependencies of vtxo-validate: reinstall it)")
            return "encke", None, (), {}
        models = {m: lib.MAX_DEGREE for m in lib.GRAVITY_MODELS}
        default_model = "EGM2008"
    epoch = tab.get("epoch_utc")
    if epoch is None:
        chk.bad("truth.epoch_utc", "missing (the satkit backend needs the date: Sun, Moon, Earth rotation)",
                'add e.g. epoch_utc = "2026-03-20T00:00:00Z"')
    else:
        epoch, problem, fix = check_epoch(epoch, backend)
        if problem:
            chk.bad("truth.epoch_utc", problem, fix)
    model = tab.get("gravity_model", default_model)
    if not isinstance(model, str) or model not in models:
        near = difflib.get_close_matches(str(model), list(models), n=1)
        chk.bad("truth.gravity_model", f"unknown gravity model {model!r} for the {backend} backend",
                f"use one of {', '.join(models)}" + (f" (did you mean {near[0]!r}?)" if near else ""))
        model = default_model
    max_degree = models[model]
    forces = {"gravity_model": model}
    for k, default in (("gravity_degree", 8), ("gravity_order", None)):
        v = tab.get(k, forces.get("gravity_degree") if default is None else default)
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= max_degree:
            chk.bad(f"truth.{k}", f"expected a whole number 0 to {max_degree} ({model} on {backend}), got {v!r}",
                    f"give e.g. {k} = 8 (0 is a point-mass Earth)")
            v = 0
        forces[k] = v
    if forces["gravity_order"] > forces["gravity_degree"]:
        chk.bad("truth.gravity_order", f"order {forces['gravity_order']} exceeds degree {forces['gravity_degree']}",
                "give an order at most the degree")
    for k in ("sun", "moon", "srp", "drag"):
        v = tab.get(k, False)
        if not isinstance(v, bool):
            chk.bad(f"truth.{k}", f"expected true or false, got {v!r}", f"write {k} = true or {k} = false")
            v = False
        forces[k] = v
    if forces["drag"] and epoch is not None and backend == "satkit":  # GMAT's drag uses a constant flux
        first, last = lib.space_weather_span()
        if not first <= epoch[:10] <= last:  # epoch is normalised: YYYY-MM-DD first
            chk.bad("truth.drag", f"the epoch {epoch} is outside the space-weather table ({first} to {last}): "
                    "NRLMSISE-00 has no solar flux there", "switch drag off or give an epoch within the table")
    props = {}
    for sec in ("leader", "follower"):
        t = doc.get(sec, {}) if isinstance(doc.get(sec, {}), dict) else {}
        p = dict(SPACECRAFT_DEFAULTS[sec])
        for k in p:
            if k in t:
                v = chk.number(t, k, sec, positive=True)
                p[k] = p[k] if v is None else v
        props[sec] = p
    return backend, epoch, forces, props

"""``[dispersion]``: Monte Carlo draws of a case file's keys.

    [dispersion]
    samples = 10000                 # cases drawn per orbit (and per sweep point) of the file
    seed = 1
    [dispersion.keys]
    "orbit.inc_deg" = { normal = [0.0, 0.5] }                                       # mean, standard deviation
    "orbit.ta_deg" = { uniform = [0.0, 360.0] }                                     # low, high
    "formation.separation_km" = { uniform = [[0.05, 0.0, 0.0], [0.5, 0.0, 0.0]] }  # per component
    "follower.cr" = { normal = [1.3, 0.05] }

Keys: every sweepable key, the spacecraft tables' (``leader.*``,
``follower.*``) and a model's numeric options, ``"model.<name>.<option>"``
(the file's [model.<name>] option, which the model checks as it checks
any).

Distributions (scipy.stats, each drawn by its inverse CDF from a uniform):
``normal = [mean, sd]``, ``uniform = [low, high]``, ``lognormal = [mu,
sigma]`` (of the logarithm: scipy's ``lognorm(s=sigma, scale=exp(mu))``)
and ``truncnorm = [mean, sd, low, high]``. A vector key takes a vector per
parameter, component by component (a zero-width ``uniform`` or a zero
``sd`` holds a component fixed).

The draws are counter-based: sample i's uniforms are the first of numpy's
Philox stream keyed by ``seed`` at counter (0, i, 0, 0), one per component
of every key in the file's order. A sample's values depend on (seed, i)
only, never on which samples are drawn with it: any worker can build case
i alone, and a resumed run draws what the first one drew.
"""

import math

import numpy as np

from vtxo_validate.cases.resolve import doc_cases_refused
from vtxo_validate.cases.schema import SWEEPABLE
from vtxo_validate.cases.sweep import apply_key

#: Each distribution's parameters, in the order a file gives them.
DISTRIBUTIONS = {"normal": ("mean", "sd"), "uniform": ("low", "high"), "lognormal": ("mu", "sigma"),
                 "truncnorm": ("mean", "sd", "low", "high")}
#: Most samples one [dispersion] may draw (per orbit and sweep point; the
#: registry's own cap on a file's cases applies on top: 200,000 loaded at
#: once, 10^7 streamed, see :mod:`vtxo_validate.cases.draws`).
MAX_SAMPLES = 10_000_000
#: Keys a dispersion may draw, besides the sweepable ones.
SPACECRAFT_KEYS = {"leader": {"mass_kg", "srp_area_m2", "cr", "drag_area_m2", "cd"},
                   "follower": {"mass_kg", "srp_area_m2", "cr", "drag_area_m2", "cd"}}
#: Keys whose value is a 3-vector.
VECTOR_KEYS = {"formation.separation_km", "formation.relative_velocity_km_s"}


class Dispersion:
    """A parsed [dispersion]: ``samples``, ``seed`` and ``keys``, a list of
    (key, distribution name, parameters (n_params, n_components))."""

    def __init__(self, samples, seed, keys):
        self.samples, self.seed, self.keys = samples, seed, keys
        self.width = sum(p.shape[1] for _, _, p in keys)

    def uniforms(self, index):
        """Sample ``index``'s uniforms (width,), in [0, 1)."""
        bg = np.random.Philox(key=self.seed, counter=[0, int(index), 0, 0])
        return np.random.Generator(bg).random(self.width)

    def centre(self):
        """Every key at its distribution's median (each uniform at 0.5): the
        file as a whole is checked there first, so a key that cannot be
        drawn in this file at all is the file's problem, not a rejection."""
        return self._values(np.full((1, self.width), 0.5))[0]

    def draw(self, indices):
        """The drawn values of samples ``indices``: [((key, value), ...)]
        per sample, a value a float or a tuple of three."""
        idx = np.asarray(indices, dtype=np.int64)
        return self._values(np.stack([self.uniforms(i) for i in idx]) if len(idx) else np.zeros((0, self.width)))

    def _values(self, U):
        """The values of uniforms U (n, width), by each inverse CDF. A value
        that overflows is inf and is refused where the registry checks the
        drawn case (a non-finite number), never clipped."""
        import warnings
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return self._inverse_cdfs(U)

    def _inverse_cdfs(self, U):
        from scipy import stats
        cols, j = [], 0
        for key, name, p in self.keys:
            n = p.shape[1]
            u = U[:, j:j + n]
            j += n
            # A component of zero spread is held at its one value; the
            # others are drawn by the distribution's inverse CDF.
            spread = p[1] > p[0] if name == "uniform" else p[1] > 0
            safe = (lambda x, spread=spread: np.where(spread, x, 1.0))
            if name == "normal":
                v, fixed = stats.norm(loc=p[0], scale=safe(p[1])).ppf(u), p[0]
            elif name == "uniform":
                v, fixed = stats.uniform(loc=p[0], scale=safe(p[1] - p[0])).ppf(u), p[0]
            elif name == "lognormal":
                v, fixed = stats.lognorm(s=safe(p[1]), scale=np.exp(p[0])).ppf(u), np.exp(p[0])
            else:  # truncnorm
                sd = safe(p[1])
                v, fixed = stats.truncnorm((p[2] - p[0]) / sd, (p[3] - p[0]) / sd, loc=p[0], scale=sd).ppf(u), p[0]
            v = np.where(spread, v, fixed)
            cols.append((key, v))
        out = []
        for r in range(len(U)):
            out.append(tuple((key, float(v[r, 0]) if key not in VECTOR_KEYS else tuple(float(x) for x in v[r]))
                             for key, v in cols))
        return out


def parse(chk, spec, allowed):
    """The file's [dispersion] (a :class:`Dispersion`), or None with every
    problem reported to ``chk``; ``allowed`` is {section: {key}} of the keys
    it may draw."""
    import difflib
    if not isinstance(spec, dict):
        chk.bad("dispersion", "must be a table", "write `[dispersion]` with `samples`, `seed` and "
                "`[dispersion.keys]`")
        return None
    ok = True
    for k in sorted(set(spec) - {"samples", "seed", "keys"}, key=str):
        chk.bad(f"dispersion.{k}", "unknown key", "[dispersion] takes samples, seed and keys")
        ok = False
    samples, seed = spec.get("samples"), spec.get("seed")
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_SAMPLES:
        chk.bad("dispersion.samples", f"expected a whole number of samples from 1 to {MAX_SAMPLES:,}, got "
                f"{samples!r}", "write e.g. `samples = 1000`")
        ok = False
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 63:
        chk.bad("dispersion.seed", f"expected a whole number from 0 to 2^63 - 1, got {seed!r}",
                "write e.g. `seed = 1`")
        ok = False
    keys_spec = spec.get("keys")
    if not isinstance(keys_spec, dict) or not keys_spec:
        chk.bad("dispersion.keys", "missing or empty", 'add `[dispersion.keys]` with e.g. '
                '`"orbit.inc_deg" = { normal = [0.0, 0.5] }`')
        return None
    names = sorted(f"{s}.{k}" for s, ks in allowed.items() for k in ks) + ["model.<name>.<option>"]
    keys = []
    for key, d in keys_spec.items():
        where = f'dispersion.keys."{key}"'
        sec, _, leaf = key.partition(".")
        model_option = sec == "model" and leaf.count(".") == 1 and all(leaf.split(".")) \
            and leaf.split(".")[0] != "names"       # [model] names is the list of models, not one
        if not model_option and (sec not in allowed or leaf not in allowed[sec]):
            near = difflib.get_close_matches(key, names, n=1)
            chk.bad(where, "not a key a dispersion can draw",
                    f"use one of {', '.join(names)}" + (f" (did you mean `{near[0]}`?)" if near else ""))
            ok = False
            continue
        p = _params(chk, where, d, key in VECTOR_KEYS)
        if p is None:
            ok = False
        else:
            keys.append((key, p[0], p[1]))
    return Dispersion(samples, seed, keys) if ok else None


def _params(chk, where, d, vector):
    """(name, parameters (n_params, n_components)) of one key's
    distribution, or None."""
    form = "{ normal = [mean, sd] }, { uniform = [low, high] }, { lognormal = [mu, sigma] } or " \
           "{ truncnorm = [mean, sd, low, high] }"
    if not isinstance(d, dict) or len(d) != 1 or next(iter(d)) not in DISTRIBUTIONS:
        chk.bad(where, f"expected one distribution, got {d!r}", f"write {form}")
        return None
    name, raw = next(iter(d.items()))
    want = DISTRIBUTIONS[name]
    if not isinstance(raw, list) or len(raw) != len(want):
        chk.bad(where, f"{name} takes [{', '.join(want)}], got {raw!r}", f"write {{ {name} = [{', '.join(want)}] }}")
        return None
    rows = []
    for label, x in zip(want, raw):
        vals = x if vector else [x]
        if vector and (not isinstance(x, list) or len(x) != 3):
            chk.bad(where, f"{name}'s {label} must be a 3-vector for this key, got {x!r}",
                    f"give each parameter as [x, y, z], e.g. {{ {name} = [[0.1, 0.0, 0.0], [0.01, 0.0, 0.0]] }}")
            return None
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in vals):
            chk.bad(where, f"{name}'s {label} must be finite numbers, got {x!r}", "give finite numbers")
            return None
        rows.append([float(v) for v in vals])
    p = np.array(rows)
    if name in ("normal", "lognormal", "truncnorm") and np.any(p[1] < 0):
        chk.bad(where, f"{name}'s {want[1]} must be >= 0, got {raw[1]!r}", "give a non-negative spread")
        return None
    if name == "uniform" and np.any(p[1] < p[0]):
        chk.bad(where, f"uniform's high is below its low ({raw!r})", "write { uniform = [low, high] } with low <= high")
        return None
    if name == "truncnorm" and np.any(p[3] <= p[2]):
        chk.bad(where, f"truncnorm's high must be above its low ({raw!r})", "give low < high")
        return None
    if name == "truncnorm" and np.any((p[1] == 0) & ((p[0] < p[2]) | (p[0] > p[3]))):
        # A zero spread holds the value at the mean: outside [low, high] the
        # distribution has no mass, and the mean would be drawn outside it.
        chk.bad(where, f"truncnorm with sd = 0 holds its mean, which lies outside [low, high] ({raw!r})",
                "give a mean within [low, high], or a positive sd")
        return None
    return name, p


#: The smallest and largest uniforms a draw can use that give a finite value
#: of every distribution: numpy's ``random()`` is on a grid of 2^-53 in
#: [0, 1) (a uniform of exactly 0 maps a normal to -inf, a rejected draw).
U_EXTREMES = (2.0 ** -53, 1.0 - 2.0 ** -53)


def value_bounds(disp):
    """{key: (lowest, highest)} that any valid draw of ``disp`` can take:
    each inverse CDF is monotone in its uniform, so its values at the
    extreme uniforms bound every draw (componentwise for a vector key)."""
    lo, hi = (disp._values(np.full((1, disp.width), u))[0] for u in U_EXTREMES)
    return {k: (a, b) for (k, a), (_, b) in zip(lo, hi)}


def rejections(cases):
    """One line per dispersed family whose draws were partly rejected: they
    are left out, never clipped, and the line says how many."""
    seen = {}
    for c in cases:
        if getattr(c, "mc", None) and c.mc[3]:  # a loaded case (Draws count theirs where they run)
            seen.setdefault((c.family, c.source_file), (c.mc[3], c.mc[1]))
    return [rejection_line(fam, k, n, path) for (fam, path), (k, n) in seen.items()]


def rejection_line(family, k, n, path):
    return f"{family}: {k} of {n} draws rejected (a case outside a key's valid range), left out; {path}"


def refusal_line(family, model, k, n, first, path):
    """A model's refusals: they leave that model's statistics only."""
    return (f"{family}@{model}: {k:,} of {n:,} draws refused by model {model} (left out of its statistics only; "
            f"the other models keep them): draw {first[0]}: {first[1]}")


def rejection_lines(family, rejected, n, path):
    """The lines of one family's rejected draws ([(index, problem, model)]):
    the draws left out for every model, then each model's refusals."""
    every = [r for r in rejected if r[2] is None]
    out = [rejection_line(family, len(every), n, path)] if every else []
    by = {}
    for r in rejected:
        if r[2] is not None:
            by.setdefault(r[2], []).append(r)
    return out + [refusal_line(family, m, len(rs), n, rs[0], path) for m, rs in by.items()]


def dispersion_keys():
    """{section: {key}} of the keys a [dispersion] may draw."""
    from vtxo_validate.cases import dispersion
    allowed = {k: set(v) for k, v in SWEEPABLE.items()}
    for sec, ks in dispersion.SPACECRAFT_KEYS.items():
        allowed.setdefault(sec, set()).update(ks)
    return allowed


def dispersed_cases(path, sha, doc, suffix, given, disp):
    """The cases of every draw of ``disp`` on one (sweep-expanded) document,
    ``<family>-<orbit>[-<sweep>]-mc<index>``. A draw that makes any of its
    cases invalid (a negative mass, a follower inside the Earth, ...) is
    rejected, counted on every case of the family's draws, and never
    clipped; a dispersion whose every draw is rejected is a problem."""
    import dataclasses
    kept, rejected = draw_cases(path, sha, doc, suffix, given, disp, range(disp.samples))
    if not kept:
        return [], [all_rejected(path, disp.samples, rejected[0])]
    every = sum(r[2] is None for r in rejected)
    return [dataclasses.replace(x, mc=(*x.mc[:3], every)) for x in kept], []


def all_rejected(path, samples, first):
    i, why = first[:2]
    return (f"{path}: dispersion: every one of its {samples:,} draws gives an invalid case (draw {i}: "
            f"{why}); narrow the distributions or bound them (truncnorm)")


def draw_cases(path, sha, doc, suffix, given, disp, indices):
    """(cases, rejected) of the draws ``indices`` of ``disp`` on one
    (sweep-expanded) document: the valid draws' cases, in draw order, each
    with its drawn values and ``mc = (index, samples, seed, None)``, and
    ``[(index, first problem, model)]`` of the draws left out: ``model``
    None for a draw that makes a case invalid (left out for every model),
    a model's name for a draw that model refuses (it leaves that model's
    statistics only; the other models keep the draw). Each draw's cases
    depend on (seed, index) alone."""
    import copy
    import dataclasses
    indices = list(indices)
    draws = disp.draw(indices)
    kept, rejected = [], []
    touched = {key.partition(".")[0] for key, _, _ in disp.keys}  # the sections a draw writes: copied per draw
    for i, vals in zip(indices, draws):
        d = dict(doc)
        for sec in touched & set(doc):
            d[sec] = copy.deepcopy(doc[sec])
        for key, v in vals:
            sec, _, leaf = key.partition(".")
            apply_key(d, sec, leaf, list(v) if isinstance(v, tuple) else v)
        c, p, by_model = doc_cases_refused(path, sha, d, f"{suffix}-mc{i}" if suffix else f"mc{i}", given)
        if p:
            rejected.append((i, p[0], None))
        else:
            kept += [dataclasses.replace(x, dispersion=vals, mc=(i, disp.samples, disp.seed, None)) for x in c]
            rejected += [(i, lines[0], m) for m, lines in by_model.items()]
    return kept, rejected


def initial_spread(disp):
    """(sd (6,), problems) of a [dispersion]'s initial relative state, what
    [gate.covariance] propagates (:mod:`vtxo_validate.pipeline.covariance`):
    the standard deviations of ``formation.separation_km`` (km) and
    ``formation.relative_velocity_km_s`` (km/s), each drawn normally
    component by component (a key not drawn is held: sd 0). The problems
    name the key and the fix."""
    sd, problems = np.zeros(6), []
    found = False
    for key, name, p in disp.keys:
        j = {"formation.separation_km": 0, "formation.relative_velocity_km_s": 3}.get(key)
        if j is None:
            continue
        found = True
        if name != "normal":
            problems.append(f"[dispersion.keys] {key!r}: [gate.covariance] propagates a normal initial spread; "
                            f"it is drawn from {name} (give {key!r} = {{ normal = [[mean...], [sd...]] }})")
            continue
        sd[j:j + 3] = np.asarray(p[1], dtype=float)
    if not found:
        problems.append("[gate.covariance] needs the initial relative state dispersed: add "
                        "\"formation.separation_km\" = { normal = [[...], [sd...]] } (and/or "
                        "\"formation.relative_velocity_km_s\") to [dispersion.keys]")
    elif not problems and not np.any(sd > 0):
        # (A non-normal law is its own problem: its sd is not read, so not "zero".)
        problems.append("[gate.covariance]: the initial relative state's standard deviations are all zero; "
                        "give a spread to propagate")
    for j, (floor, unit, key) in enumerate([(SPREAD_FLOOR_KM, "km", "formation.separation_km")] * 3
                                           + [(SPREAD_FLOOR_KM_S, "km/s", "formation.relative_velocity_km_s")] * 3):
        if 0 < sd[j] < floor:
            problems.append(f"[dispersion.keys] {key!r}: a standard deviation of {sd[j]:.3g} {unit} is below "
                            f"what the truth resolves ({floor:g} {unit}: 100 times its rho floor of about 1e-12 "
                            "km), so the spread would be the integrator's round-off, charged to the model; give "
                            f"at least {floor:g} {unit}, or 0 to hold the component")
            break
    return sd, problems


#: The smallest initial spread [gate.covariance] takes: 100 times the truth's
#: absolute rho floor (about 1-2.5e-12 km, docs/accuracy.md), so that the
#: truth ensemble's covariance is its spread's to about 1e-4 and not the
#: integrator's round-off; and that length over 10^4 s for a velocity.
SPREAD_FLOOR_KM = 1e-10
SPREAD_FLOOR_KM_S = 1e-14

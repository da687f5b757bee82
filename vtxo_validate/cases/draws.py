"""Draws: a dispersed family's cases, built where they run.

A ``[dispersion]`` of 10^6 samples is 10^6 cases: the campaign's client must
not hold them. :func:`vtxo_validate.cases.registry.load_registry` with
``lazy=True`` (what ``vtxo-validate run`` and ``vv.load_cases(lazy=True)``
use) checks the file once, with every key at its median, and returns one
:class:`Draws` per sweep point of a dispersed file in place of its cases. A
Draws is small and picklable: the file's text, which sweep point, which
draw indices. Any process builds any slice of it (:meth:`Draws.build`), and
a draw's cases depend on (seed, index) alone, so a worker that builds draws
1,000 to 1,999 gets, bit for bit, the cases the eager registry would have
drawn there (tested).

Rejections are counted where the draws are built: the campaign sums them
per family (manifest ``families``, and a line from ``run``).
"""

import dataclasses
import functools
import math
import re

#: Most cases one file may draw when loaded lazily (the eager registry
#: keeps its own cap, MAX_SWEEP_CASES).
MAX_STREAM_CASES = 10_000_000
#: ``vtxo-validate cases`` builds and checks a family's draws up to this
#: many (about 3 s); beyond, they are checked where they run.
CHECK_DRAWS = 10_000

_MC_ID = re.compile(r"(?P<prefix>.+)-mc(?P<index>[0-9]+)(?:@(?P<model>.+))?")


def _alone(case):
    """A draw picked by id, judged by its own thresholds: no family
    percentile, confidence or covariance group (a group of one draw)."""
    if case.gate_percentile is None and not case.gate_covariance:
        return case
    return dataclasses.replace(case, gate_percentile=None, gate_confidence=None, gate_covariance=())


def _rejection_order(r):
    """Draw order, a draw's invalid case before its models' refusals."""
    return (r[0], "" if r[2] is None else r[2])


@dataclasses.dataclass(frozen=True)
class Draws:
    """The draws ``start`` to ``stop`` (exclusive) of one dispersed file at
    one sweep point; ``only`` keeps the cases with those ids (a selection of
    single case ids), ``models`` re-expands them for other models (the
    CLI's --model). ``centre`` is that sweep point's cases with every key at
    its median: what the up-front work and memory estimates look at."""

    source_file: str
    source_sha256: str
    text: str
    suffix: str
    given: tuple
    samples: int
    seed: int
    start: int
    stop: int
    centre: tuple         # Case objects
    only: frozenset | None = None
    models: tuple | None = None
    exact: bool = False   # ``only`` names variants (case@model) exactly: a base id no longer selects every model
    family_gate: str = ""  # a draw picked by id: its family's gate, "gated at its 90th percentile", ...

    @property
    def alone(self):
        """These are draws picked by id from a statistical (or covariance)
        family: each is judged by its own thresholds, one case among its
        family's, never on a family statistic of the few picked (one draw
        of a 90th-percentile family with 90 % confidence failed on its
        lower bound however small its error)."""
        return self.only is not None

    def __repr__(self):
        only = f", {len(self.only)} ids" if self.only is not None else ""
        return f"<Draws {self.label} of {self.samples:,} ({self.per_draw} cases a draw{only}), {self.source_file}>"

    @property
    def family(self):
        return self.centre[0].family

    @property
    def gate_percentile(self):
        return self.centre[0].gate_percentile

    @property
    def orbits(self):
        """The orbit names (with the sweep suffix) of each draw's cases."""
        return tuple(dict.fromkeys(c.orbit for c in self.centre))

    @property
    def per_draw(self):
        """Cases per valid draw (its orbits times its models)."""
        return len(self.centre)

    def __len__(self):
        """The cases these draws give when none is rejected."""
        n = self.stop - self.start
        return n * self.per_draw if self.only is None else min(len(self.only), n * self.per_draw)

    @property
    def label(self):
        base = f"{self.family}-<orbit>{'-' + self.suffix if self.suffix else ''}"
        return f"{base}-mc{self.start}..{self.stop - 1}"

    def identity(self):
        """What these draws' cases depend on (the batch key hashes it)."""
        return {"source_sha256": self.source_sha256, "suffix": self.suffix, "samples": self.samples,
                "seed": self.seed, "only": sorted(self.only) if self.only is not None else None,
                "models": list(self.models) if self.models is not None else None}

    def slices(self, size):
        """Consecutive Draws of ``size`` draws each (the campaign's batches)."""
        return [dataclasses.replace(self, start=i, stop=min(i + size, self.stop))
                for i in range(self.start, self.stop, size)]

    def build(self):
        """(cases, rejected) of these draws: the valid draws' cases in draw
        order, and [(index, problem, model)] of the draws left out: ``model``
        None for a draw that made a case invalid (left out for every model),
        and a model's name for a draw that model refuses
        (``case_problems``), which leaves that model's statistics only: the
        other models keep the draw."""
        from vtxo_validate.cases import dispersion, variants
        path, doc, disp = _parsed(self.source_file, self.text, self.suffix)
        cases, rejected = dispersion.draw_cases(path, self.source_sha256, doc, self.suffix, self.given, disp,
                                              range(self.start, self.stop))
        if self.models is not None:
            cases = variants.with_models(cases, list(self.models), check=False)
            bad = variants.refused(cases)
            if bad:
                first = {}
                for k in sorted(bad):
                    first.setdefault((cases[k].mc[0], cases[k].model),
                                     f"{path}: {bad[k][0]}: {bad[k][1]}; {bad[k][2]}")
                rejected = sorted(rejected + [(i, p, m) for (i, m), p in first.items()], key=_rejection_order)
                cases = [c for c in cases if (c.mc[0], c.model) not in first]
        if self.only is not None:
            cases = [c for c in cases if c.case_id in self.only or (not self.exact and c.base_case_id in self.only)]
            cases = [_alone(c) for c in cases]
        return cases, rejected

    def selected(self, ids, exact=False):
        """These draws narrowed to the case ids ``ids`` it holds (None when
        it holds none of them); ``exact``: an id names one variant
        (``case@model``, the paper's model's without a suffix), where a base
        id otherwise selects every model's."""
        by_index = {}
        prefixes = {f"{self.family}-{o}" for o in self.orbits}
        models = {c.model for c in self.centre}
        for i in ids:
            m = _MC_ID.fullmatch(i)
            if m and m["prefix"] in prefixes and self.start <= int(m["index"]) < self.stop \
                    and str(int(m["index"])) == m["index"] and (m["model"] is None or m["model"] in models):
                by_index.setdefault(int(m["index"]), set()).add(i)
        if not by_index:
            return None
        centre = tuple(_alone(c) for c in self.centre)
        c0 = self.centre[0]
        gate = self.family_gate or "; ".join(
            ([f"gated at its {c0.gate_percentile:g}th percentile"
              + (f" with {100 * c0.gate_confidence:g} % confidence" if c0.gate_confidence else "")]
             if c0.gate_percentile is not None else []) + (["a [gate.covariance] family"] if c0.gate_covariance
                                                           else []))
        return [dataclasses.replace(self, start=k, stop=k + 1, only=frozenset(by_index[k]), centre=centre,
                                    family_gate=gate, exact=exact) for k in sorted(by_index)]

    def max_samples(self):
        """((bound on the samples of any draw's case, what drives it), ...):
        the samples of each median case scaled by the draws' extreme
        values (:func:`vtxo_validate.cases.dispersion.value_bounds`) of the
        keys that set them: more orbits, a longer period (semi-major axis,
        perigee and apogee radii, a smaller mu), a shorter step. Capped at
        the registry's per-case MAX_SAMPLES, above which a draw is
        rejected. What the batch memory check looks at for streamed
        families."""
        from vtxo_validate.cases.dispersion import value_bounds
        from vtxo_validate.cases.schema import MAX_SAMPLES
        _, _, disp = _parsed(self.source_file, self.text, self.suffix)
        b = value_bounds(disp)
        out = []
        for c in self.centre:
            el, why = c.elements, []
            ratio = 1.0
            if "run.orbits" in b:
                ratio *= b["run.orbits"][1] / c.orbits
                why.append(f"run.orbits up to {b['run.orbits'][1]:.4g}")
            if "run.sample_step_s" in b:
                lo = b["run.sample_step_s"][0]
                ratio *= c.sample_step_s / lo if lo > 0 else math.inf
                why.append(f"run.sample_step_s down to {lo:.4g} s")
            if "run.mu_km3_s2" in b:
                lo = b["run.mu_km3_s2"][0]
                ratio *= math.sqrt(c.mu_km3_s2 / lo) if lo > 0 else math.inf
                why.append(f"run.mu_km3_s2 down to {lo:.6g}")
            sma = None
            if "orbit.sma_km" in b:
                sma = b["orbit.sma_km"][1]
            elif "orbit.perigee_radius_km" in b or "orbit.apogee_radius_km" in b:
                rp = b.get("orbit.perigee_radius_km", (None, el.get("perigee_radius_km")))[1]
                ra = b.get("orbit.apogee_radius_km", (None, el.get("apogee_radius_km")))[1]
                sma = (rp + ra) / 2.0 if rp is not None and ra is not None else math.inf
            if sma is not None:
                ratio *= (sma / el["sma_km"]) ** 1.5 if math.isfinite(sma) else math.inf
                why.append(f"semi-major axis up to {sma:.6g} km")
            n = c.duration_s / c.sample_step_s + 2
            bound = (n - 2) * ratio + 2 if math.isfinite(ratio) else math.inf
            out.append((min(float(MAX_SAMPLES), max(n, bound)), ", ".join(why)))
        return out

    def with_models(self, names):
        from vtxo_validate.cases.variants import with_models
        centre = with_models(list(self.centre), list(names))
        return dataclasses.replace(self, models=tuple(names), centre=tuple(centre))


def picked_note(cases):
    """One line per dispersed family some of whose draws were picked by id:
    how many, the family's gate, and that each is judged alone."""
    by = {}
    for c in cases:
        if is_draws(c) and c.alone:
            n, gate = by.get(c.family, (0, c.family_gate))
            by[c.family] = (n + len(c.only), gate)
    from vtxo_validate.terminal import count
    return [f"{count(n, 'draw')} of the dispersed family {fam}" + (f" ({gate})" if gate else "")
            + f" picked by id: {'each is' if n > 1 else 'it is'} judged alone by its own thresholds, not on the "
            "family's statistics" for fam, (n, gate) in by.items()]


def is_draws(x):
    return isinstance(x, Draws)


def count(items):
    """Cases in a list of cases and Draws (before rejections)."""
    return sum(len(x) if is_draws(x) else 1 for x in items)


@functools.lru_cache(maxsize=16)
def _parsed(path, text, suffix):
    """(path, the sweep point's document, its Dispersion): a worker parses
    the file once, however many batches of it it runs."""
    import tomllib

    from vtxo_validate.cases import dispersion
    from vtxo_validate.cases.checker import Checker
    from vtxo_validate.cases.sweep import expand_sweep
    doc = tomllib.loads(text)
    spec = doc.pop("dispersion")
    chk = Checker(path)
    variants = expand_sweep(chk, doc)
    disp = dispersion.parse(chk, spec, dispersion.dispersion_keys())
    for d, sfx, _ in variants:
        if sfx == suffix:
            return path, d, disp
    raise ValueError(f"{path}: no sweep point {suffix!r}")  # the file changed under the campaign

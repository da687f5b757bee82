"""Models under test: a registry of relative-motion models, the paper's and
the literature's, and the user's own.

A model is an object with a ``name``, a one-line ``description``, its
``source``, and ``propagate(batch, **options)`` returning rho(t) (N, T, 3) km
for a :class:`ModelBatch` (NaN past each case's samples). Optional
attributes: ``options`` (a dict of option names and defaults, checked
before a run), ``supports_control`` (False: a case with gains is refused)
and ``needs_leader_truth`` (True: the batch carries the truth's own leader
ephemeris).

Built-ins are listed in :data:`BUILTINS`. Other models are found by name
under the entry-point group ``vtxo_validate.models`` (an installed package
declares ``[project.entry-points."vtxo_validate.models"] name =
"module:attribute"``) or given directly as ``"module:attribute"``; the
attribute is a model object, or a class that builds one with no arguments.
"""

import importlib
import importlib.metadata

from vtxo_validate.errors import InputError
from vtxo_validate.models.batch import ModelBatch

__all__ = ["BUILTINS", "DEFAULT", "ENTRY_POINT_GROUP", "ModelBatch", "available", "get", "check_options",
           "option_problems"]

ENTRY_POINT_GROUP = "vtxo_validate.models"
#: The paper's model, the default of every case.
DEFAULT = "calhoun-shah"
#: name: "module:attribute" of each built-in model.
BUILTINS = {
    "calhoun-shah": "vtxo_validate.models.calhoun_shah:CalhounShah",
    "calhoun-shah-ode45": "vtxo_validate.models.ode45:CalhounShahOde45",
    "calhoun-shah-j2": "vtxo_validate.models.calhoun_shah_j2:CalhounShahJ2",
    "calhoun-shah-perturbed": "vtxo_validate.models.perturbed:CalhounShahPerturbed",
    "gim-alfriend": "vtxo_validate.models.gim_alfriend:GimAlfriend",
    "hcw": "vtxo_validate.models.hcw:HCW",
    "koenig-j2": "vtxo_validate.models.koenig_j2:KoenigJ2",
    "schweighart-sedwick": "vtxo_validate.models.schweighart_sedwick:SchweighartSedwick",
    "second-order": "vtxo_validate.models.second_order:SecondOrder",
    "second-order-truncated": "vtxo_validate.models.second_order:SecondOrderTruncated",
    "yamanaka-ankersen": "vtxo_validate.models.yamanaka_ankersen:YamanakaAnkersen",
}
_CACHE = {}


def _entry_points():
    try:
        eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    except TypeError:  # Python < 3.10 has no group selection
        eps = importlib.metadata.entry_points().get(ENTRY_POINT_GROUP, [])
    return {ep.name: ep.value for ep in eps}


def available():
    """{name: "module:attribute"} of every model this installation can find:
    the built-ins, then installed entry points (which cannot shadow them)."""
    return {**_entry_points(), **BUILTINS}


def _load(spec, name):
    mod_name, _, attr = spec.partition(":")
    try:
        obj = importlib.import_module(mod_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"model {name!r}: cannot load {spec!r} ({exc}); install the package that provides it "
                         "or give an importable module:attribute") from None
    try:
        model = obj() if isinstance(obj, type) else obj
    except Exception as exc:  # a user's class that cannot be built: their error, reported as input
        raise InputError(f"model {name!r}: {spec} could not be built ({type(exc).__name__}: {exc})") from None
    for attr_name in ("name", "propagate"):
        if not hasattr(model, attr_name):
            raise InputError(f"model {name!r} ({spec}): has no {attr_name!r}; a model needs a name and "
                             "propagate(batch, **options)")
    return model


def get(name):
    """The model called ``name`` (a registered name or "module:attribute")."""
    if not isinstance(name, str):
        raise InputError(f"model {name!r}: give a model's name (a string) or module:attribute")
    if name in _CACHE:
        return _CACHE[name]
    known = available()
    if name in known:
        model = _load(known[name], name)
    elif ":" in name:
        model = _load(name, name)
    else:
        import difflib
        near = difflib.get_close_matches(name, list(known), n=1)
        raise InputError(f"unknown model {name!r}; known: {', '.join(sorted(known))}"
                         + (f" (did you mean {near[0]!r}?)" if near else "")
                         + ", or give module:attribute")
    _CACHE[name] = model
    return model


def option_problems(model, options):
    """[(option, problem)] of a model's options, every one found: an unknown
    option, a value of another kind than its default's (true/false for a
    boolean default, a number for a numeric one), a number that is not
    finite, or one outside the model's ``option_ranges`` (``{name: (low,
    high)}``, both bounds excluded), or a text option not among the model's
    ``option_choices`` (``{name: (choice, ...)}``)."""
    import math
    import numbers
    known = dict(getattr(model, "options", {}) or {})
    ranges = dict(getattr(model, "option_ranges", {}) or {})
    out = []
    for k in sorted(set(options) - set(known), key=str):
        out.append((k, f"model {model.name!r}: unknown option {k}; it takes {', '.join(sorted(known)) or 'none'}"))
    for k, v in options.items():
        if k not in known:
            continue
        d = known[k]
        choices = dict(getattr(model, "option_choices", {}) or {}).get(k)
        if isinstance(d, str) or choices:
            if not isinstance(v, str) or (choices and v not in choices):
                out.append((k, f"model {model.name!r}: option {k} must be one of "
                            f"{', '.join(repr(c) for c in choices or ())}, got {v!r}"))
            continue
        if isinstance(d, bool):
            if not isinstance(v, bool):
                out.append((k, f"model {model.name!r}: option {k} must be true or false, got {v!r}"))
            continue
        if d is None or isinstance(d, numbers.Real):
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                out.append((k, f"model {model.name!r}: option {k} must be a number, got {v!r}"))
                continue
            lo, hi = ranges.get(k, (-math.inf, math.inf))
            if not (math.isfinite(v) and lo < v < hi):
                span = (f"above {lo:g}" if hi == math.inf else f"between {lo:g} and {hi:g} (both excluded)")
                out.append((k, f"model {model.name!r}: option {k} must be a finite number {span}, got {v!r}"))
    return out


def check_options(model, options):
    """The model's options with its defaults filled in; InputError naming
    every problem (:func:`option_problems`) otherwise."""
    bad = option_problems(model, options)
    if bad:
        raise InputError("; ".join(p for _, p in bad))
    return {**dict(getattr(model, "options", {}) or {}), **options}

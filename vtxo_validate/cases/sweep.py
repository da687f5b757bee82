"""``[sweep]``: a grid of a case file's keys, expanded into documents."""

import difflib
import math

import numpy as np

from vtxo_validate.cases.schema import MAX_SWEEP_CASES, SWEEPABLE


def sweep_values(chk, key, spec):
    """The list of values of one sweep key: a list, or {start, stop, step|num}."""
    where = f'sweep."{key}"'
    if isinstance(spec, dict):
        extra = set(spec) - {"start", "stop", "step", "num"}
        if extra or not {"start", "stop"} <= set(spec) or ("step" in spec) == ("num" in spec):
            chk.bad(where, f"range table {spec!r} is not {{start, stop, step}} or {{start, stop, num}}",
                    "write e.g. `{start = 0, stop = 90, step = 15}` (stop included)")
            return None
        start = chk.number(spec, "start", where)
        stop = chk.number(spec, "stop", where)
        if "step" in spec:
            step = chk.number(spec, "step", where, positive=True)
            if None in (start, stop, step):
                return None
            n = int(math.floor((stop - start) / step * (1 + 1e-12) + 1e-9)) + 1
            if n < 1 or n > MAX_SWEEP_CASES:
                chk.bad(where, f"gives {n} values", f"keep 1 to {MAX_SWEEP_CASES} values")
                return None
            return [start + i * step for i in range(n)]
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_SWEEP_CASES:
            chk.bad(f"{where}.num", f"expected a whole number of values, got {num!r}",
                    f"give 1 <= num <= {MAX_SWEEP_CASES}")
            return None
        if None in (start, stop):
            return None
        return [float(x) for x in np.linspace(start, stop, num)]
    if not isinstance(spec, list) or not spec:
        chk.bad(where, f"expected a non-empty list of values or a range table, got {spec!r}",
                "write e.g. `[0.1, 0.5, 1.0]` or `{start = 0, stop = 90, step = 15}`")
        return None
    return spec


def value_label(v, i):
    """A case-id fragment for a sweep value: the number, or the index of a vector."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        # The shortest repr that round-trips: two distinct values never share
        # a label (``:g`` gave 1.0000001 and 1.0000002 both "1").
        f = float(v)
        return str(int(f)) if f.is_integer() and abs(f) < 1e15 else repr(f).replace("+", "")
    return str(i)


def apply_key(d, sec, leaf, v):
    """Set one swept or drawn key in a document (an orbit key on every orbit,
    ``model`` with ``<name>.<option>`` on that model's options)."""
    if sec == "model":
        name, _, opt = leaf.partition(".")
        m = d.setdefault("model", {})
        if isinstance(m, dict):
            t = m.setdefault(name, {})
            if isinstance(t, dict):
                t[opt] = v
        return
    if sec == "orbit":
        for ot in d.get("orbit", []) if isinstance(d.get("orbit"), list) else []:
            if isinstance(ot, dict):
                ot[leaf] = v
    else:
        d.setdefault(sec, {})
        if isinstance(d[sec], dict):
            d[sec][leaf] = v


def expand_sweep(chk, doc):
    """[(doc_variant, suffix, ((key, value), ...))]: the sweep's Cartesian
    product, keys in the order the file gives them; one item without a sweep."""
    import copy
    import itertools
    sweep = doc.pop("sweep", None)
    if sweep is None:
        return [(doc, "", ())]
    if not isinstance(sweep, dict) or not sweep:
        chk.bad("sweep", "must be a non-empty table", 'write e.g. `[sweep]` then `"orbit.inc_deg" = [0, 30]`')
        return [(doc, "", ())]
    axes = []
    for key, spec in sweep.items():
        sec, _, leaf = key.partition(".")
        if sec not in SWEEPABLE or leaf not in SWEEPABLE[sec]:
            allowed = sorted(f"{s}.{k}" for s, ks in SWEEPABLE.items() for k in ks)
            near = difflib.get_close_matches(key, allowed, n=1)
            chk.bad(f'sweep."{key}"', "not a sweepable key",
                    f"use one of {', '.join(allowed)}" + (f" (did you mean `{near[0]}`?)" if near else ""))
            continue
        vals = sweep_values(chk, key, spec)
        if vals is not None:
            axes.append((key, sec, leaf, vals))
    if not axes:
        return [(doc, "", ())]
    orbits_ = doc.get("orbit")
    total = math.prod(len(a[3]) for a in axes) * (len(orbits_) if isinstance(orbits_, list) and orbits_ else 1)
    if total > MAX_SWEEP_CASES:
        chk.bad("sweep", f"expands to {total} cases", f"keep it to {MAX_SWEEP_CASES} per file")
        return [(doc, "", ())]
    out = []
    for combo in itertools.product(*(list(enumerate(a[3])) for a in axes)):
        d = copy.deepcopy(doc)
        parts, given = [], []
        for (key, sec, leaf, _), (i, v) in zip(axes, combo):
            apply_key(d, sec, leaf, v)
            parts.append(f"{leaf}{value_label(v, i)}")
            given.append((key, v))
        out.append((d, "-".join(parts), tuple(given)))
    return out

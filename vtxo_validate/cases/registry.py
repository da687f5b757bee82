"""The case registry: TOML files in ``cases/``, one scenario family each.

A file is read, checked as a whole (every problem of every file is reported
at once, each naming the file, the key and the fix) and resolved into
:class:`~vtxo_validate.cases.schema.Case` objects that carry everything the
numerics need. Nothing is run unless the whole registry is valid. The parts:

- :mod:`~vtxo_validate.cases.schema`: the keys, caps, template and ``Case``;
- :mod:`~vtxo_validate.cases.checker`: a key's type and bounds;
- :mod:`~vtxo_validate.cases.sweep`: ``[sweep]`` grids;
- :mod:`~vtxo_validate.cases.settings` and
  :mod:`~vtxo_validate.cases.environment`: the shared and real-environment settings;
- :mod:`~vtxo_validate.cases.variants`: the models under test;
- :mod:`~vtxo_validate.cases.resolve`: a document's orbits to cases;
- :mod:`~vtxo_validate.cases.dispersion` and :mod:`~vtxo_validate.cases.draws`:
  ``[dispersion]``, eager and streamed;
- this module: reading files, the registry, selection.
"""

import difflib
import hashlib
import tomllib
from pathlib import Path

from vtxo_validate.cases.checker import Checker
from vtxo_validate.cases.dispersion import dispersed_cases, dispersion_keys
from vtxo_validate.cases.resolve import doc_cases
from vtxo_validate.cases.schema import MAX_CASES, MAX_SWEEP_CASES, TEMPLATE
from vtxo_validate.cases.sweep import apply_key, expand_sweep
from vtxo_validate.errors import RegistryError

#: Largest case file read (a registry file is a few kB; a sweep is one table).
MAX_FILE_BYTES = 10_000_000


def _read_case_file(path):
    """(bytes, None) or (None, problem): only a regular file is opened, with
    O_NONBLOCK, so a FIFO or device named *.toml cannot hang the loader."""
    import os
    import stat
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None, (f"{path}: a dangling symbolic link (or the file vanished); remove it or point it at a "
                      "case file")
    except OSError as exc:
        return None, f"{path}: cannot be read ({exc.strerror}); fix its permissions or remove it"
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file (a FIFO, socket or device)"
        return None, f"{path}: is {kind}; a case file must be a regular *.toml file: rename or remove it"
    if st.st_size > MAX_FILE_BYTES:
        return None, (f"{path}: {st.st_size:,} bytes, more than the {MAX_FILE_BYTES:,} a case file may hold; "
                      "use a [sweep] for large grids")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            return fh.read(MAX_FILE_BYTES + 1), None
    except OSError as exc:
        return None, f"{path}: cannot be read ({exc.strerror}); fix its permissions or remove it"


#: Deepest nesting of tables and arrays a case file may hold (the deepest
#: key the registry reads, a [sweep] of [gate.model.<name>] values, is 5).
MAX_DEPTH = 8


def _too_deep(doc):
    """The dotted key of the first value nested deeper than MAX_DEPTH, or
    None (walked without recursion, so no file can exhaust the stack)."""
    stack = [(doc, "", 0)]
    while stack:
        v, where, depth = stack.pop()
        if depth > MAX_DEPTH:
            return where or "top level"
        if isinstance(v, dict):
            stack += [(x, f"{where}.{k}" if where else str(k), depth + 1) for k, x in v.items()]
        elif isinstance(v, list):
            stack += [(x, f"{where}[{i}]", depth + 1) for i, x in enumerate(v)]
    return None


def _covariance_window(path, centre):
    """A [gate.covariance] whose from_orbit lies past the run's end leaves
    no epoch to judge: refused at load, naming both keys."""
    out = []
    for c in centre[:1]:
        f = dict(c.gate_covariance or ()).get("from_orbit")
        if f is not None and f > c.orbits:
            out.append(f"{path}: gate.covariance.from_orbit: is {f:g}, past the run's end (run.orbits = "
                       f"{c.orbits:g}), so no epoch is left to judge; give a from_orbit below {c.orbits:g}, or "
                       "raise run.orbits")
    return out


def _file_cases(path, lazy=False):
    """Parse and check one file, expanding its sweep. Returns (cases, problems).

    ``lazy``: a dispersed file gives one :class:`vtxo_validate.cases.draws.Draws`
    per sweep point in place of its cases, checked at every key's median."""
    raw, problem = _read_case_file(path)
    if problem:
        return [], [problem]
    sha = hashlib.sha256(raw).hexdigest()
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        return [], [f"{path}: not valid TOML ({exc}); the expected layout is:\n{TEMPLATE}"]
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        return [], [f"{path}: arrays or tables nested too deep for the TOML parser; a case file nests at most "
                    f"{MAX_DEPTH} levels (a 3x3 gain is 2): flatten it"]
    deep = _too_deep(doc)
    if deep is not None:
        return [], [f"{path}: {deep}: nested more than {MAX_DEPTH} levels deep; a case file nests at most "
                    f"{MAX_DEPTH} (a 3x3 gain is 2, a sweep of vectors 3): flatten it"]
    chk = Checker(path)
    disp_spec = doc.pop("dispersion", None) if isinstance(doc, dict) else None
    if disp_spec is None and isinstance(doc, dict) and isinstance(doc.get("gate"), dict) \
            and "covariance" in doc["gate"]:
        chk.bad("gate.covariance", "compares a model's covariance with the spread of dispersed draws, and the "
                "file has no [dispersion]", "add a [dispersion] drawing formation.separation_km (and/or "
                "formation.relative_velocity_km_s) normally, or remove [gate.covariance]")
    swept = set(doc["sweep"]) if isinstance(doc, dict) and isinstance(doc.get("sweep"), dict) else set()
    variants = expand_sweep(chk, doc)
    disp = None
    if disp_spec is not None:
        from vtxo_validate.cases import dispersion
        from vtxo_validate.cases.draws import MAX_STREAM_CASES
        disp = dispersion.parse(chk, disp_spec, dispersion_keys())
        model_tab = doc.get("model") if isinstance(doc.get("model"), dict) else {}
        from vtxo_validate.models import DEFAULT
        names = model_tab.get("names", [DEFAULT]) if isinstance(model_tab.get("names", [DEFAULT]), list) else []
        for key in [k for k, _, _ in (disp.keys if disp else ()) if k.startswith("model.")]:
            name = key.split(".")[1]
            if name not in names:  # it would land in a [model.<name>] table the file does not have
                chk.bad(f'dispersion.keys."{key}"', f"draws an option of model {name!r}, which the file does not "
                        f"select (its [model] names: {', '.join(map(str, names))})",
                        f"add {name!r} to [model] names, or remove the key")
                disp = None
        for key in [k for k, _, _ in (disp.keys if disp else ()) if k in swept]:
            # The draw would replace the sweep value, while the ids and
            # case.json recorded the sweep value, never flown.
            chk.bad(f'dispersion.keys."{key}"', "is also a [sweep] key: the draw would replace the swept value "
                    "while the case ids record it", "sweep it or draw it, not both: remove it from [sweep] or "
                    "from [dispersion.keys]")
            disp = None
        gate_ = doc.get("gate") if isinstance(doc.get("gate"), dict) else {}
        if disp is not None and "covariance" in gate_:
            for problem in dispersion.initial_spread(disp)[1]:
                chk.bad("gate.covariance", problem, "see the case-file reference, [gate.covariance]")
            if disp.samples < 2:
                chk.bad("dispersion.samples", f"is {disp.samples}: a covariance group of one draw has no spread "
                        "to compare with the model's covariance", "draw at least 2 (200 or more for a test that "
                        "can tell; 4 for a full-rank 3x3 spread)")
        orbits_ = doc.get("orbit")
        total = len(variants) * (len(orbits_) if isinstance(orbits_, list) else 1) * (disp.samples if disp else 0)
        if disp is not None and total > (MAX_STREAM_CASES if lazy else MAX_SWEEP_CASES):
            chk.bad("dispersion.samples", f"the file draws {total:,} cases ({disp.samples:,} samples x "
                    f"{len(variants)} sweep points x its orbits)",
                    f"keep it to {MAX_STREAM_CASES:,} per file" if lazy else
                    f"keep it to {MAX_SWEEP_CASES:,} per file when its cases are loaded at once (`vtxo-validate "
                    f"run` streams up to {MAX_STREAM_CASES:,}: API vv.load_cases(lazy=True))")
            disp = None
        if disp is None:
            return [], list(chk.problems)
    cases, problems = [], list(chk.problems)
    for d, suffix, given in variants:
        if disp is None:
            c, p = doc_cases(path, sha, d, suffix, given)
            cases += c
        else:
            # The file with every key at its distribution's median first: its
            # problems are the file's; then each draw on its own.
            import copy
            mid = copy.deepcopy(d)
            for key, v in disp.centre():
                sec, _, leaf = key.partition(".")
                apply_key(mid, sec, leaf, list(v) if isinstance(v, tuple) else v)
            centre, p = doc_cases(path, sha, mid, suffix, given)
            p += _covariance_window(path, centre)
            if not p and lazy:
                from vtxo_validate.cases.draws import Draws
                cases.append(Draws(
                    source_file=str(path), source_sha256=sha, text=raw.decode("utf-8"), suffix=suffix,
                    given=tuple(given), samples=disp.samples, seed=disp.seed, start=0, stop=disp.samples,
                    centre=tuple(centre)))
            elif not p:
                c, p = dispersed_cases(path, sha, d, suffix, given, disp)
                cases += c
        problems += [x for x in p if x not in problems]
    return cases, problems


def default_cases_dir():
    """The registry shipped with the package (see :mod:`vtxo_validate._data`)."""
    from vtxo_validate._data import registry_dir
    return registry_dir()


def load_registry(cases_dir=None, analysis=False, lazy=False):
    """Load and check every ``*.toml`` of a directory; raise RegistryError listing all problems.

    Validation cases by default; ``analysis=True`` returns the analysis
    families' cases (files with an [analysis] table) instead, ``None`` both.
    ``lazy``: each dispersed file's sweep points come back as
    :class:`vtxo_validate.cases.draws.Draws`, built where they run."""
    from vtxo_validate.cases.draws import MAX_STREAM_CASES, Draws
    d = Path(cases_dir) if cases_dir is not None else default_cases_dir()
    if not d.is_dir():
        raise RegistryError([f"{d}: no such case directory; pass --cases DIR with your *.toml files"])
    files = sorted(d.glob("*.toml"))
    if not files:
        raise RegistryError([f"{d}: no *.toml case files; write one from the template:\n{TEMPLATE}"])
    cases, problems, seen, n = [], [], {}, 0
    for f in files:
        c, p = _file_cases(f, lazy)
        problems += p
        k = sum(len(x) if isinstance(x, Draws) else 1 for x in c)
        plain = sum(not isinstance(x, Draws) for x in c)
        n_plain = sum(not isinstance(x, Draws) for x in cases)
        if n_plain + plain > MAX_CASES or n + k > MAX_STREAM_CASES:  # drawn cases are streamed: their own cap
            total, most = (n_plain + plain, MAX_CASES) if n_plain + plain > MAX_CASES else (n + k, MAX_STREAM_CASES)
            problems.append(f"{f}: brings the registry to {total:,} cases, more than the "
                            f"{most:,} one run may hold; split the campaign into several --cases "
                            "directories or runs")
            break
        n += k
        for case in c:
            if isinstance(case, Draws):
                cases.append(case)  # its ids (<family>-<orbit>-mc<i>) cannot meet another file's: checked below
                for o in case.orbits:
                    prefix = f"{case.family}-{o}-mc"
                    if prefix in seen:
                        problems.append(f"{f}: orbit ({o}): the dispersed ids {prefix}<i> are also drawn in "
                                        f"{seen[prefix]}; rename the family or the orbit")
                    seen[prefix] = f
                continue
            if case.case_id in seen:
                problems.append(f"{f}: orbit ({case.orbit}): duplicate case id {case.case_id!r}, "
                                f"also defined in {seen[case.case_id]}; rename the family or the orbit")
            else:
                seen[case.case_id] = f
                cases.append(case)
    if not problems:
        problems += gate_conflicts(cases) + id_collisions(cases)
    if problems:
        raise RegistryError(problems)
    return [c for c in cases if analysis is None or (getattr(c, "analysis", None) is not None) == analysis]


def _gate_setting(c):
    """A family's gate settings: percentile, confidence and the file's kind
    (a [gate.model.<name>] kind is that model's own, not the family's)."""
    kind = c.file_gate[2] if len(c.file_gate) > 2 else c.gate_kind
    return (c.gate_percentile, c.gate_confidence, kind)


def _describe_setting(setting):
    pct, conf, kind = setting
    if pct is None:
        text = "no percentile (each case gated on its own)"
    else:
        text = f"percentile = {pct:g}" + (f", confidence = {conf:g}" if conf is not None else ", no confidence")
    return f"{text}, kind = {kind!r}"


def gate_conflicts(cases):
    """One line per family whose files disagree on its statistical gate
    (``[gate] percentile`` and ``confidence``): a family is judged by one
    rule, so such a selection is refused before any work. ``cases`` may
    hold :class:`~vtxo_validate.cases.draws.Draws` (judged by their median
    cases, whose gate every draw shares)."""
    from vtxo_validate.cases.draws import is_draws
    seen, out = {}, []
    for c in cases:
        for x in (c.centre if is_draws(c) else (c,)):
            if getattr(x, "analysis", None) is not None:
                continue
            fam = seen.setdefault(x.family, {})
            fam.setdefault(_gate_setting(x), x.source_file)
    for family, settings in seen.items():
        if len(settings) > 1:
            (s0, f0), (s1, f1) = list(settings.items())[:2]
            out.append(f"{f1}: [gate] gives family {family!r} {_describe_setting(s1)}, but {f0} gives it "
                       f"{_describe_setting(s0)}; a family is judged by one rule: give every file of the family "
                       "the same [gate] percentile, confidence and kind, or give one file another `family`")
    return out


def id_collisions(cases):
    """One line per plain case whose id is also a draw's id
    (``<family>-<orbit>-mc<i>`` of a dispersed family's sample i): every
    case id of a selection is unique, checked before any work."""
    from vtxo_validate.cases.draws import _MC_ID, is_draws
    drawn = {}
    for c in cases:
        if is_draws(c):
            for o in c.orbits:
                drawn[f"{c.family}-{o}"] = (c.samples, c.source_file)
    if not drawn:
        return []
    out = []
    for c in cases:
        if is_draws(c):
            continue
        m = _MC_ID.fullmatch(c.base_case_id)
        if m and m["model"] is None and m["prefix"] in drawn and int(m["index"]) < drawn[m["prefix"]][0] \
                and str(int(m["index"])) == m["index"]:
            out.append(f"{c.source_file}: orbit ({c.orbit}): case id {c.base_case_id!r} is also the id of draw "
                       f"{int(m['index'])} of the dispersed family in {drawn[m['prefix']][1]}; rename the orbit "
                       "(or the family) so that no id ends in -mc<number>")
    return out


def select(cases, ids, exact=False):
    """The cases with the given ids, in registry order; unknown ids are an
    error. A dispersed case id selects that draw of its :class:`Draws`. A
    base id selects every model variant of its case, unless ``exact`` (an
    id then names one variant: ``case@model``, the paper's model's plain)."""
    from vtxo_validate.cases.draws import Draws, _alone
    if not ids:
        return list(cases)
    plain = [c for c in cases if not isinstance(c, Draws)]
    known = {c.case_id for c in plain} | {c.base_case_id for c in plain}
    picked = {}
    for k, d in enumerate(cases):
        if isinstance(d, Draws):
            got = d.selected(ids, exact)
            if got:
                picked[k] = got
                known |= set().union(*(g.only for g in got))
    missing = [i for i in ids if i not in known]
    if missing:
        hints = []
        for m in missing:
            near = difflib.get_close_matches(m, sorted(known), n=1)
            hints.append(f"no case {m!r}" + (f" (did you mean {near[0]!r}?)" if near else ""))
        raise RegistryError(["; ".join(hints) + "; `vtxo-validate cases` lists the ids"])
    want = set(ids)  # a case id selects all its model variants
    out = []
    for k, c in enumerate(cases):
        if isinstance(c, Draws):
            out += picked.get(k, [])
        elif c.case_id in want or (not exact and c.base_case_id in want):
            out.append(_alone(c) if getattr(c, "mc", None) else c)   # a draw picked by id is judged alone
    return out

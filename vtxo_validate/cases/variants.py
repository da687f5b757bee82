"""The models under test of a case: ``[model] names``, each model's options
and ``[gate.model.<name>]``, and a case's variant per model
(``<case>@<model>``)."""

import dataclasses
import re

from vtxo_validate import models
from vtxo_validate.errors import InputError, RegistryError

MODEL_GATE_KEYS = {"max_error_percent", "final_error_percent"}
VARIANT_RE = re.compile(r"[a-z0-9][a-z0-9._-]*")


def resolve_models(chk, doc, controlled, backend="encke"):
    """((name, options, gate), ...) of the file's [model] names (default: the
    paper's model), each model found and its options and [gate.model.<name>]
    checked; and the names to run."""
    from vtxo_validate import models
    tab = doc.get("model", {})
    if not isinstance(tab, dict):
        chk.bad("model", "must be a table", 'write it as `[model]` with names = ["calhoun-shah", ...]')
        tab = {}
    names = tab.get("names", [models.DEFAULT])
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        chk.bad("model.names", f"expected a non-empty list of model names, got {names!r}",
                'write e.g. names = ["calhoun-shah", "hcw"] (`vtxo-validate models` lists them)')
        names = [models.DEFAULT]
    if len(set(names)) != len(names):
        chk.bad("model.names", "names a model twice", "list each model once")
        names = list(dict.fromkeys(names))
    for k, v in tab.items():
        if k != "names" and (not isinstance(v, dict) or k not in names):
            chk.bad(f"model.{k}", "is not a table of options of a model in model.names",
                    f"add {k!r} to model.names, or remove [model.{k}]" if isinstance(v, dict) else
                    "the [model] table takes names = [...] and one [model.<name>] table of options per model")
    gates = (doc.get("gate", {}) or {}).get("model", {}) if isinstance(doc.get("gate", {}), dict) else {}
    if not isinstance(gates, dict):
        chk.bad("gate.model", "must be a table of [gate.model.<name>] tables", "write [gate.model.hcw] etc.")
        gates = {}
    for k in gates:
        if k not in names:
            chk.bad(f"gate.model.{k}", "is the gate of a model not in model.names", f"add {k!r} to model.names "
                    "or remove the table")
    out = []
    for name in names:
        try:
            m = models.get(name)
        except InputError as exc:
            chk.bad("model.names", str(exc), "see `vtxo-validate models`")
            continue
        given = tab.get(name, {}) or {}
        problems = models.option_problems(m, dict(given)) if isinstance(given, dict) else []
        for key, problem in problems:
            chk.bad(f"model.{name}.{key}", problem, "see `vtxo-validate models` for its options and their defaults")
        opts = dict(getattr(m, "options", {}) or {})
        if isinstance(given, dict) and not problems:
            opts.update(given)
        needs = getattr(m, "requires_epoch", None)
        if not problems and backend == "encke" and needs is not None and needs(opts):
            problems = [("axis", "needs the case's epoch")]
            chk.bad(f"model.{name}", f"model {m.name!r} with these options needs the case's epoch, and an encke "
                    "case has none", "use the model's defaults, or a satkit or gmat [truth] with epoch_utc")
        if any(m.name == o[0] for o in out):
            chk.bad("model.names", f"{name!r} is model {m.name!r} again", "list each model once")
            continue
        if not VARIANT_RE.fullmatch(str(m.name)):
            chk.bad("model.names", f"model {name!r} is called {m.name!r}, which cannot name a case",
                    "give the model a name of lower-case letters, digits, '-', '_' or '.'")
            continue
        if controlled and not getattr(m, "supports_control", False):
            chk.bad("model.names", f"model {m.name!r} has no PD control and this family has [control] gains",
                    "remove [control], or select models that fly the loop (calhoun-shah, calhoun-shah-ode45)")
            continue
        g = gates.get(name, {}) or {}
        if not isinstance(g, dict):
            chk.bad(f"gate.model.{name}", "must be a table", "write it as [gate.model.<name>]")
            g = {}
        chk.unknown(g, MODEL_GATE_KEYS | {"kind"}, f"gate.model.{name}")
        gate = {}
        for key in MODEL_GATE_KEYS & set(g):
            v = chk.number(g, key, f"gate.model.{name}", positive=True)
            if v is not None:
                gate[key] = v
        if "kind" in g:
            gate["kind"] = chk.gate_kind(g, f"gate.model.{name}")
        if not problems:
            out.append((m.name, tuple(sorted(opts.items())), tuple(sorted(gate.items())), name))
    return out


def model_variant(case, name, options=(), gate=(), spec=None):
    """The case with ``name`` as its model under test: its id is the base
    case id for the paper's model and ``<case id>@<model>`` for any other;
    [gate.model.<name>] thresholds replace the file's."""
    from vtxo_validate import models
    base = case.base_case_id
    mx, fin, kind = case.file_gate or (case.max_error_percent, case.final_error_percent, case.gate_kind)
    g = dict(gate)
    return dataclasses.replace(
        case, case_id=base if name == models.DEFAULT else f"{base}@{name}", base_id=base, model=name,
        model_spec=None if spec in (None, name) else spec, model_options=tuple(options),
        max_error_percent=g.get("max_error_percent", mx),
        final_error_percent=g.get("final_error_percent", fin), gate_kind=g.get("kind", kind),
        file_gate=(mx, fin, kind))


def with_models(cases, names, check=True):
    """The cases re-expanded for the models ``names`` (the CLI's --model, the
    API's models=): one variant per case and model, with the options and
    gates the case file gives that model (defaults otherwise). ``check``:
    a case a model refuses is a RegistryError naming its file and case
    (draws pass False and reject such a draw instead)."""
    seen, out = set(), []
    found = []
    for n in names:
        m = models.get(n)
        if not VARIANT_RE.fullmatch(str(m.name)):
            raise InputError(f"--model {n}: the model is called {m.name!r}, which cannot name a case; give it a "
                             "name of lower-case letters, digits, '-', '_' or '.'")
        if any(m.name == x.name for _, x in found):
            raise InputError(f"--model {n}: model {m.name!r} is selected twice; name each model once")
        found.append((n, m))
    for c in cases:
        if c.base_case_id in seen:
            continue
        seen.add(c.base_case_id)
        settings = {s[0]: s for s in c.model_settings}
        settings.update({s[3]: s for s in c.model_settings})
        for n, m in found:
            if (any(c.kp_s2) or any(c.kd_s)) and not getattr(m, "supports_control", False):
                raise InputError(f"--model {n}: {c.source_file}: case {c.base_case_id} has PD gains and model "
                                 f"{m.name!r} has no control; drop the model or the case")
            st = settings.get(n) or settings.get(m.name)
            opts = st[1] if st else tuple(sorted(models.check_options(m, {}).items()))
            out.append(model_variant(c, m.name, opts, st[2] if st else (), spec=n))
    if check:  # the models' own refusals, one line per case, before any truth runs
        from vtxo_validate.cases.checker import Checker
        problems, by_file = [], {}
        for c in out:
            by_file.setdefault(c.source_file, []).append(c)
        for f, cs in by_file.items():
            chk = Checker(f)
            refusals(chk, cs)
            problems += chk.problems
        if problems:
            raise RegistryError(problems)
    return out


def refused(cases):
    """{index in ``cases``: (key, problem, fix)} of every case a model under
    test refuses, before any truth runs: each model with a
    ``case_problems(batch, **options)`` (returning ``[(case index, problem,
    fix)]``) is asked once for all its variants among ``cases``, on a batch
    of their initial states."""
    from vtxo_validate.models.batch import batch_of
    groups = {}
    for k, c in enumerate(cases):
        groups.setdefault((c.model_spec or c.model, c.model_options), []).append(k)
    out = {}
    for (spec, opts), ks in groups.items():
        ask = getattr(models.get(spec), "case_problems", None)
        if ask is None:
            continue
        sub = [cases[k] for k in ks]
        try:
            found = ask(batch_of(sub), **dict(opts))
        except Exception as exc:  # a user's model: its check is its own
            for k in ks:
                out[k] = (f"model.{cases[k].model}", f"model {cases[k].model!r}: case_problems raised "
                          f"{type(exc).__name__}: {exc}", "fix the model's case_problems")
            continue
        for i, problem, fix in found:
            out[ks[i]] = (f"model.{sub[i].model}", f"{problem} (orbit {sub[i].orbit})", fix)
    return out


def refusals(chk, cases):
    """The cases no model refuses (:func:`refused`), each refusal reported
    to ``chk``, one line per case. In a dispersed family the line makes the
    draw a rejected one (:func:`vtxo_validate.cases.dispersion.draw_cases`)."""
    bad = refused(cases)
    for k in sorted(bad):
        chk.bad(*bad[k])
    return [c for k, c in enumerate(cases) if k not in bad]

"""Hints where a result rests on an assumption: a J2-aware model flown on a
point-mass truth, or a Keplerian model (the paper's among them) on a J2
truth, compares two different problems. Each gets a note beside its result
naming the option (``j2 = false``) or the truth that matches it.

Read from the manifest's ``provenance`` (what flew each family: its truth
and each model with its options), so a summary-only or streamed run gets
them too."""

#: The built-in models whose reference leader is Keplerian (point mass).
#: A user's model states nothing, and gets no hint.
KEPLERIAN = ("calhoun-shah", "calhoun-shah-ode45", "hcw", "yamanaka-ankersen", "second-order",
             "second-order-truncated")


def truth_has_j2(truth):
    """Whether a provenance entry's truth flies J2: the encke backend's
    ``perturbations``, or a real-environment field of degree 2 or more."""
    truth = truth or {}
    if truth.get("backend", "encke") == "encke":
        return "j2" in (truth.get("perturbations") or []) or "J2" in str(truth.get("force_model", ""))
    return int((truth.get("forces") or {}).get("gravity_degree") or 0) >= 2


def hint(entry):
    """The hint of one provenance entry ({family, truth, model}), or ""."""
    model = (entry.get("model") or {}).get("name", "")
    opts = (entry.get("model") or {}).get("options") or {}
    j2 = truth_has_j2(entry.get("truth"))
    if opts.get("j2") is True and not j2:
        return (f"{model} models J2 and this truth has none: give [model.{model}] j2 = false to fly its "
                "point-mass form, or a J2 truth ([truth] perturbations = [\"j2\"])")
    if j2 and (model in KEPLERIAN or opts.get("j2") is False) and model != "calhoun-shah-perturbed":
        return (f"{model} flies a Keplerian leader and this truth has J2: a J2-aware model (koenig-j2) matches "
                "it, or a point-mass truth (no [truth] perturbations; gravity_degree = 0)")
    return ""


def run_hints(manifest):
    """[(hint, [family, ...])]: each distinct hint of a run, with the
    families it applies to, in run order."""
    out = {}
    for entry in manifest.get("provenance") or []:
        h = hint(entry)
        if h:
            fams = out.setdefault(h, [])
            if entry.get("family") not in fams:
                fams.append(entry.get("family"))
    return list(out.items())


def family_hints(manifest):
    """{(family, model): hint} of a run's provenance."""
    return {(e.get("family"), (e.get("model") or {}).get("name")): hint(e) for e in manifest.get("provenance") or []
            if hint(e)}


def lines(manifest, width):
    """The terminal's lines: "hint: <families>: <hint>", wrapped."""
    from vtxo_validate.terminal import wrap
    out = []
    for h, fams in run_hints(manifest):
        out += wrap(f"{', '.join(fams)}: {h}", width, first="hint: ", rest="      ")
    return out


#: Below this initial separation the truth's absolute floor (about 1-2.5 nm
#: of rho on some formations, docs/accuracy.md) is part of the error read.
FLOOR_SEPARATION_KM = 1e-4


def floor_note(ids):
    """The note beside cases that start closer than FLOOR_SEPARATION_KM."""
    from vtxo_validate.terminal import count
    return (f"{count(len(ids), 'case')} ({', '.join(ids[:3])}{', ...' if len(ids) > 3 else ''}) "
            f"{'starts' if len(ids) == 1 else 'start'} under 10 cm apart: the truth's absolute floor (about 1-2.5 "
            "nm of rho, docs/accuracy.md) is part of the error read there, and can exceed the model's own")

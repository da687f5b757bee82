"""The case registry: TOML files in ``cases/``, one scenario family each.

A file is read, checked as a whole (every problem of every file is reported
at once, each naming the file, the key and the fix) and resolved into
:class:`Case` objects that carry everything the numerics need: mu, the
initial ECI states of both spacecraft, the time grid, gains and thresholds.
Nothing is run unless the whole registry is valid.
"""

import dataclasses
import difflib
import hashlib
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from vtxo_validate.constants import MU_EARTH_km3_s2, R_EARTH_EQ_km
from vtxo_validate.model.kepler import elements_to_state, period_s, semi_major_axis

_TOP_KEYS = {"family", "description", "formation", "control", "run", "gate", "orbit", "sweep", "analysis",
             "truth", "leader", "follower", "model", "dispersion"}
_SECTION_KEYS = {
    "formation": {"separation_km", "relative_velocity_km_s"},
    "control": {"kp_s2", "kd_s"},
    "run": {"orbits", "sample_step_s", "mu_km3_s2"},
    "gate": {"max_error_percent", "final_error_percent", "at", "baseline_tolerance_percent", "model", "percentile",
             "confidence"},
    "analysis": {"focal_m", "window_h", "sample_step_s", "apogee", "search_h"},
    "truth": {"perturbations", "backend", "epoch_utc", "gravity_model", "gravity_degree", "gravity_order",
              "sun", "moon", "srp", "drag"},
    "leader": {"mass_kg", "srp_area_m2", "cr", "drag_area_m2", "cd"},
    "follower": {"mass_kg", "srp_area_m2", "cr", "drag_area_m2", "cd"},
}
#: Perturbations the encke truth can add to the point-mass Earth.
PERTURBATIONS = ("j2",)
#: Truth backends: our Encke propagator, the real environment on satkit, and
#: GMAT itself (gmatpy, in process or through VTXO_GMAT_PYTHON).
BACKENDS = ("encke", "satkit", "gmat")
#: The VTXO pair's defaults for the real-environment backends. LeaderSat: the
#: lens craft, a 6U CubeSat at the CubeSat Design Specification's 6U mass
#: limit (12 kg); SRP area 0.1 m^2, its largest face (0.226 x 0.366 m) with
#: margin for the lens; drag area 0.07 m^2, the mean projected area of the
#: 0.1 x 0.226 x 0.366 m box (a quarter of its surface, Cauchy's formula), as
#: it turns with the pointing. FollowerSat: the ESPA-class detector craft (the
#: VTXO SmallSat study, Krizmanic et al., SPIE 11444, 2020), at the ESPA
#: port's 180 kg, 1.5 m^2. Cr 1.5 / 1.3 and Cd 2.2, the usual cannonball
#: values. The ballistic coefficients Cd A / m differ (0.0128 against 0.0183
#: m^2/kg), as do Cr A / m (0.0125 against 0.0108): drag and SRP are
#: differential. State your own in [leader]/[follower].
SPACECRAFT_DEFAULTS = {
    "leader": {"mass_kg": 12.0, "srp_area_m2": 0.1, "cr": 1.5, "drag_area_m2": 0.07, "cd": 2.2},
    "follower": {"mass_kg": 180.0, "srp_area_m2": 1.5, "cr": 1.3, "drag_area_m2": 1.5, "cd": 2.2},
}
#: [analysis] defaults: the paper's 1 km focal length, a 1 h window at the
#: second apogee, 10 s samples, best window centre searched within +-3 h.
ANALYSIS_DEFAULTS = {"focal_m": 1000.0, "window_h": 1.0, "sample_step_s": 10.0, "apogee": 2,
                     "search_h": 3.0}
_AT_KEYS = {"t_s", "orbits", "max_error_percent"}
#: Sweep keys: "<section>.<key>" for these sections (orbit keys apply to every orbit).
_SWEEPABLE = {"formation": {"separation_km", "relative_velocity_km_s"},
              "control": {"kp_s2", "kd_s"},
              "run": {"orbits", "sample_step_s", "mu_km3_s2"},
              "gate": {"max_error_percent", "final_error_percent", "baseline_tolerance_percent"},
              "orbit": {"sma_km", "ecc", "perigee_radius_km", "apogee_radius_km", "inc_deg",
                        "raan_deg", "aop_deg", "ta_deg", "max_error_percent"}}
#: Largest number of cases one file's sweep may expand to, and one registry
#: (every file, sweeps and plain [[orbit]] tables together) may hold.
MAX_SWEEP_CASES = 200_000
MAX_CASES = 200_000
_ORBIT_KEYS = {"name", "description", "sma_km", "ecc", "perigee_radius_km", "apogee_radius_km",
               "inc_deg", "raan_deg", "aop_deg", "ta_deg", "max_error_percent"}
_ANGLE_KEYS = ("inc_deg", "raan_deg", "aop_deg", "ta_deg")
_NAME_RE = re.compile(r"[a-z0-9][a-z0-9_.-]*")  # used with fullmatch: no trailing newline slips through
#: Largest sample count per case: 60 s samples over 100 GTO orbits are 64,000.
MAX_SAMPLES = 200_000
#: Lowest perigee altitude a drag truth flies: the conventional entry interface
#: (400,000 ft, 122 km, the altitude from which re-entry is analysed). Below it
#: the orbit decays within a revolution, and the integrator follows the fall
#: at ever smaller steps (a 12 km perigee ran for minutes).
DRAG_FLOOR_KM = 122.0

TEMPLATE = """\
family = "my-family"
description = "what this family checks"
[formation]
separation_km = [0.1, 0.0, 0.0]   # R_f^ref, ECI, follower minus leader
[run]
orbits = 4
sample_step_s = 60.0
[gate]
max_error_percent = 2.5
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0        # or sma_km + ecc
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0"""


from vtxo_validate.errors import InputError, RegistryError  # noqa: E402, F401  (RegistryError re-exported)


@dataclasses.dataclass(frozen=True)
class Case:
    """One resolved case: all inputs, in the numerics' units (km, km/s, s)."""

    case_id: str
    family: str
    orbit: str
    description: str
    source_file: str
    source_sha256: str
    elements: dict            # the orbit table as given, plus derived sma/ecc
    mu_km3_s2: float
    leader_state0_km_kms: tuple
    follower_state0_km_kms: tuple
    separation_km: tuple
    relative_velocity_km_s: tuple
    orbits: float
    period_s: float
    duration_s: float
    sample_step_s: float
    kp_s2: tuple              # 3x3, row-major
    kd_s: tuple
    max_error_percent: float
    final_error_percent: float | None = None     # optional threshold on the final error
    error_at: tuple = ()                         # ((t_s, max_error_percent), ...)
    baseline_tolerance_percent: float | None = None  # for `compare --baseline`
    sweep: tuple = ()                            # ((key, value), ...) that made this case
    analysis: dict | None = None                 # [analysis] settings: an analysis family
    perturbations: tuple = ()                    # [truth] perturbations, e.g. ("j2",)
    truth_backend: str = "encke"                 # [truth] backend
    epoch_utc: str | None = None                 # [truth] epoch_utc (satkit)
    forces: tuple = ()                           # ((key, value), ...): the satkit backend's forces
    leader_props: tuple = ()                     # ((key, value), ...): [leader] (satkit)
    follower_props: tuple = ()                   # ((key, value), ...): [follower] (satkit)
    model: str = "calhoun-shah"                  # the model under test of this case (a variant per model)
    model_spec: str | None = None                # how to load it, when not by its name ("module:attribute")
    model_options: tuple = ()                    # ((key, value), ...): [model.<name>] of that model
    base_id: str | None = None                   # the case id shared by its model variants (None: case_id)
    model_settings: tuple = ()                   # ((name, options, gate), ...) of every [model.*] of the file
    file_gate: tuple = ()                        # (max_error_percent, final_error_percent) before [gate.model.*]
    dispersion: tuple = ()                       # ((key, value), ...) drawn for this case ([dispersion])
    mc: tuple = ()                               # (index, samples, seed, rejected draws) of a dispersed case
    gate_percentile: float | None = None         # [gate] percentile: the family is gated on its statistics
    gate_confidence: float | None = None         # [gate] confidence: ... and on the pass fraction's lower bound

    @property
    def base_case_id(self):
        """The case id without the model: variants of one case share it (and their truth)."""
        return self.base_id or self.case_id

    def time_grid(self):
        """Samples from t = 0 every sample_step_s, plus the final instant."""
        t = np.arange(0.0, self.duration_s, self.sample_step_s)
        if self.duration_s - t[-1] > 1e-9 * self.duration_s:
            t = np.append(t, self.duration_s)
        else:
            t[-1] = self.duration_s
        return t

    def to_json(self):
        # Field by field (dataclasses.asdict deep-copies and costs 0.5 ms a case).
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["elements"] = dict(self.elements)
        d["sweep"] = [(k, list(v) if isinstance(v, (list, tuple)) else v) for k, v in self.sweep]
        if self.analysis is not None:
            d["analysis"] = dict(self.analysis)
        d["gains"] = {"kp_s2": d.pop("kp_s2"), "kd_s": d.pop("kd_s")}
        d["thresholds"] = {"max_error_percent": d.pop("max_error_percent"),
                           "final_error_percent": d.pop("final_error_percent"),
                           "error_at": [{"t_s": t, "max_error_percent": m} for t, m in d.pop("error_at")],
                           "baseline_tolerance_percent": d.pop("baseline_tolerance_percent"),
                           "percentile": d.pop("gate_percentile"), "confidence": d.pop("gate_confidence")}
        d["sweep"] = {k: v for k, v in d["sweep"]}
        drawn = d.pop("dispersion")
        mc = d.pop("mc")
        d["dispersion"] = None if not mc else {
            "index": mc[0], "samples": mc[1], "seed": mc[2],  # the family's rejections: manifest "families"
            "values": {k: list(v) if isinstance(v, tuple) else v for k, v in drawn}}
        d["model"] = {"name": d.pop("model"), "options": {k: v for k, v in d.pop("model_options")},
                      "case": self.base_case_id}
        spec = d.pop("model_spec")
        if spec:
            d["model"]["spec"] = spec
        d.pop("base_id")
        d.pop("model_settings")
        d.pop("file_gate")
        if d["analysis"] is None:
            d.pop("analysis")
        backend = d.pop("truth_backend")
        forces, lp, fp = dict(d.pop("forces")), dict(d.pop("leader_props")), dict(d.pop("follower_props"))
        epoch = d.pop("epoch_utc")
        if backend == "encke":
            d["truth"] = {"backend": "encke",
                          "force_model": "point-mass Earth" + "".join(f" + {p.upper()}" for p in d["perturbations"]),
                          "perturbations": list(d.pop("perturbations")), "mu_km3_s2": self.mu_km3_s2}
        else:
            d.pop("perturbations")
            lib = _backend_lib(backend)
            d["truth"] = {"backend": backend, "version": lib.version(), "epoch_utc": epoch,
                          "forces": forces, "mu_km3_s2": self.mu_km3_s2, "data_files": lib.data_files(),
                          "leader": lp, "follower": fp}
        for k in ("leader_state0_km_kms", "follower_state0_km_kms", "separation_km",
                  "relative_velocity_km_s"):
            d[k] = list(d[k])
        d["gains"] = {k: list(v) for k, v in d["gains"].items()}
        return d


class _Checker:
    def __init__(self, path):
        self.path = path
        self.problems = []

    def bad(self, key, what, fix):
        self.problems.append(f"{self.path}: {key}: {what}; {fix}")

    def number(self, table, key, where, *, required=True, default=None, positive=False,
               nonneg=False):
        full = f"{where}.{key}" if where else key
        if key not in table:
            if required:
                self.bad(full, "missing", f"add `{key} = <number>` to [{where or 'top level'}]")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.bad(full, f"expected a number, got {v!r}", f"write it as e.g. `{key} = 1.0`")
            return default
        v = float(v)
        if not math.isfinite(v):
            self.bad(full, f"not a finite number ({v})", "give a finite value")
            return default
        if positive and v <= 0:
            self.bad(full, f"must be > 0, got {v}", "give a positive value")
            return default
        if nonneg and v < 0:
            self.bad(full, f"must be >= 0, got {v}", "give a value >= 0")
            return default
        most, why = _BOUNDS.get(key, (MAX_ABS, "no quantity of a case file is that large"))
        if abs(v) > most:
            self.bad(full, f"{v:g} is larger than {most:g} ({why})", "give a physical value")
            return default
        return v

    def vector3(self, table, key, where, *, required=True, default=None):
        full = f"{where}.{key}"
        if key not in table:
            if required:
                self.bad(full, "missing", f"add `{key} = [x, y, z]` to [{where}]")
            return default
        v = table[key]
        if (not isinstance(v, list) or len(v) != 3
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            self.bad(full, f"expected three numbers, got {v!r}", f"write `{key} = [x, y, z]`")
            return default
        if not all(math.isfinite(float(x)) for x in v):
            self.bad(full, f"not all finite ({v})", "give three finite numbers")
            return default
        most, why = _BOUNDS.get(key, (MAX_ABS, "no quantity of a case file is that large"))
        if max(abs(float(x)) for x in v) > most:
            self.bad(full, f"a component is larger than {most:g} ({why})", "give a physical value")
            return default
        return tuple(float(x) for x in v)

    def unknown(self, table, allowed, where):
        for k in table:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = f"did you mean `{near[0]}`?" if near else \
                    f"allowed keys: {', '.join(sorted(allowed))}"
                self.bad(f"{where}.{k}" if where else k, "unknown key", f"remove it ({hint})")

    def gain(self, table, key):
        """A gain as a scalar (times I), three diagonal values, or a 3x3 matrix."""
        full = f"control.{key}"
        if key not in table:
            return (0.0,) * 9
        v = table[key]
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            a = None
        if a is None or isinstance(v, bool) or a.shape not in ((), (3,), (3, 3)) \
                or not np.all(np.isfinite(a)):
            self.bad(full, f"expected a finite number, 3 numbers or a 3x3 matrix, got {v!r}",
                     f"write e.g. `{key} = 1.0` (times the identity)")
            return (0.0,) * 9
        m = a * np.eye(3) if a.ndim == 0 else (np.diag(a) if a.ndim == 1 else a)
        return tuple(float(x) for x in m.ravel())


def _sweep_values(chk, key, spec):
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


def _value_label(v, i):
    """A case-id fragment for a sweep value: the number, or the index of a vector."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        # The shortest repr that round-trips: two distinct values never share
        # a label (``:g`` gave 1.0000001 and 1.0000002 both "1").
        f = float(v)
        return str(int(f)) if f.is_integer() and abs(f) < 1e15 else repr(f).replace("+", "")
    return str(i)


def _apply(d, sec, leaf, v):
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


def _expand_sweep(chk, doc):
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
        if sec not in _SWEEPABLE or leaf not in _SWEEPABLE[sec]:
            allowed = sorted(f"{s}.{k}" for s, ks in _SWEEPABLE.items() for k in ks)
            near = difflib.get_close_matches(key, allowed, n=1)
            chk.bad(f'sweep."{key}"', "not a sweepable key",
                    f"use one of {', '.join(allowed)}" + (f" (did you mean `{near[0]}`?)" if near else ""))
            continue
        vals = _sweep_values(chk, key, spec)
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
            _apply(d, sec, leaf, v)
            parts.append(f"{leaf}{_value_label(v, i)}")
            given.append((key, v))
        out.append((d, "-".join(parts), tuple(given)))
    return out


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


def dispersion_keys():
    """{section: {key}} of the keys a [dispersion] may draw."""
    from vtxo_validate.cases import dispersion
    allowed = {k: set(v) for k, v in _SWEEPABLE.items()}
    for sec, ks in dispersion.SPACECRAFT_KEYS.items():
        allowed.setdefault(sec, set()).update(ks)
    return allowed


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
    chk = _Checker(path)
    disp_spec = doc.pop("dispersion", None) if isinstance(doc, dict) else None
    variants = _expand_sweep(chk, doc)
    disp = None
    if disp_spec is not None:
        from vtxo_validate.cases import dispersion
        from vtxo_validate.cases.draws import MAX_STREAM_CASES
        disp = dispersion.parse(chk, disp_spec, dispersion_keys())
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
            c, p = _doc_cases(path, sha, d, suffix, given)
            cases += c
        else:
            # The file with every key at its distribution's median first: its
            # problems are the file's; then each draw on its own.
            import copy
            mid = copy.deepcopy(d)
            for key, v in disp.centre():
                sec, _, leaf = key.partition(".")
                _apply(mid, sec, leaf, list(v) if isinstance(v, tuple) else v)
            centre, p = _doc_cases(path, sha, mid, suffix, given)
            if not p and lazy:
                from vtxo_validate.cases.draws import Draws
                cases.append(Draws(
                    source_file=str(path), source_sha256=sha, text=raw.decode("utf-8"), suffix=suffix,
                    given=tuple(given), family=centre[0].family,
                    orbits=tuple(dict.fromkeys(c.orbit for c in centre)), samples=disp.samples,
                    seed=disp.seed, start=0, stop=disp.samples, centre=tuple(centre),
                    gate_percentile=centre[0].gate_percentile))
            elif not p:
                c, p = _dispersed_cases(path, sha, d, suffix, given, disp)
                cases += c
        problems += [x for x in p if x not in problems]
    return cases, problems


def _dispersed_cases(path, sha, doc, suffix, given, disp):
    """The cases of every draw of ``disp`` on one (sweep-expanded) document,
    ``<family>-<orbit>[-<sweep>]-mc<index>``. A draw that makes any of its
    cases invalid (a negative mass, a follower inside the Earth, ...) is
    rejected, counted on every case of the family's draws, and never
    clipped; a dispersion whose every draw is rejected is a problem."""
    import dataclasses
    kept, rejected = draw_cases(path, sha, doc, suffix, given, disp, range(disp.samples))
    if not kept:
        return [], [all_rejected(path, disp.samples, rejected[0])]
    return [dataclasses.replace(x, mc=(*x.mc[:3], len(rejected))) for x in kept], []


def all_rejected(path, samples, first):
    i, why = first
    return (f"{path}: dispersion: every one of its {samples:,} draws gives an invalid case (draw {i}: "
            f"{why}); narrow the distributions or bound them (truncnorm)")


def draw_cases(path, sha, doc, suffix, given, disp, indices):
    """(cases, rejected) of the draws ``indices`` of ``disp`` on one
    (sweep-expanded) document: the valid draws' cases, in draw order, each
    with its drawn values and ``mc = (index, samples, seed, None)``, and
    ``[(index, first problem)]`` of the draws that make any case invalid.
    Each draw's cases depend on (seed, index) alone."""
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
            _apply(d, sec, leaf, list(v) if isinstance(v, tuple) else v)
        c, p = _doc_cases(path, sha, d, f"{suffix}-mc{i}" if suffix else f"mc{i}", given)
        if p:
            rejected.append((i, p[0]))
        else:
            kept += [dataclasses.replace(x, dispersion=vals, mc=(i, disp.samples, disp.seed, None)) for x in c]
    return kept, rejected


def _follower_problem(state, mu):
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


def _gate_at(chk, gate):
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
        chk.unknown(tab, _AT_KEYS, where)
        if ("t_s" in tab) == ("orbits" in tab):
            chk.bad(where, "needs exactly one of t_s and orbits", "give the time as t_s or as orbits")
            continue
        t = chk.number(tab, "t_s", where, required=False, nonneg=True)
        o = chk.number(tab, "orbits", where, required=False, nonneg=True)
        m = chk.number(tab, "max_error_percent", where, positive=True)
        if (t is not None or o is not None) and m is not None:
            out.append((t, o, m, where))
    return out


#: Shortest run a case may ask for (satkit has no dense output over a run
#: of 1e-13 s, and no formation question is that short).
MIN_DURATION_S = 1.0
#: Fewest samples of the analyses' grid in an observation window.
MIN_WINDOW_SAMPLES = 10


def _analysis_settings(chk, doc):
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
    years = _backend_lib(backend).EPHEMERIS_YEARS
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
    years = _backend_lib(backend).EPHEMERIS_YEARS
    if end.year >= years[1]:
        out.append(("run.orbits", f"the run ends {end:%Y-%m-%d}, past the {backend} ephemeris's span "
                    f"({years[0]}-{years[1]})", "give an earlier epoch_utc or fewer orbits"))
    if drag and backend == "satkit":
        first, last = _backend_lib(backend).space_weather_span()
        if f"{start:%Y-%m-%d}" < first:
            out.append(("truth.drag", f"the run starts {start:%Y-%m-%d}, before the space-weather table ({first} to "
                        f"{last}): NRLMSISE-00 would fly on a made-up flux",
                        "switch drag off or give a later epoch_utc"))
        elif f"{end:%Y-%m-%d}" > last:
            out.append(("truth.drag", f"the run ends {end:%Y-%m-%d}, past the space-weather table ({first} to "
                        f"{last}): NRLMSISE-00 would fly on its last row held",
                        "switch drag off, give an earlier epoch_utc or fewer orbits"))
    return out


#: Largest magnitude of any number of a case file: its squares and cubes stay
#: finite in double precision (1e45), so no check overflows.
MAX_ABS = 1e15
#: Tighter bounds where the physics sets one: (largest magnitude, why).
_BOUNDS = {
    "sma_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "perigee_radius_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "apogee_radius_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "separation_km": (1e5, "the harness models formations, not two orbits (the breakdown scan ends at 1,000 km)"),
    "relative_velocity_km_s": (20.0, "faster than escape speed at the Earth's surface (11.2 km/s)"),
    "mu_km3_s2": (1.4e11, "the Sun's GM is 1.327e11 km^3/s^2"),
}
#: Largest entry of a gain matrix: 1e12 s^-2 is a pole of 1e6 rad/s.
MAX_GAIN = 1e12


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


def _backend_lib(backend):
    """The truth module of a real-environment backend."""
    from truth import gmat_backend, satkit_backend
    return {"satkit": satkit_backend, "gmat": gmat_backend}[backend]


def _truth_settings(chk, doc):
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


def _doc_settings(chk, doc):
    """The settings a document shares across its orbits, checked (None where bad)."""
    chk.unknown(doc, _TOP_KEYS, "")
    for sec, keys in _SECTION_KEYS.items():
        if sec in doc:
            if not isinstance(doc[sec], dict):
                chk.bad(sec, "must be a table", f"write it as `[{sec}]`")
                doc[sec] = {}
            chk.unknown(doc[sec], keys, sec)
    family = doc.get("family")
    if family is None:
        chk.bad("family", "missing", 'add `family = "<name>"` at the top of the file')
    elif not isinstance(family, str) or not _NAME_RE.fullmatch(family):
        chk.bad("family", f"{family!r} is not a valid name",
                "use lower-case letters, digits, '-', '_' or '.'")
        family = None
    desc = doc.get("description", "")
    analysis = _analysis_settings(chk, doc)
    backend, epoch, forces, props = _truth_settings(chk, doc)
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
        gm = _backend_lib(backend).GM_km3_s2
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
    at = _gate_at(chk, gate)
    pct, conf = _gate_statistics(chk, gate)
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
    model_settings = () if analysis is not None else tuple(_model_settings(chk, doc, any(kp) or any(kd), backend))
    return dict(family=family, desc=desc, analysis=analysis, perturbations=perturbations, sep=sep, relv=relv,
                kp=kp, kd=kd, orbits=orbits, step=step, mu=mu, thr=thr, final_thr=final_thr, base_tol=base_tol,
                at=at, backend=backend, epoch=epoch, forces=forces, props=props, model_settings=model_settings,
                percentile=pct, confidence=conf)


def _gate_statistics(chk, gate):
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

def _orbit_size(chk, ot, where):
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


_MODEL_GATE_KEYS = {"max_error_percent", "final_error_percent"}
_VARIANT_RE = re.compile(r"[a-z0-9][a-z0-9._-]*")


def _model_settings(chk, doc, controlled, backend="encke"):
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
        if not _VARIANT_RE.fullmatch(str(m.name)):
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
        chk.unknown(g, _MODEL_GATE_KEYS, f"gate.model.{name}")
        gate = {}
        for key in _MODEL_GATE_KEYS & set(g):
            v = chk.number(g, key, f"gate.model.{name}", positive=True)
            if v is not None:
                gate[key] = v
        if not problems:
            out.append((m.name, tuple(sorted(opts.items())), tuple(sorted(gate.items())), name))
    return out


def model_variant(case, name, options=(), gate=(), spec=None):
    """The case with ``name`` as its model under test: its id is the base
    case id for the paper's model and ``<case id>@<model>`` for any other;
    [gate.model.<name>] thresholds replace the file's."""
    from vtxo_validate import models
    base = case.base_case_id
    mx, fin = case.file_gate or (case.max_error_percent, case.final_error_percent)
    g = dict(gate)
    return dataclasses.replace(
        case, case_id=base if name == models.DEFAULT else f"{base}@{name}", base_id=base, model=name,
        model_spec=None if spec in (None, name) else spec, model_options=tuple(options),
        max_error_percent=g.get("max_error_percent", mx),
        final_error_percent=g.get("final_error_percent", fin), file_gate=(mx, fin))


def with_models(cases, names):
    """The cases re-expanded for the models ``names`` (the CLI's --model, the
    API's models=): one variant per case and model, with the options and
    gates the case file gives that model (defaults otherwise)."""
    from vtxo_validate import models
    seen, out = set(), []
    found = []
    for n in names:
        m = models.get(n)
        if not _VARIANT_RE.fullmatch(str(m.name)):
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
    return out


def _doc_cases(path, sha, doc, suffix="", given=()):
    """Check one (sweep-expanded) document and resolve its cases."""
    chk = _Checker(path)
    st = _doc_settings(chk, doc)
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
        elif not isinstance(name, str) or not _NAME_RE.fullmatch(name):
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
        chk.unknown(ot, _ORBIT_KEYS, where)
        sma, ecc = _orbit_size(chk, ot, where)
        ceiling = _backend_lib(backend).DRAG_CEILING_KM if backend != "encke" else None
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
        ang = [chk.number(ot, key, where) for key in _ANGLE_KEYS]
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
        bad_f = _follower_problem(follower, mu)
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
            model_settings=st["model_settings"], file_gate=(case_thr, final_thr),
            gate_percentile=st["percentile"], gate_confidence=st["confidence"]))
    if st["model_settings"] and analysis is None:
        cases = [model_variant(c, name, opts, gate, spec) for c in cases
                 for name, opts, gate, spec in st["model_settings"]]
    return cases, chk.problems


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
    if problems:
        raise RegistryError(problems)
    return [c for c in cases if analysis is None or (getattr(c, "analysis", None) is not None) == analysis]


def select(cases, ids):
    """The cases with the given ids, in registry order; unknown ids are an
    error. A dispersed case id selects that draw of its :class:`Draws`."""
    from vtxo_validate.cases.draws import Draws
    if not ids:
        return list(cases)
    plain = [c for c in cases if not isinstance(c, Draws)]
    known = {c.case_id for c in plain} | {c.base_case_id for c in plain}
    picked = {}
    for k, d in enumerate(cases):
        if isinstance(d, Draws):
            got = d.selected(ids)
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
        elif c.case_id in want or c.base_case_id in want:
            out.append(c)
    return out

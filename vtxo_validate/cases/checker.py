"""The case-file checker: each key's type, finiteness and physical bounds;
every problem is collected (file, key, what, fix), so a file's problems are
reported at once."""

import difflib
import math

import numpy as np

#: Largest magnitude of any number of a case file: its squares and cubes stay
#: finite in double precision (1e45), so no check overflows.
MAX_ABS = 1e15
#: Tighter bounds where the physics sets one: (largest magnitude, why).
BOUNDS = {
    "sma_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "perigee_radius_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "apogee_radius_km": (1.5e6, "the Earth's Hill sphere, beyond which no orbit is the Earth's"),
    "separation_km": (1e5, "the harness models formations, not two orbits (the breakdown scan ends at 1,000 km)"),
    "relative_velocity_km_s": (20.0, "faster than escape speed at the Earth's surface (11.2 km/s)"),
    "mu_km3_s2": (1.4e11, "the Sun's GM is 1.327e11 km^3/s^2"),
}
#: What a threshold means ([gate] kind): a requirement claims the model is
#: valid there; a regression ceiling only catches change (no claim of
#: validity), and every verdict says so.
GATE_KINDS = ("requirement", "regression")
#: Largest entry of a gain matrix: 1e12 s^-2 is a pole of 1e6 rad/s.
MAX_GAIN = 1e12


class Checker:
    def __init__(self, path):
        self.path = path
        self.problems = []

    def bad(self, key, what, fix):
        self.problems.append(f"{self.path}: {key}: {what}; {fix}")

    def gate_kind(self, gate, where):
        """[gate] kind (or [gate.model.<name>] kind): "requirement" (the
        default, a claim that the model is valid within the threshold) or
        "regression" (a ceiling that catches change, no claim of validity)."""
        kind = gate.get("kind", "requirement") if isinstance(gate, dict) else "requirement"
        if kind not in GATE_KINDS:
            self.bad(f"{where}.kind", f"must be one of {', '.join(repr(k) for k in GATE_KINDS)}, got {kind!r}",
                     'write kind = "requirement" (the model is claimed valid within the threshold) or kind = '
                     '"regression" (a ceiling that catches change)')
            return "requirement"
        return kind

    def number(self, table, key, where, *, required=True, default=None, positive=False,
               nonneg=False, example=1.0):
        full = f"{where}.{key}" if where else key
        if key not in table:
            if required:
                self.bad(full, "missing", f"add `{key} = <number>` to [{where or 'top level'}]")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.bad(full, f"expected a number, got {v!r}", f"write it as e.g. `{key} = {example!r}`")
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
        most, why = BOUNDS.get(key, (MAX_ABS, "no quantity of a case file is that large"))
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
        most, why = BOUNDS.get(key, (MAX_ABS, "no quantity of a case file is that large"))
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

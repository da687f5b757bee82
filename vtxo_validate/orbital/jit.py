"""Elementwise kernels compiled by heyoka's ``cfunc`` (LLVM, SIMD), for
the models' per-sample work.

A kernel is built once per process from heyoka expressions (heyoka keeps
the machine code on disk, ``~/.cache/heyoka``, so a machine compiles it
once) and evaluated on (inputs, points) arrays. Two rules keep a case's
numbers independent of its batch, bit for bit:

- every point goes through the SIMD path: the points are padded to a
  whole number of SIMD widths (the scalar remainder loop may call another
  sin or cos, whose last bits differ);
- nothing in a kernel couples the lanes of a SIMD vector. heyoka's own
  ``kepE`` iterates until every lane of a vector has converged, so a
  lane's root depends on its neighbours' (measured: 38 of 1,140 roots
  moved by an ulp with the neighbour); the kernels here solve Kepler's
  equation by a fixed number of Halley steps instead and return their
  residual, which the caller checks.

Where heyoka is missing (it has Linux wheels only), or with ``VTXO_JIT=0``,
:func:`available` is false and the callers take their numpy path, which is
also the kernels' oracle in the tests.
"""

import os
import sys

import numpy as np

_KERNELS = {}
#: Largest scaled Kepler residual (:func:`halley_kepler`'s) a sample may
#: leave: 16 eps, twice the numpy solver's stopping bound (8 eps (1 + |M|),
#: :mod:`vtxo_validate.orbital.newton`). A miss means a start outside the
#: fixed steps' reach, and the caller hands the case back.
MAX_RESIDUAL = 16 * np.finfo(float).eps
#: ``VTXO_JIT=0`` in the environment turns every kernel off (the numpy paths
#: run instead); the benchmarks set it to time those as their baseline.
ENABLED = os.environ.get("VTXO_JIT", "1") != "0"


def heyoka():
    """heyoka, imported without its optional sympy bridge (0.27 s of import
    this project never uses); None where it is not installed."""
    if "heyoka" in sys.modules:
        return sys.modules["heyoka"]
    hide = "sympy" not in sys.modules
    if hide:
        sys.modules["sympy"] = None
    try:
        import heyoka as hy
    except ImportError:
        return None
    finally:
        if hide and sys.modules.get("sympy", 0) is None:
            del sys.modules["sympy"]
    if os.environ.get("VTXO_HEYOKA_DISKCACHE") == "0":   # see check_disk_cache
        hy.llvm_state.set_diskcache_enabled(False)
    return hy


def disk_cache_path():
    """Where heyoka keeps its compiled code: $XDG_CACHE_HOME/heyoka, else
    ~/.cache/heyoka (heyoka's own rule, as its get_diskcache_path reads)."""
    from pathlib import Path
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "heyoka"


def check_disk_cache():
    """None where heyoka's on-disk cache is usable (or heyoka is not asked
    to use it); else the one line to say, once: heyoka would log a warning
    on stdout at every compile, in every process. The cache is then turned
    off for this process and its workers (``VTXO_HEYOKA_DISKCACHE=0``): the
    kernels compile in each process (about 1 s) instead. Checked without
    importing heyoka."""
    if os.environ.get("VTXO_HEYOKA_DISKCACHE") == "0":
        return None
    path = disk_cache_path()
    probe = path
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if path.exists() and not path.is_dir():
        why = "is a file, not a folder"
    elif not os.access(probe, os.W_OK):
        why = f"cannot be written ({probe} is read-only)"
    else:
        return None
    os.environ["VTXO_HEYOKA_DISKCACHE"] = "0"
    if "heyoka" in sys.modules:
        sys.modules["heyoka"].llvm_state.set_diskcache_enabled(False)
    return (f"vtxo-validate: heyoka's on-disk cache {path} {why}; its compiled code is not kept (each process "
            "compiles it again, about 1 s). Fix: remove or repair that path, or point XDG_CACHE_HOME at a "
            "writable folder")


def available():
    return ENABLED and heyoka() is not None


class HeyokaOps:
    """The few functions the shared formulas call, on heyoka expressions
    (:data:`vtxo_validate.orbital.brouwer.NUMPY` is their numpy twin)."""

    def __init__(self, hy):
        self.hy = hy
        self.sqrt, self.sin, self.cos, self.atan2 = hy.sqrt, hy.sin, hy.cos, hy.atan2

    def positive(self, x):
        return self.hy.gt(x, 0.0)

    def where(self, cond, a, b):
        hy = self.hy
        return hy.select(cond, a if isinstance(a, hy.expression) else hy.expression(float(a)),
                         b if isinstance(b, hy.expression) else hy.expression(float(b)))


class Kernel:
    """A compiled map of ``nin`` inputs to ``nout`` outputs per point.
    ``build(hy, ops)`` returns (input variables, output expressions)."""

    def __init__(self, key, build):
        hy = heyoka()
        ins, outs = build(hy, HeyokaOps(hy))
        self.nin, self.nout = len(ins), len(outs)
        self.width = hy.recommended_simd_size()
        self.cf = hy.cfunc(outs, vars=list(ins), batch_size=self.width)

    def by_cases(self, N, T, fill, emit, lengths=None, samples=4096):
        """Evaluate over N cases of T samples each (of which the first
        ``lengths[i]`` are case i's own), a few cases at a time, about
        ``samples`` points: the inputs are written and read in cache, no
        buffer of the whole batch's inputs is faulted in, and a chunk runs
        to its longest case's length only. ``fill(buf, cases, w)`` writes
        the inputs (nin, c, w) of the cases of slice ``cases`` on their
        first w samples; ``emit(out, cases, w)`` takes their outputs
        (nout, c, w)."""
        lengths = np.full(N, T) if lengths is None else np.minimum(np.asarray(lengths), T)
        c = max(1, samples // max(T, 1))
        # One flat buffer each for inputs and outputs, reused by every chunk
        # (a buffer per chunk size faulted fresh pages in for each case).
        most = c * T + self.width
        flat_in, flat_out = np.empty(self.nin * most), np.empty(self.nout * most)
        for a in range(0, N, c):
            b = min(N, a + c)
            w = int(lengths[a:b].max(initial=0))
            m = (b - a) * w
            if m == 0:
                continue
            mp = m + (-m % self.width)
            inp = flat_in[:self.nin * mp].reshape(self.nin, mp)
            out = flat_out[:self.nout * mp].reshape(self.nout, mp)
            fill(inp[:, :m].reshape(self.nin, b - a, w), slice(a, b), w)
            if m < inp.shape[1]:  # the padding repeats a real point
                inp[:, m:] = inp[:, :1]
            self.cf(inp, outputs=out)
            emit(out[:, :m].reshape(self.nout, b - a, w), slice(a, b), w)


def kernel(key, build):
    """The kernel of ``key``, built by ``build`` on first use in a process."""
    k = _KERNELS.get(key)
    if k is None:
        k = _KERNELS[key] = Kernel(key, build)
    return k


def danby(hy, M, e):
    """Danby's start for Kepler's equation, M + 0.85 e sgn(sin M) (Vallado,
    sec. 2.2), on any branch of M: five Halley steps reach round-off from it
    to e = 0.99 (tests/test_model_stm.py)."""
    return M + 0.85 * e * hy.select(hy.gt(hy.sin(M), 0.0), hy.expression(1.0), hy.expression(-1.0))


def halley_kepler(hy, E, e, M, steps):
    """E of Kepler's equation E - e sin E = M by ``steps`` Halley steps from
    the start E (expressions; E on M's branch), with its sin, cos and the
    residual left, scaled as numpy's solver scales its stopping bound:
    (E - e sin E - M) / (1 + |M|), at round-off when below 16 eps (the
    numpy solver stops at 8 eps). Cubic convergence: a start within 1e-2
    rad is at round-off after three steps, Danby's after five to e = 0.99."""
    for _ in range(steps):
        s, c = hy.sin(E), hy.cos(E)
        f = E - e * s - M
        d1 = 1.0 - e * c
        E = E - f / (d1 - 0.5 * f * e * s / d1)
    s, c = hy.sin(E), hy.cos(E)
    return E, s, c, (E - e * s - M) / (1.0 + hy.sqrt(M * M))

"""GMAT itself as a truth backend (PyPI ``gmatpy``, GMAT's standalone engine;
it needs Python >= 3.12).

Where ``gmatpy`` imports, it runs in this process; otherwise in the
interpreter named by the environment variable ``VTXO_GMAT_PYTHON`` (a
Python >= 3.12 with ``gmatpy==0.2.1`` installed), fed JSON on its standard
input. GMAT co-propagates the two spacecraft in one propagator
(``propagate_many``), with its EGM96 or JGM3 field, Sun and Moon point
masses, cannonball SRP and Jacchia-Roberts drag at a constant flux
(F10.7 = F10.7a = 150, Kp = 3), RungeKutta89 at accuracy 1e-12, states in
EarthMJ2000Eq. The GM is the field's, 398600.4415 km^3/s^2.
"""

import json
import os
import subprocess

import numpy as np

from .errors import BackendError

#: Gravity models gmatpy ships and the highest degree of each.
GRAVITY_MODELS = {"EGM96": 360, "JGM3": 70}
GM_km3_s2 = 398600.4415
ACCURACY = 1e-12
#: GMAT ships DE405, which spans 1599-2201.
EPHEMERIS_YEARS = (1600, 2200)
#: Jacchia-Roberts is defined from 90 to 2,500 km altitude.
DRAG_CEILING_KM = 2500.0
ENV = "VTXO_GMAT_PYTHON"

#: The driver: run by the interpreter with gmatpy, one JSON request of many
#: cases on stdin, one JSON answer on stdout. Shared with the in-process path.
DRIVER = r'''
import json, sys, time
import gmatpy

def run(req):
    tic = time.perf_counter()
    out = []
    for c in req["cases"]:
        f = c["forces"]
        forces = gmatpy.ForceModel(gravity_model=f["gravity_model"], degree=f["gravity_degree"],
                                   order=f["gravity_order"], sun=f["sun"], moon=f["moon"], srp=f["srp"],
                                   drag=f["drag"])
        craft = {k: gmatpy.Spacecraft(**{p: c[k + "_props"][p] for p in
                                          ("mass_kg", "drag_area_m2", "srp_area_m2", "cd", "cr")})
                 for k in ("leader", "follower")}
        res = gmatpy.propagate_many({"leader": c["leader0"], "follower": c["follower0"]}, c["epoch_utc"], c["t_s"],
                                    forces=forces, spacecraft=craft, accuracy=req["accuracy"])
        out.append({k: [list(s.state) for s in res[k]] for k in ("leader", "follower")})
    return {"gmatpy": gmatpy.__version__, "cases": out, "compute_s": time.perf_counter() - tic}

if __name__ == "__main__":
    json.dump(run(json.load(sys.stdin)), sys.stdout)
'''


def _in_process():
    try:
        import gmatpy  # noqa: F401
    except ImportError:
        return False
    return True


_AVAILABLE = {}


def available():
    """(True, how) where GMAT can run, else (False, what to do); probed once
    per value of the environment variable."""
    key = os.environ.get(ENV)
    if key not in _AVAILABLE:
        _AVAILABLE[key] = _probe()
    return _AVAILABLE[key]


def _probe():
    if _in_process():
        return True, "in process"
    exe = os.environ.get(ENV)
    if not exe:
        return False, (f"GMAT's gmatpy needs Python >= 3.12 and does not import here: set {ENV} to such an "
                       "interpreter with gmatpy installed (python3.12 -m venv v && v/bin/pip install "
                       f"gmatpy==0.2.1 && export {ENV}=$PWD/v/bin/python)")
    try:
        r = subprocess.run([exe, "-c", "import gmatpy, sys; print(gmatpy.__version__, sys.version_info[:2])"],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{ENV}={exe}: cannot run it ({exc}); name a Python >= 3.12 with gmatpy installed"
    if r.returncode != 0:
        return False, f"{ENV}={exe}: gmatpy does not import there; install it: {exe} -m pip install gmatpy==0.2.1"
    return True, f"{exe} (gmatpy {r.stdout.split()[0]})"


def data_files():
    """The data files a run uses, for provenance."""
    return ["gmatpy's DE405, EGM96/JGM3, EOP and leap seconds"]


def version():
    ok, how = available()
    return f"gmatpy, {how}" if ok else "gmatpy unavailable"


def propagate(leader0, follower0, t_eval, n_eval, epochs_utc, forces, leader_props, follower_props):
    """Same contract as :func:`truth.satkit_backend.propagate`, on GMAT."""
    leader0 = np.atleast_2d(np.asarray(leader0, dtype=float))
    follower0 = np.atleast_2d(np.asarray(follower0, dtype=float))
    t_eval = np.atleast_2d(np.asarray(t_eval, dtype=float))
    N, T = t_eval.shape
    req = {"accuracy": ACCURACY, "cases": [
        {"leader0": list(leader0[i]), "follower0": list(follower0[i]), "epoch_utc": epochs_utc[i],
         "t_s": [float(x) for x in t_eval[i, :int(n_eval[i])]], "forces": dict(forces[i]),
         "leader_props": dict(leader_props[i]), "follower_props": dict(follower_props[i])} for i in range(N)]}
    if _in_process():
        ns = {"__name__": "truth.gmat_backend.driver"}
        exec(compile(DRIVER, "truth.gmat_backend.DRIVER", "exec"), ns)
        try:
            ans = ns["run"](req)
        except Exception as exc:  # gmatpy's own failure: its installation, not our code
            raise BackendError(f"GMAT (gmatpy in this interpreter) failed: {type(exc).__name__}: {exc}; "
                               "reinstall gmatpy==0.2.1") from None
        where = "gmatpy in this interpreter"
    else:
        ok, why = available()
        if not ok:
            raise BackendError(why)
        exe = os.environ[ENV]
        where = f"{ENV}={exe}"
        try:
            r = subprocess.run([exe, "-c", DRIVER], input=json.dumps(req), capture_output=True, text=True)
        except OSError as exc:
            raise BackendError(f"{where}: cannot run it ({exc}); name a Python >= 3.12 with gmatpy==0.2.1") from None
        said = (r.stderr.strip() or r.stdout.strip())[-300:].replace("\n", " | ") or "nothing"
        if r.returncode != 0:
            raise BackendError(f"{where}: GMAT failed (exit {r.returncode}; it said: {said}); fix the GMAT "
                               f"installation {ENV} names (gmatpy==0.2.1), or unset it") from None
        try:
            ans = json.loads(r.stdout)
        except ValueError:
            raise BackendError(f"{where}: GMAT answered what is not JSON ({r.stdout.strip()[:200]!r}; stderr: "
                               f"{said}); fix the GMAT installation {ENV} names (gmatpy==0.2.1)") from None
    out = np.full((N, T, 12), np.nan)
    try:
        cases = ans["cases"]
        if len(cases) != N:
            raise ValueError(f"{len(cases)} cases for the {N} asked")
        # compute_s: GMAT's own time for the propagations, its start-up excluded.
        meta = {"gmatpy": ans["gmatpy"], "compute_s": ans["compute_s"]}
        for i, c in enumerate(cases):
            k = int(n_eval[i])
            L, F = np.array(c["leader"], dtype=float), np.array(c["follower"], dtype=float)
            out[i, :k, 0:6] = L
            out[i, :k, 6:12] = F - L
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise BackendError(f"{where}: GMAT's answer is not states of the cases asked ({type(exc).__name__}: "
                           f"{exc}); fix the GMAT installation (gmatpy==0.2.1)") from None
    return out[..., 0:6], out[..., 6:12], meta

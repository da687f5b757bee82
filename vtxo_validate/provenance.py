"""What a run's numbers depend on besides its inputs: the numerical
libraries' versions and a hash of the numerics' source. The manifest records
them, and the campaign's resume key hashes them, so that an edit or another
library version recomputes the batches it could change."""

import hashlib
import json
from pathlib import Path

_FINGERPRINT = None


def library_versions():
    """The versions that can change a case's numbers besides our own source."""
    from importlib.metadata import version

    import numpy

    import truth
    from truth import satkit_backend
    out = {"numpy": numpy.__version__, "scipy": version("scipy"), "truth": truth.integrator_version()}
    if satkit_backend.available():
        out["satkit"] = f"{version('satkit')}, data {version('satkit-data')}, iers {version('astropy-iers-data')}"
    return out


def fingerprint_of(versions):
    """The version, a hash of the numerics' source (every module of
    vtxo_validate/ and truth/) and ``versions``: any edit, committed or not,
    or another numerical library invalidates earlier batches."""
    from vtxo_validate._version import __version__
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for pkg in (root, root.parent / "truth"):
        for f in sorted(pkg.rglob("*.py")):
            h.update(str(f.relative_to(pkg)).encode() + b"\0" + f.read_bytes())
    h.update(json.dumps(versions, sort_keys=True).encode())
    return f"{__version__}+{h.hexdigest()[:16]}"


def code_fingerprint():
    """:func:`fingerprint_of` this process's libraries, computed once."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        _FINGERPRINT = fingerprint_of(library_versions())
    return _FINGERPRINT

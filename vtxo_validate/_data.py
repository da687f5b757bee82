"""Where the shipped data lies: the case registry and the committed baselines.

An installed wheel carries them as package data (``vtxo_validate/_registry``,
``vtxo_validate/_baseline``, mapped from the checkout's ``cases/`` and
``results/baseline/`` by pyproject.toml); a checkout (editable install)
reads them in place.
"""

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def _first(*candidates):
    for p in candidates:
        if p.is_dir():
            return p
    return candidates[-1]


def registry_dir():
    """The built-in case registry."""
    return _first(_HERE / "_registry", _HERE.parent / "cases")


def baseline_dir():
    """The committed baseline curves."""
    return _first(_HERE / "_baseline", _HERE.parent / "results" / "baseline")

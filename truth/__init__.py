"""Independent truth propagator for the VTXO pair.

Imports numpy, scipy and heyoka (a kept integrator library), never
``vtxo_validate``; keeps its own constants. :func:`propagate` integrates both
spacecraft (point-mass Earth, with J2 and the follower's PD thrust as
options) in the Encke form of :mod:`truth.propagate`, by one of two
integrators of its own choosing:

- ``"taylor"`` (the default where heyoka is installed): heyoka's adaptive
  Taylor method in SIMD batches (:mod:`truth.taylor`); rho within 0.002 mm of
  exact Kepler over four orbits;
- ``"dop853"``: our batched Dormand-Prince 8(5,3) (:mod:`truth.propagate`);
  rho within 0.41 mm. The cross-check of the first, and the fallback.

``kepler_propagate`` is the exact two-body oracle both are tested against.
"""

from . import taylor
from .constants import GM_EARTH_IERS2010_km3_s2
from .kepler import kepler_propagate, state_to_elements
from .propagate import propagate as propagate_dop853

__all__ = ["GM_EARTH_IERS2010_km3_s2", "default_integrator", "integrator_version", "kepler_propagate",
           "propagate", "propagate_dop853", "state_to_elements"]

INTEGRATORS = ("taylor", "dop853")


def default_integrator():
    """``"taylor"`` where heyoka imports, else ``"dop853"``."""
    return "taylor" if taylor.available() else "dop853"


def integrator_version(name=None):
    """A label of the integrator and its library version, for provenance."""
    name = name or default_integrator()
    if name == "taylor":
        import heyoka
        return f"taylor (heyoka {heyoka.__version__}, tol {taylor.TOL:g})"
    return "dop853 (truth.propagate, rtol 1e-13)"


def propagate(leader0, follower0, t_eval, mu, n_eval=None, control=None, j2=None, integrator=None, **kw):
    """Propagate a batch of leader/follower pairs; the contract of
    :func:`truth.propagate.propagate`. ``integrator``: "taylor", "dop853" or
    None for :func:`default_integrator`; ``kw`` (tolerances) go to dop853."""
    name = integrator or default_integrator()
    if name == "taylor":
        if kw:
            raise TypeError(f"truth.propagate: {sorted(kw)} apply to the dop853 integrator only")
        return taylor.propagate(leader0, follower0, t_eval, mu, n_eval=n_eval, control=control, j2=j2)
    if name != "dop853":
        raise ValueError(f"truth.propagate: integrator {name!r} is not one of {INTEGRATORS}")
    return propagate_dop853(leader0, follower0, t_eval, mu, n_eval=n_eval, control=control, j2=j2, **kw)

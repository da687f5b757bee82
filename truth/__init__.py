"""Independent truth propagator for the VTXO pair.

Imports numpy and scipy only, never ``vtxo_validate``; keeps its own
constants. ``propagate`` integrates both spacecraft (point-mass Earth, with
J2 and the follower's PD thrust as options); ``kepler_propagate`` is the
exact two-body oracle the integrator is tested against.
"""

from .constants import GM_EARTH_IERS2010_km3_s2
from .kepler import kepler_propagate, state_to_elements
from .propagate import propagate

__all__ = ["GM_EARTH_IERS2010_km3_s2", "kepler_propagate", "propagate", "state_to_elements"]

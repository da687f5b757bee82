import numpy as np
import pytest
from hypothesis import settings

from vtxo_validate.orbital.kepler import elements_to_state, period_s

# The fuzzer's profiles (tests/test_fuzz.py): `ci`, the default, is bounded
# and reproducible (the same examples on every machine); `long` hunts
# locally: python3 -m pytest tests/test_fuzz.py --hypothesis-profile long
settings.register_profile("ci", max_examples=100, derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("long", max_examples=1500, deadline=None)
settings.load_profile("ci")

MU = 398600.4418  # km^3/s^2, IERS 2010 (the registry default)


@pytest.fixture(autouse=True)
def _raise_on_fp_errors():
    # Fail loudly: an overflow or invalid operation in the numerics is a bug.
    with np.errstate(all="raise", under="ignore"):  # underflow to 0 is harmless
        yield


def leader_state(sma, ecc, inc_deg, raan_deg, aop_deg, ta_deg, mu=MU):
    return elements_to_state(sma, ecc, *np.radians([inc_deg, raan_deg, aop_deg, ta_deg]), mu)


#: Orbits that cannot hide bugs beside the paper's equatorial GTO: eccentric,
#: inclined, every angle nonzero, plus circular and equatorial singular sets.
ORBITS = {
    "paper-gto": (24471.0, 35386.0 / 48942.0, 0.0, 0.0, 0.0, 0.0),
    "skewed-gto": (24471.0, 0.723, 28.5, 40.0, 178.0, 33.0),
    "molniya": (26600.0, 0.74, 63.4, 300.0, 270.0, 10.0),
    "leo-circular": (6778.0, 0.0, 51.6, 120.0, 0.0, 45.0),
    "geo": (42164.0, 0.0, 0.0, 0.0, 0.0, 0.0),
}


def grid(state, mu=MU, orbits=4.0, step=60.0):
    T = orbits * period_s(state, mu)
    return np.append(np.arange(0.0, T, step), T)

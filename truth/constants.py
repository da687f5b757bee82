"""Physical constants of the truth propagator.

Kept apart from ``vtxo_validate.constants`` on purpose: the truth side must not
share a number (or a bug) with the model under test.
"""

#: Earth's gravitational parameter, IERS Conventions (2010), Table 1.1
#: (GM_E = 3.986004418e14 m^3/s^2, the EGM2008/WGS-84 value).
GM_EARTH_IERS2010_km3_s2 = 398600.4418

"""Physical constants of the truth propagator.

Kept apart from ``vtxo_validate.constants`` on purpose: the truth side must not
share a number (or a bug) with the model under test.
"""

#: Earth's gravitational parameter, IERS Conventions (2010), Table 1.1
#: (GM_E = 3.986004418e14 m^3/s^2, the EGM2008/WGS-84 value).
GM_EARTH_IERS2010_km3_s2 = 398600.4418

#: Earth's J2 and reference radius, EGM2008 (Pavlis et al., JGR 117, 2012):
#: normalized C20 = -4.84165143790815e-4, so J2 = -sqrt(5) C20.
J2_EARTH_EGM2008 = 1.0826261738522e-3
R_EARTH_EGM2008_km = 6378.1363

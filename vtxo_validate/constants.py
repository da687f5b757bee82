"""Constants of the harness and of the model under test.

The truth propagator keeps its own copies (``truth/constants.py``), so that
one wrong digit cannot hide in both; tests/test_independence.py compares
the two where they name the same number.
"""

#: Earth's gravitational parameter, IERS Conventions (2010), Table 1.1
#: (GM_E = 3.986004418e14 m^3/s^2, the EGM2008/WGS-84 value). The default of
#: a case's ``mu_km3_s2``.
MU_EARTH_km3_s2 = 398600.4418

#: Earth's equatorial radius, IERS Conventions (2010), Table 1.1
#: (a_E = 6378136.6 m). A perigee below it is refused.
R_EARTH_EQ_km = 6378.1366

#: Earth's J2 and its reference radius, EGM2008 (Pavlis et al., JGR 117,
#: 2012: normalized C20 = -4.84165143790815e-4, so J2 = -sqrt(5) C20), for
#: the J2 gradient of the calhoun-shah-perturbed model. The encke truth keeps
#: its own copy; tests/test_independence.py compares them.
J2_EARTH = 1.0826261738522e-3
R_EARTH_J2_km = 6378.1363

#: Cases a family's figures draw (vtxo_validate.plots.MAX_CASES_PER_FIGURE),
#: here so that choosing them imports no matplotlib.
FIGURE_CASES = 24

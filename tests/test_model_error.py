"""The model's error against truth: the paper's validation figures, and the
error shrinking with the separation as a linearization must."""

import numpy as np
import pytest

from vtxo_validate.cases.registry import load_registry
from vtxo_validate.pipeline.engine import run_cases


@pytest.fixture(scope="module")
def paper_results():
    cases = [c for c in load_registry() if c.case_id in ("drift-100m-gto", "drift-1000m-gto")]
    return {r["case"].case_id: r for r in run_cases(cases)}


#: The truth's rho floor: below 1 mm against exact Kepler over four orbits on
#: every registry case (tests/test_truth.py measures it). The linear model's
#: closed form is exact to round-off (1e-13 of the separation,
#: tests/test_linear.py). So an error percent is known to
#: 100 * TOL_RHO_KM / |rho| percentage points, and nothing looser is allowed.
TOL_RHO_KM = 1e-6


def _max_error_and_tolerance(r):
    """The max error percent of a result, and its tolerance in percentage
    points from the truth floor at the separation where the maximum is."""
    k = int(np.argmax(r["error_percent"]))
    return r["error_percent"][k], 100.0 * TOL_RHO_KM / r["separation_km"][k]


def _exact_kepler_error(r):
    """The same curve with the truth replaced by exact Kepler for both
    spacecraft (truth.kepler_propagate: the integrator's independent oracle)."""
    import truth
    c = r["case"]
    t = r["t_s"][None]
    rho = (truth.kepler_propagate(np.array([c.follower_state0_km_kms]), t, c.mu_km3_s2)
           - truth.kepler_propagate(np.array([c.leader_state0_km_kms]), t, c.mu_km3_s2))[0, :, :3]
    return 100.0 * np.linalg.norm(r["rho_linear_km"] - rho, axis=1) / np.linalg.norm(rho, axis=1)


@pytest.mark.parametrize("case_id,measured_percent,final_km,paper", [
    # measured_percent: this harness's figure since issue 2 (CHANGELOG 0.1.0), to the
    # 5 digits it printed; the paper's own figures ("around 2 %" at 100 m, Figure 2; "close to
    # 10 %" and over 2,000 km apart at 1,000 m, Figure 4) are the range it must sit in.
    ("drift-100m-gto", 1.0494, 245.132, (0.5, 2.5)),
    ("drift-1000m-gto", 10.433, 2436.911, (8.0, 12.0)),
])
def test_paper_validation_figures(paper_results, case_id, measured_percent, final_km, paper):
    r = paper_results[case_id]
    mx, tol_pp = _max_error_and_tolerance(r)
    # Against exact Kepler, sample by sample, within the truth floor.
    ref = _exact_kepler_error(r)
    assert np.max(np.abs(r["error_percent"] - ref)) <= 100.0 * TOL_RHO_KM / r["separation_km"].min()
    # The recorded figure, to the digits it was recorded with (half a unit in the last digit,
    # plus the floor): a regression of 1e-4 pp is caught.
    half_ulp = 0.5 * 10.0 ** -(5 - len(str(int(measured_percent))))
    assert abs(mx - measured_percent) <= half_ulp + tol_pp, mx
    assert r["summary"]["final_separation_km"] == pytest.approx(final_km, abs=5e-4 + TOL_RHO_KM)
    assert paper[0] <= mx <= paper[1]


def test_error_is_second_order_in_the_separation():
    """Halving the offset halves the relative error (the neglected term is
    quadratic), on an inclined eccentric orbit with a skew offset."""
    import dataclasses
    base = [c for c in load_registry() if c.case_id == "drift-100m-gto-inclined"][0]
    cases = []
    for k, scale in enumerate((0.4, 0.2, 0.1)):
        sep = tuple(scale * np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]))
        f0 = tuple(np.array(base.leader_state0_km_kms) + np.concatenate([sep, [0, 0, 0]]))
        cases.append(dataclasses.replace(base, case_id=f"s{k}", separation_km=sep,
                                         follower_state0_km_kms=f0))
    pct = [r["summary"]["max_error_percent"] for r in run_cases(cases)]
    ratios = [pct[0] / pct[1], pct[1] / pct[2]]
    # Linear in the offset to within 2 %: the cubic term is ~1e-2 of the quadratic here.
    assert ratios == pytest.approx([2.0, 2.0], rel=0.02)

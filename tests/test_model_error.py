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


def test_paper_100m_gto(paper_results):
    # VTXO paper, "Validation at 100m": about 2 % after four orbits (Figure 2);
    # issue 2 asks for ~245 km apart and a max error in [0.5, 2.5] %.
    s = paper_results["drift-100m-gto"]["summary"]
    assert s["final_separation_km"] == pytest.approx(245.0, abs=2.0)
    assert 0.5 <= s["max_error_percent"] <= 2.5


def test_paper_1000m_gto(paper_results):
    # VTXO paper, "Validation at 1,000m": close to 10 %, over 2000 km apart (Figure 4).
    s = paper_results["drift-1000m-gto"]["summary"]
    assert s["final_separation_km"] > 2000.0
    assert 8.0 <= s["max_error_percent"] <= 12.0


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

"""truth/ must not share code with the model under test (design.md, Layout)."""

import ast
import sys
from pathlib import Path

import pytest

TRUTH = Path(__file__).resolve().parent.parent / "truth"
ALLOWED = {"numpy", "scipy", "heyoka", "satkit", "satkit_data", "astropy_iers_data", "gmatpy"} | set(
    sys.stdlib_module_names)


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.module.split(".")[0], node.lineno


def test_truth_imports_only_kept_libraries_and_stdlib():
    files = sorted(TRUTH.glob("*.py"))
    assert files, "truth/ has no modules"
    bad = [f"{f.name}:{line}: import {mod}" for f in files for mod, line in _imports(f)
           if mod not in ALLOWED]
    assert not bad, "truth/ imports outside numpy/scipy/heyoka/satkit/gmatpy/stdlib:\n" + "\n".join(bad)


def test_the_checker_catches_a_cross_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import numpy\nfrom vtxo_validate.orbital.linear import propagate_linear\n")
    assert [m for m, _ in _imports(f) if m not in ALLOWED] == ["vtxo_validate"]


def test_the_two_copies_of_the_constants_agree_where_they_must():
    """vtxo_validate.constants and truth.constants are kept apart on purpose;
    where they name the same physical number they must hold the same value."""
    import truth.constants as tc
    import vtxo_validate.constants as vc
    # Same source (IERS Conventions 2010, Table 1.1): the default mu of truth and model.
    assert vc.MU_EARTH_km3_s2 == tc.GM_EARTH_IERS2010_km3_s2 == 398600.4418
    # Different on purpose: the perigee check uses the IERS equatorial radius, J2 the EGM2008
    # reference radius of its own coefficients; they differ by 0.3 m.
    assert abs(vc.R_EARTH_EQ_km - tc.R_EARTH_EGM2008_km) == pytest.approx(3e-4, abs=1e-9)


def test_dop853_tableau_satisfies_its_order_conditions():
    """The tableau kept as data in truth/ (Hairer's dop853.f): consistency
    (row sums of A equal C), and the quadrature conditions of the 8th-order
    weights, sum_i b_i c_i^(k-1) = 1/k for k = 1..8, to round-off."""
    import numpy as np

    from truth import _dop853_tableau as d
    n = d.N_STAGES
    assert np.allclose(d.A[:n, :n].sum(axis=1), d.C[:n], atol=1e-14, rtol=0)
    for k in range(1, 9):
        assert abs(d.B @ d.C[:n] ** (k - 1) - 1.0 / k) < 1e-14, k
    # The error estimators integrate a constant to zero (they are differences of weights).
    assert abs(d.E5.sum()) < 1e-14 and abs(d.E3.sum()) < 1e-14

"""The linear model (VTXO paper, eqs. 1-4) against independent oracles.

Free drift: with zero gains and delta(0) = 0 the model is the two-body
variational equation, so rho_lin(t) = Phi(t, 0) [R_ref; v0] with Phi the
state transition matrix of the leader's Kepler orbit. The oracle Phi is a
finite-difference Jacobian of truth's exact Kepler solution (a separate
implementation), central differences with two Richardson extrapolations.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import truth
from vtxo_validate.orbital.linear import gravity_gradient, propagate_linear

from .conftest import MU, ORBITS, grid, leader_state

#: 1e-8 of the separation: the GL3 integration error is 3e-10 of it
#: (self-convergence, see linear.STEPS_PER_ORBIT), the closed form's is
#: round-off; the FD oracle's own error is below 2e-9 of it with these steps
#: (measured by halving them).
TOL_REL = 1e-8


def _stm_response(l0, dx0, t):
    """Phi(t) dx0 by Richardson-extrapolated central differences of exact Kepler."""
    def D(h):
        up = truth.kepler_propagate(l0 + h * dx0, t, MU)
        dn = truth.kepler_propagate(l0 - h * dx0, t, MU)
        return (up - dn) / (2.0 * h)
    h = 0.4 / np.linalg.norm(dx0[:, :3])
    d1, d2, d3 = D(h), D(h / 2), D(h / 4)
    r1 = (4 * d2 - d1) / 3
    r2 = (4 * d3 - d2) / 3
    return ((16 * r2 - r1) / 15)[0]


@pytest.mark.parametrize("name,R,v0", [
    ("paper-gto", [0.1, 0.0, 0.0], [0, 0, 0]),
    ("skewed-gto", [0.06, -0.05, 0.07], [1e-6, -2e-6, 1.5e-6]),
    ("molniya", [-0.3, 0.2, 0.45], [0, 0, 0]),
    ("leo-circular", [0.05, 0.08, -0.02], [3e-6, 1e-6, -2e-6]),
    ("geo", [0.4, -0.3, 0.2], [0, 0, 0]),
])
@pytest.mark.parametrize("method", ["exact", "gl3"])
def test_free_drift_matches_two_body_stm(name, R, v0, method):
    l0 = leader_state(*ORBITS[name])[None]
    t = grid(l0[0])
    R, v0 = np.array([R]), np.array([v0])
    delta = propagate_linear(l0, R, np.concatenate([np.zeros((1, 3)), v0], axis=1), t[None], MU,
                             method=method)[0]
    ref = _stm_response(l0, np.concatenate([R, v0], axis=1), t)
    rho_lin = R[0] + delta[:, :3]
    sep = np.linalg.norm(ref[:, :3], axis=1)
    err = np.linalg.norm(rho_lin - ref[:, :3], axis=1)
    assert np.max(err / sep) < TOL_REL, f"max relative error {np.max(err / sep):.2e}"
    # Velocity: the same relative bound against the separation rate scale.
    assert np.max(np.abs(delta[:, 3:] - ref[:, 3:])) < TOL_REL * np.abs(ref[:, 3:]).max()


def test_gravity_gradient_against_finite_difference_of_gravity():
    r = np.array([7000.0, -3000.0, 2500.0])
    G = gravity_gradient(r, MU)
    def acc(x):
        return -MU * x / np.linalg.norm(x) ** 3
    h = 1e-3
    fd = np.stack([(acc(r + h * e) - acc(r - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    assert np.abs(G - fd).max() < 1e-9 * np.abs(G).max()
    # Trace-free (Laplace) and symmetric: properties of eq. 2.
    assert abs(np.trace(G)) < 1e-15 * np.abs(G).max() * 10
    assert np.allclose(G, G.T, rtol=0, atol=0)


@pytest.mark.slow
def test_pd_control_sign_is_stabilizing_and_matches_an_implicit_solver():
    """Kp = Kd = I (the paper's gains) on an inclined GTO: compare with
    SciPy's Radau on the same eqs. 1-4 (an independent stiff integrator)."""
    l0 = leader_state(*ORBITS["skewed-gto"])[None]
    R = np.array([[0.1, -0.2, 0.3]])
    d0 = np.array([[0.01, 0.02, -0.015, 1e-4, -2e-4, 5e-5]])
    I3 = np.eye(3)[None]
    t = np.arange(0.0, 3600.0 + 1, 60.0)
    delta = propagate_linear(l0, R, d0, t[None], MU, kp=I3, kd=I3, steps_per_orbit=20000)[0]

    def rhs(tt, x):
        r = truth.kepler_propagate(l0, [tt], MU)[0, 0, :3]
        G = gravity_gradient(r, MU)
        u = -x[3:] - x[:3]
        return np.concatenate([x[3:], G @ x[:3] + G @ R[0] + u])
    sol = solve_ivp(rhs, (0, t[-1]), d0[0], method="Radau", t_eval=t, rtol=1e-10, atol=1e-15)
    assert sol.success, sol.message
    # 1 um: both resolve the 1 s gain time scale; the feedforward-driven steady
    # offset is |Gamma R| ~ 1e-7 km.
    assert np.abs(delta[:, :3] - sol.y[:3].T).max() < 1e-9
    # Stabilizing: the initial 27 m error has decayed to the feedforward offset.
    assert np.linalg.norm(delta[-1, :3]) < 1e-5


@pytest.mark.parametrize("name", ["skewed-gto", "molniya", "leo-circular"])
def test_closed_form_and_integrator_agree(name):
    """The two solvers of eq. 1 (closed form, GL3) agree to the integrator's
    own error, 3e-10 of the separation; 2e-9 leaves room for its round-off."""
    l0 = leader_state(*ORBITS[name])[None]
    t = grid(l0[0])[None]
    R = np.array([[0.6, -0.5, 0.7]])
    d0 = np.array([[0.0, 0.0, 0.0, 2e-6, -1e-6, 3e-6]])
    a = propagate_linear(l0, R, d0, t, MU, method="exact")[0]
    b = propagate_linear(l0, R, d0, t, MU, method="gl3")[0]
    sep = np.linalg.norm(R + a[:, :3], axis=1)
    assert np.max(np.linalg.norm(a[:, :3] - b[:, :3], axis=1) / sep) < 2e-9


def test_exact_method_refuses_gains():
    l0 = leader_state(*ORBITS["paper-gto"])[None]
    with pytest.raises(ValueError, match="free drift only"):
        propagate_linear(l0, [[0.1, 0, 0]], np.zeros((1, 6)), [[0.0, 60.0]], MU,
                         kp=np.eye(3)[None], method="exact")


# --- the compiled closed form (orbital/tangent_kernel.py) --------------------

needs_heyoka = pytest.mark.skipif(not __import__("vtxo_validate.orbital.jit", fromlist=["jit"]).available(),
                                  reason="heyoka is not installed (Linux wheels only)")
KERNEL_ORBITS = dict(ORBITS, **{"e095-inclined": (140000.0, 0.95, 10.0, 30.0, 60.0, 90.0)})


@needs_heyoka
@pytest.mark.parametrize("name", sorted(KERNEL_ORBITS))
def test_the_compiled_free_drift_is_the_closed_form(name):
    """Positions (velocity = False, the engine's call) by the kernel against
    the finite-difference STM of truth's Kepler (TOL_REL) and against the
    numpy closed form, to 1e-11 of the separation over 12 orbits (both are
    exact to round-off: measured 4e-14 on 200 generated four-orbit cases,
    1.0e-12 at e = 0.95, where 1 - e cos E = 0.05 at perigee multiplies
    the round-off of Kepler's root by 20)."""
    from vtxo_validate.orbital.linear import free_drift_exact
    l0 = leader_state(*KERNEL_ORBITS[name])[None]
    t = grid(l0[0], orbits=12.0, step=120.0)
    R, v0 = np.array([[0.06, -0.05, 0.07]]), np.array([[1e-6, -2e-6, 1.5e-6]])
    d0 = np.concatenate([np.zeros((1, 3)), v0], axis=1)
    fast = free_drift_exact(l0, R, d0, t[None], MU, velocity=False)[0]
    slow = free_drift_exact(l0, R, d0, t[None], MU, velocity=False, compiled=False)[0]
    assert np.all(np.isnan(fast[:, 3:])) and np.array_equal(np.isnan(fast), np.isnan(slow))
    sep = np.linalg.norm(R[0] + slow[:, :3], axis=1)
    assert np.max(np.linalg.norm(fast[:, :3] - slow[:, :3], axis=1) / sep) < 1e-11
    ref = _stm_response(l0, np.concatenate([R, v0], axis=1), t[:400])
    assert np.max(np.linalg.norm(R[0] + fast[:400, :3] - ref[:, :3], axis=1) / sep[:400]) < TOL_REL


@needs_heyoka
def test_the_compiled_free_drift_is_batch_invariant_and_hands_back_case_by_case(monkeypatch):
    """Bit for bit: each case alone and beside others of other lengths and
    orbits. And with no residual allowed (MAX_RESIDUAL below zero) every
    case is handed back, and the numbers are the numpy form's, bit for bit."""
    from vtxo_validate.orbital import tangent_kernel
    from vtxo_validate.orbital.linear import free_drift_exact
    names = ("skewed-gto", "leo-circular", "e095-inclined")
    l0 = np.array([leader_state(*KERNEL_ORBITS[k]) for k in names])
    grids = [grid(x, orbits=o) for x, o in zip(l0, (2.0, 5.0, 1.0))]
    T = max(len(g) for g in grids)
    t = np.stack([np.concatenate([g, np.full(T - len(g), g[-1])]) for g in grids])
    n = np.array([len(g) for g in grids])
    R = np.array([[0.06, -0.05, 0.07], [0.3, 0.1, -0.2], [-0.5, 0.4, 0.45]])
    d0 = np.concatenate([np.zeros((3, 3)), np.full((3, 3), 1e-6)], axis=1)
    both = free_drift_exact(l0, R, d0, t, MU, n, velocity=False)
    for i, g in enumerate(grids):
        alone = free_drift_exact(l0[i:i + 1], R[i:i + 1], d0[i:i + 1], g[None], MU, velocity=False)
        assert np.array_equal(alone[0], both[i, :len(g)], equal_nan=True)
    monkeypatch.setattr(tangent_kernel, "MAX_RESIDUAL", -1.0)
    before = tangent_kernel.fallbacks
    handed = free_drift_exact(l0, R, d0, t, MU, n, velocity=False)
    assert tangent_kernel.fallbacks - before == 3
    assert np.array_equal(handed, free_drift_exact(l0, R, d0, t, MU, n, velocity=False, compiled=False),
                          equal_nan=True)


@needs_heyoka
def test_the_engine_on_its_kernels_is_the_engine_on_numpy(monkeypatch):
    """run_batch on the registry's encke cases (the paper's GTO at 100 m and
    1 km, the PD-controlled runs, the J2 truth) with the compiled kernels and
    with VTXO_JIT=0's numpy paths: every error curve to 1e-9 percentage
    points, every rho and RTN component to 1e-9 km (round-off of 40,000 km
    positions differenced to 100 m; measured 2e-11), the verdicts equal."""
    from vtxo_validate.cases.registry import load_registry
    from vtxo_validate.orbital import jit
    from vtxo_validate.pipeline.engine import run_batch
    cases = [c for c in load_registry() if c.truth_backend == "encke"]
    assert len(cases) >= 10
    fast = run_batch(cases)
    monkeypatch.setattr(jit, "ENABLED", False)
    slow = run_batch(cases)
    for a, b in zip(fast, slow):
        assert a["passed"] == b["passed"]
        assert np.max(np.abs(a["error_percent"] - b["error_percent"])) < 1e-9
        for k in ("rho_linear_km", "error_rtn_km", "rho_truth_km"):
            assert np.max(np.abs(a[k] - b[k])) < 1e-9, k

"""The models under test, each against an independent oracle: a published
worked example, the same theory in another form (the paper's eqs. 1-4 in
the inertial frame, the Tschauner-Hempel equations integrated numerically),
and the nonlinear truth in the theory's limit."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import truth
from vtxo_validate import models
from vtxo_validate.errors import InputError
from vtxo_validate.models import ModelBatch
from vtxo_validate.models._frames import to_frame
from vtxo_validate.models.ode45 import ode45
from vtxo_validate.models.yamanaka_ankersen import ya_axes
from vtxo_validate.orbital.kepler import elements_to_state, kepler_states

MU = 398600.4418


def batch(sma, ecc, inc=28.5, raan=40.0, aop=70.0, ta=20.0, sep=(0.06, -0.05, 0.055),
          relv=(2e-6, -1e-6, 1.5e-6), orbits=4.0, step=60.0):
    """One case: an eccentric, inclined leader, a skew offset and drift rate
    (every component nonzero)."""
    x0 = elements_to_state(sma, ecc, *np.radians([inc, raan, aop, ta]), MU)[None]
    T = orbits * 2 * np.pi * np.sqrt(sma ** 3 / MU)
    t = np.append(np.arange(0.0, T, step), T)[None]
    return ModelBatch(leader0=x0, sep0=np.array([sep]), relv0=np.array([relv]), t=t, n=None, mu=np.array([MU]),
                      kp=None, kd=None)


def mixed_batch(bs):
    """One ModelBatch of single-case batches of different lengths, each grid
    padded with its last instant as the engine pads it."""
    T = max(b.t.shape[1] for b in bs)
    t = np.stack([np.concatenate([b.t[0], np.full(T - b.t.shape[1], b.t[0, -1])]) for b in bs])
    return ModelBatch(leader0=np.concatenate([b.leader0 for b in bs]), sep0=np.concatenate([b.sep0 for b in bs]),
                      relv0=np.concatenate([b.relv0 for b in bs]), t=t, n=np.array([b.t.shape[1] for b in bs]),
                      mu=np.concatenate([b.mu for b in bs]), kp=None, kd=None)


def truth_rho(b):
    f0 = b.leader0 + np.concatenate([b.sep0, b.relv0], axis=1)
    _, rho, _ = truth.propagate(b.leader0, f0, b.t, b.mu, n_eval=b.n)
    return rho[..., :3]


def err_percent(rho, ref):
    return np.nanmax(np.linalg.norm(rho - ref, axis=-1) / np.linalg.norm(ref, axis=-1)) * 100.0


# --- the registry -----------------------------------------------------------

def test_registry_lists_and_loads_the_builtins():
    for name in models.BUILTINS:
        m = models.get(name)
        assert m.name == name and m.description and m.source


def test_unknown_model_names_the_known_ones():
    with pytest.raises(InputError, match=r"unknown model 'hwc'.*did you mean 'hcw'"):
        models.get("hwc")
    with pytest.raises(InputError, match="cannot load 'no_such_module:Model'"):
        models.get("no_such_module:Model")


def test_a_model_given_as_module_attribute_is_found():
    m = models.get("vtxo_validate.models.hcw:HCW")
    assert m.name == "hcw"


def test_unknown_option_is_refused():
    with pytest.raises(InputError, match="unknown option"):
        models.check_options(models.get("calhoun-shah-ode45"), {"reltol": 1e-4})
    assert models.check_options(models.get("calhoun-shah-ode45"), {"rel_tol": 1e-4})["abs_tol"] == 1e-6


# --- hcw --------------------------------------------------------------------

@pytest.mark.parametrize("sma,inc", [(7000.0, 51.6), (42164.0, 3.0)])
def test_hcw_is_the_papers_model_on_a_circular_orbit(sma, inc):
    """On a circular orbit the CW solution is the exact first-order solution,
    as eqs. 1-4 are: the two agree to round-off. Measured 1e-10 m at 1 km
    over four orbits; tolerance 1e-8 m (1e-11 of the separation)."""
    b = batch(sma, 0.0, inc=inc, sep=(0.6, -0.5, 0.55), relv=(1e-5, -2e-5, 1.5e-5))
    d = np.nanmax(np.linalg.norm(models.get("hcw").propagate(b) - models.get("calhoun-shah").propagate(b), axis=-1))
    assert d < 1e-11


def test_hcw_error_grows_with_eccentricity_and_vanishes_with_it():
    """HCW assumes a circular leader: its departure from the exact first-order
    solution is first order in e (doubling e doubles it, to 15 %: the e^2
    term and the separation's own growth with e), and at e = 0 it is nil
    (above)."""
    d = []
    for e in (1e-3, 2e-3):
        b = batch(7000.0, e)
        d.append(np.nanmax(np.linalg.norm(models.get("hcw").propagate(b) - models.get("calhoun-shah").propagate(b),
                                          axis=-1)))
    assert d[1] / d[0] == pytest.approx(2.0, rel=0.15)


def test_hcw_error_against_truth_is_second_order_in_separation_on_a_circular_orbit():
    """The linearization's error is quadratic in the separation, so its
    percent is linear: tenfold the separation, tenfold the percent (10 % slack
    for the third-order term)."""
    p = [err_percent(models.get("hcw").propagate(b), truth_rho(b))
         for b in (batch(7000.0, 0.0, sep=(0.06, -0.05, 0.055)), batch(7000.0, 0.0, sep=(0.6, -0.5, 0.55)))]
    assert p[1] / p[0] == pytest.approx(10.0, rel=0.1)


# --- yamanaka-ankersen --------------------------------------------------------

@pytest.mark.parametrize("sma,ecc", [(24471.0, 0.724), (26600.0, 0.72), (7000.0, 0.001), (42164.0, 0.0),
                                     (40000.0, 0.95)])
def test_yamanaka_ankersen_is_the_papers_model_in_another_frame(sma, ecc):
    """YA and eqs. 1-4 are the same first-order theory (LVLH and true
    anomaly against ECI and time): they must agree to round-off. Measured
    5e-8 m at 1 km over four GTO orbits (5e-11 of the separation, growing to
    2,400 km); tolerance 1e-9 of the largest separation."""
    b = batch(sma, ecc, sep=(0.6, -0.5, 0.55), relv=(1e-5, -2e-5, 1.5e-5))
    ya, cs = models.get("yamanaka-ankersen").propagate(b), models.get("calhoun-shah").propagate(b)
    sep = np.nanmax(np.linalg.norm(cs, axis=-1))
    assert np.nanmax(np.linalg.norm(ya - cs, axis=-1)) < 1e-9 * sep


def test_yamanaka_ankersen_solves_the_tschauner_hempel_equations():
    """The STM's columns against the Tschauner-Hempel equations integrated
    numerically in true anomaly (DOP853 at rtol 1e-12) from the same
    transformed initial state: 1e-9 of the state's size (the integrator's
    floor is 1e-11)."""
    b = batch(24471.0, 0.724, orbits=2.0, sep=(0.6, -0.5, 0.55), relv=(1e-5, -2e-5, 1.5e-5))
    # The leader's true anomaly from its Kepler states, worked out here (not
    # by the model's helpers): e, p and the apse from r0, v0.
    r, v, mu = b.leader0[0, :3], b.leader0[0, 3:], b.mu[0]
    h = np.cross(r, v)
    evec = ((v @ v - mu / np.linalg.norm(r)) * r - (r @ v) * v) / mu
    e, k2 = np.array([np.linalg.norm(evec)]), np.array([np.sqrt(mu / ((h @ h) / mu) ** 3)])
    P = evec / e[0]
    Q = np.cross(h / np.linalg.norm(h), P)
    L = kepler_states(b.leader0, b.t, b.mu)
    th = np.unwrap(np.arctan2(L[0, :, :3] @ Q, L[0, :, :3] @ P))
    th0 = th[:1]
    C0, w0 = ya_axes(b.leader0)
    x0, v0 = to_frame(C0, w0, b.sep0, b.relv0)
    r0 = 1 + e[0] * np.cos(th0[0])
    z0 = np.concatenate([r0 * x0[0], -e[0] * np.sin(th0[0]) * x0[0] + v0[0] / (k2[0] * r0)])

    def th_eqs(theta, z):
        rho = 1 + e[0] * np.cos(theta)
        x, y, zz, xp, yp, zp = z
        return [xp, yp, zp, 2 * zp, -y, 3 * zz / rho - 2 * xp]
    sol = solve_ivp(th_eqs, (th[0], th[-1]), z0, method="DOP853", rtol=1e-12, atol=1e-15, t_eval=th)
    rho = 1 + e[0] * np.cos(th)
    lvlh_num = sol.y[:3].T / rho[:, None]
    ya = models.get("yamanaka-ankersen").propagate(b)[0]
    C, _ = ya_axes(L[0])
    lvlh_ya = np.einsum("tij,tj->ti", C, ya)
    assert np.max(np.linalg.norm(lvlh_ya - lvlh_num, axis=1)) < 1e-9 * np.max(np.linalg.norm(lvlh_num, axis=1))


# --- calhoun-shah-ode45 -------------------------------------------------------

def test_ode45_takes_matlabs_steps_on_a_published_example():
    """MATLAB Answers 480688: ode45(@(t,x) -2*x+t, [0 10], 0) with Stats on
    reports 14 successful steps, 2 failed attempts, 97 function evaluations.
    The same step control must take the same steps; the solution, x(10) =
    4.75 + e^-20 / 4, to RelTol."""
    calls = []

    def fun(t, y, idx):
        calls.append(len(idx))
        return -2.0 * y + t[:, None]
    Y, steps, rejected = ode45(fun, np.zeros((1, 1)), np.array([[0.0, 10.0]]), np.array([2]))
    assert (steps[0], rejected[0], sum(calls)) == (14, 2, 97)
    assert Y[0, -1, 0] == pytest.approx(4.75 + np.exp(-20.0) / 4.0, rel=1e-3)


def test_ode45_batch_equals_each_case_alone():
    """Each case steps on its own: a case's steps and output do not depend on
    its batch-mates."""
    bs = [batch(24471.0, 0.724), batch(7000.0, 0.01, orbits=2.0)]
    m = models.get("calhoun-shah-ode45")
    alone = [m.propagate(b, rel_tol=1e-5) for b in bs]
    T = max(b.t.shape[1] for b in bs)
    pad = lambda a: np.pad(a, ((0, 0), (0, T - a.shape[1])), constant_values=np.nan)  # noqa: E731
    both = ModelBatch(leader0=np.concatenate([b.leader0 for b in bs]), sep0=np.concatenate([b.sep0 for b in bs]),
                      relv0=np.concatenate([b.relv0 for b in bs]), t=np.concatenate([pad(b.t) for b in bs]),
                      n=np.array([b.t.shape[1] for b in bs]), mu=np.full(2, MU), kp=None, kd=None)
    together = m.propagate(both, rel_tol=1e-5)
    for k, a in enumerate(alone):
        n = a.shape[1]
        assert np.array_equal(together[k, :n], a[0], equal_nan=True)


def test_ode45_converges_to_the_closed_form_of_the_same_equations():
    """Tightening RelTol takes ode45's solution of eqs. 1-4 to their closed
    form (vtxo_validate.orbital.linear): measured 0.2 m in 2,400 km at 1e-10 on
    the paper's GTO; each decade of RelTol must shrink the gap, and at 1e-10
    it is under 1e-6 of the separation."""
    b = batch(24471.0, 0.724, sep=(0.6, -0.5, 0.55))
    cs = models.get("calhoun-shah").propagate(b)
    sep = np.nanmax(np.linalg.norm(cs, axis=-1))
    gaps = [np.nanmax(np.linalg.norm(models.get("calhoun-shah-ode45").propagate(b, rel_tol=r) - cs, axis=-1))
            for r in (1e-6, 1e-8, 1e-10)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-6 * sep


def test_ode45_refuses_a_bad_tolerance():
    with pytest.raises(InputError, match="rel_tol must be a positive number"):
        models.get("calhoun-shah-ode45").propagate(batch(7000.0, 0.01), rel_tol=-1.0)


@pytest.mark.parametrize("name", ["calhoun-shah", "hcw", "yamanaka-ankersen", "second-order"])
def test_a_case_alone_equals_it_in_a_mixed_batch(name):
    """Every closed-form model, bit for bit: each registry case alone and in
    one batch with the others (other lengths, so other padding and panel
    counts, and other chunks). Kepler's equation stops within a tolerance,
    so a start that depended on the batch would move the last bits."""
    import vtxo_validate as vv
    from vtxo_validate.pipeline.engine import model_batch
    reg = [c for c in vv.load_cases() if c.truth_backend == "encke"]
    m = models.get(name)
    mixed = m.propagate(model_batch(reg))
    for i, c in enumerate(reg):
        b = model_batch([c])
        alone = m.propagate(b)
        assert np.array_equal(alone[0], mixed[i, :b.n[0]]), c.case_id


@pytest.mark.parametrize("name", ["calhoun-shah", "hcw", "yamanaka-ankersen", "second-order"])
def test_any_order_of_samples_and_an_empty_batch(name):
    """The samples are evaluated where they are: shuffled, every model gives
    the shuffled output bit for bit (second-order's panels run to the
    latest sample, not the last one; they did not). No case at all is an
    empty answer, not an error."""
    b = batch(24471.0, 0.724)
    perm = np.random.default_rng(0).permutation(b.t.shape[1])
    shuffled = ModelBatch(leader0=b.leader0, sep0=b.sep0, relv0=b.relv0, t=b.t[:, perm], n=None, mu=b.mu,
                          kp=None, kd=None)
    m = models.get(name)
    assert np.array_equal(m.propagate(b)[:, perm], m.propagate(shuffled))
    empty = ModelBatch(leader0=np.zeros((0, 6)), sep0=np.zeros((0, 3)), relv0=np.zeros((0, 3)), t=np.zeros((0, 5)),
                       n=np.zeros(0, dtype=int), mu=np.zeros(0), kp=None, kd=None)
    assert m.propagate(empty).shape == (0, 5, 3)


def test_the_kepler_tangent_of_many_directions_is_each_direction_alone():
    """One Kepler solve for several directions (the STM's columns) gives the
    single-direction tangents to round-off (1e-12 of the largest entry)."""
    from vtxo_validate.orbital.kepler import kepler_tangent
    b = batch(24471.0, 0.724)
    dirs = np.broadcast_to(np.eye(6), (1, 6, 6))
    _, many = kepler_tangent(b.leader0, dirs, b.t, b.mu)
    for j in range(6):
        _, one = kepler_tangent(b.leader0, np.eye(6)[j][None], b.t, b.mu)
        assert np.max(np.abs(many[:, :, j] - one)) <= 1e-12 * np.max(np.abs(one))


def test_second_order_error_is_third_order_in_separation():
    """The second-order flow leaves the third-order term: tenfold the
    separation, a thousandfold the error (measured 1,016 and 1,000 on the
    paper's GTO); tolerance 25 % for the fourth-order term at 1 km."""
    errs = []
    for s in (0.01, 0.1):
        b = batch(24471.0, 0.724, sep=(s * 0.6, -s * 0.5, s * 0.62), relv=(0.0, 0.0, 0.0), orbits=2.0)
        errs.append(np.nanmax(np.linalg.norm(models.get("second-order").propagate(b) - truth_rho(b), axis=-1)))
    assert errs[1] / errs[0] == pytest.approx(1000.0, rel=0.25)


def test_second_order_quadratic_term_is_the_gravity_differences():
    """a2 against the exact two-body difference minus its linear part: the
    residual is third order, so it falls tenfold with the offset."""
    from vtxo_validate.models.second_order import quadratic_accel
    r = np.array([6000.0, 3000.0, 2000.0])
    f = lambda x: -MU * x / np.linalg.norm(x) ** 3  # noqa: E731
    rh = r / np.linalg.norm(r)
    G = -MU / np.linalg.norm(r) ** 3 * (np.eye(3) - 3 * np.outer(rh, rh))
    res = []
    for s in (1.0, 0.1):
        w = s * np.array([0.3, -0.5, 0.7])
        exact = f(r + w) - f(r) - G @ w
        res.append(np.linalg.norm(exact - quadratic_accel(r, w, MU)) / np.linalg.norm(exact))
    assert res[0] < 1e-3 and res[1] / res[0] == pytest.approx(0.1, rel=0.1)


# --- calhoun-shah-perturbed ------------------------------------------------------

def _with_leader_truth(b, j2):
    f0 = b.leader0 + np.concatenate([b.sep0, b.relv0], axis=1)
    lt, rho, _ = truth.propagate(b.leader0, f0, b.t, b.mu, n_eval=b.n, j2=np.array([j2]) if j2 else None)
    b.leader_truth = lt
    return rho[..., :3]


@pytest.mark.slow
def test_perturbed_model_on_a_kepler_truth_is_the_papers_model():
    """Linearized about the truth's leader, which on a point-mass truth is
    the Keplerian leader: the paper's model again, to the integrator's
    floor (classical RK4 at 7.5 s steps through a 0.72-eccentric perigee:
    measured 5e-7 of the largest separation; tolerance 2e-6)."""
    b = batch(24471.0, 0.724, sep=(0.6, -0.5, 0.55))
    _with_leader_truth(b, False)
    pert = models.get("calhoun-shah-perturbed").propagate(b)
    cs = models.get("calhoun-shah").propagate(b)
    assert np.nanmax(np.linalg.norm(pert - cs, axis=-1)) < 2e-6 * np.nanmax(np.linalg.norm(cs, axis=-1))


@pytest.mark.slow
def test_perturbed_model_with_the_j2_gradient_holds_on_a_j2_truth_to_first_order():
    """On the encke truth with J2, eqs. 1-2 about the truth's own leader with
    the J2 gradient leave only the linearization: the error's percent is
    linear in the separation (measured 0.0104, 0.104, 1.04 % at 1, 10, 100 m
    on the paper's GTO), as with a Kepler truth. Without the J2 gradient the
    error is first order too, and large (the same at any separation: 49 %
    over these two orbits, 124 % over four): the variational equation about a
    J2 orbit with the point-mass gradient alone has no drift mode
    (docs/models.md)."""
    p = []
    for s in (0.01, 0.1):
        b = batch(24471.0, 0.724, inc=0.0, raan=0.0, aop=0.0, ta=0.0, sep=(s, 0.0, 0.0), relv=(0.0, 0.0, 0.0),
                  orbits=2.0)
        ref = _with_leader_truth(b, True)
        p.append([err_percent(models.get("calhoun-shah-perturbed").propagate(b, j2=j2), ref) for j2 in (True, False)])
    assert p[1][0] / p[0][0] == pytest.approx(10.0, rel=0.05)
    assert p[0][1] > 25 and p[1][1] == pytest.approx(p[0][1], rel=0.01)


def test_second_orders_panel_quadrature_is_the_output_interval_quadrature():
    """The fast flow (48 panels an orbit in eccentric anomaly, quintic
    Hermite output) against Gauss nodes on every 60 s output interval: the
    same integral, 9e-8 of the separation apart at 1 km on eccentric orbits
    (measured); tolerance 1e-6, four orders below the model's own 1e-2."""
    from vtxo_validate.models import second_order as so
    b = batch(24471.0, 0.724, sep=(0.6, -0.5, 0.62), relv=(1e-5, -2e-5, 1.5e-5))
    x0 = np.concatenate([b.sep0, b.relv0], axis=1)
    ref = so._flow(b.leader0, x0, b.t, b.n, b.mu)
    fast = so._flow_panels(b.leader0, x0, b.t, b.n, b.mu)
    assert np.max(np.linalg.norm(fast - ref, axis=-1)) < 1e-6 * np.max(np.linalg.norm(ref, axis=-1))


@pytest.mark.parametrize("sma,ecc", [(65780.0, 0.9), (131560.0, 0.95)])
def test_second_orders_panels_follow_the_eccentricity(sma, ecc):
    """Perigee 6,578 km at e = 0.9 and 0.95: the integrand's poles close in
    on the real axis, and the panels grow in number as 1 / acosh(1/e)
    (87 and 127 an orbit). Against 32 times as many panels: 1.6e-7 and
    1.8e-6 of the separation apart (measured; 48 panels an orbit, as at
    e = 0.724, left 9.8e-5 and 0.31); tolerance 1e-5, over two orders below
    the model's own error there (8.8e-4 and 2.7e-2 against the truth)."""
    from vtxo_validate.models import second_order as so
    b = batch(sma, ecc, sep=(0.06, -0.05, 0.055), orbits=2.0)
    x0 = np.concatenate([b.sep0, b.relv0], axis=1)
    ref = so._flow_panels(b.leader0, x0, b.t, b.n, b.mu, base=32 * so.PANELS_PER_ORBIT)
    fast = models.get("second-order").propagate(b)
    sep = np.max(np.linalg.norm(ref, axis=-1))
    assert np.max(np.linalg.norm(fast - ref, axis=-1)) < 1e-5 * sep
    assert np.max(np.linalg.norm(fast - truth_rho(b), axis=-1)) < 0.05 * sep

"""Tests of the ROS-free CompAct-VSA model (vsj_sim_ros.model, eqs 6-12 and Table I) and of
the stiffness map of the wire contract (vsj_msgs_py.contract, eq 9 and its inverse).

The equations are re-derived here independently (`_f_direct`, written from the paper) so
that a wrong sign or coefficient in the model cannot hide behind a comparison with itself.
The RK4-vs-solve_ivp comparison lives in scripts/rk4_vs_solve_ivp.py (the README table is
produced by the same code).
"""
import importlib.util
import math
import pathlib
import sys

import numpy as np
import pytest

from vsj_msgs_py import contract
from vsj_msgs_py.contract import stiffness, theta_k_from_stiffness, theta_k_upper_bound
from vsj_sim_ros import model
from vsj_sim_ros.model import NonFiniteStateError, VSAParams

ROOT = pathlib.Path(__file__).resolve().parents[1]
P = model.TABLE_I
DT = 1e-3                                  # 1 kHz, the simulator rate
X0 = np.array(model.PAPER_INITIAL_STATE)   # x(0) of the paper


def _load_comparison():
    path = ROOT / 'scripts' / 'rk4_vs_solve_ivp.py'
    spec = importlib.util.spec_from_file_location('rk4_vs_solve_ivp', path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault('rk4_vs_solve_ivp', mod)
    spec.loader.exec_module(mod)
    return mod


def _f_direct(x, u, p=P, tau_ext=0.0):
    """Eqs (6)-(10) written directly from the paper, no clamp, no saturation."""
    q, dq, th, dth, tk, dtk = x
    d = p.Delta - p.n * tk
    phi = th - q
    tau_e = p.K_E * tk ** 2 / d ** 2 * phi
    tau_r = p.K_R * tk * phi ** 2 / d ** 3
    g_l = p.m * p.g * p.l_c
    ddq = (tau_e + tau_ext - p.C * dq - g_l * math.sin(q)) / p.M
    ddth = (p.k_theta * u[0] - p.B_theta * dth - tau_e) / p.J_theta
    ddtk = (p.k_k * u[1] - p.B_k * dtk - tau_r) / p.J_k
    return np.array([dq, ddq, dth, ddth, dtk, ddtk])


def _rk4_direct(x, u, h, p=P):
    """Textbook RK4 on `_f_direct` (no hard stop)."""
    k1 = _f_direct(x, u, p)
    k2 = _f_direct(x + 0.5 * h * k1, u, p)
    k3 = _f_direct(x + 0.5 * h * k2, u, p)
    k4 = _f_direct(x + h * k3, u, p)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _row_params(p, i):
    """Scalar VSAParams of plant i of a batch of per-plant parameter arrays."""
    return VSAParams(**{k: (float(np.asarray(v)[i]) if np.ndim(v) else v)
                        for k, v in p.as_dict().items()})


# --- Table I and the stiffness map (docs/findings.md#stiffness-at-x0) -----------------------
def test_table_i_defaults():
    expected = dict(M=0.162, J_theta=0.0575, J_k=0.0062, B_theta=7.7781, B_k=0.5262, m=2.0,
                    l_c=0.3, K_E=1.62e-4, K_R=2.4e-6, Delta=0.015, n=0.006, k_theta=1.4139,
                    k_k=0.6014, C=0.0, g=9.81)
    for name, value in expected.items():
        assert getattr(P, name) == value, name
    assert P.g_l == pytest.approx(2.0 * 9.81 * 0.3, rel=1e-15)
    assert 0.0 < P.theta_k_min < P.theta_k_max < P.Delta / P.n
    assert (contract.K_E_DEFAULT, contract.DELTA_DEFAULT, contract.N_DEFAULT) == (
        P.K_E, P.Delta, P.n)
    P.validate()


def test_stiffness_values_at_x0_and_the_reference_peak():
    # Eq (9) with Table I: 169.8 Nm/rad at theta_k = 2.15 (paper says 200), 595 at 2.3
    # (paper says 582).
    assert stiffness(2.15) == pytest.approx(169.806, abs=1e-3)
    assert stiffness(2.3) == pytest.approx(595.125, abs=1e-3)
    assert stiffness(2.15) == pytest.approx(1.62e-4 * 2.15 ** 2 / (0.015 - 0.006 * 2.15) ** 2,
                                            rel=1e-15)
    # The model's elastic torque is sigma * (theta - q).
    tau_e, _ = model.torques(np.array([1.0, 0.0, 1.01, 0.0, 2.15, 0.0]))
    assert tau_e == pytest.approx(stiffness(2.15) * 0.01, rel=1e-12)


def test_gravity_equilibrium_values_at_x0():
    x_eq, u_eq = model.gravity_equilibrium(1.0, 2.15)
    assert x_eq.shape == (6,) and u_eq.shape == (2,)
    g_l = P.m * 9.81 * P.l_c
    assert x_eq[2] - x_eq[0] == pytest.approx(g_l * math.sin(1.0) / stiffness(2.15), rel=1e-13)
    assert x_eq[2] - x_eq[0] == pytest.approx(0.0291, abs=1e-4)   # x(0) of the paper: 0.0248
    assert x_eq[2] - x_eq[0] == pytest.approx(0.029168, abs=1e-6)
    np.testing.assert_array_equal(x_eq[[0, 1, 3, 4, 5]], [1.0, 0.0, 0.0, 2.15, 0.0])
    # Holding voltages: (7) u_m = tau_E / k_theta, (8) u_k = tau_R / k_k.
    phi = x_eq[2] - x_eq[0]
    tau_r = P.K_R * 2.15 * phi ** 2 / (P.Delta - P.n * 2.15) ** 3
    assert u_eq[0] == pytest.approx(g_l * math.sin(1.0) / P.k_theta, rel=1e-13)
    assert u_eq[1] == pytest.approx(tau_r / P.k_k, rel=1e-12)
    np.testing.assert_allclose(_f_direct(x_eq, u_eq), 0.0, atol=1e-12)
    np.testing.assert_allclose(model.dynamics(0.0, x_eq, u_eq), 0.0, atol=1e-12)


@pytest.mark.parametrize('q, theta_k', [(1.0, 2.15), (0.3, 1.8), (-0.8, 2.3), (1.5, 2.35),
                                        (0.0, 2.0)])
def test_equilibrium_is_still_under_rk4(q, theta_k):
    x_eq, u_eq = model.gravity_equilibrium(q, theta_k)
    x = x_eq
    drift = 0.0
    for _ in range(500):                      # 0.5 s at 1 kHz, u_eq held
        x = model.rk4_step(x, u_eq, DT)
        drift = max(drift, float(np.max(np.abs(x - x_eq))))
    # The stiffness-motor equilibrium is open-loop unstable under load (roundoff grows
    # ~e^{4t}); 0.5 s keeps that far below the bound.
    assert drift < 1e-11
    xs = tuple(x_eq)
    for _ in range(500):
        xs = model.rk4_step_scalar(xs, u_eq[0], u_eq[1], DT)
    assert np.max(np.abs(np.array(xs) - x_eq)) < 1e-11


def test_gravity_equilibrium_vectorized_and_refuses_outside_stops():
    q = np.array([0.0, 0.5, 1.0, -1.0])
    tk = np.array([0.5, 1.0, 2.15, 2.3])
    x_eq, u_eq = model.gravity_equilibrium(q, tk)
    assert x_eq.shape == (4, 6) and u_eq.shape == (4, 2)
    for i in range(4):
        xi, ui = model.gravity_equilibrium(q[i], tk[i])
        np.testing.assert_allclose(x_eq[i], xi, rtol=1e-15, atol=0)
        np.testing.assert_allclose(u_eq[i], ui, rtol=1e-15, atol=0)
    for bad in (P.theta_k_max + 1e-9, P.theta_k_min - 1e-9, 2.5, 0.0):
        with pytest.raises(ValueError, match='theta_k'):
            model.gravity_equilibrium(1.0, bad)


# --- inverse of the stiffness map ---------------------------------------------------------
def test_sigma_inverse_round_trip_over_valid_range():
    ub = theta_k_upper_bound()
    assert ub == pytest.approx(2.5, rel=1e-15)
    tk = np.concatenate([
        np.geomspace(1e-9, P.theta_k_min, 40),          # near 0
        np.linspace(P.theta_k_min, P.theta_k_max, 200),  # incl. both hard stops exactly
        ub - np.geomspace(1e-1, 1e-9, 40),               # near Delta/n
    ])
    assert P.theta_k_min in tk and P.theta_k_max in tk
    back = theta_k_from_stiffness(stiffness(tk))
    np.testing.assert_allclose(back, tk, rtol=1e-14, atol=0)
    for t in (P.theta_k_min, P.theta_k_max, 2.15, 2.3, 1e-6, ub - 1e-8):
        r = theta_k_from_stiffness(stiffness(t))
        assert isinstance(r, float)
        assert r == pytest.approx(t, rel=1e-14)
    # sigma -> theta_k -> sigma over the stiffness range the hard stops allow ...
    sig = np.geomspace(stiffness(P.theta_k_min), stiffness(P.theta_k_max), 200)
    np.testing.assert_allclose(stiffness(theta_k_from_stiffness(sig)), sig, rtol=1e-13)
    # ... and over many decades (loses digits only through Delta - n theta_k near Delta/n).
    sig = np.geomspace(1e-8, 1e10, 200)
    tks = theta_k_from_stiffness(sig)
    assert np.all((tks > 0) & (tks < ub)) and np.all(np.diff(tks) > 0)
    np.testing.assert_allclose(stiffness(tks), sig, rtol=1e-8)
    # The paper's numbers read backwards: 200 Nm/rad needs theta_k ~ 2.174, not 2.15.
    assert theta_k_from_stiffness(200.0) == pytest.approx(2.173913, abs=1e-6)
    assert theta_k_from_stiffness(stiffness(2.15)) == pytest.approx(2.15, rel=1e-15)


def test_sigma_inverse_other_geometry():
    K_E, Delta, n = 3e-4, 0.02, 0.004
    tk = np.linspace(0.01, Delta / n - 1e-6, 50)
    np.testing.assert_allclose(
        theta_k_from_stiffness(stiffness(tk, K_E, Delta, n), K_E, Delta, n), tk, rtol=1e-13)


@pytest.mark.parametrize('bad', [0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf,
                                 [100.0, 0.0], [100.0, math.nan], np.array([-5.0, 5.0])])
def test_sigma_inverse_refuses_non_positive_and_non_finite(bad):
    with pytest.raises(ValueError, match='stiffness'):
        theta_k_from_stiffness(bad)


# --- RK4 against solve_ivp (shared with scripts/rk4_vs_solve_ivp.py) ---------------------
@pytest.fixture(scope='module')
def comparison():
    return _load_comparison()


@pytest.fixture(scope='module')
def reference_1khz(comparison):
    return comparison.reference_trajectory(DT)


def test_rk4_matches_solve_ivp_and_is_fourth_order(comparison, reference_1khz):
    assert np.allclose(comparison.X0, X0)
    r1 = comparison.compare(DT, 1, reference=reference_1khz)
    r2 = comparison.compare(DT, 2, reference=reference_1khz)
    r4 = comparison.compare(DT, 4, reference=reference_1khz)
    # The run must stay inside the hard stops, where rk4_step is plain RK4 on eqs (6)-(10),
    # and must actually move (a non-trivial trajectory).
    ref = reference_1khz
    assert P.theta_k_min + 0.5 < ref[:, 4].min() and ref[:, 4].max() < P.theta_k_max - 0.1
    assert np.ptp(ref[:, 0]) > 0.2 and np.ptp(ref[:, 4]) > 0.03 and np.ptp(ref[:, 3]) > 0.5
    print('\n' + comparison.format_table([r1, r2, r4]))
    # Measured at 1 kHz: q 1.9e-10, dq 2.2e-8, theta 2.6e-9, dtheta 2.9e-7, theta_k 1.7e-9,
    # dtheta_k 2.5e-7 (rad, rad/s).
    bound = np.array([1e-9, 1e-7, 1e-8, 1e-6, 1e-8, 1e-6])
    assert np.all(r1['err'] < bound), r1['err']
    # Halving the RK4 step (substeps) divides every component's error by ~16.
    for a, b in ((r1, r2), (r2, r4)):
        ratio = a['err'] / b['err']
        assert np.all((ratio > 12.0) & (ratio < 20.0)), ratio


def test_rk4_error_falls_16x_when_the_sample_period_halves(comparison, reference_1khz):
    r1 = comparison.compare(DT, 1, reference=reference_1khz)
    r_half = comparison.compare(DT / 2, 1)      # 2 kHz sampling, its own reference
    assert r_half['ref_time'] is not None
    ratio = r1['err'] / r_half['err']
    assert np.all((ratio > 12.0) & (ratio < 20.0)), ratio


@pytest.mark.parametrize('p', [P, P.replace(C=0.3, g=9.0, K_R=3e-6, B_k=0.7)],
                         ids=['table_i', 'with_link_friction'])
def test_dynamics_is_eqs_6_to_10_inside_the_stops(p):
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = np.array([rng.uniform(-2, 2), rng.uniform(-5, 5), rng.uniform(-2, 2),
                      rng.uniform(-5, 5), rng.uniform(P.theta_k_min, P.theta_k_max),
                      rng.uniform(-5, 5)])
        u = rng.uniform(-30, 30, size=2)       # dynamics() does not saturate
        tau_ext = rng.uniform(-2, 2)
        np.testing.assert_allclose(model.dynamics(0.0, x, u, p, tau_ext),
                                   _f_direct(x, u, p, tau_ext), rtol=1e-12, atol=1e-12)


def test_rk4_inside_the_stops_is_textbook_rk4():
    x = X0.copy()
    y = X0.copy()
    u = np.array([3.0, 0.6])
    for _ in range(300):
        x = model.rk4_step(x, u, DT)
        y = _rk4_direct(y, u, DT)
    assert P.theta_k_min < x[4] < P.theta_k_max
    np.testing.assert_allclose(x, y, rtol=1e-11, atol=1e-12)


# --- energy (model.energy: exact potential only for K_R = K_E Delta) -----------------------
E_X0 = np.array([0.0, 0.2, 0.005, -0.3, 2.0, 0.6])


def _energies(x0, p, steps, substeps=1):
    xs = [x0.copy()]
    for _ in range(steps):
        xs.append(model.rk4_step(xs[-1], [0.0, 0.0], DT, p, substeps))
    xs = np.array(xs)
    return model.energy(xs, p), xs


def test_energy_is_non_increasing_with_damping():
    p = P.replace(K_R=P.K_E * P.Delta, g=0.0)
    for x0 in (E_X0, np.array([0.4, -1.0, 0.38, 2.0, 1.5, -0.2])):
        e, xs = _energies(x0, p, 1000)
        tks = xs[:, 4]
        assert np.all((tks > P.theta_k_min) & (tks < P.theta_k_max))
        assert np.max(np.diff(e)) <= 1e-14 * e[0], np.max(np.diff(e))
        assert e[-1] < 0.5 * e[0]                 # and it does dissipate


def test_energy_is_conserved_without_damping():
    p = P.replace(K_R=P.K_E * P.Delta, g=0.0, B_theta=0.0, B_k=0.0, C=0.0)
    e1, xs = _energies(E_X0, p, 1000)
    tks = xs[:, 4]
    assert np.all((tks > P.theta_k_min + 0.5) & (tks < P.theta_k_max))   # stops not hit
    drift1 = np.max(np.abs(e1 - e1[0])) / e1[0]
    assert drift1 < 2e-7, drift1                  # measured 6.7e-8 over 1 s at 1 kHz
    e2, _ = _energies(E_X0, p, 1000, substeps=2)
    drift2 = np.max(np.abs(e2 - e2[0])) / e2[0]
    assert drift2 < drift1 / 8.0                  # truncation error, not a missing term
    # Energy really moves between the forms (the test is not trivially constant) ...
    elastic = 0.5 * stiffness(xs[:, 4]) * (xs[:, 2] - xs[:, 0]) ** 2
    kinetic_k = 0.5 * p.J_k * xs[:, 5] ** 2
    assert np.ptp(elastic) > 0.5 * e1[0] and np.ptp(kinetic_k) > 0.1 * e1[0]
    # ... and with Table I's K_R (!= K_E Delta) the potential is not exact: drift is visible.
    e3, _ = _energies(E_X0, p.replace(K_R=P.K_R), 1000)
    assert np.max(np.abs(e3 - e3[0])) / e3[0] > 1e-3


# --- theta_k hard stop -------------------------------------------------------------------
@pytest.mark.parametrize('substeps', [1, 4])
@pytest.mark.parametrize('u_k', [24.0, -24.0, 1000.0, -1000.0])
def test_theta_k_hard_stop(u_k, substeps):
    x_eq, u_eq = model.gravity_equilibrium(1.0, 2.15)
    x = x_eq
    xs_s = tuple(x_eq)
    hit = 0
    for k in range(400):
        x = model.rk4_step(x, [u_eq[0], u_k], DT, substeps=substeps)
        xs_s = model.rk4_step_scalar(xs_s, u_eq[0], u_k, DT, substeps=substeps)
        assert np.all(np.isfinite(x))
        assert P.theta_k_min <= x[4] <= P.theta_k_max < P.Delta / P.n
        assert P.theta_k_min <= xs_s[4] <= P.theta_k_max
        if u_k > 0 and x[4] == P.theta_k_max:
            hit += 1
            assert x[5] <= 0.0                  # no velocity into the stop
        if u_k < 0 and x[4] == P.theta_k_min:
            hit += 1
            assert x[5] >= 0.0
    assert hit > 100                             # it did reach the stop and stayed there
    assert x[4] == (P.theta_k_max if u_k > 0 else P.theta_k_min)
    assert x[5] == 0.0
    np.testing.assert_allclose(xs_s, x, rtol=1e-12, atol=1e-14)
    if u_k > 0:   # stiff spring at the upper stop: the link stays near the motor
        assert abs(x[2] - x[0]) < 0.05


def test_constant_holding_voltages_from_the_papers_x0_run_theta_k_into_the_upper_stop():
    """README: at constant voltage the stiffness motor is statically unstable under gravity
    load, so an open-loop holding voltage lets theta_k run into a hard stop within ~2 s.

    Pinned: from the paper's x(0) with the holding voltages of the equilibrium at q = 1,
    theta_k = 2.15 (u_m = 3.503 V, u_k = 0.788 V) held, theta_k reaches theta_k_max = 2.4 rad
    at t = 1.5836 s by solve_ivp (DOP853, rtol 1e-11) of the paper's equations (`_f_direct`,
    no stop), and the simulator's RK4 at 1 kHz sits at the stop from the step after that.
    The time scale by hand: linearizing (6)-(8) at that equilibrium (Jacobian of
    `_f_direct`) gives one positive eigenvalue, 3.40 1/s (the quasi-static estimate from
    J_k s^2 + B_k s + d tau_R/d theta_k = 0 with the link and motor at rest, d tau_R/d theta_k
    = -2.02 Nm/rad, is 3.67 1/s). x(0) has theta - q = 0.0248 rad instead of the 0.0292 of
    the equilibrium, so tau_R starts 28 % below k_k u_k and theta_k is pushed up: after the
    transient (~0.5 s, the slow stable mode) theta_k - 2.15 ~ 1.3 mrad e^{3.40 t}, and
    ln(0.25 rad / 1.3 mrad) / 3.40 1/s = 1.55 s to the stop.
    """
    from scipy.integrate import solve_ivp

    x_eq, u_eq = model.gravity_equilibrium(1.0, 2.15)
    assert u_eq == pytest.approx([3.503, 0.788], abs=5e-4)

    def at_stop(t, x):
        return x[4] - P.theta_k_max
    at_stop.terminal = True
    sol = solve_ivp(lambda t, x: _f_direct(x, u_eq), (0.0, 5.0), X0, method='DOP853',
                    rtol=1e-11, atol=1e-12, events=at_stop)
    t_stop = float(sol.t_events[0][0])
    assert t_stop == pytest.approx(1.5836, abs=5e-4) and t_stop < 2.0
    # The simulator's RK4 (1 kHz, ZOH of the same voltages): first at the stop at the first
    # step after t_stop, and held there (no velocity into the stop).
    x = X0.copy()
    k_stop = None
    theta_k = [x[4]]
    for k in range(1, 2001):
        x = model.rk4_step(x, u_eq, DT)
        theta_k.append(x[4])
        if k_stop is None and x[4] == P.theta_k_max:
            k_stop = k
        if k_stop is not None:
            assert x[4] == P.theta_k_max and x[5] <= 0.0
    assert k_stop == math.ceil(t_stop / DT)
    # The linearization behind the time scale.
    h = 1e-7
    jac = np.column_stack([(_f_direct(x_eq + h * e, u_eq) - _f_direct(x_eq - h * e, u_eq))
                           / (2 * h) for e in np.eye(6)])
    eig = np.linalg.eigvals(jac)
    unstable = eig[eig.real > 0]
    assert len(unstable) == 1 and unstable[0].imag == 0.0
    assert unstable[0].real == pytest.approx(3.40, abs=0.01)
    # ... and the RK4 growth of a small theta_k offset at the equilibrium follows it.
    x = x_eq.copy()
    x[4] += 1e-6
    dev = []
    for _ in range(2000):
        x = model.rk4_step(x, u_eq, DT)
        dev.append(x[4] - 2.15)
    lam = unstable[0].real
    assert math.log(dev[1999] / dev[999]) == pytest.approx(lam, rel=0.01)
    # From x(0): theta_k - 2.15 = A e^{lam t} with A = 1.3 mrad (+-5 %) from 0.6 s to 1.2 s,
    # and the stop 0.25 rad away is reached after ln(0.25 / A) / lam, within 3 % of
    # solve_ivp's time.
    amp = [(theta_k[k] - 2.15) * math.exp(-lam * k * DT) for k in (600, 1000, 1200)]
    assert np.all(np.abs(np.array(amp) - 1.3e-3) < 0.065e-3), amp
    assert math.log(0.25 / amp[1]) / lam == pytest.approx(t_stop, rel=0.03)


def test_theta_k_leaves_the_stop_when_driven_back():
    x, u_eq = model.gravity_equilibrium(1.0, 2.15)
    for _ in range(100):
        x = model.rk4_step(x, [u_eq[0], 24.0], DT)
    assert x[4] == P.theta_k_max
    for _ in range(20):
        x = model.rk4_step(x, [u_eq[0], -24.0], DT)
    assert x[4] < P.theta_k_max - 0.05 and x[5] < 0.0


def test_dynamics_beyond_the_stops_uses_clamped_torques_and_stays_finite():
    u = np.array([1.0, 1.0])
    for tk, tkc in ((P.Delta / P.n, P.theta_k_max), (3.0, P.theta_k_max),
                    (0.0, P.theta_k_min), (-1.0, P.theta_k_min)):
        x = np.array([1.0, 0.1, 1.02, -0.1, tk, 0.3])
        f = model.dynamics(0.0, x, u)
        assert np.all(np.isfinite(f))
        xc = x.copy()
        xc[4] = tkc
        np.testing.assert_allclose(f, _f_direct(xc, u), rtol=1e-13)


@pytest.mark.parametrize('bad', [2.5, 2.6, 10.0])
def test_params_refuse_theta_k_max_at_or_beyond_delta_over_n(bad):
    with pytest.raises(ValueError, match='theta_k_max') as info:
        VSAParams(theta_k_max=bad).validate()
    assert '2.5' in str(info.value)                   # names the bound Delta/n
    with pytest.raises(ValueError, match='theta_k_max'):
        P.replace(theta_k_max=bad)
    # Delta/n moved onto the stop by the geometry instead of the stop itself:
    P.replace(n=0.0062)                               # Delta/n = 2.419 > 2.4: fine
    with pytest.raises(ValueError, match='theta_k_max'):
        P.replace(n=0.00625)                          # Delta/n = 2.4 = theta_k_max


def test_params_refuse_per_plant_arrays_with_one_bad_element():
    with pytest.raises(ValueError, match='theta_k_max'):
        VSAParams(theta_k_max=np.array([2.3, 2.49, 2.5])).validate()
    with pytest.raises(ValueError, match=r'\bM\b'):
        VSAParams(M=np.array([0.1, -0.1])).validate()
    VSAParams(M=np.array([0.1, 0.2]), theta_k_max=np.array([2.3, 2.49])).validate()


@pytest.mark.parametrize('name', ['M', 'J_theta', 'J_k'])
@pytest.mark.parametrize('value', [-0.1, 0.0, math.nan, math.inf])
def test_params_refuse_non_positive_inertia(name, value):
    with pytest.raises(ValueError, match=rf'\b{name}\b') as info:
        VSAParams(**{name: value}).validate()
    assert '(0, inf)' in str(info.value)              # the allowed range
    with pytest.raises(ValueError, match=rf'\b{name}\b'):
        P.replace(**{name: value})


def test_params_refuse_theta_k_min_not_below_max():
    with pytest.raises(ValueError, match='theta_k_min'):
        P.replace(theta_k_min=2.4)


def test_validate_returns_the_params_for_chaining():
    # VSAParams(...) itself does not validate (the node builds, then validates with a
    # prefix); validate() and replace() are the gates.
    p = VSAParams(M=0.2)
    assert p.validate() is p
    assert P.replace(M=0.2).M == 0.2


# --- non-finite input, state and blow-up -----------------------------------------------------
@pytest.mark.parametrize('u', [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0),
                               (0.0, -math.inf)])
def test_non_finite_input_raises_value_error(u):
    with pytest.raises(ValueError, match='non-finite'):
        model.rk4_step(X0, u, DT)
    with pytest.raises(ValueError, match='non-finite'):
        model.rk4_step_scalar(tuple(X0), u[0], u[1], DT)
    with pytest.raises(ValueError):
        model.rk4_step(np.tile(X0, (3, 1)), np.array([[0.0, 0.0], list(u), [1.0, 1.0]]), DT)


def test_non_finite_error_is_not_a_value_error():
    # Callers tell a bad command (ValueError) from a diverged plant.
    assert not issubclass(NonFiniteStateError, ValueError)
    assert issubclass(NonFiniteStateError, FloatingPointError)


_BAD_STATES = [(i, v) for i in range(6) for v in (math.nan, math.inf, -math.inf)]


@pytest.mark.parametrize('i, v', _BAD_STATES)
def test_non_finite_state_raises_vectorized(i, v):
    x = X0.copy()
    x[i] = v
    with pytest.raises(NonFiniteStateError):
        model.rk4_step(x, [0.0, 0.0], DT)
    batch = np.tile(X0, (4, 1))
    batch[2, i] = v
    with pytest.raises(NonFiniteStateError):
        model.rk4_step(batch, [0.0, 0.0], DT)


@pytest.mark.parametrize('i, v', _BAD_STATES)
def test_non_finite_state_raises_scalar(i, v):
    x = list(X0)
    x[i] = v
    with pytest.raises(NonFiniteStateError):
        model.rk4_step_scalar(x, 0.0, 0.0, DT)


@pytest.mark.parametrize('dt', [0.1, 1.0, 1e3])
def test_blow_up_raises_instead_of_returning_nan(dt):
    for step in (lambda x: model.rk4_step(x, [3.0, 1.0], dt),
                 lambda x: np.array(model.rk4_step_scalar(tuple(x), 3.0, 1.0, dt))):
        x = X0.copy()
        with pytest.raises(NonFiniteStateError):
            for _ in range(1000):
                x = step(x)
                assert np.all(np.isfinite(x))      # never hands back NaN/inf
    # a batch with one absurd plant: the error names the row
    p = P.replace(J_k=np.array([P.J_k, P.J_k, 1e-12]))
    x = np.tile(X0, (3, 1))
    with pytest.raises(NonFiniteStateError, match=r'\[2\]'):
        for _ in range(1000):
            x = model.rk4_step(x, [3.0, 1.0], dt, p)


# --- vectorized == looped == scalar -------------------------------------------------------
N = 7


@pytest.fixture(scope='module')
def batch():
    rng = np.random.default_rng(7)
    x = np.column_stack([rng.uniform(-1.5, 1.5, N), rng.uniform(-3, 3, N),
                         rng.uniform(-1.5, 1.5, N), rng.uniform(-3, 3, N),
                         rng.uniform(0.5, 2.3, N), rng.uniform(-3, 3, N)])
    x[:, 2] = x[:, 0] + rng.uniform(-0.05, 0.05, N)
    x[5] = [0.5, 0.0, 0.52, 0.0, P.theta_k_max - 1e-3, 0.5]   # runs into the upper stop
    x[6] = [-0.5, 0.0, -0.5, 0.0, P.theta_k_min + 1e-3, -0.5]  # runs into the lower stop
    u = rng.uniform(-20, 20, (N, 2))
    u[0] = [40.0, -30.0]                                      # saturated
    u[5, 1], u[6, 1] = 30.0, -30.0
    params = P.replace(M=np.linspace(0.1, 0.3, N), J_k=np.linspace(0.004, 0.008, N),
                       B_theta=np.linspace(5.0, 9.0, N), K_E=np.linspace(1.4e-4, 1.8e-4, N),
                       voltage_limit=np.array([24.0, 24.0, 12.0, 24.0, 6.0, 24.0, 24.0]),
                       g=np.linspace(9.0, 10.0, N), C=np.linspace(0.0, 0.5, N))
    tau_ext = rng.uniform(-1, 1, N)
    return x, u, params, tau_ext


@pytest.mark.parametrize('substeps', [1, 3])
def test_vectorized_equals_looped_equals_scalar(batch, substeps):
    x0, u, params, tau_ext = batch
    xv = x0.copy()
    xl = x0.copy()
    xs = [tuple(r) for r in x0]
    rows = [_row_params(params, i) for i in range(N)]
    for _ in range(50):
        xv = model.rk4_step(xv, u, DT, params, substeps, tau_ext)
        assert xv.shape == (N, 6)
        xl = np.array([model.rk4_step(xl[i], u[i], DT, rows[i], substeps, tau_ext[i])
                       for i in range(N)])
        xs = [model.rk4_step_scalar(xs[i], u[i, 0], u[i, 1], DT, rows[i], substeps,
                                    tau_ext[i]) for i in range(N)]
        np.testing.assert_allclose(xv, xl, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(xv, np.array(xs), rtol=1e-12, atol=1e-14)
    # the batch exercised both stops and saturation
    assert xv[5, 4] == P.theta_k_max and xv[6, 4] == P.theta_k_min
    # per-plant parameters matter (the test would notice a broadcast bug)
    same = model.rk4_step(x0, u, DT, P, substeps)
    assert np.max(np.abs(same - model.rk4_step(x0, u, DT, params, substeps))) > 1e-6


def test_single_state_broadcasts_against_per_plant_params(batch):
    _, _, params, _ = batch
    out = model.rk4_step(X0, [3.0, 1.0], DT, params)
    assert out.shape == (N, 6)
    for i in range(N):
        np.testing.assert_allclose(out[i], model.rk4_step(X0, [3.0, 1.0], DT,
                                                          _row_params(params, i)),
                                   rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(model.dynamics(0.0, np.tile(X0, (N, 1)), [3.0, 1.0], params),
                               np.array([model.dynamics(0.0, X0, [3.0, 1.0],
                                                        _row_params(params, i))
                                         for i in range(N)]), rtol=1e-13, atol=1e-14)


# --- input saturation -----------------------------------------------------------------------
@pytest.mark.parametrize('u, u_sat', [((30.0, 0.5), (24.0, 0.5)), ((-1e6, 1e6), (-24.0, 24.0)),
                                      ((0.3, -24.0001), (0.3, -24.0)),
                                      ((24.0, -24.0), (24.0, -24.0))])
def test_saturation_equals_limit(u, u_sat):
    a = model.rk4_step(X0, u, DT, substeps=2)
    b = model.rk4_step(X0, u_sat, DT, substeps=2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(model.rk4_step_scalar(tuple(X0), *u, DT, substeps=2),
                                  model.rk4_step_scalar(tuple(X0), *u_sat, DT, substeps=2))
    np.testing.assert_array_equal(model.saturate(np.array(u), 24.0), u_sat)


def test_saturation_limit_is_a_parameter_and_inside_it_nothing_changes():
    # Inside the limit the input is used as given (so saturation is really what the test
    # above sees).
    a = model.rk4_step(X0, (23.9, 0.5), DT)
    b = model.rk4_step(X0, (24.0, 0.5), DT)
    assert np.max(np.abs(a - b)) > 1e-6
    p = P.replace(voltage_limit=5.0)
    np.testing.assert_array_equal(model.rk4_step(X0, (9.0, -7.0), DT, p),
                                  model.rk4_step(X0, (5.0, -5.0), DT, p))
    np.testing.assert_array_equal(model.rk4_step_scalar(tuple(X0), 9.0, -7.0, DT, p),
                                  model.rk4_step_scalar(tuple(X0), 5.0, -5.0, DT, p))
    # per-plant limits
    lim = np.array([24.0, 5.0, 1.0])
    np.testing.assert_array_equal(
        model.saturate(np.array([[30.0, -30.0], [30.0, -30.0], [0.5, -3.0]]), lim),
        [[24.0, -24.0], [5.0, -5.0], [0.5, -1.0]])


def test_simulate_open_loop_matches_stepping():
    u = np.array([3.0, 0.9])
    t, xs = model.simulate(X0, u, 0.05, DT, substeps=2)
    assert t.shape == (51,) and xs.shape == (51, 6)
    x = X0.copy()
    for k in range(50):
        x = model.rk4_step(x, u, DT, substeps=2)
    np.testing.assert_array_equal(xs[-1], x)
    t2, xs2 = model.simulate(X0, lambda t, x: u, 0.05, DT, substeps=2)
    np.testing.assert_array_equal(xs2, xs)

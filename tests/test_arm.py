"""Tests of the two-joint arm model (vsj_sim_ros.arm): two CompAct-VSA joints (eqs 7-12 of
the one-joint model) on two rigid links in the vertical plane.

The two-link equations are written again here from their textbook form (`_ref_M`, `_ref_c`,
`_ref_g`, `_ref_rhs`), and the payload as a third body by its Jacobian, so that a wrong
sign or coefficient in arm.py cannot hide behind a comparison with itself. The joint
constants are read from model.TABLE_I by field name.
"""
import dataclasses
import math
import pathlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsj_msgs_py.spec import load_params_file
from vsj_sim_ros import arm, model
from vsj_sim_ros.arm import ArmParams

ROOT = pathlib.Path(__file__).resolve().parents[1]
T1 = model.TABLE_I
DT = 1e-3
LINKS = dict(m=(2.0, 1.0), l=(0.4, 0.3), lc=(0.2, 0.15), I=(0.027, 0.0075))


# --- the reference equations, written from the textbook ------------------------------------
def _ref_M(q, m, l, lc, I):
    """M(q) of two links: q_1 from the downward vertical, q_2 relative to link 1."""
    c2 = math.cos(q[1])
    m11 = I[0] + I[1] + m[0] * lc[0] ** 2 + m[1] * (l[0] ** 2 + lc[1] ** 2
                                                   + 2 * l[0] * lc[1] * c2)
    m12 = I[1] + m[1] * (lc[1] ** 2 + l[0] * lc[1] * c2)
    m22 = I[1] + m[1] * lc[1] ** 2
    return np.array([[m11, m12], [m12, m22]])


def _ref_c(q, dq, m, l, lc):
    h = m[1] * l[0] * lc[1] * math.sin(q[1])
    return np.array([h * (-2 * dq[0] * dq[1] - dq[1] ** 2), h * dq[0] ** 2])


def _ref_g(q, m, l, lc, g):
    s12 = math.sin(q[0] + q[1])
    return np.array([(m[0] * lc[0] + m[1] * l[0]) * g * math.sin(q[0]) + m[1] * lc[1] * g * s12,
                     m[1] * lc[1] * g * s12])


def _ref_rhs(x, u, C=(0.0, 0.0), g=9.81, tau_ext=(0.0, 0.0), links=LINKS):
    """dx/dt of the arm: eqs (7)-(10) per joint (Table I) and the two-link dynamics."""
    K_E, K_R, Delta, n = T1.K_E, T1.K_R, T1.Delta, T1.n
    q, dq = x[[0, 6]], x[[1, 7]]
    th, dth, tk, dtk = x[[2, 8]], x[[3, 9]], x[[4, 10]], x[[5, 11]]
    d = Delta - n * tk
    tau_E = K_E * tk ** 2 / d ** 2 * (th - q)                       # eq (9)
    tau_R = K_R * tk * (th - q) ** 2 / d ** 3                       # eq (10)
    m, l, lc, I = (links[k] for k in ('m', 'l', 'lc', 'I'))
    rhs = (tau_E + np.asarray(tau_ext) - _ref_c(q, dq, m, l, lc) - _ref_g(q, m, l, lc, g)
           - np.asarray(C) * dq)
    ddq = np.linalg.solve(_ref_M(q, m, l, lc, I), rhs)
    ddth = (T1.k_theta * u[[0, 2]] - T1.B_theta * dth - tau_E) / T1.J_theta   # eq (7)
    ddtk = (T1.k_k * u[[1, 3]] - T1.B_k * dtk - tau_R) / T1.J_k               # eq (8)
    out = np.empty(12)
    out[[0, 6]], out[[1, 7]], out[[2, 8]] = dq, ddq, dth
    out[[3, 9]], out[[4, 10]], out[[5, 11]] = ddth, dtk, ddtk
    return out


def _point_mass_terms(q, mass, l, g):
    """M(q) and g(q) of a point mass at the tip, from its Jacobian J: M = mass J^T J,
    g = mass g dy/dq (y up)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    # tip = (l_1 s1 + l_2 s12, -l_1 c1 - l_2 c12)
    J = np.array([[l[0] * c1 + l[1] * c12, l[1] * c12],
                  [l[0] * s1 + l[1] * s12, l[1] * s12]])
    return mass * J.T @ J, mass * g * J[1]


X_MOVING = np.array([0.6, 0.5, 0.65, 0.2, 1.8, 0.1,
                     -0.4, -1.0, -0.43, 0.1, 2.0, -0.2])   # off equilibrium


# --- the dynamics against solve_ivp --------------------------------------------------------
def test_rk4_matches_solve_ivp_of_the_textbook_equations():
    C, tau_ext = (0.05, 0.02), (0.2, -0.1)
    p = ArmParams(C=C)
    u = np.array([3.0, 1.0, -2.0, 0.1])          # [V] constant, inside the supply
    steps = 1000                                   # 1 s at 1 kHz
    ref = solve_ivp(lambda t, x: _ref_rhs(x, u, C, 9.81, tau_ext), (0.0, steps * DT),
                    X_MOVING, method='DOP853', rtol=1e-10, atol=1e-12,
                    t_eval=np.arange(steps + 1) * DT).y.T

    def rk4_run(substeps):
        xs = [X_MOVING]
        for _ in range(steps):
            xs.append(arm.arm_rk4_step(xs[-1], u, DT, p, substeps, np.array(tau_ext)))
        return np.array(xs)

    # The reference has no hard stop: the run must stay inside them, and move.
    assert np.all((ref[:, [4, 10]] > T1.theta_k_min + 0.3)
                  & (ref[:, [4, 10]] < T1.theta_k_max - 0.05))
    assert np.ptp(ref[:, 0]) > 0.2 and np.ptp(ref[:, 6]) > 0.2
    err = np.max(np.abs(rk4_run(1) - ref), axis=0)
    print('\nmax |RK4 - solve_ivp| per component:', np.array2string(err, precision=2))
    # Bound from RK4's order: on a linear mode of frequency w, a step of h errs in phase by
    # (w h)^5 / 120, so K steps by K (w h)^5 / 120 (fourth order globally); with the
    # fastest frequency of the linearised arm (w ~ 82 rad/s: link 2 on its spring, lightly
    # damped) and each component's range as its amplitude, K = 1000, h = 1 ms. That is
    # ~3e-5 of the range: ~1e-6 for the velocities, ~1e-5 for the lively q_2'. solve_ivp at
    # rtol 1e-10 is ~1e-9 off (against rtol 1e-12), far below.
    w = _fastest_frequency(X_MOVING, p)
    bound = steps * (w * DT) ** 5 / 120.0 * np.ptp(ref, axis=0)
    print('bound:', np.array2string(bound, precision=2))
    assert np.all(err < bound), (err, bound)
    assert np.all(err[[0, 2, 4, 6, 8, 10]] < 1e-7)               # positions [rad]
    # And what is left is RK4's truncation error: halving the step divides it by ~16.
    err2 = np.max(np.abs(rk4_run(2) - ref), axis=0)
    ratio = err[[1, 7]] / err2[[1, 7]]                           # q_1', q_2' (the largest)
    print('error ratio (1 ms / 0.5 ms) of q_1\', q_2\':', ratio)
    assert np.all((ratio > 14.0) & (ratio < 18.0)), ratio
    np.testing.assert_allclose(arm.arm_dynamics(0.0, X_MOVING, u, p, np.array(tau_ext)),
                               _ref_rhs(X_MOVING, u, C, 9.81, tau_ext), rtol=1e-12, atol=1e-12)


# --- energy --------------------------------------------------------------------------------
def _run(x0, p, steps, dt):
    xs = [np.asarray(x0, dtype=float)]
    for _ in range(steps):
        xs.append(arm.arm_rk4_step(xs[-1], np.zeros(4), dt, p))
    xs = np.array(xs)
    return arm.arm_energy(xs, p), xs


def _fastest_frequency(x, p):
    """max |Im lambda| [rad/s] of the Jacobian of arm_dynamics at x (central differences)."""
    jac = np.empty((12, 12))
    for j in range(12):
        e = np.zeros(12)
        e[j] = 1e-6
        jac[:, j] = (arm.arm_dynamics(0, x + e, np.zeros(4), p)
                     - arm.arm_dynamics(0, x - e, np.zeros(4), p)) / 2e-6
    return float(np.max(np.abs(np.linalg.eigvals(jac).imag)))


def test_energy_is_conserved_without_damping():
    # K_R = 0 and theta_k' = 0: with u_k = 0 and B_k = 0 each theta_k stays where it is
    # (free, and no torque on it), so sigma is constant and 1/2 sigma (theta - q)^2 is an
    # exact potential. (With a free stiffness motor and K_R = K_E Delta instead, tau_R >= 0
    # pushes theta_k into its lower stop within 2 s under the gravity load: the stop, not
    # the integrator, would then set the energy.) Gravity on, C = 0, u = 0.
    motor = T1.replace(B_theta=0.0, B_k=0.0, K_R=0.0)
    p = ArmParams(motors=(motor, motor))
    x0 = np.array([0.8, 0.0, 0.83, 0.5, 1.9, 0.0, -0.5, 1.0, -0.52, -0.3, 2.1, 0.0])
    dt, steps = 1e-4, 20000                      # 2 s
    e, xs = _run(x0, p, steps, dt)
    assert np.ptp(xs[:, 0]) > 0.5 and np.ptp(xs[:, 6]) > 0.5      # the links do swing
    np.testing.assert_array_equal(xs[:, [4, 10]], np.broadcast_to(x0[[4, 10]], (steps + 1, 2)))
    drift = float(np.max(np.abs(e - e[0])) / e[0])
    # Bound from RK4: on a linear mode x'' = -w^2 x one step multiplies the energy by
    # |R(i w h)|^2 = 1 - (w h)^6 / 72 + O((w h)^8), so K steps lose K (w h)^6 / 72 of it at
    # most at the fastest w of the linearised arm; x10 for the nonlinearity (gravity,
    # Coriolis, M(q)), plus 1e-13 for the roundoff of the energy sum. (Measured: 6.9e-12, a
    # loss; 2.1e-10 at dt = 2e-4 and 6.7e-9 at 4e-4, the h^5 of K (w h)^6.)
    w = _fastest_frequency(x0, p)
    bound = 10.0 * steps * (w * dt) ** 6 / 72.0 + 1e-13
    print(f'\nenergy drift {drift:.2e} of {e[0]:.3f} J over 2 s at dt = 1e-4 '
          f'(w_max = {w:.1f} rad/s, bound {bound:.2e})')
    assert drift < bound, (drift, bound)
    assert np.ptp(xs[:, [1, 7]]) > 1.0 and np.ptp(xs[:, [3, 9]]) > 0.1    # and the motors


def test_energy_is_conserved_with_a_moving_stiffness_motor():
    # K_R = K_E Delta makes 1/2 sigma(theta_k) (theta - q)^2 an exact potential of (9)-(10)
    # (model.energy); theta_k rises, turns and falls, inside its stops for 0.4 s.
    motor = T1.replace(B_theta=0.0, B_k=0.0, K_R=T1.K_E * T1.Delta)
    p = ArmParams(motors=(motor, motor))
    x0 = np.array([0.3, 0.5, 0.3, 0.0, 1.7, 1.0, 0.2, -0.5, 0.2, 0.0, 1.7, 1.0])
    e, xs = _run(x0, p, 4000, 1e-4)
    tks = xs[:, [4, 10]]
    assert np.all((tks > T1.theta_k_min + 0.2) & (tks < T1.theta_k_max - 0.1))
    assert np.ptp(tks) > 0.2
    drift = float(np.max(np.abs(e - e[0])) / e[0])
    print(f'\nenergy drift with theta_k moving: {drift:.2e} of {e[0]:.3f} J over 0.4 s')
    assert drift < 1e-9


def test_energy_is_non_increasing_with_damping():
    # Table I's motor damping and link friction, K_R = K_E Delta (exact potential), u = 0.
    motor = T1.replace(K_R=T1.K_E * T1.Delta)
    p = ArmParams(motors=(motor, motor), C=(0.1, 0.05))
    e, xs = _run(X_MOVING, p, 2000, DT)
    tks = xs[:, [4, 10]]
    assert np.all((tks > T1.theta_k_min) & (tks < T1.theta_k_max))
    assert np.max(np.diff(e)) <= 1e-14 * e[0], np.max(np.diff(e))
    assert e[-1] < 0.5 * e[0]                    # and it does dissipate


def test_energy_terms_by_hand():
    x = X_MOVING
    q, dq = x[[0, 6]], x[[1, 7]]
    m, l, lc, I = (LINKS[k] for k in ('m', 'l', 'lc', 'I'))
    kinetic = 0.5 * dq @ _ref_M(q, m, l, lc, I) @ dq
    y1 = -lc[0] * math.cos(q[0])
    y2 = -l[0] * math.cos(q[0]) - lc[1] * math.cos(q[0] + q[1])
    y_hang = (-lc[0], -l[0] - lc[1])
    potential = 9.81 * (m[0] * (y1 - y_hang[0]) + m[1] * (y2 - y_hang[1]))
    motors = sum(0.5 * T1.J_theta * x[3 + 6 * i] ** 2 + 0.5 * T1.J_k * x[5 + 6 * i] ** 2
                 + 0.5 * T1.K_E * x[4 + 6 * i] ** 2 / (T1.Delta - T1.n * x[4 + 6 * i]) ** 2
                 * (x[2 + 6 * i] - x[6 * i]) ** 2 for i in range(2))
    assert arm.arm_energy(x) == pytest.approx(kinetic + potential + motors, rel=1e-13)


# --- N = 1 is the one-joint model ----------------------------------------------------------
def test_one_joint_arm_is_the_one_joint_model_bit_for_bit():
    m, lc, I, C = 2.0, 0.2, 0.027, 0.1
    p = ArmParams(m=(m,), l=(0.4,), lc=(lc,), I=(I,), C=(C,), gravity=9.81)
    single = T1.replace(M=I + m * lc ** 2, m=m, l_c=lc, C=C, g=9.81)
    x_arm = x_one = np.array(model.PAPER_INITIAL_STATE)
    u = np.array([3.0, 0.6])
    for k in range(1000):
        uk = u * math.sin(0.01 * k)
        x_arm = arm.arm_rk4_step(x_arm, uk, DT, p, substeps=2)
        x_one = model.rk4_step(x_one, uk, DT, single, substeps=2)
        assert np.array_equal(x_arm, x_one), k
    assert np.array_equal(arm.arm_dynamics(0.0, x_one, u, p), model.dynamics(0.0, x_one, u,
                                                                              single))
    assert arm.arm_energy(x_one, p) == model.energy(x_one, single)
    np.testing.assert_array_equal(arm.arm_mass_matrix([0.3], p), [[single.M]])
    assert arm.arm_forward_kinematics([0.0], p) == pytest.approx(np.array([[0.0, -0.4]]))


# --- the initial state ---------------------------------------------------------------------
def test_initial_state_is_an_equilibrium_and_the_config_holds_it():
    x0 = np.array(arm.ARM_INITIAL_STATE)
    assert x0.shape == (12,)
    np.testing.assert_array_equal(x0[[0, 6]], [1.0, 0.5])
    np.testing.assert_array_equal(x0[[1, 3, 5, 7, 9, 11]], 0.0)
    np.testing.assert_array_equal(x0[[4, 10]], [2.15, 2.15])
    # At rest the springs carry the links' weight: tau_E = g(q) (eq 9).
    q = x0[[0, 6]]
    tk = x0[[4, 10]]
    sigma = T1.K_E * tk ** 2 / (T1.Delta - T1.n * tk) ** 2
    tau_E = sigma * (x0[[2, 8]] - q)
    np.testing.assert_allclose(tau_E, _ref_g(q, LINKS['m'], LINKS['l'], LINKS['lc'], 9.81),
                               rtol=1e-14)
    # Holding voltages: the link motor balances tau_E, the stiffness motor tau_R (eqs 7-8).
    tau_R = T1.K_R * tk * (x0[[2, 8]] - q) ** 2 / (T1.Delta - T1.n * tk) ** 3
    u = np.array([tau_E[0] / T1.k_theta, tau_R[0] / T1.k_k,
                  tau_E[1] / T1.k_theta, tau_R[1] / T1.k_k])
    np.testing.assert_allclose(arm.arm_gravity_equilibrium(q, 2.15)[1], u, rtol=1e-13)
    x = x0
    for _ in range(100):                         # 0.1 s at 1 kHz
        x = arm.arm_rk4_step(x, u, DT)
        assert np.max(np.abs(x - x0)) < 1e-9
    # config/arm_2dof.yaml is this state and these links.
    values = load_params_file(ROOT / 'config' / 'arm_2dof.yaml', 'vsj_sim')
    assert tuple(values['initial_state']) == arm.ARM_INITIAL_STATE
    assert values['joints'] == 2
    assert all(isinstance(v, float) for key, vals in values.items() if key != 'joints'
               for v in (vals if isinstance(vals, list) else [vals]))
    assert ArmParams.from_yaml(ROOT / 'config' / 'arm_2dof.yaml') == arm.ARM_DEFAULT
    arm.check_arm_initial_state(values['initial_state'])


def test_defaults_are_the_issues():
    p = arm.ARM_DEFAULT
    assert (p.m, p.l, p.lc, p.I, p.C) == ((2.0, 1.0), (0.4, 0.3), (0.2, 0.15),
                                          (0.027, 0.0075), (0.0, 0.0))
    assert (p.gravity, p.payload_mass, p.n_joints) == (9.81, 0.0, 2)
    assert p.motors == (T1, T1)


# --- vectorization -------------------------------------------------------------------------
def test_batch_of_arms_with_different_payloads_equals_single_arms():
    payloads = np.array([0.0, 0.2, 0.5, 1.0, 2.0])
    batch = ArmParams(payload_mass=payloads)
    singles = [ArmParams(payload_mass=float(pm)) for pm in payloads]
    rng = np.random.default_rng(3)
    x = X_MOVING + rng.normal(0.0, 0.05, (5, 12))
    u = rng.uniform(-3.0, 3.0, (5, 4))
    u[0, 0] = 40.0                               # one saturates
    xl = x.copy()
    for _ in range(20):
        x = arm.arm_rk4_step(x, u, DT, batch, substeps=2)
        assert x.shape == (5, 12)
        xl = np.array([arm.arm_rk4_step(xl[i], u[i], DT, singles[i], substeps=2)
                       for i in range(5)])
        np.testing.assert_allclose(x, xl, rtol=1e-12, atol=1e-14)
    assert np.ptp(x[:, 6]) > 1e-3                 # the payloads do matter
    np.testing.assert_allclose(arm.arm_energy(x, batch),
                               [arm.arm_energy(x[i], singles[i]) for i in range(5)],
                               rtol=1e-13)
    # saturation per joint: 40 V acts as 24 V
    u_sat = u.copy()
    u_sat[0, 0] = 24.0
    np.testing.assert_array_equal(arm.arm_rk4_step(x, u, DT, batch),
                                  arm.arm_rk4_step(x, u_sat, DT, batch))


# --- hard stops and saturation per joint ---------------------------------------------------
def test_theta_k_hard_stops_per_joint():
    x = np.array(arm.ARM_INITIAL_STATE)
    _, u_eq = arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q, 2.15)
    u = u_eq.copy()
    u[1], u[3] = -1000.0, 1000.0                 # saturate at -24 V and +24 V
    for _ in range(500):
        x = arm.arm_rk4_step(x, u, DT, substeps=2)
        assert T1.theta_k_min <= x[4] <= T1.theta_k_max
        assert T1.theta_k_min <= x[10] <= T1.theta_k_max
    assert x[4] == T1.theta_k_min and x[5] == 0.0          # joint 1 rests on its lower stop
    assert x[10] == T1.theta_k_max and x[11] == 0.0        # joint 2 on its upper stop
    # Driven back, each leaves its stop.
    u[1], u[3] = 24.0, -24.0
    x = arm.arm_rk4_step(x, u, DT)
    assert T1.theta_k_min < x[4] and x[10] < T1.theta_k_max
    # The elastic torques beyond the stops are those at the stops (clamped in the stages).
    x_out = np.array(arm.ARM_INITIAL_STATE)
    x_in = x_out.copy()
    x_out[[4, 10]] = (0.1, 2.45)
    x_in[[4, 10]] = (T1.theta_k_min, T1.theta_k_max)
    np.testing.assert_array_equal(arm.arm_dynamics(0, x_out, u)[[1, 3, 7, 9]],
                                  arm.arm_dynamics(0, x_in, u)[[1, 3, 7, 9]])


# --- the payload ---------------------------------------------------------------------------
@pytest.mark.parametrize('payload', [0.0, 0.3, 2.5])
def test_payload_is_a_point_mass_at_the_tip(payload):
    p = ArmParams(payload_mass=payload)
    m, l, lc, I = (LINKS[k] for k in ('m', 'l', 'lc', 'I'))
    for q in ([0.0, 0.0], [1.0, 0.5], [-2.0, 2.5], [0.3, -1.2]):
        M_tip, g_tip = _point_mass_terms(q, payload, l, 9.81)
        np.testing.assert_allclose(arm.arm_mass_matrix(q, p), _ref_M(q, m, l, lc, I) + M_tip,
                                   rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(arm.arm_gravity_torque(q, p),
                                   _ref_g(q, m, l, lc, 9.81) + g_tip, rtol=1e-13, atol=1e-14)
    # The Coriolis terms use the same coupling constant m_2 l_1 l_c2 as M's cos q_2 term:
    # with the payload it is m_2 l_1 l_c2 + p l_1 l_2.
    assert p.coupling == pytest.approx(m[1] * l[0] * lc[1] + payload * l[0] * l[1], rel=1e-14)
    if payload == 0.0:
        assert (p.m_eff, p.lc_eff, p.I_eff) == (m, lc, I)        # unchanged, bit for bit


def test_forward_kinematics():
    p = arm.ARM_DEFAULT
    np.testing.assert_allclose(arm.arm_forward_kinematics([0.0, 0.0], p),
                               [[0.0, -0.4], [0.0, -0.7]], atol=1e-15)
    np.testing.assert_allclose(arm.arm_forward_kinematics([math.pi / 2, -math.pi / 2], p),
                               [[0.4, 0.0], [0.4, -0.3]], atol=1e-15)
    q = np.array([[1.0, 0.5], [-0.3, 2.0]])
    ends = arm.arm_forward_kinematics(q, p)
    assert ends.shape == (2, 2, 2)
    for row, (q1, q2) in zip(ends, q):
        assert row[0] == pytest.approx([0.4 * math.sin(q1), -0.4 * math.cos(q1)])
        assert row[1] == pytest.approx(row[0] + [0.3 * math.sin(q1 + q2),
                                                 -0.3 * math.cos(q1 + q2)])


# --- validation ----------------------------------------------------------------------------
@pytest.mark.parametrize('changes, name', [
    (dict(m=(-1.0, 1.0)), r'links\.m\[0\]'),
    (dict(m=(2.0, 0.0)), r'links\.m\[1\]'),
    (dict(I=(0.027, -0.1)), r'links\.I\[1\]'),
    (dict(l=(0.4, math.nan)), r'links\.l\[1\]'),
    (dict(lc=(0.5, 0.15)), r'links\.lc\[0\]'),
    (dict(lc=(0.2, 0.31)), r'links\.lc\[1\]'),
    (dict(lc=(0.0, 0.15), I=(0.0, 0.0075)), r'links\.I\[0\]'),
    (dict(C=(0.0, -0.1)), r'links\.C\[1\]'),
    (dict(gravity=-9.81), 'gravity'),
    (dict(payload_mass=-0.1), 'payload_mass'),
    (dict(payload_mass=np.array([0.0, -0.1])), 'payload_mass'),
    (dict(lc=(0.2,)), r'links\.lc'),
    (dict(I=(0.027, 0.0075, 0.01)), r'links\.I'),
    (dict(m=2.0), r'links\.m'),
    (dict(motors=(T1,)), 'motors'),
    (dict(motors=(T1, dataclasses.replace(T1, theta_k_max=2.6))), r'motors\[1\]\.theta_k_max'),
])
def test_params_refuse_bad_values_naming_the_parameter(changes, name):
    with pytest.raises(ValueError, match=name) as info:
        ArmParams(**changes)
    print(info.value)


def test_refusal_messages_give_the_value_and_the_range():
    with pytest.raises(ValueError) as info:
        ArmParams(m=(-1.0, 1.0))
    assert str(info.value) == 'parameter links.m[0] = -1.0 kg refused: allowed (0, inf) kg'
    with pytest.raises(ValueError) as info:
        ArmParams(lc=(0.2, 0.31))
    assert '0.31' in str(info.value) and 'links.l[1] = 0.3' in str(info.value)
    with pytest.raises(ValueError, match=r'links\.lc .*joints = 2'):
        ArmParams.from_mapping({'joints': 2, 'links.lc': [0.2]})
    with pytest.raises(ValueError, match='initial_state'):
        arm.check_arm_initial_state(arm.ARM_INITIAL_STATE[:6])
    bad = list(arm.ARM_INITIAL_STATE)
    bad[10] = 2.45
    with pytest.raises(ValueError, match='joint 2.*theta_k'):
        arm.check_arm_initial_state(bad)
    with pytest.raises(ValueError, match=r'\(\.\.\., 12\)'):
        arm.arm_rk4_step(np.zeros(6), np.zeros(4), DT)
    with pytest.raises(ValueError, match=r'\(\.\.\., 4\)'):
        arm.arm_rk4_step(np.zeros(12), np.zeros(2), DT)


def test_three_joints_are_not_implemented():
    with pytest.raises(NotImplementedError, match='1 or 2 joints'):
        ArmParams(m=(1.0,) * 3, l=(0.3,) * 3, lc=(0.1,) * 3, I=(0.01,) * 3, C=(0.0,) * 3)


def test_non_finite_input_and_blow_up_raise_as_the_model_does():
    with pytest.raises(ValueError, match='non-finite voltage'):
        arm.arm_rk4_step(X_MOVING, [math.nan, 0.0, 0.0, 0.0], DT)
    x = X_MOVING.copy()
    x[7] = math.inf
    with pytest.raises(model.NonFiniteStateError):
        arm.arm_rk4_step(x, np.zeros(4), DT)

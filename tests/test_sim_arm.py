"""In-process tests of `vsj-sim` with `joints: 2` (the two-joint arm of vsj_sim_ros.arm): the
N-joint wire contract, lockstep against `arm.arm_rk4_step` by hand, real time, refusals and
the shipped params file. `joints: 1` is the one-joint node, pinned by tests/test_sim_node.py
and the other simulator tests; here only its parameter set is checked."""
import contextlib
import math
import pathlib

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from rosutil import (SimListener, drive_simulator_process, ros_executor, spin_future,
                     spin_until)
from vsj_msgs_py import contract
from vsj_msgs_py.spec import load_params_file
from vsj_msgs_py.views import stamp_ns
from vsj_sim_ros import arm, model, sim_node
from vsj_sim_ros.driver import LockstepDriver, constant_policy
from vsj_sim_ros.sim_node import VsjSimNode
from vsj_sim_ros.timing import PeriodIntegrator

ROOT = pathlib.Path(__file__).resolve().parents[1]
ARM_YAML = ROOT / 'config' / 'arm_2dof.yaml'
N = 2
X_EQ = np.array(arm.ARM_INITIAL_STATE)
U_EQ = tuple(float(v) for v in arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q,
                                                           arm.ARM_INITIAL_THETA_K)[1])
NAMES = ['vsj_link_1', 'vsj_motor_1', 'vsj_stiffness_motor_1',
         'vsj_link_2', 'vsj_motor_2', 'vsj_stiffness_motor_2']


def make_arm_sim(context, **params):
    params.setdefault('joints', N)
    return VsjSimNode(context=context,
                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


@contextlib.contextmanager
def arm_sim(**params):
    """An arm simulator and a listener of its topics in a fresh Context, its first state
    received; yields (executor, context, sim, listener)."""
    with ros_executor() as (executor, context):
        sim = make_arm_sim(context, **params)
        listener = SimListener(context, joints=N)
        executor.add_node(sim)
        executor.add_node(listener)
        assert spin_until(executor, lambda: listener.states, 5.0)
        yield executor, context, sim, listener


def equilibrium_tolerance(steps, dt):
    """Bound on max |x_k - x_eq| over `steps` steps at the holding voltages [rad, rad/s].

    x_eq is an exact equilibrium in real numbers; in floating point the dynamics leave a
    residual acceleration a_r = max |f(x_eq, u_eq)| (~4e-13 rad/s^2). Unopposed it moves a
    velocity by at most a_r T over T = steps dt (a position by 1/2 a_r T^2, less), and each
    RK4 step rounds the state by about an ulp of its largest entry, eps max|x|. Ten times
    their sum: 1.7e-12 for 200 steps at 1 ms.
    """
    residual = np.abs(arm.arm_dynamics(0.0, X_EQ, U_EQ)).max()
    return 10.0 * (residual * steps * dt + steps * np.finfo(float).eps * np.abs(X_EQ).max())


def arm_by_hand(steps, rate_hz, policy, x0=X_EQ, substeps=1, tau_ext=0.0,
                params=arm.ARM_DEFAULT):
    """The run with arm.arm_rk4_step alone, the command of step k at its stamp."""
    xs = [np.asarray(x0, dtype=float)]
    for k in range(steps):
        u = policy(model.step_stamp_s(k, rate_hz), xs[-1])
        xs.append(arm.arm_rk4_step(xs[-1], u, 1.0 / rate_hz, params, substeps, tau_ext))
    return np.array(xs)


def policy_arm(t, x):
    """Distinct, deterministic voltages per motor [V] around the holding ones."""
    return (U_EQ[0] + 3.0 * math.sin(7.0 * t), U_EQ[1] + 0.4 * math.cos(5.0 * t),
            U_EQ[2] - 2.0 * math.sin(11.0 * t), U_EQ[3] + 0.3 * math.sin(3.0 * t))


def test_one_joint_parameter_set_is_todays_plus_joints():
    names = [s.name for s in sim_node.SIM_PARAM_SPECS]
    assert names[0] == 'joints' and sim_node.JOINTS_SPEC.default == 1
    assert not any(n.startswith('links.') or n in ('gravity', 'payload_mass') for n in names)
    assert 'plant.M' in names and 'plant.g' in names
    two = {s.name: s for s in sim_node.sim_param_specs(2)}
    assert not any(f'plant.{f}' in two for f in arm.VSA_LINK_FIELDS)   # the links' are arm's
    assert {'links.m', 'links.l', 'links.lc', 'links.I', 'links.C', 'gravity',
            'payload_mass'} <= set(two)
    assert (two['initial_state'].length, two['sensor_noise_std'].length,
            two['encoder_resolution'].length) == (12, 12, 6)
    assert two['initial_state'].default == list(arm.ARM_INITIAL_STATE)
    assert contract.joint_names(1) == contract.JOINT_NAMES
    assert list(contract.joint_names(2)) == NAMES
    assert contract.reference_joint_names(2) == (
        'vsj_link_1', 'vsj_stiffness_motor_1', 'vsj_stiffness_1',
        'vsj_link_2', 'vsj_stiffness_motor_2', 'vsj_stiffness_2')
    assert contract.command_labels(2) == ('u_m_1', 'u_k_1', 'u_m_2', 'u_k_2')
    assert contract.joint_topic(contract.TOPIC_STIFFNESS, 2, 2) == '/vsj/stiffness_2'
    assert contract.joint_topic(contract.TOPIC_STIFFNESS, 1, 1) == contract.TOPIC_STIFFNESS


def test_two_joints_hold_the_gravity_equilibrium_in_lockstep_laid_out_per_the_contract():
    steps, dt = 200, 1e-3
    with arm_sim(mode='lockstep') as (executor, context, sim, listener):
        assert spin_until(executor, lambda: all(listener.stiffness_by_joint), 5.0)
        first = listener.states[-1]
        driver = LockstepDriver(steps, constant_policy(*U_EQ), joints=N, context=context)
        executor.add_node(driver)
        assert spin_future(executor, driver.done, 30.0), 'lockstep arm stalled'
        assert spin_until(executor, lambda: stamp_ns(listener.states[-1]) == steps * 1_000_000,
                          5.0)
        last = listener.states[-1]
        stats = sim.stats
    # Layout: per joint link, motor, stiffness motor; positions q, theta, theta_k; velocities.
    assert list(first.name) == NAMES and stamp_ns(first) == 0
    assert list(first.position) == X_EQ[0::2].tolist()
    assert list(first.velocity) == X_EQ[1::2].tolist()
    # Effort per joint: tau_E_i (= g_i(q) at the equilibrium), then the applied motor
    # torques: 0 before the first command, k_theta u_m_i and k_k u_k_i after it.
    g = arm.arm_gravity_torque(np.array(arm.ARM_INITIAL_Q))
    np.testing.assert_allclose(np.array(first.effort)[[0, 3]], g, rtol=1e-12)
    assert np.array(first.effort)[[1, 2, 4, 5]].tolist() == [0.0] * 4
    T = model.TABLE_I
    np.testing.assert_allclose(np.array(last.effort)[[1, 2, 4, 5]],
                               [T.k_theta * U_EQ[0], T.k_k * U_EQ[1], T.k_theta * U_EQ[2],
                                T.k_k * U_EQ[3]], rtol=1e-15)
    sigma = contract.stiffness(arm.ARM_INITIAL_THETA_K)
    assert [s[-1].data for s in listener.stiffness_by_joint] == pytest.approx(
        [sigma, sigma], rel=1e-12)
    # The state stays at the equilibrium: the driver's 201 states, in the contract's order.
    np.testing.assert_allclose(driver.t, np.arange(steps + 1) * dt, rtol=0, atol=1e-12)
    tol = equilibrium_tolerance(steps, dt)
    deviation = np.abs(driver.x - X_EQ).max()
    assert deviation <= tol, (deviation, tol)
    assert stats['commands_accepted'] == steps and stats['rejected'] == {}
    assert stats['hard_stop_steps'] == stats['hard_stop_steps_1'] == 0
    # The check can fail: the same voltages with the joints' pairs swapped leave it at once.
    swapped = U_EQ[2:] + U_EQ[:2]
    assert np.abs(arm_by_hand(steps, 1000.0, constant_policy(*swapped))[-1] - X_EQ).max() \
        > 1e3 * tol


def test_lockstep_two_joints_equal_arm_rk4_step_by_hand_bit_for_bit():
    """The node runs arm.arm_rk4_step on the state it published (float64 both ways, no
    conversion on the wire) with the command received, so equal to the bit."""
    steps, rate = 300, 2000.0
    tau = (0.0, 0.3)                                   # [Nm] on link 2 only
    with arm_sim(mode='lockstep', rate_hz=rate, substeps=2) as (executor, context, sim,
                                                                listener):
        listener.dist_pubs[1].publish(Float64(data=tau[1]))
        assert spin_until(executor, lambda: listener.diag and listener.last_diag_values()[0].get(
            'disturbance_torque_2_Nm') == str(tau[1]), 5.0)
        driver = LockstepDriver(steps, policy_arm, joints=N, context=context)
        executor.add_node(driver)
        assert spin_future(executor, driver.done, 30.0), 'lockstep arm stalled'
        values, _ = listener.last_diag_values()
    expected = arm_by_hand(steps, rate, policy_arm, substeps=2, tau_ext=tau)
    np.testing.assert_array_equal(driver.x, expected)
    assert np.ptp(driver.x[:, 0]) > 1e-3 and np.ptp(driver.x[:, 6]) > 1e-3   # both moved
    assert values['joints'] == '2' and values['disturbance_torque_1_Nm'] == '0.0'
    assert {'u_m_1_applied_V', 'u_k_2_applied_V'} <= set(values)


def test_wrong_length_command_is_rejected_counted_and_the_node_keeps_running():
    with arm_sim(mode='lockstep', diagnostics_period=0.1) as (executor, context, sim,
                                                              listener):
        # One at a time (command QoS depth 1).
        for i, bad in enumerate(([1.0, 2.0], [1.0] * 6, [1.0, 2.0, math.nan, 0.0])):
            listener.send(bad)
            assert spin_until(executor,
                              lambda: sum(sim.stats['rejected'].values()) == i + 1, 5.0)
        assert sim.stats['rejected'] == {'wrong_length': 2, 'non_finite': 1}
        assert sim.step_index == 0 and sim.state == tuple(X_EQ)
        n = len(listener.diag)
        assert spin_until(executor, lambda: len(listener.diag) > n, 5.0)
        values, status = listener.last_diag_values()
        assert values['rejected_wrong_length'] == '2' and status.level == status.WARN
        listener.send(U_EQ)                               # a valid command steps again
        assert spin_until(executor, lambda: sim.step_index == 1, 5.0)
        assert all(math.isfinite(v) for v in sim.state) and len(sim.state) == 12
        # Inactive (lifecycle) holds the arm; cleanup resets it to initial_state, step 0.
        sim.trigger_deactivate()
        listener.send(U_EQ)
        assert spin_until(executor, lambda: sim.stats['commands_while_inactive'] == 1, 5.0)
        assert sim.step_index == 1
        sim.trigger_cleanup()
        assert sim.step_index == 0 and sim.state == tuple(X_EQ)


def test_realtime_two_joints_hold_brake_equilibrium_watchdog_and_command_timing():
    """Real time, `retroactive` (a command acts over its whole period, so u_eq from the
    first command on holds the equilibrium as in lockstep), hold_until_command."""
    rate = 500.0
    with arm_sim(mode='realtime', rate_hz=rate, hold_until_command=True,
                 command_timing='retroactive', command_timeout=0.2) as (executor, context, sim,
                                                                        listener):
        assert spin_until(executor, lambda: len(listener.states) >= 20, 5.0)
        held = listener.states[-1]
        # Time runs: 19 periods, less the sampling grid's move onto an earlier tick's phase
        # (docs/sim.md; 0.81 ms once in a fresh-clone CI run), taken as under a period.
        assert stamp_ns(held) - stamp_ns(listener.states[0]) >= 18 * 2_000_000
        assert list(held.position) == X_EQ[0::2].tolist()        # the brake: x(0) exactly
        k0 = len(listener.states)
        assert spin_until(executor, lambda: listener.send(U_EQ) or
                          len(listener.states) >= k0 + 50, 5.0)
        k_theta = model.TABLE_I.k_theta
        assert listener.states[-1].effort[1] == k_theta * U_EQ[0]
        assert listener.states[-1].effort[4] == k_theta * U_EQ[2]
        steps = sim.step_index
        deviation = max(np.abs(np.array(m.position) - X_EQ[0::2]).max()
                        for m in listener.states[k0:])
        assert deviation <= equilibrium_tolerance(steps, 1.0 / rate)
        timing = listener.timing[-1].data
        assert len(timing) == 3 + 4 and tuple(timing[3:]) == U_EQ
        # No more commands: 0 V on every motor after command_timeout.
        assert spin_until(executor, lambda: list(np.array(listener.states[-1].effort)
                                                 [[1, 2, 4, 5]]) == [0.0] * 4, 2.0)
        assert sim.stats['watchdog_trips'] >= 1


def test_real_time_arrival_timing_of_an_arm_is_arm_rk4_step_piecewise():
    """The real-time period integrator on an arm (ROS-free): a command arriving 0.35 ms into
    a 1 ms period acts from then on (the held voltages before it), per joint saturated."""
    ns = 1_000_000
    periods = PeriodIntegrator('arrival', ns, contract.command_dim(N))
    u_new = (30.0, -1.0, 2.0, 0.5)                        # u_m_1 beyond the 24 V supply
    periods.command(350_000, u_new)
    x1, u1 = periods.period(tuple(X_EQ), 0, arm.ARM_DEFAULT, 1, (0.0, 0.0))
    x = arm.arm_rk4_step(X_EQ, (0.0,) * 4, 0.35e-3)
    x = arm.arm_rk4_step(x, u_new, 1e-3 - 0.35e-3)
    np.testing.assert_array_equal(x1, x)
    assert u1 == (24.0, -1.0, 2.0, 0.5) and periods.held == u_new
    x2, _ = periods.period(x1, ns, arm.ARM_DEFAULT, 1, (0.0, 0.0), zero=True)   # watchdog
    np.testing.assert_array_equal(x2, arm.arm_rk4_step(x1, (0.0,) * 4, 1e-3))


def test_invalid_joints_and_initial_state_are_refused_naming_parameter_value_range():
    with ros_executor() as (executor, context):
        for joints in (3, 0):
            with pytest.raises(ValueError) as info:
                make_arm_sim(context, joints=joints)
            text = str(info.value)
            assert 'joints' in text and f'({joints})' in text and '[1, 2]' in text, text
        six = list(model.PAPER_INITIAL_STATE)
        with pytest.raises(ValueError, match=r'initial_state = \[1\.0, .*refused: allowed 12 '
                                             r'values'):
            make_arm_sim(context, initial_state=six)
        off_stop = list(X_EQ)
        off_stop[10] = 2.45                           # theta_k of joint 2 beyond its stop
        with pytest.raises(ValueError, match=r'joint 2: .*plant\.theta_k_max'):
            make_arm_sim(context, initial_state=off_stop)
        with pytest.raises(ValueError, match=r'links\.lc\[1\] = 0\.5 m refused'):
            make_arm_sim(context, **{'links.lc': [0.2, 0.5]})
        sim = make_arm_sim(context, mode='lockstep')
        assert sim.has_parameter('links.m') and not sim.has_parameter('plant.M')
        for name, value in (('initial_state', six), ('joints', 1), ('links.m', [1.0])):
            result = sim.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and name in result.reason, (name, result.reason)
        assert sim.set_parameters([Parameter('payload_mass', value=0.5)])[0].successful
        assert sim._plant.payload_mass == 0.5 and sim._plant.m_eff[1] == 1.5
        sim.destroy_node()
        one = VsjSimNode(context=context)
        assert one.get_parameter('joints').value == 1 and not one.has_parameter('links.m')
        one.destroy_node()


def test_the_shipped_arm_params_file_in_process_and_through_the_console_script():
    file_values = load_params_file(ARM_YAML, 'vsj_sim')
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, cli_args=['--ros-args', '--params-file',
                                                    str(ARM_YAML), '-p', 'mode:=lockstep'])
        for name, value in file_values.items():
            declared = sim.get_parameter(name).value
            assert (list(declared) if isinstance(value, list) else declared) == value, name
        assert sim.state == tuple(file_values['initial_state']) == arm.ARM_INITIAL_STATE
        assert sim._plant == arm.ArmParams.from_yaml(ARM_YAML)
    x, out = drive_simulator_process(['--params-file', str(ARM_YAML), '-p', 'mode:=lockstep'],
                                     100, policy_arm, joints=N)
    np.testing.assert_array_equal(x, arm_by_hand(100, 1000.0, policy_arm))
    assert 'joints=2 mode=lockstep' in out

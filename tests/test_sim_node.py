"""In-process tests of the `vsj-sim` node: wire format, lockstep, watchdog, rejection, params."""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from rosutil import SimListener as Listener
from rosutil import (drive_simulator_process, node_names, ros_executor, spin_future,
                     spin_until)
from vsj_msgs_py import qos
from vsj_msgs_py.views import stamp_ns
from vsj_sim_ros import model
from vsj_sim_ros.driver import LockstepDriver
from vsj_sim_ros.sim_node import VsjSimNode

X0 = model.PAPER_INITIAL_STATE


def make_sim(context, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return VsjSimNode(context=context, parameter_overrides=overrides)


def policy_sine(t, x):
    """A non-trivial, deterministic input [V]."""
    return 3.0 * math.sin(7.0 * t) + 3.5, 0.4 * math.cos(5.0 * t) + 0.7


def offline(steps, rate_hz, policy, x0=X0, substeps=1, params=model.TABLE_I):
    """The same run with the model alone (what the node must reproduce exactly)."""
    xs = [tuple(x0)]
    x = tuple(x0)
    for k in range(steps):
        u = policy(round(k * 1e9 / rate_hz) * 1e-9, x)    # the stamp the driver sees [s]
        x = model.rk4_step_scalar(x, u[0], u[1], 1.0 / rate_hz, params, substeps)
        xs.append(x)
    return np.array(xs)


def drive(steps, rate_hz=1000.0, policy=policy_sine, **sim_params):
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='lockstep', rate_hz=rate_hz, **sim_params)
        driver = LockstepDriver(steps, policy, context=context)
        executor.add_node(sim)
        executor.add_node(driver)
        assert spin_future(executor, driver.done, timeout_s=30.0), 'lockstep run stalled'
        return driver.t.copy(), driver.x.copy(), driver.u.copy(), sim.stats


def test_joint_state_names_order_units_and_stiffness():
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='lockstep')
        listener = Listener(context)
        executor.add_node(sim)
        executor.add_node(listener)
        # The waiting state is republished, so a late subscriber gets it.
        assert spin_until(executor, lambda: listener.states and listener.stiffness
                          and listener.clock, 5.0)
        msg = listener.states[-1]
        assert list(msg.name) == ['vsj_link', 'vsj_motor', 'vsj_stiffness_motor']
        assert list(msg.position) == [X0[0], X0[2], X0[4]]            # q, theta, theta_k [rad]
        assert list(msg.velocity) == [X0[1], X0[3], X0[5]]            # [rad/s]
        sigma0 = model.TABLE_I.K_E * 2.15 ** 2 / (0.015 - 0.006 * 2.15) ** 2
        assert sigma0 == pytest.approx(169.806, abs=1e-3)   # docs/findings.md#stiffness-at-x0
        assert msg.effort[0] == pytest.approx(sigma0 * (X0[2] - X0[0]), rel=1e-12)  # tau_E [Nm]
        assert list(msg.effort[1:]) == [0.0, 0.0]                     # no voltage applied yet
        assert stamp_ns(msg) == 0
        assert listener.stiffness[-1].data == pytest.approx(sigma0, rel=1e-12)
        assert listener.clock[-1].clock.sec == 0 and listener.clock[-1].clock.nanosec == 0
        # One command: the applied motor torques appear as efforts, the stamp advances by dt.
        n = len(listener.states)
        listener.send([30.0, -2.0])                                   # u_m saturates at 24 V
        assert spin_until(executor, lambda: any(stamp_ns(m) == 1_000_000
                                                for m in listener.states[n:]), 5.0)
        msg = next(m for m in listener.states[n:] if stamp_ns(m) == 1_000_000)
        assert msg.effort[1] == pytest.approx(model.TABLE_I.k_theta * 24.0, rel=1e-12)
        assert msg.effort[2] == pytest.approx(model.TABLE_I.k_k * -2.0, rel=1e-12)
        assert spin_until(executor, lambda: listener.clock[-1].clock.nanosec == 1_000_000, 5.0)


def test_lockstep_is_deterministic_and_equals_the_model():
    steps = 400
    t1, x1, u1, _ = drive(steps, rate_hz=2000.0, substeps=2)
    t2, x2, u2, _ = drive(steps, rate_hz=2000.0, substeps=2)
    assert np.array_equal(x1, x2) and np.array_equal(u1, u2) and np.array_equal(t1, t2)
    np.testing.assert_allclose(t1, np.arange(steps + 1) / 2000.0, rtol=0, atol=1e-12)
    expected = offline(steps, 2000.0, policy_sine, substeps=2)
    np.testing.assert_array_equal(x1, expected)          # the node runs the model, bit for bit
    assert np.ptp(x1[:, 0]) > 1e-3                       # the joint really moved


def test_lockstep_seeded_noise_is_reproducible_and_leaves_the_truth_alone():
    std = [1e-3, 1e-2, 1e-3, 1e-2, 1e-3, 1e-2]
    _, xa, _, _ = drive(100, sensor_noise_std=std, noise_seed=7)
    _, xb, _, _ = drive(100, sensor_noise_std=std, noise_seed=7)
    _, xc, _, _ = drive(100, sensor_noise_std=std, noise_seed=8)
    assert np.array_equal(xa, xb) and not np.array_equal(xa, xc)
    # The policy ignores x, so the true trajectory is the noise-free one; the measurement
    # deviates from it by the configured standard deviations.
    dev = (xa - offline(100, 1000.0, policy_sine)) / np.array(std)
    assert 0.8 < dev.std() < 1.2 and np.abs(dev).max() < 6.0


def test_rejected_commands_do_not_step_and_are_counted():
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='lockstep', diagnostics_period=0.1)
        listener = Listener(context)
        executor.add_node(sim)
        executor.add_node(listener)
        assert spin_until(executor, lambda: listener.states, 5.0)
        # One at a time: command QoS is depth 1, a burst would keep only the newest.
        for i, bad in enumerate(([1.0, 2.0, 3.0], [1.0], [math.nan, 0.0], [0.0, math.inf])):
            listener.send(bad)
            assert spin_until(executor,
                              lambda: sum(sim.stats['rejected'].values()) == i + 1, 5.0)
        assert sim.step_index == 0 and sim.state == tuple(X0)
        assert sim.stats['rejected'] == {'wrong_length': 2, 'non_finite': 2}
        n = len(listener.diag)
        assert spin_until(executor, lambda: len(listener.diag) > n, 5.0)
        values, status = listener.last_diag_values()
        assert values['commands_rejected'] == '4' and values['rejected_non_finite'] == '2'
        assert status.level == status.WARN
        listener.send([1.0, 0.5])                        # a valid command steps again
        assert spin_until(executor, lambda: sim.step_index == 1, 5.0)
        assert all(math.isfinite(v) for v in sim.state)


def test_realtime_watchdog_zeroes_the_voltage_and_releases_on_next_command():
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='realtime', rate_hz=500.0, command_timeout=0.05,
                       diagnostics_period=0.1)
        listener = Listener(context)
        executor.add_node(sim)
        executor.add_node(listener)
        assert spin_until(executor, lambda: listener.states, 5.0)
        listener.send([10.0, 0.0])
        k_theta = model.TABLE_I.k_theta
        assert spin_until(executor, lambda: listener.states[-1].effort[1] == 10.0 * k_theta,
                          5.0)
        # No more commands: within command_timeout (+ scheduling slack) the sim applies 0 V.
        assert spin_until(executor, lambda: listener.states[-1].effort[1] == 0.0, 2.0)
        assert sim.stats['watchdog_trips'] == 1
        assert spin_until(executor, lambda: listener.diag and listener.last_diag_values()[0]
                          ['watchdog_tripped'] == 'True', 2.0)
        listener.send([5.0, 0.0])
        assert spin_until(executor, lambda: listener.states[-1].effort[1] == 5.0 * k_theta,
                          2.0)
        # Keep commanding (as a controller does): the watchdog stays released.
        assert spin_until(executor, lambda: listener.send([5.0, 0.0]) or
                          listener.last_diag_values()[0]['watchdog_tripped'] == 'False', 2.0)
        assert sim.stats['watchdog_trips'] >= 1
        # Stamps advance by whole periods of 1/rate_hz (more than one when timer ticks were
        # missed and the simulator caught up), and keep up with the wall clock.
        stamps = np.array([stamp_ns(m) for m in listener.states[-20:]])
        assert np.all(np.diff(stamps) % 2_000_000 == 0) and np.all(np.diff(stamps) > 0)
        # A host stall leaves them behind by what exceeds one catch-up (0.1 s); the next
        # ticks take the rest.
        def lag_s():
            return (sim.get_clock().now().nanoseconds - stamp_ns(listener.states[-1])) * 1e-9
        assert spin_until(executor, lambda: lag_s() < 0.1, 2.0), \
            f'realtime stamps {lag_s():.3f} s behind the wall clock'


def test_runtime_parameter_changes_are_validated():
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='lockstep')
        executor.add_node(sim)
        bad = [('plant.M', -1.0, 'plant.M'), ('plant.theta_k_max', 2.6, 'plant.theta_k_max'),
               ('voltage_limit', 0.0, 'voltage_limit'), ('substeps', 0, 'substeps'),
               ('initial_state', [1.0, 0.0, 1.0, 0.0, 2.45, 0.0], 'initial_state'),
               ('sensor_noise_std', [0.1, 0.0], 'sensor_noise_std')]
        for name, value, named in bad:
            result = sim.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful, name
            # Ours or rclpy's descriptor-range message: both name parameter, value and range.
            assert named in result.reason and str(value)[:3] in result.reason, result.reason
        assert sim.get_parameter('plant.M').value == 0.162
        result = sim.set_parameters([Parameter('mode', value='realtime')])[0]
        assert not result.successful                      # structural: read-only
        assert sim.set_parameters([Parameter('plant.M', value=0.2)])[0].successful
        assert sim._plant.M == 0.2                        # the plant follows accepted values


def test_invalid_start_parameters_are_refused_with_a_clear_message():
    with ros_executor() as (executor, context):
        for name, value, text in (('plant.K_E', -1e-4, 'plant.K_E = -0.0001 refused'),
                                  ('plant.theta_k_max', 2.5, 'Delta/plant.n = 2.5'),
                                  ('mode', 'fast', 'realtime | lockstep'),
                                  ('rate_hz', -5.0, 'rate_hz')):
            with pytest.raises(ValueError, match=text.replace('.', r'\.').replace('|', r'\|')):
                make_sim(context, **{name: value})
        assert 'vsj_sim' not in node_names(context)   # a refused start leaves no node


def test_disturbance_torque_enters_the_link_equation():
    def zero(t, x):
        return 0.0, 0.0
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='lockstep')
        listener = Listener(context)
        executor.add_node(sim)
        executor.add_node(listener)
        listener.dist_pub.publish(Float64(data=5.0))
        listener.dist_pub.publish(Float64(data=math.nan))    # rejected, 5 Nm kept
        assert spin_until(executor, lambda: sim.stats['disturbances_rejected'] == 1, 5.0)
        driver = LockstepDriver(50, zero, context=context)
        executor.add_node(driver)
        assert spin_future(executor, driver.done, 10.0)
    x = tuple(X0)
    for _ in range(50):
        x = model.rk4_step_scalar(x, 0.0, 0.0, 1e-3, model.TABLE_I, 1, 5.0)
    np.testing.assert_array_equal(driver.x[-1], x)


def test_hard_stop_is_reported_and_theta_k_stays_below_delta_over_n():
    _, x, _, stats = drive(300, policy=lambda t, x: (0.0, 24.0))
    assert x[:, 4].max() == model.TABLE_I.theta_k_max < 0.015 / 0.006
    assert stats['hard_stop_steps'] > 0 and np.all(np.isfinite(x))


def test_separate_process_simulator_is_driven_step_by_step(tmp_path):
    """`vsj-sim --ros-args -p mode:=lockstep` in its own process, driven from this one."""
    x, out = drive_simulator_process(['-p', 'mode:=lockstep', '-p', 'rate_hz:=1000'], 300,
                                     policy_sine)
    np.testing.assert_array_equal(x, offline(300, 1000.0, policy_sine))
    assert 'mode=lockstep' in out


@pytest.mark.parametrize('hold', [True, False])
def test_realtime_hold_until_command_keeps_x0_until_the_first_command(hold):
    """hold_until_command (a brake): stamps advance, the state stays x(0) until a command;
    without it the joint moves at 0 V from the start (gravity: q falls below 1 rad)."""
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='realtime', rate_hz=500.0, hold_until_command=hold)
        listener = Listener(context)
        executor.add_node(sim)
        executor.add_node(listener)
        assert spin_until(executor, lambda: len(listener.states) >= 60, 10.0)
        stamps = [stamp_ns(m) for m in listener.states]
        # Time runs: 59 periods, less the sampling grid's move onto an earlier tick's phase
        # (docs/sim.md; 0.81 ms once in a fresh-clone CI run), taken as under a period.
        assert stamps[-1] - stamps[0] >= 58 * 2_000_000
        q = np.array([m.position[0] for m in listener.states])
        if hold:
            assert np.all(q == X0[0]) and listener.states[-1].velocity[0] == 0.0
            # Sent once the simulator's subscription is matched (a command sent before can
            # come seconds late), then released: integrating.
            assert spin_until(executor, lambda: qos.matched_readers(listener, listener.cmd_pub),
                              10.0)
            k = len(listener.states)
            listener.send([3.5, 0.8])
            assert spin_until(executor, lambda: any(m.position[2] != X0[2]
                                                    for m in listener.states[k:]), 10.0)
        else:
            assert q[-1] < X0[0] - 1e-4                             # falling at 0 V


def test_realtime_stamps_are_the_sampling_instants_on_the_wall_clock(monkeypatch):
    """Ticks made by hand (time.monotonic of the node patched; nothing spins): 1 ms periods,
    ticks 0.5 ms after the grid instants of the origin, then one 0.9 ms late and the next on
    its phase 0.1 ms after it, which the simulator steps too. That moves the sampling
    instants onto the ticks' phase (0.5 ms earlier). Every stamp, taken back to the steady
    clock by the two clocks' offset at the start, is then at or before the tick that
    published it, and still on a 1-ms grid from there: the state is never stamped after it
    was published."""
    from vsj_sim_ros import sim_node
    now = [0]
    monkeypatch.setattr(sim_node.time, 'monotonic_ns', lambda: now[0])
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='realtime', rate_hz=1000.0)
        executor.add_node(sim)                         # for the teardown: never spun
        offset = sim._t_origin_ns - sim._steady_origin_ns      # wall - steady [ns]
        origin = sim._steady_origin_ns
        ticks = [origin + k * MS_NS + MS_NS // 2 for k in range(1, 6)]
        ticks += [origin + 7 * MS_NS + 4 * MS_NS // 10, origin + 7 * MS_NS + MS_NS // 2]
        stamps = []
        for t in ticks:
            now[0] = t
            sim._on_tick()
            stamps.append(sim._js_msg.header.stamp.sec * 10 ** 9
                          + sim._js_msg.header.stamp.nanosec - offset)
        assert all(s <= t for s, t in zip(stamps, ticks))
        assert stamps[-1] == ticks[-1]                 # the stepped-too tick: on its phase
        assert stamps[-1] - stamps[-2] == MS_NS // 2   # state 8 on the grid 0.5 ms earlier
        # Reported: one move of the grid, by 0.5 ms (the last tick, 7.5 ms, came at the
        # instant 8 ms of the old origin, no earlier tick before the old one's).
        assert sim.stats['grid_moves'] == 1
        assert sim.stats['grid_moved_us'] == pytest.approx(500.0, abs=1e-9)


def test_realtime_reset_keeps_the_sampling_grid_phase(monkeypatch):
    """Ticks made by hand as above, each 0.2 ms after its grid instant, then a ~/reset 0.5 ms
    into a period. The next tick's state (step 1 of the new run) is stamped at the next
    instant of the same grid: the reset restarts the step count, not the grid."""
    from std_srvs.srv import Trigger

    from vsj_sim_ros import sim_node
    now = [0]
    monkeypatch.setattr(sim_node.time, 'monotonic_ns', lambda: now[0])
    with ros_executor() as (executor, context):
        sim = make_sim(context, mode='realtime', rate_hz=1000.0)
        executor.add_node(sim)                         # for the teardown: never spun
        origin = sim._steady_origin_ns
        for k in range(1, 4):
            now[0] = origin + k * MS_NS + MS_NS // 5
            sim._on_tick()
        assert sim._k == 3 and sim._steady_origin_ns == origin
        now[0] = origin + 3 * MS_NS + MS_NS // 2
        sim._on_reset(None, Trigger.Response())
        assert sim._k == 0 and sim._steady_origin_ns == origin + 3 * MS_NS
        offset = sim._t_origin_ns - sim._steady_origin_ns      # wall - steady [ns]
        now[0] = origin + 4 * MS_NS + MS_NS // 5       # the next tick, on the timer's phase
        sim._on_tick()
        assert sim._k == 1
        assert stamp_ns(sim._js_msg) - offset == origin + 4 * MS_NS


MS_NS = 1_000_000

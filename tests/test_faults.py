"""Fault injection, in-process: stale commands, simulator restart and time jumps, malformed
input on every topic, bad runtime parameters, disturbances and noise, message loss.

The table "fault -> expected behaviour -> test" is docs/faults.md. Cross-process faults (a
process dying, start-up parameters through the console scripts) are in
test_faults_process.py, the 10-minute soak in test_soak.py.

Every loop runs with the CompAct-VSA's 24 V supply. Where funnels must hold, the loop runs
the paper's gains at 10 kHz (config/ppc_paper.yaml, default neutral activation: every funnel
holds on the paper's scenario, docs/findings.md#sampling-rate). Their margins at 24 V are
small: a 1 Nm link pulse of 50 ms or 1e-5 rad of sensor noise breaks them (measured below).
The pulse and loss tests also run the tuned 1 kHz gains when config/ppc_1khz_exact.yaml
exists; for those the funnels must hold or every violation be reported. The real-time tests run at 1 kHz (the tuned gains,
else the paper's, which break v_theta there at ~0.48 s: those tests pin the fault handling,
not the funnels).
"""
import math
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from builtin_interfaces.msg import Duration

from claims import paper_10khz_ratio
from faultutil import (IDX, PAPER_10KHZ, FakePlant, Monitor, lockstep_configs, loop,
                       max_abs_ratio, open_loop_q, overrides, realtime_config)
from rosutil import ros_executor, spin_until
from vsj_bringup.faults import DisturbancePulse
from vsj_msgs_py import contract, qos
from vsj_msgs_py.views import joint_state_msg, trajectory_msg
from vsj_ppc_ros.equations import performance
from vsj_ppc_ros.law import PPCParams
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_sim_ros import model
from vsj_sim_ros.sim_node import VsjSimNode

RATE, VLIM, PPC_HOLD, HOLD_LABEL = PAPER_10KHZ      # verified: every funnel holds
RT_RATE, RT_VLIM, RT_PPC, RT_TUNED = realtime_config()
CONFIGS = lockstep_configs()
X0 = model.PAPER_INITIAL_STATE
K_THETA, K_K = model.TABLE_I.k_theta, model.TABLE_I.k_k


def _assert_all_finite(lp):
    t, x, eff = lp.monitor.state_arrays()
    rows = lp.monitor.signal_array()
    u = np.array([c[1:] for c in lp.monitor.commands], dtype=float)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(rows)) and np.all(np.isfinite(u))
    return t, x, rows, u


def _throttled(warnings, t_first, t_last, period_s=1.0):
    """A throttled warning appears at least once and at most once per period (+1 edge)."""
    return 1 <= len(warnings) <= int((t_last - t_first) / period_s) + 2


# --- 1. stale commands: the simulator's watchdog -----------------------------------------------
def test_stale_commands_watchdog_zero_volts_within_command_timeout_released_by_next_command():
    """Real time (the watchdog is real-time only; in lockstep the simulator waits).

    The relay stops forwarding the controller's commands for 0.5 s: command_timeout after
    the last one the simulator applies 0 V (warning, diagnostics, counted once), keeps
    stepping at 0 V, and the next valid command releases it. What the 0 V does to the loop
    (the link falls, the controller reports and recovers) is pinned deterministically in
    lockstep by test_zero_volts_for_0_2s_...; here the numbers are printed.
    """
    timeout = 0.05
    with loop(sim={'mode': 'realtime', 'rate_hz': RT_RATE, 'voltage_limit': RT_VLIM,
                   'command_timeout': timeout},
              ppc={**RT_PPC, 'on_violation': 'rearm'}, relay={'drop_probability': 0.0},
              reference_s=30.0) as lp:
        mon = lp.monitor
        assert lp.spin_until(lambda: lp.ppc.controller.active and len(mon.signals) > 1500,
                             30.0)
        trips0 = lp.sim.stats['watchdog_trips']    # 0, unless a scheduling stall > 50 ms
        lp.relay.block_commands = True
        t_block = time.monotonic()

        def zero_volts():
            return any(s[2][1] == 0.0 and s[2][2] == 0.0 and s[3] > t_block
                       for s in mon.states[-50:])
        assert lp.spin_until(zero_volts, 5.0)
        i_zero = next(i for i, s in enumerate(mon.states) if s[3] > t_block
                      and s[2][1] == 0.0 and s[2][2] == 0.0)
        # 0 V after command_timeout of silence (not before), within a few ticks of it: the
        # first 0 V state's period end on the simulator's monotonic clock (stamp - origin +
        # steady origin) minus its receipt time of the last valid command.
        sim = lp.sim
        t_zero_ns = (round(mon.states[i_zero][0] * 1e9) - sim._t_origin_ns
                     + sim._steady_origin_ns)
        delay = (t_zero_ns - sim._last_cmd_ns) * 1e-9
        assert timeout - 0.002 <= delay <= timeout + 0.05, delay
        assert lp.spin_until(lambda: mon.diag_of('simulator').get('watchdog_tripped') ==
                             'True', 3.0)
        q_block = mon.states[i_zero][1][0]
        k_block = lp.sim.step_index
        lp.spin_until(lambda: False, 0.5)               # commands still blocked
        q_low = min(s[1][0] for s in mon.states[i_zero:])
        # Kept stepping (real time) at 0 V on both motors, finite.
        assert lp.sim.step_index - k_block > 0.5 * 0.5 * RT_RATE
        assert all(s[2][1] == 0.0 and s[2][2] == 0.0 for s in mon.states[i_zero:])
        assert all(all(map(math.isfinite, s[1])) for s in mon.states[i_zero:])
        assert mon.warnings('vsj_sim', 'no valid voltage command')
        # Counted per silence, not per step (a scheduling stall > command_timeout on a loaded
        # machine is a real extra silence: seen once in CI under load).
        assert 1 <= lp.sim.stats['watchdog_trips'] - trips0 <= 3
        assert lp.relay.stats['blocked_commands'] > 0
        # Release: the next valid command ends the watchdog.
        lp.relay.block_commands = False
        t_release = time.monotonic()
        assert lp.spin_until(lambda: any(s[3] > t_release and s[2][1] != 0.0
                                         for s in mon.states[-50:]), 3.0)
        assert lp.spin_until(lambda: mon.diag_of('simulator').get('watchdog_tripped') ==
                             'False', 3.0)
        n_rows = len(mon.signals)
        lp.spin_until(lambda: False, 2.0)
        t, x, rows, u = _assert_all_finite(lp)
    assert np.max(np.abs(u)) <= RT_VLIM
    tail = rows[n_rows:][-500:]                          # the last 0.5 s
    print(f'\nwatchdog (real time, {RT_RATE:g} Hz, {"tuned" if RT_TUNED else "paper"} gains):'
          f' 0 V {delay * 1e3:.1f} ms after the last command; q {q_block:.3f} -> min '
          f'{q_low:.3f} rad during 0.5 s at 0 V; after release max |e_q| '
          f'{np.max(np.abs(tail[:, IDX["e_q"]])):.4f}, |e_thk| '
          f'{np.max(np.abs(tail[:, IDX["e_theta_k"]])):.4f} rad over the last 0.5 s; '
          f'violations {sum(lp.ppc.stats["violations"].values())}, rearms '
          f'{lp.ppc.controller.rearms}')


# --- 3. simulator restarted / time jumping back ---------------------------------------------------
@pytest.mark.parametrize('how', ['restart', 'reset'])
def test_simulator_time_going_back_gives_zero_volts_report_then_bumpless_rearm(how):
    """Lockstep: the simulator restarts (a new node: time 0 again) or is reset (~/reset).

    The controller answers the state whose stamp went back with 0 V (the new simulator's
    first step is taken with 0 V), reports it (counter, WARN diagnostics, warning), re-arms
    from the next valid state and the output errors stay inside the re-initialized funnels.
    """
    with loop(sim={'rate_hz': RATE, 'voltage_limit': VLIM}, ppc=PPC_HOLD,
              relay={'drop_probability': 0.0}, reference_s=5.0) as lp:
        lp.run_seconds(0.3)
        rows_before = len(lp.monitor.signals)
        assert lp.ppc.stats['activations'] == 1 and lp.ppc.stats['violations']['q'] == 0
        if how == 'restart':
            sim = lp.restart_sim()
        else:
            # Reset with no command in flight: hold the commands, wait for the loop to stop.
            lp.relay.block_commands = True
            k = lp.sim.step_index
            lp.spin_until(lambda: False, 0.2)
            assert lp.sim.step_index <= k + 1
            # Nothing in flight now (the blocked command was dropped by the relay).
            lp.relay.block_commands = False
            client = lp.monitor.create_client(Trigger, '/vsj_sim/reset')
            assert client.wait_for_service(timeout_sec=5.0)
            future = client.call_async(Trigger.Request())
            assert lp.spin_until(future.done, 5.0) and future.result().success
            sim = lp.sim
        assert sim.step_index == 0
        lp.run_seconds(1.0)
        t, x, rows, u = _assert_all_finite(lp)
        stats = lp.ppc.stats
        assert stats['stamp_backwards'] == 1
        assert stats['activations'] == 2                 # re-armed once
        # The new simulator's first step was taken with 0 V: state 1 carries zero torques.
        i_new = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        assert t[i_new] == 0.0
        assert tuple(x[i_new]) == X0
        first_eff = lp.monitor.states[i_new + 1][2]
        assert t[i_new + 1] == pytest.approx(1.0 / RATE) and first_eff[1:] == (0.0, 0.0)
        # Re-armed from a valid state of the new run, within a few steps of its start.
        assert 0.0 < lp.ppc.controller.t0 <= 20.0 / RATE
        assert lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get('stamp_backwards', 0))
                             == 1 and lp.monitor.diag_of('PPC')['_level'] >= 1, 5.0)
        assert lp.spin_until(lambda: lp.monitor.warnings('vsj_ppc', 'stamp went backwards'),
                             5.0)                     # /rosout may lag on a loaded machine
        assert any('re-arm' in m.msg for m in lp.monitor.logs if m.name == 'vsj_ppc')
    # Rows of the re-armed law: from the (second) row with t = 0 on.
    starts = np.flatnonzero(rows[:, IDX['t']] == 0.0)
    assert len(starts) == 2 and starts[0] == 0 and starts[1] >= rows_before - 10
    after = rows[starts[1]:]
    assert len(after) > 0.9 * RATE
    print(f'\n{how}: 0 V for the stamp going back, re-armed at t0 = '
          f'{lp.ppc.controller.t0 * 1e3:.2f} ms of the new run; after: max |e/rho| '
          f'{max_abs_ratio(after)}')
    assert max_abs_ratio(after)['q'] < 1.0 and max_abs_ratio(after)['theta_k'] < 1.0
    # Re-armed 1 step into the new run (one step at 0 V from x(0)): the paper's scenario
    # again, with its figures (the independent implementation, tests/claims.py: 0.65 and 0.06).
    assert max_abs_ratio(after)['q'] == paper_10khz_ratio('q')
    assert max_abs_ratio(after)['theta_k'] == paper_10khz_ratio('theta_k')
    assert rows[-1, IDX['violations_total']] == 0
    assert np.max(np.abs(u)) <= VLIM


def _ppc(context, **params):
    return VsjPpcNode(context=context, parameter_overrides=overrides(
        {'diagnostics_period': 0.1, **params}))


def _ppc_plant(executor, context, **params):
    ppc = _ppc(context, **params)
    plant = FakePlant(context)
    mon = Monitor(context, command_topic='/unused_commands')
    for node in (ppc, plant, mon):
        executor.add_node(node)
    assert spin_until(executor, lambda: plant.pub.get_subscription_count() > 0 and
                      plant.ref_pub.get_subscription_count() > 0 and
                      ppc._pub_cmd.get_subscription_count() > 0, 5.0)
    return ppc, plant, mon


def _reference_received(executor, ppc, plant):
    """Publish the constant reference (q_d = 1 rad, theta_kd = 2.1505 rad); the controller
    has it."""
    plant.ref_pub.publish(trajectory_msg([0.0], [1.0], [2.1505]))
    assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)


def _states_answered(executor, plant, stamps, answered=0):
    """Publish a state at each of `stamps` [s]; after each one the controller has sent
    `answered` + 1, + 2, ... commands in all (one command a state)."""
    for total, stamp in enumerate(stamps, start=answered + 1):
        plant.state(stamp)
        assert spin_until(executor, lambda: len(plant.commands) == total, 5.0)


def test_stale_state_gets_zero_volts_is_reported_and_the_law_rearms_from_the_next_valid_one():
    with ros_executor() as (executor, context):
        ppc, plant, mon = _ppc_plant(executor, context, state_timeout=0.05)
        now = ppc.get_clock().now().nanoseconds * 1e-9          # real-time stamps
        _reference_received(executor, ppc, plant)
        _states_answered(executor, plant, [now + k * 1e-3 for k in range(3)])
        assert plant.commands[-1] != (0.0, 0.0) and ppc.stats['activations'] == 1
        # A state that arrives 0.2 s after its stamp (a stalled sensor path): stale.
        assert not spin_until(executor, lambda: False, 0.2)
        plant.state(now + 3e-3)
        assert spin_until(executor, lambda: len(plant.commands) == 4, 5.0)
        assert plant.commands[-1] == (0.0, 0.0) and ppc.stats['stale_states'] == 1
        assert not ppc.controller.active
        # Fresh states again. The first one follows a 0.2 s gap in the stream (a forward
        # jump): 0 V once more; the law re-arms from the next one, bumpless (t0 = its stamp,
        # funnels re-initialized).
        fresh = ppc.get_clock().now().nanoseconds * 1e-9
        plant.state(fresh)
        assert spin_until(executor, lambda: len(plant.commands) == 5, 5.0)
        assert plant.commands[-1] == (0.0, 0.0) and ppc.stats['stamp_jumps'] == 1
        fresh += 1e-3
        plant.state(fresh)
        assert spin_until(executor, lambda: len(plant.commands) == 6, 5.0)
        assert plant.commands[-1] != (0.0, 0.0)
        assert ppc.controller.active and ppc.stats['activations'] == 2
        sup = ppc.supervisor
        assert sup.stamp_of(ppc.controller.t0) * 1e-9 == pytest.approx(fresh, abs=1e-6)
        assert spin_until(executor, lambda: mon.diag_of('PPC').get('stale_states') == '1', 5.0)
        assert mon.diag_of('PPC')['_level'] == 1                  # WARN
        assert mon.warnings('vsj_ppc', 'state_timeout')


def test_state_stream_interrupted_forward_jump_gives_zero_volts_then_rearms():
    """A real-time simulator restarted: its stamps jump forward (new origin)."""
    with ros_executor() as (executor, context):
        ppc, plant, mon = _ppc_plant(executor, context)
        _reference_received(executor, ppc, plant)
        # A slow but regular stream is not a jump (stamps 0.2 s apart, > state_timeout).
        _states_answered(executor, plant, [99.0 + 0.2 * k for k in range(4)])
        _states_answered(executor, plant, [100.0 + k * 1e-3 for k in range(5)], answered=4)
        assert ppc.stats['stamp_jumps'] == 0 and ppc.stats['activations'] == 1
        assert all(c != (0.0, 0.0) for c in plant.commands)
        plant.state(102.5)                                      # 2.5 s later: a new stream
        assert spin_until(executor, lambda: len(plant.commands) == 10, 5.0)
        assert plant.commands[-1] == (0.0, 0.0) and ppc.stats['stamp_jumps'] == 1
        assert not ppc.controller.active
        plant.state(102.501)
        assert spin_until(executor, lambda: len(plant.commands) == 11, 5.0)
        assert plant.commands[-1] != (0.0, 0.0) and ppc.stats['activations'] == 2
        assert ppc.controller.t0 == pytest.approx(102.501)
        assert mon.warnings('vsj_ppc', 'jumped forward')
        assert spin_until(executor, lambda: mon.diag_of('PPC').get('stamp_jumps') == '1', 5.0)


# --- 4. malformed input on every topic ----------------------------------------------------------
class _Publisher(Node):
    def __init__(self, context):
        super().__init__('fault_publisher', context=context)
        self.cmd = self.create_publisher(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                         qos.COMMAND_QOS)
        self.dist = self.create_publisher(Float64, contract.TOPIC_DISTURBANCE,
                                          qos.DISTURBANCE_QOS)


BAD_COMMANDS = [([], 'wrong_length'), ([1.0], 'wrong_length'), ([1.0, 2.0, 3.0], 'wrong_length'),
                ([math.nan, 0.0], 'non_finite'), ([0.0, math.inf], 'non_finite'),
                ([-math.inf, -math.inf], 'non_finite')]


def test_malformed_commands_and_disturbances_are_rejected_counted_warned_and_the_last_valid_held():
    """Real-time simulator: bad commands never reach the plant, the last valid one stays
    applied (command_timeout long, so the watchdog stays out of it), it keeps stepping."""
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, parameter_overrides=overrides(
            {'mode': 'realtime', 'rate_hz': 500.0, 'command_timeout': 10.0,
             'diagnostics_period': 0.1}))
        pub = _Publisher(context)
        mon = Monitor(context)
        for node in (sim, pub, mon):
            executor.add_node(node)
        assert spin_until(executor, lambda: pub.cmd.get_subscription_count() > 0 and
                          pub.dist.get_subscription_count() > 0 and mon.states, 5.0)
        pub.cmd.publish(Float64MultiArray(data=[6.0, 0.5]))
        pub.dist.publish(Float64(data=1.0))
        good_eff = (K_THETA * 6.0, K_K * 0.5)
        assert spin_until(executor, lambda: mon.states[-1][2][1:] == good_eff and
                          sim._tau_ext == 1.0, 5.0)
        i_good = len(mon.states)
        k_good = sim.step_index
        t_first = time.monotonic()
        n = 0
        for _ in range(3):                       # one at a time: the command QoS is depth 1
            for data, _reason in BAD_COMMANDS:
                pub.cmd.publish(Float64MultiArray(data=data))
                n += 1
                assert spin_until(executor, lambda: sum(sim.stats['rejected'].values()) == n,
                                  5.0)
        for i, value in enumerate((math.nan, math.inf, -math.inf)):
            pub.dist.publish(Float64(data=value))
            assert spin_until(executor, lambda: sim.stats['disturbances_rejected'] == i + 1,
                              5.0)
        t_last = time.monotonic()
        assert sim.stats['rejected'] == {'wrong_length': 9, 'non_finite': 9}
        assert sim.stats['commands_accepted'] == 1
        assert spin_until(executor, lambda: mon.diag_of('simulator').get(
            'disturbances_rejected') == '3' and len(mon.states) > i_good + 50, 5.0)
        d = mon.diag_of('simulator')
        assert (d['rejected_wrong_length'], d['rejected_non_finite'], d['commands_rejected']) \
            == ('9', '9', '18')
        assert d['_level'] == 1 and d['disturbance_torque_Nm'] == '1.0'
        # Kept running on the last valid input: stepping, with 6 V / 0.5 V and 1 Nm applied.
        assert sim.step_index > k_good + 0.3 * 500.0 * (t_last - t_first)
        assert all(s[2][1:] == good_eff for s in mon.states[i_good:])
        assert sim._tau_ext == 1.0 and sim.stats['watchdog_trips'] == 0
        assert all(math.isfinite(v) for v in sim.state)
        spin_until(executor, lambda: mon.warnings('vsj_sim', 'rejected voltage command') and
                   mon.warnings('vsj_sim', 'rejected non-finite disturbance'), 5.0)
        spin_until(executor, lambda: False, 0.2)         # let /rosout arrive
        assert _throttled(mon.warnings('vsj_sim', 'rejected voltage command'), t_first, t_last)
        assert _throttled(mon.warnings('vsj_sim', 'rejected non-finite disturbance'),
                          t_first, t_last)


def _js(names, pos, vel, stamp_s):
    msg = joint_state_msg(X0, (0.0, 0.0, 0.0), int(round(stamp_s * 1e9)))
    msg.name, msg.position, msg.velocity = list(names), list(pos), list(vel)
    msg.effort = []
    return msg


J = list(contract.JOINT_NAMES)
P, V = [1.0, 1.0248, 2.15], [0.0, 0.0, 0.0]
BAD_STATES = [
    (lambda s: _js(J[:2], P[:2], V[:2], s), 'missing_joint'),                 # a joint missing
    (lambda s: _js(['vsj_link', 'motor', 'vsj_stiffness_motor'], P, V, s), 'missing_joint'),
    (lambda s: _js(J + ['vsj_link'], P + [1.0], V + [0.0], s), 'missing_joint'),  # duplicate
    (lambda s: _js([], [], [], s), 'missing_joint'),                           # empty
    (lambda s: _js(J, P[:2], V, s), 'length_mismatch'),                        # short position
    (lambda s: _js(J, P, V + [0.0], s), 'length_mismatch'),                    # long velocity
    (lambda s: _js(J, [math.nan, 1.0248, 2.15], V, s), 'non_finite'),
    (lambda s: _js(J, P, [0.0, math.inf, 0.0], s), 'non_finite'),
    (lambda s: _js(J, [1.0, 1.0248, -math.inf], V, s), 'non_finite'),
]


def test_malformed_states_are_rejected_counted_warned_and_the_controller_keeps_its_last_valid_state():
    with ros_executor() as (executor, context):
        ppc, plant, mon = _ppc_plant(executor, context)
        _reference_received(executor, ppc, plant)
        _states_answered(executor, plant, [1.0 + k * 1e-3 for k in range(2)])
        last_x, t0 = ppc.supervisor.x, ppc.controller.t0
        t_first = time.monotonic()
        n = 0
        for rep in range(3):
            for make, _reason in BAD_STATES:
                plant.raw_state(make(1.002 + n * 1e-6))
                n += 1
                assert spin_until(executor, lambda: sum(ppc.stats['rejected_states'].values())
                                  == n, 5.0)
        t_last = time.monotonic()
        expected = {}
        for _make, reason in BAD_STATES:
            expected[reason] = expected.get(reason, 0) + 3
        assert ppc.stats['rejected_states'] == expected
        assert len(plant.commands) == 2 and ppc.supervisor.x == last_x     # nothing answered, state kept
        # Keeps running: the next valid state is controlled by the same activation.
        plant.state(1.002)
        assert spin_until(executor, lambda: len(plant.commands) == 3, 5.0)
        assert plant.commands[-1] != (0.0, 0.0) and all(map(math.isfinite, plant.commands[-1]))
        assert ppc.controller.active and ppc.controller.t0 == t0
        assert ppc.stats['activations'] == 1 and ppc.stats['states'] == 3
        assert spin_until(executor, lambda: all(mon.diag_of('PPC').get(
            f'rejected_state_{r}') == str(c) for r, c in expected.items()), 5.0)
        assert mon.diag_of('PPC')['_level'] == 1
        spin_until(executor, lambda: mon.warnings('vsj_ppc', 'rejected state'), 5.0)
        spin_until(executor, lambda: False, 0.2)
        assert _throttled(mon.warnings('vsj_ppc', 'rejected state'), t_first, t_last)


def _traj(names, points):
    """JointTrajectory from [(t, positions, velocities)]."""
    msg = JointTrajectory(joint_names=list(names))
    for t, pos, vel in points:
        sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(positions=list(pos), velocities=list(vel),
                                               time_from_start=Duration(sec=sec, nanosec=nsec)))
    return msg


LK, SM, ST = contract.JOINT_LINK, contract.JOINT_STIFFNESS_MOTOR, contract.JOINT_STIFFNESS
BAD_REFERENCES = [
    (_traj([LK, 'elbow'], [(0.0, [1.0, 2.2], [])]), 'unknown_joint'),
    (_traj([LK, LK], [(0.0, [1.0, 1.0], [])]), 'unknown_joint'),
    (_traj([LK], [(0.0, [1.0], [])]), 'missing_joint'),
    (_traj([LK, SM, ST], [(0.0, [1.0, 2.2, 200.0], [])]), 'missing_joint'),
    (_traj([LK, SM], []), 'empty'),
    (_traj([LK, SM], [(0.0, [1.0], [])]), 'length_mismatch'),
    (_traj([LK, SM], [(0.0, [1.0, 2.2], [0.0, 0.0, 0.0])]), 'length_mismatch'),
    (_traj([LK, SM], [(0.0, [math.nan, 2.2], [])]), 'non_finite'),
    (_traj([LK, SM], [(0.0, [1.0, 2.2], [0.0, math.inf])]), 'non_finite'),
    (_traj([LK, SM], [(0.0, [1.0, 2.2], []), (1.0, [1.1, 2.2], []), (1.0, [1.2, 2.2], [])]),
     'non_increasing_time'),
    (_traj([LK, SM], [(0.0, [1.0, 2.2], []), (2.0, [1.1, 2.2], []), (1.0, [1.2, 2.2], [])]),
     'non_increasing_time'),
    (_traj([LK, SM], [(0.0, [1.0, 2.45], [])]), 'out_of_range'),     # beyond the hard stop
    (_traj([LK, SM], [(0.0, [1.0, 0.2], [])]), 'out_of_range'),      # below it
    (_traj([LK, ST], [(0.0, [1.0, 5000.0], [])]), 'out_of_range'),   # > sigma(2.4) Nm/rad
    (_traj([LK, ST], [(0.0, [1.0, 0.01], [])]), 'out_of_range'),     # < sigma(0.3)
    (_traj([LK, ST], [(0.0, [1.0, -10.0], [])]), 'out_of_range'),    # negative stiffness
]


def test_malformed_references_are_rejected_counted_warned_and_the_last_valid_one_followed():
    with ros_executor() as (executor, context):
        ppc, plant, mon = _ppc_plant(executor, context)
        plant.ref_pub.publish(trajectory_msg([0.0], [1.0], [2.1505]))
        plant.state(1.0)
        assert spin_until(executor, lambda: len(plant.commands) == 1, 5.0)
        good = ppc.supervisor.trajectory
        t_first = time.monotonic()
        n = 0
        for _ in range(2):
            for msg, _reason in BAD_REFERENCES:
                plant.ref_pub.publish(msg)
                n += 1
                assert spin_until(executor, lambda: sum(
                    ppc.stats['rejected_references'].values()) == n, 5.0), msg
        t_last = time.monotonic()
        expected = {}
        for _msg, reason in BAD_REFERENCES:
            expected[reason] = expected.get(reason, 0) + 2
        assert ppc.stats['rejected_references'] == expected
        assert ppc.supervisor.trajectory is good and ppc.stats['references'] == 1
        plant.state(1.001)
        assert spin_until(executor, lambda: len(plant.commands) == 2, 5.0)
        sig = ppc.controller.signals
        assert (sig[IDX['q_d']], sig[IDX['theta_k_d']]) == (1.0, 2.1505)  # the valid one
        assert ppc.controller.active and ppc.stats['activations'] == 1
        assert spin_until(executor, lambda: all(mon.diag_of('PPC').get(
            f'rejected_reference_{r}') == str(c) for r, c in expected.items()), 5.0)
        # /rosout may lag on a loaded machine: wait for the first warning to arrive.
        spin_until(executor, lambda: mon.warnings('vsj_ppc', 'rejected reference'), 5.0)
        spin_until(executor, lambda: False, 0.2)
        assert _throttled(mon.warnings('vsj_ppc', 'rejected reference'), t_first, t_last)


# --- 5. bad parameters at runtime ----------------------------------------------------------------
PPC_BAD_RUNTIME = [('q.kappa', -1.0), ('v_theta.a', 0.0), ('q.l', -4.0), ('q.rho_inf', 0.2),
                   ('theta_k.rho_inf', 0.1), ('v_q.M', 1.5), ('theta.M', -0.5),
                   ('reference_theta_k_limits', [0.3, 2.6]), ('funnel_init', 'loose'),
                   ('on_violation', 'explode'), ('voltage_limit', -24.0),
                   ('state_timeout', 0.0), ('reference_envelope.dq_max', 0.0),
                   ('reference_envelope.q_range', [1.5, 0.4]),
                   ('reference_envelope.theta_k_range', [2.0, 2.5]),
                   ('reference_envelope.dtheta_k_max', 0.4),     # < reference_blend_rate
                   ('reference_blend_rate', [0.6, 0.5]),         # > reference_envelope.dq_max
                   ('reference_envelope_policy', 'ignore')]
SIM_BAD_RUNTIME = [('plant.M', -1.0), ('plant.theta_k_max', 2.6), ('plant.K_E', 0.0),
                   ('voltage_limit', 0.0), ('substeps', 0), ('command_timeout', -1.0),
                   ('initial_state', [1.0, 0.0, 1.0, 0.0, 2.45, 0.0]),
                   ('sensor_noise_std', [-0.1, 0.0, 0.0, 0.0, 0.0, 0.0])]


def names_allowed_range(text):
    """The refusal states what is allowed (our messages: 'allowed ...' / 'need ...';
    rclpy's descriptor check: '... range')."""
    return any(w in text for w in ('allowed', 'need', 'must lie in', 'range'))


def _value_text(value):
    return str(value) if not isinstance(value, float) else f'{value:g}'


def test_bad_runtime_parameters_are_refused_and_the_last_valid_configuration_is_kept():
    with ros_executor() as (executor, context):
        ppc, plant, _mon = _ppc_plant(executor, context)
        sim = VsjSimNode(context=context, parameter_overrides=overrides({'mode': 'lockstep'}))
        executor.add_node(sim)
        for node, bad in ((ppc, PPC_BAD_RUNTIME), (sim, SIM_BAD_RUNTIME)):
            before = dict(node._params.values)
            for name, value in bad:
                res = node.set_parameters([Parameter(name, value=value)])[0]
                assert not res.successful, (name, value)
                # The message names the parameter, the value and the allowed range.
                assert name in res.reason, res.reason
                assert (_value_text(value) in res.reason or str(value) in res.reason), \
                    res.reason
                assert names_allowed_range(res.reason), res.reason
                assert node.get_parameter(name).value == pytest.approx(before[name]) \
                    if not isinstance(before[name], str) else \
                    node.get_parameter(name).value == before[name]
            # Atomic: a valid value together with a bad one is refused as a whole.
            good_name = bad[0][0]
            res = node.set_parameters_atomically([
                Parameter(good_name, value=before[good_name] * 1.1),
                Parameter(bad[1][0], value=bad[1][1])])
            assert not res.successful
            assert node._params.values == before
        # Read-only structure cannot change at runtime.
        for name, value in (('mode', 'realtime'), ('rate_hz', 5000.0), ('noise_seed', 3)):
            assert not sim.set_parameters([Parameter(name, value=value)])[0].successful
        assert ppc.controller.params.loops['q'].kappa == 19.85
        assert sim._plant.M == model.TABLE_I.M and sim._plant.theta_k_max == 2.4
        # Both keep working on the kept configuration.
        plant.ref_pub.publish(trajectory_msg([0.0], [1.0], [2.1505]))
        plant.state(1.0)
        assert spin_until(executor, lambda: plant.commands, 5.0)
        assert ppc.controller.active and all(map(math.isfinite, plant.commands[-1]))


# --- 1 (lockstep part). What the watchdog applies, and the recovery -----------------------------
ZERO_V_FROM = 0.55      # [s] first state stamp answered with 0 V
ZERO_V_FOR = 0.2        # [s]


def test_zero_volts_for_0_2s_the_joint_falls_and_rearm_brings_the_outputs_back_into_the_spec():
    """The watchdog's effect at a chosen step, deterministically (lockstep, the paper's gains
    at 10 kHz with the 24 V supply): the relay replaces every command by 0 V for 0.2 s of
    simulated time from 0.55 s, the link falls 0.114 rad (as solve_ivp of the open-loop plant
    from the same state says), the controller (on_violation=rearm) reports the violations and
    re-arms, the last violation is at ~0.98 s and from ~1.62 s on the output errors stay in
    the Table II spec (|e| <= rho_inf = 0.01 rad), |e_q| <= 0.0062 rad over the last 0.3 s.

    Recovery depends on where the window falls (measured offline, law + model at 10 kHz,
    24 V): of windows starting at 0.50, 0.52, 0.55, 0.60, 0.65, 0.70 s, all but 0.60 and 0.70
    come back into the spec by 2.2 s; at those two the re-armed law keeps violating with the
    link motor at the 24 V limit."""
    rate, vlim, ppc, _ = PAPER_10KHZ
    t_off, width = ZERO_V_FROM, ZERO_V_FOR
    with loop(sim={'rate_hz': rate, 'voltage_limit': vlim},
              ppc={**ppc, 'on_violation': 'rearm'}, relay={'drop_probability': 0.0},
              reference_s=3.0) as lp:
        # 0 V for the states stamped in [0.55, 0.75) s: an exact window whatever the speed of
        # the machine.
        lp.relay.override_between = (t_off, t_off + width, (0.0, 0.0))
        lp.run_seconds(2.2)
        stamps = np.array([s[0] for s in lp.monitor.states])
        i0, i1 = np.searchsorted(stamps, t_off), np.searchsorted(stamps, t_off + width)
        t, x, rows, u = _assert_all_finite(lp)
        stats = lp.ppc.stats
        assert lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get('violations_total', 0))
                             > 0, 5.0)
    eff = np.array([s[2] for s in lp.monitor.states])
    assert stamps[i0] == pytest.approx(t_off, abs=1e-9) and i1 - i0 == round(width * rate)
    assert np.all(eff[i0 + 1:i1 + 1, 1:] == 0.0)            # 0 V applied over the window
    assert np.all(eff[i1 + 1:i1 + 3, 1] != 0.0)              # and the commands back after it
    # The fall is the open-loop plant's: solve_ivp from the state at the window's start.
    q_ref = open_loop_q(x[i0], width, stamps=stamps[i0:i1 + 1] - stamps[i0])
    np.testing.assert_allclose(x[i0:i1 + 1, 0], q_ref, rtol=0, atol=1e-9)
    fall = x[i0, 0] - x[i0:i1 + 1, 0].min()
    # By hand: at 0 V the motor slides at g_l sin q / B_theta ~ 5.2 / 7.78 = 0.67 rad/s
    # (time constant (M + J_theta)/B_theta = 28 ms), ~0.11 rad in 0.2 s, plus the softer
    # spring as theta_k slides down.
    assert fall == pytest.approx(0.1145, abs=0.001)
    violated = rows[:, IDX['violations_total']] > np.concatenate(
        [[0.0], rows[:-1, IDX['violations_total']]])
    k_rows = np.arange(len(rows))     # row k answered the state of step k (activated at stamp 0)
    last_violation = k_rows[violated][-1] / rate
    e_q, e_tk = rows[:, IDX['e_q']], rows[:, IDX['e_theta_k']]
    out = np.flatnonzero((np.abs(e_q) > 0.01) | (np.abs(e_tk) > 0.01))
    back_in_spec = (out[-1] + 1) / rate
    tail = rows[-int(0.3 * rate):]
    print(f'\n0 V for 0.2 s from {t_off} s (lockstep 10 kHz, 24 V): fall {fall:.4f} rad, '
          f'violations {sum(stats["violations"].values())}, rearms '
          f'{lp.ppc.controller.rearms}, last violation at {last_violation:.4f} s, in spec from '
          f'{back_in_spec:.4f} s; last 0.3 s max |e_q| {np.max(np.abs(tail[:, IDX["e_q"]])):.5f}, '
          f'|e_thk| {np.max(np.abs(tail[:, IDX["e_theta_k"]])):.5f} rad')
    assert len(rows) >= round(2.2 * rate)
    assert not violated[:i0].any()                 # nothing before the window
    first = int(np.argmax(violated))               # v_theta, 6.6 ms into the 0 V window
    assert rows[first, IDX['violated_v_theta']] == 1.0
    assert first / rate == pytest.approx(0.5566, abs=0.0005)
    # Measured here and offline (law + model, analytic reference): 381 violating steps,
    # 296 re-arms; chaotic once re-arming, so pinned to 5 %.
    assert sum(stats['violations'].values()) == pytest.approx(381, rel=0.05)
    assert lp.ppc.controller.rearms == pytest.approx(296, rel=0.05)
    assert last_violation == pytest.approx(0.9775, abs=0.01)
    assert back_in_spec == pytest.approx(1.62, abs=0.02)
    assert np.max(np.abs(tail[:, IDX['e_q']])) == pytest.approx(0.0062, abs=0.0005)
    assert np.max(np.abs(tail[:, IDX['e_theta_k']])) <= 0.0001
    assert max_abs_ratio(tail)['q'] < 1.0 and max_abs_ratio(tail)['theta_k'] < 1.0
    assert np.max(np.abs(u)) <= vlim
    assert np.max(np.abs(tail[:, IDX['u_m']])) < 4.0       # holding ~3.5 V, off the limit


# --- 6. disturbances and noise ------------------------------------------------------------------
def _pulse_run(cfg, torque, on_violation='continue', seconds=0.8, start=0.5, width=0.05):
    rate, vlim, ppc, _ = cfg
    with loop(sim={'rate_hz': rate, 'voltage_limit': vlim},
              ppc={**ppc, 'on_violation': on_violation}, reference_s=2.0) as lp:
        pulse = lp.add(DisturbancePulse(torque, start, width, context=lp.context))
        lp.run_seconds(seconds)
        assert pulse.done and pulse.on_stamp_s == pytest.approx(start, abs=2.0 / rate)
        assert pulse.off_stamp_s - pulse.on_stamp_s == pytest.approx(width, abs=2.0 / rate)
        t, x, rows, u = _assert_all_finite(lp)
        if sum(lp.ppc.stats['violations'].values()):
            assert lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get(
                'violations_total', 0)) > 0 and lp.monitor.diag_of('PPC')['_level'] >= 1, 5.0)
            assert lp.spin_until(lambda: lp.monitor.warnings(
                'vsj_ppc', f'on_violation={on_violation}'), 5.0)   # /rosout may lag
        return lp, pulse, t, x, rows, u


# (config, link torque [Nm] for 50 ms from 0.5 s, holds?, max |e/rho| of v_theta during the
# pulse, first violation [s]). Measured here and offline (law + model, 24 V, the torque on
# the steps after the 0.5 s stamp as the simulator applies it): the paper's gains at 10 kHz
# hold 0.9 Nm and break v_theta at 1 Nm (first at 0.5675 s); the tuned 1 kHz gains
# (config/ppc_1khz_exact.yaml, neutral activation) hold 0.6 Nm and break v_theta at 0.8 Nm, 82 ms
# after the pulse ends (first at 0.632 s). The cascade's gain saturates the
# 24 V link motor long before the torque it can deliver (k_theta 24 V = 33.9 Nm against
# 5.2 Nm of gravity) is needed.
PULSES = [('paper_10khz', 0.9, True, 0.124, None), ('paper_10khz', 1.0, False, None, 0.5675),
          ('tuned_1khz', 0.6, True, 0.0150, None), ('tuned_1khz', 0.8, False, None, 0.632)]


@pytest.mark.parametrize('config, torque, holds, r_vtheta, t_first', PULSES)
def test_torque_pulse_50ms_the_funnels_hold_up_to_a_threshold_then_v_theta_breaks(
        config, torque, holds, r_vtheta, t_first):
    if config not in CONFIGS:
        pytest.skip(f'{config}: no such configuration here')
    rate = CONFIGS[config][0]
    lp, pulse, t, x, rows, u = _pulse_run(CONFIGS[config], torque)
    ts = rows[:, IDX['t']]
    before = (ts > 0.4) & (ts < pulse.on_stamp_s)
    during = (ts >= pulse.on_stamp_s) & (ts < pulse.off_stamp_s + 0.05)
    r_before = np.max(np.abs(rows[before, IDX['ratio_v_theta']]))
    r_during = np.max(np.abs(rows[during, IDX['ratio_v_theta']]))
    total = rows[-1, IDX['violations_total']]
    print(f'\n{torque:g} Nm pulse ({config}): |e/rho| v_theta {r_before:.3f} before -> '
          f'{r_during:.3f} during; outputs {max_abs_ratio(rows[during])}; violations {total:.0f}')
    assert r_during > 2.0 * r_before + 0.01, (r_before, r_during)   # the pulse acted
    if holds:
        assert total == 0                                           # every funnel held
        assert all(max_abs_ratio(rows, contract.PPC_LOOPS)[lp_] < 1.0
                   for lp_ in contract.PPC_LOOPS)
        assert r_during == pytest.approx(r_vtheta, rel=0.05)
    else:                       # v_theta first, during the pulse; _pulse_run checked the report
        first = int(np.argmax(rows[:, IDX['violations_total']] > 0))
        assert rows[first, IDX['violated_v_theta']] == 1.0
        assert first / rate == pytest.approx(t_first, abs=1.5 / rate)
        assert pulse.on_stamp_s <= first / rate < pulse.off_stamp_s + 0.1
    assert np.max(np.abs(u)) <= CONFIGS[config][1]


# (on_violation, torque [Nm], seconds): 20 Nm for 50 ms breaks v_theta 0.3 ms into the
# pulse; continue then loses the outputs, zero_output latches 0 V, rearm brings them back
# into the spec (64 re-arms here, 72 offline; |e_q| 0.0052-0.0074 rad over the last 0.2 s
# of 2 s, within Table II's 0.0100 rad). 100 Nm is too much for the re-armed law with 24 V: it keeps re-arming and the link
# is lost (|e_q| 12.5 rad at 1.5 s, here and offline), finite throughout.
PULSE_ACTIONS = [('continue', 20.0, 0.8), ('zero_output', 20.0, 0.8), ('rearm', 20.0, 2.0),
                 ('rearm', 100.0, 1.5)]


@pytest.mark.parametrize('on_violation, torque, seconds', PULSE_ACTIONS)
def test_torque_pulse_50ms_violation_is_reported_with_the_on_violation_action(
        on_violation, torque, seconds):
    """The paper's gains at 10 kHz with 24 V: a 20 Nm (100 Nm) pulse for 50 ms at 0.5 s."""
    rate = PAPER_10KHZ[0]
    lp, pulse, t, x, rows, u = _pulse_run(PAPER_10KHZ, torque, on_violation, seconds)
    first = int(np.argmax(rows[:, IDX['violations_total']] > 0))
    assert rows[first, IDX['violations_total']] > 0
    # One row per step from activation at stamp 0 (a re-armed row restarts its own t).
    assert first / rate >= pulse.on_stamp_s - 1e-9                  # not before the pulse
    assert rows[first, IDX['violated_v_theta']] == 1.0
    assert first / rate - pulse.on_stamp_s <= 0.0005                # within 5 steps
    after = rows[first:]
    tail = rows[-2000:]                                             # the last 0.2 s
    e_tail = (np.max(np.abs(tail[:, IDX['e_q']])), np.max(np.abs(tail[:, IDX['e_theta_k']])))
    print(f'\n{torque:g} Nm pulse, {on_violation}: first violation at {first / rate:.4f} s, '
          f'{lp.ppc.stats["violations"]}, rearms {lp.ppc.controller.rearms}; last 0.2 s max '
          f'|e_q| {e_tail[0]:.4f} |e_thk| {e_tail[1]:.4f} rad')
    if on_violation == 'zero_output':                               # latched 0 V
        assert np.all(after[:, IDX['u_m']] == 0.0) and np.all(after[:, IDX['u_k']] == 0.0)
        assert lp.ppc.controller.latched and lp.ppc.controller.rearms == 0
        assert e_tail[0] > 0.1                                      # the link fell
    elif on_violation == 'rearm' and torque <= 20.0:                # re-armed, back in spec
        assert 50 <= lp.ppc.controller.rearms <= 90                 # 64 here, 72 offline
        assert not lp.ppc.controller.latched
        assert max_abs_ratio(tail)['q'] < 1.0 and max_abs_ratio(tail)['theta_k'] < 1.0
        # Back within the specified output funnels (Table II, eq 2 from the activation; at
        # the run's end: q 0.0100 rad, theta_k 0.0100 rad). The |e_q| the re-armed funnels
        # leave depends on when the last of the ~64 re-arms came: 0.0052-0.0074 rad in eight
        # runs, here and in CI.
        spec = PPCParams.paper().loops
        assert e_tail[0] <= performance(seconds, spec['q'].rho_0, spec['q'].rho_inf,
                                        spec['q'].l)
        assert e_tail[1] <= performance(seconds, spec['theta_k'].rho_0,
                                        spec['theta_k'].rho_inf, spec['theta_k'].l)
    elif on_violation == 'rearm':                                   # too much for 24 V
        assert lp.ppc.controller.rearms > 1000 and not lp.ppc.controller.latched
        assert e_tail[0] > 1.0
    else:                                                           # keeps controlling
        assert lp.ppc.controller.rearms == 0 and not lp.ppc.controller.latched
        assert np.count_nonzero(after[:, IDX['u_m']]) > 0.9 * len(after)
        assert e_tail[0] > 0.05                                     # clamped law: lost
    assert np.all(np.isfinite(rows)) and np.max(np.abs(u)) <= PAPER_10KHZ[1]


@pytest.mark.parametrize('std, holds', [(1e-6, True), (1e-5, False)])
def test_seeded_sensor_noise_funnels_hold_or_the_violation_is_reported(std, holds):
    """Noise std on positions [rad] and 10x on velocities [rad/s], seed 7, the paper's
    gains at 10 kHz with 24 V. The cascade multiplies measurement noise into u_m: offline
    (law alone, no limit) ~7.7e6 V per rad of q noise and ~2.9e5 V/rad of theta noise at
    0.2-0.5 s, the product of the loop gains (v_q ~ 1e2 1/s per rad, theta_r ~ 0.2 rad per
    rad/s, v_theta ~ 1.1e3 1/s, u_m ~ 2e2 V s/rad). So 1e-6 rad keeps every funnel while the
    24 V limit clips the demand on ~12 % of the steps; 1e-5 rad clips it most of the time and
    every funnel breaks, output funnels included (on_violation=continue): reported."""
    rate, vlim, ppc, _ = PAPER_10KHZ
    noise = [std, 10 * std] * 3
    with loop(sim={'rate_hz': rate, 'voltage_limit': vlim, 'sensor_noise_std': noise,
                   'noise_seed': 7}, ppc=ppc, reference_s=2.0) as lp:
        lp.run_seconds(1.0)
        t, x, rows, u = _assert_all_finite(lp)
        total = sum(lp.ppc.stats['violations'].values())
        if not holds:
            assert lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get(
                'violations_total', 0)) > 0, 5.0)
            assert lp.spin_until(lambda: lp.monitor.warnings('vsj_ppc', 'funnel violation'),
                                 5.0)                 # /rosout may lag on a loaded machine
    clipped = np.mean(np.abs(rows[:, IDX['u_m_demand']]) > vlim)
    first = int(np.argmax(rows[:, IDX['violations_total']] > 0)) if total else None
    print(f'\nnoise {std:g} rad: violations {lp.ppc.stats["violations"]}; first at '
          f'{None if first is None else first / rate} s; outputs {max_abs_ratio(rows)}; '
          f'u_m demand clipped on {clipped:.1%} of the steps')
    if holds:
        assert total == 0
        assert max_abs_ratio(rows)['q'] < 1.0 and max_abs_ratio(rows)['theta_k'] < 1.0
        assert clipped == pytest.approx(0.12, abs=0.03)
    else:
        assert all(lp.ppc.stats['violations'][lp_] > 0 for lp_ in contract.PPC_LOOPS)
        assert max_abs_ratio(rows)['q'] > 1.0
        assert clipped > 0.5
    # The published state is noisy (the measurement), the controller saw exactly that.
    assert np.std(np.diff(x[:, 4])) > 0.5 * std


# --- 7. message loss -----------------------------------------------------------------------------
@pytest.mark.parametrize('config', sorted(CONFIGS))
def test_message_loss_10pct_lockstep_hold_the_funnels_hold(config):
    """10 % of states and of commands dropped (seeded), with the real-time meaning of a loss
    emulated in lockstep (the simulator steps with the held command; see faults.py)."""
    rate, vlim, ppc, label = CONFIGS[config]
    seconds = 2.0 if rate > 5000 else 5.0
    with loop(sim={'rate_hz': rate, 'voltage_limit': vlim}, ppc=ppc,
              relay={'drop_probability': 0.1, 'seed': 11, 'mode': 'hold'},
              reference_s=seconds + 1.0) as lp:
        lp.run_seconds(seconds)
        t, x, rows, u = _assert_all_finite(lp)
        st = lp.relay.stats
        steps = lp.sim.step_index
        reported = False
        if rows[-1, IDX['violations_total']] > 0:        # must then be on /diagnostics
            reported = lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get(
                'violations_total', 0)) > 0, 5.0)
            assert reported
    print(f'\nloss 10 % hold ({label}): states dropped {st["states_dropped"]}/{st["states_in"]},'
          f' commands {st["commands_dropped"]}/{st["commands_in"]}; violations '
          f'{rows[-1, IDX["violations_total"]]:.0f}; max |e/rho| {max_abs_ratio(rows)}')
    assert 0.08 < st['states_dropped'] / st['states_in'] < 0.12, st
    assert 0.08 < st['commands_dropped'] / st['commands_in'] < 0.12, st
    assert st['held_commands_sent'] >= st['states_dropped'] + st['commands_dropped'] - 2
    assert lp.sim.stats['commands_accepted'] >= steps                 # never stalled
    if config == 'paper_10khz' or not reported:
        assert rows[-1, IDX['violations_total']] == 0, label
        assert max_abs_ratio(rows)['q'] < 1.0 and max_abs_ratio(rows)['theta_k'] < 1.0
    if config == 'paper_10khz':     # the loss barely shows in the outputs (tests/claims.py: 0.65, 0.06)
        assert max_abs_ratio(rows)['q'] == paper_10khz_ratio('q')
        assert max_abs_ratio(rows)['theta_k'] == paper_10khz_ratio('theta_k')
    assert np.max(np.abs(u)) <= vlim


def test_message_loss_10pct_realtime_drop_funnels_hold_or_the_violation_is_reported():
    """Real time 1 kHz, 10 % of states and commands simply dropped (seeded): the simulator
    holds the last command, the controller skips the lost states; never NaN, the loss never
    trips the watchdog (command_timeout 0.25 s: 10 % loss would need 250 losses in a row, or
    50 after a 0.2-s gap, p = 1e-50), and the funnels hold or every violation is on
    /diagnostics. A trip is accepted only behind a host stall: the relay saw no command from
    the controller for > 0.2 s (everything here is one process; a stall of 0.41 s has
    tripped it in CI)."""
    with loop(sim={'mode': 'realtime', 'rate_hz': RT_RATE, 'voltage_limit': RT_VLIM,
                   'command_timeout': 0.25},
              ppc=RT_PPC, relay={'drop_probability': 0.1, 'seed': 5},
              reference_s=30.0) as lp:
        mon = lp.monitor
        assert lp.spin_until(lambda: lp.ppc.controller.active and len(mon.signals) > 3000,
                             60.0)
        lp.spin_until(lambda: False, 0.3)
        t, x, rows, u = _assert_all_finite(lp)
        st = dict(lp.relay.stats)
        total = sum(lp.ppc.stats['violations'].values())
        if total:
            assert lp.spin_until(lambda: int(mon.diag_of('PPC').get('violations_total', 0))
                                 > 0 and mon.diag_of('PPC')['_level'] >= 1, 5.0)
        trips = lp.sim.stats['watchdog_trips']
        stalls = [g for g in lp.relay.long_command_gaps_s if g > 0.2]
    print(f'\nloss 10 % real time ({"tuned" if RT_TUNED else "paper"} gains): states dropped '
          f'{st["states_dropped"]}/{st["states_in"]}, commands {st["commands_dropped"]}/'
          f'{st["commands_in"]}; violations {total}; max |e/rho| {max_abs_ratio(rows)}; '
          f'watchdog trips {trips}; command gaps > 0.2 s before the relay {stalls}')
    assert 0.07 < st['states_dropped'] / st['states_in'] < 0.13, st
    assert 0.07 < st['commands_dropped'] / st['commands_in'] < 0.13, st
    assert trips <= len(stalls), (trips, lp.relay.long_command_gaps_s)
    assert np.max(np.abs(u)) <= RT_VLIM

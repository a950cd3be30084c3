"""The `vsj-ppc` node in-process: the paper scenario closed loop, activation, inputs, params."""
import contextlib
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from claims import (PAPER_1KHZ_BREAK_S, PAPER_10KHZ_RATIO_Q, PAPER_10KHZ_RATIO_THETA_K,
                    RHO_INF_OUTPUTS, within)
from envelope_cases import EXPECTED, only_one_bound_violated
from rosutil import ros_executor, spin_future, spin_until
from vsj_bringup.harness import closed_loop, paper_trajectory_msg
from vsj_bringup.procs import stop
from vsj_msgs_py import contract, qos
from vsj_msgs_py.views import command_from_msg, joint_state_msg, stamp_ns, trajectory_msg
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_ppc_ros.profiles import paper_reference

X0 = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)
SUPPLY = 24.0           # [V] the CompAct-VSA's supply (Section IV), the nodes' default


def table2_rho(t, rho_0=0.1, rho_inf=0.01, l=4.0):
    return (rho_0 - rho_inf) * np.exp(-l * t) + rho_inf


def test_paper_scenario_10khz_24v_holds_every_funnel_from_a_neutral_start():
    """Section IV at 10 kHz for 10 s, the paper's gains, the 24 V supply, default activation
    (funnel_init neutral). Against the paper and docs/findings.md."""
    with closed_loop(sim={'rate_hz': 10000.0}, ppc={}) as loop:
        assert loop.sim._plant.voltage_limit == SUPPLY
        assert loop.ppc.controller.params.voltage_limit == SUPPLY
        run = loop.run(seconds=10.0, timeout_s=600.0)
    s = run.signals
    assert len(run.t) == 100001 and len(run.u) == 100000 == len(s['t'])
    t = s['t']
    q_d, tk_d = paper_reference(run.t[:-1])
    e_q = run.x[:-1, 0] - q_d                          # independent of the law's signals
    e_tk = run.x[:-1, 4] - tk_d
    np.testing.assert_allclose(s['e_q'], e_q, atol=1e-9)   # reference interpolation O(dt^4)
    # Activation at the neutral point of the theta band (M = 0: x = 1/2,
    # docs/findings.md#neutral-point-of-a-band):
    # rho_theta(0) = 2 e_theta(0) = 2 * 1.0248, so eps_theta = v_theta = e_vtheta = 0 and
    # nothing is widened (rho_vtheta(0) = 9 as printed, rho_q(0) = 0.1).
    assert s['rho_theta'][0] == pytest.approx(2 * 1.0248, rel=1e-12)
    assert s['ratio_theta'][0] == pytest.approx(0.5, rel=1e-12)
    assert s['eps_theta'][0] == pytest.approx(0.0, abs=1e-12)
    assert s['v_theta'][0] == pytest.approx(0.0, abs=1e-10)
    assert s['e_v_theta'][0] == pytest.approx(0.0, abs=1e-10)
    assert (s['rho_v_theta'][0], s['rho_q'][0], s['rho_theta_k'][0]) == (9.0, 0.1, 0.1)
    # u(0): u_m = 0 (eps_vtheta = 0); u_k by hand from e_thk(0) = 2.15 - theta_kd(0) through
    # (20) and (19): v_thk(0) = 0.0242 rad/s, u_k(0) = 0.248 V.
    assert run.u[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert run.u[0, 1] == pytest.approx(0.248, abs=0.001)
    # Both output funnels of Table II hold (paper Fig. 6), and every inner one.
    assert np.max(np.abs(e_q) / table2_rho(t)) < 1.0
    assert np.max(np.abs(e_tk) / table2_rho(t)) < 1.0
    assert s['violations_total'][-1] == 0 and run.ppc_stats['activations'] == 1
    assert all(np.max(np.abs(s[f'ratio_{lp}'])) < 1.0 for lp in contract.PPC_LOOPS)
    # docs/findings.md#sampling-rate, an independent implementation: max |e_q|/rho_q ~ 0.65, |e_thk|/rho_thk ~ 0.06.
    value, tol = PAPER_10KHZ_RATIO_Q
    assert np.max(np.abs(s['ratio_q'])) == pytest.approx(value, abs=tol)
    value, tol = PAPER_10KHZ_RATIO_THETA_K
    assert np.max(np.abs(s['ratio_theta_k'])) == pytest.approx(value, abs=tol)
    # Steady state after 2 s: within the output funnels' rho_inf, the paper's 0.01 rad.
    after2 = t >= 2.0
    assert np.max(np.abs(e_q[after2])) <= RHO_INF_OUTPUTS
    assert np.max(np.abs(e_tk[after2])) <= RHO_INF_OUTPUTS
    # Voltages (paper Fig. 7, "well beneath ... 24V"): the link motor touches the limit
    # only at 0.5-0.7 ms (3 steps, demand just above 24 V, as rho_theta shrinks from
    # 2.05 towards 1.7 at 16.26 1/s); from 20 ms on |u_m| <= 5.0 V (docs/findings.md#what-holds:
    # 4.99 V),
    # |u_k| <= 1.31 V over the whole run.
    saturated = np.flatnonzero(np.abs(run.u[:, 0]) >= SUPPLY)
    np.testing.assert_array_equal(saturated, [5, 6, 7])
    assert np.all(np.abs(s['u_m_demand'][saturated]) < 1.1 * SUPPLY)
    assert np.max(np.abs(run.u[t >= 0.02, 0])) == pytest.approx(4.99, abs=0.01)
    assert np.max(np.abs(run.u[:, 1])) == pytest.approx(1.30, abs=0.01)
    # "a desired stiffness ... between the values of 170 and 582 Nm/rad": eq (9) by hand on
    # the paper's theta_kd formula (a fine grid, not the controller's reference) peaks at
    # theta_kd = 2.2981 rad (t = 0.653 s; the steps overlap, 2.3 is never reached) with
    # 583.1 Nm/rad and bottoms at 2.15 rad with 169.8: both within 0.3 % of the paper.
    tt = np.linspace(0.0, 10.0, 100001)
    sigmas = (-0.3, 0.4, 0.906, 3.526, 4.032, 6.652, 7.158)
    tk = 2.3 + sum((-1) ** i * 0.15 / (1 + np.exp(-20 * (tt - si)))
                   for i, si in enumerate(sigmas, 1))
    by_hand = 1.62e-4 * tk ** 2 / (0.015 - 0.006 * tk) ** 2
    assert np.max(by_hand) == pytest.approx(582.0, rel=0.003)
    assert np.min(by_hand) == pytest.approx(170.0, rel=0.003)
    desired = contract.stiffness(s['theta_k_d'])
    assert np.max(desired) == pytest.approx(np.max(by_hand), rel=1e-6)
    assert np.min(desired) == pytest.approx(np.min(by_hand), rel=1e-6)
    actual = contract.stiffness(run.x[:, 4])       # tracks it within e_thk <= 0.0018 rad
    assert np.max(actual) == pytest.approx(np.max(by_hand), rel=0.002)


def test_paper_gains_at_1khz_with_24v_report_the_violation_and_stay_finite():
    """At 1 kHz the neutral start does not save the paper's gains: v_theta breaks first, at
    tau ~ 0.41-0.48 s (docs/findings.md#sampling-rate), reported and counted, nothing non-finite."""
    with closed_loop(sim={'rate_hz': 1000.0}, ppc={}, reference_duration=2.0) as loop:
        run = loop.run(seconds=2.0)
        diag = loop.ppc.stats
    s = run.signals
    assert np.all(np.isfinite(run.signal_array)) and np.all(np.isfinite(run.x))
    assert np.max(np.abs(run.u)) == SUPPLY
    assert s['violations_total'][-1] > 0 and diag['violations']['v_theta'] > 0
    first = int(np.argmax(s['violations_total'] > 0))
    assert within(s['t'][first], PAPER_1KHZ_BREAK_S) and s['violated_v_theta'][first] == 1.0
    assert s['violations_total'][first] == 1.0                    # v_theta alone first
    # Lockstep answers every state in its period: no violation came with a late state.
    assert diag['violations_on_late_states'] == diag['violations_after_skipped_periods'] == 0


class FakePlant(Node):
    """Publishes chosen JointStates, records commands; for tests without a simulator."""

    def __init__(self, context):
        super().__init__('fake_plant', context=context)
        self.commands = []
        self.diag = []
        self.pub = self.create_publisher(JointState, contract.TOPIC_JOINT_STATES, qos.STATE_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                             qos.REFERENCE_QOS)
        self.create_subscription(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                 lambda m: self.commands.append(command_from_msg(m)),
                                 qos.COMMAND_QOS)
        self.create_subscription(DiagnosticArray, contract.TOPIC_DIAGNOSTICS, self.diag.append,
                                 10)

    def state(self, stamp_s, x=X0):
        self.pub.publish(joint_state_msg(x, (0.0, 0.0, 0.0), int(round(stamp_s * 1e9))))

    def ppc_diag(self):
        for arr in reversed(self.diag):
            for st in arr.status:
                if 'PPC' in st.name:
                    return st, {kv.key: kv.value for kv in st.values}
        return None, {}


def setpoint(q_d=1.0, tk_d=2.15050, joint=contract.JOINT_STIFFNESS_MOTOR):
    return trajectory_msg([0.0], [q_d], [tk_d], stiffness_joint=joint)


def _ppc(context, **params):
    return VsjPpcNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {'diagnostics_period': 0.1, **params}.items()])


def _connected(executor, plant, ppc):
    return spin_until(executor, lambda: plant.pub.get_subscription_count() > 0 and
                      plant.ref_pub.get_subscription_count() > 0 and
                      ppc._pub_cmd.get_subscription_count() > 0, 5.0)


@contextlib.contextmanager
def ppc_and_plant(**params):
    """A controller node and a FakePlant on a fresh context, connected both ways."""
    with ros_executor() as (executor, context):
        ppc = _ppc(context, **params)
        plant = FakePlant(context)
        executor.add_node(ppc)
        executor.add_node(plant)
        assert _connected(executor, plant, ppc)
        yield executor, ppc, plant


def _call(executor, node, name):
    client = node.create_client(Trigger, name)
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_future(executor, future, 5.0)
    return future.result()


def test_no_command_before_activation_then_one_command_per_distinct_state():
    with ppc_and_plant() as (executor, ppc, plant):
        plant.state(0.0)
        assert spin_until(executor, lambda: ppc.stats['states'] == 1, 5.0)
        assert not spin_until(executor, lambda: plant.commands, 0.5)   # no reference: silent
        plant.ref_pub.publish(setpoint())
        assert spin_until(executor, lambda: ppc.controller.active, 5.0)  # auto-activation
        for k in range(1, 4):
            plant.state(k * 1e-3)
            assert spin_until(executor, lambda: len(plant.commands) == k, 5.0)
        plant.state(3e-3)                                # repeated stamp: no second answer
        assert spin_until(executor, lambda: ppc.stats['repeated_stamps'] == 1, 5.0)
        assert len(plant.commands) == 3
        # Deactivated after activation: 0 V at every state; ~/activate re-arms from it.
        assert _call(executor, ppc, '/vsj_ppc/deactivate').success
        plant.state(4e-3)
        assert spin_until(executor, lambda: len(plant.commands) == 4, 5.0)
        assert plant.commands[-1] == (0.0, 0.0)
        res = _call(executor, ppc, '/vsj_ppc/activate')
        assert res.success and 'activated' in res.message
        assert ppc.stats['activations'] == 2 and ppc.controller.t0 == pytest.approx(4e-3)


def test_strict_funnel_init_refuses_the_paper_start_naming_v_theta():
    """strict keeps rho_theta(0) = 2 as printed: e_vtheta(0) = 19.93 rad/s = 2.21 rho_vtheta(0)
    (docs/findings.md#initial-condition-vs-table-ii), so the paper's start is refused, with
    those numbers."""
    with ppc_and_plant(funnel_init='strict') as (executor, ppc, plant):
        plant.ref_pub.publish(paper_trajectory_msg(1.0))
        plant.state(0.0)
        assert spin_until(executor, lambda: ppc.stats['states'] == 1 and
                          ppc.stats['references'] == 1, 5.0)
        assert not ppc.controller.active
        res = _call(executor, ppc, '/vsj_ppc/activate')
        assert not res.success and 'v_theta' in res.message
        assert 'e(t0) = 19.93' in res.message and 'e/rho_0 = 2.21' in res.message
        assert spin_until(executor, lambda: plant.ppc_diag()[0] is not None and
                          plant.ppc_diag()[0].level == DiagnosticStatus.ERROR, 5.0)
        assert 'v_theta' in plant.ppc_diag()[0].message
        assert plant.commands == []                        # a refused start publishes nothing


@pytest.mark.parametrize('make, reason', [
    (lambda: trajectory_msg([0.0], [1.0], [2.2], stiffness_joint='elbow'), 'unknown_joint'),
    (lambda: trajectory_msg([0.0], [math.nan], [2.2]), 'non_finite'),
    (lambda: trajectory_msg([0.0, 1.0, 1.0], [1.0] * 3, [2.2] * 3), 'non_increasing_time'),
    (lambda: trajectory_msg([0.0], [1.0], [2.45]), 'out_of_range'),
    (lambda: trajectory_msg([0.0], [1.0], [5000.0], stiffness_joint='vsj_stiffness'),
     'out_of_range'),
    (lambda: JointTrajectory(joint_names=['vsj_link', 'vsj_stiffness_motor']), 'empty'),
])
def test_bad_references_are_rejected_counted_and_the_last_valid_one_kept(make, reason):
    with ppc_and_plant() as (executor, ppc, plant):
        plant.ref_pub.publish(setpoint())
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        good = ppc.supervisor.trajectory
        plant.ref_pub.publish(make())
        assert spin_until(executor, lambda: ppc.stats['rejected_references'], 5.0)
        assert ppc.stats['rejected_references'] == {reason: 1}
        assert ppc.supervisor.trajectory is good
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get(
            f'rejected_reference_{reason}') == '1', 5.0)


def test_stiffness_reference_in_nm_per_rad_is_converted_exactly():
    with ppc_and_plant() as (executor, ppc, plant):
        plant.state(0.0)
        assert spin_until(executor, lambda: ppc.stats['states'] == 1, 5.0)
        plant.ref_pub.publish(setpoint(1.0, 300.0, contract.JOINT_STIFFNESS))
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        q_d, tk_d = ppc.supervisor.trajectory.sample(0.0)
        assert contract.stiffness(tk_d) == pytest.approx(300.0, rel=1e-12)
        assert q_d == 1.0


def test_malformed_state_is_rejected_and_stamp_going_back_gives_zero_volts_then_rearms():
    with ppc_and_plant() as (executor, ppc, plant):
        plant.ref_pub.publish(setpoint())
        plant.state(1.0)
        assert spin_until(executor, lambda: ppc.controller.active and plant.commands, 5.0)
        bad = joint_state_msg(X0, (0, 0, 0), int(1.001e9))
        bad.position = [math.nan, 1.0, 2.0]
        plant.pub.publish(bad)
        assert spin_until(executor, lambda: ppc.stats['rejected_states'], 5.0)
        assert ppc.stats['rejected_states'] == {'non_finite': 1} and len(plant.commands) == 1
        plant.state(0.5)                                    # simulator restarted
        assert spin_until(executor, lambda: len(plant.commands) == 2, 5.0)
        assert plant.commands[-1] == (0.0, 0.0) and ppc.stats['stamp_backwards'] == 1
        assert not ppc.controller.active
        plant.state(0.501)                                  # valid again: re-armed, bumpless
        assert spin_until(executor, lambda: len(plant.commands) == 3, 5.0)
        assert ppc.controller.active and ppc.stats['activations'] == 2
        assert ppc.controller.t0 == pytest.approx(0.501)


def test_state_older_than_state_timeout_gets_zero_volts():
    with ppc_and_plant(state_timeout=0.05) as (executor, ppc, plant):
        now = ppc.get_clock().now().nanoseconds * 1e-9      # real-time stamps (wall clock)
        plant.ref_pub.publish(setpoint())
        plant.state(now)
        assert spin_until(executor, lambda: len(plant.commands) == 1, 5.0)
        assert plant.commands[-1] != (0.0, 0.0)
        # The next stamp is newer but the state arrives 0.2 s late (a stalled sensor path).
        spin_until(executor, lambda: ppc.get_clock().now().nanoseconds * 1e-9 > now + 0.2, 5.0)
        plant.state(now + 0.001)
        assert spin_until(executor, lambda: len(plant.commands) == 2, 5.0)
        assert plant.commands[-1] == (0.0, 0.0) and ppc.stats['stale_states'] == 1


def test_reference_before_activation_starts_at_the_first_fresh_state_not_a_stale_one():
    """A state queued while the controller started (older than state_timeout) must not be
    the reference's start: scenario time 0 is the first fresh state, i.e. activation."""
    with ppc_and_plant(state_timeout=0.05) as (executor, ppc, plant):
        now = ppc.get_clock().now().nanoseconds * 1e-9
        plant.state(now - 0.5)                                 # stale, seen first
        assert spin_until(executor, lambda: ppc.stats['states'] == 1, 5.0)
        plant.ref_pub.publish(setpoint())
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        assert not plant.commands and not ppc.controller.active
        fresh = ppc.get_clock().now().nanoseconds * 1e-9
        plant.state(fresh)
        assert spin_until(executor, lambda: len(plant.commands) == 1, 5.0)
        assert ppc.controller.active
        sup = ppc.supervisor
        assert sup.stamp_of(sup.trajectory.start_s) * 1e-9 == pytest.approx(fresh, abs=1e-6)


def test_controller_parameters_are_validated_at_start_and_at_runtime():
    with ros_executor() as (executor, context):
        for name, value, text in (('q.rho_0', 0.005, 'q.rho_0'), ('theta.M', 1.5, 'theta.M'),
                                  ('v_k.kappa', -1.0, 'v_k.kappa'),
                                  ('on_violation', 'explode', 'on_violation'),
                                  ('theta_r_integral_init', 'warm', 'theta_r_integral_init'),
                                  ('reference_theta_k_limits', [0.3, 2.6],
                                   'reference_theta_k_limits')):
            with pytest.raises(ValueError, match=text.replace('.', r'\.')):
                _ppc(context, **{name: value})
        ppc = _ppc(context)
        executor.add_node(ppc)
        for name, value in (('q.rho_inf', 0.2), ('v_theta.l', 0.0), ('q.a', -1.0)):
            res = ppc.set_parameters([Parameter(name, value=value)])[0]
            loop, field = name.split('.')
            assert not res.successful and loop in res.reason and field in res.reason, res.reason
        assert ppc.set_parameters([Parameter('q.kappa', value=10.0)])[0].successful
        assert ppc.controller.params.loops['q'].kappa == 10.0   # inactive: applied at once
        res = ppc.set_parameters([Parameter('theta_r_integral_init', value='warm')])[0]
        assert not res.successful and 'zero | bumpless' in res.reason, res.reason
        assert ppc.set_parameters([Parameter('theta_r_integral_init',
                                             value='bumpless')])[0].successful
        assert ppc.controller.params.theta_r_integral_init == 'bumpless'


def test_three_processes_sim_ppc_reference(tmp_path):
    """vsj-sim (lockstep 10 kHz), vsj-ppc (params file) and vsj-reference as processes."""
    bindir = os.path.dirname(sys.executable)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cmds = [[f'{bindir}/vsj-sim', '--ros-args', '-p', 'mode:=lockstep', '-p',
             'rate_hz:=10000'],                                   # default supply, 24 V
            [f'{bindir}/vsj-ppc', '--ros-args', '--params-file',
             f'{root}/config/ppc_paper.yaml', '-p', 'use_sim_time:=true'],
            [f'{bindir}/vsj-reference', '--ros-args', '-p', 'duration:=2.0']]
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in cmds]
    deep = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
    try:
        with ros_executor() as (executor, context):
            sig, states = [], {}
            listener = Node('listener', context=context)
            listener.create_subscription(Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                                         sig.append, deep)
            listener.create_subscription(
                JointState, contract.TOPIC_JOINT_STATES,
                lambda m: states.setdefault(round(stamp_ns(m) * 1e-5), m.position[0]), deep)
            executor.add_node(listener)
            idx = contract.PPC_SIGNAL_INDEX
            assert spin_until(executor, lambda: sig and sig[-1].data[idx['t']] >= 1.0, 120.0)
            rows = np.array([m.data for m in sig])
    finally:
        stop(procs)
    assert np.all(np.abs(rows[:, idx['ratio_q']]) < 1.0)
    assert np.all(np.abs(rows[:, idx['ratio_theta_k']]) < 1.0)
    assert rows[-1, idx['violations_total']] == 0
    t = rows[:, idx['t']]
    u = rows[:, [idx['u_m'], idx['u_k']]]
    assert np.max(np.abs(u)) <= SUPPLY and np.max(np.abs(u[t >= 0.02])) <= 5.0
    # The controller tracks the paper's moving reference from t = 0 (e_q = q - q_d(t)).
    np.testing.assert_allclose(rows[:, idx['q_d']], paper_reference(t)[0], atol=1e-9)
    # The listener may discover the simulator after the loop started: compare where it has
    # the states.
    have = np.array([round(tt * 1e4) in states for tt in t])
    assert have.sum() > 500
    q = np.array([states[round(tt * 1e4)] for tt in t[have]])
    np.testing.assert_allclose(rows[have, idx['e_q']], q - paper_reference(t[have])[0],
                               atol=1e-9)


def test_reference_received_before_any_state_starts_at_the_first_state():
    """Lockstep without use_sim_time: 'on receipt' is the first state's stamp, not wall time."""
    with ppc_and_plant() as (executor, ppc, plant):
        plant.ref_pub.publish(paper_trajectory_msg(1.0))
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        plant.state(5.0)
        assert spin_until(executor, lambda: plant.commands, 5.0)
        assert ppc.supervisor.trajectory.start_s == 5.0 and ppc.controller.t0 == 5.0
        plant.state(5.5)
        assert spin_until(executor, lambda: len(plant.commands) == 2, 5.0)
        i = contract.PPC_SIGNAL_INDEX
        assert ppc.controller.signals[i['e_q']] == pytest.approx(X0[0] - paper_reference(0.5)[0])


def test_a_reference_jump_outside_the_funnel_is_blended_in():
    with ppc_and_plant() as (executor, ppc, plant):
        plant.ref_pub.publish(setpoint(1.0, 2.15))
        plant.state(0.0)
        assert spin_until(executor, lambda: plant.commands, 5.0)
        plant.ref_pub.publish(setpoint(1.01, 2.15))          # inside the funnel: taken as is
        assert spin_until(executor, lambda: ppc.stats['references'] == 2, 5.0)
        assert ppc.supervisor.trajectory.sample(0.0) == (1.01, 2.15)
        plant.ref_pub.publish(setpoint(1.3, 2.2))            # 0.3 rad step: blended
        assert spin_until(executor, lambda: ppc.stats['references'] == 3, 5.0)
        assert ppc.stats['references_blended'] == 1
        traj = ppc.supervisor.trajectory
        assert traj.sample(0.0) == pytest.approx((1.01, 2.15))   # no jump of the reference
        assert traj.duration_s == pytest.approx(15 / 8 * 0.29 / 0.5)
        assert traj.sample(traj.duration_s) == pytest.approx((1.3, 2.2))
        mid = np.array(traj.sample(traj.duration_s / 2))
        assert np.all(mid > (1.01, 2.15)) and np.all(mid < (1.3, 2.2))


# --- the reference envelope (vsj_ppc_ros.envelope) -------------------------------------------
def _outside_msg(bound):
    """A JointTrajectory violating the default envelope's `bound` alone (envelope_cases)."""
    t, pos, vel = only_one_bound_violated()[bound]
    return trajectory_msg(t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])


class RosoutListener(Node):
    """/rosout of the test's context: WARN (or worse) lines of vsj_ppc."""

    def __init__(self, context):
        super().__init__('rosout_listener', context=context)
        self.logs = []
        self.create_subscription(Log, '/rosout', self.logs.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def warnings(self, text):
        return [m.msg for m in self.logs if m.name == 'vsj_ppc' and m.level >= Log.WARN
                and text in m.msg]


@contextlib.contextmanager
def running_loop(**params):
    """ppc_and_plant with the law running on a setpoint (references go to the intake's
    worker from here on) and a /rosout listener."""
    with ppc_and_plant(**params) as (executor, ppc, plant):
        rosout = RosoutListener(plant.context)
        executor.add_node(rosout)
        plant.ref_pub.publish(setpoint())
        plant.state(0.0)
        assert spin_until(executor, lambda: ppc.controller.active and plant.commands, 5.0)
        yield executor, ppc, plant, rosout


def test_a_reference_inside_the_envelope_is_taken_and_nothing_is_counted():
    with running_loop() as (executor, ppc, plant, _):
        plant.ref_pub.publish(paper_trajectory_msg(2.0))
        assert spin_until(executor, lambda: ppc.stats['references'] == 2, 5.0)
        assert ppc.stats['rejected_references'] == {}
        assert ppc.stats['references_outside_envelope'] == 0
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get(
            'references_outside_envelope') == '0' and plant.ppc_diag()[0].level ==
            DiagnosticStatus.OK, 5.0)


@pytest.mark.parametrize('bound', list(EXPECTED))
def test_a_reference_outside_one_bound_is_refused_naming_the_bound_value_and_time(bound):
    """Default policy refuse, while the law runs (parsed and judged on the intake's worker):
    rejected as outside_envelope, the last valid reference kept, one warning line naming
    the bound, the value and the time."""
    with running_loop() as (executor, ppc, plant, rosout):
        good = ppc.supervisor.trajectory
        plant.ref_pub.publish(_outside_msg(bound))
        assert spin_until(executor, lambda: ppc.stats['rejected_references'], 5.0)
        assert ppc.stats['rejected_references'] == {'outside_envelope': 1}
        assert ppc._intake.submitted == 1                # judged on the worker, off the loop
        assert ppc.supervisor.trajectory is good and ppc.stats['references'] == 1
        assert spin_until(executor, lambda: rosout.warnings('outside_envelope'), 5.0)
        line = rosout.warnings('outside_envelope')[0]
        value_text = EXPECTED[bound][1]
        assert line.startswith('rejected reference (outside_envelope): reference outside the '
                               f'envelope: {value_text} at t = 0.0000 s'), line
        assert f'reference_envelope.{bound} = ' in line and 'also' not in line, line
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get(
            'rejected_reference_outside_envelope') == '1', 5.0)
        plant.state(1e-3)                       # the loop goes on with the kept reference
        assert spin_until(executor, lambda: len(plant.commands) == 2, 5.0)


def test_policy_warn_takes_the_reference_counts_it_and_warns_once():
    with running_loop(reference_envelope_policy='warn') as (executor, ppc, plant, rosout):
        plant.ref_pub.publish(_outside_msg('dq_max'))
        assert spin_until(executor, lambda: ppc.stats['references'] == 2, 5.0)
        assert ppc.stats['references_outside_envelope'] == 1
        assert ppc.stats['rejected_references'] == {}
        assert ppc.supervisor.trajectory is not None
        assert spin_until(executor, lambda: rosout.warnings('reference_envelope_policy warn'),
                          5.0)
        (line,) = rosout.warnings('reference outside the envelope')
        assert '|dq_d/dt| = 0.6 rad/s at t = 0.0000 s > reference_envelope.dq_max' in line
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get(
            'references_outside_envelope') == '1', 5.0)
        status = plant.ppc_diag()[0]
        assert status.level == DiagnosticStatus.WARN and 'outside the envelope' in \
            status.message


def test_policy_off_takes_the_reference_without_judging_it():
    with ppc_and_plant(reference_envelope_policy='off') as (executor, ppc, plant):
        plant.ref_pub.publish(_outside_msg('ddq_max'))     # before any state: parsed at once
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        assert ppc.stats['references_outside_envelope'] == 0
        assert ppc.stats['rejected_references'] == {}


def test_the_envelope_and_its_policy_are_read_when_a_reference_comes():
    """Before activation (parsed on the executor's thread) and while the law runs (on the
    intake's worker): a runtime change of a bound or of the policy applies to the next
    reference."""
    with ppc_and_plant() as (executor, ppc, plant):
        plant.ref_pub.publish(_outside_msg('q_range'))
        assert spin_until(executor, lambda: ppc.stats['rejected_references'], 5.0)
        assert ppc.stats['rejected_references'] == {'outside_envelope': 1}
        assert ppc.set_parameters([Parameter('reference_envelope.q_range',
                                             value=[0.4, 1.7])])[0].successful
        plant.ref_pub.publish(_outside_msg('q_range'))
        assert spin_until(executor, lambda: ppc.stats['references'] == 1, 5.0)
        plant.ref_pub.publish(setpoint())
        assert spin_until(executor, lambda: ppc.stats['references'] == 2, 5.0)
        plant.state(0.0)
        assert spin_until(executor, lambda: ppc.controller.active, 5.0)
        plant.ref_pub.publish(_outside_msg('theta_k_range'))
        assert spin_until(executor, lambda: sum(ppc.stats['rejected_references'].values())
                          == 2, 5.0)
        assert ppc.set_parameters([Parameter('reference_envelope_policy',
                                             value='warn')])[0].successful
        plant.ref_pub.publish(_outside_msg('theta_k_range'))
        assert spin_until(executor, lambda: ppc.stats['references'] == 3, 5.0)
        assert ppc.stats['references_outside_envelope'] == 1
        assert ppc.stats['rejected_references'] == {'outside_envelope': 2}


def test_a_reference_outside_several_bounds_names_the_first_and_lists_the_others():
    with running_loop() as (executor, ppc, plant, rosout):
        t = np.array([0.0, 0.1])
        plant.ref_pub.publish(trajectory_msg(t, [1.0, 1.6], [2.2, 2.2], [0.0, 0.0],
                                             [0.0, 0.0]))
        assert spin_until(executor, lambda: rosout.warnings('outside_envelope'), 5.0)
        line = rosout.warnings('outside_envelope')[0]
        # 0.6 rad in h = 0.1 s from rest to rest (chord 6 rad/s): |d2q/dt2| = 6 * 6 / h =
        # 360 rad/s^2 at t = 0 first, then |dq/dt| = 1.5 * 6 rad/s at t = 0.05 s, then
        # q_d = 1.6 rad at t = 0.1 s.
        assert '|d2q_d/dt2| = 360 rad/s^2 at t = 0.0000 s' in line, line
        assert line.endswith('; also reference_envelope.dq_max, reference_envelope.q_range'), line


@pytest.mark.parametrize('params, text', [
    ({'reference_envelope.dq_max': 0.0}, 'reference_envelope.dq_max = 0.0 refused: allowed '
     '(0, inf) rad/s'),
    ({'reference_envelope.ddtheta_k_max': -6.0}, 'reference_envelope.ddtheta_k_max = -6.0'),
    ({'reference_envelope.q_range': [1.5, 0.4]}, 'reference_envelope.q_range = [1.5, 0.4] '
     'refused: need min < max'),
    ({'reference_envelope.q_range': [0.4, 1.5, 2.0]}, 'reference_envelope.q_range = '
     '[0.4, 1.5, 2.0] refused: allowed 2 values'),
    ({'reference_envelope.theta_k_range': [2.0, 2.5]}, 'reference_envelope.theta_k_range = '
     '[2.0, 2.5] refused: allowed 2 values, each in [0.3, 2.4] rad'),
    ({'reference_envelope_policy': 'ignore'}, 'reference_envelope_policy = \'ignore\' '
     'refused: allowed one of refuse | warn | off'),
    # the cross-checks: the envelope within the hard stops, the blend within its rates
    ({'reference_theta_k_limits': [0.3, 2.25]}, 'parameters reference_envelope.theta_k_range = '
     '[2.1, 2.3], reference_theta_k_limits = [0.3, 2.25] refused: allowed '
     'reference_envelope.theta_k_range within reference_theta_k_limits'),
    ({'reference_envelope.theta_k_range': [0.25, 2.3]}, 'reference_envelope.theta_k_range = '
     '[0.25, 2.3] refused'),
    ({'reference_blend_rate': [0.6, 0.5]}, 'parameters reference_blend_rate = [0.6, 0.5], '
     'reference_envelope.dq_max = 0.5 refused: allowed reference_blend_rate of q in (0, '
     'reference_envelope.dq_max] = (0, 0.5] rad/s'),
    ({'reference_blend_rate': [0.5, 0.9]}, 'reference_envelope.dtheta_k_max = 0.8 refused: '
     'allowed reference_blend_rate of theta_k in (0, reference_envelope.dtheta_k_max]'),
    ({'reference_envelope.dtheta_k_max': 0.4}, 'parameters reference_blend_rate = [0.5, 0.5], '
     'reference_envelope.dtheta_k_max = 0.4 refused'),
])
def test_bad_envelope_parameters_are_refused_at_start_and_at_runtime(params, text):
    with ros_executor() as (executor, context):
        with pytest.raises(ValueError) as err:
            _ppc(context, **params)
        assert text in str(err.value)
        ppc = _ppc(context)
        executor.add_node(ppc)
        before = dict(ppc._params.values)
        res = ppc.set_parameters_atomically([Parameter(k, value=v) for k, v in params.items()])
        assert not res.successful and text in res.reason, res.reason
        assert ppc._params.values == before


def test_the_envelope_and_the_blend_change_together_atomically():
    with ros_executor() as (executor, context):
        ppc = _ppc(context, **{'reference_envelope.dq_max': 0.3,
                               'reference_blend_rate': [0.3, 0.5]})
        executor.add_node(ppc)
        assert not ppc.set_parameters([Parameter('reference_envelope.dq_max',
                                                 value=0.2)])[0].successful
        res = ppc.set_parameters_atomically([
            Parameter('reference_envelope.dq_max', value=0.2),
            Parameter('reference_blend_rate', value=[0.2, 0.5])])
        assert res.successful, res.reason
        assert ppc._params['reference_envelope.dq_max'] == 0.2


def test_a_second_publisher_of_joint_states_is_reported():
    """Two publishers on /vsj/joint_states (a second simulator, or another run on this
    domain): the controller's diagnostics go to WARN naming the count, and it logs it."""
    with ppc_and_plant() as (executor, ppc, plant):
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get('state_publishers') == '1',
                          5.0)
        assert plant.ppc_diag()[0].level == DiagnosticStatus.OK
        other = Node('other_simulator', context=plant.context)
        other.create_publisher(JointState, contract.TOPIC_JOINT_STATES, qos.STATE_QOS)
        executor.add_node(other)
        assert spin_until(executor, lambda: plant.ppc_diag()[1].get('state_publishers') == '2',
                          5.0)
        status = plant.ppc_diag()[0]
        assert status.level == DiagnosticStatus.WARN
        assert status.message == '2 publishers on /vsj/joint_states'

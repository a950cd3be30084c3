"""`vsj-ppc` with `joints: N` (issue 24, the decentralized PPC of the two-joint arm),
in-process: the one-joint parameter set unchanged, the done-when check (`vsj-sim`
config/arm_2dof.yaml and `vsj-ppc` config/ppc_arm_2dof.yaml in lockstep at 1 kHz, +-24 V,
the arm reference of `vsj-reference -p profile:=arm`, 10 s: every funnel of both joints
held, and the batch's trajectory), wrong-size inputs and parameter refusals."""
import contextlib
import pathlib
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from rosutil import ros_executor, spin_until
from vsj_bringup.harness import ReferencePublisher
from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import close_executor, make_executor
from vsj_msgs_py.spec import load_params_file
from vsj_msgs_py.views import (MessageError, command_from_msg, joint_state_msg,
                               joint_state_to_arrays, signals_from_msg, stamp_ns,
                               trajectory_msg)
from vsj_ppc_ros import law, reference_node, schema
from vsj_ppc_ros.equations import performance
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_ppc_ros.profiles import ARM_PROFILES, paper_joint2_reference, paper_reference
from vsj_sim_ros.sim_node import VsjSimNode

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_YAML = ROOT / 'config' / 'arm_2dof.yaml'
PPC_YAML = ROOT / 'config' / 'ppc_arm_2dof.yaml'
N = 2
_DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)


def _overrides(values):
    return [Parameter(k, value=v) for k, v in values.items()]


def _declared(node):
    return {name for name in node._parameters if name != 'use_sim_time'
            and not name.startswith('start_type_description')}


def arm_reference_msg():
    """What `vsj-reference -p profile:=arm` publishes (its defaults: 10 s at 1 ms)."""
    specs = reference_node.REFERENCE_PARAM_SPECS
    return reference_node.build_message({**{s.name: s.default for s in specs},
                                         'profile': 'arm'})


class ArmRecorder(Node):
    """The arm's states (distinct stamps), commands and per-joint signals, as sent."""

    def __init__(self, context):
        super().__init__('test_arm_recorder', context=context)
        self.t, self.x, self.u, self._last = [], [], [], None
        self.sig = [[] for _ in range(N)]
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self._on_state, _DEEP)
        self.create_subscription(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                 lambda m: self.u.append(command_from_msg(m, N)), _DEEP)
        for i in range(1, N + 1):
            self.create_subscription(
                Float64MultiArray, contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, N),
                lambda m, i=i: self.sig[i - 1].append(signals_from_msg(m)),
                _DEEP)

    def _on_state(self, msg):
        if stamp_ns(msg) == self._last:
            return                                  # lockstep republish
        self._last = stamp_ns(msg)
        self.t.append(self._last * 1e-9)
        self.x.append(joint_state_to_arrays(msg, N)[0])


def test_one_joint_parameter_set_is_todays_plus_joints():
    from vsj_ppc_ros.envelope import BOUNDS
    with ros_executor() as (executor, context):
        one = VsjPpcNode(context=context)
        two = VsjPpcNode('vsj_ppc_2', context=context,
                         parameter_overrides=_overrides({'joints': 2}))
        executor.add_node(one)
        executor.add_node(two)
        today = {s.name for s in schema.PPC_SPECS} - {'joints'}
        assert _declared(one) == today | {'joints'}
        assert one.get_parameter('joints').value == 1 and one.controller.n == 1
        assert not one.controller.vectorized
        d = one.describe_parameter('joints')
        assert d.read_only and (d.integer_range[0].from_value, d.integer_range[0].to_value) \
            == (1, 2)
        # Two joints: joint_<i>.<loop>.<field> and joint_<i>.reference_envelope.<bound> from
        # the one schema, the one-joint names not declared.
        loops = {s.name for s in schema.LOOP_SPECS}
        bounds = {f'reference_envelope.{b}' for b in BOUNDS}
        per_joint = {f'joint_{i}.{name}' for i in (1, 2) for name in loops | bounds}
        assert _declared(two) == (today - loops - bounds) | per_joint | {'joints'}
        for name in sorted(loops | bounds):
            d1, d2 = one.describe_parameter(name), two.describe_parameter(f'joint_2.{name}')
            assert (d2.description, d2.floating_point_range, d2.additional_constraints) == \
                (d1.description, d1.floating_point_range, d1.additional_constraints), name
        assert two.controller.n == 2 and two.controller.vectorized


@pytest.mark.slow
def test_lockstep_arm_10s_holds_every_funnel_and_equals_the_batch():
    """THE DONE-WHEN CHECK of issue 24: the shipped configs in lockstep, 10,000 steps."""
    from vsj_studies import batch
    from vsj_studies.scenarios import ArmReference, TrajectoryReference

    sim_values = {**load_params_file(SIM_YAML, 'vsj_sim'), 'mode': 'lockstep'}
    ppc_values = {**load_params_file(PPC_YAML, 'vsj_ppc'), 'use_sim_time': True}
    with ros_executor() as (_, context):
        sim = VsjSimNode(context=context, parameter_overrides=_overrides(sim_values))
        ppc = VsjPpcNode(context=context, parameter_overrides=_overrides(ppc_values))
        rec = ArmRecorder(context)
        ref = ReferencePublisher(context, arm_reference_msg())
        executor = make_executor('events', context)
        for node in (sim, ppc, rec, ref):
            executor.add_node(node)
        assert sim._rate_hz == 1000.0 and sim.get_parameter('voltage_limit').value == 24.0
        assert ppc.controller.params.voltage_limit == 24.0
        t0 = time.perf_counter()
        steps = 10000
        deadline = t0 + 600.0

        def reached():
            ref.try_send()
            return len(rec.t) > steps and len(rec.sig[1]) >= steps
        while not reached() and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.01)
        wall = time.perf_counter() - t0
        print(f'lockstep arm 10 s (10,000 steps): wall {wall:.1f} s')
        assert reached(), f'reached step {sim.step_index} of {steps} in {wall:.0f} s'
        stats = ppc.stats
        joints = ppc.supervisor.trajectory.joints
        close_executor(executor)
    x = np.array(rec.x[:steps + 1]).reshape(-1, N, 6)
    t = np.array(rec.t[:steps + 1])
    np.testing.assert_allclose(t, np.arange(steps + 1) * 1e-3, rtol=0, atol=1e-12)
    # Every funnel of both joints held: no violation counted by the law, per joint and loop ...
    assert stats['violations'] == {k: [0, 0] for k in contract.PPC_LOOPS}
    assert stats['activations'] == 1 and not stats['rejected_states']
    assert not stats['rejected_references']
    assert all(max(abs(s[f'ratio_{k}']) for s in rec.sig[j]) < 1.0
               for j in range(N) for k in contract.PPC_LOOPS)
    # ... and the output funnels from the joint states against Table II rho(t) (the
    # config's output funnels are exactly Table II), on the profiles themselves.
    for j, profile in enumerate(ARM_PROFILES):
        q_d, tk_d = profile(t)
        for col, r in ((0, q_d), (4, tk_d)):
            assert np.all(np.abs(x[:, j, col] - r) < performance(t, 0.1, 0.01, 4.0)), (j, col)
    u = np.array(rec.u[:steps])
    assert u.shape == (steps, 4) and np.abs(u).max() <= 24.0
    # The batch of the same arm, the same gains and the same reference (the Trajectory
    # objects the node follows): the same law and model code, so the same numbers.
    gains = law.PPCParams.joints_from_mapping(load_params_file(PPC_YAML, 'vsj_ppc'), N)
    res = batch.simulate(batch.arm_ppc(gains), batch.ArmParams(),
                         reference=ArmReference([TrajectoryReference(j) for j in joints]),
                         rate_hz=1000.0, duration=10.0, voltage_limit=24.0,
                         trace=contract.STATE_LABELS)
    assert res.arm_summary(0)['held']
    xb = np.stack([res.trace[k] for k in contract.STATE_LABELS], axis=-1)   # (S, 2, 6)
    assert xb.shape == (steps, N, 6)
    err = np.abs(x[:steps] - xb).max()
    print(f'lockstep vs batch: max |x - x_batch| = {err:.3g}')
    assert err == 0.0


def test_the_arm_reference_profile_is_the_batchs_and_on_the_contract_names():
    msg = arm_reference_msg()
    assert list(msg.joint_names) == ['vsj_link_1', 'vsj_stiffness_motor_1', 'vsj_link_2',
                                     'vsj_stiffness_motor_2']
    assert set(msg.joint_names) <= set(contract.reference_joint_names(2))
    p = np.array([pt.positions for pt in msg.points])
    t = np.array([pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
                  for pt in msg.points])
    q1, k1 = paper_reference(t)
    q2, k2 = paper_joint2_reference(t)
    # sampled() evaluates the profiles on the whole time array: to the last bit or two.
    np.testing.assert_allclose(p, np.column_stack([q1, k1, q2, k2]), rtol=0, atol=2e-15)
    assert q2[0] == pytest.approx(0.5, abs=1e-12)        # arm.ARM_INITIAL_STATE's q_2
    from vsj_sim_ros.arm import ARM_INITIAL_Q
    from vsj_studies.scenarios import PAPER_ARM_REFERENCE
    assert PAPER_ARM_REFERENCE.joints == ARM_PROFILES
    assert paper_joint2_reference(0.0)[0] - paper_reference(0.0)[0] == pytest.approx(
        ARM_INITIAL_Q[1] - ARM_INITIAL_Q[0])


@contextlib.contextmanager
def arm_ppc_and_feeder():
    """A two-joint vsj-ppc (the shipped config) and a node publishing states, references."""
    with ros_executor() as (executor, context):
        ppc = VsjPpcNode(context=context, parameter_overrides=_overrides(
            load_params_file(PPC_YAML, 'vsj_ppc')))
        feeder = Node('test_feeder', context=context)
        pubs = {'state': qos.contract_publisher(feeder, JointState, contract.TOPIC_JOINT_STATES),
                'ref': feeder.create_publisher(type(arm_reference_msg()),
                                               contract.TOPIC_REFERENCE, qos.REFERENCE_QOS)}
        cmds = []
        qos.contract_subscription(feeder, Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                  cmds.append)
        executor.add_node(ppc)
        executor.add_node(feeder)
        assert spin_until(executor, lambda: pubs['state'].get_subscription_count() > 0
                          and pubs['ref'].get_subscription_count() > 0, 5.0)
        yield executor, ppc, pubs, cmds


def test_wrong_size_state_and_reference_are_rejected_counted_and_reported():
    x1 = (1.0, 0.0, 1.05, 0.0, 2.15, 0.0)
    with arm_ppc_and_feeder() as (executor, ppc, pubs, cmds):
        pubs['state'].publish(joint_state_msg(x1, (0.0,) * 3, 0))          # one joint's
        one_ref = trajectory_msg([0.0], [1.0], [2.15])                       # one joint's
        pubs['ref'].publish(one_ref)
        half = trajectory_msg([0.0], [[1.0, 0.5]], [[2.15, 2.15]])
        half.joint_names = half.joint_names[:2]                              # joint 1 only
        half.points[0].positions = half.points[0].positions[:2]
        pubs['ref'].publish(half)
        assert spin_until(executor, lambda: ppc.stats['rejected_states'].get('missing_joint')
                          and sum(ppc.stats['rejected_references'].values()) == 2, 5.0)
        assert ppc.stats['rejected_references'] == {'unknown_joint': 1, 'missing_joint': 1}
        assert not ppc.controller.active and not cmds
        # A right-size state and reference: the law runs, 2N finite voltages.
        pubs['ref'].publish(arm_reference_msg())
        pubs['state'].publish(joint_state_msg(x1 + (0.5, 0.0, 0.509, 0.0, 2.15, 0.0),
                                              (0.0,) * 6, 0))
        assert spin_until(executor, lambda: cmds, 5.0), str(ppc.stats)
        assert len(cmds[0].data) == 4 and np.all(np.isfinite(cmds[0].data))
        # While the law runs a new reference is refused (switch_while_active), counted.
        pubs['ref'].publish(arm_reference_msg())
        assert spin_until(executor, lambda: ppc.stats['rejected_references'].get(
            'switch_while_active') == 1, 5.0)
        ppc._publish_diagnostics()
        assert ppc.stats['rejected_states'] == {'missing_joint': 1}


@pytest.mark.parametrize('overrides, text', [
    ({'joints': 3}, 'parameter joints refused'),
    ({'joints': 3}, 'value: 3'),
    ({'joints': 3}, 'allowed [1, 2]'),
    ({'joints': 2, 'joint_2.q.kappa': 0.0}, 'joint_2.q.kappa'),
    ({'joints': 2, 'joint_2.v_k.rho_inf': 20.0}, 'joint_2.v_k.rho_inf'),
    ({'joints': 2, 'activation_entry': 'blend'}, 'activation_entry'),
])
def test_parameters_are_refused_naming_parameter_value_and_range(overrides, text):
    with ros_executor() as (_, context):
        with pytest.raises(ValueError) as err:
            VsjPpcNode(context=context, parameter_overrides=_overrides(overrides))
    assert text in str(err.value)


def test_a_per_joint_gain_is_refused_at_runtime_naming_it():
    with ros_executor() as (executor, context):
        ppc = VsjPpcNode(context=context, parameter_overrides=_overrides({'joints': 2}))
        executor.add_node(ppc)
        result = ppc.set_parameters([Parameter('joint_2.theta.M', value=1.5)])[0]
        assert not result.successful
        assert 'joint_2.theta.M' in result.reason and '1.5' in result.reason
        assert ppc.set_parameters([Parameter('joint_1.q.kappa', value=30.0)])[0].successful
        assert ppc.supervisor.ctl.params.loops['q'].kappa.tolist() == [30.0, 19.85]


def test_the_arm_profile_is_inside_the_arm_configs_envelope_per_joint():
    from vsj_msgs_py.views import trajectory_from_msg
    from vsj_ppc_ros.envelope import Envelope
    from vsj_ppc_ros.reference import Trajectory, joint_outputs
    _, names, times, pos, vel = trajectory_from_msg(arm_reference_msg(), N)
    values = load_params_file(PPC_YAML, 'vsj_ppc')
    for i, (p2, v2) in enumerate(joint_outputs(names, pos, vel, n=N), start=1):
        env = Envelope.from_params(values, f'joint_{i}.')
        assert env.check_trajectory(Trajectory(0.0, times, p2, v2)) == []


def test_each_joint_is_judged_against_its_own_envelope():
    """joint_<i>.reference_envelope.*: a reference whose joint 2 stays in q_d in [0.5, 0.7]
    rad is taken with joint 2's q_range [0.3, 1.5], and refused, naming joint 2 and its
    own bound, once joint 2's q_range is [0.6, 1.5] (joint 1's, [0.3, 1.5], unchanged);
    the refusal of a bound given for the wrong joint's name is the parameter's."""
    msg = trajectory_msg([0.0, 1.0], [[1.0, 0.5], [1.1, 0.7]], [[2.15, 2.15], [2.15, 2.15]])
    with ros_executor() as (executor, context):
        values = load_params_file(PPC_YAML, 'vsj_ppc')
        ppc = VsjPpcNode(context=context, parameter_overrides=_overrides(values))
        executor.add_node(ppc)
        stamp, _, found = ppc._parse_reference(serialize_message(msg))
        assert found is None
        assert ppc.set_parameters([Parameter('joint_2.reference_envelope.q_range',
                                             value=[0.6, 1.5])])[0].successful
        with pytest.raises(MessageError) as err:
            ppc._parse_reference(serialize_message(msg))
        assert err.value.reason == 'outside_envelope'
        assert err.value.detail.startswith('joint 2: reference outside the envelope: q_d = 0.5 '
                                           'rad at t = 0.0000 s outside '
                                           'joint_2.reference_envelope.q_range = [0.6, 1.5]'), \
            err.value.detail
        bad = ppc.set_parameters([Parameter('joint_1.reference_envelope.dq_max', value=-1.0)])
        assert not bad[0].successful and 'joint_1.reference_envelope.dq_max' in bad[0].reason

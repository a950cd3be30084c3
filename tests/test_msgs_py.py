"""The wire contract in code: names, orders, converters both ways, QoS, bag typestore."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import bag, contract, qos
from vsj_msgs_py.views import (MessageError, VoltageCommand, VsjState, command_from_msg,
                               command_msg, joint_state_msg, joint_state_to_arrays,
                               signals_from_msg, signals_msg, voltages_msg)

from rosutil import ros_executor, spin_until

X = (1.0, 0.1, 1.03, -0.2, 2.2, 0.3)
EFF = (4.2, 1.5, -0.3)


def test_contract_names_and_orders():
    assert contract.JOINT_NAMES == ('vsj_link', 'vsj_motor', 'vsj_stiffness_motor')
    assert contract.PPC_LOOPS == ('q', 'v_q', 'theta', 'v_theta', 'theta_k', 'v_k')
    labels = contract.PPC_SIGNAL_LABELS_CONTRACT
    assert labels[0] == 't' and len(labels) == 1 + 6 * 4 + 6
    assert labels[1:5] == ('e_q', 'rho_q', 'ratio_q', 'eps_q')
    assert labels[-6:] == ('v_q', 'theta_r', 'v_theta', 'v_theta_k', 'u_m', 'u_k')
    # Extensions only append: the contract prefix is unchanged.
    assert contract.PPC_SIGNAL_LABELS[:len(labels)] == labels
    assert len(set(contract.PPC_SIGNAL_LABELS)) == len(contract.PPC_SIGNAL_LABELS)


def test_joint_state_round_trip_and_any_joint_order():
    msg = joint_state_msg(X, EFF, 1_234_567_890_123)
    assert list(msg.name) == list(contract.JOINT_NAMES)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1234, 567_890_123)
    state = VsjState.from_msg(msg)
    assert state.x == X and state.effort == EFF and state.stamp_ns == 1_234_567_890_123
    # Another node may publish the joints in another order, with extra joints.
    other = JointState(name=['extra', 'vsj_stiffness_motor', 'vsj_link', 'vsj_motor'],
                       position=[9.0, X[4], X[0], X[2]], velocity=[9.0, X[5], X[1], X[3]])
    x, effort = joint_state_to_arrays(other)
    assert x == X and all(math.isnan(e) for e in effort)
    assert state.to_msg().position == msg.position


@pytest.mark.parametrize('mutate, reason', [
    (lambda m: m.name.__setitem__(1, 'renamed'), 'missing_joint'),
    (lambda m: setattr(m, 'name', ['vsj_link', 'vsj_link', 'vsj_stiffness_motor']),
     'missing_joint'),
    (lambda m: setattr(m, 'velocity', [0.0, 0.0]), 'length_mismatch'),
    (lambda m: setattr(m, 'position', [math.nan, 1.0, 2.0]), 'non_finite'),
    (lambda m: setattr(m, 'velocity', [0.0, math.inf, 0.0]), 'non_finite'),
])
def test_malformed_joint_states_are_refused_with_a_reason(mutate, reason):
    msg = joint_state_msg(X, EFF, 0)
    names = list(msg.name)
    msg.name = names
    mutate(msg)
    with pytest.raises(MessageError) as info:
        joint_state_to_arrays(msg)
    assert info.value.reason == reason


def test_voltage_command_round_trip_and_refusals():
    assert command_from_msg(command_msg(1.5, -2.5)) == (1.5, -2.5)
    assert VoltageCommand.from_msg(VoltageCommand(3.0, 4.0).to_msg()) == VoltageCommand(3.0,
                                                                                        4.0)
    for data, reason in (([1.0], 'wrong_length'), ([1.0, 2.0, 3.0], 'wrong_length'),
                         ([math.nan, 1.0], 'non_finite'), ([1.0, -math.inf], 'non_finite')):
        with pytest.raises(MessageError) as info:
            command_from_msg(Float64MultiArray(data=data))
        assert info.value.reason == reason


def test_n_joint_state_and_command_round_trip_and_refusals():
    x2 = X + tuple(v + 10.0 for v in X)
    eff2 = EFF + tuple(e + 10.0 for e in EFF)
    msg = joint_state_msg(x2, eff2, 5)
    assert list(msg.name) == list(contract.joint_names(2))
    assert joint_state_to_arrays(msg, 2) == (x2, eff2)
    # Any order, matched by name; a one-joint reader does not find its unsuffixed joints.
    order = [4, 0, 5, 1, 3, 2]
    other = JointState(name=[msg.name[i] for i in order],
                       position=[msg.position[i] for i in order],
                       velocity=[msg.velocity[i] for i in order])
    assert joint_state_to_arrays(other, 2)[0] == x2
    with pytest.raises(MessageError) as info:
        joint_state_to_arrays(msg)
    assert info.value.reason == 'missing_joint'
    u = (1.0, -2.0, 3.0, -4.0)
    assert command_from_msg(voltages_msg(u), 2) == u
    for data, reason, text in (([1.0, 2.0], 'wrong_length',
                                'expected [u_m_1, u_k_1, u_m_2, u_k_2], got 2 values'),
                               ([1.0, 2.0, math.inf, 0.0], 'non_finite', 'inf')):
        with pytest.raises(MessageError) as info:
            command_from_msg(Float64MultiArray(data=data), 2)
        assert info.value.reason == reason and text in str(info.value)


def test_signals_carry_their_labels():
    values = np.arange(len(contract.PPC_SIGNAL_LABELS), dtype=float)
    msg = signals_msg(values)
    assert msg.layout.dim[0].size == len(values)
    decoded = signals_from_msg(msg)
    assert list(decoded) == list(contract.PPC_SIGNAL_LABELS)
    assert decoded['e_v_theta'] == contract.PPC_SIGNAL_INDEX['e_v_theta']


def test_qos_state_and_command_are_reliable_depth_one():
    for profile in (qos.STATE_QOS, qos.COMMAND_QOS):
        assert profile.reliability == ReliabilityPolicy.RELIABLE and profile.depth == 1
        assert profile.durability == DurabilityPolicy.VOLATILE
    # Any default rclpy publisher (reliable, volatile, depth 10) matches the reference QoS.
    assert qos.REFERENCE_QOS.durability == DurabilityPolicy.VOLATILE


def _endpoint(durability):
    return SimpleNamespace(qos_profile=SimpleNamespace(durability=durability), node_name='n')


def test_matched_readers_waits_until_the_publisher_is_matched_with_every_shown_reader():
    volatile, latched = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
    shown, matched = [], [0]
    node = SimpleNamespace(get_subscriptions_info_by_topic=lambda topic: list(shown))
    pub = SimpleNamespace(topic_name='/vsj/reference', qos_profile=qos.REFERENCE_QOS,
                          get_subscription_count=lambda: matched[0])
    assert qos.matched_readers(node, pub) == []
    shown.append(_endpoint(volatile))          # in the graph, not yet matched
    assert qos.matched_readers(node, pub) is None
    matched[0] = 1
    assert qos.matched_readers(node, pub) == shown
    shown.append(_endpoint(latched))           # cannot match a volatile publisher
    assert qos.matched_readers(node, pub) == shown
    shown.append(_endpoint(volatile))
    assert qos.matched_readers(node, pub) is None


def test_a_message_published_once_matched_readers_shows_a_new_subscription_arrives():
    """Across two participants (two Contexts): each of 5 new subscriptions gets the one
    message published when matched_readers first shows it."""
    with ros_executor() as (pub_exec, pub_ctx), ros_executor() as (sub_exec, sub_ctx):
        pub_node = Node('matched_pub', context=pub_ctx)
        sub_node = Node('matched_sub', context=sub_ctx)
        pub_exec.add_node(pub_node)
        sub_exec.add_node(sub_node)
        pub = pub_node.create_publisher(JointTrajectory, '/vsj_test/matched', qos.REFERENCE_QOS)
        for k in range(5):
            got = []
            sub = sub_node.create_subscription(JointTrajectory, '/vsj_test/matched',
                                               got.append, qos.REFERENCE_QOS)
            gids = {bytes(i.endpoint_gid) for i in
                    sub_node.get_subscriptions_info_by_topic('/vsj_test/matched')}

            def shown():
                sub_exec.spin_once(timeout_sec=0.0)
                readers = qos.matched_readers(pub_node, pub)
                return readers is not None and gids <= {bytes(i.endpoint_gid) for i in readers}

            assert spin_until(pub_exec, shown, 10.0), k
            pub.publish(JointTrajectory(joint_names=[f'round_{k}']))
            assert spin_until(sub_exec, lambda: got, 10.0), k
            assert list(got[0].joint_names) == [f'round_{k}']
            sub_node.destroy_subscription(sub)


def test_stiffness_map_and_exact_inverse():
    assert contract.stiffness(2.15) == pytest.approx(169.806, abs=1e-3)
    assert contract.stiffness(2.3) == pytest.approx(595.125, abs=1e-3)
    theta = np.linspace(0.05, 2.49, 200)
    np.testing.assert_allclose(contract.theta_k_from_stiffness(contract.stiffness(theta)),
                               theta, rtol=1e-13)
    # 200 Nm/rad (the paper's stated x(0) stiffness): s = sqrt(200/K_E) = 1000/0.9, so
    # theta_k = s Delta / (1 + s n) = 50/23 rad, not the 2.15 rad of x(0)
    # (docs/findings.md#stiffness-at-x0).
    assert contract.theta_k_from_stiffness(200.0) == pytest.approx(50.0 / 23.0, rel=1e-12)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            contract.theta_k_from_stiffness(bad)


def test_bag_typestore_reads_what_rclpy_serializes():
    """Standard types on the wire: rosbags (Jazzy store) decodes rclpy's CDR bytes."""
    ts = bag.typestore()
    raw = serialize_message(joint_state_msg(X, EFF, 5_000_000))
    decoded = ts.deserialize_cdr(raw, contract.TOPIC_TYPES[contract.TOPIC_JOINT_STATES])
    assert list(decoded.name) == list(contract.JOINT_NAMES)
    np.testing.assert_array_equal(decoded.position, [X[0], X[2], X[4]])
    assert decoded.header.stamp.nanosec == 5_000_000
    for topic, msgtype in contract.TOPIC_TYPES.items():
        assert msgtype in ts.types, topic
    raw = serialize_message(signals_msg(np.ones(len(contract.PPC_SIGNAL_LABELS))))
    decoded = ts.deserialize_cdr(raw, 'std_msgs/msg/Float64MultiArray')
    assert decoded.layout.dim[0].label.split(',') == list(contract.PPC_SIGNAL_LABELS)

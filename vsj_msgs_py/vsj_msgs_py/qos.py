"""QoS profiles of the contract topics, in one place.

State and command: RELIABLE, KEEP_LAST depth 1, VOLATILE.
  * reliable: in lockstep a lost state or command stalls the loop until the simulator's
    0.5 s republish; reliability makes every step's exchange arrive;
  * depth 1: a controller must act on the newest state only. In real time a deeper queue
    would let stale states pile up behind a slow callback (latency grows without bound);
    in lockstep there is never more than one sample in flight, so depth 1 loses nothing.
Reference: RELIABLE, depth 10, VOLATILE -- the rclpy default, so a reference published with
  `create_publisher(JointTrajectory, topic, 10)` from any node matches.
Signals: RELIABLE, depth 100 so a recorder that lags briefly still gets every step.
Clock: RELIABLE depth 1 (compatible with rclpy's best-effort /clock subscription).
Command timing: as the signals (one message per command, for recorders).

`TOPIC_QOS` maps each contract topic to its profile; `contract_publisher` and
`contract_subscription` create a node's endpoints on a contract topic with it (a per-joint
topic of N joints, /vsj/stiffness_i, with the profile of its one-joint topic).
`matched_readers` tells a publisher of a one-shot volatile message (the reference) when the
subscriptions the graph shows can receive it.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vsj_msgs_py import contract


def _reliable(depth):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


STATE_QOS = _reliable(1)
COMMAND_QOS = _reliable(1)
STIFFNESS_QOS = STATE_QOS
REFERENCE_QOS = _reliable(10)
SIGNALS_QOS = _reliable(100)
DISTURBANCE_QOS = REFERENCE_QOS
DIAGNOSTICS_QOS = _reliable(10)
CLOCK_QOS = _reliable(1)
COMMAND_TIMING_QOS = SIGNALS_QOS

# The profile each contract topic is published with (what a recorder reports as offered).
TOPIC_QOS = {
    contract.TOPIC_JOINT_STATES: STATE_QOS,
    contract.TOPIC_STIFFNESS: STIFFNESS_QOS,
    contract.TOPIC_VOLTAGE_COMMAND: COMMAND_QOS,
    contract.TOPIC_REFERENCE: REFERENCE_QOS,
    contract.TOPIC_PPC_SIGNALS: SIGNALS_QOS,
    contract.TOPIC_DIAGNOSTICS: DIAGNOSTICS_QOS,
    contract.TOPIC_CLOCK: CLOCK_QOS,
    contract.TOPIC_DISTURBANCE: DISTURBANCE_QOS,
    contract.TOPIC_COMMAND_TIMING: COMMAND_TIMING_QOS,
}


def _name(topic, joint):
    return topic if joint is None else contract.joint_topic(topic, *joint)


def contract_publisher(node, msg_type, topic, joint=None):
    """node.create_publisher(msg_type, topic) with the topic's profile (TOPIC_QOS); `joint`
    = (i, n): the per-joint topic of joint i of n joints (contract.joint_topic) instead."""
    return node.create_publisher(msg_type, _name(topic, joint), TOPIC_QOS[topic])


def contract_subscription(node, msg_type, topic, callback, joint=None, **kwargs):
    """node.create_subscription(msg_type, topic, callback) with the topic's profile
    (TOPIC_QOS); `joint` as for `contract_publisher`; `kwargs` are passed on (e.g. raw=True)."""
    return node.create_subscription(msg_type, _name(topic, joint), callback, TOPIC_QOS[topic],
                                    **kwargs)


def matched_readers(node, publisher):
    """The subscriptions to `publisher`'s topic that the graph shows (a list of
    TopicEndpointInfo), once `publisher` is matched with every one of them that can match;
    None before.

    The graph shows a new subscription before the publisher is matched with it (by 0.13-0.48
    ms on an idle 2-core VM, up to 334 ms with both cores busy), and a volatile message
    published in between can miss it (here it came late, 1.6-2.4 s, in 7 of 16 trials). A
    subscription asking for transient_local durability never matches a volatile publisher
    and is not waited for.
    """
    infos = node.get_subscriptions_info_by_topic(publisher.topic_name)
    volatile = publisher.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
    can_match = [i for i in infos
                 if not (volatile and i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)]
    if publisher.get_subscription_count() < len(can_match):
        return None
    return infos

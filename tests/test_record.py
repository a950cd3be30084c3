"""`vsj-record`: bags of a closed loop read back with rosbags, signals, SIGKILL recovery, errors."""
import contextlib
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosReliability
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String

from rosutil import ros_executor, spin_until
from vsj_bringup.harness import closed_loop
from vsj_bringup.procs import bin_path
from vsj_bringup.record import BagRecorder, RecorderError, main, rosbags_qos
from vsj_msgs_py import bag, contract, qos
from vsj_msgs_py.views import joint_state_msg, signals_msg, stamp_to_ns
from vsj_sim_ros.model import PAPER_INITIAL_STATE

RECORD = bin_path('vsj-record')
# Publisher QoS of the tests: a sample is kept until delivered (no depth-1 overwrite).
BURST_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
X0 = PAPER_INITIAL_STATE


def read_bag(path, topics=None):
    """{topic: [deserialized messages]} and {topic: connection} of a bag."""
    with AnyReader([path], default_typestore=bag.typestore()) as reader:
        conns = {c.topic: c for c in reader.connections}
        msgs = {t: [] for t in conns}
        for conn, _, raw in reader.messages([c for c in reader.connections
                                             if topics is None or c.topic in topics]):
            msgs[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    return msgs, conns


def test_closed_loop_in_process_reads_back_with_anyreader(tmp_path):
    out = tmp_path / 'bag'
    with closed_loop(sim={'rate_hz': 1000.0}, ppc={}, reference_duration=0.5) as loop:
        rec = BagRecorder(out, context=loop.context)
        loop.executor.add_node(rec)
        # Every contract publisher has matched the recorder before the loop starts.
        assert loop.spin_until(lambda: loop.sim._pub_state.get_subscription_count() == 3
                               and loop.ppc._pub_sigs[0].get_subscription_count() == 2, 10.0)
        loop.run(seconds=0.5)
        loop.executor.remove_node(loop.ppc)        # lockstep halts: nothing new to record
        rec.drain(loop.executor)
        run = loop.result()
        offers = {t: loop.recorder.get_publishers_info_by_topic(t) for t in contract.TOPIC_TYPES}
        loop.executor.add_node(loop.ppc)           # destroyed with the harness
        counts = dict(rec.counts)
        rec.close()
    msgs, conns = read_bag(out)
    assert set(conns) == set(contract.TOPIC_TYPES)
    for topic, conn in conns.items():
        assert conn.msgtype == contract.TOPIC_TYPES[topic]
        assert conn.msgcount == counts[topic] == len(msgs[topic])
        assert conn.ext.offered_qos_profiles == [rosbags_qos(qos.TOPIC_QOS[topic])]
        for info in offers[topic]:                  # the mirror says what the rmw reports
            got = conn.ext.offered_qos_profiles[0]
            assert (got.reliability.value, got.durability.value, got.liveliness.value) == (
                info.qos_profile.reliability.value, info.qos_profile.durability.value,
                info.qos_profile.liveliness.value)
            assert got.deadline == (info.qos_profile.deadline.nanoseconds // 10**9,
                                    info.qos_profile.deadline.nanoseconds % 10**9)
            assert conn.digest == str(info.topic_type_hash)
    # What went over the wire is what is in the bag, bit for bit.
    states = msgs[contract.TOPIC_JOINT_STATES]
    stamps = sorted({stamp_to_ns(m.header.stamp) for m in states})
    np.testing.assert_array_equal(np.array(stamps) * 1e-9, run.t)
    np.testing.assert_array_equal([m.data for m in msgs[contract.TOPIC_PPC_SIGNALS]],
                                  run.signal_array)
    assert len(msgs[contract.TOPIC_VOLTAGE_COMMAND]) == len(run.u) >= 500
    meta = (out / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'history: keep_last' in meta
    assert 'vsj_record.receive_clock: system' in meta


def test_topic_outside_the_contract_is_recorded_with_its_graph_type_and_qos(tmp_path):
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    with ros_executor() as (executor, context):
        talker = Node('talker', context=context)
        pub = talker.create_publisher(String, '/vsj_test/chatter', best_effort)
        rec = BagRecorder(tmp_path / 'bag', topics=['/vsj_test/chatter'], context=context)
        executor.add_node(talker)
        executor.add_node(rec)

        def received():
            pub.publish(String(data='hello'))
            return rec.counts.get('/vsj_test/chatter', 0) >= 3
        assert spin_until(executor, received, 10.0)
        rec.close()
    msgs, conns = read_bag(tmp_path / 'bag')
    conn = conns['/vsj_test/chatter']
    assert conn.msgtype == 'std_msgs/msg/String' and msgs['/vsj_test/chatter'][0].data == 'hello'
    assert conn.ext.offered_qos_profiles[0].reliability == QosReliability.BEST_EFFORT


def test_use_sim_time_stamps_messages_with_the_ros_clock(tmp_path):
    with ros_executor() as (executor, context):
        sim = Node('fake_sim', context=context)
        clock_pub = sim.create_publisher(Clock, contract.TOPIC_CLOCK, qos.CLOCK_QOS)
        state_pub = sim.create_publisher(JointState, contract.TOPIC_JOINT_STATES, BURST_QOS)
        rec = BagRecorder(tmp_path / 'bag', topics=[contract.TOPIC_JOINT_STATES],
                          context=context,
                          parameter_overrides=[Parameter('use_sim_time', value=True)])
        executor.add_node(sim)
        executor.add_node(rec)
        clock_msg = Clock()
        clock_msg.clock.sec = 42

        def recorded():
            clock_pub.publish(clock_msg)
            if rec.get_clock().now().nanoseconds == 42 * 10**9:
                state_pub.publish(joint_state_msg(X0, (0.0,) * 3, 7))
            return rec.counts[contract.TOPIC_JOINT_STATES] >= 1
        assert spin_until(executor, recorded, 10.0)
        rec.close()
    with AnyReader([tmp_path / 'bag'], default_typestore=bag.typestore()) as reader:
        assert [ts for _, ts, _ in reader.messages()][0] == 42 * 10**9
    assert 'vsj_record.receive_clock: ros' in (tmp_path / 'bag' / 'metadata.yaml').read_text()


class WirePublisher(Node):
    """Publishes contract-sized joint states and signals (stamp = wall time of publication)."""

    def __init__(self, context, qos_profile=BURST_QOS):
        super().__init__('wire_publisher', context=context)
        self.state = self.create_publisher(JointState, contract.TOPIC_JOINT_STATES, qos_profile)
        self.stiffness = self.create_publisher(Float64, contract.TOPIC_STIFFNESS, qos_profile)
        self.signals = self.create_publisher(Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                                             qos_profile)
        self._sig = signals_msg(np.zeros(len(contract.PPC_SIGNAL_LABELS)))
        self._stiff = Float64(data=169.8)
        self.stamps = []                  # [ns] of every state published, in order

    def matched(self):
        return all(p.get_subscription_count() > 0
                   for p in (self.state, self.stiffness, self.signals))

    def publish_step(self):
        stamp = time.time_ns()
        self._sig.data[0] = stamp * 1e-9
        self.state.publish(joint_state_msg(X0, (0.0,) * 3, stamp))
        self.stiffness.publish(self._stiff)
        self.signals.publish(self._sig)
        self.stamps.append(stamp)


def start_recorder(out, *extra):
    return subprocess.Popen([RECORD, '-o', str(out), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@contextlib.contextmanager
def recording_wire(out, storage):
    """A vsj-record process writing `out` in `storage` and a WirePublisher whose every
    publisher the recorder has acked; yields (process, executor, wire). The recorder is
    killed on the way out if it is still running."""
    proc = start_recorder(out, '--storage', storage)
    try:
        with ros_executor() as (executor, context):
            wire = WirePublisher(context)
            executor.add_node(wire)
            assert spin_until(executor, wire.matched, 20.0)
            wire.publish_step()                 # acked: the recorder's readers know us
            for pub in (wire.state, wire.stiffness, wire.signals):
                assert pub.wait_for_all_acked()
            yield proc, executor, wire
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def stop(proc, sig, timeout=30.0):
    """Send `sig`, wait; returns (exit code, stdout, stderr)."""
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:               # a stuck recorder must not hang the run
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


@pytest.mark.parametrize('sig,storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')])
def test_sigint_and_sigterm_lose_nothing(tmp_path, sig, storage, capsys):
    """1 kHz contract traffic, then the signal right after the last message: all in the bag."""
    out = tmp_path / 'bag'
    with recording_wire(out, storage) as (proc, executor, wire):
        timer = wire.create_timer(0.001, wire.publish_step)
        start = time.monotonic()
        spin_until(executor, lambda: time.monotonic() - start >= 0.5, 5.0)
        timer.cancel()
        rc, stdout, stderr = stop(proc, sig)         # at once: the last steps are in flight
    assert rc == 0, stderr
    msgs, conns = read_bag(out, {contract.TOPIC_JOINT_STATES})
    n = len(wire.stamps)
    for topic in (contract.TOPIC_JOINT_STATES, contract.TOPIC_STIFFNESS,
                  contract.TOPIC_PPC_SIGNALS):
        assert conns[topic].msgcount == n, topic
    assert [stamp_to_ns(m.header.stamp) for m in msgs[contract.TOPIC_JOINT_STATES]] == \
        wire.stamps
    with capsys.disabled():
        print(f'\n{storage} {sig.name}: {3 * n} messages published, all recorded; '
              f'{stdout.strip()}')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_loses_at_most_the_last_second_and_recover_restores_the_bag(tmp_path, storage,
                                                                           capsys):
    """1 kHz contract traffic for 2.5 s, SIGKILL, `--recover`: what is lost is the tail."""
    out = tmp_path / 'bag'
    with recording_wire(out, storage) as (proc, executor, wire):
        wire.create_timer(0.001, wire.publish_step)
        start = time.monotonic()
        spin_until(executor, lambda: time.monotonic() - start >= 2.5, 10.0)
        t_kill = time.time_ns()
        proc.kill()
        proc.wait(timeout=10)
    assert not (out / 'metadata.yaml').exists()
    with pytest.raises(FileNotFoundError):
        read_bag(out)
    assert main(['--recover', str(out)]) == 0
    suffix = '.mcap' if storage == 'mcap' else '.db3'
    assert (out / f'bag{suffix}.damaged').exists()
    msgs, conns = read_bag(out, {contract.TOPIC_JOINT_STATES})
    got = [stamp_to_ns(m.header.stamp) for m in msgs[contract.TOPIC_JOINT_STATES]]
    sent = wire.stamps
    assert got == sent[:len(got)]                   # all but a tail
    lost_s = (t_kill - got[-1]) * 1e-9
    assert lost_s <= 1.0
    assert conns[contract.TOPIC_PPC_SIGNALS].msgcount >= len(got) - 1
    assert main(['--recover', str(out)]) == 2       # complete now: refused
    with capsys.disabled():
        print(f'\n{storage} SIGKILL: {len(sent)} states sent in 2.5 s, {len(got)} recovered, '
              f'lost tail {lost_s:.3f} s ({len(sent) - len(got)} states)')


def test_existing_output_is_refused_and_left_untouched(tmp_path):
    out = tmp_path / 'bag'
    out.mkdir()
    (out / 'keep.txt').write_text('precious')
    res = subprocess.run([RECORD, '-o', str(out)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert str(out) in res.stderr and 'already exists' in res.stderr
    assert sorted(p.name for p in out.iterdir()) == ['keep.txt']
    with pytest.raises(RecorderError, match='already exists'):
        BagRecorder(out)                      # refused before any ROS resource is created


def test_unwritable_output_is_refused(tmp_path):
    parent = tmp_path / 'not_a_dir'
    parent.write_text('')
    res = subprocess.run([RECORD, '-o', str(parent / 'bag')], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert f'cannot create bag directory {parent / "bag"}' in res.stderr
    if os.geteuid() != 0:                     # root writes through permission bits
        ro = tmp_path / 'read_only'
        ro.mkdir(mode=0o500)
        res = subprocess.run([RECORD, '-o', str(ro / 'bag')], capture_output=True, text=True,
                             timeout=60)
        assert res.returncode == 2 and 'Permission denied' in res.stderr

"""Long references off the loop's path: the vectorized CDR reader (against rclpy's own
deserialization), the intake's hand-over, and a real-time loop taking an 11,001-point
reference mid-run."""
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsj_msgs_py import contract
from vsj_msgs_py.trajectory_cdr import trajectory_arrays_from_cdr
from vsj_msgs_py.views import MessageError, trajectory_from_msg, trajectory_msg
from vsj_ppc_ros.intake import ReferenceIntake

JOINTS = [contract.JOINT_LINK, contract.JOINT_STIFFNESS_MOTOR, contract.JOINT_STIFFNESS]


def _outcome(fn):
    try:
        return 'ok', fn()
    except MessageError as exc:
        return 'error', exc.reason, exc.detail


def _same(a, b):
    assert a[0] == b[0], (a, b)
    if a[0] == 'error':
        assert a[1:] == b[1:]
        return
    for x, y in zip(a[1], b[1]):
        if x is None or y is None or isinstance(x, np.ndarray):
            assert (x is None and y is None) or np.array_equal(x, y)
        else:
            assert x == y


def _random_msg(rng):
    m = JointTrajectory()
    m.header.frame_id = 'f' * int(rng.integers(0, 9))          # shifts every alignment
    m.header.stamp.sec = int(rng.integers(0, 100))
    m.header.stamp.nanosec = int(rng.integers(0, 10 ** 9))
    if rng.random() < 0.8:                                    # a valid pair, either order
        names = [JOINTS[0], JOINTS[int(rng.integers(1, 3))]]
        m.joint_names = names[::int(rng.choice([1, -1]))]
    else:
        m.joint_names = list(rng.choice(JOINTS + ['elbow'], int(rng.integers(1, 4)),
                                        replace=False))
    n = len(m.joint_names)
    uniform = rng.random() < 0.7
    lengths = [n, n if rng.random() < 0.5 else 0, int(rng.integers(0, 3)),
               int(rng.integers(0, 3))]
    points = []
    for k in range(int(rng.integers(0, 40))):
        L = list(lengths) if uniform else [
            n if rng.random() < 0.9 else int(rng.integers(0, 4)),
            int(rng.choice([0, n, 1])), int(rng.integers(0, 3)), int(rng.integers(0, 3))]
        values = rng.normal(size=L[0])
        if rng.random() < 0.02:
            values[:1] = np.nan
        points.append(JointTrajectoryPoint(
            positions=list(values), velocities=list(rng.normal(size=L[1])),
            accelerations=list(rng.normal(size=L[2])), effort=list(rng.normal(size=L[3])),
            time_from_start=Duration(sec=int(k // 3), nanosec=int(rng.integers(0, 10 ** 9)))))
    m.points = points
    return m


def test_cdr_reader_gives_what_rclpy_gives_on_random_trajectories():
    rng = np.random.default_rng(7)
    outcomes = {'ok': 0, 'error': 0}
    for _ in range(1500):
        raw = serialize_message(_random_msg(rng))
        ours = _outcome(lambda: trajectory_arrays_from_cdr(raw))
        theirs = _outcome(lambda: trajectory_from_msg(deserialize_message(raw, JointTrajectory)))
        _same(ours, theirs)
        outcomes[ours[0]] += 1
    assert outcomes['ok'] > 300 and outcomes['error'] > 300      # both paths exercised


def test_cdr_reader_on_a_long_reference_and_on_bytes_that_are_not_one():
    t = np.arange(11001) * 1e-3
    msg = trajectory_msg(t, 1 + 0.1745 * np.sin(t), 2.3 + 0 * t, 0.1745 * np.cos(t), 0 * t)
    raw = serialize_message(msg)
    _same(_outcome(lambda: trajectory_arrays_from_cdr(raw)),
          _outcome(lambda: trajectory_from_msg(msg)))
    stamp, names, times, pos, vel = trajectory_arrays_from_cdr(raw)
    assert pos.shape == (11001, 2) and vel.shape == (11001, 2)
    np.testing.assert_allclose(times, t, rtol=0, atol=1e-12)     # ns resolution of Duration
    for bad in (raw[:3], raw[:len(raw) // 2], b'\x07\x07\x00\x00' + raw[4:]):
        with pytest.raises(MessageError) as exc:
            trajectory_arrays_from_cdr(bad)
        assert exc.value.reason in ('truncated', 'encoding')


def test_intake_hands_results_and_exceptions_over_in_submission_order():
    release = threading.Event()

    def parse(raw):
        release.wait(5.0)
        if raw == b'bad':
            raise MessageError('empty', 'no points')
        return raw.upper()

    intake = ReferenceIntake(parse)
    try:
        for raw in (b'a', b'bad', b'c'):
            intake.submit(raw)
        assert intake.take() == [] and intake.in_flight == 3     # the worker is held
        release.set()
        got, deadline = [], time.monotonic() + 5.0
        while len(got) < 3 and time.monotonic() < deadline:
            got += intake.take()
            time.sleep(0.001)
        assert [g[0] for g in got] == [b'A', None, b'C']
        assert isinstance(got[1][1], MessageError) and got[1][1].reason == 'empty'
        assert intake.in_flight == 0
    finally:
        intake.close()


@pytest.mark.parametrize('layout', ['two-process', 'composed'])
def test_a_long_reference_mid_run_does_not_hold_the_real_time_loop(layout):
    """1 kHz real time, paper reference; at 2.5 s the same reference again as 10,001
    points at 1 kHz then 10 ms points. The controller's loop thread spends well under one
    period on it (CPU time, robust to this machine's scheduling); end to end, no state
    near its arrival waits for its command anywhere near the 87 ms that deserializing it
    on the loop's thread cost (this VM's own stalls reach tens of ms: the worst latency is
    reported, docs/performance.md)."""
    from vsj_bringup import rt_run

    res = rt_run.run(5.0, layout=layout, long_reference_at=2.5)
    res.pop('arrays')
    assert res['activated'], res['stderr_tail']
    assert res['ppc']['references'] == '2', res['stderr_tail']
    assert res['long_reference']['points'] > 10001
    cpu_us = float(res['ppc']['reference_loop_cpu_max_us'])
    assert 0.0 < cpu_us < 1000.0, res['ppc']
    # Below the 87 ms of the loop-thread deserialization with room for the VM's own stalls
    # (up to ~22 ms in 5-s runs on the 2-core EPYC VM; 10-14 ms on the Xeon).
    assert res['latency_us']['max'] < 50000.0, res['latency_us']

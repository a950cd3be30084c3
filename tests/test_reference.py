"""References: C1 Hermite trajectories, PCHIP, blends, profiles and the vsj-reference node."""
import math

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory

from rosutil import node_names, ros_executor, spin_until
from vsj_msgs_py import contract, qos
from vsj_msgs_py.views import trajectory_from_msg
from vsj_ppc_ros import profiles
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import (Blended, Trajectory, TrajectoryError, blend_duration,
                                   pchip_slopes, sample_points, sampled, smoothstep5,
                                   write_csv)
from vsj_ppc_ros.reference_node import PROFILES, VsjReferenceNode, build_message


def cubic(t):
    return np.column_stack([1 + 0.3 * t - 0.2 * t ** 2 + 0.05 * t ** 3, 2.2 + 0.01 * t ** 3])


def dcubic(t):
    return np.column_stack([0.3 - 0.4 * t + 0.15 * t ** 2, 0.03 * t ** 2])


def test_hermite_with_velocities_is_exact_for_cubics_and_holds_the_ends():
    knots = np.array([0.0, 0.3, 1.0, 1.1, 2.5])
    traj = Trajectory(10.0, knots, cubic(knots), dcubic(knots))
    t = np.linspace(0.0, 2.5, 997)
    np.testing.assert_allclose(traj.sample_array(10.0 + t), cubic(t), atol=1e-13)
    assert traj.sample(9.0) == tuple(cubic(np.array([0.0]))[0])       # before: first point
    assert traj.sample(99.0) == tuple(cubic(np.array([2.5]))[0])      # after: last point
    # Random-order sampling (the cursor falls back to bisection) gives the same values.
    rng = np.random.default_rng(0)
    tr = rng.uniform(0.0, 2.5, 200)
    np.testing.assert_allclose(traj.sample_array(10.0 + tr), cubic(tr), atol=1e-13)


def test_interpolation_is_c1_at_the_knots_and_pchip_does_not_overshoot():
    knots = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    pos = np.array([[0, 2.0], [0, 2.0], [1, 2.3], [1, 2.3], [0.5, 2.1]], dtype=float)
    traj = Trajectory(0.0, knots, pos)                 # no velocities: PCHIP slopes
    t = np.linspace(0, 4, 4001)
    y = traj.sample_array(t)
    assert y[:, 0].min() >= 0.0 - 1e-15 and y[:, 0].max() <= 1.0 + 1e-15   # no overshoot
    h = 1e-7
    for k in knots[1:-1]:                              # left and right slopes agree
        left = (np.array(traj.sample(k)) - traj.sample(k - h)) / h
        right = (np.array(traj.sample(k + h)) - traj.sample(k)) / h
        np.testing.assert_allclose(left, right, atol=1e-5)
    np.testing.assert_allclose(pchip_slopes(knots, pos)[1], [0.0, 0.0])   # flat plateaus


def test_a_long_trajectory_adds_no_object_per_point_for_the_cyclic_collector():
    """60,800 points (a 608 s reference every 10 ms): the per-step storage is a few flat
    lists of floats, not one list per point (those made a full collection on the loop's
    thread walk 60,800 objects: pauses of 10-20 ms), and it still samples the Hermite cubic
    exactly; `release` empties it."""
    import gc

    t = np.arange(60800) * 0.01
    pos = np.column_stack([t ** 3, -2.0 * t ** 3])
    vel = np.column_stack([3.0 * t ** 2, -6.0 * t ** 2])
    gc.collect()
    before = len(gc.get_objects())
    traj = Trajectory(0.0, t, pos, vel)
    assert len(gc.get_objects()) - before < 50
    for tau in (0.005, 123.456, 607.985):
        assert traj.sample(tau) == pytest.approx((tau ** 3, -2.0 * tau ** 3), rel=1e-12)
    traj.release()
    assert all(len(getattr(traj, k)) == 0 for k in ('_t', '_q', '_k', '_vq', '_vk'))


def test_trajectory_refusals():
    with pytest.raises(TrajectoryError, match='non_increasing_time'):
        Trajectory(0.0, [0.0, 1.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(TrajectoryError, match='non_finite'):
        Trajectory(0.0, [0.0, 1.0], [[0.0, math.nan], [0.0, 0.0]])
    with pytest.raises(TrajectoryError, match='empty'):
        Trajectory(0.0, [], np.zeros((0, 2)))


def test_sampled_paper_reference_is_reproduced_to_interpolation_accuracy():
    traj = sampled(paper_reference, 10.0, 1e-3)
    t = np.linspace(0.0, 10.0, 20011)
    q, tk = paper_reference(t)
    err = np.abs(traj.sample_array(t) - np.column_stack([q, tk])).max()
    assert err < 1e-9
    # The paper's theta_kd spans 2.15 .. 2.3 rad (170 .. 595 Nm/rad by eq 9).
    assert tk.min() == pytest.approx(2.15, abs=2e-3) and tk.max() == pytest.approx(2.3, abs=2e-3)


def test_blend_starts_at_the_old_value_and_ends_on_the_new_trajectory():
    new = Trajectory(0.0, [0.0], [[1.3, 2.2]])
    offset = (-0.29, -0.05)
    duration = blend_duration(offset, (0.5, 0.5))
    assert duration == pytest.approx(15 / 8 * 0.29 / 0.5)
    b = Blended(new, 2.0, offset, duration)
    assert b.sample(2.0) == pytest.approx((1.01, 2.15))
    assert b.sample(2.0 + duration) == pytest.approx((1.3, 2.2))
    t = np.linspace(2.0, 2.0 + duration, 2001)
    q = np.array([b.sample(tt)[0] for tt in t])
    assert np.max(np.abs(np.diff(q) / np.diff(t))) <= 0.5 * (1 + 1e-6)   # rate respected
    assert smoothstep5(0.5) == 0.5 and smoothstep5(-1.0) == 0.0 and smoothstep5(2.0) == 1.0


def test_profiles():
    t = np.linspace(0, 2, 5)
    np.testing.assert_allclose(profiles.sine(t, 1.0, 0.1, 0.5), 1 + 0.1 * np.sin(np.pi * t))
    step = profiles.smoothed_step(np.array([0.0, 1.0, 1.25, 1.5, 3.0]), 2.0, 0.2, 1.0, 0.5)
    np.testing.assert_allclose(step, [2.0, 2.0, 2.1, 2.2, 2.2])
    assert profiles.paper_reference(0.0)[1] == pytest.approx(2.150421, abs=1e-6)


def _values(**over):
    from vsj_ppc_ros.reference_node import REFERENCE_PARAM_SPECS
    v = {s.name: s.default for s in REFERENCE_PARAM_SPECS}
    v.update(over)
    return v


def test_reference_messages_for_each_profile_and_unit():
    msg = build_message(_values(profile='sine', **{'q.amplitude': 0.2, 'q.frequency_hz': 0.5,
                                                   'duration': 4.0}))
    _, names, times, pos, vel = trajectory_from_msg(msg)
    assert names == ['vsj_link', 'vsj_stiffness_motor'] and vel is not None
    np.testing.assert_allclose(pos[:, 0], 1 + 0.2 * np.sin(np.pi * times), atol=1e-12)
    np.testing.assert_allclose(vel[:, 0], 0.2 * np.pi * np.cos(np.pi * times), atol=1e-6)
    msg = build_message(_values(profile='step', units='stiffness',
                                **{'theta_k.offset': 200.0, 'theta_k.amplitude': 300.0}))
    _, names, times, pos, _ = trajectory_from_msg(msg)
    assert names == ['vsj_link', 'vsj_stiffness'] and pos[0, 1] == 200.0 and pos[-1, 1] == 500.0
    for bad in (_values(profile='constant', **{'theta_k.offset': 2.45}),
                _values(profile='sine', units='stiffness', **{'theta_k.offset': 2000.0,
                                                              'theta_k.amplitude': 1000.0,
                                                              'theta_k.frequency_hz': 1.0})):
        with pytest.raises(ValueError, match='actuator allows'):
            build_message(bad)


# The arm's profile is two joints' (tests/test_ppc_arm.py judges it with config/ppc_arm_2dof.yaml).
@pytest.mark.parametrize('profile', [p for p in PROFILES if p != 'arm'])
def test_every_profile_with_its_defaults_is_inside_the_default_envelope(profile, tmp_path):
    """What vsj-reference publishes with default parameters (the default profile is the
    paper's: 10 s every 1 ms; the file profile: the paper's reference written to a CSV) is
    taken by a controller with the default envelope, judged as the node judges it (the
    message's points and velocities, vsj_ppc_ros.envelope)."""
    extra = {}
    if profile == 'file':
        t = np.arange(10001) * 1e-3
        write_csv(tmp_path / 'paper.csv', t, *sample_points(paper_reference, t))
        extra = {'file': str(tmp_path / 'paper.csv')}
    _, names, times, pos, vel = trajectory_from_msg(build_message(_values(profile=profile,
                                                                          **extra)))
    assert names == [contract.JOINT_LINK, contract.JOINT_STIFFNESS_MOTOR]
    assert Envelope().check_trajectory(Trajectory(0.0, times, pos, vel)) == []
    if profile == 'paper':
        assert len(times) == 10001 and times[1] == pytest.approx(1e-3)


def test_reference_node_publishes_once_its_controller_is_matched():
    with ros_executor() as (executor, context):
        got, early = [], []
        listener = Node('ref_listener', context=context)
        other = Node('some_recorder', context=context)
        other.create_subscription(JointTrajectory, contract.TOPIC_REFERENCE, early.append,
                                  qos.REFERENCE_QOS)
        ref = VsjReferenceNode(context=context, parameter_overrides=[
            Parameter('profile', value='constant'), Parameter('q.offset', value=0.8),
            Parameter('wait_for_node', value='ref_listener')])
        executor.add_node(ref)
        executor.add_node(other)
        # Another subscriber (a recorder, say) does not get the only copy.
        assert not spin_until(executor, lambda: ref.published, 0.5)
        listener.create_subscription(JointTrajectory, contract.TOPIC_REFERENCE, got.append,
                                     qos.REFERENCE_QOS)
        executor.add_node(listener)
        assert spin_until(executor, lambda: got, 5.0)
        _, _, _, pos, _ = trajectory_from_msg(got[0])
        assert pos[0].tolist() == [0.8, 2.15] and got[0].header.stamp.sec == 0
        assert spin_until(executor, lambda: len(early) == 1, 5.0)   # it got that one copy


def test_pchip_slopes_are_scipys_pchip_at_the_knots():
    from scipy.interpolate import PchipInterpolator
    rng = np.random.default_rng(3)
    for k in (2, 3, 4, 7, 60):
        t = np.cumsum(rng.uniform(0.01, 1.0, k))
        y = np.cumsum(rng.normal(size=(k, 2)), axis=0)
        y[k // 2] = y[k // 2 - 1]                          # a flat segment too
        expected = PchipInterpolator(t, y, axis=0).derivative()(t)
        np.testing.assert_allclose(pchip_slopes(t, y), expected, rtol=1e-12, atol=1e-12)


def test_file_profile_publishes_the_csv_points(tmp_path):
    t = np.arange(301) * 0.01
    pos, vel = sample_points(paper_reference, t)
    write_csv(tmp_path / 'ref.csv', t, pos, vel)
    with ros_executor() as (executor, context):
        got = []
        listener = Node('ref_listener', context=context)
        listener.create_subscription(JointTrajectory, contract.TOPIC_REFERENCE, got.append,
                                     qos.REFERENCE_QOS)
        ref = VsjReferenceNode(context=context, parameter_overrides=[
            Parameter('profile', value='file'), Parameter('file', value=str(tmp_path / 'ref.csv')),
            Parameter('wait_for_node', value='ref_listener')])
        executor.add_node(ref)
        executor.add_node(listener)
        assert spin_until(executor, lambda: got, 5.0)
        assert ref.get_parameter('file').value == str(tmp_path / 'ref.csv')
    _, names, times, p, v = trajectory_from_msg(got[0])
    assert names == [contract.JOINT_LINK, contract.JOINT_STIFFNESS_MOTOR]
    np.testing.assert_allclose(times, t, atol=1e-9)          # Duration: integer ns
    assert np.array_equal(p, pos) and np.array_equal(v, vel)
    assert got[0].header.stamp.sec == 0 and got[0].header.stamp.nanosec == 0


@pytest.mark.parametrize('content, override, fragment', [
    (None, {}, "parameter file = '' refused"),
    (None, {'file': 'MISSING'}, 'unreadable'),
    ('t,q_d,theta_kd\n0,1.0,2.2\n0.5,x,2.2\n', {}, 'ref.csv:3: column 2 (q_d)'),
    ('t,q_d,theta_kd\n0,1.0,2.2\n1.0,1.0,2.45\n', {}, 'the actuator allows'),
    ('t,q_d,theta_kd\n0,1.0,2.2\n', {'units': 'stiffness'}, "parameter units = 'stiffness'"),
])
def test_file_profile_refuses_a_missing_or_bad_file_naming_parameter_and_value(
        tmp_path, content, override, fragment):
    path = tmp_path / 'ref.csv'
    if content is not None:
        path.write_text(content)
    values = {'file': str(path) if content is not None else ''}
    values.update({k: (str(tmp_path / 'missing.csv') if v == 'MISSING' else v)
                   for k, v in override.items()})
    with ros_executor() as (executor, context):
        with pytest.raises(ValueError) as err:
            VsjReferenceNode(context=context, parameter_overrides=[
                Parameter('profile', value='file')] + [Parameter(k, value=v)
                                                       for k, v in values.items()])
        assert 'vsj_reference' not in node_names(context)   # a refused start leaves no node
    text = str(err.value)
    assert fragment in text
    name = 'units' if 'units' in override else 'file'
    assert f'parameter {name} = {values[name]!r}' in text

"""vsj-live and vsj-loop with N >= 2 joints (the two-joint arm).

The pure conversions of `vsj_bringup.live_fields` for the arm against values derived by hand
(the arm in the x-z plane, hanging along -z at q = 0, a body at absolute angle a pointing
along (-sin a, 0, -cos a)), malformed N-joint input refused by reason, the options refused,
the arm's Foxglove layout; then, in-process, a LiveNode with `joints=2` beside a two-joint
vsj-sim, read by a Foxglove WebSocket client (the scene and the transforms decoded from
their protobuf bytes); and `vsj-loop` with the arm's configs in lockstep as a process.
"""
import json
import math
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from rosutil import ros_executor, spin_until
from test_live import FoxgloveClient, needs_foxglove
from vsj_bringup import live
from vsj_bringup.harness import ReferencePublisher
from vsj_bringup.procs import stop
from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import close_executor, make_executor
from vsj_msgs_py.views import joint_state_msg, signals_from_msg
from vsj_ppc_ros import reference_node
from vsj_sim_ros import arm
from vsj_sim_ros.sim_node import VsjSimNode

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
ARM_LAYOUT = CONFIG / 'foxglove_layout_arm.json'
N = 2
NAMES = ['vsj_link_1', 'vsj_motor_1', 'vsj_stiffness_motor_1',
         'vsj_link_2', 'vsj_motor_2', 'vsj_stiffness_motor_2']
L1, L2 = 0.4, 0.3                    # [m] config/arm_2dof.yaml
S3 = math.sqrt(3.0)



def _json_ok(d):
    """The dict serializes as strict JSON (no NaN / inf), as Foxglove parses it."""
    return json.loads(json.dumps(d, allow_nan=False)) == d


def _angle_y(quat):
    """The angle [rad] of a rotation about y given as a quaternion {x, y, z, w}."""
    assert quat['x'] == 0.0 and quat['z'] == 0.0
    return 2.0 * math.atan2(quat['y'], quat['w'])


def _xyz(v):
    return np.array([v['x'], v['y'], v['z']])


# --- pure conversions ----------------------------------------------------------------------
def test_defaults_and_channel_names():
    assert live.ARM_LINK_LENGTHS_M == (L1, L2)
    assert live.default_link_lengths(2) == (L1, L2)
    assert live.default_link_lengths(1) is None and live.default_link_lengths(3) is None
    assert live.channel_names(1) == live.CHANNELS
    assert live.schemas(1) is live.SCHEMAS
    assert live.channel_names(2) == (
        '/vsj/joint_states', '/vsj/stiffness_1', '/vsj/stiffness_2', '/vsj/voltage_command',
        '/vsj/reference', '/vsj/reference/desired_1', '/vsj/reference/desired_2',
        '/vsj/ppc/signals_named_1', '/vsj/ppc/signals_named_2', '/vsj/live/tf',
        '/vsj/live/scene', '/vsj/live/status')
    assert live.joint_channel(live.CH_SIGNALS, 2, 2) == '/vsj/ppc/signals_named_2'
    assert live.joint_channel(live.CH_STIFFNESS, 1, 1) == live.CH_STIFFNESS
    with pytest.raises(ValueError):
        live.joint_channel(live.CH_JOINT_STATES, 1, 2)
    with pytest.raises(ValueError):
        live.joint_channel(live.CH_SIGNALS, 3, 2)
    # Every channel but the two protobuf ones has a JSON schema.
    two = live.schemas(2)
    assert set(two) == set(live.channel_names(2)) - {live.CH_TF, live.CH_SCENE}
    assert two['/vsj/ppc/signals_named_2'] == live.SCHEMAS[live.CH_SIGNALS]
    assert two[live.CH_JOINT_STATES]['title'] == 'vsj.ArmJointState'
    assert live.effort_field_names(2) == ('tau_E_1', 'tau_m_1', 'tau_k_1',
                                          'tau_E_2', 'tau_m_2', 'tau_k_2')


def test_joint_state_fields_of_two_joints_by_name_in_any_order():
    # Wire order permuted: joint 2 first, each joint's names reversed; one effort NaN.
    x = {'vsj_link_1': (1.0, 0.1, 3.0), 'vsj_motor_1': (1.05, 0.2, 0.5),
         'vsj_stiffness_motor_1': (2.15, 0.3, 0.01),
         'vsj_link_2': (0.5, -0.1, 1.0), 'vsj_motor_2': (0.51, -0.2, math.nan),
         'vsj_stiffness_motor_2': (2.2, -0.3, 0.02)}
    names = NAMES[3:][::-1] + NAMES[:3][::-1]
    f = live.joint_state_fields(1_250_000_000, names, [x[j][0] for j in names],
                                [x[j][1] for j in names], [x[j][2] for j in names], n=2)
    assert f['t'] == 1.25 and f['header']['stamp'] == {'sec': 1, 'nsec': 250_000_000}
    assert f['name'] == NAMES
    assert f['position'] == [1.0, 1.05, 2.15, 0.5, 0.51, 2.2]
    assert f['velocity'] == [0.1, 0.2, 0.3, -0.1, -0.2, -0.3]
    assert f['effort'] == [3.0, 0.5, 0.01, 1.0, None, 0.02]
    assert (f['q_1'], f['dq_1'], f['theta_1'], f['dtheta_1'], f['theta_k_1'],
            f['dtheta_k_1']) == (1.0, 0.1, 1.05, 0.2, 2.15, 0.3)
    assert (f['q_2'], f['dq_2'], f['theta_2'], f['dtheta_2'], f['theta_k_2'],
            f['dtheta_k_2']) == (0.5, -0.1, 0.51, -0.2, 2.2, -0.3)
    assert (f['tau_E_1'], f['tau_m_2'], f['tau_k_2']) == (3.0, None, 0.02)
    assert 'q' not in f
    assert set(f) == set(live.schemas(2)[live.CH_JOINT_STATES]['properties'])
    assert _json_ok(f)
    assert live.joint_state_fields(0, NAMES, [0.0] * 6, [0.0] * 6, n=2)['effort'] == [None] * 6


ONE = list(contract.JOINT_NAMES)


@pytest.mark.parametrize('names, pos, vel, n, reason', [
    (ONE, [1.0, 1.0, 2.15], [0.0] * 3, 2, 'missing_joint'),       # a one-joint state
    (NAMES, [0.0] * 6, [0.0] * 6, 1, 'missing_joint'),            # an arm's state, one joint
    (NAMES[:5], [0.0] * 5, [0.0] * 5, 2, 'missing_joint'),        # joint 2's motor absent
    (NAMES[:5] + ['vsj_link_1'], [0.0] * 6, [0.0] * 6, 2, 'missing_joint'),   # duplicate
    (NAMES, [0.0] * 5, [0.0] * 6, 2, 'length_mismatch'),
    (NAMES, [0.0] * 6, [0.0] * 7, 2, 'length_mismatch'),
    (NAMES, [0.0] * 5 + [math.nan], [0.0] * 6, 2, 'non_finite'),
    (NAMES, [0.0] * 6, [0.0, math.inf] + [0.0] * 4, 2, 'non_finite'),
])
def test_joint_state_fields_refuses_malformed_two_joint_input(names, pos, vel, n, reason):
    with pytest.raises(live.ConversionError) as err:
        live.joint_state_fields(0, names, pos, vel, n=n)
    assert err.value.reason == reason


def test_command_fields_per_joint():
    f = live.command_fields([1.5, -2.0, 3.0, -4.5], n=2)
    assert f == {'data': [1.5, -2.0, 3.0, -4.5], 'u_m_1': 1.5, 'u_k_1': -2.0, 'u_m_2': 3.0,
                 'u_k_2': -4.5}
    assert set(f) == set(live.schemas(2)[live.CH_VOLTAGE_COMMAND]['properties'])
    for data, n, reason in (([1.0, 2.0], 2, 'wrong_length'), ([1.0] * 5, 2, 'wrong_length'),
                            ([1.0, 2.0, 3.0, 4.0], 1, 'wrong_length'),
                            ([1.0, 2.0, math.nan, 4.0], 2, 'non_finite')):
        with pytest.raises(live.ConversionError) as err:
            live.command_fields(data, n=n)
        assert err.value.reason == reason
    assert live.command_fields([1.0, 2.0]) == {'data': [1.0, 2.0], 'u_m': 1.0, 'u_k': 2.0}


@pytest.mark.parametrize('q, expected', [
    # Hanging: joint 2 at -l_1 z, the tip at -(l_1 + l_2) z.
    ((0.0, 0.0), [(0, 0, 0), (0, 0, -L1), (0, 0, -(L1 + L2))]),
    # Link 1 horizontal (towards -x), link 2 back to the downward vertical.
    ((math.pi / 2, -math.pi / 2), [(0, 0, 0), (-L1, 0, 0), (-L1, 0, -L2)]),
    # Link 1 horizontal, link 2 pointing up.
    ((math.pi / 2, math.pi / 2), [(0, 0, 0), (-L1, 0, 0), (-L1, 0, L2)]),
    # Upright and straight.
    ((math.pi, 0.0), [(0, 0, 0), (0, 0, L1), (0, 0, L1 + L2)]),
    # 30 deg, then link 2 at 90 deg absolute: joint 2 = l_1 (-1/2, 0, -sqrt(3)/2).
    ((math.pi / 6, math.pi / 3), [(0, 0, 0), (-L1 / 2, 0, -L1 * S3 / 2),
                                  (-L1 / 2 - L2, 0, -L1 * S3 / 2)]),
])
def test_arm_joint_positions_by_hand(q, expected):
    points = live.arm_joint_positions(q, (L1, L2))
    np.testing.assert_allclose(np.array(points), np.array(expected, dtype=float), rtol=0,
                               atol=1e-15)
    assert live.arm_link_angles(q) == [q[0], q[0] + q[1]]


def _world_poses(tf):
    """Every frame's origin [m] and angle about y [rad] in `world`, composing the chain."""
    by_child = {t['child_frame_id']: t for t in tf['transforms']}
    assert len(by_child) == len(tf['transforms']), 'a frame is published twice'

    def pose(frame):
        if frame == live.WORLD_FRAME:
            return np.zeros(3), 0.0
        t = by_child[frame]
        origin, angle = pose(t['parent_frame_id'])
        c, s = math.cos(angle), math.sin(angle)
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])     # about y
        return origin + rot @ _xyz(t['translation']), angle + _angle_y(t['rotation'])
    return {frame: pose(frame) for frame in by_child}


def test_arm_frames_are_chained_link_to_link():
    q, theta, theta_k = (math.pi / 2, -math.pi / 2), (math.pi / 2 + 0.1, -math.pi / 2), (2.1, 2.2)
    tf = live.arm_frame_transforms_fields(q, theta, theta_k, (L1, L2), 3_000_000_007)
    assert _json_ok(tf)
    parents = {t['child_frame_id']: t['parent_frame_id'] for t in tf['transforms']}
    assert parents == {'vsj_link_1': 'world', 'vsj_motor_1': 'world',
                       'vsj_stiffness_motor_1': 'world', 'vsj_link_2': 'vsj_link_1',
                       'vsj_motor_2': 'vsj_link_1', 'vsj_stiffness_motor_2': 'vsj_link_1',
                       'vsj_tip': 'vsj_link_2'}
    assert all(t['timestamp'] == {'sec': 3, 'nsec': 7} for t in tf['transforms'])
    poses = _world_poses(tf)
    expected = {  # origin [m], angle about y in world [rad], by hand
        'vsj_link_1': ((0, 0, 0), math.pi / 2),
        'vsj_motor_1': ((0, -0.25, 0), math.pi / 2 + 0.1),
        'vsj_stiffness_motor_1': ((0, 0.25, 0), 2.1),
        'vsj_link_2': ((-L1, 0, 0), 0.0),
        'vsj_motor_2': ((-L1, -0.25, 0), 0.0),                   # q_1 + theta_2
        'vsj_stiffness_motor_2': ((-L1, 0.25, 0), math.pi / 2 + 2.2),
        'vsj_tip': ((-L1, 0, -L2), 0.0)}
    for frame, (origin, angle) in expected.items():
        np.testing.assert_allclose(poses[frame][0], origin, rtol=0, atol=1e-15, err_msg=frame)
        assert math.isclose(poses[frame][1], angle, abs_tol=1e-12), frame


def test_arm_scene_by_hand():
    q, theta, theta_k = (math.pi / 2, -math.pi / 2), (math.pi / 2, -math.pi / 2), (2.1, 0.0)
    scene = live.arm_scene_fields(q, theta, theta_k, (L1, L2), 42)
    assert _json_ok(scene)
    ents = {e['id']: e for e in scene['entities']}
    assert list(ents) == ['vsj_motor_1', 'vsj_link_1', 'vsj_stiffness_motor_1',
                          'vsj_motor_2', 'vsj_link_2', 'vsj_stiffness_motor_2']
    a = live.ARM_LENGTH_M
    expected = {  # bar centre [m], bar length [m], bar angle in world [rad], hub [m]
        # link 1 horizontal towards -x: its centre half-way to joint 2 at (-l_1, 0, 0)
        'vsj_link_1': ((-L1 / 2, 0, 0), L1, math.pi / 2, (0, 0, 0)),
        # link 2 from joint 2 straight down
        'vsj_link_2': ((-L1, 0, -L2 / 2), L2, 0.0, (-L1, 0, 0)),
        # motors parallel to their links (theta_i = q_i)
        'vsj_motor_1': ((-a / 2, -0.25, 0), a, math.pi / 2, (0, -0.25, 0)),
        'vsj_motor_2': ((-L1, -0.25, -a / 2), a, 0.0, (-L1, -0.25, 0)),
        # joint 2's stiffness motor at 0 relative to link 1: along link 1, towards -x
        'vsj_stiffness_motor_2': ((-L1 - a / 2, 0.25, 0), a, math.pi / 2, (-L1, 0.25, 0)),
    }
    for eid, (centre, length, angle, hub) in expected.items():
        e = ents[eid]
        cube = e['cubes'][0]
        np.testing.assert_allclose(_xyz(cube['pose']['position']), centre, rtol=0, atol=1e-15,
                                   err_msg=eid)
        assert cube['size']['z'] == pytest.approx(length, abs=1e-15), eid
        assert math.isclose(_angle_y(cube['pose']['orientation']), angle, abs_tol=1e-12), eid
        np.testing.assert_allclose(_xyz(e['cylinders'][0]['pose']['position']), hub, rtol=0,
                                   atol=1e-15, err_msg=eid)
        assert e['frame_id'] == live.WORLD_FRAME and e['timestamp'] == {'sec': 0, 'nsec': 42}
    assert ents['vsj_link_2']['texts'][0]['text'] == 'q_2 = -1.571 rad'
    assert ents['vsj_stiffness_motor_1']['texts'][0]['text'] == 'theta_k_1 = +2.100 rad'
    # The tip of link 2's bar: centre + half its length along its direction = (-l_1, 0, -l_2).
    cube = ents['vsj_link_2']['cubes'][0]
    angle = _angle_y(cube['pose']['orientation'])
    tip = _xyz(cube['pose']['position']) + 0.5 * L2 * np.array([-math.sin(angle), 0.0,
                                                                -math.cos(angle)])
    np.testing.assert_allclose(tip, (-L1, 0, -L2), rtol=0, atol=1e-15)


def test_arm_geometry_refuses_mismatched_lengths():
    for args in (((0.1,), (0.1, 0.2), (2.1, 2.1), (L1, L2)),
                 ((0.1, 0.2), (0.1, 0.2), (2.1, 2.1), (L1,))):
        with pytest.raises(ValueError):
            live.arm_scene_fields(*args, 0)
        with pytest.raises(ValueError):
            live.arm_frame_transforms_fields(*args, 0)


@pytest.mark.parametrize('argv, text', [
    (['--joints', '0'], '--joints 0: an integer >= 1'),
    (['--joints', '-3'], '--joints -3: an integer >= 1'),
    (['--joints', '2', '--link-lengths', '0.4'], '--link-lengths 0.4: 2 lengths > 0 [m]'),
    (['--joints', '2', '--link-lengths', '0.4,0.3,0.2'], '--link-lengths 0.4,0.3,0.2: 2 '),
    (['--joints', '2', '--link-lengths', '0.4,0'], '--link-lengths 0.4,0: 2 lengths > 0'),
    (['--joints', '2', '--link-lengths', '0.4,-0.3'], '--link-lengths 0.4,-0.3: 2 lengths'),
    (['--joints', '2', '--link-lengths', '0.4,nan'], '--link-lengths 0.4,nan: 2 lengths'),
    (['--joints', '2', '--link-lengths', '0.4,x'], "--link-lengths '0.4,x': comma-separated"),
    (['--joints', '3'], '--link-lengths: required for --joints 3'),
    (['--link-lengths', '0.4'], '--link-lengths 0.4: for --joints >= 2 only'),
])
def test_cli_refuses_bad_arm_options(argv, text, capsys):
    assert live.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('vsj-live: ') and text in err, err


def test_check_options_returns_the_link_lengths():
    args = ('127.0.0.1', 0, 100.0, 2000)
    assert live.check_options(*args) is None
    assert live.check_options(*args, joints=2) == (L1, L2)
    assert live.check_options(*args, joints=3, link_lengths=(0.3, 0.2, 0.1)) == (0.3, 0.2, 0.1)
    assert live.parse_link_lengths('0.5,0.25') == (0.5, 0.25)
    assert live.parse_link_lengths(None) is None


def test_arm_layout_uses_the_two_joint_channels():
    layout = json.loads(ARM_LAYOUT.read_text())
    config = layout['configById']

    def ids(node):
        return [node] if isinstance(node, str) else ids(node['first']) + ids(node['second'])
    assert sorted(ids(layout['layout'])) == sorted(config)
    props = {ch: schema['properties'] for ch, schema in live.schemas(2).items()}
    paths = set()
    for panel_id, panel in config.items():
        for series in panel.get('paths', []):
            topic, _, field = series['value'].partition('.')
            assert field in props.get(topic, {}), f'{panel_id}: {series["value"]}'
            paths.add(series['value'])
    for i in (1, 2):
        assert {f'/vsj/joint_states.q_{i}', f'/vsj/joint_states.theta_k_{i}',
                f'/vsj/ppc/signals_named_{i}.e_q', f'/vsj/ppc/signals_named_{i}.rho_q',
                f'/vsj/voltage_command.u_m_{i}', f'/vsj/stiffness_{i}.data'} <= paths
    three_d = next(v for k, v in config.items() if k.startswith('3D!'))
    assert set(three_d['topics']) == {live.CH_SCENE, live.CH_TF}
    assert {f'frame:{f}' for f in NAMES} <= set(three_d['transforms'])


# --- a minimal protobuf reader for the scene and the transforms on the wire ----------------
def _varint(buf, i):
    value = shift = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def _pb(buf):
    """Protobuf bytes -> {field number: [values]} (varint int, fixed64 double, bytes)."""
    out, i = {}, 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from('<d', buf, i)[0]
            i += 8
        elif wire == 2:
            size, i = _varint(buf, i)
            value = bytes(buf[i:i + size])
            i += size
        elif wire == 5:
            value = struct.unpack_from('<f', buf, i)[0]
            i += 4
        else:
            raise ValueError(f'wire type {wire}')
        out.setdefault(number, []).append(value)
    return out


def _pb_vec(buf, names='xyz'):
    """foxglove.Vector3 / Quaternion bytes -> floats (proto3 leaves zeros out)."""
    f = _pb(buf)
    return [f.get(k + 1, [0.0])[0] for k in range(len(names))]


def _decode_scene(payload):
    """foxglove.SceneUpdate -> {entity id: (cube centre, cube angle about y, text)}."""
    out = {}
    for ent in _pb(payload)[2]:                       # entities
        e = _pb(ent)
        cube = _pb(e[8][0])                           # cubes[0]
        pose = _pb(cube[1][0])
        x, y, z, w = _pb_vec(pose[2][0], 'xyzw')
        assert x == 0.0 and z == 0.0
        text = _pb(e[13][0])[6][0].decode()           # texts[0].text
        out[e[3][0].decode()] = (np.array(_pb_vec(pose[1][0])), 2.0 * math.atan2(y, w), text)
    return out


def _decode_tf(payload):
    """foxglove.FrameTransforms -> {child: (parent, translation, angle about y)}."""
    out = {}
    for t in _pb(payload)[1]:
        f = _pb(t)
        x, y, z, w = _pb_vec(f[5][0], 'xyzw')
        out[f[3][0].decode()] = (f[2][0].decode(), np.array(_pb_vec(f[4][0])),
                                 2.0 * math.atan2(y, w))
    return out


@needs_foxglove
def test_protobuf_reader_reads_what_foxglove_encodes():
    _, _, messages = live.import_foxglove()
    q, theta, theta_k = (0.3, -0.2), (0.31, -0.19), (2.1, 2.2)
    scene = live.arm_scene_fields(q, theta, theta_k, (L1, L2), 5)
    tf = live.arm_frame_transforms_fields(q, theta, theta_k, (L1, L2), 5)
    decoded = _decode_scene(live.scene_update_message(scene, messages).encode())
    for e in scene['entities']:
        centre, angle, text = decoded[e['id']]
        cube = e['cubes'][0]['pose']
        assert list(centre) == list(_xyz(cube['position']))
        assert math.isclose(angle, _angle_y(cube['orientation']), abs_tol=1e-15)
        assert text == e['texts'][0]['text']
    frames = _decode_tf(live.frame_transforms_message(tf, messages).encode())
    for t in tf['transforms']:
        parent, translation, angle = frames[t['child_frame_id']]
        assert parent == t['parent_frame_id']
        assert list(translation) == list(_xyz(t['translation']))
        assert math.isclose(angle, _angle_y(t['rotation']), abs_tol=1e-15)


# --- in-process: a LiveNode with joints 2 beside a two-joint vsj-sim ----------------------------
@needs_foxglove
def test_live_node_forwards_the_arms_states_scene_and_per_joint_topics():
    x0 = np.array(arm.ARM_INITIAL_STATE)        # held by the brake until a command
    q1, q2 = x0[0], x0[6]
    sigma = contract.stiffness(arm.ARM_INITIAL_THETA_K)
    u_eq = [float(v) for v in arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q,
                                                          arm.ARM_INITIAL_THETA_K)[1]]
    channels = live.channel_names(N)
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {
                'joints': N, 'mode': 'realtime', 'rate_hz': 100.0,
                'hold_until_command': True, 'command_timeout': 1.0}.items()])
        node = live.LiveNode(context=context, port=0, max_rate_hz=50.0, joints=N)
        feeder = Node('test_live_arm_feeder', context=context)
        pubs = {
            'state': qos.contract_publisher(feeder, JointState, contract.TOPIC_JOINT_STATES),
            'cmd': qos.contract_publisher(feeder, Float64MultiArray,
                                          contract.TOPIC_VOLTAGE_COMMAND),
            'sig2': feeder.create_publisher(
                Float64MultiArray, contract.joint_topic(contract.TOPIC_PPC_SIGNALS, 2, N),
                qos.SIGNALS_QOS)}
        for n in (sim, node, feeder):
            executor.add_node(n)
        assert node.joints == N and node.link_lengths == (L1, L2)
        with FoxgloveClient(node.port, channels) as client:
            assert spin_until(executor, lambda: client.error is not None
                              or client.subscribed >= set(channels), 10.0), client.error
            assert client.error is None
            assert client.channels[live.CH_JOINT_STATES]['schemaName'] == 'vsj.ArmJointState'
            assert json.loads(client.channels['/vsj/ppc/signals_named_2']['schema']) == \
                live.SCHEMAS[live.CH_SIGNALS]
            assert spin_until(executor, lambda: all(
                client.payloads(ch) for ch in (live.CH_JOINT_STATES, live.CH_SCENE, live.CH_TF,
                                               '/vsj/stiffness_1', '/vsj/stiffness_2')), 15.0), (
                node.status(), client.error)

            # --- joint states: both joints by name, as the simulator published them -------
            s = json.loads(client.payloads(live.CH_JOINT_STATES)[-1][1])
            assert s['name'] == NAMES
            for i in (1, 2):
                xi = x0[6 * (i - 1):6 * i]
                assert [s[f'{f}_{i}'] for f in contract.STATE_LABELS] == list(xi)
            assert s['position'] == list(x0[0::2])
            for i in (1, 2):
                assert json.loads(client.payloads(f'/vsj/stiffness_{i}')[-1][1])['data'] == \
                    pytest.approx(sigma, rel=1e-12)

            # --- the scene: both links, link 2 hanging from link 1's tip -----------------------
            scene = _decode_scene(client.payloads(live.CH_SCENE)[-1][1])
            assert set(scene) == set(NAMES)
            d1 = np.array([-math.sin(q1), 0.0, -math.cos(q1)])
            d12 = np.array([-math.sin(q1 + q2), 0.0, -math.cos(q1 + q2)])
            joint2 = L1 * d1
            for eid, centre, angle in (('vsj_link_1', 0.5 * L1 * d1, q1),
                                       ('vsj_link_2', joint2 + 0.5 * L2 * d12, q1 + q2)):
                np.testing.assert_allclose(scene[eid][0], centre, rtol=0, atol=1e-12)
                assert math.isclose(scene[eid][1], angle, abs_tol=1e-12), eid
            assert scene['vsj_link_2'][2] == f'q_2 = {q2:+.3f} rad'
            # joint 2's motor hub sits at joint 2, offset along y
            assert scene['vsj_motor_2'][0][1] == -0.25
            tf = _decode_tf(client.payloads(live.CH_TF)[-1][1])
            assert tf['vsj_link_2'][0] == 'vsj_link_1' and tf['vsj_tip'][0] == 'vsj_link_2'
            np.testing.assert_allclose(tf['vsj_link_2'][1], (0.0, 0.0, -L1), atol=0)
            assert math.isclose(tf['vsj_link_2'][2], q2, abs_tol=1e-12)
            assert math.isclose(tf['vsj_link_1'][2], q1, abs_tol=1e-12)

            # --- joint 2's signals -> its own signals and desired channels -----------------
            sig = Float64MultiArray(data=[0.5, 0.01, 0.1, 0.45, 2.2])
            sig.layout.dim = [MultiArrayDimension(label='t,e_q,rho_q,q_d,theta_k_d', size=5)]
            assert spin_until(executor, lambda: pubs['sig2'].get_subscription_count() > 0, 5.0)

            def arrived(channel, pub, msg, match):
                pub.publish(msg)
                return any(match(json.loads(p)) for _, p in client.payloads(channel))
            assert spin_until(executor, lambda: arrived(
                '/vsj/ppc/signals_named_2', pubs['sig2'], sig, lambda f: f['t'] == 0.5), 10.0)
            f = next(json.loads(p) for _, p in client.payloads('/vsj/ppc/signals_named_2'))
            assert (f['ratio_q'], f['minus_rho_q'], f['violations_total']) == (
                0.01 / 0.1, -0.1, None)
            assert spin_until(executor, lambda: arrived(
                '/vsj/reference/desired_2', pubs['sig2'], sig, lambda f: f['t'] == 0.5), 10.0)
            d = json.loads(client.payloads('/vsj/reference/desired_2')[-1][1])
            assert d == {'t': 0.5, 'q_d': 0.45, 'theta_k_d': 2.2,
                         'stiffness_d': contract.stiffness(2.2)}
            assert not client.payloads('/vsj/ppc/signals_named_1')     # no joint 1 signals

            # --- malformed input is counted by reason and skipped ---------------------------
            one_joint = joint_state_msg((1.0, 0.0, 1.05, 0.0, 2.15, 0.0), (0.0,) * 3, 0)
            key = f'{contract.TOPIC_JOINT_STATES}:missing_joint'
            assert spin_until(executor, lambda: (pubs['state'].publish(one_joint),
                                                 node.rejected[key] > 0)[1], 10.0), node.status()
            short = Float64MultiArray(data=[1.0, 2.0])
            key = f'{contract.TOPIC_VOLTAGE_COMMAND}:wrong_length'
            assert spin_until(executor, lambda: (pubs['cmd'].publish(short),
                                                 node.rejected[key] > 0)[1], 10.0), node.status()
            # --- the command per joint (the arm's holding voltages release the brake) -------
            cmd = Float64MultiArray(data=u_eq)
            assert spin_until(executor, lambda: arrived(
                live.CH_VOLTAGE_COMMAND, pubs['cmd'], cmd,
                lambda f: f['data'] == u_eq), 10.0), node.status()
            c = next(json.loads(p) for _, p in client.payloads(live.CH_VOLTAGE_COMMAND)
                     if json.loads(p)['data'] == u_eq)
            assert [c['u_m_1'], c['u_k_1'], c['u_m_2'], c['u_k_2']] == u_eq
            assert node.forwarded[live.CH_SCENE] > 0 and node.forwarded['/vsj/stiffness_2'] > 0
            assert client.error is None


# --- vsj-loop with the arm ---------------------------------------------------------------------
def test_vsj_loop_runs_the_arm_in_lockstep_and_keeps_every_funnel(tmp_path):
    """`vsj-loop --ppc-params config/ppc_arm_2dof.yaml --ros-args --params-file
    config/arm_2dof.yaml -p joints:=2 -p mode:=lockstep` as a process, the arm reference of
    `vsj-reference -p profile:=arm` from this one: both joints' signals for 1.2 s of
    simulation, no funnel violated, |u| <= 24 V. The reference is sent once this process
    is matched to both signals topics, so that it sees every step from activation on."""
    specs = reference_node.REFERENCE_PARAM_SPECS
    ref_msg = reference_node.build_message({**{s.name: s.default for s in specs},
                                            'profile': 'arm'})
    log_path = tmp_path / 'loop.log'
    log = open(log_path, 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'vsj_bringup.loop', '--ppc-params',
         str(CONFIG / 'ppc_arm_2dof.yaml'), '--ros-args', '--params-file',
         str(CONFIG / 'arm_2dof.yaml'), '-p', 'joints:=2', '-p', 'mode:=lockstep'],
        stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor('events', context)
    rows = [[] for _ in range(N)]
    monitor = Node('test_loop_arm_monitor', context=context)
    deep = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [monitor.create_subscription(
        Float64MultiArray, contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, N),
        lambda m, i=i: rows[i - 1].append(signals_from_msg(m)), deep) for i in range(1, N + 1)]
    reference = ReferencePublisher(context, ref_msg)
    executor.add_node(monitor)
    executor.add_node(reference)
    try:
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline and not all(r and r[-1]['t'] >= 1.2 for r in rows):
            if all(sub.get_publisher_count() > 0 for sub in subs):
                reference.try_send()
            executor.spin_once(timeout_sec=0.05)
            assert proc.poll() is None, log_path.read_text()
    finally:
        stop([proc])
        close_executor(executor, context)
        log.close()
    text = log_path.read_text()
    assert all(r and r[-1]['t'] >= 1.2 for r in rows), (
        [len(r) for r in rows], text[-2000:])
    assert 'joints=2 mode=lockstep rate=1000 Hz' in text and 'joints=2 funnel_init' in text
    for i, r in enumerate(rows, start=1):
        assert r[-1]['violations_total'] == 0, i
        for loop in contract.PPC_LOOPS:
            assert max(abs(s[f'ratio_{loop}']) for s in r) < 1.0, (i, loop)
            assert max(s[f'violated_{loop}'] for s in r) == 0.0, (i, loop)
        assert max(max(abs(s['u_m']), abs(s['u_k'])) for s in r) <= 24.0
        # One signals row per step of 1 ms, the law's clock the state stamps.
        t = np.array([s['t'] for s in r])
        assert np.all(np.diff(t) > 0) and np.allclose(np.diff(t), 1e-3, rtol=0, atol=1e-9)
    # Joint 2's reference is joint 1's shifted by q_2(0) - q_1(0) = -0.5 rad (profile arm).
    assert rows[0][0]['q_d'] - rows[1][0]['q_d'] == pytest.approx(0.5, abs=1e-9)

"""vsj-live: the pure conversions, the shipped Foxglove layout, and the node as Foxglove sees it.

The end-to-end tests connect a WebSocket client (the `websockets` package) with the
subprotocol foxglove-sdk accepts, read `serverInfo` and `advertise`, subscribe, and decode
the binary message-data frames (opcode 1, subscription id u32, log time u64, payload) of a
closed loop running in the same process; the values must be those the loop put on the wire.
They skip only when foxglove-sdk cannot be imported.
"""
import asyncio
import importlib
import json
import math
import os
import queue
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vsj_bringup import live
from vsj_msgs_py import contract

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'config' / 'foxglove_layout.json'

try:
    importlib.import_module('foxglove')
    FOXGLOVE_ERROR = None
except ImportError as exc:          # optional dependency
    FOXGLOVE_ERROR = str(exc)
needs_foxglove = pytest.mark.skipif(
    FOXGLOVE_ERROR is not None,
    reason=f'foxglove-sdk cannot be imported ({FOXGLOVE_ERROR}); pip install foxglove-sdk')

NAMES = list(contract.JOINT_NAMES)


def _json_ok(d):
    """The dict serializes as strict JSON (no NaN / inf), as Foxglove parses it."""
    return json.loads(json.dumps(d, allow_nan=False)) == d


# --- pure conversions ------------------------------------------------------------------------
def test_joint_state_fields_by_name_in_any_order():
    # Wire order link, motor, stiffness motor; here permuted, effort of the motor NaN.
    names = [NAMES[2], NAMES[0], NAMES[1]]
    f = live.joint_state_fields(2_500_000_000, names, [2.15, 1.0, 1.02], [0.3, 0.1, 0.2],
                                [3.0, 1.0, math.nan])
    assert f['header']['stamp'] == {'sec': 2, 'nsec': 500_000_000}
    assert f['t'] == 2.5
    assert f['name'] == NAMES
    assert (f['q'], f['dq'], f['theta'], f['dtheta'], f['theta_k'], f['dtheta_k']) == (
        1.0, 0.1, 1.02, 0.2, 2.15, 0.3)
    assert f['position'] == [1.0, 1.02, 2.15]
    assert (f['tau_E'], f['tau_m'], f['tau_k']) == (1.0, None, 3.0)
    assert set(live.SCHEMAS[live.CH_JOINT_STATES]['properties']) == set(f)
    assert _json_ok(f)
    # Without efforts every torque is null.
    f = live.joint_state_fields(0, NAMES, [0.0] * 3, [0.0] * 3, [])
    assert f['effort'] == [None, None, None]


@pytest.mark.parametrize('names, pos, vel, reason', [
    (NAMES, [0.0, 0.0], [0.0] * 3, 'length_mismatch'),
    (NAMES[:2] + ['other'], [0.0] * 3, [0.0] * 3, 'missing_joint'),
    (NAMES + [NAMES[0]], [0.0] * 4, [0.0] * 4, 'missing_joint'),
    (NAMES, [0.0, math.inf, 0.0], [0.0] * 3, 'non_finite'),
    (NAMES, [0.0] * 3, [0.0, 0.0, math.nan], 'non_finite'),
])
def test_joint_state_fields_refuses_malformed(names, pos, vel, reason):
    with pytest.raises(live.ConversionError) as err:
        live.joint_state_fields(0, names, pos, vel)
    assert err.value.reason == reason


def test_signals_fields_every_label_by_name():
    labels = contract.PPC_SIGNAL_LABELS
    data = np.linspace(-1.0, 1.0, len(labels))
    data[contract.PPC_SIGNAL_INDEX['rho_q']] = 0.25
    data[contract.PPC_SIGNAL_INDEX['u_k']] = math.nan
    f = live.signals_fields(','.join(labels), list(data))
    for i, label in enumerate(labels):
        assert f[label] == (None if label == 'u_k' else data[i]), label
    for loop in contract.PPC_LOOPS:
        assert f[f'minus_rho_{loop}'] == -f[f'rho_{loop}']
        assert f'ratio_{loop}' in f
    assert f['violations_total'] == data[contract.PPC_SIGNAL_INDEX['violations_total']]
    assert set(f) == set(live.signal_field_names())
    assert set(f) == set(live.SCHEMAS[live.CH_SIGNALS]['properties'])
    assert _json_ok(f)


def test_signals_fields_of_the_contract_labels_only():
    # Another implementation may publish only the contract labels and no ratio: the live
    # view derives ratio_<loop> = e/rho and leaves violations_total null.
    labels = [lab for lab in contract.PPC_SIGNAL_LABELS_CONTRACT if not lab.startswith('ratio_')]
    data = [0.5] * len(labels)
    data[labels.index('e_q')], data[labels.index('rho_q')] = 0.03, 0.12
    f = live.signals_fields(','.join(labels), data)
    assert f['ratio_q'] == 0.03 / 0.12
    assert f['violations_total'] is None
    assert 'q_d' not in f and live.desired_fields(f) is None


@pytest.mark.parametrize('csv, n, reason', [
    ('', 0, 'no_layout'),
    ('t,e_q', 3, 'wrong_length'),
    ('t,,e_q', 3, 'bad_label'),
    ('t,t', 2, 'bad_label'),
])
def test_signals_fields_refuses_malformed(csv, n, reason):
    with pytest.raises(live.ConversionError) as err:
        live.signals_fields(csv, [0.0] * n)
    assert err.value.reason == reason


def test_command_stiffness_and_desired_fields():
    assert live.command_fields([1.5, -2.0]) == {'data': [1.5, -2.0], 'u_m': 1.5, 'u_k': -2.0}
    for bad, reason in (([1.0], 'wrong_length'), ([1.0, math.nan], 'non_finite')):
        with pytest.raises(live.ConversionError) as err:
            live.command_fields(bad)
        assert err.value.reason == reason
    assert live.stiffness_fields(12.5) == {'data': 12.5}
    with pytest.raises(live.ConversionError):
        live.stiffness_fields(math.inf)
    d = live.desired_fields({'t': 1.0, 'q_d': 0.5, 'theta_k_d': 2.0})
    assert d == {'t': 1.0, 'q_d': 0.5, 'theta_k_d': 2.0,
                 'stiffness_d': contract.stiffness(2.0)}
    # Outside the stiffness map's range (theta_k >= Delta/n) sigma is null, not an error.
    assert live.desired_fields({'t': 1.0, 'q_d': 0.5, 'theta_k_d': 3.0})['stiffness_d'] is None


def test_trajectory_fields_thinned_first_and_last_kept():
    k = 10001
    times = [i * 1e-3 for i in range(k)]
    pos = [[0.001 * i, 2.0] for i in range(k)]
    vel = [[1.0, 0.0] for _ in range(k)]
    names = [contract.JOINT_LINK, contract.JOINT_STIFFNESS_MOTOR]
    f = live.trajectory_fields(0, names, times, pos, vel, max_points=100)
    assert f['points_total'] == k and f['points_sent'] == len(f['time_from_start']) <= 100
    assert f['time_from_start'][0] == 0.0 and f['time_from_start'][-1] == times[-1]
    assert f['positions'][contract.JOINT_LINK][-1] == pos[-1][0]
    assert f['velocities'][contract.JOINT_STIFFNESS_MOTOR] == [0.0] * f['points_sent']
    assert _json_ok(f)
    # A setpoint without velocities.
    f = live.trajectory_fields(5, names, [0.0], [[0.2, 2.1]], [[]])
    assert f['positions'] == {names[0]: [0.2], names[1]: [2.1]} and f['velocities'] == {}
    for args, reason in ((([], [], []), 'empty'),
                         (([0.0], [[0.2]], [[]]), 'length_mismatch'),
                         (([math.nan], [[0.2, 2.1]], [[]]), 'non_finite')):
        with pytest.raises(live.ConversionError) as err:
            live.trajectory_fields(0, names, *args)
        assert err.value.reason == reason


def _rotate_y(quat, v):
    """Rotate v by the unit quaternion {x, y, z, w}."""
    x, y, z, w = quat['x'], quat['y'], quat['z'], quat['w']
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return r @ np.asarray(v, dtype=float)


def test_scene_and_frames_follow_the_angles():
    q, theta, theta_k = 0.7, 1.1, 2.15
    scene = live.scene_fields(q, theta, theta_k, 1_000_000_123)
    tf = live.frame_transforms_fields(q, theta, theta_k, 1_000_000_123)
    assert _json_ok(scene) and _json_ok(tf)
    angles = {contract.JOINT_LINK: q, contract.JOINT_MOTOR: theta,
              contract.JOINT_STIFFNESS_MOTOR: theta_k}
    assert {e['id'] for e in scene['entities']} == set(angles)
    assert {t['child_frame_id'] for t in tf['transforms']} == set(angles)
    for e in scene['entities']:
        angle = angles[e['id']]
        arm = e['cubes'][0]
        hub = e['cylinders'][0]['pose']['position']
        centre = np.array([arm['pose']['position'][c] for c in 'xyz'])
        # The arm's centre is half an arm from the hub, turned by the body's angle about y.
        expected = (np.array([hub[c] for c in 'xyz'])
                    + _rotate_y(live.quaternion_about_y(angle), [0.5 * live.ARM_LENGTH_M, 0, 0]))
        np.testing.assert_allclose(centre, expected, atol=1e-15)
        o = arm['pose']['orientation']
        assert math.isclose(2.0 * math.atan2(o['y'], o['w']), angle, abs_tol=1e-12)
        assert e['timestamp'] == {'sec': 1, 'nsec': 123} and e['frame_id'] == live.WORLD_FRAME
    for t in tf['transforms']:
        r = t['rotation']
        assert math.isclose(2.0 * math.atan2(r['y'], r['w']),
                            angles[t['child_frame_id']], abs_tol=1e-12)
        assert t['parent_frame_id'] == live.WORLD_FRAME


@needs_foxglove
def test_scene_and_frames_encode_as_foxglove_messages():
    _, _, messages = live.import_foxglove()
    scene = live.scene_update_message(live.scene_fields(0.1, 0.2, 2.0, 5), messages)
    tf = live.frame_transforms_message(live.frame_transforms_fields(0.1, 0.2, 2.0, 5), messages)
    assert len(scene.encode()) > 100 and len(tf.encode()) > 50


def test_rate_limiter_and_thinning():
    lim = live.RateLimiter(100.0)                      # 10 ms
    passed = [t for t in range(0, 100_000_000, 1_000_000) if lim.ready(t)]
    assert passed == list(range(0, 100_000_000, 10_000_000))
    unlimited = live.RateLimiter(math.inf)
    assert all(unlimited.ready(0) for _ in range(5))
    assert live.thin_indices(5, 10) == [0, 1, 2, 3, 4]
    idx = live.thin_indices(1000, 7)
    assert idx[0] == 0 and idx[-1] == 999 and len(idx) == 7


@pytest.mark.parametrize('argv', [['--max-rate', '0'], ['--max-rate', 'nan'],
                                  ['--port', '70000'], ['--reference-points', '1']])
def test_cli_refuses_bad_options(argv, capsys):
    assert live.main(argv) == 2
    assert 'vsj-live:' in capsys.readouterr().err


# --- the shipped layout ------------------------------------------------------------------------
def _layout_paths(layout):
    for panel_id, config in layout['configById'].items():
        for series in config.get('paths', []):
            yield panel_id, series['value']


def _mosaic_ids(node):
    if isinstance(node, str):
        return [node]
    return _mosaic_ids(node['first']) + _mosaic_ids(node['second'])


def _split_path(path):
    """'/vsj/ppc/signals_named.e_q' -> ('/vsj/ppc/signals_named', 'e_q')."""
    topic, _, field = path.partition('.')
    return topic, field


def test_layout_is_valid_and_uses_the_live_channels():
    layout = json.loads(LAYOUT.read_text())
    config = layout['configById']
    ids = _mosaic_ids(layout['layout'])
    assert sorted(ids) == sorted(config), 'every panel is placed once, nothing else is placed'
    assert any(i.startswith('3D!') for i in ids)
    by_panel = {}
    for panel_id, path in _layout_paths(layout):
        topic, field = _split_path(path)
        assert topic in live.CHANNELS, path
        props = live.SCHEMAS[topic]['properties']
        assert field in props, f'{panel_id}: {path} is not a field of {topic}'
        by_panel.setdefault(panel_id, set()).add(path)
    s = '/vsj/ppc/signals_named'
    figures = {  # the paper's Fig. 5, 6 and 7
        '/vsj/joint_states.q', '/vsj/joint_states.theta', '/vsj/joint_states.theta_k',
        f'{s}.e_q', f'{s}.rho_q', f'{s}.minus_rho_q',
        f'{s}.e_theta_k', f'{s}.rho_theta_k', f'{s}.minus_rho_theta_k',
        '/vsj/voltage_command.u_m', '/vsj/voltage_command.u_k'}
    assert figures <= set().union(*by_panel.values())
    three_d = next(v for k, v in config.items() if k.startswith('3D!'))
    assert set(three_d['topics']) == {live.CH_SCENE, live.CH_TF}
    assert config['RawMessages!status']['topicPath'] == live.CH_STATUS


# --- end to end: a Foxglove WebSocket client against the node in a closed loop ----------------
class FoxgloveClient:
    """A minimal Foxglove WebSocket client on its own thread (asyncio + websockets).

    Subscribes to every advertised channel in `topics`; `frames` collects
    (topic, log_time_ns, payload bytes) of the message-data frames.
    """

    def __init__(self, port, topics):
        self.url = f'ws://127.0.0.1:{port}'
        self.topics = set(topics)
        self.server_info = None
        self.subprotocol = None
        self.channels = {}              # topic -> advertised channel
        self.subscribed = set()
        self.frames = []
        self.error = None
        self.cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=10.0)

    def wait(self, predicate, timeout_s):
        """Wait (with a deadline) until predicate(self) holds; returns it."""
        with self.cond:
            return self.cond.wait_for(lambda: self.error is not None or predicate(self),
                                      timeout_s) and self.error is None

    def payloads(self, topic):
        with self.cond:
            return [(t, p) for top, t, p in self.frames if top == topic]

    async def _run(self):
        import websockets

        try:
            async with websockets.connect(self.url, subprotocols=[live.SUBPROTOCOL],
                                          open_timeout=10, max_size=None) as ws:
                self.subprotocol = ws.subprotocol
                by_sub = {}
                while not self._stop.is_set():
                    try:
                        msg = await asyncio.wait_for(ws.recv(), 0.05)
                    except asyncio.TimeoutError:
                        continue
                    if isinstance(msg, str):
                        await self._on_text(ws, json.loads(msg), by_sub)
                    elif msg[0] == 1:                 # message data
                        sub_id, log_time = struct.unpack_from('<IQ', msg, 1)
                        with self.cond:
                            self.frames.append((by_sub[sub_id], log_time, bytes(msg[13:])))
                            self.cond.notify_all()
        except Exception as exc:                      # reported to the test
            with self.cond:
                self.error = exc
                self.cond.notify_all()

    async def _on_text(self, ws, op, by_sub):
        if op['op'] == 'serverInfo':
            with self.cond:
                self.server_info = op
                self.cond.notify_all()
        elif op['op'] == 'advertise':
            subs = []
            for ch in op['channels']:
                self.channels[ch['topic']] = ch
                if ch['topic'] in self.topics:
                    sub_id = len(by_sub) + 1
                    by_sub[sub_id] = ch['topic']
                    subs.append({'id': sub_id, 'channelId': ch['id']})
            if subs:
                await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
            with self.cond:
                self.subscribed.update(by_sub.values())
                self.cond.notify_all()


def _until(condition, timeout_s, step=None):
    """Poll `condition` (running `step` between polls) until true or the deadline."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        if step is not None:
            step()
    return True


MAX_RATE_HZ = 200.0
RATE_HZ = 1000.0


@needs_foxglove
def test_foxglove_client_reads_the_loop_by_name():
    from builtin_interfaces.msg import Duration
    from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from vsj_bringup.harness import closed_loop
    from vsj_msgs_py import qos

    json_topics = [live.CH_SIGNALS, live.CH_JOINT_STATES, live.CH_VOLTAGE_COMMAND,
                   live.CH_STIFFNESS, live.CH_DESIRED, live.CH_REFERENCE, live.CH_STATUS]
    with closed_loop(sim={'rate_hz': RATE_HZ}, ppc={}) as loop:
        node = loop.add_node(live.LiveNode(context=loop.context, port=0,
                                           max_rate_hz=MAX_RATE_HZ))
        assert node.port > 0
        with FoxgloveClient(node.port, live.CHANNELS) as client:
            assert client.wait(lambda c: c.subscribed >= set(live.CHANNELS), 10.0), (
                client.error, sorted(client.channels))
            assert _until(lambda: node.channels[live.CH_SIGNALS].has_sinks(), 5.0)
            assert client.subprotocol == live.SUBPROTOCOL
            assert client.server_info['name'] == 'vsj-live'
            schema_names = {t: ch['schemaName'] for t, ch in client.channels.items()}
            assert schema_names[live.CH_SCENE] == 'foxglove.SceneUpdate'
            assert schema_names[live.CH_TF] == 'foxglove.FrameTransforms'
            for topic in json_topics:
                ch = client.channels[topic]
                assert ch['encoding'] == 'json' and ch['schemaEncoding'] == 'jsonschema'
                assert json.loads(ch['schema']) == live.SCHEMAS[topic]

            wall0 = time.time_ns()
            run = loop.run(seconds=1.5)
            # Everything below up to the malformed messages was forwarded during the run
            # (nothing spins the executor until then).
            assert client.wait(lambda c: len(c.payloads(live.CH_SIGNALS)) >= 20
                               and c.payloads(live.CH_SCENE) and c.payloads(live.CH_TF),
                               10.0), client.error

            # --- signals by name: every label equals the loop's row of that step --------------
            sig = run.signals
            row_of = {round(t * RATE_HZ): k for k, t in enumerate(sig['t'])}
            state_of = {round(t * RATE_HZ): j for j, t in enumerate(run.t)}
            frames = client.payloads(live.CH_SIGNALS)
            checked = 0
            for _, payload in frames:
                f = json.loads(payload)
                k = row_of.get(round(f['t'] * RATE_HZ))
                if k is None:                  # a step after the run's snapshot
                    continue
                for i, label in enumerate(run.labels):
                    value = run.signal_array[k, i]
                    assert f[label] == (value if math.isfinite(value) else None), label
                j = state_of[round(f['t'] * RATE_HZ)]
                assert abs(f['e_q'] - (run.x[j, 0] - f['q_d'])) <= 1e-12
                assert abs(f['e_theta_k'] - (run.x[j, 4] - f['theta_k_d'])) <= 1e-12
                for loop_name in contract.PPC_LOOPS:
                    e, rho = f[f'e_{loop_name}'], f[f'rho_{loop_name}']
                    assert abs(f[f'ratio_{loop_name}'] - e / rho) <= 1e-12
                    assert f[f'minus_rho_{loop_name}'] == -rho
                assert f['violations_total'] == sig['violations_total'][k]
                checked += 1
            assert checked >= 10, f'{checked} of {len(frames)} frames matched a row'

            # --- the rate limit held, and the node did skip messages ------------------------
            times = [t for t, _ in frames]
            assert all(t >= wall0 for t in times) and times == sorted(times)
            span_s = (times[-1] - times[0]) * 1e-9
            assert len(frames) <= MAX_RATE_HZ * span_s + 2, (len(frames), span_s)
            assert node.rate_limited[live.CH_SIGNALS] > 0
            assert node.forwarded[live.CH_SIGNALS] < len(sig['t'])

            # --- joint states, commands, stiffness, desired values --------------------------
            states = [json.loads(p) for _, p in client.payloads(live.CH_JOINT_STATES)]
            assert states
            for s in states:
                stamp_ns = s['header']['stamp']['sec'] * 1_000_000_000 + \
                    s['header']['stamp']['nsec']
                j = state_of.get(round(stamp_ns * 1e-9 * RATE_HZ))
                if j is None:
                    continue
                assert [s[f] for f in contract.STATE_LABELS] == list(run.x[j])
                assert s['position'] == [run.x[j, 0], run.x[j, 2], run.x[j, 4]]
            commands = {tuple(u) for u in run.u}
            cmd = [json.loads(p) for _, p in client.payloads(live.CH_VOLTAGE_COMMAND)]
            assert cmd and sum((c['u_m'], c['u_k']) in commands for c in cmd) >= len(cmd) - 2
            stiff = [json.loads(p)['data'] for _, p in client.payloads(live.CH_STIFFNESS)]
            lo, hi = (contract.stiffness(run.x[:, 4].min()), contract.stiffness(run.x[:, 4].max()))
            assert stiff and all(lo - 1e-9 <= s <= hi + 1e-9 for s in stiff)
            for _, p in client.payloads(live.CH_DESIRED):
                d = json.loads(p)
                k = row_of.get(round(d['t'] * RATE_HZ))
                if k is not None:
                    assert (d['q_d'], d['theta_k_d']) == (sig['q_d'][k], sig['theta_k_d'][k])
                    assert d['stiffness_d'] == contract.stiffness(sig['theta_k_d'][k])
            # --- malformed messages are counted and skipped; the node goes on ----------------
            pub = loop.sim.create_publisher(Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                                            qos.SIGNALS_QOS)
            ref_pub = loop.sim.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                                qos.REFERENCE_QOS)
            bad_length = Float64MultiArray(data=[1.0, 2.0])
            bad_length.layout.dim = [MultiArrayDimension(label='t,e_q,rho_q', size=3)]
            good = Float64MultiArray(data=[123.0, 0.01, 0.1])
            good.layout.dim = [MultiArrayDimension(label='t,e_q,rho_q', size=3)]
            def spin():
                loop.executor.spin_once(timeout_sec=0.01)

            for bad, reason in ((Float64MultiArray(data=[1.0]), 'no_layout'),
                                (bad_length, 'wrong_length')):
                key = f'{contract.TOPIC_PPC_SIGNALS}:{reason}'
                assert _until(lambda: (pub.publish(bad), node.rejected[key] > 0)[1], 10.0,
                              spin), node.status()
            # Bytes that are no std_msgs/Float64 at all (a broken publisher).
            stiff_pub = loop.sim.create_publisher(Float64, contract.TOPIC_STIFFNESS,
                                                  qos.STIFFNESS_QOS)
            key = f'{contract.TOPIC_STIFFNESS}:undecodable'
            assert _until(lambda: (stiff_pub.publish(b'\x00\x01\x00\x00'),
                                   node.rejected[key] > 0)[1], 10.0, spin), node.status()
            assert _until(lambda: (pub.publish(good), any(
                json.loads(p)['t'] == 123.0 for _, p in client.payloads(live.CH_SIGNALS)))[1],
                10.0, spin)
            named = next(json.loads(p) for _, p in client.payloads(live.CH_SIGNALS)
                         if json.loads(p)['t'] == 123.0)
            assert named['ratio_q'] == 0.01 / 0.1 and named['violations_total'] is None

            # --- the node's status (1 Hz) counts what it forwarded and rejected ------------
            assert _until(lambda: client.payloads(live.CH_STATUS) and json.loads(
                client.payloads(live.CH_STATUS)[-1][1])['rejected'], 10.0, spin)
            status = json.loads(client.payloads(live.CH_STATUS)[-1][1])
            assert status['forwarded'][live.CH_SIGNALS] > 0
            assert status['rejected'][f'{contract.TOPIC_PPC_SIGNALS}:no_layout'] > 0

            # --- a trajectory on /vsj/reference arrives as one message ---------------------
            traj = JointTrajectory(joint_names=[contract.JOINT_LINK,
                                                contract.JOINT_STIFFNESS_MOTOR])
            # Inside the controller's default envelope (theta_kd in [2.1, 2.3] rad), so the
            # loop's controller takes it too.
            traj.points = [JointTrajectoryPoint(positions=[1.0 + 0.1 * i, 2.2],
                                                time_from_start=Duration(sec=i))
                           for i in range(3)]
            assert _until(lambda: ref_pub.get_subscription_count() >= 2, 10.0, spin)
            ref_pub.publish(traj)
            assert _until(lambda: any(json.loads(p)['points_total'] == 3 for _, p in
                                      client.payloads(live.CH_REFERENCE)), 10.0, spin)
            ref = [json.loads(p) for _, p in client.payloads(live.CH_REFERENCE)
                   if json.loads(p)['points_total'] == 3][-1]
            assert ref['time_from_start'] == [0.0, 1.0, 2.0]
            assert ref['positions'][contract.JOINT_LINK] == [1.0, 1.1, 1.2]


@needs_foxglove
def test_vsj_live_process_serves_and_stops_on_sigint():
    exe = Path(sys.executable).with_name('vsj-live')
    if not exe.exists():
        pytest.fail(f'{exe} missing: run `make setup`')
    proc = subprocess.Popen([str(exe), '--port', '0', '--max-rate', '50'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, 'RCUTILS_LOGGING_BUFFERED_STREAM': '0'})
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout],
                     daemon=True).start()
    try:
        port, deadline, seen = None, time.monotonic() + 20.0, []
        while port is None and time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            seen.append(line)
            match = re.search(r'ws://127\.0\.0\.1:(\d+)', line)
            port = int(match.group(1)) if match else None
        assert port, ''.join(seen)
        with FoxgloveClient(port, [live.CH_STATUS]) as client:
            assert client.wait(lambda c: set(live.CHANNELS) <= set(c.channels)
                               and c.payloads(live.CH_STATUS), 10.0), client.error
        status = json.loads(client.payloads(live.CH_STATUS)[-1][1])
        assert status['max_rate_hz'] == 50.0
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)

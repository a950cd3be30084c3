"""`vsj-live`: the loop's topics served to Foxglove over its WebSocket protocol.

    vsj-live [--host 127.0.0.1] [--port 8765] [--max-rate 100] [--reference-points 2000]
             [--ros-args ...]

A ROS node that subscribes to the contract topics and forwards them through a
foxglove-sdk WebSocket server (subprotocol `foxglove.sdk.v1`). Open Foxglove, connect to
`ws://127.0.0.1:8765` ("Foxglove WebSocket") and import `config/foxglove_layout.json`:
it plots the paper's Fig. 5 (q, theta, theta_k), Fig. 6 (e_q and e_theta_k inside +-rho)
and Fig. 7 (u_m, u_k) and shows the joint in the 3D panel.

Channels (Foxglove topics; JSON encoding with a JSON schema unless noted). Every value is a
finite number or null (JSON has no NaN); times are simulation time [s] as on the wire.

| channel | schema | from | fields |
|---|---|---|---|
| `/vsj/joint_states` | `vsj.JointState` | /vsj/joint_states | `header.stamp` {sec, nsec}, `t` [s], `name`, `position`, `velocity`, `effort` (contract order), and by name `q`, `dq`, `theta`, `dtheta`, `theta_k`, `dtheta_k` [rad, rad/s], `tau_E`, `tau_m`, `tau_k` [Nm] |
| `/vsj/stiffness` | `vsj.Stiffness` | /vsj/stiffness | `data` [Nm/rad] |
| `/vsj/voltage_command` | `vsj.VoltageCommand` | /vsj/voltage_command | `data` = [u_m, u_k], `u_m`, `u_k` [V] |
| `/vsj/reference` | `vsj.JointTrajectory` | /vsj/reference | `header.stamp`, `joint_names`, `points_total`, `points_sent`, `time_from_start` [s], `positions` and `velocities` as {joint: [...]} (rad, or Nm/rad for `vsj_stiffness`); uniformly thinned to `--reference-points` |
| `/vsj/reference/desired` | `vsj.DesiredValues` | /vsj/ppc/signals | the reference the controller used at the step: `t` [s], `q_d`, `theta_k_d` [rad], `stiffness_d` = sigma(theta_k_d) [Nm/rad] |
| `/vsj/ppc/signals_named` | `vsj.PpcSignals` | /vsj/ppc/signals | every label of the message as its own field (`t`, `e_<loop>`, `rho_<loop>`, `ratio_<loop>` = e/rho, `eps_<loop>`, `u_m`, `u_k`, `violations_total`, `q_d`, ...), plus `minus_rho_<loop>` = -rho for the lower funnel edge |
| `/vsj/live/tf` | `foxglove.FrameTransforms` (protobuf) | /vsj/joint_states | `world` -> `vsj_motor`, `vsj_link`, `vsj_stiffness_motor`: each frame turned by its angle about the y axis |
| `/vsj/live/scene` | `foxglove.SceneUpdate` (protobuf) | /vsj/joint_states | the three bodies (hub and arm), in `world`, posed by theta, q, theta_k |
| `/vsj/live/status` | `vsj.LiveStatus` | the node, 1 Hz | messages forwarded, skipped by the rate limit, and rejected (malformed) per channel |

Load on the loop: every subscription is best-effort, keep-last depth 1 (compatible with
the reliable publishers of the contract; a best-effort reader never makes a publisher wait)
except `/vsj/reference`, which keeps its reliable profile (rare messages). A callback first
checks that a Foxglove client subscribes to the channel and that the channel's rate limit
(`--max-rate`, per channel, Hz) allows a message; only then is the message deserialized
(the subscriptions take the serialized bytes) and converted, so a 1-10 kHz loop costs the
node a callback and a time comparison per message. The log time of the Foxglove
messages is the wall-clock time at forwarding (what Foxglove plots live data against).

Bad input never stops the node: a malformed message (wrong lengths, missing joint, no
labels, non-finite state) is counted by reason, reported on `/vsj/live/status` and as a
throttled warning, and skipped.

The conversions (`joint_state_fields`, `signals_fields`, `scene_fields`, ...) are pure
functions of the message fields (plain numbers and sequences) and need neither ROS nor
foxglove-sdk; foxglove-sdk (an optional dependency) is imported when the node is built.
"""
import math
import sys
import time
from collections import Counter

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import node_arguments, spin_nodes
from vsj_msgs_py.throttle import Throttle
from vsj_bringup.live_fields import (
    ARM_LENGTH_M, ARM_WIDTH_M, BODIES, CHANNELS, CH_DESIRED, CH_JOINT_STATES, CH_REFERENCE,
    CH_SCENE, CH_SIGNALS, CH_STATUS, CH_STIFFNESS, CH_TF, CH_VOLTAGE_COMMAND, ConversionError,
    DEFAULT_HOST, DEFAULT_MAX_RATE_HZ, DEFAULT_PORT, DEFAULT_REFERENCE_POINTS, EFFORT_FIELDS,
    HUB_DIAMETER_M, HUB_LENGTH_M, SCHEMAS, STATE_FIELDS, STATUS_PERIOD_S, SUBPROTOCOL,
    WARN_PERIOD_S, WORLD_FRAME, command_fields, desired_fields, finite_or_none,
    frame_transforms_fields, joint_state_fields, quaternion_about_y, scene_fields,
    signal_field_names, signals_fields, split_labels, stamp_fields, stiffness_fields,
    thin_indices, trajectory_fields)

__all__ = [
    'ARM_LENGTH_M', 'ARM_WIDTH_M', 'BODIES', 'CHANNELS', 'CH_DESIRED', 'CH_JOINT_STATES',
    'CH_REFERENCE', 'CH_SCENE', 'CH_SIGNALS', 'CH_STATUS', 'CH_STIFFNESS', 'CH_TF',
    'CH_VOLTAGE_COMMAND', 'ConversionError', 'DEFAULT_HOST', 'DEFAULT_MAX_RATE_HZ',
    'DEFAULT_PORT', 'DEFAULT_REFERENCE_POINTS', 'EFFORT_FIELDS', 'HUB_DIAMETER_M',
    'HUB_LENGTH_M', 'SCHEMAS', 'STATE_FIELDS', 'STATUS_PERIOD_S', 'SUBPROTOCOL',
    'WARN_PERIOD_S', 'WORLD_FRAME', 'command_fields', 'desired_fields', 'finite_or_none',
    'frame_transforms_fields', 'joint_state_fields', 'quaternion_about_y', 'scene_fields',
    'signal_field_names', 'signals_fields', 'split_labels', 'stamp_fields', 'stiffness_fields',
    'thin_indices', 'trajectory_fields', 'LiveNode', 'RateLimiter', 'main']


# --- foxglove message objects from the dicts above -------------------------------------------
def _fx_time(cls, d):
    return cls(sec=int(d['sec']), nsec=int(d['nsec']))


def _fx_vec(messages, d):
    return messages.Vector3(x=d['x'], y=d['y'], z=d['z'])


def _fx_quat(messages, d):
    return messages.Quaternion(x=d['x'], y=d['y'], z=d['z'], w=d['w'])


def _fx_pose(messages, d):
    return messages.Pose(position=_fx_vec(messages, d['position']),
                         orientation=_fx_quat(messages, d['orientation']))


def _fx_color(messages, d):
    return messages.Color(r=d['r'], g=d['g'], b=d['b'], a=d['a'])


def frame_transforms_message(fields, messages):
    """The dict `fields` of `frame_transforms_fields(...)` as a foxglove.messages.FrameTransforms; `messages`
    is the module foxglove.messages."""
    return messages.FrameTransforms(transforms=[
        messages.FrameTransform(timestamp=_fx_time(messages.Timestamp, t['timestamp']),
                                parent_frame_id=t['parent_frame_id'],
                                child_frame_id=t['child_frame_id'],
                                translation=_fx_vec(messages, t['translation']),
                                rotation=_fx_quat(messages, t['rotation']))
        for t in fields['transforms']])


def scene_update_message(fields, messages):
    """The dict `fields` of `scene_fields(...)` as a foxglove.messages.SceneUpdate; `messages`
    is the module foxglove.messages."""
    entities = []
    for e in fields['entities']:
        entities.append(messages.SceneEntity(
            timestamp=_fx_time(messages.Timestamp, e['timestamp']), frame_id=e['frame_id'],
            id=e['id'], lifetime=_fx_time(messages.Duration, e['lifetime']),
            frame_locked=e['frame_locked'],
            cubes=[messages.CubePrimitive(pose=_fx_pose(messages, c['pose']),
                                          size=_fx_vec(messages, c['size']),
                                          color=_fx_color(messages, c['color']))
                   for c in e['cubes']],
            cylinders=[messages.CylinderPrimitive(pose=_fx_pose(messages, c['pose']),
                                                  size=_fx_vec(messages, c['size']),
                                                  bottom_scale=c['bottom_scale'],
                                                  top_scale=c['top_scale'],
                                                  color=_fx_color(messages, c['color']))
                       for c in e['cylinders']],
            texts=[messages.TextPrimitive(pose=_fx_pose(messages, t['pose']),
                                          billboard=t['billboard'], font_size=t['font_size'],
                                          scale_invariant=t['scale_invariant'],
                                          color=_fx_color(messages, t['color']),
                                          text=t['text'])
                   for t in e['texts']]))
    return messages.SceneUpdate(entities=entities)


# --- rate limit ---------------------------------------------------------------------------------
class RateLimiter:
    """At most one event per `1 / max_rate_hz` seconds (monotonic clock).

    Parameters
    ----------
    max_rate_hz : float
        > 0 [Hz]; math.inf means no limit.
    """

    def __init__(self, max_rate_hz):
        self.period_ns = 0 if math.isinf(max_rate_hz) else int(1e9 / max_rate_hz)
        self._next_ns = None

    def ready(self, now_ns):
        """True (and the slot taken) if an event may pass at `now_ns` [ns]."""
        if self._next_ns is not None and now_ns < self._next_ns:
            return False
        self._next_ns = now_ns + self.period_ns
        return True


def check_options(host, port, max_rate_hz, reference_points):
    """Validate the live view's options; raises ValueError naming the bad one."""
    if not isinstance(host, str) or not host:
        raise ValueError(f'--host {host!r}: a host name or address is required')
    if not 0 <= int(port) <= 65535:
        raise ValueError(f'--port {port}: 0..65535 (0 = any free port)')
    if not (max_rate_hz > 0.0) or math.isnan(max_rate_hz):
        raise ValueError(f'--max-rate {max_rate_hz}: must be > 0 Hz (inf = no limit)')
    if int(reference_points) < 2:
        raise ValueError(f'--reference-points {reference_points}: at least 2')


def import_foxglove():
    """The foxglove-sdk modules (foxglove, foxglove.channels, foxglove.messages).

    Raises
    ------
    ImportError
        With how to install it, when foxglove-sdk is absent.
    """
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError as exc:
        raise ImportError(f'vsj-live needs the optional dependency foxglove-sdk '
                          f'(pip install foxglove-sdk; pinned in requirements.txt): {exc}'
                          ) from exc
    return foxglove, foxglove.channels, foxglove.messages


def _live_qos(profile):
    """`profile` as a best-effort, keep-last depth 1 reader (never back-pressures)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=profile.durability)


_BAD_INPUT = (ConversionError, TypeError, ValueError, OverflowError, IndexError, KeyError,
              AttributeError)


class LiveNode(Node):
    """ROS node serving the loop's topics to Foxglove (see the module docstring).

    Parameters
    ----------
    host : str
        Address the WebSocket server binds to.
    port : int
        TCP port; 0 picks a free one (read it from `port` afterwards).
    max_rate_hz : float
        Messages per second forwarded at most, per channel [Hz].
    reference_points : int
        Trajectory points forwarded at most per /vsj/reference message.
    node_name : str
    **kwargs
        Passed to rclpy's Node (context, cli_args, parameter_overrides, ...).

    Raises
    ------
    ImportError
        foxglove-sdk is not installed.
    ValueError
        A bad option, or the server cannot listen on host:port.
    """

    def __init__(self, *, host=DEFAULT_HOST, port=DEFAULT_PORT,
                 max_rate_hz=DEFAULT_MAX_RATE_HZ, reference_points=DEFAULT_REFERENCE_POINTS,
                 node_name='vsj_live', **kwargs):
        check_options(host, port, max_rate_hz, reference_points)
        fox, fx_channels, self._fx_messages = import_foxglove()
        self.max_rate_hz = float(max_rate_hz)
        self.reference_points = int(reference_points)
        self.fx_context = fox.Context()
        self.channels = {name: fox.Channel(name, schema=schema, context=self.fx_context)
                         for name, schema in SCHEMAS.items()}
        self.channels[CH_TF] = fx_channels.FrameTransformsChannel(CH_TF,
                                                                  context=self.fx_context)
        self.channels[CH_SCENE] = fx_channels.SceneUpdateChannel(CH_SCENE,
                                                                 context=self.fx_context)
        try:
            self.server = fox.start_server(name='vsj-live', host=host, port=int(port),
                                           context=self.fx_context)
        except Exception as exc:         # the SDK raises its own error types
            raise ValueError(f'cannot serve on {host}:{port}: {exc}') from exc
        try:
            super().__init__(node_name, **kwargs)
        except Exception:
            self.server.stop()
            raise
        self.host = host
        self.port = self.server.port
        self._limits = {name: RateLimiter(self.max_rate_hz) for name in CHANNELS}
        self.forwarded = Counter()
        self.rate_limited = Counter()
        self.rejected = Counter()           # 'topic:reason' -> count
        self._warn = Throttle(WARN_PERIOD_S)
        # raw=True: the serialized bytes; a message is deserialized only when it is forwarded.
        # The state and the signals feed several channels, the other topics one each.
        for msg_type, topic, callback, profile in (
                (JointState, contract.TOPIC_JOINT_STATES, self._on_state,
                 _live_qos(qos.STATE_QOS)),
                (Float64MultiArray, contract.TOPIC_PPC_SIGNALS, self._on_signals,
                 _live_qos(qos.SIGNALS_QOS))):
            self.create_subscription(msg_type, topic, callback, profile, raw=True)
        for msg_type, topic, channel, to_fields, profile in (
                (Float64, contract.TOPIC_STIFFNESS, CH_STIFFNESS,
                 lambda msg: stiffness_fields(msg.data), _live_qos(qos.STIFFNESS_QOS)),
                (Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND, CH_VOLTAGE_COMMAND,
                 lambda msg: command_fields(msg.data), _live_qos(qos.COMMAND_QOS)),
                (JointTrajectory, contract.TOPIC_REFERENCE, CH_REFERENCE,
                 self._reference_fields, qos.REFERENCE_QOS)):
            self.create_subscription(
                msg_type, topic, self._one_channel(channel, msg_type, topic, to_fields),
                profile, raw=True)
        self.create_timer(STATUS_PERIOD_S, self._publish_status)
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{host}:{self.port} (subprotocol '
            f'{SUBPROTOCOL}); at most {self.max_rate_hz:g} msg/s per channel')

    # -- helpers ---------------------------------------------------------------------------
    def _due(self, name, now_ns):
        """True if `name` has a subscribed client and its rate limit lets a message pass."""
        if not self.channels[name].has_sinks():
            return False
        if self._limits[name].ready(now_ns):
            return True
        self.rate_limited[name] += 1
        return False

    def _reject(self, topic, exc, reason=None):
        reason = reason or getattr(exc, 'reason', type(exc).__name__)
        key = f'{topic}:{reason}'
        self.rejected[key] += 1
        if self._warn(key):
            self.get_logger().warning(f'malformed message on {topic} skipped ({exc}); '
                                      f'{self.rejected[key]} so far')

    def _decode(self, raw, msg_type, topic):
        """Serialized bytes -> message, or None (counted as 'undecodable')."""
        try:
            return deserialize_message(raw, msg_type)
        except (RuntimeError, ValueError, TypeError) as exc:   # rclpy's RMWError: Runtime
            self._reject(topic, exc, 'undecodable')
            return None

    def _log(self, name, payload):
        self.channels[name].log(payload)
        self.forwarded[name] += 1

    def _fields(self, raw, msg_type, topic, to_fields):
        """Serialized bytes -> to_fields(message), or None when the bytes do not decode or
        the message breaks the contract (each counted as rejected, `_reject`)."""
        msg = self._decode(raw, msg_type, topic)
        if msg is None:
            return None
        try:
            return to_fields(msg)
        except _BAD_INPUT as exc:
            self._reject(topic, exc)
            return None

    # -- callbacks ---------------------------------------------------------------------------
    def _on_state(self, raw):
        now = time.monotonic_ns()
        want = [name for name in (CH_JOINT_STATES, CH_TF, CH_SCENE) if self._due(name, now)]
        if not want:
            return

        def to_fields(msg):
            stamp = msg.header.stamp
            return joint_state_fields(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.name,
                                      msg.position, msg.velocity, msg.effort)

        fields = self._fields(raw, JointState, contract.TOPIC_JOINT_STATES, to_fields)
        if fields is None:
            return
        if CH_JOINT_STATES in want:
            self._log(CH_JOINT_STATES, fields)
        wall_ns = time.time_ns()
        angles = (fields['q'], fields['theta'], fields['theta_k'])
        if CH_TF in want:
            self._log(CH_TF, frame_transforms_message(
                frame_transforms_fields(*angles, wall_ns), self._fx_messages))
        if CH_SCENE in want:
            self._log(CH_SCENE, scene_update_message(scene_fields(*angles, wall_ns),
                                                     self._fx_messages))

    def _one_channel(self, channel, msg_type, topic, to_fields):
        """The callback of a topic forwarded on one channel: to_fields(message) when due."""
        def callback(raw):
            if not self._due(channel, time.monotonic_ns()):
                return
            fields = self._fields(raw, msg_type, topic, to_fields)
            if fields is not None:
                self._log(channel, fields)
        return callback

    def _on_signals(self, raw):
        now = time.monotonic_ns()
        want = [name for name in (CH_SIGNALS, CH_DESIRED) if self._due(name, now)]
        if not want:
            return
        fields = self._fields(raw, Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                              lambda msg: signals_fields(
                                  msg.layout.dim[0].label if msg.layout.dim else '', msg.data))
        if fields is None:
            return
        if CH_SIGNALS in want:
            self._log(CH_SIGNALS, fields)
        if CH_DESIRED in want:
            desired = desired_fields(fields)
            if desired is not None:
                self._log(CH_DESIRED, desired)

    def _reference_fields(self, msg):
        stamp = msg.header.stamp
        points = msg.points
        return trajectory_fields(
            stamp.sec * 1_000_000_000 + stamp.nanosec, msg.joint_names,
            [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points],
            [p.positions for p in points], [p.velocities for p in points],
            self.reference_points)

    def status(self):
        """Counters of the node: {'max_rate_hz', 'forwarded', 'rate_limited', 'rejected'}."""
        return {'max_rate_hz': self.max_rate_hz, 'forwarded': dict(self.forwarded),
                'rate_limited': dict(self.rate_limited), 'rejected': dict(self.rejected)}

    def _publish_status(self):
        if self.channels[CH_STATUS].has_sinks():
            self.channels[CH_STATUS].log(self.status())

    def destroy_node(self):
        """Stop the WebSocket server and close the channels, then destroy the node."""
        server = getattr(self, 'server', None)
        if server is not None:
            server.stop()
            self.server = None
            for channel in self.channels.values():
                channel.close()
        return super().destroy_node()


def _options(parser):
    parser.add_argument('--host', default=DEFAULT_HOST,
                        help=f'address the WebSocket server binds to (default {DEFAULT_HOST})')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'TCP port (default {DEFAULT_PORT}; 0 = any free port)')
    parser.add_argument('--max-rate', type=float, default=DEFAULT_MAX_RATE_HZ, metavar='HZ',
                        help='messages per second forwarded at most, per channel (default '
                        f'{DEFAULT_MAX_RATE_HZ:g}; inf = no limit)')
    parser.add_argument('--reference-points', type=int, default=DEFAULT_REFERENCE_POINTS,
                        metavar='N', help='trajectory points forwarded at most per reference '
                        f'message (default {DEFAULT_REFERENCE_POINTS})')


def main(args=None):
    """Console script `vsj-live`; returns the exit code (2: bad option or no foxglove-sdk)."""
    opts, argv = node_arguments('vsj-live', args, _options)
    try:
        check_options(opts.host, opts.port, opts.max_rate, opts.reference_points)
        import_foxglove()
    except (ValueError, ImportError) as exc:
        print(f'vsj-live: {exc}', file=sys.stderr)
        return 2
    return spin_nodes([lambda: LiveNode(host=opts.host, port=opts.port,
                                        max_rate_hz=opts.max_rate,
                                        reference_points=opts.reference_points)],
                      prog='vsj-live', options=(opts, argv))


if __name__ == '__main__':
    sys.exit(main())

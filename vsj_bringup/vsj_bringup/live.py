"""`vsj-live`: the loop's topics served to Foxglove over its WebSocket protocol.

    vsj-live [--host 127.0.0.1] [--port 8765] [--max-rate 100] [--reference-points 2000]
             [--joints 1] [--link-lengths 0.4,0.3] [--ros-args ...]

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

N joints (`--joints N`, N >= 2, the arm of `vsj-sim -p joints:=N`; docs/contract.md "N
joints"): the topics of joint i carry the suffix `_i`, and so do its channels and fields.
Per-joint values are flat fields with the suffix (`q_1`, `q_2`: one plot path each, as the
one-joint `q`), and per-joint topics one channel each with the one-joint schema. `--joints
1` (the default) is the table above unchanged.

| channel | schema | from | fields |
|---|---|---|---|
| `/vsj/joint_states` | `vsj.ArmJointState` | /vsj/joint_states (3N names `vsj_link_i`, `vsj_motor_i`, `vsj_stiffness_motor_i`) | `header.stamp`, `t` [s], `name`, `position`, `velocity`, `effort` (3N, contract order), and per joint `q_i`, `dq_i`, `theta_i`, `dtheta_i`, `theta_k_i`, `dtheta_k_i` [rad, rad/s], `tau_E_i`, `tau_m_i`, `tau_k_i` [Nm] |
| `/vsj/stiffness_i` | `vsj.Stiffness` | /vsj/stiffness_i | `data` = sigma_i [Nm/rad] |
| `/vsj/voltage_command` | `vsj.ArmVoltageCommand` | /vsj/voltage_command | `data` = [u_m_1, u_k_1, u_m_2, ...] (2N), `u_m_i`, `u_k_i` [V] |
| `/vsj/reference` | `vsj.JointTrajectory` | /vsj/reference | as for one joint, `positions` keyed by the joint names (`vsj_link_i`, ...) |
| `/vsj/reference/desired_i` | `vsj.DesiredValues` | /vsj/ppc/signals_i | joint i's `t`, `q_d`, `theta_k_d` [rad], `stiffness_d` [Nm/rad] |
| `/vsj/ppc/signals_named_i` | `vsj.PpcSignals` | /vsj/ppc/signals_i | joint i's signals by label (the one-joint labels), `minus_rho_<loop>` |
| `/vsj/live/tf` | `foxglove.FrameTransforms` (protobuf) | /vsj/joint_states | chained: `world` -> `vsj_link_1` (turned by q_1) -> `vsj_link_2` (at link 1's tip, turned by q_2) -> ... -> `vsj_tip`; joint i's `vsj_motor_i`, `vsj_stiffness_motor_i` under joint i's parent (`world`, `vsj_link_{i-1}`), at joint i, turned by theta_i, theta_k,i |
| `/vsj/live/scene` | `foxglove.SceneUpdate` (protobuf) | /vsj/joint_states | the arm in `world`: per joint link i (a bar of `--link-lengths` l_i [m]) from joint i, and the motor and stiffness-motor hubs at joint i, as in the one-joint scene |
| `/vsj/live/status` | `vsj.LiveStatus` | the node, 1 Hz | as for one joint (rejections keyed by the per-joint topic) |

The arm's scene is in the x-z plane, z up: q_1 from the downward vertical, q_i relative to
link i - 1 (vsj_sim_ros.arm), every bar hanging along -z at angle 0 and turned about +y
(viewed from +y a positive angle turns counter-clockwise); joint i's motor arms turn by
theta_i, theta_k,i relative to link i - 1, so the motor arm lies along link i when
theta_i = q_i. `--link-lengths` defaults to the simulator's `links.l` for N = 2
(vsj_sim_ros.arm, config/arm_2dof.yaml: 0.4,0.3 m) and is required for N >= 3.
`config/foxglove_layout_arm.json` is the Foxglove layout of the two-joint arm.

Load on the loop: every subscription is best-effort, keep-last depth 1 (compatible with
the reliable publishers of the contract; a best-effort reader never makes a publisher wait)
except `/vsj/reference`, which keeps its reliable profile (rare messages). A callback first
checks that a Foxglove client subscribes to the channel and that the channel's rate limit
(`--max-rate`, per channel, Hz) allows a message; only then is the message deserialized
(the subscriptions take the serialized bytes) and converted, so a 1-10 kHz loop costs the
node a callback and a time comparison per message. The log time of the Foxglove
messages is the wall-clock time at forwarding (what Foxglove plots live data against).

Bad input never stops the node: a malformed message (wrong lengths, missing joint, e.g. a
one-joint state for `--joints 2`, no labels, non-finite state) is counted by reason,
reported on `/vsj/live/status` and as a throttled warning, and skipped. Bad options
(`--joints` < 1, `--link-lengths` not N positive numbers) are refused at start with exit
code 2 and a message naming the option, its value and the allowed range.

The conversions (`joint_state_fields`, `signals_fields`, `scene_fields`,
`arm_scene_fields`, `arm_frame_transforms_fields`, ...) are pure
functions of the message fields (plain numbers and sequences) and need neither ROS nor
foxglove-sdk; foxglove-sdk (an optional dependency) is imported when the node is built.
"""
import math
import numbers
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
    ARM_LENGTH_M, ARM_LINK_LENGTHS_M, ARM_TIP_FRAME, ARM_WIDTH_M, BODIES, CHANNELS,
    CH_DESIRED, CH_JOINT_STATES, CH_REFERENCE, CH_SCENE, CH_SIGNALS, CH_STATUS, CH_STIFFNESS,
    CH_TF, CH_VOLTAGE_COMMAND, ConversionError, DEFAULT_HOST, DEFAULT_MAX_RATE_HZ,
    DEFAULT_PORT, DEFAULT_REFERENCE_POINTS, EFFORT_FIELDS, HUB_DIAMETER_M, HUB_LENGTH_M,
    JOINT_CHANNELS, SCHEMAS, STATE_FIELDS, STATUS_PERIOD_S, SUBPROTOCOL, WARN_PERIOD_S,
    WORLD_FRAME, arm_frame_transforms_fields, arm_joint_positions, arm_link_angles,
    arm_scene_fields, channel_names, command_fields, default_link_lengths, desired_fields,
    effort_field_names, finite_or_none, frame_transforms_fields, joint_channel,
    joint_state_fields, quaternion_about_y, scene_fields, schemas, signal_field_names,
    signals_fields, split_labels, stamp_fields, stiffness_fields, thin_indices,
    trajectory_fields)

__all__ = [
    'ARM_LENGTH_M', 'ARM_LINK_LENGTHS_M', 'ARM_TIP_FRAME', 'ARM_WIDTH_M', 'BODIES', 'CHANNELS',
    'CH_DESIRED', 'CH_JOINT_STATES', 'CH_REFERENCE', 'CH_SCENE', 'CH_SIGNALS', 'CH_STATUS',
    'CH_STIFFNESS', 'CH_TF', 'CH_VOLTAGE_COMMAND', 'ConversionError', 'DEFAULT_HOST',
    'DEFAULT_MAX_RATE_HZ', 'DEFAULT_PORT', 'DEFAULT_REFERENCE_POINTS', 'EFFORT_FIELDS',
    'HUB_DIAMETER_M', 'HUB_LENGTH_M', 'JOINT_CHANNELS', 'SCHEMAS', 'STATE_FIELDS',
    'STATUS_PERIOD_S', 'SUBPROTOCOL', 'WARN_PERIOD_S', 'WORLD_FRAME',
    'arm_frame_transforms_fields', 'arm_joint_positions', 'arm_link_angles',
    'arm_scene_fields', 'channel_names', 'command_fields', 'default_link_lengths',
    'desired_fields', 'effort_field_names', 'finite_or_none', 'frame_transforms_fields',
    'joint_channel', 'joint_state_fields', 'quaternion_about_y', 'scene_fields', 'schemas',
    'signal_field_names', 'signals_fields', 'split_labels', 'stamp_fields', 'stiffness_fields',
    'thin_indices', 'trajectory_fields', 'LiveNode', 'RateLimiter', 'check_options',
    'parse_link_lengths', 'main']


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


def parse_link_lengths(text):
    """`--link-lengths` '0.4,0.3' -> (0.4, 0.3) [m]; None stays None (the default).

    Raises
    ------
    ValueError
        Naming the option and the value, when an entry is not a number.
    """
    if text is None:
        return None
    try:
        return tuple(float(v) for v in str(text).split(','))
    except ValueError:
        raise ValueError(f'--link-lengths {text!r}: comma-separated lengths [m], e.g. '
                         f'{",".join(f"{v:g}" for v in ARM_LINK_LENGTHS_M)}') from None


def check_options(host, port, max_rate_hz, reference_points, joints=1, link_lengths=None):
    """Validate the live view's options; raises ValueError naming the bad one.

    Parameters
    ----------
    host, port, max_rate_hz, reference_points
        As LiveNode's.
    joints : int
        >= 1.
    link_lengths : sequence of float or None
        For joints >= 2: one length > 0 [m] per joint, or None for the default
        (`default_link_lengths`; none for joints >= 3). Not used for one joint (refused).

    Returns
    -------
    tuple of float or None
        The scene's link lengths [m] (None for one joint).
    """
    if not isinstance(host, str) or not host:
        raise ValueError(f'--host {host!r}: a host name or address is required')
    if not 0 <= int(port) <= 65535:
        raise ValueError(f'--port {port}: 0..65535 (0 = any free port)')
    if not (max_rate_hz > 0.0) or math.isnan(max_rate_hz):
        raise ValueError(f'--max-rate {max_rate_hz}: must be > 0 Hz (inf = no limit)')
    if int(reference_points) < 2:
        raise ValueError(f'--reference-points {reference_points}: at least 2')
    if isinstance(joints, bool) or not isinstance(joints, numbers.Integral) or joints < 1:
        raise ValueError(f'--joints {joints!r}: an integer >= 1 (1 = one joint, 2 = the arm)')
    if joints == 1:
        if link_lengths is not None:
            raise ValueError(f'--link-lengths {_fmt_lengths(link_lengths)}: for --joints >= 2 '
                             f'only (one joint draws no links)')
        return None
    if link_lengths is None:
        link_lengths = default_link_lengths(joints)
        if link_lengths is None:
            raise ValueError(f'--link-lengths: required for --joints {joints} ({joints} '
                             f'lengths > 0 [m], comma-separated)')
    lengths = tuple(link_lengths)
    if len(lengths) != joints or not all(isinstance(v, numbers.Real) and math.isfinite(v)
                                         and v > 0.0 for v in lengths):
        raise ValueError(f'--link-lengths {_fmt_lengths(lengths)}: {joints} lengths > 0 [m] '
                         f'(finite, one per joint) for --joints {joints}')
    return tuple(float(v) for v in lengths)


def _fmt_lengths(lengths):
    return ','.join(f'{v:g}' if isinstance(v, numbers.Real) else repr(v) for v in lengths)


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
    joints : int
        Joints N of the loop (1: the one-joint contract; >= 2: the arm's names and per-joint
        topics, see the module docstring).
    link_lengths : sequence of float, optional
        For joints >= 2: the scene's link lengths [m], one per joint (default
        `default_link_lengths(joints)`, the simulator's for the two-joint arm).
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
                 joints=1, link_lengths=None, node_name='vsj_live', **kwargs):
        self.link_lengths = check_options(host, port, max_rate_hz, reference_points, joints,
                                          link_lengths)
        fox, fx_channels, self._fx_messages = import_foxglove()
        self.joints = int(joints)
        self.max_rate_hz = float(max_rate_hz)
        self.reference_points = int(reference_points)
        self.fx_context = fox.Context()
        self.channels = {name: fox.Channel(name, schema=schema, context=self.fx_context)
                         for name, schema in schemas(joints).items()}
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
        self._limits = {name: RateLimiter(self.max_rate_hz) for name in channel_names(joints)}
        self.forwarded = Counter()
        self.rate_limited = Counter()
        self.rejected = Counter()           # 'topic:reason' -> count
        self._warn = Throttle(WARN_PERIOD_S)
        # raw=True: the serialized bytes; a message is deserialized only when it is forwarded.
        # The state and the signals feed several channels, the other topics one each. For
        # N >= 2 joints the per-joint topics (suffix _i) feed per-joint channels.
        n = self.joints
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self._on_state,
                                 _live_qos(qos.STATE_QOS), raw=True)
        for i in range(1, n + 1):
            self.create_subscription(
                Float64MultiArray, contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, n),
                self._signals_callback(i), _live_qos(qos.SIGNALS_QOS), raw=True)
        one_channel = [(Float64, contract.joint_topic(contract.TOPIC_STIFFNESS, i, n),
                        joint_channel(CH_STIFFNESS, i, n),
                        lambda msg: stiffness_fields(msg.data), _live_qos(qos.STIFFNESS_QOS))
                       for i in range(1, n + 1)]
        one_channel += [
                (Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND, CH_VOLTAGE_COMMAND,
                 lambda msg: command_fields(msg.data, n), _live_qos(qos.COMMAND_QOS)),
                (JointTrajectory, contract.TOPIC_REFERENCE, CH_REFERENCE,
                 self._reference_fields, qos.REFERENCE_QOS)]
        for msg_type, topic, channel, to_fields, profile in one_channel:
            self.create_subscription(
                msg_type, topic, self._one_channel(channel, msg_type, topic, to_fields),
                profile, raw=True)
        self.create_timer(STATUS_PERIOD_S, self._publish_status)
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{host}:{self.port} (subprotocol '
            f'{SUBPROTOCOL}); at most {self.max_rate_hz:g} msg/s per channel' + (
                '' if n == 1 else f'; {n} joints, link lengths '
                f'{", ".join(f"{v:g}" for v in self.link_lengths)} m'))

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

        n = self.joints

        def to_fields(msg):
            stamp = msg.header.stamp
            return joint_state_fields(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.name,
                                      msg.position, msg.velocity, msg.effort, n)

        fields = self._fields(raw, JointState, contract.TOPIC_JOINT_STATES, to_fields)
        if fields is None:
            return
        if CH_JOINT_STATES in want:
            self._log(CH_JOINT_STATES, fields)
        wall_ns = time.time_ns()
        if n == 1:
            angles = (fields['q'], fields['theta'], fields['theta_k'])
            tf = scene = None
            if CH_TF in want:
                tf = frame_transforms_fields(*angles, wall_ns)
            if CH_SCENE in want:
                scene = scene_fields(*angles, wall_ns)
        else:
            # position = per joint (q_i, theta_i, theta_k,i), contract order.
            pos = fields['position']
            angles = (pos[0::3], pos[1::3], pos[2::3], self.link_lengths)
            tf = arm_frame_transforms_fields(*angles, wall_ns) if CH_TF in want else None
            scene = arm_scene_fields(*angles, wall_ns) if CH_SCENE in want else None
        if tf is not None:
            self._log(CH_TF, frame_transforms_message(tf, self._fx_messages))
        if scene is not None:
            self._log(CH_SCENE, scene_update_message(scene, self._fx_messages))

    def _one_channel(self, channel, msg_type, topic, to_fields):
        """The callback of a topic forwarded on one channel: to_fields(message) when due."""
        def callback(raw):
            if not self._due(channel, time.monotonic_ns()):
                return
            fields = self._fields(raw, msg_type, topic, to_fields)
            if fields is not None:
                self._log(channel, fields)
        return callback

    def _signals_callback(self, i):
        """The callback of joint i's /vsj/ppc/signals(_i): its signals and desired channels."""
        n = self.joints
        topic = contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, n)
        ch_signals, ch_desired = joint_channel(CH_SIGNALS, i, n), joint_channel(CH_DESIRED, i, n)

        def callback(raw):
            now = time.monotonic_ns()
            want = [name for name in (ch_signals, ch_desired) if self._due(name, now)]
            if not want:
                return
            fields = self._fields(raw, Float64MultiArray, topic,
                                  lambda msg: signals_fields(
                                      msg.layout.dim[0].label if msg.layout.dim else '',
                                      msg.data))
            if fields is None:
                return
            if ch_signals in want:
                self._log(ch_signals, fields)
            if ch_desired in want:
                desired = desired_fields(fields)
                if desired is not None:
                    self._log(ch_desired, desired)
        return callback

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
    parser.add_argument('--joints', type=int, default=1, metavar='N',
                        help='joints of the loop (default 1; 2 = the arm of vsj-sim -p '
                        'joints:=2: per-joint names, topics and fields, the arm in 3D)')
    parser.add_argument('--link-lengths', default=None, metavar='L1,L2',
                        help='link lengths of the arm\'s scene [m], one per joint (default '
                        f'{",".join(f"{v:g}" for v in ARM_LINK_LENGTHS_M)} for --joints 2, '
                        'the simulator\'s links.l)')


def main(args=None):
    """Console script `vsj-live`; returns the exit code (2: bad option or no foxglove-sdk)."""
    opts, argv = node_arguments('vsj-live', args, _options)
    try:
        link_lengths = parse_link_lengths(opts.link_lengths)
        check_options(opts.host, opts.port, opts.max_rate, opts.reference_points, opts.joints,
                      link_lengths)
        import_foxglove()
    except (ValueError, ImportError) as exc:
        print(f'vsj-live: {exc}', file=sys.stderr)
        return 2
    return spin_nodes([lambda: LiveNode(host=opts.host, port=opts.port,
                                        max_rate_hz=opts.max_rate,
                                        reference_points=opts.reference_points,
                                        joints=opts.joints, link_lengths=link_lengths)],
                      prog='vsj-live', options=(opts, argv))


if __name__ == '__main__':
    sys.exit(main())

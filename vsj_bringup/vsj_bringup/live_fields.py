"""What `vsj-live` sends to Foxglove, without ROS and without foxglove-sdk: channel names,
pure conversions of message fields to JSON-ready dicts, the JSON schemas, the scene of the
joint, and for N >= 2 joints (the arm) the same per joint and the arm's scene. The node and
the server are `vsj_bringup.live` (its docstring has the channel tables).
"""
import functools
import itertools
import math

from vsj_msgs_py import contract
from vsj_sim_ros.arm import LINK_SPECS


# --- Foxglove channel names --------------------------------------------------------------------
CH_JOINT_STATES = '/vsj/joint_states'
CH_STIFFNESS = '/vsj/stiffness'
CH_VOLTAGE_COMMAND = '/vsj/voltage_command'
CH_REFERENCE = '/vsj/reference'
CH_DESIRED = '/vsj/reference/desired'
CH_SIGNALS = '/vsj/ppc/signals_named'
CH_TF = '/vsj/live/tf'
CH_SCENE = '/vsj/live/scene'
CH_STATUS = '/vsj/live/status'
CHANNELS = (CH_JOINT_STATES, CH_STIFFNESS, CH_VOLTAGE_COMMAND, CH_REFERENCE, CH_DESIRED,
            CH_SIGNALS, CH_TF, CH_SCENE, CH_STATUS)

SUBPROTOCOL = 'foxglove.sdk.v1'     # the WebSocket subprotocol foxglove-sdk 0.30 accepts
DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
DEFAULT_MAX_RATE_HZ = 100.0         # per channel [Hz]
DEFAULT_REFERENCE_POINTS = 2000     # trajectory points forwarded at most
STATUS_PERIOD_S = 1.0               # /vsj/live/status period [s]
WARN_PERIOD_S = 5.0                 # one warning per topic and reason per period [s]

WORLD_FRAME = 'world'
# The three bodies of the 3D scene: (frame / entity id, signal, offset along y [m], RGBA).
BODIES = (
    (contract.JOINT_MOTOR, 'theta', -0.25, (0.95, 0.55, 0.15, 1.0)),
    (contract.JOINT_LINK, 'q', 0.0, (0.20, 0.45, 0.95, 1.0)),
    (contract.JOINT_STIFFNESS_MOTOR, 'theta_k', 0.25, (0.25, 0.75, 0.35, 1.0)),
)
ARM_LENGTH_M = 0.2                  # arm of each body [m]
ARM_WIDTH_M = 0.03                  # arm cross-section [m]
HUB_DIAMETER_M = 0.08               # hub cylinder diameter [m]
HUB_LENGTH_M = 0.05                 # hub cylinder length along the axis (y) [m]

# Named fields of /vsj/joint_states in contract order (state x, then effort).
STATE_FIELDS = contract.STATE_LABELS                 # q, dq, theta, dtheta, theta_k, dtheta_k
EFFORT_FIELDS = ('tau_E', 'tau_m', 'tau_k')          # [Nm]

# --- N >= 2 joints (the arm) ---------------------------------------------------------------
# Channels with one instance per joint: the channel name + '_i' (contract.joint_suffix), as the
# ROS topics they come from (/vsj/stiffness_i, /vsj/ppc/signals_i).
JOINT_CHANNELS = (CH_STIFFNESS, CH_DESIRED, CH_SIGNALS)
# Link lengths of the arm's scene by default [m]: the simulator's `links.l` default
# (vsj_sim_ros.arm, config/arm_2dof.yaml), for the two-joint arm.
ARM_LINK_LENGTHS_M = tuple(float(v) for v in LINK_SPECS['links.l'][1])
ARM_TIP_FRAME = 'vsj_tip'           # frame at the tip of the last link (the arm's scene)


def _check_joints(n):
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f'joints {n!r}: an integer >= 1')
    return int(n)


def joint_channel(channel, i, n=1):
    """The Foxglove channel of joint i (1..n) for a per-joint channel (JOINT_CHANNELS): the
    channel itself for n = 1, else channel + '_i' ('/vsj/ppc/signals_named_2').

    Raises
    ------
    ValueError
        `channel` is not per joint, or i is not in 1..n.
    """
    if channel not in JOINT_CHANNELS:
        raise ValueError(f'{channel} is not a per-joint channel ({", ".join(JOINT_CHANNELS)})')
    return channel + contract.joint_suffix(i, n)


def channel_names(n=1):
    """Every channel the live view serves for n joints (CHANNELS for n = 1), per-joint
    channels joint 1 first."""
    n = _check_joints(n)

    def per_joint(channel):
        return tuple(joint_channel(channel, i, n) for i in range(1, n + 1))
    return (CH_JOINT_STATES, *per_joint(CH_STIFFNESS), CH_VOLTAGE_COMMAND, CH_REFERENCE,
            *per_joint(CH_DESIRED), *per_joint(CH_SIGNALS), CH_TF, CH_SCENE, CH_STATUS)


def effort_field_names(n=1):
    """Effort fields of /vsj/joint_states for n joints [Nm] (EFFORT_FIELDS for n = 1; tau_E_1,
    tau_m_1, tau_k_1, tau_E_2, ... otherwise)."""
    n = _check_joints(n)
    return tuple(f + contract.joint_suffix(i, n) for i in range(1, n + 1)
                 for f in EFFORT_FIELDS)


def default_link_lengths(n):
    """The scene's link lengths for n joints when none are given [m]: ARM_LINK_LENGTHS_M for
    the two-joint arm, None otherwise (n = 1 draws no links; n >= 3 has no default)."""
    return ARM_LINK_LENGTHS_M if n == len(ARM_LINK_LENGTHS_M) else None


class ConversionError(ValueError):
    """A message the live view cannot convert; `reason` is a short code for counting.

    Parameters
    ----------
    reason : str
        Short code ('length_mismatch', 'missing_joint', 'non_finite', 'no_layout', ...).
    detail : str
        Human-readable explanation.
    """

    def __init__(self, reason, detail):
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


# --- pure conversions: message fields -> JSON-ready dicts ---------------------------------
def finite_or_none(value):
    """The value as a float if it is a finite number, else None (JSON null).

    Parameters
    ----------
    value : object
        Anything; numbers (also numpy scalars) convert, the rest becomes None.

    Returns
    -------
    float or None
    """
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if math.isfinite(v) else None


def stamp_fields(stamp_ns):
    """Integer nanoseconds -> {'sec', 'nsec'} (the ROS / Foxglove time layout).

    Parameters
    ----------
    stamp_ns : int
        Time [ns].

    Returns
    -------
    dict
    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def _finite_floats(values, reason, what):
    out = []
    for v in values:
        f = finite_or_none(v)
        if f is None:
            raise ConversionError(reason, f'non-finite or non-numeric {what}: {v!r}')
        out.append(f)
    return out


def joint_state_fields(stamp_ns, names, position, velocity, effort=(), n=1):
    """Fields of a sensor_msgs/JointState on /vsj/joint_states -> the live view's dict.

    Parameters
    ----------
    stamp_ns : int
        header.stamp [ns] (simulation time).
    names : sequence of str
        Joint names; the contract joints of n joints (`contract.joint_names(n)`) are matched
        by name, in any order; other names are ignored.
    position, velocity : sequence of float
        [rad], [rad/s], one per name.
    effort : sequence of float, optional
        [Nm], one per name or empty; missing or non-finite efforts become None.
    n : int, optional
        Joints (1: the one-joint contract; >= 2: the names carry the suffix `_i`).

    Returns
    -------
    dict
        `header`, `t` [s], `name`, `position`, `velocity`, `effort` in contract order (3n
        entries), and by name `q`, `dq`, `theta`, `dtheta`, `theta_k`, `dtheta_k` [rad,
        rad/s], `tau_E`, `tau_m`, `tau_k` [Nm]; for n >= 2 these per joint, `q_1`, `dq_1`,
        ..., `tau_k_1`, `q_2`, ... (`contract.state_labels(n)`, `effort_field_names(n)`).

    Raises
    ------
    ConversionError
        'length_mismatch', 'missing_joint' (absent or duplicate contract joint, e.g. a
        one-joint state for n = 2), 'non_finite' (a position or velocity of a contract joint).
    """
    expected = contract.joint_names(_check_joints(n))
    names = list(names)
    k = len(names)
    if len(position) != k or len(velocity) != k:
        raise ConversionError('length_mismatch', f'{k} names, {len(position)} positions, '
                              f'{len(velocity)} velocities')
    if len(set(names)) != k:
        raise ConversionError('missing_joint', f'duplicate joint names in {names}')
    try:
        idx = [names.index(j) for j in expected]
    except ValueError:
        raise ConversionError('missing_joint', f'expected joints {list(expected)}, '
                              f'got {names}') from None
    pos = _finite_floats([position[i] for i in idx], 'non_finite', 'position')
    vel = _finite_floats([velocity[i] for i in idx], 'non_finite', 'velocity')
    eff = ([finite_or_none(effort[i]) for i in idx] if len(effort) == k
           else [None] * len(expected))
    fields = {'header': {'stamp': stamp_fields(stamp_ns), 'frame_id': ''},
              't': int(stamp_ns) * 1e-9,
              'name': list(expected), 'position': pos, 'velocity': vel,
              'effort': eff}
    # Per joint (q, theta, theta_k) positions and velocities -> (q, dq, theta, ...) of x.
    x = [v for pair in zip(pos, vel) for v in pair]
    fields.update(zip(contract.state_labels(n), x))
    fields.update(zip(effort_field_names(n), eff))
    return fields


def stiffness_fields(data):
    """std_msgs/Float64 on /vsj/stiffness -> {'data': sigma [Nm/rad]}.

    Parameters
    ----------
    data : float
        Joint stiffness [Nm/rad].

    Raises
    ------
    ConversionError
        'non_finite'.
    """
    return {'data': _finite_floats([data], 'non_finite', 'stiffness')[0]}


def command_fields(data, n=1):
    """Float64MultiArray data on /vsj/voltage_command -> {'data', 'u_m', 'u_k'} [V].

    Parameters
    ----------
    data : sequence of float
        [u_m, u_k] [V]; for n >= 2 joints [u_m_1, u_k_1, u_m_2, u_k_2, ...] (2n values).
    n : int, optional
        Joints.

    Returns
    -------
    dict
        `data` and by name `u_m`, `u_k` [V]; for n >= 2 `u_m_1`, `u_k_1`, `u_m_2`, ...
        (`contract.command_labels(n)`).

    Raises
    ------
    ConversionError
        'wrong_length' (not [u_m, u_k], or not 2n values), 'non_finite'.
    """
    labels = contract.command_labels(_check_joints(n))
    if len(data) != len(labels):
        expected = ('[u_m, u_k]' if n == 1 else
                    f'{len(labels)} values [{", ".join(labels[:2])}, ...]')
        raise ConversionError('wrong_length', f'expected {expected}, got {len(data)} values')
    u = _finite_floats(data, 'non_finite', 'voltage')
    fields = {'data': u}
    fields.update(zip(labels, u))
    return fields


@functools.lru_cache(maxsize=8)
def split_labels(label_csv):
    """layout.dim[0].label of /vsj/ppc/signals -> tuple of labels (cached per string).

    Raises
    ------
    ConversionError
        'no_layout' (empty), 'bad_label' (an empty or duplicate label).
    """
    if not label_csv:
        raise ConversionError('no_layout', 'signals message without labels')
    labels = tuple(lab.strip() for lab in label_csv.split(','))
    if any(not lab for lab in labels) or len(set(labels)) != len(labels):
        raise ConversionError('bad_label', f'empty or duplicate label in {label_csv!r}')
    return labels


def signals_fields(label_csv, data):
    """One /vsj/ppc/signals message -> {label: value} with every label its own field.

    Parameters
    ----------
    label_csv : str
        layout.dim[0].label (labels separated by commas); '' when the layout is absent.
    data : sequence of float
        One value per label (units of each signal: docs/contract.md).

    Returns
    -------
    dict
        {label: float or None (non-finite)}; also `ratio_<loop>` = e/rho for every loop that
        carries e and rho but no ratio label, `minus_rho_<loop>` = -rho_<loop> [unit of e],
        and `violations_total` (None when the controller does not publish it).

    Raises
    ------
    ConversionError
        'no_layout', 'bad_label', 'wrong_length' (not one value per label).
    """
    labels = split_labels(label_csv)
    if len(labels) != len(data):
        raise ConversionError('wrong_length', f'{len(labels)} labels but {len(data)} values')
    fields = {lab: finite_or_none(v) for lab, v in zip(labels, data)}
    for loop in contract.PPC_LOOPS:
        e, rho = fields.get(f'e_{loop}'), fields.get(f'rho_{loop}')
        if f'ratio_{loop}' not in fields and e is not None and rho:
            fields[f'ratio_{loop}'] = finite_or_none(e / rho)
        if f'rho_{loop}' in fields and f'minus_rho_{loop}' not in fields:
            fields[f'minus_rho_{loop}'] = None if rho is None else -rho
    fields.setdefault('violations_total', None)
    return fields


def desired_fields(signals):
    """The reference the controller used at a step, from `signals_fields(...)`.

    Parameters
    ----------
    signals : dict
        Output of `signals_fields`.

    Returns
    -------
    dict or None
        `t` [s], `q_d`, `theta_k_d` [rad], `stiffness_d` = sigma(theta_k_d) [Nm/rad] (None
        outside the map's range 0 <= theta_k < Delta/n); None when the message has no q_d.
    """
    if 'q_d' not in signals:
        return None
    theta_k_d = signals.get('theta_k_d')
    sigma = None
    if theta_k_d is not None and 0.0 <= theta_k_d < contract.theta_k_upper_bound():
        sigma = finite_or_none(contract.stiffness(theta_k_d))
    return {'t': signals.get('t'), 'q_d': signals['q_d'], 'theta_k_d': theta_k_d,
            'stiffness_d': sigma}


def thin_indices(count, max_points):
    """Indices of at most `max_points` of `count` points, evenly spread, first and last kept.

    Parameters
    ----------
    count : int
    max_points : int
        >= 2, or anything < 2 meaning no thinning.

    Returns
    -------
    list of int
    """
    if max_points < 2 or count <= max_points:
        return list(range(count))
    return sorted({round(i * (count - 1) / (max_points - 1)) for i in range(max_points)})


def trajectory_fields(stamp_ns, joint_names, times_s, positions, velocities,
                      max_points=DEFAULT_REFERENCE_POINTS):
    """Fields of a trajectory_msgs/JointTrajectory on /vsj/reference -> the live view's dict.

    Parameters
    ----------
    stamp_ns : int
        header.stamp [ns] (0: start on receipt).
    joint_names : sequence of str
    times_s : sequence of float
        time_from_start of each point [s].
    positions, velocities : sequence of sequences of float
        Per point, one value per joint [rad or Nm/rad, and per s]; a point's velocities may
        be empty (then no point's velocities are forwarded).
    max_points : int
        Points forwarded at most (uniformly thinned, first and last kept).

    Returns
    -------
    dict
        `header`, `joint_names`, `points_total`, `points_sent`, `time_from_start` [s],
        `positions` {joint: [...]}, `velocities` {joint: [...]} ({} without velocities).

    Raises
    ------
    ConversionError
        'empty', 'bad_joint' (empty or duplicate name), 'length_mismatch', 'non_finite'.
    """
    names = list(joint_names)
    k = len(times_s)
    if k == 0:
        raise ConversionError('empty', 'trajectory without points')
    if not names or any(not n for n in names) or len(set(names)) != len(names):
        raise ConversionError('bad_joint', f'joint names {names}')
    if len(positions) != k or len(velocities) != k:
        raise ConversionError('length_mismatch', 'one positions/velocities entry per point')
    with_vel = all(len(v) == len(names) for v in velocities)
    keep = thin_indices(k, max_points)
    times = _finite_floats([times_s[i] for i in keep], 'non_finite', 'time_from_start')
    pos_cols = {n: [] for n in names}
    vel_cols = {n: [] for n in names} if with_vel else {}
    for i in keep:
        if len(positions[i]) != len(names) or len(velocities[i]) not in (0, len(names)):
            raise ConversionError('length_mismatch', f'point {i}: {len(positions[i])} '
                                  f'positions, {len(velocities[i])} velocities for '
                                  f'{len(names)} joints')
        for j, value in enumerate(_finite_floats(positions[i], 'non_finite', 'position')):
            pos_cols[names[j]].append(value)
        if with_vel:
            for j, value in enumerate(_finite_floats(velocities[i], 'non_finite', 'velocity')):
                vel_cols[names[j]].append(value)
    return {'header': {'stamp': stamp_fields(stamp_ns), 'frame_id': ''},
            'joint_names': names, 'points_total': k, 'points_sent': len(keep),
            'time_from_start': times, 'positions': pos_cols, 'velocities': vel_cols}


def quaternion_about_y(angle_rad):
    """Unit quaternion {x, y, z, w} of a rotation by `angle_rad` [rad] about the y axis."""
    half = 0.5 * angle_rad
    return {'x': 0.0, 'y': math.sin(half), 'z': 0.0, 'w': math.cos(half)}


def _vec(x, y, z):
    return {'x': float(x), 'y': float(y), 'z': float(z)}


def _body_angles(q, theta, theta_k):
    return {'q': float(q), 'theta': float(theta), 'theta_k': float(theta_k)}


def frame_transforms_fields(q, theta, theta_k, stamp_ns):
    """The three joint frames as a foxglove.FrameTransforms-shaped dict.

    Parameters
    ----------
    q, theta, theta_k : float
        Link, motor and stiffness-motor angles [rad].
    stamp_ns : int
        Timestamp of the transforms [ns].

    Returns
    -------
    dict
        {'transforms': [{timestamp, parent_frame_id, child_frame_id, translation,
        rotation}]}: `world` -> each body frame, at its y offset [m], turned about y.
    """
    angles = _body_angles(q, theta, theta_k)
    stamp = stamp_fields(stamp_ns)
    return {'transforms': [
        {'timestamp': stamp, 'parent_frame_id': WORLD_FRAME, 'child_frame_id': frame,
         'translation': _vec(0.0, offset, 0.0), 'rotation': quaternion_about_y(angles[key])}
        for frame, key, offset, _ in BODIES]}


def scene_fields(q, theta, theta_k, stamp_ns):
    """The joint as three bodies (hub and arm) in a foxglove.SceneUpdate-shaped dict.

    Each body turns about the y axis by its angle: the arm, `ARM_LENGTH_M` long, points
    along +x at angle 0. Poses are in the `world` frame, so the scene needs no transforms.
    The arguments are those of `frame_transforms_fields` (angles [rad], stamp [ns]).

    Returns
    -------
    dict
        {'entities': [{timestamp, frame_id, id, lifetime, frame_locked, cubes, cylinders,
        texts}]}; the entity of joint `vsj_link` has id 'vsj_link', etc.
    """
    angles = _body_angles(q, theta, theta_k)
    stamp = stamp_fields(stamp_ns)
    entities = []
    for frame, key, offset, (r, g, b, a) in BODIES:
        angle = angles[key]
        rot = quaternion_about_y(angle)
        half = 0.5 * ARM_LENGTH_M
        # Arm centre: rotation about y takes +x to (cos, 0, -sin).
        arm_centre = _vec(half * math.cos(angle), offset, -half * math.sin(angle))
        # Hub: a cylinder (axis z in its own frame) turned 90 deg about x onto the y axis.
        hub_rot = {'x': math.sqrt(0.5), 'y': 0.0, 'z': 0.0, 'w': math.sqrt(0.5)}
        color = {'r': r, 'g': g, 'b': b, 'a': a}
        entities.append({
            'timestamp': stamp, 'frame_id': WORLD_FRAME, 'id': frame,
            'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': False,
            'cubes': [{'pose': {'position': arm_centre, 'orientation': rot},
                       'size': _vec(ARM_LENGTH_M, ARM_WIDTH_M, ARM_WIDTH_M),
                       'color': color}],
            'cylinders': [{'pose': {'position': _vec(0.0, offset, 0.0),
                                    'orientation': hub_rot},
                           'size': _vec(HUB_DIAMETER_M, HUB_DIAMETER_M, HUB_LENGTH_M),
                           'bottom_scale': 1.0, 'top_scale': 1.0, 'color': color}],
            'texts': [{'pose': {'position': _vec(0.0, offset, 0.08),
                                'orientation': quaternion_about_y(0.0)},
                       'billboard': True, 'font_size': 14.0, 'scale_invariant': True,
                       'color': {'r': 1.0, 'g': 1.0, 'b': 1.0, 'a': 1.0},
                       'text': f'{key} = {angle:+.3f} rad'}],
        })
    return {'entities': entities}


# --- the arm (N >= 2 joints) in the 3D scene ----------------------------------------------------
def _check_arm(q, others, link_lengths):
    n = len(q)
    if n < 1 or any(len(v) != n for v in others) or len(link_lengths) != n:
        raise ValueError(f'{n} link angles, {[len(v) for v in others]} motor angles and '
                         f'{len(link_lengths)} link lengths: one each per joint')


def _down(angle):
    """Unit vector of a body at `angle` [rad] about y that hangs along -z at angle 0 (the
    rotation about y takes -z to (-sin, 0, -cos))."""
    return (-math.sin(angle), 0.0, -math.cos(angle))


def arm_link_angles(q):
    """Absolute angles of the links from the downward vertical [rad]: q_1, q_1 + q_2, ...

    Parameters
    ----------
    q : sequence of float
        Link angles [rad]: q_1 from the downward vertical, q_i relative to link i - 1.
    """
    return list(itertools.accumulate(float(v) for v in q))


def arm_joint_positions(q, link_lengths):
    """Positions in `world` [m] of joint 1 (the origin), joint 2, ..., joint N, and the tip of
    link N: the arm in the x-z plane, z up, hanging along -z at q = 0, each link turned
    about +y by its absolute angle (a positive angle swings the arm towards -x).

    Parameters
    ----------
    q : sequence of float
        Link angles [rad], q_1 from the downward vertical, q_i relative to link i - 1.
    link_lengths : sequence of float
        l_i [m], joint i to joint i + 1 (to the tip for the last link).

    Returns
    -------
    list of (x, y, z)
        N + 1 points [m]; joint i + 1 = joint i + l_i (-sin a_i, 0, -cos a_i), a_i the
        absolute angle of link i (`arm_link_angles`).
    """
    if len(q) != len(link_lengths):
        raise ValueError(f'{len(q)} link angles, {len(link_lengths)} link lengths')
    points = [(0.0, 0.0, 0.0)]
    for angle, length in zip(arm_link_angles(q), link_lengths):
        x, y, z = points[-1]
        dx, _, dz = _down(angle)
        points.append((x + float(length) * dx, y, z + float(length) * dz))
    return points


def arm_frame_transforms_fields(q, theta, theta_k, link_lengths, stamp_ns):
    """The arm's frames as a foxglove.FrameTransforms-shaped dict, chained link to link.

    `world` -> `vsj_link_1` (at the origin, turned by q_1 about y) -> `vsj_link_2` (at link
    1's tip, (0, 0, -l_1) in `vsj_link_1`, turned by q_2) -> ... -> `vsj_tip` (link N's tip,
    (0, 0, -l_N) in `vsj_link_N`, not turned). Joint i's motor frames `vsj_motor_i` and
    `vsj_stiffness_motor_i` have joint i's parent (`world`, or `vsj_link_{i-1}`), sit at
    joint i offset along y as in the one-joint scene (BODIES), turned by theta_i and
    theta_k,i relative to that parent. In every link frame the link lies along -z.

    Parameters
    ----------
    q, theta, theta_k : sequence of float
        Per joint: link angle (q_1 from the downward vertical, q_i relative to link i - 1),
        motor angle and stiffness-motor angle [rad].
    link_lengths : sequence of float
        l_i [m], one per joint.
    stamp_ns : int
        Timestamp of the transforms [ns].

    Returns
    -------
    dict
        {'transforms': [{timestamp, parent_frame_id, child_frame_id, translation,
        rotation}]}: per joint its motor, link and stiffness-motor frames, then `vsj_tip`.
    """
    _check_arm(q, (theta, theta_k), link_lengths)
    n = len(q)
    stamp = stamp_fields(stamp_ns)
    angles = {'q': q, 'theta': theta, 'theta_k': theta_k}
    transforms = []
    for i in range(1, n + 1):
        parent = WORLD_FRAME if i == 1 else contract.JOINT_LINK + contract.joint_suffix(i - 1, n)
        z = 0.0 if i == 1 else -float(link_lengths[i - 2])
        for frame, key, offset, _ in BODIES:
            transforms.append({
                'timestamp': stamp, 'parent_frame_id': parent,
                'child_frame_id': frame + contract.joint_suffix(i, n),
                'translation': _vec(0.0, 0.0 if key == 'q' else offset, z),
                'rotation': quaternion_about_y(float(angles[key][i - 1]))})
    transforms.append({
        'timestamp': stamp, 'parent_frame_id': contract.JOINT_LINK + contract.joint_suffix(n, n),
        'child_frame_id': ARM_TIP_FRAME, 'translation': _vec(0.0, 0.0, -float(link_lengths[-1])),
        'rotation': quaternion_about_y(0.0)})
    return {'transforms': transforms}


def arm_scene_fields(q, theta, theta_k, link_lengths, stamp_ns):
    """The arm as a foxglove.SceneUpdate-shaped dict, poses in `world` (no transforms needed).

    Per joint i three bodies as in the one-joint scene (`scene_fields`): at joint i (the
    base, or link i - 1's tip, `arm_joint_positions`) the link's hub with link i (a bar
    l_i long to the next joint), and offset along y (BODIES) the motor's and the stiffness
    motor's hubs, each with an arm ARM_LENGTH_M long. Every bar hangs along -z at angle 0
    and turns about y: link i by its absolute angle a_i = q_1 + ... + q_i, joint i's motor
    arms by a_{i-1} + theta_i and a_{i-1} + theta_k,i (a_0 = 0), so a motor arm is parallel
    to its link when theta_i = q_i. The arguments are those of `arm_frame_transforms_fields`.

    Returns
    -------
    dict
        {'entities': [{timestamp, frame_id, id, lifetime, frame_locked, cubes, cylinders,
        texts}]}: per joint the entities `vsj_motor_i`, `vsj_link_i`, `vsj_stiffness_motor_i`
        (one cube, one hub cylinder, one label `q_i = ... rad` each).
    """
    _check_arm(q, (theta, theta_k), link_lengths)
    n = len(q)
    stamp = stamp_fields(stamp_ns)
    points = arm_joint_positions(q, link_lengths)
    absolute = [0.0] + arm_link_angles(q)            # a_0 = 0, a_1, ..., a_N
    angles = {'q': q, 'theta': theta, 'theta_k': theta_k}
    hub_rot = {'x': math.sqrt(0.5), 'y': 0.0, 'z': 0.0, 'w': math.sqrt(0.5)}
    entities = []
    for i in range(1, n + 1):
        suffix = contract.joint_suffix(i, n)
        jx, jy, jz = points[i - 1]
        for frame, key, offset, (r, g, b, a) in BODIES:
            own = float(angles[key][i - 1])
            if key == 'q':
                angle, length, y = absolute[i], float(link_lengths[i - 1]), jy
            else:
                angle, length, y = absolute[i - 1] + own, ARM_LENGTH_M, jy + offset
            dx, _, dz = _down(angle)
            centre = _vec(jx + 0.5 * length * dx, y, jz + 0.5 * length * dz)
            color = {'r': r, 'g': g, 'b': b, 'a': a}
            entities.append({
                'timestamp': stamp, 'frame_id': WORLD_FRAME, 'id': frame + suffix,
                'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': False,
                # The bar lies along z in its own frame, turned by its angle about y.
                'cubes': [{'pose': {'position': centre, 'orientation': quaternion_about_y(angle)},
                           'size': _vec(ARM_WIDTH_M, ARM_WIDTH_M, length), 'color': color}],
                'cylinders': [{'pose': {'position': _vec(jx, y, jz), 'orientation': hub_rot},
                               'size': _vec(HUB_DIAMETER_M, HUB_DIAMETER_M, HUB_LENGTH_M),
                               'bottom_scale': 1.0, 'top_scale': 1.0, 'color': color}],
                'texts': [{'pose': {'position': _vec(jx, y, jz + 0.08),
                                    'orientation': quaternion_about_y(0.0)},
                           'billboard': True, 'font_size': 14.0, 'scale_invariant': True,
                           'color': {'r': 1.0, 'g': 1.0, 'b': 1.0, 'a': 1.0},
                           'text': f'{key}{suffix} = {own:+.3f} rad'}],
            })
    return {'entities': entities}


# --- JSON schemas of the JSON channels -----------------------------------------------------------
_NUM = {'type': 'number'}
_NUM_OR_NULL = {'type': ['number', 'null']}
_STAMP = {'type': 'object', 'properties': {'sec': {'type': 'integer'},
                                           'nsec': {'type': 'integer'}}}
_HEADER = {'type': 'object', 'properties': {'stamp': _STAMP, 'frame_id': {'type': 'string'}}}


def _schema(title, properties):
    return {'type': 'object', 'title': title, 'properties': properties}


def _array(items):
    return {'type': 'array', 'items': items}


def signal_field_names(labels=contract.PPC_SIGNAL_LABELS):
    """Fields of /vsj/ppc/signals_named for the given labels (the schema's properties).

    Parameters
    ----------
    labels : sequence of str
        Labels of /vsj/ppc/signals (default: this package set's, vsj_msgs_py.contract).

    Returns
    -------
    list of str
        The labels, then `minus_rho_<loop>`, any missing `ratio_<loop>` and
        `violations_total`.
    """
    names = list(labels)
    names += [f'minus_rho_{loop}' for loop in contract.PPC_LOOPS]
    names += [f'ratio_{loop}' for loop in contract.PPC_LOOPS if f'ratio_{loop}' not in names]
    if 'violations_total' not in names:
        names.append('violations_total')
    return names


SCHEMAS = {
    CH_JOINT_STATES: _schema('vsj.JointState', {
        'header': _HEADER, 't': _NUM, 'name': _array({'type': 'string'}),
        'position': _array(_NUM), 'velocity': _array(_NUM), 'effort': _array(_NUM_OR_NULL),
        **{f: _NUM for f in STATE_FIELDS}, **{f: _NUM_OR_NULL for f in EFFORT_FIELDS}}),
    CH_STIFFNESS: _schema('vsj.Stiffness', {'data': _NUM}),
    CH_VOLTAGE_COMMAND: _schema('vsj.VoltageCommand', {'data': _array(_NUM), 'u_m': _NUM,
                                                        'u_k': _NUM}),
    CH_REFERENCE: _schema('vsj.JointTrajectory', {
        'header': _HEADER, 'joint_names': _array({'type': 'string'}),
        'points_total': {'type': 'integer'}, 'points_sent': {'type': 'integer'},
        'time_from_start': _array(_NUM),
        'positions': {'type': 'object', 'additionalProperties': _array(_NUM)},
        'velocities': {'type': 'object', 'additionalProperties': _array(_NUM)}}),
    CH_DESIRED: _schema('vsj.DesiredValues', {'t': _NUM_OR_NULL, 'q_d': _NUM_OR_NULL,
                                              'theta_k_d': _NUM_OR_NULL,
                                              'stiffness_d': _NUM_OR_NULL}),
    CH_SIGNALS: _schema('vsj.PpcSignals', {f: _NUM_OR_NULL for f in signal_field_names()}),
    CH_STATUS: _schema('vsj.LiveStatus', {
        'max_rate_hz': _NUM,
        'forwarded': {'type': 'object', 'additionalProperties': {'type': 'integer'}},
        'rate_limited': {'type': 'object', 'additionalProperties': {'type': 'integer'}},
        'rejected': {'type': 'object', 'additionalProperties': {'type': 'integer'}}}),
}


def schemas(n=1):
    """JSON schemas of the JSON channels for n joints, keyed by channel (SCHEMAS for n = 1).

    For n >= 2: `/vsj/joint_states` is `vsj.ArmJointState` (the arrays of 3n entries and the
    per-joint fields of `joint_state_fields`), `/vsj/voltage_command` `vsj.ArmVoltageCommand`
    (`data`, `u_m_1`, `u_k_1`, ...); the per-joint channels (`joint_channel`) have the
    one-joint schemas; reference and status are the one-joint ones.
    """
    n = _check_joints(n)
    if n == 1:
        return SCHEMAS
    out = {CH_JOINT_STATES: _schema('vsj.ArmJointState', {
        'header': _HEADER, 't': _NUM, 'name': _array({'type': 'string'}),
        'position': _array(_NUM), 'velocity': _array(_NUM), 'effort': _array(_NUM_OR_NULL),
        **{f: _NUM for f in contract.state_labels(n)},
        **{f: _NUM_OR_NULL for f in effort_field_names(n)}})}
    out.update({joint_channel(CH_STIFFNESS, i, n): SCHEMAS[CH_STIFFNESS]
                for i in range(1, n + 1)})
    out[CH_VOLTAGE_COMMAND] = _schema('vsj.ArmVoltageCommand', {
        'data': _array(_NUM), **{f: _NUM for f in contract.command_labels(n)}})
    out[CH_REFERENCE] = SCHEMAS[CH_REFERENCE]
    for channel in (CH_DESIRED, CH_SIGNALS):
        out.update({joint_channel(channel, i, n): SCHEMAS[channel] for i in range(1, n + 1)})
    out[CH_STATUS] = SCHEMAS[CH_STATUS]
    return out

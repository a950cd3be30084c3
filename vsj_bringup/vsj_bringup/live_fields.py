"""What `vsj-live` sends to Foxglove, without ROS and without foxglove-sdk: channel names,
pure conversions of message fields to JSON-ready dicts, the JSON schemas, the scene of the
joint. The node and the server are `vsj_bringup.live` (its docstring has the channel table).
"""
import functools
import math

from vsj_msgs_py import contract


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


def joint_state_fields(stamp_ns, names, position, velocity, effort=()):
    """Fields of a sensor_msgs/JointState on /vsj/joint_states -> the live view's dict.

    Parameters
    ----------
    stamp_ns : int
        header.stamp [ns] (simulation time).
    names : sequence of str
        Joint names; the contract joints are matched by name, in any order.
    position, velocity : sequence of float
        [rad], [rad/s], one per name.
    effort : sequence of float, optional
        [Nm], one per name or empty; missing or non-finite efforts become None.

    Returns
    -------
    dict
        `header`, `t` [s], `name`, `position`, `velocity`, `effort` in contract order, and
        `q`, `dq`, `theta`, `dtheta`, `theta_k`, `dtheta_k`, `tau_E`, `tau_m`, `tau_k`.

    Raises
    ------
    ConversionError
        'length_mismatch', 'missing_joint' (absent or duplicate contract joint),
        'non_finite' (a position or velocity of a contract joint).
    """
    names = list(names)
    n = len(names)
    if len(position) != n or len(velocity) != n:
        raise ConversionError('length_mismatch', f'{n} names, {len(position)} positions, '
                              f'{len(velocity)} velocities')
    if len(set(names)) != n:
        raise ConversionError('missing_joint', f'duplicate joint names in {names}')
    try:
        idx = [names.index(j) for j in contract.JOINT_NAMES]
    except ValueError:
        raise ConversionError('missing_joint', f'expected joints {list(contract.JOINT_NAMES)}, '
                              f'got {names}') from None
    pos = _finite_floats([position[i] for i in idx], 'non_finite', 'position')
    vel = _finite_floats([velocity[i] for i in idx], 'non_finite', 'velocity')
    eff = ([finite_or_none(effort[i]) for i in idx] if len(effort) == n
           else [None, None, None])
    fields = {'header': {'stamp': stamp_fields(stamp_ns), 'frame_id': ''},
              't': int(stamp_ns) * 1e-9,
              'name': list(contract.JOINT_NAMES), 'position': pos, 'velocity': vel,
              'effort': eff}
    x = (pos[0], vel[0], pos[1], vel[1], pos[2], vel[2])
    fields.update(zip(STATE_FIELDS, x))
    fields.update(zip(EFFORT_FIELDS, eff))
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


def command_fields(data):
    """Float64MultiArray data on /vsj/voltage_command -> {'data', 'u_m', 'u_k'} [V].

    Parameters
    ----------
    data : sequence of float
        [u_m, u_k] [V].

    Raises
    ------
    ConversionError
        'wrong_length' (not [u_m, u_k]), 'non_finite'.
    """
    if len(data) != contract.COMMAND_DIM:
        raise ConversionError('wrong_length', f'expected [u_m, u_k], got {len(data)} values')
    u_m, u_k = _finite_floats(data, 'non_finite', 'voltage')
    return {'data': [u_m, u_k], 'u_m': u_m, 'u_k': u_k}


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

"""Typed views of the contract messages and converters both ways.

Standard message types only on the wire (sensor_msgs/JointState, std_msgs/Float64MultiArray,
std_msgs/Float64, trajectory_msgs/JointTrajectory), so any ROS 2 tool reads them. The
converters validate: a malformed message raises `MessageError` with a short `reason` code
that nodes count on /diagnostics; they never return NaN.
"""
import math
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from vsj_msgs_py import contract
from vsj_msgs_py.contract import (COMMAND_DIM, JOINT_NAMES, PPC_SIGNAL_LABELS, command_labels,
                                  joint_names)

_JOINT_NAMES_LIST = list(JOINT_NAMES)
_WIRE_NAMES = {1: _JOINT_NAMES_LIST}    # n -> the simulator's layout of n joints


def _wire_names(n):
    names = _WIRE_NAMES.get(n)
    if names is None:
        names = _WIRE_NAMES[n] = list(joint_names(n))
    return names


class MessageError(ValueError):
    """A message that breaks the contract. `reason` is a short code for counting."""

    def __init__(self, reason, detail):
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


# --- time -------------------------------------------------------------------------------------
def stamp_to_ns(stamp):
    """builtin_interfaces/Time -> int nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns, stamp=None):
    """int nanoseconds -> builtin_interfaces/Time (filled in place when given)."""
    stamp = Time() if stamp is None else stamp
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


# --- JointState <-> state ------------------------------------------------------------------------
@dataclass(frozen=True)
class VsjState:
    """Typed view of /vsj/joint_states.

    x = (q, dq, theta, dtheta, theta_k, dtheta_k) [rad, rad/s]; effort = (tau_E, tau_m, tau_k)
    [Nm] (elastic torque on the link, applied motor torques); stamp_ns = simulation time [ns].
    """

    stamp_ns: int
    x: tuple
    effort: tuple = (math.nan, math.nan, math.nan)

    @classmethod
    def from_msg(cls, msg):
        x, effort = joint_state_to_arrays(msg)
        return cls(stamp_ns(msg), x, effort)

    def to_msg(self, msg=None):
        return joint_state_msg(self.x, self.effort, self.stamp_ns, msg)


def stamp_ns(msg):
    """Header stamp of a stamped message [ns]."""
    return stamp_to_ns(msg.header.stamp)


def joint_state_to_arrays(msg, n=1):
    """JointState -> (x (6n-tuple), effort (3n-tuple)) of n joints (contract.joint_names(n));
    joints matched by name, any order.

    Raises MessageError: 'missing_joint' (a contract joint absent, or a duplicate name),
    'length_mismatch' (position/velocity shorter than name), 'non_finite' (NaN/inf in a
    position or velocity of a contract joint). Efforts are optional (NaN when absent).
    """
    names = msg.name
    pos, vel, eff = msg.position, msg.velocity, msg.effort
    count = len(names)
    if len(pos) != count or len(vel) != count:
        raise MessageError('length_mismatch',
                           f'{count} names but {len(pos)} positions and {len(vel)} velocities')
    wanted = _wire_names(n)
    if names == wanted:                    # fast path: the simulator's own layout
        idx = range(len(wanted))
    else:
        try:
            idx = tuple(names.index(j) for j in wanted)
        except ValueError:
            raise MessageError('missing_joint',
                               f'expected joints {wanted}, got {list(names)}') from None
        if len(set(names)) != count:
            raise MessageError('missing_joint', f'duplicate joint names in {list(names)}')
    if n == 1:                             # (the controller's path: no generator)
        x = (pos[idx[0]], vel[idx[0]], pos[idx[1]], vel[idx[1]], pos[idx[2]], vel[idx[2]])
    else:
        x = tuple(v for j in idx for v in (pos[j], vel[j]))
    for value in x:
        if not math.isfinite(value):
            raise MessageError('non_finite', f'non-finite position/velocity in {x}')
    if len(eff) == count:
        effort = tuple(eff[j] for j in idx)
    else:
        effort = (math.nan,) * len(wanted)
    return x, effort


def joint_state_msg(x, effort, stamp_ns_, msg=None):
    """State (6n) and effort (3n) of n joints -> JointState with the contract's names
    (contract.joint_names(n)) and order.

    Pass a preallocated `msg` to fill it in place (no allocation of a new message).
    """
    if msg is None:
        msg = JointState()
        msg.name = list(joint_names(len(effort) // len(JOINT_NAMES)))
    ns_to_stamp(stamp_ns_, msg.header.stamp)
    if len(effort) == 3:
        msg.position = [float(x[0]), float(x[2]), float(x[4])]
        msg.velocity = [float(x[1]), float(x[3]), float(x[5])]
        msg.effort = [float(effort[0]), float(effort[1]), float(effort[2])]
    else:
        msg.position = [float(v) for v in x[0::2]]
        msg.velocity = [float(v) for v in x[1::2]]
        msg.effort = [float(v) for v in effort]
    return msg


# --- voltage command ----------------------------------------------------------------------------
@dataclass(frozen=True)
class VoltageCommand:
    """Typed view of /vsj/voltage_command: data = [u_m, u_k] [V]."""

    u_m: float
    u_k: float

    @classmethod
    def from_msg(cls, msg):
        return cls(*command_from_msg(msg))

    def to_msg(self, msg=None):
        return command_msg(self.u_m, self.u_k, msg)


def command_from_msg(msg, n=1):
    """Float64MultiArray -> (u_m, u_k) [V], or the 2n voltages (u_m_1, u_k_1, ...) of n
    joints. MessageError 'wrong_length' / 'non_finite'."""
    data = msg.data
    if len(data) != COMMAND_DIM * n:
        raise MessageError('wrong_length', f'expected [{", ".join(command_labels(n))}], got '
                           f'{len(data)} values')
    u = tuple(data)
    for value in u:
        if not math.isfinite(value):
            raise MessageError('non_finite', f'non-finite voltage command {list(u)}')
    return u


def command_msg(u_m, u_k, msg=None):
    """(u_m, u_k) [V] -> Float64MultiArray (filled in place when `msg` is given)."""
    return voltages_msg((u_m, u_k), msg)


def voltages_msg(u, msg=None):
    """The voltages of n joints (u_m_1, u_k_1, ...) [V] -> Float64MultiArray (in place when
    `msg` is given)."""
    msg = Float64MultiArray() if msg is None else msg
    msg.data = [float(v) for v in u]
    return msg


# --- /vsj/ppc/signals ------------------------------------------------------------------------------
SIGNALS_DIM_LABEL = ','.join(PPC_SIGNAL_LABELS)


def signals_msg(values=None, msg=None, labels=PPC_SIGNAL_LABELS):
    """Signals vector -> Float64MultiArray; labels (comma-separated) in layout.dim[0].label."""
    if msg is None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=','.join(labels), size=len(labels),
                                              stride=len(labels))]
    if values is not None:
        msg.data = [float(v) for v in values]
    return msg


def signals_from_msg(msg):
    """Float64MultiArray on /vsj/ppc/signals -> {label: value} using the labels it carries."""
    if not msg.layout.dim:
        raise MessageError('no_layout', 'signals message without layout.dim[0].label')
    labels = msg.layout.dim[0].label.split(',')
    if len(labels) != len(msg.data):
        raise MessageError('wrong_length',
                           f'{len(labels)} labels but {len(msg.data)} values')
    return dict(zip(labels, msg.data))


# --- /vsj/reference (trajectory_msgs/JointTrajectory) -----------------------------------------
REFERENCE_JOINTS = contract.reference_joint_names(1)


def duration_to_s(d):
    """builtin_interfaces/Duration -> float seconds."""
    return d.sec + d.nanosec * 1e-9


def check_trajectory_arrays(names, times, positions, velocities, n=1):
    """The contract checks of a reference for n joints on its arrays (raises MessageError).

    Joints among vsj_link, vsj_stiffness_motor [rad], vsj_stiffness [Nm/rad] (not both of the
    last two), vsj_link and one stiffness joint present ('unknown_joint', 'missing_joint'),
    for n >= 2 per joint i with the suffix _i (contract.reference_joint_names(n)); at least
    one point ('empty'), finite values ('non_finite').
    """
    allowed = REFERENCE_JOINTS if n == 1 else contract.reference_joint_names(n)
    unknown = [j for j in names if j not in allowed]
    if unknown or len(set(names)) != len(names):
        raise MessageError('unknown_joint', f'joints {names}: allowed {list(allowed)}'
                           ' (each once)')
    for i in range(1, n + 1):
        sfx = contract.joint_suffix(i, n)
        link = contract.JOINT_LINK + sfx
        has_stiffness = [j for j in names if j in (contract.JOINT_STIFFNESS_MOTOR + sfx,
                                                   contract.JOINT_STIFFNESS + sfx)]
        if link not in names or len(has_stiffness) != 1:
            raise MessageError('missing_joint', f'joints {names}: need {link} and '
                               f'one of {contract.JOINT_STIFFNESS_MOTOR + sfx} (rad) or '
                               f'{contract.JOINT_STIFFNESS + sfx} (Nm/rad)')
    if len(times) == 0:
        raise MessageError('empty', 'trajectory without points')
    if not (np.all(np.isfinite(positions)) and
            (velocities is None or np.all(np.isfinite(velocities)))):
        raise MessageError('non_finite', 'non-finite position or velocity in trajectory')


def trajectory_from_msg(msg, joints=1):
    """JointTrajectory -> (stamp_ns, joint_names, times (K,), positions (K, J), velocities),
    a reference for `joints` joints.

    `velocities` is (K, J) when every point carries them, else None. Checks the contract
    (`check_trajectory_arrays`) and per-point lengths ('length_mismatch'). Time ordering is
    checked by the trajectory itself. `trajectory_cdr.trajectory_arrays_from_cdr` does the
    same from the serialized bytes, without building message objects.
    """
    names = list(msg.joint_names)
    check_trajectory_arrays(names, [0.0], np.zeros(0), None, joints)    # joints first
    points = msg.points
    n = len(names)
    times = np.empty(len(points))
    positions = np.empty((len(points), n))
    with_vel = bool(points) and all(len(p.velocities) == n for p in points)
    velocities = np.empty((len(points), n)) if with_vel else None
    for k, p in enumerate(points):
        if len(p.positions) != n or (len(p.velocities) not in (0, n)):
            raise MessageError('length_mismatch', f'point {k}: {len(p.positions)} positions, '
                               f'{len(p.velocities)} velocities for {n} joints')
        times[k] = duration_to_s(p.time_from_start)
        positions[k] = p.positions
        if with_vel:
            velocities[k] = p.velocities
    check_trajectory_arrays(names, times, positions, velocities, joints)
    return stamp_ns(msg), names, times, positions, velocities


def trajectory_msg(times, q_d, theta_k_d, dq_d=None, dtheta_k_d=None, stamp_ns_=0,
                   stiffness_joint=contract.JOINT_STIFFNESS_MOTOR):
    """Arrays -> JointTrajectory on the contract joints (stamp 0: start on receipt).

    q_d, theta_k_d (K,) for one joint; (K, n) for n >= 2 joints, on the joints vsj_link_i,
    `stiffness_joint`_i per joint (contract.reference_joint_names(n)), joint 1 first.
    """
    msg = JointTrajectory()
    ns_to_stamp(stamp_ns_, msg.header.stamp)
    if np.ndim(q_d) == 2:
        n = np.shape(q_d)[1]
        msg.joint_names = [name + contract.joint_suffix(i, n) for i in range(1, n + 1)
                           for name in (contract.JOINT_LINK, stiffness_joint)]

        def row(a, b, k):
            return [float(v) for pair in zip(a[k], b[k]) for v in pair]
    else:
        msg.joint_names = [contract.JOINT_LINK, stiffness_joint]

        def row(a, b, k):
            return [float(a[k]), float(b[k])]
    points = []
    for k, t in enumerate(np.asarray(times, dtype=float)):
        sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
        p = JointTrajectoryPoint(positions=row(q_d, theta_k_d, k),
                                 time_from_start=Duration(sec=sec, nanosec=nsec))
        if dq_d is not None:
            p.velocities = row(dq_d, dtheta_k_d, k)
        points.append(p)
    msg.points = points
    return msg


# --- /diagnostics -------------------------------------------------------------------------------
def diagnostic_array(name, hardware_id, level, message, values, stamp):
    """One DiagnosticStatus in a DiagnosticArray; `values` {key: value} become KeyValues."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level,
                              message=message,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg

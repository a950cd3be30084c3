"""`vsj-reference`: publishes a desired trajectory on /vsj/reference as one JointTrajectory.

Profiles (`profile`), each for both outputs with the parameters `q.*` and `theta_k.*`:
  paper     Section IV: q_d = 1 + 0.1745 sin t, theta_kd the seven smoothed steps (rad);
  arm       the two-joint arm's reference (profiles.ARM_PROFILES; rad): joint 1 the paper's,
            joint 2 the paper's q_d - 0.5 rad with its theta_kd, one JointTrajectory over
            contract.reference_joint_names(2) (vsj_link_1, vsj_stiffness_motor_1, ...);
  constant  `offset`;
  sine      `offset + amplitude sin(2 pi frequency_hz t)`;
  step      `offset` -> `offset + amplitude` by a quintic smoothstep over
            [`step_time`, `step_time + step_duration`];
  file      the points of the CSV file `file` (vsj_ppc_ros.reference.load_csv: header
            t,q_d,theta_kd[,dq_d,dtheta_kd] in s, rad, rad/s), published as they are
            (its own times; PCHIP slopes where it has no velocities); `duration`,
            `sample_dt` and the q.* / theta_k.* values do not apply, theta_kd is in rad.
`units`: `rad` (the theta_k values are stiffness motor angles, joint vsj_stiffness_motor) or
`stiffness` (the theta_k values are joint stiffness in Nm/rad, joint vsj_stiffness; the
controller converts with the exact inverse of eq 9). A profile whose theta_k (after that
conversion) leaves `theta_k_limits` (the actuator's hard stops, limits 11-12) is refused at
start with the achievable range in the chosen unit.

The trajectory of a formula profile is sampled every `sample_dt` for `duration` with
velocities (so the controller's cubic Hermite interpolation reproduces it to O(dt^4)); every
trajectory is stamped 0: it starts on receipt, i.e. at the controller's activation. A file
that cannot be read or is not a reference is refused at start with the parameter, its value
and what is wrong (file, line, column). It is published once, as soon as the
controller (`wait_for_node`, default vsj_ppc) subscribes; the node then stays up
(publishing again would restart it).
"""
import dataclasses
import sys

import numpy as np
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import spin_node
from vsj_msgs_py.params import ParamSet, ParamSpec
from vsj_msgs_py.views import trajectory_msg
from vsj_ppc_ros import profiles
from vsj_ppc_ros.reference import TrajectoryError, load_csv, sampled
from vsj_ppc_ros.schema import STIFFNESS_MAP_SPECS

PROFILES = ('paper', 'arm', 'constant', 'sine', 'step', 'file')
_FIXED = ('paper', 'arm')       # profiles in rad whatever `units` says


def _output_specs(name, unit_doc, offset):
    return [
        ParamSpec(f'{name}.offset', offset, f'{name}: offset / constant value', unit_doc,
                  read_only=True),
        ParamSpec(f'{name}.amplitude', 0.0, f'{name}: sine amplitude or step height',
                  unit_doc, read_only=True),
        ParamSpec(f'{name}.frequency_hz', 0.0, f'{name}: sine frequency', 'Hz', lo=0.0,
                  hi=1000.0, read_only=True),
    ]


REFERENCE_PARAM_SPECS = [
    ParamSpec('profile', 'paper', 'reference profile', choices=PROFILES, read_only=True),
    ParamSpec('file', '', 'profile file: the CSV reference to publish (header '
              't,q_d,theta_kd[,dq_d,dtheta_kd]; s, rad, rad/s)', read_only=True),
    ParamSpec('units', 'rad', 'theta_k values in rad (stiffness motor angle) or as joint '
              'stiffness in Nm/rad', choices=('rad', 'stiffness'), read_only=True),
    ParamSpec('duration', 10.0, 'length of the published trajectory', 's', lo=0.0, hi=3600.0,
              lo_open=True, read_only=True),
    ParamSpec('sample_dt', 0.001, 'spacing of the trajectory points', 's', lo=1e-4, hi=1.0,
              read_only=True),
    ParamSpec('step_time', 1.0, 'step profile: start of the step', 's', lo=0.0,
              read_only=True),
    ParamSpec('step_duration', 0.5, 'step profile: length of the smoothstep', 's', lo=0.0,
              lo_open=True, read_only=True),
    ParamSpec('wait_for_node', 'vsj_ppc', 'publish once a subscriber of this node name is '
              'matched (a recorder subscribing first must not get the only copy); empty: '
              'the first subscriber', read_only=True),
    ParamSpec('theta_k_limits', [contract.THETA_K_MIN, contract.THETA_K_MAX],
              'achievable theta_k (the actuator hard stops)', 'rad', lo=0.0,
              hi=contract.theta_k_upper_bound(), lo_open=True, hi_open=True, length=2,
              read_only=True),
] + [dataclasses.replace(spec, read_only=True) for spec in STIFFNESS_MAP_SPECS] + _output_specs('q', 'rad', 1.0) + _output_specs('theta_k', 'rad or Nm/rad', 2.15)


def profile_function(values):
    """t (array) -> (q_d, theta_k channel) for a parameter set (theta_k in `units`)."""
    kind = values['profile']
    if kind == 'paper':
        return profiles.paper_reference

    def channel(name):
        off, amp, f = (values[f'{name}.{k}'] for k in ('offset', 'amplitude', 'frequency_hz'))
        if kind == 'constant':
            return lambda t: profiles.constant(t, off)
        if kind == 'sine':
            return lambda t: profiles.sine(t, off, amp, f)
        return lambda t: profiles.smoothed_step(t, off, amp, values['step_time'],
                                                values['step_duration'])
    q, tk = channel('q'), channel('theta_k')
    return lambda t: (q(t), tk(t))


def check_limits(values, theta_k_channel):
    """Refuse a theta_k channel (rad or Nm/rad) outside what the hard stops allow."""
    geometry = tuple(values[f'stiffness_map.{k}'] for k in ('K_E', 'Delta', 'n'))
    lo, hi = values['theta_k_limits']
    stiff = values['units'] == 'stiffness' and values['profile'] not in _FIXED
    if stiff:
        lo_v, hi_v = (contract.stiffness(v, *geometry) for v in (lo, hi))
        unit = 'Nm/rad'
    else:
        lo_v, hi_v, unit = lo, hi, 'rad'
    vmin, vmax = float(np.min(theta_k_channel)), float(np.max(theta_k_channel))
    if vmin < lo_v or vmax > hi_v:
        what = (f'parameter file = {values["file"]!r}' if values['profile'] == 'file'
                else 'parameters theta_k.*')
        raise ValueError(f'{what} refused: the {values["profile"]} profile spans '
                         f'[{vmin:.6g}, {vmax:.6g}] {unit}; the actuator allows '
                         f'[{lo_v:.6g}, {hi_v:.6g}] {unit} (theta_k_limits = {[lo, hi]} rad)')


def file_trajectory(values):
    """The Trajectory of the `file` profile, or ValueError naming the parameter, its value
    and what is wrong (vsj_ppc_ros.reference.load_csv)."""
    path = values['file']
    if values['units'] != 'rad':
        raise ValueError(f'parameter units = {values["units"]!r} refused with profile file: '
                         'the file\'s theta_kd column is in rad')
    if not path:
        raise ValueError("parameter file = '' refused: profile file needs the path of a CSV "
                         'reference (-p file:=PATH)')
    try:
        return load_csv(path)
    except TrajectoryError as exc:
        raise ValueError(f'parameter file = {path!r} refused: {exc}') from None


def build_message(values):
    """The JointTrajectory a parameter set describes (stamp 0: start on receipt)."""
    if values['profile'] == 'arm':
        trajs = [sampled(f, values['duration'], values['sample_dt'])
                 for f in profiles.ARM_PROFILES]
        for traj in trajs:
            check_limits(values, traj.positions[:, 1])

        def cols(kind, k):
            return np.column_stack([getattr(traj, kind)[:, k] for traj in trajs])
        return trajectory_msg(trajs[0].times, cols('positions', 0), cols('positions', 1),
                              cols('velocities', 0), cols('velocities', 1))
    if values['profile'] == 'file':
        traj = file_trajectory(values)
    else:
        fn = profile_function(values)
        dt = values['sample_dt'] if values['profile'] != 'constant' else values['duration']
        traj = sampled(fn, values['duration'], dt)
    check_limits(values, traj.positions[:, 1])
    joint = (contract.JOINT_STIFFNESS if values['units'] == 'stiffness'
             and values['profile'] not in _FIXED else contract.JOINT_STIFFNESS_MOTOR)
    return trajectory_msg(traj.times, traj.positions[:, 0], traj.positions[:, 1],
                          traj.velocities[:, 0], traj.velocities[:, 1], stiffness_joint=joint)


class VsjReferenceNode(Node):
    """Publishes one trajectory once its consumer is matched (see the module docstring)."""

    def __init__(self, node_name='vsj_reference', **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._params = ParamSet(self, REFERENCE_PARAM_SPECS)
            self._msg = build_message(self._params.values)
        except ValueError:
            self.destroy_node()         # a refused start leaves no node in the graph
            raise
        self._pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                          qos.REFERENCE_QOS)
        self.published = False
        self._timer = self.create_timer(0.01, self._publish_when_matched)

    def _controller_matched(self):
        wanted = self._params['wait_for_node']
        if not wanted:
            return self._pub.get_subscription_count() > 0
        # The node's subscription in the graph, and this publisher matched with it.
        infos = qos.matched_readers(self, self._pub)
        return infos is not None and any(info.node_name == wanted for info in infos)

    def _publish_when_matched(self):
        if self.published or not self._controller_matched():
            return
        self._pub.publish(self._msg)
        self.published = True
        self._timer.cancel()
        end = self._msg.points[-1].time_from_start
        self.get_logger().info(f'published {self._params["profile"]} reference: '
                               f'{len(self._msg.points)} points to '
                               f'{end.sec + end.nanosec * 1e-9:g} s (start on receipt)')


def main(args=None):
    """Console script `vsj-reference` (accepts --ros-args ... and --executor events|single)."""
    return spin_node(VsjReferenceNode, args, 'vsj-reference')


if __name__ == '__main__':
    sys.exit(main())

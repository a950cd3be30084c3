"""`vsj-reference`: publishes a desired trajectory on /vsj/reference as one JointTrajectory.

Profiles (parameter `profile`): `paper` (Section IV: q_d = 1 + 0.1745 sin t, theta_kd the
seven smoothed steps), `constant` (setpoint `q_d`, `theta_k_d`). The trajectory is sampled
every `sample_dt` for `duration` with velocities (so the controller's cubic Hermite
interpolation reproduces the profile to O(dt^4)) and stamped 0 ("start on receipt").
It is published once, as soon as a subscriber (the controller) is matched, then the node
stays up (publishing again would restart the trajectory on receipt).
"""
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import use_localhost_discovery
from vsj_msgs_py.params import ParamSet, ParamSpec
from vsj_msgs_py.views import trajectory_msg
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import sampled

REFERENCE_PARAM_SPECS = [
    ParamSpec('profile', 'paper', 'reference profile', choices=('paper', 'constant'),
              read_only=True),
    ParamSpec('duration', 10.0, 'length of the published trajectory', 's', lo=0.0, hi=3600.0,
              lo_open=True, read_only=True),
    ParamSpec('sample_dt', 0.001, 'spacing of the trajectory points', 's', lo=1e-4, hi=1.0,
              read_only=True),
    ParamSpec('q_d', 1.0, 'constant profile: link angle', 'rad', lo=-10.0, hi=10.0,
              read_only=True),
    ParamSpec('theta_k_d', 2.15, 'constant profile: stiffness motor angle', 'rad', lo=0.0,
              hi=2.5, lo_open=True, hi_open=True, read_only=True),
]


def profile_trajectory(values):
    """The Trajectory a parameter set describes (times from 0)."""
    if values['profile'] == 'paper':
        return sampled(paper_reference, values['duration'], values['sample_dt'])
    return sampled(lambda t: (np.full_like(t, values['q_d']),
                              np.full_like(t, values['theta_k_d'])),
                   values['duration'], values['duration'])


class VsjReferenceNode(Node):
    def __init__(self, node_name='vsj_reference', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = ParamSet(self, REFERENCE_PARAM_SPECS)
        traj = profile_trajectory(self._params.values)
        self._msg = trajectory_msg(traj.times, traj.positions[:, 0], traj.positions[:, 1],
                                   traj.velocities[:, 0], traj.velocities[:, 1])
        self._pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                          qos.REFERENCE_QOS)
        self.published = False
        self._timer = self.create_timer(0.01, self._publish_when_matched)

    def _publish_when_matched(self):
        if self.published or self._pub.get_subscription_count() == 0:
            return
        self._pub.publish(self._msg)
        self.published = True
        self._timer.cancel()
        self.get_logger().info(f'published {self._params["profile"]} reference: '
                               f'{len(self._msg.points)} points over '
                               f'{self._params["duration"]:g} s (start on receipt)')


def main(args=None):
    use_localhost_discovery()
    rclpy.init(args=args)
    node = None
    try:
        node = VsjReferenceNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f'vsj-reference: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""`vsj-sim-drive`: drive a lockstep simulator step by step from its own node (or process).

For every distinct state stamp on /vsj/joint_states it records the state and answers with one
voltage command from `policy(t, x) -> (u_m, u_k)` (constant by default; for a simulator of
N joints, `joints=N`: x the 6N state, the policy's 2N voltages), until `steps`
commands have been sent and the resulting state has arrived. Repeated stamps (the
simulator's republish while waiting) are ignored, as the lockstep protocol requires.

Usage (simulator in another process):
    vsj-sim --ros-args -p mode:=lockstep &
    vsj-sim-drive --steps 10000 --u-m 3.5 --u-k 0.8 [--out states.csv]
"""
import argparse
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import use_localhost_discovery
from vsj_msgs_py.views import MessageError, joint_state_to_arrays, stamp_ns, voltages_msg


def constant_policy(u_m=0.0, u_k=0.0, *more):
    """A policy that always answers (u_m, u_k) [V] (or the 2N voltages u_m_1, u_k_1, u_m_2,
    ... of N joints)."""
    u = (u_m, u_k) + more

    def policy(t, x):
        return u
    return policy


class LockstepDriver(Node):
    """Answers each new state with one command; `done` completes after `steps` steps.

    Records `t` (steps+1,) [s] (state stamps), `x` (steps+1, 6N) and `u` (steps, 2N) [V]
    for a simulator of N = `joints` joints. `wall_first_s` / `wall_last_s`: wall time of the
    first and the last state received.
    """

    def __init__(self, steps, policy=None, node_name='vsj_sim_driver', joints=1, **kwargs):
        super().__init__(node_name, **kwargs)
        self.steps = int(steps)
        self.joints = int(joints)
        self.policy = policy or constant_policy(*(0.0,) * contract.command_dim(joints))
        self.t = np.zeros(self.steps + 1)
        self.x = np.zeros((self.steps + 1, contract.state_dim(joints)))
        self.u = np.zeros((self.steps, contract.command_dim(joints)))
        self.received = 0
        self.ignored_repeats = 0
        self.done = Future()
        self.wall_first_s = self.wall_last_s = None
        self._last_stamp = None
        self._cmd = Float64MultiArray()
        self._pub = self.create_publisher(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                          qos.COMMAND_QOS)
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self._on_state,
                                 qos.STATE_QOS)

    def _on_state(self, msg):
        stamp = stamp_ns(msg)
        if stamp == self._last_stamp:
            self.ignored_repeats += 1
            return
        if self.done.done():
            return
        try:
            x, _ = joint_state_to_arrays(msg, self.joints)
        except MessageError as exc:
            self.get_logger().warning(f'ignored malformed state: {exc}')
            return
        self._last_stamp = stamp
        k = self.received
        now = time.perf_counter()
        if k == 0:
            self.wall_first_s = now
        self.t[k] = stamp * 1e-9
        self.x[k] = x
        self.received += 1
        if k == self.steps:
            self.wall_last_s = now
            self.done.set_result(True)
            return
        u = self.policy(self.t[k], x)
        self.u[k] = u
        self._pub.publish(voltages_msg(u, self._cmd))

    def steps_per_second(self):
        """Lockstep throughput over the run (first state to last state) [steps/s]."""
        if self.wall_last_s is None or self.wall_last_s == self.wall_first_s:
            return float('nan')
        return self.steps / (self.wall_last_s - self.wall_first_s)


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=10000)
    parser.add_argument('--u-m', type=float, default=0.0, help='link motor voltage [V]')
    parser.add_argument('--u-k', type=float, default=0.0, help='stiffness motor voltage [V]')
    parser.add_argument('--timeout', type=float, default=120.0, help='give up after [s]')
    parser.add_argument('--out', help='write t, x, u as CSV here')
    argv = sys.argv[1:] if args is None else args
    ros_args = rclpy.utilities.remove_ros_args(['vsj-sim-drive'] + list(argv))[1:]
    opts = parser.parse_args(ros_args)
    use_localhost_discovery()
    rclpy.init(args=['vsj-sim-drive'] + list(argv))
    node = None
    try:
        node = LockstepDriver(opts.steps, constant_policy(opts.u_m, opts.u_k))
        rclpy.spin_until_future_complete(node, node.done, timeout_sec=opts.timeout)
        if not node.done.done():
            print(f'vsj-sim-drive: timed out after {opts.timeout} s with {node.received} '
                  'states (is `vsj-sim --ros-args -p mode:=lockstep` running on this '
                  'ROS_DOMAIN_ID?)', file=sys.stderr)
            return 1
        result = {'steps': opts.steps, 'steps_per_s': node.steps_per_second(),
                  'sim_time_s': node.t[-1] - node.t[0], 'final_state': node.x[-1].tolist(),
                  'ignored_repeats': node.ignored_repeats}
        print(json.dumps(result))
        if opts.out:
            header = 't,' + ','.join(contract.STATE_LABELS) + ',u_m,u_k'
            u = np.vstack([node.u, [np.nan, np.nan]])
            np.savetxt(opts.out, np.column_stack([node.t, node.x, u]), delimiter=',',
                       header=header, comments='')
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())

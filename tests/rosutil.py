"""In-process ROS helpers for the tests: one rclpy Context per test, waits with deadlines,
a listener of a simulator's topics, and a lockstep simulator process driven from this one."""
import contextlib
import os
import subprocess
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import close_executor


@contextlib.contextmanager
def ros_executor(*node_factories):
    """Fresh Context + SingleThreadedExecutor; yields (executor, context).

    Nodes added to the executor are destroyed and the context shut down on exit.
    """
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield executor, context
    finally:
        close_executor(executor, context)


def spin_until(executor, condition, timeout_s=10.0):
    """Spin until condition() is true; returns it (False on deadline). No bare sleeps."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        executor.spin_once(timeout_sec=min(0.05, remaining))
    return True


def spin_future(executor, future: Future, timeout_s=10.0):
    """Spin until the future is done or the deadline passes; returns future.done()."""
    executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    return future.done()


def node_names(context):
    """Names of the nodes the graph of `context` shows (read by a short-lived probe node)."""
    probe = Node('graph_probe', context=context)
    try:
        return probe.get_node_names()
    finally:
        probe.destroy_node()


class SimListener(Node):
    """Collects a simulator's states, stiffness, clock, diagnostics and command timing;
    publishes raw commands and disturbance torques. For `joints` N >= 2 the per-joint topics:
    `stiffness_by_joint[i - 1]`, `dist_pubs[i - 1]` (`stiffness`, `dist_pub`: joint 1's)."""

    def __init__(self, context, joints=1):
        super().__init__('test_listener', context=context)
        self.states, self.clock, self.diag, self.timing = [], [], [], []
        self.stiffness_by_joint = [[] for _ in range(joints)]
        self.stiffness = self.stiffness_by_joint[0]
        sub = qos.contract_subscription
        sub(self, JointState, contract.TOPIC_JOINT_STATES, self.states.append)
        sub(self, DiagnosticArray, contract.TOPIC_DIAGNOSTICS, self.diag.append)
        sub(self, Float64MultiArray, contract.TOPIC_COMMAND_TIMING, self.timing.append)
        self.create_subscription(Clock, contract.TOPIC_CLOCK, self.clock.append, 10)
        self.cmd_pub = qos.contract_publisher(self, Float64MultiArray,
                                              contract.TOPIC_VOLTAGE_COMMAND)
        self.dist_pubs = []
        for i in range(1, joints + 1):
            sub(self, Float64, contract.TOPIC_STIFFNESS, self.stiffness_by_joint[i - 1].append,
                joint=(i, joints))
            self.dist_pubs.append(qos.contract_publisher(self, Float64,
                                                         contract.TOPIC_DISTURBANCE,
                                                         joint=(i, joints)))
        self.dist_pub = self.dist_pubs[0]

    def send(self, data):
        self.cmd_pub.publish(Float64MultiArray(data=[float(v) for v in data]))

    def last_diag_values(self):
        status = self.diag[-1].status[0]
        return {kv.key: kv.value for kv in status.values}, status


def drive_simulator_process(ros_args, steps, policy, joints=1):
    """`vsj-sim --ros-args *ros_args` (a lockstep simulator) in its own process, driven for
    `steps` steps by a LockstepDriver here; returns (its states (steps+1, 6N), its output).
    Asserts it was driven and exited cleanly on SIGTERM."""
    from vsj_sim_ros.driver import LockstepDriver

    exe = os.path.join(os.path.dirname(sys.executable), 'vsj-sim')
    proc = subprocess.Popen([exe, '--ros-args', *ros_args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        with ros_executor() as (executor, context):
            driver = LockstepDriver(steps, policy, joints=joints, context=context)
            executor.add_node(driver)
            assert spin_future(executor, driver.done, 30.0), 'separate simulator not driven'
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
    assert proc.returncode in (0, -15), out
    return driver.x.copy(), out

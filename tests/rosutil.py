"""In-process ROS helpers for the tests: one rclpy Context per test, waits with deadlines."""
import contextlib
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future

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

"""Process environment and node entry points shared by every console script.

Localhost-only discovery unless the user chose otherwise, an executor choice
(`--executor events|single`), and `spin_node`, the demo_nodes_py main() shape
(init, spin, KeyboardInterrupt/ExternalShutdownException, destroy, try_shutdown) written
once for all nodes.
"""
import argparse
import os
import sys

EXECUTORS = ('events', 'single')


def use_localhost_discovery():
    """Default ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST (call before rclpy.init)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def make_executor(kind='events', context=None):
    """rclpy.experimental.EventsExecutor ('events', C++ event queue: ~4x the lockstep
    throughput of the Python executor here) or rclpy's SingleThreadedExecutor ('single')."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'executor {kind!r}: one of {EXECUTORS}')


def spin_node(node_factory, args=None, prog='vsj-node'):
    """Run one node until Ctrl-C / SIGTERM / shutdown; returns the process exit code.

    `args` are the command line arguments after the program name (default sys.argv[1:]);
    ROS arguments (--ros-args ...) go to rclpy, `--executor` is ours. A ValueError from the
    node's constructor (a refused parameter) prints its message and returns 2.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    argv = [prog] + (sys.argv[1:] if args is None else list(args))
    parser = argparse.ArgumentParser(prog=prog)
    parser.add_argument('--executor', choices=EXECUTORS, default='events',
                        help='rclpy executor (default: events)')
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    use_localhost_discovery()
    rclpy.init(args=argv)
    node = executor = None
    try:
        node = node_factory()
        executor = make_executor(opts.executor)
        executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin() of rclpy 7.1.6 never serves the node
        # when it is the only thing in the process (measured), spin_once(timeout) does.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:              # a refused parameter value
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

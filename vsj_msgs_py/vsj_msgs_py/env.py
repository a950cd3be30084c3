"""Process environment and node entry points shared by every console script.

Localhost-only discovery unless the user chose otherwise, an executor choice
(`--executor events|single`), and `spin_node`, the demo_nodes_py main() shape
(init, spin, KeyboardInterrupt/ExternalShutdownException, destroy, try_shutdown) written
once for all nodes.
"""
import argparse
import gc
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


def close_executor(executor, context=None):
    """Remove and destroy every node of `executor`, shut it down, then `context` if given."""
    import rclpy

    for node in list(executor.get_nodes()):
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    if context is not None:
        rclpy.try_shutdown(context=context)


def set_realtime_priority(priority, prog='vsj-node'):
    """SCHED_FIFO at `priority` (1..99) for this thread and the threads created after it
    (rclpy's and the DDS ones, hence before rclpy.init). Returns True if set; prints why not
    otherwise (no CAP_SYS_NICE / rtprio limit) and the process goes on unprivileged."""
    if not 1 <= int(priority) <= 99:
        raise ValueError(f'--rt-priority {priority} refused: allowed 1..99 (0 = off)')
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (PermissionError, OSError, AttributeError) as exc:
        print(f'{prog}: --rt-priority {priority} not applied ({exc}); running with the '
              f'normal scheduler', file=sys.stderr)
        return False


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
    parser.add_argument('--rt-priority', type=int, default=0, metavar='1..99',
                        help='run the process under SCHED_FIFO at this priority (as '
                        'ros2_control\'s loop does); needs CAP_SYS_NICE; 0 = off (default)')
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    if opts.rt_priority:
        set_realtime_priority(opts.rt_priority, prog)
    use_localhost_discovery()
    rclpy.init(args=argv)
    node = executor = None
    try:
        node = node_factory()
        executor = make_executor(opts.executor)
        executor.add_node(node)
        # Everything built so far (modules, node, messages) lives for the whole run: moved out
        # of the cyclic collector's generations, a full collection during the loop does not
        # walk it (a 1 kHz loop otherwise sees tens of ms pauses).
        gc.freeze()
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

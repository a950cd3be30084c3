"""Process environment and node entry points shared by every console script.

Localhost-only discovery unless the user chose otherwise, an executor choice
(`--executor events|single`), and `spin_node`, the demo_nodes_py main() shape
(init, spin, KeyboardInterrupt/ExternalShutdownException, destroy, try_shutdown) written
once for all nodes.
"""
import argparse
import gc
import os
import signal
import sys

EXECUTORS = ('events', 'single')


def use_localhost_discovery():
    """Default ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST (call before rclpy.init)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def nodes_on_domain(domain_id, wait_s=1.0):
    """Names of the nodes that other processes have on ROS domain `domain_id`, as a
    participant of its own (a fresh rclpy Context on that domain, localhost discovery as the
    environment says) sees them after `wait_s` [s]: [(namespace, name), ...], sorted."""
    import time

    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain_id))
    me = f'vsj_domain_probe_{os.getpid()}'
    try:
        node = rclpy.create_node(me, context=context)
        try:
            deadline = time.monotonic() + wait_s
            seen = set()
            while time.monotonic() < deadline:   # the graph fills as discovery answers
                seen |= {(ns, n) for n, ns in node.get_node_names_and_namespaces()
                         if n != me}
                time.sleep(0.05)
            return sorted(seen)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def free_domain_id(lo, hi, wait_s=1.0, tries=8, rng=None):
    """A ROS domain in lo..hi on which no other process has a node, chosen at random.

    Random, not by pid: identical containers started together have identical pids, and two
    test runs on one domain see each other's states and commands (on a shared host's
    loopback). Each candidate is probed with `nodes_on_domain(wait_s)`; after `tries` busy
    ones the last candidate is returned. Returns (domain_id, {busy domain: its nodes})."""
    import random

    rng = rng or random.SystemRandom()
    busy = {}
    candidates = rng.sample(range(lo, hi + 1), min(tries, hi - lo + 1))
    for domain in candidates:
        found = nodes_on_domain(domain, wait_s)
        if not found:
            return domain, busy
        busy[domain] = found
    return candidates[-1], busy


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


def lock_memory(prog='vsj-node'):
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop. Returns True if set;
    prints why not otherwise (needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK)."""
    import ctypes
    import ctypes.util

    libc = ctypes.CDLL(ctypes.util.find_library('c'), use_errno=True)
    if libc.mlockall(1 | 2) == 0:                    # MCL_CURRENT | MCL_FUTURE
        return True
    err = ctypes.get_errno()
    print(f'{prog}: --mlockall not applied ({os.strerror(err)}); memory may be paged',
          file=sys.stderr)
    return False


def pin_to_cpus(cpus, prog='vsj-node'):
    """CPU affinity of the process (and the threads created after it) to `cpus`."""
    try:
        os.sched_setaffinity(0, set(cpus))
        return True
    except (OSError, ValueError) as exc:
        print(f'{prog}: --cpus {sorted(cpus)} not applied ({exc})', file=sys.stderr)
        return False


def node_arguments(prog, args=None, extra=None):
    """Parse the non-ROS command line of a node process: --executor, --rt-priority,
    --mlockall, --cpus and, through `extra(parser)`, a script's own options. Returns
    (options, argv for rclpy.init)."""
    from rclpy.utilities import remove_ros_args

    argv = [prog] + (sys.argv[1:] if args is None else list(args))
    parser = argparse.ArgumentParser(prog=prog)
    parser.add_argument('--executor', choices=EXECUTORS, default='events',
                        help='rclpy executor (default: events)')
    parser.add_argument('--rt-priority', type=int, default=0, metavar='1..99',
                        help='run the process under SCHED_FIFO at this priority (as '
                        'ros2_control\'s loop does); needs CAP_SYS_NICE; 0 = off (default)')
    parser.add_argument('--mlockall', action='store_true',
                        help='lock the process memory (mlockall); needs CAP_IPC_LOCK')
    parser.add_argument('--cpus', type=lambda t: [int(c) for c in t.split(',')],
                        default=None, metavar='0,1', help='CPU affinity of the process')
    if extra is not None:
        extra(parser)
    return parser.parse_args(remove_ros_args(argv)[1:]), argv


def spin_node(node_factory, args=None, prog='vsj-node'):
    """Run one node until Ctrl-C / SIGTERM / shutdown; returns the process exit code."""
    return spin_nodes([node_factory], args, prog)


def spin_nodes(node_factories, args=None, prog='vsj-node', options=None):
    """Run nodes on one executor until Ctrl-C / SIGTERM / shutdown; returns the exit code.

    `args` are the command line arguments after the program name (default sys.argv[1:]);
    ROS arguments (--ros-args ...) go to rclpy, the options of `node_arguments` are ours
    (or pass `options` = the (namespace, argv) of node_arguments(...) already parsed).
    Each factory() returns a Node, built after rclpy.init. A ValueError from a node's
    constructor (a refused parameter) prints its message and returns 2.

    SIGINT and SIGTERM only set a flag that the spin loop reads (within 0.1 s): neither
    rclpy's handlers nor a KeyboardInterrupt run, since either, landing while the C++
    executor is inside a callback, raises through it (a traceback instead of a clean exit).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    opts, argv = options if options is not None else node_arguments(prog, args)
    if opts.rt_priority:
        set_realtime_priority(opts.rt_priority, prog)
    if opts.cpus:
        pin_to_cpus(opts.cpus, prog)
    use_localhost_discovery()
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = None
    try:
        for factory in node_factories:
            nodes.append(factory())
        executor = make_executor(opts.executor)
        for node in nodes:
            executor.add_node(node)
        # Everything built so far (modules, nodes, messages) lives for the whole run: moved
        # out of the cyclic collector's generations, a full collection during the loop does
        # not walk it (a 1 kHz loop otherwise sees tens of ms pauses).
        gc.freeze()
        if opts.mlockall:
            lock_memory(prog)
        # spin_once in a loop: EventsExecutor.spin() of rclpy 7.1.6 never serves the node
        # when it is the only thing in the process (measured), spin_once(timeout) does.
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:              # a refused parameter value
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        # Done: a late signal is ignored. (Python's finalization resets its own handlers to
        # SIG_DFL, and a signal then would kill the process: exit code -2 after a clean stop.)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    return 0

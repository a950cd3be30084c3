"""In-process closed loop for tests: simulator + controller (+ reference) in lockstep.

    from vsj_bringup.harness import closed_loop
    with closed_loop(sim={'rate_hz': 10000.0}, ppc={'voltage_limit': 1000.0},
                     reference='paper') as loop:
        run = loop.run(seconds=2.0)
    run.t, run.x, run.u, run.signals['ratio_q'], run.reference

Each `closed_loop` gets its own rclpy Context (and, unless given, the process's
ROS_DOMAIN_ID), one executor and a recorder node that subscribes to the
contract topics with deep queues, so what it returns is what went over the wire. The
executor is rclpy.experimental.EventsExecutor by default (about 4x the lockstep throughput
of SingleThreadedExecutor here); pass executor='single' for the Python one.
"""
import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import close_executor, make_executor
from vsj_msgs_py.views import (command_from_msg, joint_state_to_arrays, stamp_ns,
                               trajectory_msg)
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import sampled
from vsj_sim_ros.sim_node import VsjSimNode

_DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class LoopRun:
    """What one run recorded. Rows are steps; signals columns are labelled."""

    t: np.ndarray               # (K,) state stamps [s]
    x: np.ndarray               # (K, 6) states
    u: np.ndarray               # (C, 2) voltage commands [V], in order
    signal_array: np.ndarray    # (S, L) /vsj/ppc/signals rows
    labels: tuple
    wall_time_s: float
    sim_stats: dict = field(default_factory=dict)
    ppc_stats: dict = field(default_factory=dict)

    @property
    def signals(self):
        """{label: column (S,)} of /vsj/ppc/signals."""
        return {lab: self.signal_array[:, i] for i, lab in enumerate(self.labels)}

    @property
    def reference(self):
        """(S, 2) reference (q_d, theta_k_d) [rad] the controller used at each signals row."""
        s = self.signals
        return np.column_stack([s['q_d'], s['theta_k_d']])


class _Recorder(Node):
    def __init__(self, context):
        super().__init__('vsj_harness_recorder', context=context)
        self.t, self.x, self.u, self.sig = [], [], [], []
        self.labels = contract.PPC_SIGNAL_LABELS
        self._last = None
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self._on_state, _DEEP)
        self.create_subscription(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                 lambda m: self.u.append(command_from_msg(m)), _DEEP)
        self.create_subscription(Float64MultiArray, contract.TOPIC_PPC_SIGNALS, self._on_sig,
                                 _DEEP)

    def _on_state(self, msg):
        stamp = stamp_ns(msg)
        if stamp == self._last:
            return                       # lockstep republish
        self._last = stamp
        x, _ = joint_state_to_arrays(msg)
        self.t.append(stamp * 1e-9)
        self.x.append(x)

    def _on_sig(self, msg):
        if msg.layout.dim:
            self.labels = tuple(msg.layout.dim[0].label.split(','))
        self.sig.append(list(msg.data))


class ReferencePublisher(Node):
    """Publishes one JointTrajectory `msg` on /vsj/reference once a subscriber is matched
    (`try_send`, called from the spin loop, returns True once it is sent)."""

    def __init__(self, context, msg):
        super().__init__('vsj_harness_reference', context=context)
        self.msg = msg
        self.pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                         qos.REFERENCE_QOS)
        self.sent = False

    def try_send(self):
        if not self.sent and self.pub.get_subscription_count() > 0:
            self.pub.publish(self.msg)
            self.sent = True
        return self.sent


def paper_trajectory_msg(duration_s=10.0, dt_s=1e-3):
    """The paper's q_d(t), theta_kd(t) as one JointTrajectory (with velocities)."""
    traj = sampled(paper_reference, duration_s, dt_s)
    return trajectory_msg(traj.times, traj.positions[:, 0], traj.positions[:, 1],
                          traj.velocities[:, 0], traj.velocities[:, 1])


class LoopHarness:
    """Simulator (lockstep) + controller + recorder in one executor; see `closed_loop`."""

    def __init__(self, context, sim=None, ppc=None, reference='paper', reference_duration=None,
                 executor='events'):
        self.context = context
        sim_params = {'mode': 'lockstep', **(sim or {})}
        ppc_params = {'use_sim_time': True, **(ppc or {})}
        self.rate_hz = float(sim_params.get('rate_hz', 1000.0))
        self.sim = VsjSimNode(context=context, parameter_overrides=_overrides(sim_params))
        self.ppc = VsjPpcNode(context=context, parameter_overrides=_overrides(ppc_params))
        self.recorder = _Recorder(context)
        self.executor = make_executor(executor, context)
        for node in (self.sim, self.ppc, self.recorder):
            self.executor.add_node(node)
        self.reference = None
        if reference is not None:
            if isinstance(reference, str) and reference == 'paper':
                reference = paper_trajectory_msg(reference_duration or 10.0)
            self.reference = ReferencePublisher(context, reference)
            self.executor.add_node(self.reference)

    def add_node(self, node):
        """Run a node of yours (created with context=loop.context) in the loop's executor."""
        self.executor.add_node(node)
        return node

    def spin_until(self, condition, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def run(self, steps=None, seconds=None, timeout_s=None):
        """Run until the simulator has made `steps` steps (or `seconds` simulated time).

        Returns a LoopRun of everything recorded since the harness started. Raises
        TimeoutError when the loop does not get there in `timeout_s` of wall time.
        """
        if steps is None:
            steps = int(round(seconds * self.rate_hz))
        target = self.sim.step_index + steps
        timeout_s = timeout_s or 30.0 + steps / 200.0
        t0 = time.perf_counter()

        def reached():
            if self.reference is not None:
                self.reference.try_send()
            return self.sim.step_index >= target and len(self.recorder.t) > target
        if not self.spin_until(reached, timeout_s):
            raise TimeoutError(f'closed loop reached step {self.sim.step_index} of {target} in '
                               f'{timeout_s} s (controller active: '
                               f'{self.ppc.controller.active})')
        # Let the last command/signals arrive at the recorder.
        self.spin_until(lambda: len(self.recorder.sig) >= len(self.recorder.u) > 0, 2.0)
        return self.result(time.perf_counter() - t0)

    def result(self, wall_time_s=float('nan')):
        rec = self.recorder
        return LoopRun(t=np.array(rec.t), x=np.array(rec.x).reshape(-1, 6),
                       u=np.array(rec.u).reshape(-1, 2),
                       signal_array=np.array(rec.sig).reshape(len(rec.sig), -1),
                       labels=rec.labels, wall_time_s=wall_time_s,
                       sim_stats=self.sim.stats, ppc_stats=self.ppc.stats)

    def close(self):
        close_executor(self.executor)


def _overrides(params):
    return [Parameter(k, value=v) for k, v in params.items()]


@contextlib.contextmanager
def closed_loop(sim=None, ppc=None, reference='paper', reference_duration=None,
                domain_id=None, executor='events'):
    """Context manager yielding a LoopHarness on a fresh Context (see the module docstring).

    sim / ppc: parameter overrides of the simulator (mode is lockstep) and the controller;
    reference: 'paper', a trajectory_msgs/JointTrajectory, or None (publish your own from a
    node created with `context=loop.context` and added with `loop.add_node(node)`);
    executor: 'events' (rclpy.experimental.EventsExecutor) or 'single'.
    """
    context = rclpy.Context()
    kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
    rclpy.init(context=context, **kwargs)
    harness = None
    try:
        harness = LoopHarness(context, sim, ppc, reference, reference_duration, executor)
        yield harness
    finally:
        if harness is not None:
            harness.close()
        rclpy.try_shutdown(context=context)

"""Helpers of the fault-injection tests: an in-process loop with an optional lossy relay,
a monitor of everything on the wire (states, commands, signals, diagnostics, /rosout), the
gains to use where funnels must hold, and cross-process helpers.

Everything waits with deadlines (no bare sleeps); each Loop has its own rclpy Context.
"""
import contextlib
import os
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from vsj_bringup.faults import LossyRelay
from vsj_bringup.harness import paper_trajectory_msg
from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import close_executor, make_executor
from vsj_msgs_py.params import load_params_file
from vsj_msgs_py.views import MessageError, joint_state_to_arrays, stamp_ns
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_sim_ros.model import PAPER_INITIAL_STATE
from vsj_sim_ros.sim_node import VsjSimNode

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')
# VSJ_PPC_1KHZ: another tuned file to try (default: the repository's).
TUNED_1KHZ = os.environ.get('VSJ_PPC_1KHZ', os.path.join(CONFIG, 'ppc_1khz_exact.yaml'))
DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
RELAY_STATES = '/vsj/relay/joint_states'
RELAY_COMMANDS = '/vsj/relay/voltage_command'
IDX = contract.PPC_SIGNAL_INDEX
OUTPUTS = ('q', 'theta_k')


def holding_config():
    """(rate_hz, voltage_limit, ppc parameter dict, label) where the funnels hold in lockstep.

    The tuned 1 kHz gains (config/ppc_1khz_exact.yaml) with 24 V when they exist, else the
    paper's gains at 10 kHz with the 24 V supply (they hold there with the default neutral
    activation, docs/findings.md#sampling-rate; at 1 kHz they break the v_theta funnel at ~0.48 s).
    """
    if os.path.exists(TUNED_1KHZ):
        params = {k: v for k, v in load_params_file(TUNED_1KHZ, 'vsj_ppc').items()
                  if k != 'use_sim_time'}
        params['voltage_limit'] = 24.0
        return 1000.0, 24.0, params, (f'tuned 1 kHz gains ({os.path.relpath(TUNED_1KHZ, ROOT)}'
                                      f'), 24 V')
    return PAPER_10KHZ


# The paper's gains (config/ppc_paper.yaml defaults, funnel_init neutral) at 10 kHz with the
# CompAct-VSA's 24 V supply: every funnel holds on the paper's scenario
# (docs/findings.md#sampling-rate).
PAPER_10KHZ = (10000.0, 24.0, {'voltage_limit': 24.0}, "paper's gains at 10 kHz, 24 V")


def lockstep_configs():
    """{name: (rate_hz, voltage_limit, ppc parameters, label)}: the paper's gains at 10 kHz
    with 24 V, and the tuned 1 kHz gains with 24 V when config/ppc_1khz_exact.yaml exists."""
    configs = {'paper_10khz': PAPER_10KHZ}
    if os.path.exists(TUNED_1KHZ):
        configs['tuned_1khz'] = holding_config()
    return configs


def realtime_config():
    """(rate_hz, voltage_limit, ppc parameter dict, tuned?) for the real-time tests at 1 kHz
    (10 kHz is beyond a Python real-time loop), always with the 24 V supply: the tuned gains
    when they exist, else the paper's (at 1 kHz they violate the v_theta funnel at ~0.48 s;
    with on_violation=rearm they keep the joint near the reference: offline, law + model at
    1 kHz, 134 re-arms in 3 s and |e_q| <= 0.052 rad after 1 s)."""
    if os.path.exists(TUNED_1KHZ):
        return holding_config()[:3] + (True,)
    return 1000.0, 24.0, {'voltage_limit': 24.0}, False


def overrides(params):
    return [Parameter(k, value=v) for k, v in params.items()]


class Monitor(Node):
    """Records what goes over the wire: states (stamp [s], x, effort, wall time), commands
    (wall time, u_m, u_k), signals rows, diagnostics (latest per status name) and /rosout."""

    def __init__(self, context, state_topic=contract.TOPIC_JOINT_STATES,
                 command_topic=contract.TOPIC_VOLTAGE_COMMAND, name='fault_monitor'):
        super().__init__(name, context=context)
        self.states, self.commands, self.signals, self.logs = [], [], [], []
        self.diag, self.diag_history = {}, []
        self.malformed_states = 0
        self.republishes = 0           # lockstep states seen again (same stamp)
        self._last_stamp = None
        self.create_subscription(JointState, state_topic, self._on_state, DEEP)
        self.create_subscription(Float64MultiArray, command_topic, self._on_command, DEEP)
        self.create_subscription(Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                                 lambda m: self.signals.append(list(m.data)), DEEP)
        self.create_subscription(DiagnosticArray, contract.TOPIC_DIAGNOSTICS, self._on_diag,
                                 100)
        self.create_subscription(Log, '/rosout', self.logs.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def _on_state(self, msg):
        stamp = stamp_ns(msg)
        if stamp == self._last_stamp:
            self.republishes += 1                      # lockstep republish
            return
        try:
            x, effort = joint_state_to_arrays(msg)
        except MessageError:
            self.malformed_states += 1
            return
        self._last_stamp = stamp
        self.states.append((stamp * 1e-9, x, effort, time.monotonic()))

    def _on_command(self, msg):
        self.commands.append((time.monotonic(),) + tuple(msg.data))

    def _on_diag(self, msg):
        for st in msg.status:
            entry = {kv.key: kv.value for kv in st.values}
            entry['_level'] = int.from_bytes(st.level, 'little') if isinstance(
                st.level, bytes) else int(st.level)
            entry['_message'] = st.message
            self.diag[st.name] = entry
            self.diag_history.append((st.name, entry))

    def diag_of(self, kind):
        """Latest diagnostics of the status whose name contains `kind` ('PPC', 'simulator')."""
        for name, entry in self.diag.items():
            if kind in name:
                return entry
        return {}

    def warnings(self, node_name, text):
        """WARN (or worse) /rosout messages of `node_name` containing `text`."""
        return [m for m in self.logs if m.name == node_name and m.level >= Log.WARN
                and text in m.msg]

    def signal_array(self):
        return np.array(self.signals).reshape(len(self.signals), -1)

    def state_arrays(self):
        t = np.array([s[0] for s in self.states])
        x = np.array([s[1] for s in self.states]).reshape(-1, 6)
        eff = np.array([s[2] for s in self.states]).reshape(-1, 3)
        return t, x, eff


class ReferencePublisher(Node):
    """Publishes a reference to every new controller subscription (by endpoint GID), so a
    restarted controller gets it too (the reference topic is volatile)."""

    POLL_S = 0.02       # [s] between graph reads (polled between spins: 3 kHz of messages)

    def __init__(self, context, msg, name='fault_reference'):
        super().__init__(name, context=context)
        self.msg = msg
        self.pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                         qos.REFERENCE_QOS)
        self._served = set()
        self.sent = 0
        self._next_poll = 0.0

    def poll(self):
        now = time.monotonic()
        if now < self._next_poll:           # the graph is read at most every POLL_S
            return self.sent
        self._next_poll = now + self.POLL_S
        infos = qos.matched_readers(self, self.pub)    # None until matched with every one
        gids = {bytes(i.endpoint_gid) for i in infos or ()}
        if gids - self._served:
            self._served |= gids
            self.pub.publish(self.msg)
            self.sent += 1
        return self.sent


def spin_serving(executor, reference, condition, timeout_s):
    """Spin `executor` until `condition()` holds (True) or `timeout_s` [s] has passed
    (False), serving the reference of `reference` (a ReferencePublisher, or None) to any
    new controller between turns."""
    deadline = time.monotonic() + timeout_s
    while True:
        if reference is not None:
            reference.poll()
        if condition():
            return True
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)


class Loop:
    """Simulator + controller (+ relay) + monitor (+ reference) in one executor.

    `relay`: None, or LossyRelay keyword arguments; the controller is then remapped to the
    relay's topics and the simulator stays on the contract topics (so the monitor sees the
    true states and the commands the simulator receives).
    """

    def __init__(self, sim=None, ppc=None, relay=None, reference='paper', reference_s=10.0,
                 executor='events'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = make_executor(executor, self.context)
        self.sim_params = dict(sim or {})
        self.lockstep = self.sim_params.get('mode', 'lockstep') == 'lockstep'
        self.sim_params.setdefault('mode', 'lockstep')
        self.rate_hz = float(self.sim_params.get('rate_hz', 1000.0))
        ppc_params = {'use_sim_time': self.lockstep, 'diagnostics_period': 0.1, **(ppc or {})}
        self.sim = self.make_sim()
        cli = []
        self.relay = None
        if relay is not None:
            cli = ['--ros-args', '-r', f'{contract.TOPIC_JOINT_STATES}:={RELAY_STATES}',
                   '-r', f'{contract.TOPIC_VOLTAGE_COMMAND}:={RELAY_COMMANDS}']
            self.relay = LossyRelay(context=self.context, state_out=RELAY_STATES,
                                    command_in=RELAY_COMMANDS, **relay)
            self.executor.add_node(self.relay)
        self.ppc = VsjPpcNode(context=self.context, cli_args=cli or None,
                              parameter_overrides=overrides(ppc_params))
        self.monitor = Monitor(self.context)
        for node in (self.sim, self.ppc, self.monitor):
            self.executor.add_node(node)
        self.reference = None
        if reference is not None:
            msg = paper_trajectory_msg(reference_s) if isinstance(reference, str) else reference
            self.reference = ReferencePublisher(self.context, msg)
            self.executor.add_node(self.reference)

    def make_sim(self):
        return VsjSimNode(context=self.context,
                          parameter_overrides=overrides({'diagnostics_period': 0.1,
                                                         **self.sim_params}))

    def restart_sim(self):
        """The simulator dies and a new one starts (same parameters): time starts again."""
        # Stop its timers and let queued events drain first: the EventsExecutor may still
        # dispatch an event queued for a node that was removed.
        for timer in list(self.sim.timers):
            timer.cancel()
        old = self.sim
        self.spin_until(lambda: False, 0.1)
        self.executor.remove_node(old)
        self.spin_until(lambda: False, 0.05)
        old.destroy_node()
        self.sim = self.make_sim()
        self.executor.add_node(self.sim)
        return self.sim

    def add(self, node):
        self.executor.add_node(node)
        return node

    def spin_until(self, condition, timeout_s):
        return spin_serving(self.executor, self.reference, condition, timeout_s)

    def run_steps(self, steps, timeout_s=None):
        """Lockstep: until the simulator has made `steps` more steps (TimeoutError if not)."""
        target = self.sim.step_index + steps
        timeout_s = timeout_s or 60.0 + steps / 200.0
        if not self.spin_until(lambda: self.sim.step_index >= target, timeout_s):
            raise TimeoutError(f'loop at step {self.sim.step_index} of {target} after '
                               f'{timeout_s} s (controller active: '
                               f'{self.ppc.controller.active}, relay: '
                               f'{self.relay.stats if self.relay else None})')
        self.spin_until(lambda: False, 0.05)           # let the last messages arrive

    def run_seconds(self, seconds, timeout_s=None):
        self.run_steps(int(round(seconds * self.rate_hz)), timeout_s)

    def close(self):
        close_executor(self.executor, self.context)


@contextlib.contextmanager
def loop(**kwargs):
    lp = Loop(**kwargs)
    try:
        yield lp
    finally:
        lp.close()


def open_loop_q(x0, seconds, u=(0.0, 0.0), stamps=None):
    """q(t) [rad] of the plant from state x0 under a constant input u [V], by
    scipy.integrate.solve_ivp (DOP853, rtol 1e-11) on eqs (6)-(10) with Table I written
    here from the paper (C = 0, g = 9.81, no hard stop reached): an independent reference
    for what the simulator does while the controller's commands are replaced.
    `stamps`: times [s] after x0 to sample (default: the end only)."""
    from scipy.integrate import solve_ivp
    M, J_th, J_k, B_th, B_k = 0.162, 0.0575, 0.0062, 7.7781, 0.5262
    g_l = 2.0 * 9.81 * 0.3
    K_E, K_R, Delta, n, k_th, k_k = 1.62e-4, 2.4e-6, 0.015, 0.006, 1.4139, 0.6014

    def f(_t, x):
        q, dq, th, dth, tk, dtk = x
        d = Delta - n * tk
        tau_e = K_E * tk ** 2 / d ** 2 * (th - q)
        tau_r = K_R * tk * (th - q) ** 2 / d ** 3
        return [dq, (tau_e - g_l * np.sin(q)) / M, dth, (k_th * u[0] - B_th * dth - tau_e) / J_th,
                dtk, (k_k * u[1] - B_k * dtk - tau_r) / J_k]
    t_eval = np.asarray([seconds] if stamps is None else stamps, dtype=float)
    sol = solve_ivp(f, (0.0, seconds), list(x0), method='DOP853', rtol=1e-11, atol=1e-12,
                    t_eval=t_eval)
    return sol.y[0]


def max_abs_ratio(rows, loops=OUTPUTS):
    return {lp: float(np.max(np.abs(rows[:, IDX[f'ratio_{lp}']]))) if len(rows) else 0.0
            for lp in loops}


class FakePlant(Node):
    """Publishes chosen JointStates and references, records the controller's commands."""

    def __init__(self, context, name='fault_fake_plant'):
        super().__init__(name, context=context)
        self.commands = []
        self.pub = self.create_publisher(JointState, contract.TOPIC_JOINT_STATES, qos.STATE_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                             qos.REFERENCE_QOS)
        self.create_subscription(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                 lambda m: self.commands.append(tuple(m.data)), qos.COMMAND_QOS)

    def state(self, stamp_s, x=PAPER_INITIAL_STATE):
        from vsj_msgs_py.views import joint_state_msg
        self.pub.publish(joint_state_msg(x, (0.0, 0.0, 0.0), int(round(stamp_s * 1e9))))

    def raw_state(self, msg):
        self.pub.publish(msg)


def watchdog_delay(states, after_wall):
    """From the monitor's states: (stamp of the last state that carried a fresh command,
    stamp of the first state at 0 V after it, their difference [s], stamp of the state
    just before that first 0 V one), for the first 0 V
    state received after `after_wall` (monotonic). Measured on the simulator's stamps (its
    simulated time follows the wall clock in real time), not on receipt times: a monitor
    that lags would inflate those."""
    i_zero = next(i for i, s in enumerate(states) if s[3] > after_wall
                  and s[2][1] == 0.0 and s[2][2] == 0.0)
    i = i_zero - 1
    while i > 0 and states[i][2][1:] == states[i - 1][2][1:]:   # motor torques only
        i -= 1                        # the same (held) command: walk back to its first state
    return (states[i][0], states[i_zero][0], states[i_zero][0] - states[i][0],
            states[i_zero - 1][0])

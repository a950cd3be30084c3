"""`vsj-sim`: the CompAct-VSA simulator as a ROS 2 node.

The node only converts messages to arrays and back; the physics is `vsj_sim_ros.model`.

Modes (parameter `mode`, read-only):
  realtime  a steady-clock timer at `rate_hz` integrates one period and publishes the
            state. `command_timing` says when a command acts (vsj_sim_ros.timing): from
            the instant it arrives (`arrival`, as on hardware, the default), from the next
            period (`next_period`), or over the whole period it arrived in
            (`retroactive`). `sampling` says when a published state is sampled: on the
            ideal grid origin + k dt (`grid`, the default) or when the tick woke (`wake`,
            stamped with that instant, as a driver reads its sensors in its update).
            Watchdog: no valid command for `command_timeout` -> 0 V (throttled warning),
            until the next one. Every command's arrival delay after the sampling instant
            of the latest state is measured (/diagnostics, `timing_log`, and per command
            on /vsj/sim/command_timing).
  lockstep  the protocol of docs/contract.md: publish the state of step k (stamp k dt) and
            /clock, wait; the first valid command after that publication is applied over
            [k dt, (k+1) dt), the plant is integrated, step k+1 is published. While waiting,
            the current state is republished (same stamp) every `republish_period` of wall
            time so late joiners can start. Same inputs give bit-identical outputs.

Published every step: /vsj/joint_states (q, theta, theta_k with velocities; efforts
tau_E, tau_m = k_theta u_m, tau_k = k_k u_k with the voltages applied over the step that
ended at this state), /vsj/stiffness (sigma at the published theta_k), /clock (lockstep).
Subscribed: /vsj/voltage_command ([u_m, u_k] V), /vsj/disturbance_torque (link torque, Nm,
held until changed). Services: ~/reset (std_srvs/Trigger) back to `initial_state`, step 0.
/diagnostics at 1/diagnostics_period Hz: mode, step, sim time, commands (accepted, rejected
by reason), watchdog, hard-stop contacts, errors.

`joints` (read-only, default 1): with 2 the plant is the two-joint arm (vsj_sim_ros.arm:
`links.*`, `gravity`, `payload_mass`; each joint's motors are plant.*'s motor fields), and
the wire carries per joint what it carries for one (contract.joint_names etc.): 3N joints,
2N voltages, one stiffness and one disturbance topic per joint (/vsj/stiffness_i). The
command stream is one for all joints, and so are the watchdog, hold_until_command and the
lifecycle's brake. joints = 1 is the one-joint node unchanged (parameters, wire, numbers).
"""
import functools
import json
import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import spin_node
from vsj_msgs_py.managed import ManagedNode
from vsj_msgs_py.params import ParamSpec, start_value
from vsj_msgs_py.spec import AUTOSTART_SPEC
from vsj_msgs_py.views import (MessageError, command_from_msg, diagnostic_array,
                               joint_state_msg, ns_to_stamp)
from vsj_sim_ros import arm, model
from vsj_sim_ros.sensors import VELOCITY_SOURCES, SensorModel
from vsj_sim_ros.timing import (COMMAND_TIMINGS, SAMPLINGS, ArrivalDelays, LoopTiming,
                                PeriodIntegrator, plant_step, saturated)


def _model_spec(name, prefix=''):
    """The node parameter `prefix + name` of the model's PARAM_SPECS entry `name`."""
    default, unit, desc, lo, hi, lo_incl = model.PARAM_SPECS[name]
    return ParamSpec(prefix + name, float(default), desc, unit, lo=lo, hi=hi,
                     lo_open=not lo_incl)


def _plant_specs(joints=1):
    # voltage_limit is a top-level parameter of the contract, the others are `plant.*`; an
    # arm's joints take the motors' fields only (its links are `links.*` and `gravity`).
    skip = ('voltage_limit',) + (() if joints == 1 else arm.VSA_LINK_FIELDS)
    return [_model_spec(name, 'plant.') for name in model.PARAM_SPECS if name not in skip]


def _arm_specs(joints):
    """`links.*` (one value per link), `gravity` and `payload_mass` of vsj_sim_ros.arm."""
    specs = []
    for key, (_, default, unit, desc, lo, lo_incl) in {**arm.LINK_SPECS,
                                                        **arm.ARM_SCALAR_SPECS}.items():
        per_link = key in arm.LINK_SPECS
        specs.append(ParamSpec(key, [float(v) for v in default] if per_link else float(default),
                               desc + (', one value per link' if per_link else ''), unit,
                               lo=lo, lo_open=not lo_incl, length=joints if per_link else None))
    return specs


JOINTS_SPEC = ParamSpec('joints', 1, 'number of joints: 1 = one CompAct-VSA joint (plant.*), '
                        '2 = the two-joint arm (links.*, gravity, payload_mass; each joint '
                        "with plant.*'s motors)", lo=1, hi=arm.MAX_JOINTS, read_only=True)
_INITIAL_STATES = {1: model.PAPER_INITIAL_STATE, 2: arm.ARM_INITIAL_STATE}


def sim_param_specs(joints=1):
    """The node's parameters for `joints` joints (1..arm.MAX_JOINTS).

    1: the one-joint set (and `joints`). N >= 2: initial_state, sensor_noise_std (6N) and
    encoder_resolution (3N) per joint, joint 1 first; plant.* without eq (6)'s link fields
    (arm.VSA_LINK_FIELDS); and the arm's links.*, gravity, payload_mass.
    """
    n = joints
    per_joint = '' if n == 1 else ', per joint'
    voltages = ', '.join(f'{label} V' for label in contract.command_labels(n))
    return [
        JOINTS_SPEC,
        ParamSpec('mode', 'realtime', 'realtime: wall-clock timer; lockstep: one step per '
                  'command', choices=('realtime', 'lockstep'), read_only=True),
        ParamSpec('rate_hz', 1000.0, 'simulation / control rate', 'Hz', lo=0.0, hi=100000.0,
                  lo_open=True, read_only=True),
        ParamSpec('substeps', 1, 'RK4 substeps per period', lo=1, hi=1000),
        _model_spec('voltage_limit'),
        ParamSpec('command_timing', 'arrival', 'realtime: a command acts from its arrival (as '
                  'on hardware), from the next period, or over the whole period it arrived in',
                  choices=COMMAND_TIMINGS, read_only=True),
        ParamSpec('sampling', 'grid', 'realtime: a published state is sampled on the ideal '
                  'grid origin + k dt (a hardware-timed bus; the timer\'s wake-up lateness '
                  'counts into the loop\'s delay) or when the timer wakes (a driver that reads '
                  'its sensors in its update, as ros2_control\'s read(); stamped then)',
                  choices=SAMPLINGS, read_only=True),
        ParamSpec('publish_command_timing', True, 'realtime: publish [stamp of the latest '
                  f'state s, arrival delay s, latency after its publication s, {voltages}] '
                  'per command on /vsj/sim/command_timing', read_only=True),
        ParamSpec('command_timeout', 0.05, 'realtime watchdog: 0 V after this long without a '
                  'valid command', 's', lo=0.0, hi=10.0, lo_open=True),
        ParamSpec('initial_state', list(_INITIAL_STATES[n]),
                  f'x(0) = q, dq, theta, dtheta, theta_k, dtheta_k{per_joint} (used at start '
                  'and on ~/reset)', 'rad, rad/s', length=contract.state_dim(n)),
        ParamSpec('sensor_noise_std', [0.0] * contract.state_dim(n), 'std of Gaussian noise '
                  'added to the published state (q, dq, theta, dtheta, theta_k, '
                  f'dtheta_k{per_joint})', 'rad, rad/s', lo=0.0,
                  length=contract.state_dim(n)),
        ParamSpec('noise_seed', 0, 'seed of the sensor noise generator', lo=0, hi=2**31 - 1,
                  read_only=True),
        ParamSpec('encoder_resolution', [0.0] * (3 * n), 'encoder resolution of q, theta, '
                  f'theta_k{per_joint} (published positions quantized to it; 0 = continuous), '
                  'e.g. 2 pi / 2^14 = 3.835e-4 for 14 bits', 'rad', lo=0.0, length=3 * n,
                  read_only=True),
        ParamSpec('velocity_source', 'model', "published velocities: the model's (plus their "
                  'noise), or the backward difference of the published positions over the '
                  'period, as a driver computes it', choices=VELOCITY_SOURCES, read_only=True),
        ParamSpec('hold_until_command', False, 'realtime: hold the joint at initial_state (as '
                  'a brake would) until the first valid command, then integrate; stamps '
                  'advance meanwhile. Lockstep always waits for the first command'),
        AUTOSTART_SPEC,
        ParamSpec('republish_period', 0.5, 'lockstep: republish the waiting state this often',
                  's', lo=0.01, hi=10.0),
        ParamSpec('diagnostics_period', 0.5, 'period of /diagnostics', 's', lo=0.1, hi=1.0),
        ParamSpec('timing_log', '', 'realtime: write loop timing statistics (JSON) to this '
                  'path when the node is destroyed; empty = off', read_only=True),
    ] + _plant_specs(n) + ([] if n == 1 else _arm_specs(n))


SIM_PARAM_SPECS = sim_param_specs(1)


def _node_param_specs(node):
    """The specs for the `joints` the node starts with. A value that is not a valid `joints`
    gets the one-joint set, whose `joints` (declared first) refuses it with its message."""
    joints = start_value(node, 'joints', 1)
    valid = (isinstance(joints, int) and not isinstance(joints, bool)
             and JOINTS_SPEC.check(joints) is None)
    return sim_param_specs(joints if valid else 1)


def _motor_from_values(values):
    """The joint's VSAParams from voltage_limit and plant.* (not validated); for an arm each
    joint's, whose undeclared link fields keep Table I's values, unused."""
    plant = {name: values[f'plant.{name}'] for name in model.PARAM_SPECS
             if f'plant.{name}' in values}
    return model.VSAParams(voltage_limit=values['voltage_limit'], **plant)


def _params_from_values(values, motor=None):
    """The plant: VSAParams for one joint, arm.ArmParams (validated) for joints >= 2."""
    motor = _motor_from_values(values) if motor is None else motor
    if values['joints'] == 1:
        return motor
    return arm.ArmParams.from_mapping(values, motors=(motor,) * values['joints'])


def _cross_check(values):
    """Constraints between parameters: eq (12) limits, the arm's links (lc <= l, ...), an
    initial state inside the hard stops, and `sampling` in real time only."""
    if values['mode'] == 'lockstep' and values['sampling'] != 'grid':
        return (f"sampling = {values['sampling']!r} with mode = 'lockstep': allowed 'grid' "
                "(lockstep samples every step on the grid; 'wake' is for realtime)")
    try:
        plant = _params_from_values(values, _motor_from_values(values).validate(
            prefix='plant.'))
        if values['joints'] == 1:
            model.check_initial_state(values['initial_state'], plant, prefix='plant.')
        else:
            arm.check_arm_initial_state(values['initial_state'], plant, prefix='plant.')
    except ValueError as exc:
        return str(exc)
    return None


class VsjSimNode(ManagedNode):
    """CompAct-VSA simulator node (see the module docstring for the protocol).

    Parameters
    ----------
    node_name : str
        The ROS node name.
    **kwargs
        Passed on to rclpy's Node (context, parameter_overrides, ...).
    """

    def __init__(self, node_name='vsj_sim', **kwargs):
        super().__init__(node_name, param_specs=_node_param_specs, cross_check=_cross_check,
                         **kwargs)
        n = self._n = self._params['joints']
        self._set_plant()
        self._lockstep = self._params['mode'] == 'lockstep'
        self._rate_hz = self._params['rate_hz']
        self._dt = 1.0 / self._rate_hz                              # [s]
        self._sensor = SensorModel(self._rows(self._params['encoder_resolution']),
                                   self._rows(self._params['sensor_noise_std']),
                                   self._params['velocity_source'], self._dt,
                                   np.random.default_rng(self._params['noise_seed']))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        # Run state.
        self._x = tuple(float(v) for v in self._params['initial_state'])
        self._y = self._measure()           # the published measurement of self._x
        self._k = 0                         # step index; stamp = t_origin + k dt (+ sample)
        # sampling: wake: the published state is sampled this far into period k [ns]
        # (0 on the grid); its measurement's previous sample, on the step grid [ns].
        self._wake = self._params['sampling'] == 'wake'
        self._sample_ns = 0
        self._measured_ns = 0
        # Realtime: step 0's instant on the steady and on the wall clock, set with the step
        # timer (its phase); the stamps are origin + k dt on the wall clock. Lockstep: 0.
        self._t_origin_ns = 0
        self._steady_origin_ns = time.monotonic_ns()
        # Realtime catch-up: at most this many steps per tick (0.1 s of simulated time).
        self._max_catchup = max(1, int(self._rate_hz * 0.1))
        self._u_applied = (0.0,) * contract.command_dim(n)   # saturated, over the last step [V]
        self._tau_links = (0.0,) * n        # external torque on each link [Nm]
        self._tau_ext = 0.0 if n == 1 else self._tau_links   # as the plant step takes it
        self._last_cmd_ns = None            # steady time of the latest valid command
        self._watchdog_tripped = False
        self._halted_reason = None          # set when integration failed (non-finite)
        self._last_pub_ns = 0
        self._timing = LoopTiming() if self._params['timing_log'] else None
        self._dt_ns = round(1e9 / self._rate_hz)
        self._periods = PeriodIntegrator(self._params['command_timing'], self._dt_ns,
                                         contract.command_dim(n))
        self._delays = ArrivalDelays()
        self._timing_msg = Float64MultiArray()
        self._stats = {'commands_accepted': 0, 'watchdog_trips': 0, 'hard_stop_steps': 0,
                       'republished': 0, 'disturbances_rejected': 0, 'caught_up_steps': 0,
                       'commands_while_inactive': 0, 'grid_moves': 0, 'grid_moved_us': 0.0}
        # Per joint (N >= 2): hard-stop steps of each joint; `hard_stop_steps` counts the
        # steps with any joint on a stop.
        self._stop_keys = tuple(f'hard_stop_steps{contract.joint_suffix(i, n)}'
                                for i in range(1, n + 1))
        self._stats.update({key: 0 for key in self._stop_keys})
        self._rejected = {}                 # reason -> count

        # Preallocated messages (filled in place every step).
        self._js_msg = JointState()
        self._js_msg.name = list(contract.joint_names(n))
        self._stiff_msgs = [Float64() for _ in range(n)]
        self._clock_msg = ClockMsg()

        self._pub_state = qos.contract_publisher(self, JointState, contract.TOPIC_JOINT_STATES)
        self._pub_stiffness = [qos.contract_publisher(self, Float64, contract.TOPIC_STIFFNESS,
                                                      joint=(i, n)) for i in range(1, n + 1)]
        self._pub_diag = qos.contract_publisher(self, DiagnosticArray, contract.TOPIC_DIAGNOSTICS)
        self._pub_clock = (qos.contract_publisher(self, ClockMsg, contract.TOPIC_CLOCK)
                           if self._lockstep else None)
        self._pub_timing = (
            qos.contract_publisher(self, Float64MultiArray, contract.TOPIC_COMMAND_TIMING)
            if not self._lockstep and self._params['publish_command_timing'] else None)
        self._cmd_sub = qos.contract_subscription(self, Float64MultiArray,
                                                  contract.TOPIC_VOLTAGE_COMMAND,
                                                  self._on_command)
        self._state_sink = None             # in-process controller (connect_controller)
        for i in range(1, n + 1):
            qos.contract_subscription(self, Float64, contract.TOPIC_DISTURBANCE,
                                      functools.partial(self._on_disturbance, joint=i),
                                      joint=(i, n))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_timer = self.create_timer(self._params['diagnostics_period'],
                                             self._publish_diagnostics, clock=self._steady)
        if self._lockstep:
            self._republish_timer = self.create_timer(self._params['republish_period'] / 2.0,
                                                      self._on_republish_timer,
                                                      clock=self._steady)
        else:
            self._step_timer = self.create_timer(self._dt, self._on_tick, clock=self._steady)
            now = time.monotonic_ns()       # the timer's phase: its next call less a period
            self._set_grid_origin(now, now + self._step_timer.time_until_next_call()
                                  - self._dt_ns)
        self._publish_state()
        joints = '' if n == 1 else f'joints={n} '
        self.get_logger().info(
            f'CompAct-VSA simulator: {joints}mode={self._params["mode"]} rate={self._rate_hz:g} '
            f'Hz substeps={self._params["substeps"]} voltage_limit='
            f'{self._params["voltage_limit"]:g} V x0={list(self._x)}')
        self.autostart(self._params['autostart'])

    # --- properties for tests and tools -------------------------------------------------
    @property
    def state(self):
        """True (noise-free) state tuple (q, dq, theta, dtheta, theta_k, dtheta_k), per joint
        for N joints (6N)."""
        return self._x

    @property
    def lockstep(self):
        """True in lockstep mode, False in real time."""
        return self._lockstep

    @property
    def step_index(self):
        return self._k

    @property
    def stats(self):
        return dict(self._stats, rejected=dict(self._rejected))

    # --- parameters ------------------------------------------------------------------
    def _set_plant(self):
        self._plant = _params_from_values(self._params.values)
        self._motors = (self._plant,) if self._n == 1 else self._plant.motors

    def _rows(self, values):
        """A per-joint parameter or state as the sensor model takes it: as given for one
        joint, (N, -1) rows for N."""
        return values if self._n == 1 else np.reshape(values, (self._n, -1))

    def _on_params_changed(self, changed):
        self._set_plant()
        if 'sensor_noise_std' in changed:
            self._sensor = SensorModel(self._sensor.resolution,
                                       self._rows(changed['sensor_noise_std']),
                                       self._sensor.velocity_source, self._dt,
                                       self._sensor.rng)
        if 'diagnostics_period' in changed:
            self._diag_timer.timer_period_ns = int(changed['diagnostics_period'] * 1e9)

    # --- inputs ------------------------------------------------------------------------
    def _reject(self, reason, detail):
        self._rejected[reason] = self._rejected.get(reason, 0) + 1
        if self._throttle('command_rejected'):
            self.get_logger().warning(f'rejected voltage command ({reason}): {detail}')

    def _on_command(self, msg):
        try:
            u = command_from_msg(msg, self._n)
        except MessageError as exc:
            self._reject(exc.reason, exc.detail)
            return
        now = time.monotonic_ns()
        self._stats['commands_accepted'] += 1
        if self._timing is not None:
            self._timing.command()
        self._last_cmd_ns = now
        if self._watchdog_tripped:
            self._watchdog_tripped = False
            self.get_logger().info('valid voltage command received: watchdog released')
        if self._lockstep:
            if self.managed_active:
                self._step(u)
            else:
                self._stats['commands_while_inactive'] += 1
            return
        # Delay after the sampling instant of the latest published state (step k). The
        # integrator takes the arrival on the step grid (k dt + delay), so that what is
        # reported is exactly what is applied, whatever later ticks say about the phase.
        sampled_ns = self._k * self._dt_ns + self._sample_ns
        delay_ns = now - self._steady_origin_ns - sampled_ns
        self._periods.command(sampled_ns + delay_ns, u)
        delay_s = delay_ns * 1e-9
        self._delays.add(delay_s)
        if self._pub_timing is not None:
            stamp_ns = self._state_stamp_ns()
            self._timing_msg.data = [stamp_ns * 1e-9, delay_s,
                                     (now - self._last_pub_ns) * 1e-9, *u]
            self._pub_timing.publish(self._timing_msg)

    def _on_disturbance(self, msg, joint=1):
        if not math.isfinite(msg.data):
            self._stats['disturbances_rejected'] += 1
            if self._throttle('disturbance_rejected'):
                self.get_logger().warning(f'rejected non-finite disturbance torque {msg.data}')
            return
        if self._n == 1:
            self._tau_ext = msg.data
            self._tau_links = (msg.data,)
        else:
            tau = list(self._tau_links)
            tau[joint - 1] = msg.data
            self._tau_ext = self._tau_links = tuple(tau)

    def _set_grid_origin(self, now, origin_ns):
        """Real time: the sampling grid starts at `origin_ns` on time.monotonic_ns() (read as
        `now`), and the stamps at the same instant on the node's clock."""
        self._steady_origin_ns = origin_ns
        self._t_origin_ns = self.get_clock().now().nanoseconds - (now - origin_ns)

    def _on_reset(self, request, response):
        self._x = tuple(float(v) for v in self._params['initial_state'])
        self._sensor.reset()
        self._y = self._measure()
        self._k = 0
        self._sample_ns = self._measured_ns = 0
        if not self._lockstep:              # whole periods on: the timer keeps its phase
            now = time.monotonic_ns()
            self._set_grid_origin(now, self._steady_origin_ns + (now - self._steady_origin_ns)
                                  // self._dt_ns * self._dt_ns)
        self._u_applied = (0.0,) * contract.command_dim(self._n)
        self._periods.reset()
        self._halted_reason = None
        self._publish_state()
        response.success = True
        response.message = f'reset to initial_state {list(self._x)} at step 0'
        self.get_logger().info(response.message)
        return response

    # --- in-process hand-over (vsj-loop) ------------------------------------------------
    def connect_controller(self, take_state):
        """Hand each published state to `take_state(msg)` of a controller in this process,
        right after it is published, and take commands only from that controller.

        Real time only (in lockstep the answer would step the plant inside its own step).
        Returns the callable the controller hands each command message to; it is the
        subscription's own handler, so a command is validated, counted and timed (arrival
        on the step grid, watchdog) exactly as one from /vsj/voltage_command. The
        subscription to /vsj/voltage_command is dropped: commands from other publishers
        are not applied.
        """
        if self._lockstep:
            raise ValueError('connect_controller: the in-process hand-over needs mode '
                             'realtime (lockstep steps on each command)')
        if self._cmd_sub is not None:
            self.destroy_subscription(self._cmd_sub)
            self._cmd_sub = None
        self._state_sink = take_state
        return self._on_command

    # --- lifecycle (vsj_msgs_py.managed): inactive holds the joint, cleanup resets it ------
    def on_managed_cleanup(self):
        self._on_reset(None, Trigger.Response())
        return None

    # --- stepping ------------------------------------------------------------------------
    def _on_tick(self):
        """Realtime: the periods due by the wall clock with the latest command (0 V for the
        part of them after the watchdog tripped).

        Normally one period per tick. When ticks were missed (rcl skips the missed periods
        of a late timer: a loaded machine, a slow callback), the missing periods are
        integrated here too, at most `_max_catchup` per tick, and only the last state is
        published, so that simulated time keeps up with the wall clock: the stamps stay
        origin + k dt and a controller that checks their age (state_timeout) does not see
        states fall behind.
        """
        if self._timing is not None:
            self._timing.tick()
        now = time.monotonic_ns()
        # The sampling instants s_k = origin + k dt follow the timer's phase: the earliest
        # tick seen (a tick is never early, only late by its jitter).
        moved_ns = max(0, self._steady_origin_ns - (now - (self._k + 1) * self._dt_ns))
        if moved_ns:                                 # reported: a tick came early after all
            self._stats['grid_moves'] += 1
            self._stats['grid_moved_us'] += moved_ns * 1e-3
            # The stamps' wall-clock origin moves with it: a stamp is its sampling instant.
            self._t_origin_ns -= moved_ns
            self._steady_origin_ns -= moved_ns
        due = int((now - self._steady_origin_ns) * 1e-9 * self._rate_hz)
        n = min(max(due - self._k, 1), self._max_catchup)
        self._stats['caught_up_steps'] += n - 1
        timeout_ns = self._params['command_timeout'] * 1e9
        dt_ns = 1e9 / self._rate_hz
        held = self._last_cmd_ns is None and self._params['hold_until_command']
        if held or not self.managed_active:
            self._k += n                         # brake engaged: time runs, the state does not
            if self._wake:                       # the same state, sampled now
                self._sample_ns = self._wake_offset_ns(now)
                self._measured_ns = self._k * self._dt_ns + self._sample_ns
            self._publish_state()
            return
        for j in range(n):
            zero = False
            if self._last_cmd_ns is not None:
                # Wall time of this period's end, relative to the latest valid command.
                age_ns = now - (n - 1 - j) * dt_ns - self._last_cmd_ns
                if age_ns > timeout_ns:
                    if not self._watchdog_tripped:
                        self._watchdog_tripped = True
                        self._stats['watchdog_trips'] += 1
                    if self._throttle('watchdog'):
                        self.get_logger().warning(
                            f'no valid voltage command for {age_ns * 1e-9:.3f} s (> '
                            f'command_timeout = {self._params["command_timeout"]} s): '
                            f'applying 0 V')
                    zero = True
            self._step(None, publish=j == n - 1 and not self._wake, zero=zero)
        if self._wake and self._halted_reason is None:
            self._publish_sample(now, zero)

    def _wake_offset_ns(self, now):
        """sampling: wake: how far into period k the tick woke [ns], within [0, dt) (a tick
        more than `_max_catchup` periods late samples at the period's end)."""
        return min(max(now - self._steady_origin_ns - self._k * self._dt_ns, 0),
                   self._dt_ns - 1)

    def _publish_sample(self, now, zero):
        """sampling: wake: publish the state at the instant the tick woke (now), integrated
        from the committed state at s_k with the commands that had arrived by then."""
        h_ns = self._wake_offset_ns(now)
        try:
            x, u = self._periods.sample(self._x, self._k * self._dt_ns, h_ns, self._plant,
                                        self._params['substeps'], self._tau_ext, zero)
        except model.NonFiniteStateError as exc:
            self._halted_reason = f'{exc} at step {self._k}; call ~/reset'
            self.get_logger().error(f'simulation halted: {self._halted_reason}')
            return
        at_ns = self._k * self._dt_ns + h_ns
        self._y = self._measure(x, (at_ns - self._measured_ns) * 1e-9)
        self._measured_ns, self._sample_ns = at_ns, h_ns
        self._u_applied = u
        self._publish_state()

    def _step(self, u, publish=True, zero=False):
        """One period: lockstep with the command u, real time through `_periods`."""
        if self._halted_reason is not None:
            return
        substeps = self._params['substeps']
        try:
            if u is None:
                start_ns = self._k * self._dt_ns          # on the step grid, as the arrivals
                x, self._u_applied = self._periods.period(self._x, start_ns, self._plant,
                                                          substeps, self._tau_ext, zero)
            else:
                x = plant_step(self._x, u, self._dt, self._plant, substeps, self._tau_ext)
                self._u_applied = saturated(u, self._plant)
        except model.NonFiniteStateError as exc:
            self._halted_reason = f'{exc} at step {self._k}; call ~/reset'
            self.get_logger().error(f'simulation halted: {self._halted_reason}')
            return
        stopped = False
        for i, p in enumerate(self._motors):
            if x[6 * i + 4] <= p.theta_k_min or x[6 * i + 4] >= p.theta_k_max:
                self._stats[self._stop_keys[i]] += 1
                stopped = True
        if stopped and self._n > 1:
            self._stats['hard_stop_steps'] += 1
        self._x = x
        if not self._wake:
            self._y = self._measure()
        self._k += 1
        if publish:
            self._publish_state()

    def _on_republish_timer(self):
        """Lockstep: republish the waiting state (same stamp) so late joiners can start."""
        now = time.monotonic_ns()
        if now - self._last_pub_ns >= self._params['republish_period'] * 1e9:
            self._stats['republished'] += 1
            self._publish_state()

    def _measure(self, x=None, h=None):
        """The driver's measurement of state x (default: the current one; sensor model, once
        per sample; h [s] since the previous sample when it is not dt)."""
        x = self._x if x is None else x
        if self._sensor.ideal:
            return x
        return tuple(self._sensor.measure(self._rows(x), h=h).ravel().tolist())

    def _state_stamp_ns(self):
        """The stamp of the latest published state: origin + k dt, + its sample's offset."""
        return (self._t_origin_ns + model.step_stamp_ns(self._k, self._rate_hz)
                + self._sample_ns)

    def _publish_state(self):
        x = self._y
        u = self._u_applied
        stamp_ns = self._state_stamp_ns()
        effort = []
        for i, p in enumerate(self._motors):     # per joint: tau_E, tau_m, tau_k [Nm]
            q, theta, theta_k = x[6 * i], x[6 * i + 2], x[6 * i + 4]
            effort += (model.elastic_torque_scalar(q, theta, theta_k, p),
                       p.k_theta * u[2 * i], p.k_k * u[2 * i + 1])
            self._stiff_msgs[i].data = contract.stiffness(
                min(max(theta_k, p.theta_k_min), p.theta_k_max), p.K_E, p.Delta, p.n)
        joint_state_msg(x, effort, stamp_ns, self._js_msg)
        # The state first: it is what the controller waits for (in lockstep the only message
        # on the critical path); /clock and the stiffness go out while it computes.
        self._pub_state.publish(self._js_msg)
        self._last_pub_ns = time.monotonic_ns()
        if self._state_sink is not None:    # the controller in this process answers now
            try:
                self._state_sink(self._js_msg)
            except Exception as exc:        # noqa: BLE001 - a controller's bug stops no step
                self._stats['state_sink_errors'] = self._stats.get('state_sink_errors', 0) + 1
                if self._throttle('state_sink'):
                    self.get_logger().error(f'in-process controller failed on a state: {exc!r}')
        if self._pub_clock is not None:
            ns_to_stamp(stamp_ns, self._clock_msg.clock)
            self._pub_clock.publish(self._clock_msg)
        for pub, msg in zip(self._pub_stiffness, self._stiff_msgs):
            pub.publish(msg)
        if self._timing is not None:
            self._timing.published()

    def destroy_node(self):
        if self._timing is not None:
            summary = self._timing.summary(self._dt)
            summary['command_timing'] = self._params['command_timing']
            summary['arrival_delay'] = ArrivalDelays.stats(
                self._delays.all[:self._delays.n], self._dt)
            with open(self._params['timing_log'], 'w', encoding='utf-8') as fh:
                json.dump(summary, fh, indent=2)
        super().destroy_node()

    # --- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self):
        if self._halted_reason is not None:
            level, text = DiagnosticStatus.ERROR, 'halted: ' + self._halted_reason
        elif self._watchdog_tripped:
            level, text = DiagnosticStatus.WARN, 'watchdog: no valid command, applying 0 V'
        elif self._rejected:
            level, text = DiagnosticStatus.WARN, 'rejected commands'
        else:
            level, text = DiagnosticStatus.OK, 'running'
        sim_time = self._k / self._rate_hz
        n = self._n
        values = {'mode': self._params['mode'], 'step': self._k, 'sim_time_s': sim_time,
                  'rate_hz': self._rate_hz}
        if n > 1:
            values['joints'] = n
        values.update({f'{label}_applied_V': u for label, u in zip(contract.command_labels(n),
                                                                   self._u_applied)})
        values.update({f'disturbance_torque{contract.joint_suffix(i + 1, n)}_Nm': tau
                       for i, tau in enumerate(self._tau_links)})
        values.update({'watchdog_tripped': self._watchdog_tripped,
                       'commands_rejected': sum(self._rejected.values())})
        if not self._lockstep:
            values['command_timing'] = self._params['command_timing']
            values.update({f'arrival_delay_{k}': v for k, v in ArrivalDelays.stats(
                self._delays.recent, self._dt).items()})
        values.update(self._stats)
        values.update({f'rejected_{k}': v for k, v in self._rejected.items()})
        self._pub_diag.publish(diagnostic_array(
            f'{self.get_name()}: CompAct-VSA simulator', 'compact_vsa_sim', level, text, values,
            self.get_clock().now().to_msg()))


def main(args=None):
    """Console script `vsj-sim` (accepts --ros-args ... and --executor events|single)."""
    return spin_node(VsjSimNode, args, 'vsj-sim')


if __name__ == '__main__':
    sys.exit(main())

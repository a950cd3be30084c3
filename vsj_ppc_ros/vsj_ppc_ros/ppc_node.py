"""`vsj-ppc`: the prescribed performance controller (eqs 13-20) as a ROS 2 node.

The node converts messages to arrays and back; the law is `vsj_ppc_ros.law` (model-free:
nothing here imports the plant).

* Subscribes /vsj/joint_states and /vsj/reference (JointTrajectory, contract semantics:
  stamp 0 = start on receipt; a new trajectory replaces the current one from its start time;
  C1 cubic Hermite interpolation between points, see `reference.py`; a single point is a
  setpoint). Reference joints: vsj_link and vsj_stiffness_motor [rad] or vsj_stiffness
  [Nm/rad] (converted with the exact inverse of eq 9, `stiffness_map.*`).
* One update per distinct state stamp (works in lockstep and in real time); publishes
  /vsj/voltage_command, /vsj/ppc/signals at every step and /diagnostics.
* Time: the controller's clock is the state stamp. The law runs on tau = stamp - t0 from
  activation; "start on receipt" means the stamp of the latest state (or the node clock
  before any state). This makes lockstep work with or without use_sim_time.
* Activation: automatic when a state and a reference are both present (`auto_activate`),
  and by ~/activate (std_srvs/Trigger, from the latest state: bumpless re-activation);
  ~/deactivate. Before the first activation no command is published (a lockstep simulator
  holds its initial state, so scenario time 0 is activation); deactivated after that, 0 V.
  `activation_entry` blend / staged: an activation far from the reference enters it from
  the measured outputs; staged first brings a theta_k outside the envelope's range into it
  with the link motor at 0 V (the supervisor's ENTRY steps: commands, no law signals).
* Staleness: a state whose stamp is older than `state_timeout` on the node clock (when the
  stamps are on that clock: use_sim_time, or a real-time simulator), whose stamp goes
  backwards, or whose stamp jumps forward by more than `state_timeout` over the previous
  state (the state stream was interrupted: a restarted real-time simulator) gets 0 V and a
  report; the law then re-arms (bumpless, funnels re-initialized) from the next valid state.
  A malformed state or reference is rejected, counted and reported.
* Envelope: a reference is judged against `reference_envelope.*` (vsj_ppc_ros.envelope: q_d,
  theta_kd and their first two derivatives on the interpolant the law follows) on the
  intake's thread, before the loop sees it. `reference_envelope_policy` refuse (default:
  rejected as `outside_envelope`, naming the bound, the value and the time), warn (taken,
  one warning, counted as `references_outside_envelope`) or off.
* N joints (`joints`, read-only, default 1; docs/ppc.md "N joints"): with N >= 2 the node is
  the decentralized controller of N joints, `law.PPC(params, n=N, vectorized=True)` with
  joint i's gains `joint_<i>.<loop>.<field>` (the policies and the node's parameters
  shared): the 3N joints of contract.joint_names(N) in, a reference over
  contract.reference_joint_names(N) (each joint's theta_kd in rad or Nm/rad, each judged
  against its own envelope `joint_<i>.reference_envelope.*` and reference_theta_k_limits), 2N voltages out, the signals of
  joint i on /vsj/ppc/signals_i (today's labels), one activation and supervision for all.
  Refused for N >= 2: activation_entry blend or staged (at configure), and a new reference while the
  law runs (rejected as `switch_while_active`: the blend of a reference switch is one
  joint's).
"""
import math
import os
import sys
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import spin_node
from vsj_msgs_py.managed import ManagedNode
from vsj_msgs_py.params import start_value
from vsj_msgs_py.trajectory_cdr import trajectory_arrays_from_cdr
from vsj_msgs_py.views import (MessageError, diagnostic_array, joint_state_to_arrays,
                               signals_msg, stamp_ns, voltages_msg)
from vsj_ppc_ros import law, schema
from vsj_ppc_ros.envelope import PREFIX as ENV_PREFIX, Envelope
from vsj_ppc_ros.intake import ReferenceIntake, bound_gil_wait
from vsj_ppc_ros.reference import (JointsTrajectory, Trajectory, TrajectoryError,
                                   joint_outputs, outputs_from_joints)
from vsj_ppc_ros.supervisor import (ENTRY, LAW, ON_CLOCK_WINDOW_S, ZERO, Supervisor,
                                    activation_notes, entry_options)

PPC_PARAM_SPECS = schema.PPC_SPECS
# A reference up to this size [bytes] (~1,000 points) is parsed on the loop's thread in well
# under a period when nothing is running yet; a longer one waits for the worker.
SYNC_PARSE_MAX_BYTES = 65536


def _node_param_specs(node):
    """The specs for the `joints` the node starts with (schema.ppc_specs). A value that is
    not a valid `joints` gets the one-joint set, whose `joints` refuses it with its message."""
    joints = start_value(node, 'joints', 1)
    valid = (isinstance(joints, int) and not isinstance(joints, bool)
             and schema.JOINTS_SPEC.check(joints) is None)
    return schema.ppc_specs(joints if valid else 1)


def _law_params(values):
    """The law's PPCParams: one joint's, or for N joints the per-joint values stacked
    (PPCParams.stacked: (N,) fields where the joints differ)."""
    n = values.get('joints', 1)
    if n == 1:
        return law.PPCParams.from_mapping({k: values[k] for k in schema.LAW_KEYS})
    keys = [s.name for s in schema.loop_specs(n)] + [s.name for s in schema.POLICY_SPECS]
    return law.PPCParams.stacked(law.PPCParams.joints_from_mapping(
        {k: values[k] for k in keys}, n))


def _make_law(values):
    n = values.get('joints', 1)
    params = _law_params(values)
    return law.PPC(params) if n == 1 else law.PPC(params, n=n, vectorized=True)


def _cross_check(values):
    try:
        _law_params(values)
    except ValueError as exc:
        return str(exc)
    n = values.get('joints', 1)
    if n > 1 and values['activation_entry'] != 'off':
        return (f'parameter activation_entry = {values["activation_entry"]!r} refused with '
                f'joints = {n}: the entry blend and stage are one joint\'s; allowed off for '
                'joints >= 2')
    lo, hi = values['reference_theta_k_limits']
    delta, n = values['stiffness_map.Delta'], values['stiffness_map.n']
    bound = delta / n
    if not 0.0 < lo < hi < bound:
        return (f'parameter reference_theta_k_limits = {[lo, hi]!r} refused: need 0 < min < '
                f'max < stiffness_map.Delta/stiffness_map.n = {delta!r}/{n!r} = {bound:.6g} '
                f'rad (eq 12)')
    joints = values.get('joints', 1)
    rate = values['reference_blend_rate']
    for i in range(1, joints + 1):
        prefix = schema.joint_prefix(i, joints)
        who = prefix + ENV_PREFIX
        try:
            env = Envelope.from_params(values, prefix)
        except ValueError as exc:
            return str(exc)
        tk_lo, tk_hi = env.theta_k_range
        if not lo <= tk_lo < tk_hi <= hi:
            return (f'parameters {who}theta_k_range = {list(env.theta_k_range)!r}, '
                    f'reference_theta_k_limits = {[lo, hi]!r} refused: allowed '
                    f'{who}theta_k_range within reference_theta_k_limits [rad]')
        # A blend enters a reference at most this fast: within the envelope's rates.
        for k, (output, bound) in enumerate((('q', 'dq_max'), ('theta_k', 'dtheta_k_max'))):
            limit = getattr(env, bound)
            if rate[k] > limit:
                return (f'parameters reference_blend_rate = {list(rate)!r}, {who}{bound} = '
                        f'{limit!r} refused: allowed reference_blend_rate of {output} in (0, '
                        f'{who}{bound}] = (0, {limit:g}] rad/s')
    return None


class VsjPpcNode(ManagedNode):
    """PPC controller node (see the module docstring)."""

    def __init__(self, node_name='vsj_ppc', **kwargs):
        super().__init__(node_name, param_specs=_node_param_specs, cross_check=_cross_check,
                         **kwargs)
        n = self._n = self._params['joints']
        self._law_keys = frozenset(s.name for s in schema.loop_specs(n) + schema.POLICY_SPECS)
        self._sup = self._new_supervisor()
        self._zero = (0.0,) * contract.command_dim(n)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_state_steady_ns = None
        self._violations_logged = 0
        self._stats = {'commands': 0, 'references_outside_envelope': 0}
        self._rejected_states = {}
        self._rejected_refs = {}

        self._cmd_msg = Float64MultiArray()
        self._pub_cmd = qos.contract_publisher(self, Float64MultiArray,
                                               contract.TOPIC_VOLTAGE_COMMAND)
        # One signals message and topic per joint (/vsj/ppc/signals_i for N >= 2).
        self._sig_msgs = [signals_msg() for _ in range(n)]
        self._pub_sigs = [qos.contract_publisher(self, Float64MultiArray,
                                                 contract.TOPIC_PPC_SIGNALS, joint=(i, n))
                          for i in range(1, n + 1)]
        self._pub_diag = qos.contract_publisher(self, DiagnosticArray, contract.TOPIC_DIAGNOSTICS)
        self._state_sub = qos.contract_subscription(self, JointState,
                                                    contract.TOPIC_JOINT_STATES, self._on_state)
        self._command_sink = None           # in-process simulator (connect_simulator)
        self._stats_f = {'reference_loop_cpu_max_s': 0.0}
        self._intake = ReferenceIntake(self._parse_reference, name=f'{node_name}_reference')
        bound_gil_wait()          # the worker yields the GIL to the loop within 0.2 ms
        qos.contract_subscription(self, JointTrajectory, contract.TOPIC_REFERENCE,
                                  self._on_reference_raw, raw=True)
        self.create_service(Trigger, '~/activate', self._srv_activate)
        self.create_service(Trigger, '~/deactivate', self._srv_deactivate)
        self._diag_timer = self.create_timer(self._params['diagnostics_period'],
                                             self._publish_diagnostics, clock=self._steady)
        self.get_logger().info(
            f'PPC controller ready: {"" if n == 1 else f"joints={n} "}funnel_init={self._params["funnel_init"]} '
            f'on_violation={self._params["on_violation"]} '
            f'voltage_limit={self._params["voltage_limit"]:g} V; waiting for state and '
            f'reference')
        self.autostart(self._params['autostart'])

    def _new_supervisor(self):
        return Supervisor(_make_law(self._params.values),
                          self._params['state_timeout'], self._params['auto_activate'],
                          *entry_options(self._params.values))

    # --- read-only views for tests and tools ---------------------------------------------
    @property
    def controller(self):
        """The law object (read-only use: tests and tools)."""
        return self._sup.ctl

    @property
    def supervisor(self):
        return self._sup

    @property
    def stats(self):
        return dict(self._stats, **self._sup.stats, **self._stats_f,
                    reference_parse_max_s=self._intake.max_parse_s,
                    rejected_states=dict(self._rejected_states),
                    rejected_references=dict(self._rejected_refs),
                    violations={k: v.tolist() if self._n > 1 else v
                                for k, v in self._sup.violations.items()})

    # --- parameters -----------------------------------------------------------------------
    def _on_params_changed(self, changed):
        if any(k in self._law_keys for k in changed):
            if self._sup.replace_law(_make_law(self._params.values)):
                self.get_logger().info('PPC parameters changed: they take effect at the next '
                                       'activation (call ~/activate to re-arm now)')
        if 'state_timeout' in changed:
            self._sup.state_timeout = changed['state_timeout']
        if 'auto_activate' in changed:
            self._sup.auto_activate = changed['auto_activate']
        if ({'activation_entry', 'reference_blend_margin', 'reference_blend_rate',
             'reentry_blend_fraction'}
                | {ENV_PREFIX + b for b in ('theta_k_range', 'dq_max', 'dtheta_k_max',
                                            'ddtheta_k_max')}
                ) & set(changed):
            (self._sup.entry_blend, self._sup.entry_stage,
             self._sup.reentry_rate) = entry_options(self._params.values)
        if 'diagnostics_period' in changed:
            self._diag_timer.timer_period_ns = int(changed['diagnostics_period'] * 1e9)

    # --- reference ----------------------------------------------------------------------
    def _on_reference_raw(self, raw):
        """The subscription's callback (raw CDR bytes). While the law runs, or when a long
        reference comes while states come in real time, the bytes go to the intake's worker
        and the result is applied between two states (nothing slow on the loop's path);
        otherwise (a short reference, or a lockstep simulator that waits for the answer) it
        is parsed here at once and the waiting state answered."""
        if (self._sup.active or self._intake.in_flight
                or (len(raw) > SYNC_PARSE_MAX_BYTES and self._states_in_real_time())):
            t0 = time.thread_time()
            self._intake.submit(raw)
            if self._sup.active:
                self._note_loop_cost(t0)
            return
        try:
            parsed = (self._parse_reference(raw), None)
        except (MessageError, TrajectoryError) as exc:
            parsed = (None, exc)
        self._apply_reference(*parsed)

    def _states_in_real_time(self):
        """The states come from a real-time simulator (stamps on this node's wall clock):
        another state follows within a period, so a reference can be parsed off the loop's
        thread even before activation, and activation happens on that fresh state, not on
        the one that waited while the reference was parsed."""
        if self._sup.stamp_ns is None:
            return False
        now_ns, sim_time = self._now()
        return not sim_time and abs(now_ns - self._sup.stamp_ns) * 1e-9 < ON_CLOCK_WINDOW_S

    def _note_loop_cost(self, t0):
        """The largest CPU time [s] the loop's thread spent on a reference while the law
        ran (queueing it, then applying it), since t0 = time.thread_time()."""
        cost = time.thread_time() - t0
        if cost > self._stats_f['reference_loop_cpu_max_s']:
            self._stats_f['reference_loop_cpu_max_s'] = cost

    def _take_references(self):
        """Apply the references the intake finished (on the loop's thread)."""
        if not self._intake.ready:
            return
        t0 = time.thread_time()
        was_active = self._sup.active
        for item in self._intake.take():
            self._apply_reference(*item)
        if was_active:
            self._note_loop_cost(t0)

    def _apply_reference(self, parsed, exc):
        if exc is not None:
            reason = getattr(exc, 'reason', 'internal')
            detail = getattr(exc, 'detail', repr(exc))
            self._rejected_refs[reason] = self._rejected_refs.get(reason, 0) + 1
            if self._throttle('reference_rejected'):
                self.get_logger().warning(f'rejected reference ({reason}): {detail}')
            return
        stamp, new, outside = parsed
        if self._n > 1 and self._sup.active:
            # The blend that enters a new reference mid-run is one joint's (Supervisor).
            self._rejected_refs['switch_while_active'] = \
                self._rejected_refs.get('switch_while_active', 0) + 1
            if self._throttle('reference_rejected'):
                self._intake.defer(self._log_warning, f'rejected reference '
                                   f'(switch_while_active): joints = {self._n}: a reference '
                                   'is taken before activation only (deactivate, then send it)')
            self._intake.defer(new.release)
            return
        if outside is not None:             # reference_envelope_policy warn: taken, counted
            self._stats['references_outside_envelope'] += 1
            outside += ' (taken: reference_envelope_policy warn)'
        old, _, blend = self._sup.switch_reference(new, stamp,
                                                   self._params['reference_blend_margin'],
                                                   self._params['reference_blend_rate'])
        text = (f'reference accepted: {len(new.times)} points, {new.times[-1]:.3f} s, start '
                f'at {new.start_s:.4f} s{blend}')
        if self._sup.active:        # off the loop's thread: the old one is freed there too
            self._intake.defer(self._log_and_release, text, old)
        else:
            del old
            if self._sup.waiting:
                self._control_step()            # the waiting state gets its command first
            if self._sup.active:                # just activated: the loop runs from here on
                self._intake.defer(self._log_info, text)
            else:
                self._log_info(text)
        if outside is not None:             # after the command, deferred while the law runs
            self._log_note('reference_outside_envelope', outside)

    def _log_and_release(self, text, old):
        """On the intake's worker: log, then free the replaced reference a chunk at a time
        (nothing else holds it: the supervisor samples only the new one)."""
        self._log_info(text)
        if old is not None:
            old.release()

    def _parse_reference(self, raw):
        """Serialized JointTrajectory -> (stamp [ns], Trajectory with start NaN, text of its
        envelope violation under policy warn or None). Runs on the intake's worker thread
        while the law runs (reads parameters only)."""
        n = self._n
        stamp, names, times, pos, vel = trajectory_arrays_from_cdr(raw, n)
        geometry = tuple(self._params[f'stiffness_map.{k}'] for k in ('K_E', 'Delta', 'n'))
        if n == 1:
            outputs = [outputs_from_joints(names, pos, vel, geometry)]
        else:
            outputs = joint_outputs(names, pos, vel, geometry, n)
        lo, hi = self._params['reference_theta_k_limits']
        for i, (pos2, _) in enumerate(outputs, start=1):
            tk_d = pos2[:, 1]
            if tk_d.min() < lo or tk_d.max() > hi:
                who = '' if n == 1 else f'joint {i}: '
                raise MessageError('out_of_range', f'{who}theta_k_d spans [{tk_d.min():.4f}, '
                                   f'{tk_d.max():.4f}] rad; the actuator allows [{lo}, {hi}] '
                                   f'rad (stiffness {contract.stiffness(lo):.3g} .. '
                                   f'{contract.stiffness(hi):.4g} Nm/rad)')
        trajs = [Trajectory(math.nan, times, pos2, vel2) for pos2, vel2 in outputs]
        if n == 1:
            return stamp, trajs[0], self._judge_envelope(trajs[0])
        found = [self._judge_envelope(traj, f'joint {i}: ', schema.joint_prefix(i, n))
                 for i, traj in enumerate(trajs, start=1)]
        text = '; '.join(t for t in found if t is not None) or None
        return stamp, JointsTrajectory(trajs), text

    def _judge_envelope(self, traj, who='', joint=''):
        """`traj` against the envelope of the current parameters (`joint`: the prefix of
        the joint's own, N >= 2), under `reference_envelope_policy`: None if inside (or
        off); raises MessageError ('outside_envelope', the first violation's line) under
        refuse; that line under warn."""
        policy = self._params['reference_envelope_policy']
        if policy == 'off':
            return None
        found = Envelope.from_params(self._params.values, joint).check_trajectory(traj)
        if not found:
            return None
        text = who + found[0].text(joint)
        if len(found) > 1:
            text += '; also ' + ', '.join(joint + ENV_PREFIX + v.bound for v in found[1:])
        if policy == 'refuse':
            raise MessageError('outside_envelope', text)
        return text

    # --- lifecycle (vsj_msgs_py.managed) ------------------------------------------------
    def on_managed_configure(self):
        return _cross_check(self._params.values)

    def on_managed_activate(self):
        # Back from inactive after the law ran: re-arm from the next state (bumpless).
        if self._sup.ever_active and not self._sup.active:
            self._sup.rearm_pending = True
        return None

    def on_managed_deactivate(self):
        self._sup.deactivate()          # 0 V at every state while inactive
        return None

    def on_managed_cleanup(self):
        self._sup = self._new_supervisor()
        return None

    # --- activation ---------------------------------------------------------------------
    def _srv_activate(self, request, response):
        """~/activate: the lifecycle's activate if inactive, then the law from the latest
        state (bumpless re-activation)."""
        if not self.managed_active:
            state = self._state_machine.current_state[1]
            if state == 'unconfigured':
                self.trigger_configure()
            self.trigger_activate()
        self._sup.rearm_pending = False
        activation = self._sup.activate('service')
        response.success, response.message, _ = activation
        for kind, text in activation_notes(activation):
            self._log_note(kind, text)
        if response.success:
            if self._sup.waiting:
                self._control_step()
        return response

    def _srv_deactivate(self, request, response):
        """~/deactivate: the lifecycle's deactivate (0 V at every state)."""
        if self.managed_active:
            self.trigger_deactivate()
        self._sup.deactivate()
        response.success = True
        response.message = 'deactivated: 0 V at every state until ~/activate'
        self.get_logger().info(response.message)
        return response

    # --- the step ---------------------------------------------------------------------------
    def _reject_state(self, reason, detail):
        self._rejected_states[reason] = self._rejected_states.get(reason, 0) + 1
        if self._throttle('state_rejected'):
            self.get_logger().warning(f'rejected state ({reason}): {detail}')

    def _now(self):
        clock = self.get_clock()
        return clock.now().nanoseconds, clock.ros_time_is_active

    def _on_state(self, msg):
        stamp = stamp_ns(msg)
        if stamp == self._sup.stamp_ns and self._sup.answered:
            self._sup.on_state(stamp, None, 0)         # counted as a repeat, nothing sent
            self._take_references()
            return
        try:
            x, _ = joint_state_to_arrays(msg, self._n)
            if self._n > 1:
                x = np.asarray(x).reshape(self._n, contract.STATE_DIM)
        except MessageError as exc:
            self._reject_state(exc.reason, exc.detail)
            return
        if stamp != self._sup.stamp_ns:
            self._last_state_steady_ns = time.monotonic_ns()
        self._answer(self._sup.on_state(stamp, x, *self._now(), self.managed_active))
        self._take_references()             # after the command: from the next state on

    def _control_step(self):
        """Answer the latest state (once): the law's voltages, 0 V, or nothing."""
        self._answer(self._sup.step(*self._now(), self.managed_active))

    def _answer(self, step):
        """Send what the supervisor decided, publish the signals, then log (after the
        command: in real time the plant waits for it)."""
        if step.action == LAW:
            self._send(step.u)
            values = self._sup.signal_values()
            for row, msg, pub in zip([values] if self._n == 1 else values, self._sig_msgs,
                                     self._pub_sigs):
                msg.data = row
                pub.publish(msg)
        elif step.action == ZERO:
            self._send(self._zero)
        elif step.action == ENTRY:          # the stiffness stage: no law signals yet
            self._send(step.u)
        for kind, text in step.notes:
            self._log_note(kind, text)
        if step.action != LAW:
            return
        total = self._sup.law_violations     # over the life of the law object
        if total < self._violations_logged:  # a new law (changed parameters) counts afresh
            self._violations_logged = 0
        if total > self._violations_logged:
            self._violations_logged = total
            ev = self._sup.last_violation
            joint = '' if self._n == 1 or ev is None else f'joint {ev.system + 1} '
            detail = (f'{joint}loop {ev.loop} at tau = {ev.tau:.4f} s, e/rho = {ev.ratio:.4g}'
                      if ev else '')
            context = self._sup.violation_text()
            if self._throttle('violation'):         # logged off the loop's thread
                self._intake.defer(self._log_warning, f'funnel violation #{total}: '
                                   f'{detail} (on_violation={self._params["on_violation"]})'
                                   + (f'; {context}' if context else ''))

    def _log_note(self, kind, text):
        if kind in ('activated', 'clock'):
            emit = self._log_info
        elif kind == 'activation_refused':
            emit = self._log_error
        elif self._throttle(kind):
            emit = self._log_warning
        else:
            return
        if self._sup.active:                # off the loop's thread (~0.6 ms per record)
            self._intake.defer(emit, text)
        else:
            emit(text)

    # One call site per severity (rclpy refuses two severities from one line).
    def _log_info(self, text):
        self.get_logger().info(text)

    def _log_warning(self, text):
        self.get_logger().warning(text)

    def _log_error(self, text):
        self.get_logger().error(text)

    def _send(self, u):
        msg = voltages_msg(u, self._cmd_msg)
        if self._command_sink is not None:  # the plant first: it waits for the command
            self._command_sink(msg)
        self._pub_cmd.publish(msg)
        self._stats['commands'] += 1

    # --- in-process hand-over (vsj-loop) --------------------------------------------------
    def connect_simulator(self, take_command):
        """Take states from a simulator in this process instead of /vsj/joint_states.

        Returns the callable the simulator hands each state message to (`take_state`);
        every command also goes to `take_command(msg)` before it is published, so the
        command reaches the plant in the same callback as the state it answers. The
        subscription to /vsj/joint_states is dropped: states from other publishers are
        not seen. The command is still published for recorders and observers.
        """
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None
        self._command_sink = take_command
        return self._on_state

    # --- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self):
        self._take_references()             # also when no state arrives
        sup = self._sup
        total = sup.total_violations
        stats = self.stats
        # More than one simulator on the state topic (a second one, or another run on this
        # ROS_DOMAIN_ID): their states interleave, stamps go back and forth, the law re-arms.
        publishers = (self.count_publishers(self._state_sub.topic_name)
                      if self._state_sub is not None else 1)
        if publishers > 1 and self._throttle('state_publishers'):
            self.get_logger().warning(
                f'{publishers} publishers on {self._state_sub.topic_name}: states of more than '
                f'one simulator reach this controller (ROS_DOMAIN_ID '
                f'{os.environ.get("ROS_DOMAIN_ID", "0")})')
        if sup.activation_failed:
            level, text = DiagnosticStatus.ERROR, 'activation refused: ' + sup.activation_failed
        elif publishers > 1:
            level, text = DiagnosticStatus.WARN, (f'{publishers} publishers on '
                                                  f'{self._state_sub.topic_name}')
        elif total:
            level, text = DiagnosticStatus.WARN, f'{total} funnel violations'
        elif (self._rejected_states or self._rejected_refs or stats['stale_states']
              or stats['stamp_backwards'] or stats['stamp_jumps']):
            level, text = DiagnosticStatus.WARN, 'rejected, stale or discontinuous input'
        elif stats['references_outside_envelope']:
            level = DiagnosticStatus.WARN
            text = (f'{stats["references_outside_envelope"]} references outside the envelope '
                    f'taken (reference_envelope_policy warn)')
        else:
            level = DiagnosticStatus.OK
            text = 'active' if sup.active else (
                'deactivated' if sup.ever_active else 'waiting for state and reference')
        t0_ns = sup.t0_stamp_ns
        values = {'active': sup.active, 'ever_active': sup.ever_active,
                  't0_s': None if t0_ns is None else t0_ns * 1e-9, 't0_ns': t0_ns,
                  'first_t0_ns': sup.first_t0_ns,
                  'funnel_init': self._params['funnel_init'],
                  'on_violation': self._params['on_violation'],
                  'violations_total': total,
                  'widened': str(sup.report.widened) if sup.report else '',
                  'neutral': str(sup.report.neutral) if sup.report else '',
                  'have_reference': sup.trajectory is not None,
                  'have_state': sup.x is not None, 'state_publishers': publishers}
        values.update({f'violations_{k}': int(np.sum(v)) for k, v in sup.violations.items()})
        if self._n > 1:                     # per joint and loop: violations_<loop>_<i>
            values['joints'] = self._n
            values.update({f'violations_{k}_{i + 1}': int(c) for k, v in sup.violations.items()
                           for i, c in enumerate(v)})
        ev = sup.last_violation
        if ev is not None:
            joint = '' if self._n == 1 else f' joint {ev.system + 1}'
            values['last_violation'] = (f'{ev.loop}{joint} tau={ev.tau:.4f} s '
                                        f'ratio={ev.ratio:.4g}')
            if sup.violation_context is not None:
                values['last_violation_context'] = sup.violation_text()
        values.update({k: v for k, v in stats.items() if isinstance(v, int)})
        values['reference_loop_cpu_max_us'] = stats['reference_loop_cpu_max_s'] * 1e6
        values['reference_parse_max_ms'] = stats['reference_parse_max_s'] * 1e3
        values.update({f'rejected_state_{k}': v for k, v in self._rejected_states.items()})
        values.update({f'rejected_reference_{k}': v for k, v in self._rejected_refs.items()})
        if self._last_state_steady_ns is not None:
            values['wall_s_since_last_state'] = \
                (time.monotonic_ns() - self._last_state_steady_ns) * 1e-9
        self._pub_diag.publish(diagnostic_array(
            f'{self.get_name()}: PPC controller', 'vsj_ppc', level, text, values,
            self.get_clock().now().to_msg()))


    def destroy_node(self):
        self._intake.close()
        super().destroy_node()


def main(args=None):
    """Console script `vsj-ppc` (accepts --ros-args ... and --executor events|single)."""
    return spin_node(VsjPpcNode, args, 'vsj-ppc')


if __name__ == '__main__':
    sys.exit(main())

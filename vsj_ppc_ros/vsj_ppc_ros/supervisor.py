"""Supervision of the PPC law: which states it answers and when it (re-)activates. ROS-free.

The node (`ppc_node`) converts messages, publishes and logs; what it decides per state is
here, on plain numbers (stamps and clock readings in ns), so it is tested with made-up
times (tests/test_supervisor.py).

Per state, `on_state(stamp_ns, x, now_ns, sim_time)`:

* the stamp of the state already answered -> REPEAT (a lockstep republish; nothing is sent);
* a new stamp once the law has run that goes backwards, or jumps forward by more than
  `state_timeout` and more than 10 state periods (the period is the spacing of the two
  states before it, so a slow simulator is not a jump) -> ZERO, and the law re-arms from
  the next state (a restarted simulator, an interrupted state stream);
* then `step`: a state older than `state_timeout` on the node clock (when the stamps are on
  that clock: sim time, or within an hour of it) -> ZERO once ever active, the law stops and
  re-arms from the next fresh state; otherwise a 'start on receipt' reference is anchored at
  this stamp, a pending re-arm and the automatic first activation happen, and the answer is
  LAW (the law's voltages), ZERO (deactivated after an activation), ENTRY (the stiffness
  stage of a staged entry, below) or SILENT (never activated: a lockstep simulator then
  holds its initial state).

Staged entry (`entry_stage`, activation_entry: staged): an activation whose measured theta_k
is outside the stiffness range the gains are for (a fallen joint: the reaction torque of
eq (10) took theta_k to its stop, where sigma(theta_k) of eq (9) is ~0.08 Nm/rad against
~170 at 2.15 rad, and no link voltage moves the link) first brings the stiffness in: the
law's stiffness chain (theta_k, v_k; eqs 18-19) follows a quintic smoothstep from the
measured theta_k to the reference's theta_kd, clipped into the range, within the rate and
acceleration bounds given, with the link motor at 0 V (its damping B_theta slows the swing
through the stiffening spring). When the ramp has ended and the measured theta_k is in the
range (theta_kd held at the target meanwhile, at most STAGE_SETTLE_MAX_S after the ramp) the
law is activated from the measured outputs as by the entry blend; its funnels start there,
and a reference that started on receipt starts again there (scenario time 0 is the law's
activation, as in lockstep).

Re-entry (`entry_stage` set: activation_entry staged): when the law's update
re-armed an output funnel (on_violation rearm, or recover with that output violated), the
funnel starts again around the error the output left it with (|e/rho| = 1 - widen_margin)
and shrinks at l (rho - rho_inf): from a link at rest 0.7 rad off, ~3 rad/s, which the link
cannot follow, so it is violated and re-armed every ~27 ms for good (docs/performance.md,
"The trap of a re-armed output funnel"). The supervisor then activates the law again at
that state, as an activation would be: the re-armed outputs whose error is outside
1 - reference_blend_margin of their configured funnel, |e/rho_0| >= 1 - margin (the rule of
the activation's entry blend; an error inside it restarts from the configured funnel, as
an activation there does), enter the reference by the blend from their measured values
(the others keep the reference as it is), the reference under a blend is replaced by the
one blended into, and a theta_k outside the stiffness range is staged first. Counted in
`stats['reentries']`, not in 'activations'; the note's kind is 'reentry'. A re-entry's blend
(also after its stage, and the blend of the re-arm after a stale or discontinuous state: the
joint was under control a moment ago) runs at `reentry_rate` (reentry_blend_fraction of the
envelope's dq_max, dtheta_k_max), not the activation's: every second of it is outside the
specification.

Every decision comes with `notes`: (kind, text) pairs for the node to log (throttled there).

What a violation came with (`violation_context`): the state of the step at which the law
flagged a new violation, its age when answered (node clock minus stamp; None off the node's
clock) and the time since the state of the step before (the law's elapsed time). Against the
state period (the median stamp spacing of the last PERIOD_WINDOW states) it is counted in
`stats` as on a late state (age > one period: the host, the middleware or the controller
held it) or after skipped periods (elapsed > SKIPPED_PERIODS periods: states were lost or
not answered), or neither (the law broke on a state answered in time).
"""
import collections
import dataclasses
import math
from typing import NamedTuple

import numpy as np

from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS as OUTPUT_LOOPS
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.profiles import SMOOTHSTEP5_MAX_CURVATURE, SMOOTHSTEP5_MAX_SLOPE, smoothstep5
from vsj_ppc_ros.reference import Blended, blend_duration

REPEAT, LAW, ZERO, SILENT, ENTRY = 'repeat', 'law', 'zero', 'silent', 'entry'
EPOCH_NS = 10 ** 12          # [ns] granularity of the controller's time origin (1000 s)
ON_CLOCK_WINDOW_S = 3600.0   # [s] stamps within this of the node clock are on that clock
JUMP_PERIODS = 10.0          # a forward gap must exceed this many state periods to be a jump
SKIPPED_PERIODS = 1.5        # a step more than this many periods after the last has skipped
PERIOD_WINDOW = 64           # stamp spacings kept for the state period (their median)
# [s] longest a stiffness stage holds theta_kd at its target after the ramp while the
# measured theta_k is still outside the range (a host stall during the ramp, or the
# simulator's watchdog at 0 V, leaves theta_k behind); then the law is activated anyway.
STAGE_SETTLE_MAX_S = 1.0


class Step(NamedTuple):
    """The answer to one state: action (LAW | ZERO | SILENT | REPEAT | ENTRY), the voltages
    (u_m, u_k) [V] to send for LAW and ENTRY (2N of them, joint 1 first, for a law of N
    joints; ZERO means 0 V on every motor), and notes [(kind, text)] to log."""

    action: str
    u: tuple = (0.0, 0.0)
    notes: tuple = ()


def activation_notes(activation):
    """The (kind, text) notes of an activation (ok, message, report): 'activated' or
    'activation_refused', and 'output_funnel_replaced' (a warning) when the activation
    re-centred an output loop's funnel (funnel_init_outputs: neutral)."""
    ok, message, report = activation
    notes = [('activated' if ok else 'activation_refused', message)]
    if report is not None and report.outputs_replaced:
        notes.append(('output_funnel_replaced', 'activation replaced the configured output '
                      f'funnel of {", ".join(report.outputs_replaced)} (funnel_init_outputs: '
                      'neutral): the funnel the outputs are held to is not the one specified'))
    return notes


def entry_options(values):
    """The Supervisor's (entry_blend, entry_stage, reentry_rate) from controller parameter
    values (every name of schema.PPC_SPECS): `activation_entry` blend or staged gives the
    blend (reference_blend_margin, reference_blend_rate), staged also the stage (the
    envelope's theta_k_range, dtheta_k_max, ddtheta_k_max) and the re-entry's blend rate
    (reentry_blend_fraction of the envelope's dq_max, dtheta_k_max); None where off."""
    entry = values['activation_entry']
    blend = ((values['reference_blend_margin'], tuple(values['reference_blend_rate']))
             if entry in ('blend', 'staged') else None)
    if entry != 'staged':
        return blend, None, None
    env = Envelope.from_params(values)
    return (blend, (env.theta_k_range, env.dtheta_k_max, env.ddtheta_k_max),
            (values['reentry_blend_fraction'] * env.dq_max,
             values['reentry_blend_fraction'] * env.dtheta_k_max))


def theta_k_inside(x, theta_k_range):
    """The measured theta_k of state x is within theta_k_range (lo, hi) [rad] (NaN: no)."""
    lo, hi = theta_k_range
    return lo <= float(x[4]) <= hi


def stage_duration(offset, rate, accel, minimum_s=0.05):
    """Time [s] of a quintic smoothstep over `offset` [rad] whose slope stays within `rate`
    [rad/s] and its second derivative within `accel` [rad/s^2]."""
    o = abs(float(offset))
    return max(minimum_s, SMOOTHSTEP5_MAX_SLOPE * o / rate,
               math.sqrt(SMOOTHSTEP5_MAX_CURVATURE * o / accel))


class StiffnessStage:
    """The first stage of a staged entry (module docstring): from t0 [s], theta_kd goes from
    the measured theta_k to `target` [rad] over `duration` [s] (quintic smoothstep), the law's
    stiffness chain follows it (`ctl`, a law.PPC of its own with on_violation 'continue',
    activated here from x), and the link motor gets 0 V."""

    def __init__(self, ctl, x, t0, target, duration, on_receipt=False,
                 theta_k_range=(-math.inf, math.inf)):
        self.ctl = ctl
        self.theta_k_range = tuple(float(v) for v in theta_k_range)   # [rad]
        self.t0 = float(t0)
        # The reference started on receipt at t0: it starts again when the law takes over.
        self.on_receipt = bool(on_receipt)
        self.q_hold = float(x[0])            # q_d of the unused link chain [rad]
        self.theta_k0 = float(x[4])
        self.target = float(target)
        self.duration = float(duration)
        self.reentry = False               # started by a re-entry (Supervisor.activate)
        self.rejoin = False                # by a re-entry or a re-arm: its blend's rate
        ctl.activate(x, self.reference(self.t0), self.t0)

    @property
    def t_end(self):
        return self.t0 + self.duration

    def over(self, x, t):
        """The stage is over at state x, t [s]: its ramp has ended and the measured theta_k
        is in `theta_k_range`, or STAGE_SETTLE_MAX_S have passed since the ramp ended."""
        if t < self.t_end:
            return False
        return theta_k_inside(x, self.theta_k_range) or t >= self.t_end + STAGE_SETTLE_MAX_S

    def settle_note(self, x, t):
        """What the hold after the ramp took, for the activation's note ('' if nothing)."""
        if not theta_k_inside(x, self.theta_k_range):
            lo, hi = self.theta_k_range
            return (f' (theta_k = {float(x[4]):.4g} rad still outside [{lo:g}, {hi:g}] rad '
                    f'{t - self.t_end:.3f} s after the ramp)')
        # Up to a state period after the ramp is no hold; 10 ms is ten of them at 1 kHz.
        return (f' (theta_k in range {t - self.t_end:.3f} s after the ramp)'
                if t - self.t_end > 0.01 else '')

    def reference(self, t):
        """(q_d, theta_kd) [rad] at t [s]."""
        w = smoothstep5((float(t) - self.t0) / self.duration)
        return (self.q_hold, self.theta_k0 + (self.target - self.theta_k0) * w)

    def voltages(self, x, t):
        """(0 V on the link motor, the stiffness chain's u_k [V]) for state x at t [s]."""
        return (0.0, float(self.ctl.update(x, self.reference(t), t)[1]))

    @property
    def violations(self):
        """Steps on which the stiffness chain (theta_k, v_k) left a funnel."""
        v = self.ctl.violations
        return int(v['theta_k']) + int(v['v_k'])


class Supervisor:
    """Owns the law's activation life cycle and the state bookkeeping of one controller.

    ctl: a law.PPC; state_timeout [s]; auto_activate: activate on the first state that has
    a reference. `trajectory` is any object with `sample(t) -> (q_d, theta_k_d)` and a
    `start_s` attribute (nan = start on receipt). Counters are in `stats`.
    """

    def __init__(self, ctl, state_timeout, auto_activate=True, entry_blend=None,
                 entry_stage=None, reentry_rate=None):
        self.ctl = ctl
        self.state_timeout = float(state_timeout)
        self.auto_activate = bool(auto_activate)
        # (margin, rate (2,) [rad/s]): an activation whose output errors would be outside
        # `margin` of the configured output funnels enters the reference by a blend from the
        # measured outputs at most `rate` fast (activation_entry: blend); None: no entry blend.
        self.entry_blend = entry_blend
        # ((lo, hi) [rad], rate [rad/s], accel [rad/s^2]): an activation with the measured
        # theta_k outside [lo, hi] is staged, stiffness first (module docstring); None: never.
        self.entry_stage = entry_stage
        # (2,) [rad/s]: the blend rate of a re-entry (module docstring); None: entry_blend's.
        self.reentry_rate = reentry_rate
        self.stage = None              # the StiffnessStage under way, or None
        self.trajectory = None
        self.x = None                  # latest valid state (6 floats)
        self.t = None                  # its stamp [s] on the controller's time axis (time_of)
        self.stamp_ns = None
        self.epoch_ns = None           # origin of that axis [ns]
        self.answered = False          # a command went out for the latest state
        self.ever_active = False
        self.first_t0_ns = None        # stamp [ns] of the first activation: the time origin of
        #                                a start-on-receipt reference (re-arms move the law's t0)
        self.activation_failed = None  # message of the last refused activation
        self.rearm_pending = False
        self._pending_ctl = None       # law with changed parameters, for the next activation
        self._gaps = collections.deque(maxlen=PERIOD_WINDOW)   # stamp spacings [s]
        self._law_t = None             # stamp [s] of the last state the law answered
        self.law_violations = 0        # the law's violation count after its last update
        self.violation_context = None  # (age [s] or None, elapsed [s] or None, period [s])
        self._clock_note_given = False
        self.stats = {'states': 0, 'activations': 0, 'stale_states': 0, 'stamp_backwards': 0,
                      'stamp_jumps': 0, 'repeated_stamps': 0, 'references': 0,
                      'references_blended': 0, 'activation_entries': 0,
                      'entry_stages': 0, 'entry_stage_violations': 0, 'reentries': 0,
                      'violations_on_late_states': 0, 'violations_after_skipped_periods': 0}

    # --- what the node reports (the law is reached through here only) ----------------------
    @property
    def active(self):
        """The law is running."""
        return self.ctl.active

    @property
    def report(self):
        """ActivationReport of the last activation or re-arm (None before)."""
        return self.ctl.report

    @property
    def violations(self):
        """{loop: count} over the life of the law object."""
        return self.ctl.violations

    @property
    def total_violations(self):
        return int(sum(int(np.sum(v)) for v in self.ctl.violations.values()))

    @property
    def last_violation(self):
        """The latest law.ViolationEvent, or None."""
        events = self.ctl.violation_events
        return events[-1] if events else None

    @property
    def t0_stamp_ns(self):
        """Stamp [ns] of the law's t0 (N joints: the latest joint's, a re-arm may move one),
        or None before activation."""
        return None if self.ctl.t0 is None else self.stamp_of(float(np.max(self.ctl.t0)))

    def signal_values(self):
        """The law's signals of the last update (list of floats, contract order)."""
        return self.ctl.signal_values()

    # --- configuration ---------------------------------------------------------------------
    def replace_law(self, ctl):
        """New law parameters: at once when idle, else at the next activation. Returns True
        when the change is deferred."""
        if self.ctl.active:
            self._pending_ctl = ctl
            return True
        self.ctl = ctl
        return False

    def set_reference(self, trajectory):
        """A new reference; a refused activation may now be possible."""
        self.trajectory = trajectory
        self.activation_failed = None

    def switch_reference(self, trajectory, stamp_ns, blend_margin, blend_rate):
        """Take a new reference (start `stamp_ns` [ns], 0 = start on receipt); returns
        (the replaced reference or None, the reference now followed, note text).

        Start on receipt is the latest state's time while the law runs; otherwise it is
        fixed by the next fresh state (`step`), so that scenario time 0 is activation as in
        lockstep. While the law runs, a reference that would put an output error outside
        `blend_margin` of its band (`law.PPC.outputs_outside`) is entered by a `Blended`
        from the current desired value, at most `blend_rate` (2,) [rad/s] fast.
        """
        self._anchor(trajectory, stamp_ns)
        note = ''
        old = self.trajectory
        if self.ctl.active and old is not None:
            outside = self.ctl.outputs_outside(self.x, trajectory.sample(self.t), blend_margin)
            if outside:
                self.stats['references_blended'] += 1
                trajectory, duration = self._blend_from(old.sample(self.t), trajectory,
                                                        blend_rate)
                note = ('; switching at once would leave the funnel ('
                        + ', '.join(f'{loop}: e/rho would be {r:.3g}' for loop, r in outside)
                        + f'): blending from the current desired value over {duration:.3f} s')
        self.set_reference(trajectory)
        self.stats['references'] += 1
        return old, trajectory, note

    def _blend_from(self, start, trajectory, rate):
        """`trajectory` entered from the outputs `start` (q, theta_k) [rad] at the latest
        state's time by a `Blended` at most `rate` (2,) [rad/s] fast: (it, its duration [s])."""
        now = trajectory.sample(self.t)
        offset = (float(start[0]) - float(now[0]), float(start[1]) - float(now[1]))
        duration = blend_duration(offset, rate)
        return Blended(trajectory, self.t, offset, duration), duration

    def _anchor(self, trajectory, stamp_ns=0):
        """Set trajectory.start_s on the controller's axis: `stamp_ns` if given; start on
        receipt (0): now while the law runs, else NaN until the next fresh state."""
        if stamp_ns:
            trajectory.start_s = self.time_of(stamp_ns)
        elif self.ctl.active and self.t is not None:
            trajectory.start_s = self.t
        else:
            trajectory.start_s = math.nan

    @property
    def waiting(self):
        """A state is waiting for its answer (lockstep holds until it gets one)."""
        return self.x is not None and not self.answered

    # --- activation ------------------------------------------------------------------------
    def activate(self, reason, stage=True, reentry=(), count=True, rejoin=False):
        """Activate the law from the latest state: (ok, message, report or None). With
        `entry_stage` and `stage`, an activation outside its stiffness range starts the
        staged entry instead (report None). `reentry`: the output loops whose funnel the law
        re-armed at an error outside the entry margin, for the re-entry of the module
        docstring: the reference is the one blended into, if a blend is under way, and those
        outputs enter it by the entry blend. Counted in stats 'reentries' or 'activations'
        (not with `count` False: the end of a re-entry's stage, counted at its start).
        `rejoin` (and every re-entry): the joint was under control a moment ago (the re-arm
        after a stale or discontinuous state, the end of such a stage); its blend, if any,
        runs at `reentry_rate`, not the entry blend's."""
        if self.x is None or self.trajectory is None:
            return False, 'cannot activate: need a state and a reference first', None
        rejoin = rejoin or bool(reentry)
        if self._pending_ctl is not None:
            self.ctl, self._pending_ctl = self._pending_ctl, None
        before = self.trajectory
        if reentry:
            while isinstance(self.trajectory, Blended):
                self.trajectory = self.trajectory.new
        if stage and self.stage is None and self._stage_needed():
            staged = self._start_stage(reason)
            if staged is not None:
                self.stage.rejoin = rejoin
                if reentry:                # the law waits for the stage, as at activation
                    self.ctl.deactivate()
                    self.stage.reentry = True
                    self.stats['reentries'] += 1
                return staged
        trajectory, entry = self._entry(self.trajectory, reentry or None, rejoin=rejoin)
        try:
            report = self.ctl.activate(self.x, trajectory.sample(self.t), self.t)
        except ValueError as exc:          # law.FunnelInitError: strict, or M = 0 and e = 0
            self.trajectory = before
            self.activation_failed = str(exc)
            return False, f'activation ({reason}) refused: {exc}', None
        self.trajectory = trajectory
        self.activation_failed = None
        self.ever_active = True
        self.rearm_pending = False
        if count:
            self.stats['reentries' if reentry else 'activations'] += 1
            self.stats['activation_entries'] += bool(entry) and not reentry
        if self.first_t0_ns is None:
            self.first_t0_ns = self.stamp_of(self.t)
        return (True, f'activated ({reason}) at t0 = {self.stamp_of(self.t) * 1e-9:.4f} s '
                f'(stamp){entry}; {report}', report)

    def _entry(self, trajectory, outputs=None, rejoin=False):
        """The reference an activation follows, and a note: with `entry_blend`, a reference
        whose output errors at the latest state would be outside `margin` of the configured
        output funnels (|e/rho_0| >= 1 - margin) is entered by a `Blended` from the measured
        outputs (the errors start at 0, as a joint trajectory controller starts from the
        current position), at most `rate` fast. `outputs` (output loop names): only these
        are entered from the measured outputs, whatever their errors (a re-entry). `rejoin`:
        at `reentry_rate` (if set) instead of the entry blend's rate."""
        if self.entry_blend is None:
            return trajectory, ''
        margin, rate = self.entry_blend
        if rejoin and self.reentry_rate is not None:
            rate = self.reentry_rate
        r = trajectory.sample(self.t)
        if not all(math.isfinite(float(v)) for v in (*r, self.x[0], self.x[4])):
            return trajectory, ''           # the law's activation refuses and says why
        ratios = [(loop, (float(self.x[i_x]) - float(r[k]))
                   / float(self.ctl.params.loops[loop].rho_0))
                  for k, (loop, i_x) in enumerate((('q', 0), ('theta_k', 4)))]
        if outputs is None:
            if all(abs(ratio) < 1.0 - margin for _, ratio in ratios):
                return trajectory, ''
            outputs = OUTPUT_LOOPS
        start = [float(self.x[0]), float(self.x[4])]
        for k, loop in enumerate(OUTPUT_LOOPS):
            if loop not in outputs:         # the reference as it is: no offset
                start[k] = float(r[k])
        blended, duration = self._blend_from(start, trajectory, rate)
        return (blended, '; entering the reference from the measured outputs ('
                + ', '.join(f'{loop}: e/rho_0 would be {ratio:.3g}' for loop, ratio in ratios
                            if loop in outputs) + f') by a blend over {duration:.3f} s')

    def _outputs_rearmed(self):
        """With the staged entry (`entry_stage`; the blend alone re-enters into a trap of its
        own, docs/performance.md), the output loops whose funnel the law's last update
        re-armed (on_violation rearm or recover, at this state's time; not those 'recover'
        kept) at an error an activation would blend: |e(t0)/rho_0| >= 1 - margin of the
        configured funnel; () otherwise, and for a law of N joints."""
        report = self.ctl.report
        if (self.entry_stage is None or self.ctl.vectorized or report is None
                or report.cause != 'rearm' or report.t0 != self.t):
            return ()
        margin = self.entry_blend[0]
        return tuple(lp for lp in OUTPUT_LOOPS if report.loops[lp].how != 'kept'
                     and abs(float(report.loops[lp].ratio0)) >= 1.0 - margin)

    def _stage_needed(self):
        if self.entry_stage is None or self.ctl.vectorized:
            return False
        return math.isfinite(float(self.x[4])) and not theta_k_inside(self.x,
                                                                       self.entry_stage[0])

    def _start_stage(self, reason):
        """Begin a staged entry from the latest state: (ok, message, None), or None when the
        stiffness chain cannot be activated there (the activation then goes on unstaged)."""
        (lo, hi), rate, accel = self.entry_stage
        theta_k = float(self.x[4])
        target = min(max(float(self.trajectory.sample(self.t)[1]), lo), hi)
        if not math.isfinite(target):
            return None
        duration = stage_duration(target - theta_k, rate, accel)
        ctl = type(self.ctl)(dataclasses.replace(self.ctl.params, on_violation='continue'))
        try:
            self.stage = StiffnessStage(ctl, self.x, self.t, target, duration,
                                        on_receipt=self.trajectory.start_s == self.t,
                                        theta_k_range=(lo, hi))
        except ValueError:                 # law.FunnelInitError of the stiffness stage
            return None
        self.ever_active = True
        self.rearm_pending = False
        self.stats['entry_stages'] += 1
        return (True, f'staged entry ({reason}) at {self.stamp_of(self.t) * 1e-9:.4f} s '
                f'(stamp): theta_k = {theta_k:.4g} rad is outside [{lo:g}, {hi:g}] rad, the '
                f'stiffness the gains are for: stiffness first, theta_kd {theta_k:.4g} -> '
                f'{target:.4g} rad over {duration:.3f} s (at most {rate:g} rad/s, {accel:g} '
                'rad/s^2) with the link motor at 0 V, then the law from the measured outputs',
                None)

    def _end_stage(self):
        """The stiffness stage is over (or abandoned): its violations are counted."""
        if self.stage is not None:
            self.stats['entry_stage_violations'] += self.stage.violations
            self.stage = None

    def deactivate(self):
        """Deactivated by request: 0 V at every state, no automatic re-arm."""
        self._end_stage()
        self.ctl.deactivate()
        self.rearm_pending = False

    def _stop_and_rearm(self):
        if self.stage is not None:         # a stale state mid-stage: the stage starts again
            self._end_stage()
            self.rearm_pending = True
        if self.ctl.active:
            self.ctl.deactivate()
            self.rearm_pending = True

    def time_of(self, stamp_ns):
        """A stamp [ns] on the controller's time axis [s]: seconds after `epoch_ns`, the
        first stamp seen rounded down to a multiple of EPOCH_NS. The law computes with
        these: a wall-clock stamp (~1.8e9 s) as a float resolves only 0.24 us, seconds since
        the epoch resolve below a nanosecond for a day."""
        if self.epoch_ns is None:
            self.epoch_ns = (int(stamp_ns) // EPOCH_NS) * EPOCH_NS
        return (int(stamp_ns) - self.epoch_ns) * 1e-9

    def stamp_of(self, t):
        """The stamp [ns] of a time t [s] on the controller's axis (inverse of time_of)."""
        return self.epoch_ns + int(round(t * 1e9))

    # --- per state ---------------------------------------------------------------------------
    def on_state(self, stamp_ns, x, now_ns, sim_time=False, enabled=True):
        """A valid state with header stamp `stamp_ns` [ns]; now_ns: the node clock [ns];
        sim_time: that clock is /clock; enabled: False while the node is not in its active
        lifecycle state (the state is kept, the law does not run). Returns the Step."""
        if stamp_ns == self.stamp_ns:
            if self.answered:
                self.stats['repeated_stamps'] += 1
                return Step(REPEAT)
            return self.step(now_ns, sim_time, enabled)
        self.stats['states'] += 1
        last = self.stamp_ns
        gap_s = 0.0 if last is None else (stamp_ns - last) * 1e-9
        period_s = self._gaps[-1] if self._gaps else 0.0    # the last two states' spacing
        jump_s = gap_s if 0.0 < JUMP_PERIODS * period_s < gap_s else 0.0
        if gap_s > 0.0:
            self._gaps.append(gap_s)
        self.stamp_ns = stamp_ns
        self.x, self.t = tuple(x), self.time_of(stamp_ns)
        self.answered = False
        # A discontinuity matters once the law has run (before, the state is the first one).
        if self.ever_active and last is not None and stamp_ns < last:
            return self._discontinuity('stamp_backwards', 'state stamp went backwards '
                                       '(simulator restarted or time jumped)')
        if self.ever_active and jump_s > self.state_timeout:
            return self._discontinuity(
                'stamp_jumps', f'state stamp jumped forward by {jump_s:.3f} s (> '
                f'state_timeout = {self.state_timeout} s: the state stream was interrupted, '
                f'simulator restarted?)')
        return self.step(now_ns, sim_time, enabled)

    def _note_violation(self, age_s, elapsed_s):
        """Keep what the step that broke a funnel came with, and count it (module docstring)."""
        period = float(np.median(self._gaps)) if self._gaps else None
        self.violation_context = (age_s, elapsed_s, period)
        if period is None:
            return
        if age_s is not None and age_s > period:
            self.stats['violations_on_late_states'] += 1
        if elapsed_s is not None and elapsed_s > SKIPPED_PERIODS * period:
            self.stats['violations_after_skipped_periods'] += 1

    def violation_text(self):
        """`violation_context` as the node logs it ('' without one)."""
        if self.violation_context is None:
            return ''
        age_s, elapsed_s, period = self.violation_context
        parts = []
        if age_s is not None:
            parts.append(f'its state {age_s * 1e3:.2f} ms old when answered')
        if elapsed_s is not None:
            parts.append(f'{elapsed_s * 1e3:.2f} ms after the previous step\'s')
        if period is not None:
            parts.append(f'state period {period * 1e3:.2f} ms')
        return ', '.join(parts)

    def _discontinuity(self, kind, text):
        self.stats[kind] += 1
        self._stop_and_rearm()
        self.answered = True
        return Step(ZERO, notes=((kind, f'{text}: 0 V, re-arming from the next state'),))

    def step(self, now_ns, sim_time=False, enabled=True):
        """Answer the latest state (see the module docstring); not `enabled`: 0 V once ever
        active, else nothing, and no activation."""
        if not enabled:
            if not self.ever_active:
                return Step(SILENT)
            self.answered = True
            return Step(ZERO)
        notes = []
        age_s = (now_ns - self.stamp_ns) * 1e-9
        on_clock = sim_time or abs(age_s) < ON_CLOCK_WINDOW_S
        if not on_clock:
            if not self._clock_note_given:
                self._clock_note_given = True
                notes.append(('clock', "state stamps are not on this node's clock (a lockstep "
                              'simulator without use_sim_time:=true?): the stamp-age check is '
                              'off, stamps are still checked for going backwards'))
        elif age_s > self.state_timeout:
            # The law's funnels assumed control since t0, which a stale state interrupts.
            self.stats['stale_states'] += 1
            self._stop_and_rearm()
            notes.append(('stale', f'state is {age_s:.3f} s old (> state_timeout = '
                          f'{self.state_timeout} s): 0 V'))
            if not self.ever_active:
                return Step(SILENT, notes=tuple(notes))
            self.answered = True
            return Step(ZERO, notes=tuple(notes))
        traj = self.trajectory
        if traj is not None and math.isnan(traj.start_s):
            # Start on receipt, received before a fresh state: it starts at this one (a stale
            # first state, queued while the node started, must not shift it).
            traj.start_s = self.t
        activation = None
        if self.rearm_pending and traj is not None:
            activation = self.activate('re-arm after a stale or discontinuous state',
                                       rejoin=True)
        if (self.auto_activate and not self.ever_active and not self.ctl.active
                and self.activation_failed is None and traj is not None):
            activation = self.activate('auto')
        if activation is not None:
            notes.extend(activation_notes(activation))
            traj = self.trajectory            # an entry blend replaced it
        if self.stage is not None:
            if not self.stage.over(self.x, self.t):
                self.answered = True
                return Step(ENTRY, self.stage.voltages(self.x, self.t), tuple(notes))
            if self.stage.on_receipt:       # scenario time 0 is the law's activation
                traj.start_s = self.t
            reentry, rejoin = self.stage.reentry, self.stage.rejoin
            settled = self.stage.settle_note(self.x, self.t)
            self._end_stage()
            notes.extend(activation_notes(self.activate('after the staged entry' + settled,
                                                        stage=False, count=not reentry,
                                                        rejoin=rejoin)))
            traj = self.trajectory
        if not self.ctl.active:
            if not self.ever_active:
                return Step(SILENT, notes=tuple(notes))
            self.answered = True
            return Step(ZERO, notes=tuple(notes))
        u = self.ctl.update(self.x, traj.sample(self.t), self.t)
        self.answered = True
        elapsed_s = None if self._law_t is None else self.t - self._law_t
        self._law_t = self.t
        total = self.total_violations
        if total > self.law_violations:
            self._note_violation(age_s if on_clock else None, elapsed_s)
        self.law_violations = total        # a new law object counts from 0
        left = self._outputs_rearmed()
        if left:
            # The law re-armed an output funnel at the error it left it with: enter the
            # reference again from the measured outputs (module docstring, re-entry).
            activation = self.activate(f're-entry: the law re-armed the output funnel of '
                                       f'{", ".join(left)}', reentry=left)
            notes.extend(('reentry' if kind == 'activated' else kind, text)
                         for kind, text in activation_notes(activation))
            if self.stage is not None:
                return Step(ENTRY, self.stage.voltages(self.x, self.t), tuple(notes))
            if activation[0]:
                u = self.ctl.update(self.x, self.trajectory.sample(self.t), self.t)
        # N joints (a vectorized law): (N, 2) -> [u_m_1, u_k_1, ..., u_m_N, u_k_N].
        u = tuple(u.reshape(-1).tolist()) if self.ctl.vectorized else (float(u[0]),
                                                                         float(u[1]))
        return Step(LAW, u, tuple(notes))

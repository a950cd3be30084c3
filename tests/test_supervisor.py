"""The controller's supervision (vsj_ppc_ros.supervisor) with made-up times: no ROS, no clock.

Stamps and clock readings are integers in ns, chosen by each test; the law is the real
law.PPC and the reference a real reference.Trajectory (a setpoint).
"""
import math

import pytest

from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.reference import Trajectory
from vsj_ppc_ros.supervisor import (ENTRY as ENTRY_STEP, LAW, REPEAT, SILENT, ZERO, Supervisor,
                                    STAGE_SETTLE_MAX_S, entry_options, stage_duration)

MS = 1_000_000                       # [ns]
X_IN = (1.0, 0.0, 1.0, 0.1, 2.15, 0.1)   # inside every configured funnel (test_law.py)
R_IN = (1.0, 2.15)
T0 = 1_000_000_000_000               # [ns] a node clock 1000 s after its epoch
WALL = 1_797_000_000 * 10 ** 9       # [ns] a system clock (2026)


def setpoint(start_s=math.nan):
    return Trajectory(start_s, [0.0], [R_IN])


def make(timeout=0.1, funnel_init='neutral', **kw):
    sup = Supervisor(PPC(PPCParams.paper(funnel_init=funnel_init)), timeout, **kw)
    sup.set_reference(setpoint())
    return sup


def kinds(step):
    return [kind for kind, _ in step.notes]


def test_first_state_without_reference_is_silent_then_auto_activation_answers():
    sup = Supervisor(PPC(PPCParams.paper()), 0.1)
    assert sup.on_state(T0, X_IN, T0).action == SILENT and sup.waiting
    sup.set_reference(setpoint())
    step = sup.step(T0 + MS)
    assert step.action == LAW and kinds(step) == ['activated'] and not sup.waiting
    assert sup.stamp_of(sup.ctl.t0) == T0 and sup.trajectory.start_s == sup.ctl.t0
    assert 'activated (auto) at t0 = 1000.0000 s (stamp)' in step.notes[0][1]
    assert step.u == (sup.ctl.snapshot.u_m, sup.ctl.snapshot.u_k) and step.u != (0.0, 0.0)
    assert sup.stats['activations'] == 1 and sup.stats['states'] == 1


def test_repeated_stamp_is_answered_once():
    sup = make()
    assert sup.on_state(T0, X_IN, T0).action == LAW
    assert sup.on_state(T0, X_IN, T0 + 400 * MS).action == REPEAT     # lockstep republish
    assert sup.stats['repeated_stamps'] == 1 and sup.stats['states'] == 1


def test_stale_state_gives_zero_and_the_next_fresh_state_re_arms_there():
    sup = make(timeout=0.1)
    sup.on_state(T0, X_IN, T0)
    sup.on_state(T0 + MS, X_IN, T0 + MS)
    step = sup.on_state(T0 + 2 * MS, X_IN, T0 + 2 * MS + 150 * MS)    # 0.15 s old
    assert step.action == ZERO and kinds(step) == ['stale'] and '0.150 s old' in step.notes[0][1]
    assert not sup.ctl.active and sup.rearm_pending and sup.stats['stale_states'] == 1
    step = sup.on_state(T0 + 3 * MS, X_IN, T0 + 3 * MS + 50 * MS)     # 0.05 s: fresh
    assert step.action == LAW and 're-arm after a stale' in step.notes[0][1]
    assert sup.stamp_of(sup.ctl.t0) == T0 + 3 * MS
    assert sup.stats['activations'] == 2


def test_a_violation_is_reported_with_the_age_and_the_elapsed_time_of_its_state():
    """States every 1 ms answered 0.2 ms after their stamps, then (two states lost) one 3 ms
    after the last, q 0.5 rad off (rho_q(0) = 0.1: q violated), answered 2.5 ms after its
    stamp: on a late state and after skipped periods. The next, as far off (on_violation
    continue: violated again) but on time, counts as neither."""
    sup = make(timeout=0.1)
    for k in range(3):
        assert sup.on_state(T0 + k * MS, X_IN, T0 + k * MS + MS // 5).action == LAW
    assert sup.violation_context is None and sup.violation_text() == ''
    x_out = (1.5,) + X_IN[1:]
    assert sup.on_state(T0 + 5 * MS, x_out, T0 + 5 * MS + 5 * MS // 2).action == LAW
    assert sup.law_violations == sup.total_violations > 0
    assert sup.violation_context == pytest.approx((2.5e-3, 3e-3, 1e-3), rel=1e-9)
    assert sup.violation_text() == ("its state 2.50 ms old when answered, 3.00 ms after the "
                                    "previous step's, state period 1.00 ms")
    assert sup.stats['violations_on_late_states'] == 1
    assert sup.stats['violations_after_skipped_periods'] == 1
    before = sup.law_violations
    sup.on_state(T0 + 6 * MS, x_out, T0 + 6 * MS + MS // 5)
    assert sup.law_violations > before
    assert sup.violation_context == pytest.approx((2e-4, 1e-3, 1e-3), rel=1e-9)
    assert sup.stats['violations_on_late_states'] == 1
    assert sup.stats['violations_after_skipped_periods'] == 1


def test_stale_state_before_any_activation_is_silent_and_does_not_anchor_the_reference():
    sup = make(timeout=0.1)
    step = sup.on_state(T0, X_IN, T0 + 500 * MS)                    # queued while starting
    assert step.action == SILENT and math.isnan(sup.trajectory.start_s)
    assert sup.on_state(T0 + MS, X_IN, T0 + MS).action == LAW
    assert sup.stamp_of(sup.trajectory.start_s) == T0 + MS
    assert sup.trajectory.start_s == sup.ctl.t0


def test_backwards_stamp_after_activation_gives_zero_and_re_arms_from_the_next_state():
    sup = make()
    for k in range(3):
        sup.on_state(T0 + k * MS, X_IN, T0 + k * MS)
    step = sup.on_state(T0 - 10 * MS, X_IN, T0 + 3 * MS)              # a restarted simulator
    assert step.action == ZERO and kinds(step) == ['stamp_backwards']
    assert sup.stats['stamp_backwards'] == 1 and not sup.ctl.active
    step = sup.on_state(T0 - 9 * MS, X_IN, T0 + 4 * MS)
    assert step.action == LAW and sup.stamp_of(sup.ctl.t0) == T0 - 9 * MS


def test_forward_jump_beyond_timeout_and_ten_periods_re_arms_but_a_slow_stream_does_not():
    sup = make(timeout=0.1)
    sup.on_state(T0, X_IN, T0)
    sup.on_state(T0 + MS, X_IN, T0 + MS)                             # period 1 ms
    step = sup.on_state(T0 + 301 * MS, X_IN, T0 + 301 * MS)          # 0.3 s gap, fresh
    assert step.action == ZERO and kinds(step) == ['stamp_jumps']
    assert 'jumped forward by 0.300 s' in step.notes[0][1]
    slow = make(timeout=0.1)
    for k in range(5):                                 # 0.2 s apart: > timeout, one period
        t = T0 + k * 200 * MS
        assert slow.on_state(t, X_IN, t).action == LAW
    assert slow.stats['stamp_jumps'] == 0 and slow.stats['activations'] == 1


def test_stamps_off_the_node_clock_skip_the_age_check_and_say_so_once():
    sup = make(timeout=0.1)
    notes = []
    for k in range(3):                   # lockstep stamps k ms, the node on the wall clock
        step = sup.on_state(k * MS, X_IN, WALL)
        assert step.action == LAW
        notes += kinds(step)
    assert notes == ['clock', 'activated'] and sup.stats['stale_states'] == 0
    # With sim time the same ages are real ages.
    sim = make(timeout=0.1)
    assert sim.on_state(0, X_IN, WALL, sim_time=True).action == SILENT


def test_deactivate_gives_zero_at_every_state_without_re_arming():
    sup = make()
    sup.on_state(T0, X_IN, T0)
    sup.deactivate()
    for k in range(1, 4):
        assert sup.on_state(T0 + k * MS, X_IN, T0 + k * MS).action == ZERO
    assert not sup.ctl.active and sup.stats['activations'] == 1
    ok, msg, report = sup.activate('service')
    assert ok and report.cause == 'activate' and sup.ctl.active


def test_refused_activation_is_reported_once_and_retried_after_a_new_reference():
    sup = make(funnel_init='strict')
    x0 = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)        # the paper's x(0): strict refuses v_theta
    step = sup.on_state(T0, x0, T0)
    assert step.action == SILENT and kinds(step) == ['activation_refused']
    assert 'loop v_theta' in sup.activation_failed
    assert kinds(sup.on_state(T0 + MS, x0, T0 + MS)) == []            # not retried
    sup.replace_law(PPC(PPCParams.paper()))                          # neutral activation
    sup.set_reference(setpoint())
    step = sup.step(T0 + MS)
    assert step.action == LAW and kinds(step) == ['activated']
    assert sup.ctl.report.neutral == ('theta',)


def test_parameter_change_while_active_waits_for_the_next_activation():
    sup = make()
    sup.on_state(T0, X_IN, T0)
    new = PPC(PPCParams.paper(voltage_limit=12.0))
    assert sup.replace_law(new) is True and sup.ctl is not new
    sup.activate('service')
    assert sup.ctl is new and sup.ctl.active


def test_wall_clock_stamps_keep_sub_microsecond_time_on_the_controllers_axis():
    # A real-time simulator stamps with the system clock (~1.8e9 s): as float seconds a
    # stamp resolves only 0.24 us, on the controller's axis (seconds since its epoch) 1 ns.
    sup = make()
    wall = 1_797_349_969_959_411_437                       # [ns]
    assert (wall + 1) * 1e-9 - wall * 1e-9 == 0.0          # what float seconds would give
    sup.on_state(wall, X_IN, wall)
    assert sup.epoch_ns == 1_797_349_000_000_000_000 and sup.stamp_of(sup.t) == wall
    assert sup.time_of(wall + 1) - sup.time_of(wall) == pytest.approx(1e-9, rel=1e-3)


# --- activation_entry: blend ------------------------------------------------------------------
ENTRY = (0.1, (0.2, 0.2))             # reference_blend_margin, reference_blend_rate [rad/s]
X_FALLEN = (0.3, 0.0, 0.32, 0.0, 2.05, 0.0)   # 0.7 rad below R_IN's q_d, 0.1 rad below theta_kd


def test_entry_blend_starts_the_output_errors_at_zero_and_reaches_the_reference_in_time():
    """e_q = -0.7 rad is 7 rho_0 away: blended from the measured outputs, e(t0) = 0 on both
    outputs, no funnel widened; the blend lasts 15/8 * 0.7 / 0.2 = 6.5625 s (the quintic
    smoothstep's largest slope 15/8, rate 0.2 rad/s), then the reference is exactly R_IN."""
    sup = make(entry_blend=ENTRY)
    step = sup.on_state(T0, X_FALLEN, T0)
    assert step.action == LAW and sup.stats['activation_entries'] == 1
    assert 'by a blend over 6.562 s' in step.notes[0][1] and 'q: e/rho_0 would be -7' in \
        step.notes[0][1]
    t0 = sup.ctl.t0
    assert sup.trajectory.sample(t0) == pytest.approx((0.3, 2.05), abs=1e-15)
    assert sup.ctl.snapshot.e_q == pytest.approx(0.0, abs=1e-15)
    assert sup.ctl.snapshot.e_theta_k == pytest.approx(0.0, abs=1e-15)
    assert not any(sup.report.loops[lp].widened for lp in ('q', 'theta_k'))
    assert sup.trajectory.sample(t0 + 6.5625) == pytest.approx(R_IN, abs=1e-12)
    mid = sup.trajectory.sample(t0 + 6.5625 / 2)       # smoothstep5(1/2) = 1/2
    assert mid == pytest.approx((0.65, 2.1), abs=1e-12)


def test_entry_blend_leaves_a_near_reference_alone_and_off_by_default():
    near = (1.05, 0.0, 1.05, 0.0, 2.15, 0.0)          # e_q/rho_0 = 0.5 < 1 - margin
    sup = make(entry_blend=ENTRY)
    sup.on_state(T0, near, T0)
    assert sup.stats['activation_entries'] == 0 and isinstance(sup.trajectory, Trajectory)
    sup = make()                                       # entry_blend None (activation_entry off)
    sup.on_state(T0, X_FALLEN, T0)
    assert sup.stats['activation_entries'] == 0 and sup.report.loops['q'].widened


def test_first_activation_stamp_is_kept_through_re_arms():
    """first_t0_ns: the stamp of the first activation (the origin of a start-on-receipt
    reference); the re-arm after a stale state moves the law's t0, not it."""
    sup = make(timeout=0.1)
    sup.on_state(T0, X_IN, T0)
    assert sup.first_t0_ns == T0 == sup.t0_stamp_ns
    sup.on_state(T0 + MS, X_IN, T0 + MS + 150 * MS)                   # stale: 0 V, re-arm
    sup.on_state(T0 + 200 * MS, X_IN, T0 + 200 * MS)                  # a jump: 0 V again
    sup.on_state(T0 + 201 * MS, X_IN, T0 + 201 * MS)                  # fresh: re-armed here
    assert sup.stats['activations'] == 2 and sup.t0_stamp_ns == T0 + 201 * MS
    assert sup.first_t0_ns == T0


STAGE = ((2.1, 2.3), 0.8, 6.0)         # theta_k range [rad], rate [rad/s], accel [rad/s^2]
X_SLACK = (0.3, 0.0, 0.32, 0.0, 0.3, 0.0)     # theta_k on its lower stop (a fallen joint)


def test_stage_duration_is_bound_by_the_slope_or_the_curvature_of_the_smoothstep():
    # 15/8 * 1.85 / 0.8 = 4.3359 s; the curvature 10/sqrt(3) * 1.85 / T^2 <= 6: T >= 1.334 s.
    assert stage_duration(1.85, 0.8, 6.0) == pytest.approx(15 / 8 * 1.85 / 0.8, rel=1e-15)
    assert stage_duration(-1.85, 100.0, 6.0) == pytest.approx(
        math.sqrt(10 / math.sqrt(3) * 1.85 / 6.0), rel=1e-15)
    assert stage_duration(0.0, 0.8, 6.0) == 0.05


def test_staged_entry_brings_theta_k_in_with_zero_link_volts_then_activates_from_there():
    """theta_k = 0.3 rad is outside [2.1, 2.3]: ENTRY steps (u_m exactly 0, u_k the stiffness
    chain's) over 15/8 * 1.85 / 0.8 s, the law not active, theta_kd of the stage the
    smoothstep from 0.3 to 2.15 rad; at the first state after it, the law is activated (with
    the entry blend: e_q(t0) = 0) and a start-on-receipt reference starts there."""
    sup = make(entry_blend=ENTRY, entry_stage=STAGE)
    step = sup.on_state(T0, X_SLACK, T0)
    assert step.action == ENTRY_STEP and step.u[0] == 0.0
    assert not sup.active and sup.ever_active and sup.stats['entry_stages'] == 1
    assert 'staged entry (auto)' in step.notes[0][1] and 'over 4.336 s' in step.notes[0][1]
    duration = 15 / 8 * 1.85 / 0.8
    stage = sup.stage
    assert stage.t_end - stage.t0 == pytest.approx(duration, rel=1e-15)
    assert stage.reference(stage.t0 + duration / 2) == pytest.approx((0.3, 1.225), abs=1e-12)
    n = int(math.ceil(duration * 1000))
    u_k = []
    for k in range(1, n):                                     # 1 ms states, still in the stage
        step = sup.on_state(T0 + k * MS, X_SLACK, T0 + k * MS)
        assert step.action == ENTRY_STEP and step.u[0] == 0.0
        u_k.append(step.u[1])
    assert max(u_k) > 1.0                    # theta_kd rises above the held theta_k: stiffen
    x_in = (0.3, 0.0, 0.32, 0.0, 2.15, 0.0)
    step = sup.on_state(T0 + n * MS, x_in, T0 + n * MS)
    assert step.action == LAW and sup.active and sup.stage is None
    assert kinds(step) == ['activated'] and 'after the staged entry' in step.notes[0][1]
    assert sup.stats['activations'] == 1 and sup.stats['activation_entries'] == 1
    assert sup.ctl.snapshot.e_q == pytest.approx(0.0, abs=1e-15)
    assert sup.trajectory.start_s == sup.t == sup.ctl.t0       # the reference starts here
    assert sup.first_t0_ns == T0 + n * MS


def test_a_stage_whose_theta_k_is_behind_at_the_ramp_end_holds_until_it_is_in_range():
    """A host stall can leave theta_k behind its ramp: at the ramp's end theta_k = 1.99 rad
    is still below [2.1, 2.3], so the stage goes on (u_m exactly 0, theta_kd held at the
    target 2.15 rad) until theta_k is in range; the law then activates there and says how long
    the hold took. A theta_k that never comes in ends the stage STAGE_SETTLE_MAX_S after the
    ramp, and the law is activated anyway."""
    behind = (0.3, 0.0, 0.32, 0.0, 1.99, 0.0)
    sup = make(entry_blend=ENTRY, entry_stage=STAGE)
    sup.on_state(T0, X_SLACK, T0)
    end_ms = int(math.ceil(sup.stage.t_end * 1000 - sup.stage.t0 * 1000))
    for k in range(end_ms, end_ms + 300):                    # 0.3 s past the ramp, behind
        step = sup.on_state(T0 + k * MS, behind, T0 + k * MS)
        assert step.action == ENTRY_STEP and step.u[0] == 0.0 and not sup.active
    assert sup.stage.reference(sup.t) == pytest.approx((0.3, 2.15), abs=1e-15)
    x_in = (0.3, 0.0, 0.32, 0.0, 2.11, 0.0)
    step = sup.on_state(T0 + (end_ms + 300) * MS, x_in, T0 + (end_ms + 300) * MS)
    assert step.action == LAW and sup.active and sup.stage is None
    assert 'theta_k in range 0.30' in step.notes[0][1], step.notes
    assert sup.ctl.snapshot.e_theta_k == pytest.approx(0.0, abs=1e-15)
    # Never in range: the law after STAGE_SETTLE_MAX_S, and the note says so.
    sup = make(entry_blend=ENTRY, entry_stage=STAGE)
    sup.on_state(T0, X_SLACK, T0)
    k, ramp_end = 1, sup.stage.t_end
    while sup.stage is not None:
        step = sup.on_state(T0 + k * MS, behind, T0 + k * MS)
        k += 1
    assert step.action == LAW and sup.t - ramp_end == pytest.approx(STAGE_SETTLE_MAX_S, abs=2e-3)
    assert 'still outside [2.1, 2.3] rad' in step.notes[0][1], step.notes


def test_staged_entry_is_skipped_inside_the_range_and_restarts_after_a_stale_state():
    near = (1.05, 0.0, 1.05, 0.0, 2.15, 0.0)
    sup = make(entry_blend=ENTRY, entry_stage=STAGE)
    assert sup.on_state(T0, near, T0).action == LAW and sup.stats['entry_stages'] == 0
    sup = make(entry_blend=ENTRY, entry_stage=STAGE)
    assert sup.on_state(T0, X_SLACK, T0).action == ENTRY_STEP
    step = sup.on_state(T0 + MS, X_SLACK, T0 + MS + 150 * MS)          # stale: 0 V
    assert step.action == ZERO and sup.stage is None and sup.rearm_pending
    step = sup.on_state(T0 + 200 * MS, X_SLACK, T0 + 200 * MS)         # the stage again
    assert step.action == ZERO                                         # (a forward jump first)
    step = sup.on_state(T0 + 201 * MS, X_SLACK, T0 + 201 * MS)
    assert step.action == ENTRY_STEP and sup.stats['entry_stages'] == 2
    sup.deactivate()
    assert sup.stage is None
    assert sup.on_state(T0 + 202 * MS, X_SLACK, T0 + 202 * MS).action == ZERO


@pytest.mark.parametrize('entry, want', [('off', (None, None, None)),
                                         ('blend', (ENTRY, None, None)),
                                         ('staged', (ENTRY, STAGE, (0.5, 0.8)))])
def test_entry_options_from_the_parameters(entry, want):
    """The node's parameters to the supervisor's options: the envelope set's blend margin
    0.1 and rate (0.2, 0.2) rad/s; its stage theta_k in [2.1, 2.3] rad at <= 0.8 rad/s,
    6 rad/s^2, its re-entry at the envelope's (dq_max, dtheta_k_max) = (0.5, 0.8) rad/s
    (config/ppc_1khz_envelope.yaml, written out here)."""
    values = {'activation_entry': entry, 'reference_blend_margin': 0.1,
              'reference_blend_rate': [0.2, 0.2], 'reentry_blend_fraction': 1.0,
              'reference_envelope.theta_k_range': [2.1, 2.3], 'reference_envelope.dq_max': 0.5,
              'reference_envelope.dtheta_k_max': 0.8, 'reference_envelope.ddtheta_k_max': 6.0}
    assert entry_options(values) == want


X_PUSHED = (0.3, 0.0, 1.0, 0.1, 2.15, 0.1)     # X_IN with the link 0.7 rad below q_d


def _pushed(x, q):
    return (q,) + tuple(x[1:])


def _recovering(stage, reentry_rate=None):
    # state_timeout 1 s: the stamps below jump by up to 0.7 s, which is not a restart here.
    sup = Supervisor(PPC(PPCParams.paper(on_violation='recover')), 1.0, entry_blend=ENTRY,
                     entry_stage=stage, reentry_rate=reentry_rate)
    sup.set_reference(setpoint())
    sup.on_state(T0, X_IN, T0)
    assert sup.stats['activations'] == 1 and sup.stats['activation_entries'] == 0
    return sup


@pytest.mark.parametrize('stage', [STAGE, None])
def test_a_re_armed_output_funnel_is_re_entered_from_the_measured_output_alone(stage):
    """on_violation recover: e_q = -0.7 rad violates q, and the law re-arms q widened around
    it (e/rho = -0.9, rho(t0) = 0.7/0.9) while theta_k (not violated) keeps its funnel. With
    the staged entry the supervisor then re-enters: q_d starts at the measured q = 0.3 rad
    (e_q = 0, q's funnel at its configured rho_0, nothing widened) and reaches R_IN's q_d
    after 15/8 * 0.7 / 0.2 = 6.5625 s; theta_kd is R_IN's all along; the activation count is
    unchanged. With the blend alone (no stage) the law's re-arm stands."""
    sup = _recovering(stage)
    step = sup.on_state(T0 + MS, X_PUSHED, T0 + MS)
    assert step.action == LAW and sup.ctl.violations['q'] == 1
    assert sup.stats['activations'] == 1
    t = sup.t
    if stage is None:
        assert sup.stats['reentries'] == 0 and 'reentry' not in kinds(step)
        assert sup.report.cause == 'rearm' and sup.report.loops['q'].widened
        assert sup.ctl.snapshot.ratio_q == pytest.approx(-0.9, abs=1e-12)
        return
    assert sup.stats['reentries'] == 1 and 'reentry' in kinds(step)
    assert 'q: e/rho_0 would be -7' in dict(step.notes)['reentry']
    assert sup.trajectory.sample(t) == pytest.approx((0.3, 2.15), abs=1e-15)
    assert sup.ctl.snapshot.e_q == pytest.approx(0.0, abs=1e-15)
    assert not sup.report.loops['q'].widened and sup.report.cause == 'activate'
    assert sup.trajectory.sample(t + 6.5625) == pytest.approx(R_IN, abs=1e-12)
    # The next state answers on the re-entered law: no second re-entry.
    sup.on_state(T0 + 2 * MS, X_PUSHED, T0 + 2 * MS)
    assert sup.stats['reentries'] == 1


def test_a_re_entry_blends_at_its_own_rate_and_an_activation_at_the_entry_rate():
    """reentry_rate (0.5, 0.8) rad/s: the re-entry of the test above reaches R_IN's q_d
    after 15/8 * 0.7 / 0.5 = 2.625 s (not 6.5625 s at the entry blend's 0.2); a staged
    re-entry (theta_k = 2.0 rad) blends at that rate too when its stage ends, and so does the
    re-arm after a stale state, while the activation of a fresh supervisor far from the
    reference blends at the entry rate."""
    sup = _recovering(STAGE, reentry_rate=(0.5, 0.8))
    sup.on_state(T0 + MS, X_PUSHED, T0 + MS)
    assert sup.stats['reentries'] == 1
    t = sup.t
    assert sup.trajectory.sample(t + 2.625) == pytest.approx(R_IN, abs=1e-12)
    assert sup.trajectory.sample(t + 2.0)[0] < R_IN[0] - 1e-3         # still blending
    # Staged: the blend after the stage, from wherever the link is then, at 0.5 rad/s.
    sup = _recovering(STAGE, reentry_rate=(0.5, 0.8))
    x = X_PUSHED[:4] + (2.0, 0.0)
    sup.on_state(T0 + MS, x, T0 + MS)
    k = 2
    while sup.stage is not None:
        step = sup.on_state(T0 + k * MS, X_PUSHED, T0 + k * MS)    # theta_k 2.15: in range
        k += 1
    assert sup.active and 'by a blend over 2.625 s' in step.notes[0][1], step.notes
    # The re-arm after a stale state (the law was running): the re-entry's rate too.
    sup = _recovering(STAGE, reentry_rate=(0.5, 0.8))
    assert sup.on_state(T0 + MS, X_IN, T0 + MS + 1500 * MS).action == ZERO   # 1.5 s old
    step = sup.on_state(T0 + 2 * MS, X_PUSHED, T0 + 2 * MS)
    assert step.action == LAW and 're-arm after a stale' in step.notes[0][1]
    assert 'by a blend over 2.625 s' in step.notes[0][1], step.notes
    # An activation (not a re-entry) far from the reference: the entry rate, 0.2 rad/s.
    sup = Supervisor(PPC(PPCParams.paper(on_violation='recover')), 1.0, entry_blend=ENTRY,
                     entry_stage=STAGE, reentry_rate=(0.5, 0.8))
    sup.set_reference(setpoint())
    step = sup.on_state(T0, X_PUSHED, T0)
    assert 'by a blend over 6.562 s' in step.notes[0][1], step.notes


def test_a_re_entry_with_theta_k_outside_its_range_brings_the_stiffness_in_first():
    """Pushed with theta_k at 2.0 rad (below the stage's [2.1, 2.3]): the re-entry is staged,
    0 V on the link motor and the law waiting, counted once as a re-entry; at the stage's end
    the law is activated from the measured outputs without counting an activation."""
    sup = _recovering(STAGE)
    x = X_PUSHED[:4] + (2.0, 0.0)
    step = sup.on_state(T0 + MS, x, T0 + MS)
    assert step.action == ENTRY_STEP and step.u[0] == 0.0 and not sup.active
    assert sup.stats['reentries'] == 1 and sup.stats['entry_stages'] == 1
    end = sup.stage.t_end
    k = 2
    while sup.stage is not None:
        sup.on_state(T0 + k * MS, x, T0 + k * MS)
        k += 1
    assert sup.active and sup.t >= end + STAGE_SETTLE_MAX_S     # theta_k never came in
    assert sup.stats['activations'] == 1 and sup.stats['reentries'] == 1


def test_an_output_violation_inside_the_entry_margin_is_left_to_the_law():
    """1 s after activation rho_q = 0.09 e^-4 + 0.01 = 0.01165 rad; e_q = 0.012 rad breaks it,
    and the law re-arms q from its configured rho_0 = 0.1 rad (e/rho_0 = 0.12, inside
    1 - margin = 0.9: where an activation starts without a blend): no re-entry, the law's
    re-arm stands."""
    sup = _recovering(STAGE)
    step = sup.on_state(T0 + 1000 * MS, _pushed(X_IN, 1.012), T0 + 1000 * MS)
    assert step.action == LAW and sup.ctl.violations['q'] == 1
    assert sup.report.cause == 'rearm' and sup.report.loops['q'].rho_0_used == 0.1
    assert sup.stats['reentries'] == 0 and 'reentry' not in kinds(step)

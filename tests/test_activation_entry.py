"""Start from anywhere: a controller activated on a joint at rest far from its reference
(`activation_entry`, vsj_ppc_ros.supervisor.Supervisor.entry_blend), simulator and
controller in one process in lockstep at 1 kHz with config/ppc_1khz_envelope.yaml.

The joint rests at the gravity equilibrium at q = 0.4 rad (0.6 rad below the paper
reference's q_d(0) = 1 rad, 6 rho_q(0)); the paper's reference is published as a user
would. With `activation_entry: off` the output funnel is widened around the error and then
shrinks faster than the link can follow; with `blend` (the file's setting) the reference is
entered from the measured outputs at 0.2 rad/s (15/8 * 0.6 / 0.2 = 5.625 s) and every funnel
holds (scripts/blend_entry.py measures the same entry into a setpoint in the batch).
"""
import numpy as np
import pytest

from faultutil import CONFIG, IDX, loop, max_abs_ratio
from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros.model import gravity_equilibrium

RATE = 1000.0                  # [Hz]
Q0 = 0.4                       # [rad] where the joint rests
BLEND_S = 15 / 8 * 0.6 / 0.2   # [s] the entry blend (largest slope 15/8 of the smoothstep)


def _params(entry):
    params = {k: v for k, v in load_params_file(f'{CONFIG}/ppc_1khz_envelope.yaml',
                                                'vsj_ppc').items() if k != 'use_sim_time'}
    params['activation_entry'] = entry
    return params


@pytest.mark.parametrize('entry', ['blend', 'off'])
def test_a_joint_at_rest_far_from_the_reference_is_entered_by_a_blend(entry):
    x0, _ = gravity_equilibrium(Q0, 2.15)
    sim = {'mode': 'lockstep', 'rate_hz': RATE, 'voltage_limit': 24.0,
           'initial_state': [float(v) for v in x0]}
    seconds = 7.0 if entry == 'blend' else 0.5
    with loop(sim=sim, ppc=_params(entry), reference_s=10.0) as lp:
        lp.run_seconds(seconds)
        rows = lp.monitor.signal_array()
        stats = lp.ppc.stats
    first = rows[0]
    assert first[IDX['t']] == 0.0
    if entry == 'off':
        # Widened around e_q = -0.6 rad, then shrinking onto it: q is lost within 0.1 s.
        assert stats['activation_entries'] == 0
        assert first[IDX['e_q']] == pytest.approx(Q0 - 1.0, abs=1e-9)
        broke = np.flatnonzero(rows[:, IDX['violations_total']] > 0)
        assert len(broke) and rows[broke[0], IDX['t']] < 0.1
        return
    assert stats['activation_entries'] == 1
    # Entered from the measured outputs: both output errors start at 0.
    assert first[IDX['e_q']] == pytest.approx(0.0, abs=1e-12)
    assert first[IDX['e_theta_k']] == pytest.approx(0.0, abs=1e-12)
    assert first[IDX['q_d']] == pytest.approx(Q0, abs=1e-12)
    assert rows[-1, IDX['violations_total']] == 0, 'a funnel was violated'
    assert all(abs(r) < 1.0 for r in max_abs_ratio(rows).values())
    # After the blend the desired value is the paper's reference itself.
    t = rows[:, IDX['t']]
    late = rows[t > BLEND_S + 0.05]
    assert len(late) > 0.9 * RATE
    q_d, theta_kd = paper_reference(late[:, IDX['t']])
    assert np.max(np.abs(late[:, IDX['q_d']] - q_d)) < 1e-6
    assert np.max(np.abs(late[:, IDX['theta_k_d']] - theta_kd)) < 1e-6


def _fallen_state(seconds=2.0):
    """The paper's x(0) after `seconds` at 0 V (lockstep 1 kHz on the simulator's model): the
    link has fallen and swings, the reaction torque (eq 10) put theta_k on its lower stop."""
    from vsj_sim_ros import model
    x = model.PAPER_INITIAL_STATE
    for _ in range(int(round(seconds * RATE))):
        x = model.rk4_step_scalar(x, 0.0, 0.0, 1.0 / RATE)
    return [float(v) for v in x]


def test_a_fallen_joint_is_entered_stiffness_first_and_every_funnel_holds_from_activation():
    """activation_entry staged, lockstep 1 kHz, the envelope set: activated on a fallen joint
    (theta_k = 0.3 rad on its stop, outside the set's theta_k range [2.1, 2.3]), the stiffness
    stage brings theta_k to theta_kd(0) = 2.15 rad with the link motor at exactly 0 V over
    15/8 * 1.85 / 0.8 = 4.336 s (the envelope's dtheta_k_max = 0.8 rad/s; its ddtheta_k_max
    = 6 rad/s^2 asks only sqrt(10/sqrt 3 * 1.85 / 6) = 1.33 s), publishing no law signals;
    then the law is activated from the measured outputs with the entry blend, and no funnel
    of it is violated for the next 10 s (the outputs' spec included)."""
    x0 = _fallen_state()
    assert x0[4] == pytest.approx(0.3, abs=1e-9) and x0[0] < 0.0     # on its stop, fallen
    stage_s = 15 / 8 * (2.15 - 0.3) / 0.8
    sim = {'mode': 'lockstep', 'rate_hz': RATE, 'voltage_limit': 24.0, 'initial_state': x0}
    with loop(sim=sim, ppc=_params('staged'), reference_s=30.0) as lp:
        lp.run_seconds(stage_s + 10.0)
        rows = lp.monitor.signal_array()
        stats = lp.ppc.stats
        states = [(s[0], s[1]) for s in lp.monitor.states]
        commands = np.array([c[1:] for c in lp.monitor.commands])
    assert stats['entry_stages'] == 1 and stats['entry_stage_violations'] == 0
    assert stats['activations'] == 1 and stats['activation_entries'] == 1
    # The stage: one command per state until the first state at or after its end, the link
    # motor at 0 V.
    n_stage = int(np.argmax(commands[:, 0] != 0.0))
    assert stage_s * RATE <= n_stage <= stage_s * RATE + 2, n_stage
    assert np.all(commands[:n_stage, 0] == 0.0)
    assert np.max(np.abs(commands)) <= 24.0
    # The law's signals start after the stage, from the measured outputs.
    assert len(rows) >= 10.0 * RATE - 2
    first = rows[0]
    assert first[IDX['t']] == 0.0
    assert first[IDX['e_q']] == pytest.approx(0.0, abs=1e-12)
    stamps = np.array([s[0] for s in states])
    x_then = states[int(np.argmin(np.abs(stamps - (stamps[0] + n_stage / RATE))))][1]
    assert 2.1 <= x_then[4] <= 2.3, x_then                   # inside the set's range
    assert rows[-1, IDX['violations_total']] == 0, 'a funnel was violated'
    assert all(abs(r) < 1.0 for r in max_abs_ratio(rows).values())



PUSH = (-20.0, 2.0, 0.1)       # link torque [Nm], from [s], for [s]: 4x the 5.2 Nm of gravity


def _push(t):
    torque, start, width = PUSH
    return torque if start <= t < start + width else 0.0


@pytest.mark.parametrize('seed', [0, 1])
@pytest.mark.parametrize('entry', ['staged', 'off'])
def test_a_link_pushed_out_of_its_funnel_is_re_entered_from_where_it_is(entry, seed):
    """The controller's supervisor and law on the model (vsj_bringup.supervised), the
    envelope set, its command one period after its state, 1e-9 rad of seeded noise; the joint
    rests on the setpoint (1, 2.15) rad and the push swings the link ~0.4 rad off it. The
    law's recover re-arms q widened around its error (|e/rho| = 0.9); that funnel shrinks at
    l (rho - rho_inf) ~ 3 rad/s, faster than a link at rest can follow, so without a re-entry
    (`off`) q is violated and re-armed again every few tens of ms and the link stays off
    the setpoint for good (the trap that lost a real-time run, docs/performance.md "The
    trap of a re-armed output funnel"). With `staged` the supervisor re-enters the setpoint
    from the measured outputs (the stiffness first while theta_k is outside its range): both
    outputs are back inside the Table II funnels (rho_inf = 0.01 rad by then) for the last
    3 s of 10."""
    from vsj_bringup.supervised import SupervisedLoop
    from vsj_ppc_ros.reference import Trajectory

    x0, _ = gravity_equilibrium(1.0, 2.15)
    lp = SupervisedLoop(f'{CONFIG}/ppc_1khz_envelope.yaml', x0,
                        Trajectory(float('nan'), [0.0], [(1.0, 2.15)]), rate_hz=RATE,
                        delay=1, noise=1e-9, seed=seed, torque=_push, activation_entry=entry)
    late = []
    while lp.k < 10.0 * RATE:
        lp.step()
        if lp.k > 7.0 * RATE:
            late.append((lp.x[0] - 1.0, lp.x[4] - 2.15))
    worst = np.max(np.abs(late), axis=0)
    if entry == 'off':
        assert lp.sup.stats['reentries'] == 0
        assert worst[0] > 0.1, worst                       # the link is lost
        assert lp.sup.ctl.rearms > 300                     # re-armed every ~30 ms
        return
    assert 1 <= lp.sup.stats['reentries'] <= 5
    assert np.all(worst <= 0.01), worst                    # rho_q, rho_theta_k after 7 s


def test_the_node_re_enters_a_pushed_link_and_reports_it():
    """The same push on the nodes in lockstep (the simulator's disturbance topic): the
    controller re-enters (its diagnostics count it) and both outputs are back inside
    rho_inf = 0.01 rad for the last 3 s of 10."""
    from vsj_bringup.faults import DisturbancePulse
    from vsj_msgs_py.views import trajectory_msg

    x0, _ = gravity_equilibrium(1.0, 2.15)
    sim = {'mode': 'lockstep', 'rate_hz': RATE, 'voltage_limit': 24.0,
           'initial_state': [float(v) for v in x0]}
    setpoint = trajectory_msg([0.0, 60.0], [1.0, 1.0], [2.15, 2.15])
    with loop(sim=sim, ppc=_params('staged'), reference=setpoint) as lp:
        pulse = lp.add(DisturbancePulse(PUSH[0], PUSH[1], PUSH[2], context=lp.context))
        lp.run_seconds(10.0)
        assert pulse.done
        assert lp.spin_until(lambda: int(lp.monitor.diag_of('PPC').get('reentries', 0))
                             >= 1, 5.0)
        stamps = np.array([s[0] for s in lp.monitor.states], dtype=float)   # [s]
        x = np.array([s[1] for s in lp.monitor.states])
    late = (stamps - stamps[0]) > 7.0
    assert late.sum() > 2.9 * RATE
    e = np.column_stack((x[late, 0] - 1.0, x[late, 4] - 2.15))
    assert np.all(np.max(np.abs(e), axis=0) <= 0.01)

"""Hardware command timing in the batch (BatchSpec.command_delay): the command computed from
the state of t_k acts from t_k + d, against hand-built loops and an independent implementation."""
import os

import numpy as np
import pytest

from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies import batch
from vsj_studies.closed_loop import ClosedLoop

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data')
X0 = model.PAPER_INITIAL_STATE


def test_zero_delay_is_the_lockstep_protocol_bit_for_bit():
    kw = dict(rate_hz=2000.0, duration=0.2, trace=('q', 'dtheta', 'u_m'))
    a = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', **kw)
    b = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', command_delay=0.0, **kw)
    for name in kw['trace']:
        np.testing.assert_array_equal(a.trace[name], b.trace[name])


@pytest.mark.parametrize('delay_periods', [0.35, 1.0])
def test_delay_equals_a_hand_built_loop_of_piecewise_periods(delay_periods):
    rate = 2000.0
    dt = 1.0 / rate
    steps = 150       # numpy and math round differently; the loop amplifies it to ~1e-9
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                         duration=steps * dt, command_delay=delay_periods * dt,
                         trace=('q', 'theta', 'dtheta', 'theta_k'))
    loop = ClosedLoop(PPC(PPCParams.paper()), paper_reference, rate)
    x = X0
    loop.activate(x)
    held = (0.0, 0.0)                     # before the first command arrives: 0 V
    for k in range(steps):
        assert np.allclose([res.trace[n][k, 0] for n in ('q', 'theta', 'dtheta', 'theta_k')],
                           [x[0], x[2], x[3], x[4]], rtol=0, atol=1e-7), k
        u = tuple(loop.command(x, loop.stamp(k)))
        if delay_periods >= 1.0:          # arrives at the end: the held command all period
            x = model.rk4_step_scalar(x, held[0], held[1], dt)
        else:
            x = model.rk4_step_scalar(x, held[0], held[1], delay_periods * dt)
            x = model.rk4_step_scalar(x, u[0], u[1], (1.0 - delay_periods) * dt)
        held = u


def test_tuned_1khz_set_meets_the_delays_an_independent_implementation_measured():
    # tests/data/ppc_1khz_widen_tuned.yaml header: holds at d = 0, v_theta breaks at 0.48 s
    # with d = 0.2 ms, v_k at 0.09 s with a full period (its own activation: widen).
    p = PPCParams.from_yaml(os.path.join(DATA, 'ppc_1khz_widen_tuned.yaml'))
    delays = np.array([0.0, 0.2e-3, 1e-3])
    res = batch.simulate(p, model.TABLE_I, 'paper', rate_hz=1000.0, duration=1.0,
                         n=3, command_delay=delays)
    assert res.first(0) == (None, pytest.approx(np.nan, nan_ok=True))
    loop, tau = res.first(1)
    assert loop == 'v_theta' and tau == pytest.approx(0.48, abs=0.01)
    loop, tau = res.first(2)
    assert loop == 'v_k' and tau == pytest.approx(0.09, abs=0.01)


def _hand_built_fifo_loop(delays, rate, steps, hold=False):
    """Law + model with per-period delays, one run, from the definition: the command of
    t_j arrives at A_j = max(t_j + d_j, earlier arrivals) (inf: never) and acts from then;
    with `hold` the state does not move before the period of the first arrival."""
    dt = 1.0 / rate
    loop = ClosedLoop(PPC(PPCParams.paper()), paper_reference, rate)
    x = X0
    loop.activate(x)
    u, cmds, latest, xs = (0.0, 0.0), [], -np.inf, []
    for k in range(steps):
        xs.append(x)
        a = k * dt + delays[k]
        if np.isfinite(a):
            a = latest = max(a, latest)
        cmds.append((a, tuple(loop.command(x, loop.stamp(k)))))
        if hold and not any(a_j < (k + 1) * dt for a_j, _ in cmds):
            continue                               # the brake holds x
        done = 0.0
        for a_j, u_j in cmds:                      # in sending order = arrival order
            if k * dt <= a_j < (k + 1) * dt:
                x = model.rk4_step_scalar(x, u[0], u[1], a_j - k * dt - done) \
                    if a_j - k * dt > done else x
                done, u = max(done, a_j - k * dt), u_j
        x = model.rk4_step_scalar(x, u[0], u[1], dt - done)
    return np.array(xs)


def test_per_period_delays_beyond_a_period_lost_and_reordered_equal_the_definition():
    rate, steps = 2000.0, 160
    dt = 1.0 / rate
    rng = np.random.default_rng(3)
    seqs = np.array([
        np.full(steps, 2.5 * dt),                                    # multi-period
        rng.uniform(0.0, 3.2 * dt, steps),                           # jitter, reordering
        np.where(rng.random(steps) < 0.2, np.inf, rng.uniform(0, 0.9 * dt, steps)),  # lost
    ])
    seqs[1, 40:47] = [6 * dt, 5 * dt, 4 * dt, 3 * dt, 2 * dt, dt, 0.0]           # a stall
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                         duration=steps * dt, command_delay=seqs, n=3,
                         trace=('q', 'dq', 'theta', 'dtheta', 'theta_k', 'dtheta_k'))
    for i, seq in enumerate(seqs):
        ref = _hand_built_fifo_loop(seq, rate, steps)
        got = np.column_stack([res.trace[s][:, i] for s in ('q', 'dq', 'theta', 'dtheta',
                                                            'theta_k', 'dtheta_k')])
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6, err_msg=f'run {i}')
    # A sequence equal to a constant is that constant (the existing semantics).
    same = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                          duration=steps * dt, command_delay=0.4 * dt, trace=('q',))
    seq = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                         duration=steps * dt, command_delay=np.full((1, steps), 0.4 * dt),
                         trace=('q',))
    np.testing.assert_array_equal(same.trace['q'], seq.trace['q'])


def test_hold_until_command_keeps_the_state_until_the_first_arrival():
    rate, steps = 1000.0, 60
    dt = 1.0 / rate
    seq = np.full(steps, 0.4 * dt)
    seq[:9] = [9.6 * dt - k * dt for k in range(9)]     # the first command after 9.6 periods
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                         duration=steps * dt, command_delay=seq[None], n=1,
                         hold_until_command=True,
                         trace=('q', 'dq', 'theta', 'dtheta', 'theta_k', 'dtheta_k'))
    got = np.column_stack([res.trace[s][:, 0] for s in ('q', 'dq', 'theta', 'dtheta',
                                                        'theta_k', 'dtheta_k')])
    assert np.array_equal(got[:10], np.tile(X0, (10, 1)))       # braked through period 8
    assert not np.array_equal(got[10], X0)                      # 0 V, then u_0 in period 9
    np.testing.assert_allclose(got, _hand_built_fifo_loop(seq, rate, steps, hold=True),
                               rtol=0, atol=1e-6)


def test_a_delay_model_draws_each_runs_sequence_from_its_own_stream():
    from vsj_studies.delays import DelayModel

    rate = 1000.0
    rec = [np.r_[np.full(300, 0.3e-3), np.full(20, 4e-3), np.full(300, 0.5e-3)],
           np.full(500, 0.2e-3)]
    mdl = DelayModel(rec, rate, block_s=0.1)
    kw = dict(rate_hz=rate, duration=0.3, trace=('q',), command_delay=mdl)
    a = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', n=4, **kw)
    b = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', n=2, **kw)
    np.testing.assert_array_equal(a.trace['q'][:, :2], b.trace['q'])   # run i's own draws
    assert not np.array_equal(a.trace['q'][:, 0], a.trace['q'][:, 1])
    st = mdl.stats()
    assert st['periods'] == 1120 and st['late_bursts'] == 1
    assert st['longest_late_burst_periods'] == 20 and st['max_us'] == pytest.approx(4000.0)
    with pytest.raises(ValueError, match='DelayModel of 1000 Hz for a batch at 2000 Hz'):
        batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=2000.0,
                       duration=0.01, command_delay=mdl)


def test_the_delay_set_holds_its_stated_margin():
    """config/ppc_1khz.yaml header: constant delays up to 1.1 ms hold every funnel on
    the paper scenario at 1 kHz, 24 V; 1.25 ms breaks v_theta at 3.62 s."""
    p = PPCParams.from_yaml(os.path.join(os.path.dirname(DATA), '..', 'config',
                                         'ppc_1khz.yaml'))
    res = batch.simulate(p, model.TABLE_I, 'paper', rate_hz=1000.0, duration=10.0, n=3,
                         command_delay=np.array([1.0e-3, 1.1e-3, 1.25e-3]))
    assert res.ok[0] and res.ok[1]
    assert res.first(2) == ('v_theta', pytest.approx(3.623, abs=2e-3))

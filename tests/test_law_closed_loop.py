"""Closed loop of the PPC law with the CompAct-VSA model, the paper's scenario (Section IV).

This is the one place where the law meets the plant (vsj_sim_ros.model): the law itself
never imports it. Time: the simulator's stamps t_k, zero-order hold of the voltages, RK4 per
sample (vsj_studies.closed_loop).

Measured with this implementation (see the assertions; docs/findings.md):
  * funnel_init 'neutral' (default), the paper's gains, the 24 V supply: every funnel holds
    for 10 s at 10 and 2 kHz, max |e_q|/rho_q = 0.654, max |e_thk|/rho_thk = 0.059 (the
    independent implementation: 0.65, 0.06, the bounds of tests/claims.py); after 2 s both
    output errors stay within rho_inf = 0.01 rad; after 0.1 s |u_m| <= 5.0 V and
    |u_k| <= 1.31 V at 10 kHz, while at 2 kHz u_m sits at the 24 V limit ~41 % of the time
    (the funnels hold there as a saturated limit cycle). At 1 kHz the v_theta funnel breaks
    first, at a chaotic time (the window of tests/claims.py).
  * funnel_init 'widen' (the v_theta funnel stretched to 22.15 rad/s at t0, demand -3.5 kV):
    with 24 V the v_theta funnel breaks at tau ~ 13 ms; without a limit it holds at 10 kHz.
  * steady state (docs/findings.md#steady-output-error): theta_r in (17) has no reference
    term, so the ~1.03 rad the motor holds against gravity comes from e_theta ~ rho_theta,inf
    / 2 (the neutral point of the M = 0 band) plus theta_r ~ 0.18 rad from eps_vq, and e_q
    sits near -0.3 rho_q.
"""
import functools

import numpy as np
import pytest

from claims import (PAPER_1KHZ_BREAK_S, PAPER_10KHZ_RATIO_Q, PAPER_10KHZ_RATIO_THETA_K,
                    RHO_INF_OUTPUTS, WIDEN_24V_BREAK_S, within)
from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX
from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies.closed_loop import ClosedLoop

X0 = model.PAPER_INITIAL_STATE
COLUMNS = (['t', 'e_q', 'e_theta_k', 'u_m', 'u_k', 'theta_r', 'e_theta', 'eps_v_q']
           + [f'ratio_{k}' for k in PPC_LOOPS] + [f'violated_{k}' for k in PPC_LOOPS])
COL = [PPC_SIGNAL_INDEX[c] for c in COLUMNS]


@functools.lru_cache(maxsize=None)
def run(rate_hz, duration, voltage_limit, funnel_init='neutral'):
    """Scalar law + model.rk4_step_scalar (ClosedLoop, the simulator's stamps); returns
    (ctl, {label: array over the steps})."""
    plant = model.TABLE_I.replace(voltage_limit=voltage_limit)
    ctl = PPC(PPCParams.paper(voltage_limit=voltage_limit, funnel_init=funnel_init))
    loop = ClosedLoop(ctl, paper_reference, rate_hz, plant)
    x = X0
    loop.activate(x)
    steps = int(round(duration * rate_hz))
    rec = np.empty((steps, len(COL)))
    for k in range(steps):
        _, x = loop.step(x, k)
        rec[k] = ctl.signals[COL]
    return ctl, dict(zip(COLUMNS, rec.T))


def first_violations(r):
    return {loop: r['t'][np.argmax(r[f'violated_{loop}'])]
            for loop in PPC_LOOPS if np.any(r[f'violated_{loop}'])}


@pytest.mark.parametrize('rate_hz', [10_000, 2_000])
def test_paper_gains_at_24V_hold_every_funnel_with_neutral_activation(rate_hz):
    ctl, r = run(rate_hz, 10.0, 24.0)
    assert ctl.report.neutral == ('theta',) and ctl.report.widened == ()
    assert sum(ctl.violations.values()) == 0
    for loop in PPC_LOOPS:
        assert np.max(np.abs(r[f'ratio_{loop}'])) < 1.0, loop
    # The independent implementation's 0.65 and 0.06 (tests/claims.py).
    value, tol = PAPER_10KHZ_RATIO_Q
    assert np.max(np.abs(r['ratio_q'])) == pytest.approx(value, abs=tol)
    value, tol = PAPER_10KHZ_RATIO_THETA_K
    assert np.max(np.abs(r['ratio_theta_k'])) == pytest.approx(value, abs=tol)
    late = r['t'] >= 2.0                                   # Section IV: within rho_inf
    assert np.max(np.abs(r['e_q'][late])) <= RHO_INF_OUTPUTS
    assert np.max(np.abs(r['e_theta_k'][late])) <= RHO_INF_OUTPUTS
    after = r['t'] >= 0.1
    saturated = np.mean(np.abs(r['u_m'][after]) >= 24.0)
    assert np.max(np.abs(r['u_k'][after])) <= 1.32
    if rate_hz == 10_000:      # "well beneath 24 V": the paper's Fig. 7
        assert np.max(np.abs(r['u_m'][after])) <= 5.0 and saturated == 0.0
    else:                      # 2 kHz holds, but the link motor chatters at the limit
        assert 0.3 < saturated < 0.5


def test_paper_gains_at_24V_and_1kHz_break_v_theta_first_at_half_a_second():
    ctl, r = run(1_000, 1.0, 24.0)
    first = first_violations(r)
    assert min(first, key=first.get) == 'v_theta'
    assert within(first['v_theta'], PAPER_1KHZ_BREAK_S)     # chaotic: a window
    for label, values in r.items():
        assert np.all(np.isfinite(values)), label
    assert np.max(np.abs(r['u_m'])) == 24.0 and np.max(np.abs(r['u_k'])) <= 24.0


def test_widen_activation_breaks_at_24V_within_13ms_and_holds_without_a_limit():
    ctl, r = run(10_000, 0.1, 24.0, 'widen')
    assert ctl.report.widened == ('v_theta',)
    first = first_violations(r)
    assert min(first, key=first.get) == 'v_theta'
    assert within(first['v_theta'], WIDEN_24V_BREAK_S)
    ctl, r = run(10_000, 10.0, 1000.0, 'widen')
    assert sum(ctl.violations.values()) == 0
    value, tol = PAPER_10KHZ_RATIO_Q
    assert np.max(np.abs(r['ratio_q'])) == pytest.approx(value, abs=tol)
    assert np.max(np.abs(r['u_m'])) > 1000.0 - 1e-9        # the -3.5 kV demand at t0


def test_steady_state_bias_of_the_link_chain():
    _, r = run(10_000, 10.0, 24.0)
    steady = r['t'] >= 2.0
    # theta loop (M = 0) at its neutral point: e_theta = rho_theta,inf / 2 = 0.85 rad.
    assert np.mean(r['e_theta'][steady]) == pytest.approx(1.7 / 2, abs=0.002)
    # The rest of theta comes from theta_r = -kappa_vq (vT + 1/vT) eps_vq (17). By hand: at
    # rest theta = q + m g l_c sin q / sigma (eq 6-9: 4.95 Nm / 170..583 Nm/rad at q ~ 1, i.e.
    # + 0.008..0.029 rad), so theta_r = theta - e_theta ~ 1.01..1.03 - 0.85 = 0.16..0.18 rad.
    assert 0.14 <= np.mean(r["theta_r"][steady]) <= 0.21      # it swings: 0.00..0.35 rad
    assert np.all(np.sign(r['theta_r'][steady]) == -np.sign(r['eps_v_q'][steady]))
    # ... which needs e_q persistently negative (docs/findings.md#steady-output-error: a
    # nonzero fraction of the funnel; the mean over 5-10 s is -0.32 here).
    late = r['t'] >= 5.0
    assert -0.6 < np.mean(r['ratio_q'][late]) < -0.1
    assert np.mean(r['ratio_q'][late] < 0.0) == 1.0

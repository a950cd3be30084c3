"""Closed loop of the PPC law with the CompAct-VSA model, the paper's scenario (Section IV).

This is the one place where the law meets the plant (vsj_sim_ros.model): the law itself
never imports it. Fake time: t = k dt, zero-order hold of the voltages, RK4 per sample.

Measured with this implementation (see the assertions):
  * 10 kHz, plant and law limited at 1000 V (in effect unlimited after the first ms): every
    funnel holds, max |e_q|/rho_q = 0.654, max |e_thk|/rho_thk = 0.059, and after 0.1 s the
    voltages stay below 24 V (|u_m| <= 5.0 V, |u_k| <= 1.3 V);
  * with the 24 V limit the paper's gains violate the v_theta funnel at tau ~ 13 ms at every
    rate tried (1, 2, 5, 10 kHz): the first ~10 ms need far more than 24 V (the demand at
    t = 0 is -3.5 kV) and the link motor cannot follow v_theta once it reverses. At 10 kHz
    the threshold is ~52 V (48 V fails, 100 V holds).
"""
import numpy as np
import pytest

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX
from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model

X0 = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)
COLUMNS = (['t', 'e_q', 'e_theta_k', 'u_m', 'u_k'] + [f'ratio_{k}' for k in PPC_LOOPS]
           + [f'violated_{k}' for k in PPC_LOOPS])
COL = [PPC_SIGNAL_INDEX[c] for c in COLUMNS]


def run(rate_hz, duration, voltage_limit):
    """Scalar law + model.rk4_step_scalar; returns (ctl, {label: array over the steps})."""
    dt = 1.0 / rate_hz
    plant = model.TABLE_I.replace(voltage_limit=voltage_limit)
    ctl = PPC(PPCParams.paper(voltage_limit=voltage_limit))
    x = X0
    ctl.activate(x, paper_reference(0.0), 0.0)
    steps = int(round(duration * rate_hz))
    rec = np.empty((steps, len(COL)))
    for k in range(steps):
        t = k * dt
        u_m, u_k = ctl.update(x, paper_reference(t), t).tolist()
        rec[k] = ctl.signals[COL]
        x = model.rk4_step_scalar(x, u_m, u_k, dt, plant)
    return ctl, dict(zip(COLUMNS, rec.T))


def test_paper_scenario_10khz_without_voltage_bottleneck_holds_every_funnel():
    ctl, r = run(10_000, 10.0, 1000.0)
    assert sum(ctl.violations.values()) == 0
    for loop in PPC_LOOPS:
        assert np.max(np.abs(r[f'ratio_{loop}'])) < 1.0, loop
    assert np.max(np.abs(r['ratio_q'])) == pytest.approx(0.654, abs=0.01)
    assert np.max(np.abs(r['ratio_theta_k'])) == pytest.approx(0.059, abs=0.005)
    late = r['t'] >= 2.0
    assert np.max(np.abs(r['e_q'][late])) <= 0.01
    assert np.max(np.abs(r['e_theta_k'][late])) <= 0.01
    after = r['t'] >= 0.1        # the voltage limit only matters during the first 0.1 s
    assert np.max(np.abs(r['u_m'][after])) < 24.0 and np.max(np.abs(r['u_k'][after])) < 24.0
    assert np.max(np.abs(r['u_m'])) > 24.0


@pytest.mark.parametrize('rate_hz', [10_000, 1_000])
def test_paper_gains_at_24V_violate_v_theta_first_and_stay_finite(rate_hz):
    ctl, r = run(rate_hz, 10.0, 24.0)
    first = {loop: r['t'][np.argmax(r[f'violated_{loop}'])]
             for loop in PPC_LOOPS if np.any(r[f'violated_{loop}'])}
    assert min(first, key=first.get) == 'v_theta'
    assert first['v_theta'] == pytest.approx(0.013, abs=0.002)       # within 0.1 s
    assert ctl.violations['v_theta'] == np.sum(r['violated_v_theta']) > 0
    for label, values in r.items():
        assert np.all(np.isfinite(values)), label
    assert np.max(np.abs(r['u_m'])) == 24.0 and np.max(np.abs(r['u_k'])) <= 24.0

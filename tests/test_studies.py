"""The discrete-time studies: rate study, supply search, tuner, Monte Carlo, and the shipped
tuned configs.

The rate-study facts are pinned against hand-derived bounds (the zero-order-hold stability
limit of the motor velocity loop, docs/findings.md#initial-condition-vs-table-ii's
e_vtheta(0)) and against independent runs, break times in the windows of tests/claims.py;
the shipped configs (config/ppc_<rate>.yaml) against what they are claimed to meet under
their own funnel_init (neutral) with seeded measurement noise of 1e-9 rad in every run (the
paper scenario in the batch simulator and in the in-process ROS lockstep loop, the Monte
Carlo of plants, the reference family, sensor noise and real sensors): floors below the
spread scripts/claim_spreads.py measured (docs/studies.md#shipped-sets-under-perturbation).
"""
import argparse
import json
import math
import os
import re

import numpy as np
import pytest
import yaml

from claims import (PAPER_1KHZ_BREAK_S, PAPER_1KHZ_PAST_BREAK_S, RHO_INF_OUTPUTS,
                    UNLIMITED_BREAK_S, WIDEN_24V_BREAK_S, within)
from cliutil import assert_written
from vsj_studies import batch, montecarlo, rate_study, tune
from vsj_studies.noise_study import sensor_fields
from vsj_msgs_py.contract import PPC_LOOPS
from vsj_ppc_ros.law import PAPER_LOOPS, PPCParams

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')
# What each shipped config (config/ppc_<rate>.yaml, written by vsj-tune) is claimed to meet
# under its own funnel_init (neutral). A share of a Monte Carlo or a count of family members
# is chaotic at its edge: it moves with the last bits of libm and numpy (they differ between
# CPUs) and with any noise, and the noise-free figure is a special case (ppc_1khz.yaml: 97.5 %
# of +-20 % plants hold noise-free, 85 % with 1e-9 rad of measurement noise). So every run
# here sees seeded measurement noise PERTURB (1e-9 rad on the angles, 1e-8 rad/s on the
# velocities, noise seed 1), and each claim is a floor (or a window) below the spread
# measured over three such seeds by scripts/claim_spreads.py (docs/studies.md, "Shipped
# sets under perturbation", has the table and the noise-free figures):
#   rate [Hz];
#   mc20 / mc30: floor of the share of vsj-montecarlo's +-20 % / +-30 % plants (n 1000,
#     plant seed 0, paper reference, 10 s, +-24 V) that hold every funnel;
#   family: floor of the members of the reference family 'standard' (48) that hold every
#     funnel with max |e|/rho <= 0.8 for both outputs (member 0, the paper's, among them);
#   noise: {std [rad]: (lo, hi)} window of the share of 200 runs of the nominal plant under
#     that noise (10x on the velocities) that hold;
#   sensor: {setting: floor} of the +-20 % share with those sensors (vsj-noise-study's
#     settings: encoders, differenced velocities; issue target >= 95 % with 14-bit encoders).
# Measured min over the seeds -> floor: shares 2 points below, counts 2 members below.
CLAIMS = {
    'ppc_1khz_exact.yaml': {'rate': 1000.0, 'mc20': 0.98, 'mc30': 0.91, 'family': 30,
                            'noise': {1e-6: (0.0, 0.05)}},
    'ppc_1khz_robust.yaml': {'rate': 1000.0, 'mc20': 0.98, 'mc30': 0.98, 'family': 13,
                             'noise': {3e-6: (0.97, 1.0), 1e-5: (0.45, 0.72)}},
    'ppc_1khz.yaml': {'rate': 1000.0, 'mc20': 0.82, 'family': 7},
    'ppc_1khz_encoder.yaml': {'rate': 1000.0, 'mc20': 0.98, 'family': 26,
                              'sensor': {'enc14 diff': 0.975}},
    'ppc_500hz.yaml': {'rate': 500.0, 'mc20': 0.96, 'family': 11,
                       'noise': {3e-6: (0.85, 0.99)}},
}
PERTURB = montecarlo.noise_vector('1e-9')       # [rad, rad/s] the seeded perturbation
PERTURB_SEED = 1
# The paper's gains at the shipped rates, +-24 V, neutral activation: v_theta breaks at
# (vsj-rate-study, docs/studies.md). 250 and 500 Hz break within 32 / 20 ms, the same step
# under every perturbation measured (tests/claims.py); 1 kHz breaks at a chaotic time.
PAPER_GAINS_BREAK_S = {250.0: (0.032 - 1e-3, 0.032 + 1e-3), 500.0: (0.020 - 2e-3, 0.020 + 2e-3),
                       1000.0: PAPER_1KHZ_BREAK_S}
SHIPPED = {name: d['rate'] for name, d in CLAIMS.items()
           if os.path.exists(os.path.join(CONFIG, name))}


def breaks_in(first, window):
    """A run's (first loop, tau [s]) is v_theta within the window (lo, hi) [s]."""
    loop, tau = first
    return loop == 'v_theta' and within(tau, window)


def _k_small_signal(lp, rho):
    """Small-signal gain kappa (1 + (2a/rho)^2) of an M = 1 loop at funnel width rho."""
    return lp.kappa * (1.0 + (2.0 * lp.a / rho) ** 2)


def _k_stab(rate_hz):
    """ZOH stability bound of the motor velocity loop (tune.space_bounds, nominal plant)."""
    return {(d[0], d[1]): d[3] for d in tune.space_bounds(rate_hz)}[('v_theta', 'K')]


def test_rate_study_paper_gains_by_activation_mode_at_24v():
    """Paper gains, +-24 V, 1 kHz, the three activation modes side by side.

    strict is refused on v_theta: e_vtheta(0) = 19.93 rad/s against rho_0 = 9 (ratio
    2.21, docs/findings.md#initial-condition-vs-table-ii). widen starts v_theta at x = 0.9
    and breaks it at 13 ms; neutral starts every loop at eps = 0 and breaks v_theta at a
    chaotic time (the window of tests/claims.py)."""
    paper = PPCParams.paper()
    neutral, widen, strict = rate_study.study(paper, [1000.0], voltage_limit=24.0,
                                              duration=PAPER_1KHZ_PAST_BREAK_S,
                                              funnel_init=('neutral', 'widen', 'strict'))
    assert [r['funnel_init'] for r in (neutral, widen, strict)] == ['neutral', 'widen', 'strict']
    assert strict['refused'] == ['v_theta'] and not strict['held']
    ratio = float(re.search(r'e/rho_0 = ([0-9.]+)', strict['refused_message']).group(1))
    assert ratio == pytest.approx(19.93 / 9.0, abs=2e-3)
    assert breaks_in((widen['first_violation_loop'], widen['first_violation_tau_s']),
                     WIDEN_24V_BREAK_S)
    assert breaks_in((neutral['first_violation_loop'], neutral['first_violation_tau_s']),
                     PAPER_1KHZ_BREAK_S)
    assert neutral['max_abs_u_m_after_0_1s'] == 24.0     # saturated before it breaks


def test_rate_study_paper_gains_without_voltage_limit_follow_the_zoh_bound():
    """Paper gains, 1000 V: the v_theta loop's small-signal gain kappa (1 + (2a/rho)^2) is
    137 V/(rad/s) at rho_0 = 9 and 215 at rho_inf = 7; the ZOH bound B (1 + alpha) /
    (k (1 - alpha)), alpha = exp(-B dt / J), is 81.46 at 1 kHz, 162.7 at 2 kHz and 813 at
    10 kHz (Table I: B 7.7781, J 0.0575, k 1.4139). neutral (rho_vtheta(0) = 9) is unstable from t0 at 1 kHz
    (breaks at 4 ms) and becomes unstable at 2 kHz once rho < 8.17 (t > 40 ms; breaks at
    97.5 ms); widen starts at rho = 19.93/0.9 = 22.1 (gain 36.8, stable) and breaks at 1 kHz
    after rho has shrunk (132 ms). 10 kHz holds with both."""
    paper = PPCParams.paper()
    vt = paper.loops['v_theta']
    assert _k_stab(1000.0) == pytest.approx(81.46, abs=0.01)
    assert _k_stab(2000.0) == pytest.approx(162.73, abs=0.01)
    assert _k_stab(10000.0) == pytest.approx(813.4, abs=0.1)
    assert _k_small_signal(vt, 9.0) == pytest.approx(137.0, abs=0.1)
    assert _k_small_signal(vt, 9.0) > _k_stab(1000.0) > _k_small_signal(vt, 19.93 / 0.9)
    assert _k_small_signal(vt, 9.0) < _k_stab(2000.0) < _k_small_signal(vt, 7.0) < _k_stab(
        10000.0)
    rows = rate_study.study(paper, [1000.0, 2000.0, 10000.0],
                            voltage_limit=rate_study.UNLIMITED_V, duration=0.4,
                            funnel_init=('neutral', 'widen'))
    got = {(r['rate_hz'], r['funnel_init']): (r['first_violation_loop'],
                                               r['first_violation_tau_s']) for r in rows}
    for case, window in UNLIMITED_BREAK_S.items():      # unstable modes: tests/claims.py
        assert breaks_in(got[case], window), (case, got[case])
    fast = [r for r in rows if r['rate_hz'] == 10000.0]
    assert all(r['held'] for r in fast)
    assert all(r['max_abs_u_m_demand'] > 24.0 for r in fast)   # the first ms need far more


def test_rate_study_cli_runs_the_modes_side_by_side(tmp_path, capsys):
    out = tmp_path / 'rs'
    rc = rate_study.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rates',
                          '1000,2000', '--duration', '0.05', '--funnel-init',
                          'neutral,widen,strict', '--out', str(out)])
    assert rc == 0
    printed = capsys.readouterr()
    text = printed.out
    assert text.count('v_theta @ 13.0 ms') == 2 and text.count('refused (v_theta)') == 2
    assert_written(printed.err, [out / 'rate_study.png'], [out / 'rate_study.json'])
    assert 'Hz neutral' in printed.err                    # the progress line, by default
    doc = json.loads((out / 'rate_study.json').read_text())
    assert doc['funnel_init'] == ['neutral', 'widen', 'strict']
    assert [(r['rate_hz'], r['funnel_init']) for r in doc['rows']] == [
        (1000.0, 'neutral'), (1000.0, 'widen'), (1000.0, 'strict'),
        (2000.0, 'neutral'), (2000.0, 'widen'), (2000.0, 'strict')]
    assert [r['held'] for r in doc['rows']] == [True, False, False] * 2
    assert [r['refused'] for r in doc['rows']] == [None, None, ['v_theta']] * 2
    assert (out / 'rate_study.png').stat().st_size > 10000
    with pytest.raises(SystemExit):
        rate_study.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'),
                         '--funnel-init', 'neutral,soft'])


def test_smallest_supply_cli_writes_its_figure(tmp_path, capsys):
    out = tmp_path / 'ss'
    assert rate_study.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rates',
                            '5000', '--duration', '0.05', '--smallest-supply', '1,24,8',
                            '--no-progress', '--out', str(out)]) == 0
    printed = capsys.readouterr()
    assert_written(printed.err, [out / 'smallest_supply.png'], [out / 'smallest_supply.json'])
    assert 'smallest supply' not in printed.err           # --no-progress: no progress line
    (row,) = json.loads((out / 'smallest_supply.json').read_text())['supply']
    assert row['held_V'] is not None and len(row['grid']) >= 8


def test_study_without_out_writes_no_figure(capsys):
    assert rate_study.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rates',
                            '2000', '--duration', '0.01', '--no-progress']) == 0
    assert capsys.readouterr().err.splitlines()[-1] == 'figures: none (no --out given)'


def test_smallest_supply_brackets_what_single_runs_give():
    """rate_study.smallest_supply (batched grid bisection) against independent single runs
    at the two supplies it reports (paper gains, neutral, 5 kHz, 0.2 s)."""
    paper = PPCParams.paper()
    r = rate_study.smallest_supply(paper, 5000.0, 1.0, 24.0, 0.5, duration=0.2)
    assert r['monotone'] and 0.0 < r['held_V'] - r['failed_V'] <= 0.5
    (held,) = rate_study.study(paper, [5000.0], voltage_limit=r['held_V'], duration=0.2)
    (failed,) = rate_study.study(paper, [5000.0], voltage_limit=r['failed_V'], duration=0.2)
    assert held['held'] and not failed['held']
    assert failed['first_violation_loop'] == 'v_theta'


def test_montecarlo_cli_reports_fractions_per_noise_level(tmp_path, capsys):
    """Paper gains, 1 kHz, 6 plants at +-30 %, 0.05 s: with neutral activation (the file's)
    5 of 6 runs hold, the same as an independent batch run of those plants; widen breaks
    v_theta in all 6 (13 ms on the nominal plant)."""
    out = tmp_path / 'mc'
    rc = montecarlo.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rate',
                          '1000', '--n', '6', '--spread', '0.3', '--duration', '0.05',
                          '--noise', '1e-4', '--out', str(out)])
    assert rc == 0
    doc = json.loads((out / 'montecarlo.json').read_text())
    assert len(doc['levels']) == 2 and doc['levels'][1]['noise_std'][0] == 1e-4
    plants, _ = batch.perturbed_plants(6, 0.3, 0)
    # The CLI runs the kernel engine (the paper's gains at 1 kHz amplify an ulp within these
    # 50 steps, so the maxima are compared on the same engine).
    direct = batch.simulate(PPCParams.paper(), plants, batch.References.paper(),
                            rate_hz=1000.0, duration=0.05, voltage_limit=24.0, engine='kernel')
    assert int(np.sum(direct.ok)) == 5
    for level in doc['levels']:
        assert level['runs'] == 6 and level['fraction_held'] == pytest.approx(5 / 6)
        assert level['first_violated_loop_counts'] == {'v_theta': 1}
    assert doc['levels'][0]['worst_ratio_e_q'] == pytest.approx(
        float(np.max(direct.max_ratio['q'])), rel=1e-12)
    assert_written(capsys.readouterr().err, [out / 'montecarlo.png',
                                             out / 'montecarlo_noise1.png'],
                   [out / 'montecarlo.json'])
    assert [level['figure'] for level in doc['levels']] == ['montecarlo.png',
                                                            'montecarlo_noise1.png']
    widen = tmp_path / 'widen.yaml'
    widen.write_text(open(os.path.join(CONFIG, 'ppc_paper.yaml')).read().replace(
        'funnel_init: neutral', 'funnel_init: widen'))
    montecarlo.main(['--config', str(widen), '--rate', '1000', '--n', '6', '--spread', '0.3',
                     '--duration', '0.05', '--out', str(tmp_path / 'mcw')])
    level = json.loads((tmp_path / 'mcw' / 'montecarlo.json').read_text())['levels'][0]
    assert level['fraction_held'] == 0.0 and level['first_violated_loop_counts'] == {
        'v_theta': 6}


def test_tuner_space_round_trip_and_scores():
    space = tune.Space(rate_hz=1000.0)
    assert space.n == 24
    start = tune.bandwidth_start(1000.0)
    z = space.encode(start)
    assert np.all((z > 0.0) & (z < 1.0))
    decoded = space.decode(z)
    for loop, values in start.items():
        for field, value in zip(('rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa'), values):
            assert float(decoded[loop][field]) == pytest.approx(value, rel=1e-9), (loop, field)
    # The box admits only inner loops that are linearly stable under ZOH at the rate: the
    # paper's v_theta gain kappa (1 + (2a/rho)^2) = 215 V/(rad/s) is clipped at 1 kHz
    # (stable below ~82) but inside at 10 kHz.
    k_vt = {d[1]: d for d in space.dims if d[0] == 'v_theta'}['K']
    assert 80.0 < k_vt[3] < 82.0
    paper_z = space.encode(PAPER_LOOPS)
    assert paper_z[space.dims.index(k_vt)] == 1.0
    fast = tune.Space(rate_hz=10000.0)
    assert 0.0 < fast.encode(PAPER_LOOPS)[fast.dims.index(
        {d[1]: d for d in fast.dims if d[0] == 'v_theta'}['K'])] < 1.0
    # Output funnels are never searched.
    assert not any(q in ('rho_0', 'rho_inf', 'ratio', 'l', 'M') for loop, q, _, _ in space.dims
                   if loop in ('q', 'theta_k'))
    with pytest.raises(ValueError):
        tune.Space(search_m=('q',))
    # Scores: a run violated at t_v scores 2 + (1 - ln(t_v/1 ms)/ln(T/1 ms)); a pass scores
    # max(out/0.8, inter/0.95). Paper gains, 1 kHz, 0.3 s, neutral: at 1000 V v_theta
    # breaks at 4 ms (unstable from t0, see the rate-study test); at 24 V it holds 0.3 s.
    res = batch.simulate(PPCParams.paper(), batch.model.TABLE_I, 'paper', rate_hz=1000.0,
                         duration=0.3, voltage_limit=np.array([24.0, 1000.0]))
    s = tune.run_scores(res, 0.3)
    assert res.first(1) == ('v_theta', pytest.approx(0.004, abs=1e-9))
    assert s[1] == pytest.approx(3.0 - math.log(4.0) / math.log(300.0), rel=1e-12)
    assert res.ok[0]
    out = max(res.max_ratio['q'][0], res.max_ratio['theta_k'][0])
    inter = max(res.max_ratio[k][0] for k in ('v_q', 'theta', 'v_theta', 'v_k'))
    assert s[0] == pytest.approx(max(out / 0.8, inter / 0.95), rel=1e-12)
    assert tune.candidate_score(np.array([[0.5, 0.9], [0.5, 2.5]])).tolist() == [0.9, 2.5]


def test_tuner_writes_a_loadable_params_file(tmp_path, capsys):
    """A one-generation search (0.02 s runs) from tune.bandwidth_start at 1 kHz: every
    stage-1 candidate activates neutral, so the theta loop (M = 0) starts at x = 0.5 of its
    band and the best score is the intermediate margin 0.5/0.95; the 11 runs of family
    'small' hold, so vsj-tune reports verified and exits 0."""
    rc_path = tmp_path / 'tuned.yaml'
    rep = tmp_path / 'report.json'
    rc = tune.main(['--rate', '1000', '--out', str(rc_path), '--duration', '0.02',
                    '--popsize', '24', '--maxiter', '1', '--rounds', '1', '--train-plants',
                    '0', '--verify-plants', '0', '--verify-family', 'small', '--report',
                    str(rep)])
    assert rc == 0
    printed = capsys.readouterr().err
    assert_written(printed, [tmp_path / 'tuned_score.png'], [rc_path, rep])
    assert 'DE 1000 Hz 1/4' in printed                    # the progress line, by default
    report = json.loads(rep.read_text())
    # The figure's data: the best score after each generation of each of the 4 stages.
    assert [len(h['best_per_generation']) for h in report['history']] == [1, 1, 1, 1]
    assert report['history'][0]['best_per_generation'] == [report['history'][0]['score']]
    assert report['verified'] is True
    assert report['history'][0]['score'] == pytest.approx(0.5 / 0.95, rel=1e-12)
    assert (report['history'][-1]['verify_runs'], report['history'][-1]['verify_held']) == (
        11, 11)
    doc = yaml.safe_load(rc_path.read_text())
    params = doc['vsj_ppc']['ros__parameters']
    ref = yaml.safe_load(open(os.path.join(CONFIG, 'ppc_paper.yaml')))['vsj_ppc'][
        'ros__parameters']
    # Every law parameter (the shipped file leaves the defaulted ones out), read back exactly.
    assert set(params) == set(ref) | {'funnel_init_outputs', 'violation_margin',
                                      'velocity_filter', 'velocity_filter_hz', 'theta_r_integral',
                                      'theta_r_integral_limit', 'theta_r_integral_init'}
    assert params['theta_r_integral'] == 0.0                # the paper's law unless asked
    assert PPCParams.from_yaml(rc_path).to_flat_dict() == report['params']
    for loop in PPC_LOOPS:
        assert set(params[loop]) == set(ref[loop]) | {'widen_margin'}
        assert all(isinstance(v, float) for v in params[loop].values())
    for loop in ('q', 'theta_k'):             # Table II output funnels untouched
        assert (params[loop]['rho_0'], params[loop]['rho_inf'], params[loop]['l'],
                params[loop]['M']) == (0.1, 0.01, 4.0, 1.0)
    assert params['voltage_limit'] == 24.0
    assert params['funnel_init'] == 'neutral'             # the law's default
    PPCParams.from_yaml(str(rc_path))


def test_tuner_start_file_carries_its_widen_margin(tmp_path):
    """--start: the start file's per-loop widen_margin is in every candidate and in the
    written file (it is not searched); funnel_init is the law's default (neutral)."""
    start = tmp_path / 'start.yaml'
    text = open(os.path.join(CONFIG, 'ppc_1khz_exact.yaml')).read()
    start.write_text(text.replace('    v_theta:\n', '    v_theta:\n      widen_margin: 0.25\n'))
    assert PPCParams.from_yaml(str(start)).loops['v_theta'].widen_margin == 0.25
    out = tmp_path / 'tuned.yaml'
    tune.main(['--rate', '1000', '--out', str(out), '--start', str(start), '--stages', '4',
               '--duration', '0.02', '--popsize', '24', '--maxiter', '1', '--rounds', '1',
               '--train-plants', '0', '--verify-plants', '0', '--verify-family', 'paper'])
    p = PPCParams.from_yaml(str(out))
    assert {k: lp.widen_margin for k, lp in p.loops.items()} == {
        k: (0.25 if k == 'v_theta' else 0.1) for k in PPC_LOOPS}
    assert p.funnel_init == 'neutral'
    space = tune.Space(rate_hz=1000.0, widen_margin={'v_theta': 0.25})
    cand = space.params(np.full((space.n, 3), 0.5))
    assert np.all(cand.loops['v_theta'].widen_margin == 0.25)
    assert cand.loops['q'].widen_margin == 0.1 and cand.funnel_init == 'neutral'


def _shipped_params(name):
    return PPCParams.from_yaml(os.path.join(CONFIG, name))


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_is_tuned_as_documented(name):
    p = _shipped_params(name)
    for loop in ('q', 'theta_k'):
        lp = p.loops[loop]
        assert (lp.rho_0, lp.rho_inf, lp.l, lp.M) == (0.1, 0.01, 4.0, 1.0)
    assert p.voltage_limit == 24.0 and p.funnel_init == 'neutral'
    assert p.loops['theta'].M == 0.0          # Table II M kept for every loop
    assert all(p.loops[k].M == 1.0 for k in ('v_q', 'v_theta', 'v_k'))
    header = open(os.path.join(CONFIG, name)).read().split('vsj_ppc:')[0]
    assert 'funnel_init neutral' in header and 'vsj-tune ' in header


def test_every_claimed_config_is_shipped():
    assert sorted(SHIPPED) == sorted(CLAIMS)


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_holds_the_paper_scenario_in_the_batch_simulator(name):
    """Paper's x(0) and reference, nominal plant, 10 s at the config's rate, +-24 V: every
    funnel holds without noise and under three seeds of the perturbation, within the
    tuner's output margin (|e|/rho <= 0.8) and, after 2 s, within rho_inf = 0.01 rad."""
    rate = SHIPPED[name]
    params = _shipped_params(name)
    for fields in ({}, {'n': 3, 'noise_std': PERTURB, 'noise_seed': PERTURB_SEED}):
        res = batch.simulate(params, batch.model.TABLE_I, batch.References.paper(),
                             rate_hz=rate, duration=10.0, voltage_limit=24.0, **fields)
        assert np.all(res.ok), [res.first(i) for i in range(res.n)]
        assert np.all(res.max_ratio['q'] <= 0.8) and np.all(res.max_ratio['theta_k'] <= 0.8)
        assert np.all(res.max_abs_e_after <= RHO_INF_OUTPUTS)
        # neutral activation starts the theta loop (M = 0) at x = 0.5 of its band; no other
        # intermediate loop gets further out
        assert res.worst_intermediate_ratio[0] == pytest.approx(0.5, abs=2e-3)
    # The paper's gains fail the same run at this rate (v_theta, PAPER_GAINS_BREAK_S).
    window = PAPER_GAINS_BREAK_S[rate]
    paper = batch.simulate(PPCParams.paper(), batch.model.TABLE_I, batch.References.paper(),
                           rate_hz=rate, duration=window[1] + 0.05, voltage_limit=24.0)
    assert breaks_in(paper.first(0), window), paper.first(0)


def _perturbed_mc(name, spread, n=1000, **fields):
    """vsj-montecarlo's plants (+-spread, seed 0) on the paper reference, 10 s, +-24 V, each
    run under the seeded perturbation (or the noise in `fields`), on the compiled engine the
    study commands use (tests/test_kernel.py: its agreement with the numpy engine)."""
    plants, _ = batch.perturbed_plants(n, spread, 0) if spread else (batch.model.TABLE_I,
                                                                    None)
    fields = {'noise_std': PERTURB, **fields}
    return batch.simulate(_shipped_params(name), plants, batch.References.paper(),
                          rate_hz=SHIPPED[name], duration=10.0, voltage_limit=24.0, n=n,
                          noise_seed=PERTURB_SEED, workers=2, engine='kernel', **fields)


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_monte_carlo_of_plants_as_claimed(name):
    """+-20 % plants under the perturbation: at least the claimed share holds every funnel,
    each held run within the output margin."""
    res = _perturbed_mc(name, 0.2)
    assert np.mean(res.ok) >= CLAIMS[name]['mc20'], np.mean(res.ok)
    assert np.max(res.worst_output_ratio[res.ok]) <= 0.8


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_reference_family_coverage_as_claimed(name):
    """Reference family 'standard' (48 members), nominal plant, under the perturbation: at
    least the claimed number of members hold every funnel with the output margin, member 0
    (the paper's) among them."""
    rate = SHIPPED[name]
    fam = batch.reference_family('standard')
    res = batch.simulate(_shipped_params(name), batch.model.TABLE_I, fam, rate_hz=rate,
                         duration=10.0, x0=batch.scenario_states(fam), voltage_limit=24.0,
                         noise_std=PERTURB, noise_seed=PERTURB_SEED, workers=2,
                         engine='kernel')
    assert res.n == 48
    assert int(np.sum(res.meets(0.8))) >= CLAIMS[name]['family']
    assert res.meets(0.8)[0]


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_meets_its_spec_in_the_ros_lockstep_loop(name):
    """vsj-sim + vsj-ppc nodes in lockstep at the config's rate, the paper's scenario, 10 s."""
    pytest.importorskip('rclpy')
    from vsj_bringup.harness import closed_loop

    rate = SHIPPED[name]
    ppc = {k: v for k, v in _shipped_params(name).to_flat_dict().items()
           if k not in ('widen_margin', 'violation_margin')}
    with closed_loop(sim={'rate_hz': rate}, ppc=ppc, reference_duration=10.0) as loop:
        run = loop.run(seconds=10.0, timeout_s=300.0)
    s = run.signals
    assert s['violations_total'][-1] == 0
    for loop_name in PPC_LOOPS:
        assert np.max(np.abs(s[f'ratio_{loop_name}'])) < 1.0, loop_name
    assert np.max(np.abs(s['ratio_q'])) <= 0.8
    assert np.max(np.abs(s['ratio_theta_k'])) <= 0.8
    assert np.max(np.abs(run.u)) <= 24.0
    after2 = s['t'] >= 2.0
    assert np.max(np.abs(s['e_q'][after2])) <= 0.01
    assert np.max(np.abs(s['e_theta_k'][after2])) <= 0.01
    # The same run in the batch simulator gives the same worst ratios.
    res = batch.simulate(_shipped_params(name), batch.model.TABLE_I, 'paper', rate_hz=rate,
                         duration=10.0)
    assert res.max_ratio['q'][0] == pytest.approx(np.max(np.abs(s['ratio_q'])), rel=1e-3)
    assert math.isclose(res.max_ratio['theta_k'][0], np.max(np.abs(s['ratio_theta_k'])),
                        rel_tol=1e-3)


def test_tuner_noise_reaches_the_simulated_controller_and_is_seeded():
    """vsj-tune --noise: the training runs see seeded sensor noise (different from the
    noise-free run, identical for the same seed)."""
    scen = tune.Scenarios.from_lists([batch.References.paper()], [batch.model.TABLE_I])
    ppc = PPCParams.paper()
    clean, _ = tune.evaluate(ppc, scen, 10000.0, 0.05, 1000.0)
    std = np.array([1e-4, 1e-3] * 3)
    a, _ = tune.evaluate(ppc, scen, 10000.0, 0.05, 1000.0, noise_std=std, noise_seed=3)
    b, _ = tune.evaluate(ppc, scen, 10000.0, 0.05, 1000.0, noise_std=std, noise_seed=3)
    assert a.max_ratio['q'][0] != clean.max_ratio['q'][0]
    assert a.max_ratio['q'][0] == b.max_ratio['q'][0]


@pytest.mark.parametrize('name', sorted(n for n in SHIPPED if 'mc30' in CLAIMS[n]))
def test_shipped_config_monte_carlo_at_30_percent_as_claimed(name):
    """+-30 % plants under the perturbation, where the header documents it."""
    res = _perturbed_mc(name, 0.3)
    assert np.mean(res.ok) >= CLAIMS[name]['mc30'], np.mean(res.ok)


@pytest.mark.parametrize('name', sorted(n for n in SHIPPED if 'noise' in CLAIMS[n]))
def test_shipped_config_sensor_noise_as_claimed(name):
    """200 runs of the nominal plant, Gaussian noise STD on the positions, 10x on the
    velocities (vsj-montecarlo --spread 0 --noise STD): the share that holds every funnel
    lies in the claimed window (its spread over noise seeds is binomial-like: 200 runs)."""
    for std, window in CLAIMS[name]['noise'].items():
        res = _perturbed_mc(name, 0.0, n=200, noise_std=montecarlo.noise_vector(str(std)))
        assert within(np.mean(res.ok), window), (std, np.mean(res.ok))


@pytest.mark.parametrize('name', sorted(n for n in SHIPPED if 'sensor' in CLAIMS[n]))
def test_shipped_config_with_real_sensors_monte_carlo_as_claimed(name):
    """+-20 % plants with the sensor setting (and the perturbation): at least the claimed
    share holds every funnel, the held runs within the output margin (issue target: >= 95 %
    with 14-bit encoders and differenced velocities)."""
    for sensor, floor in CLAIMS[name]['sensor'].items():
        res = _perturbed_mc(name, 0.2, **sensor_fields(sensor))
        assert np.mean(res.ok) >= floor, (sensor, np.mean(res.ok))
        assert np.max(res.worst_output_ratio[res.ok]) <= 0.8
    assert CLAIMS[name]['sensor'].get('enc14 diff', 0.0) >= 0.95


def test_paper_gains_smallest_supply_at_2khz_as_documented():
    """vsj-rate-study --rates 10000,2000 --funnel-init neutral --smallest-supply 1,24,0.25
    (docs/studies.md): at 2 kHz every tested supply from 8.91 V to 24 V holds, 8.85 V breaks
    v_theta, and the outcome is not monotone below (8.04 V holds, 8.51 V breaks). The
    supplies are grid points of the search, run here again in a batch of their own. The
    breaks come early (0.1 s) and did not move under three seeds of 1e-9 rad noise."""
    v = np.array([8.040816326530612, 8.510204081632653, 8.845481049562682, 8.912536443148689,
                  24.0])
    res = batch.simulate(PPCParams.paper(), batch.model.TABLE_I, batch.References.paper(),
                         rate_hz=2000.0, duration=10.0, voltage_limit=v)
    assert res.ok.tolist() == [True, False, False, True, True]
    assert [res.first(i)[0] for i in (1, 2)] == ['v_theta', 'v_theta']


def test_tuner_carries_sensors_filter_and_searches_the_integral_extension(tmp_path):
    """vsj-tune --encoder-bits 14 --velocity-source difference --velocity-filter lowpass
    --filter-hz 50 --theta-r-integral 10 --search-integral: the candidates carry the filter,
    k_I is a dimension of the search (from 10, inside its box), and the runs see the
    encoders (tune.evaluate under those conditions differs from ideal sensors)."""
    out = tmp_path / 'enc.yaml'
    args = ['--rate', '1000', '--duration', '0.05', '--popsize', '8', '--maxiter', '1',
            '--rounds', '1', '--train-plants', '0', '--verify-plants', '0',
            '--verify-family', 'paper', '--stages', '1', '--velocity-filter', 'lowpass',
            '--filter-hz', '50', '--theta-r-integral', '10', '--search-integral',
            '--encoder-bits', '14', '--velocity-source', 'difference', '--no-progress',
            '--out', str(out)]
    ckpt = tmp_path / 'ckpt.json'
    tune.main(args + ['--checkpoint', str(ckpt)])
    p = PPCParams.from_yaml(out)
    assert p.velocity_filter == 'lowpass' and p.velocity_filter_hz == 50.0
    lo, hi = tune.INTEGRAL_BOUNDS[2:]
    assert lo <= p.theta_r_integral <= hi
    # A JSON checkpoint as --start carries the filter and k_I as a YAML start does.
    out2 = tmp_path / 'from_ckpt.yaml'
    tune.main(args[:args.index('--velocity-filter')] + [
        '--search-integral', '--no-progress', '--maxiter', '1', '--start', str(ckpt),
        '--out', str(out2)])
    p2 = PPCParams.from_yaml(out2)
    assert p2.velocity_filter == 'lowpass' and p2.velocity_filter_hz == 50.0
    assert lo <= p2.theta_r_integral <= hi
    space = tune.Space(rate_hz=1000.0, policies={'theta_r_integral': 10.0},
                       search_integral=True)
    z = space.encode({k: tuple(v) for k, v in PAPER_LOOPS.items()})
    assert space.n == len(tune.space_bounds(1000.0)) + 1
    assert space.params(z).theta_r_integral == pytest.approx(10.0, rel=1e-12)
    conditions = tune.conditions_from_args(argparse.Namespace(
        noise=0.0, late=None, delay_model=None, command_delay=None, encoder_bits=14,
        velocity_source='difference'))
    assert conditions['encoder_resolution'] == [2 * math.pi / 2 ** 14] * 3
    scen = tune.Scenarios.from_lists([batch.References.paper()], [batch.model.TABLE_I])
    clean, _ = tune.evaluate(p, scen, 1000.0, 0.05, 24.0)
    enc, _ = tune.evaluate(p, scen, 1000.0, 0.05, 24.0, **conditions)
    assert enc.max_ratio['q'][0] != clean.max_ratio['q'][0]

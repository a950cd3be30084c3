"""The discrete-time studies: rate study, tuner, Monte Carlo, and the shipped tuned configs.

The shipped configs (config/ppc_<rate>.yaml, written by vsj-tune) must pass their own spec
at their rate under +-24 V: no funnel violation in any loop and max |e|/rho <= 0.8 for both
outputs, in the batch simulator (reference family x perturbed plants) and in the in-process
ROS lockstep loop (simulator and controller nodes).
"""
import json
import math
import os

import numpy as np
import pytest
import yaml

from vsj_studies import batch, montecarlo, rate_study, tune
from vsj_msgs_py.contract import PPC_LOOPS
from vsj_ppc_ros.law import LOOP_FIELDS, PAPER_LOOPS, PPCParams

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')
# What each shipped config (config/ppc_<rate>.yaml, written by vsj-tune) is documented to meet
# in its header and the README, as measured: the fraction of a +-20 % Monte Carlo of plants on
# the paper's reference (vsj-montecarlo --n 1000 --seed 0) that holds every funnel, and the
# members of the reference family 'standard' that hold on the nominal plant. A change in the
# law, the model or the file that loses any of it fails here.
DOCUMENTED = {'ppc_1khz.yaml': {'rate': 1000.0, 'mc20_held': 1.0, 'family_held': 33},
              'ppc_1khz_robust.yaml': {'rate': 1000.0, 'mc20_held': 1.0, 'family_held': 16,
                                       'mc30_held': 1.0, 'noise_1e-6_held': 1.0},
              'ppc_500hz.yaml': {'rate': 500.0, 'mc20_held': 0.94, 'family_held': 13}}
SHIPPED = {name: d['rate'] for name, d in DOCUMENTED.items()
           if os.path.exists(os.path.join(CONFIG, name))}


def test_rate_study_flags_the_paper_gains_at_1khz():
    paper = PPCParams.paper(funnel_init='widen')     # widened activation: broken at 13 ms
    (row,) = rate_study.study(paper, [1000.0], voltage_limit=24.0, duration=0.2)
    assert not row['held']
    assert row['first_violation_loop'] == 'v_theta'
    assert row['first_violation_tau_s'] == pytest.approx(0.013, abs=1e-9)
    assert row['max_abs_u_m_after_0_1s'] == 24.0
    # Without the limit (1000 V): 1 kHz breaks v_theta at 0.13 s, 10 kHz holds.
    rows = rate_study.study(paper, [1000.0, 10000.0], voltage_limit=rate_study.UNLIMITED_V,
                            duration=0.4)
    assert not rows[0]['held'] and rows[0]['first_violation_loop'] == 'v_theta'
    assert 0.12 < rows[0]['first_violation_tau_s'] < 0.15
    assert rows[1]['held'] and rows[1]['max_ratio_e_q'] < 1.0
    assert rows[1]['max_abs_u_m_demand'] > 24.0          # the first ms need far more


def test_rate_study_cli_writes_json_and_figure(tmp_path, capsys):
    out = tmp_path / 'rs'
    rc = rate_study.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rates',
                          '1000,2000', '--duration', '0.6', '--out', str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert 'v_theta @ 4' in text and 'held' in text
    doc = json.loads((out / 'rate_study.json').read_text())
    assert [r['rate_hz'] for r in doc['rows']] == [1000.0, 2000.0]
    # Neutral activation (the file's): 1 kHz breaks v_theta at ~0.43 s, 2 kHz holds.
    assert doc['rows'][0]['first_violation_loop'] == 'v_theta'
    assert 0.40 <= doc['rows'][0]['first_violation_tau_s'] <= 0.50
    assert doc['rows'][1]['held']
    assert (out / 'rate_study.png').stat().st_size > 10000


def test_montecarlo_cli_reports_fractions_per_noise_level(tmp_path, capsys):
    out = tmp_path / 'mc'
    rc = montecarlo.main(['--config', os.path.join(CONFIG, 'ppc_paper.yaml'), '--rate',
                          '1000', '--n', '6', '--spread', '0.3', '--duration', '1.0',
                          '--noise', '1e-4', '--out', str(out)])
    assert rc == 0
    doc = json.loads((out / 'montecarlo.json').read_text())
    assert len(doc['levels']) == 2 and doc['levels'][1]['noise_std'][0] == 1e-4
    for level in doc['levels']:          # the paper's gains at 1 kHz, 24 V break within 1 s
        assert level['fraction_held'] == 0.0 and level['runs'] == 6
        assert level['first_violated_loop_counts'] == {'v_theta': 6}
    assert (out / 'montecarlo.png').exists() and (out / 'montecarlo_noise1.png').exists()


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
    # Scores: an earlier violation scores worse; a pass is <= 1 iff the margins hold.
    res = batch.simulate(PPCParams.paper(funnel_init='widen'), batch.model.TABLE_I, 'paper',
                         rate_hz=1000.0, duration=0.3, voltage_limit=np.array([24.0, 1000.0]))
    s = tune.run_scores(res, 0.3)
    assert s[0] > s[1] > 2.0                  # 13 ms vs 134 ms
    assert tune.candidate_score(np.array([[0.5, 0.9], [0.5, 2.5]])).tolist() == [0.9, 2.5]


def test_tuner_writes_a_loadable_params_file(tmp_path):
    rc_path = tmp_path / 'tuned.yaml'
    rep = tmp_path / 'report.json'
    rc = tune.main(['--rate', '1000', '--out', str(rc_path), '--duration', '0.02',
                    '--popsize', '24', '--maxiter', '1', '--rounds', '1', '--train-plants',
                    '0', '--verify-plants', '0', '--verify-family', 'small', '--report',
                    str(rep)])
    assert rc in (0, 1)
    doc = yaml.safe_load(rc_path.read_text())
    params = doc['vsj_ppc']['ros__parameters']
    ref = yaml.safe_load(open(os.path.join(CONFIG, 'ppc_paper.yaml')))['vsj_ppc'][
        'ros__parameters']
    assert set(params) == set(ref)
    for loop in PPC_LOOPS:         # the shipped file's keys, and every other is the law's
        assert set(ref[loop]) <= set(params[loop]) <= set(LOOP_FIELDS)
        assert all(isinstance(v, float) for v in params[loop].values())
    for loop in ('q', 'theta_k'):             # Table II output funnels untouched
        assert (params[loop]['rho_0'], params[loop]['rho_inf'], params[loop]['l'],
                params[loop]['M']) == (0.1, 0.01, 4.0, 1.0)
    assert params['voltage_limit'] == 24.0
    PPCParams.from_yaml(str(rc_path))
    assert json.loads(rep.read_text())['history']


def _shipped_params(name):
    return PPCParams.from_yaml(os.path.join(CONFIG, name))


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_is_tuned_as_documented(name):
    p = _shipped_params(name)
    for loop in ('q', 'theta_k'):
        lp = p.loops[loop]
        assert (lp.rho_0, lp.rho_inf, lp.l, lp.M) == (0.1, 0.01, 4.0, 1.0)
    assert p.voltage_limit == 24.0 and p.funnel_init == 'widen'
    assert p.loops['theta'].M == 0.0          # Table II M kept for every loop
    assert all(p.loops[k].M == 1.0 for k in ('v_q', 'v_theta', 'v_k'))


def test_both_tuned_configs_are_shipped():
    assert sorted(SHIPPED) == sorted(DOCUMENTED)


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_holds_the_paper_scenario_in_the_batch_simulator(name):
    """Paper's x(0) and reference, nominal plant, 10 s at the config's rate, +-24 V."""
    rate = SHIPPED[name]
    res = batch.simulate(_shipped_params(name), batch.model.TABLE_I, 'paper', rate_hz=rate,
                         duration=10.0, voltage_limit=24.0)
    assert res.ok[0], res.first(0)
    assert res.worst_output_ratio[0] <= 0.8
    assert res.worst_intermediate_ratio[0] < 1.0
    assert np.nanmax(res.max_abs_e_after[0]) <= 0.01          # e <= rho_inf after 2 s
    # The paper's gains, activated as the config is (widen), fail the same run at this rate
    # (13 ms, v_theta).
    paper = batch.simulate(PPCParams.paper(funnel_init=_shipped_params(name).funnel_init),
                           batch.model.TABLE_I, 'paper', rate_hz=rate, duration=0.05,
                           voltage_limit=24.0)
    assert not paper.ok[0] and paper.first(0)[0] == 'v_theta'


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_monte_carlo_of_plants_as_documented(name):
    """vsj-montecarlo --n 1000 --spread 0.2 --seed 0 (paper reference): the documented share
    holds every funnel, and every run that holds meets the output margin 0.8."""
    rate = SHIPPED[name]
    res, _ = montecarlo.run(_shipped_params(name), rate, 1000, 0.2, 0, workers=2)
    assert np.mean(res.ok) >= DOCUMENTED[name]['mc20_held']
    assert np.all(res.worst_output_ratio[res.ok] <= 0.8)


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_config_reference_family_coverage_as_documented(name):
    """Reference family 'standard' (48 members), nominal plant: at least the documented
    number of members hold every funnel with the output margin."""
    rate = SHIPPED[name]
    fam = batch.reference_family('standard')
    res = batch.simulate(_shipped_params(name), batch.model.TABLE_I, fam, rate_hz=rate,
                         duration=10.0, x0=batch.scenario_states(fam), voltage_limit=24.0,
                         workers=2)
    assert res.n == 48
    assert int(np.sum(res.meets(0.8))) >= DOCUMENTED[name]['family_held']
    assert res.meets(0.8)[0]                                  # member 0: the paper's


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


def test_robust_1khz_config_holds_at_30_percent_and_with_1e_6_rad_noise():
    """ppc_1khz_robust.yaml, as its header documents: +-30 % plants (1000, seed 0) and seeded
    sensor noise of 1e-6 rad / 1e-5 rad/s on the nominal plant (50 runs) hold every funnel;
    ppc_1khz.yaml loses every run at that noise (the README's noise finding)."""
    doc = DOCUMENTED['ppc_1khz_robust.yaml']
    robust = _shipped_params('ppc_1khz_robust.yaml')
    res, _ = montecarlo.run(robust, 1000.0, 1000, 0.3, 0, workers=2)
    assert np.mean(res.ok) >= doc['mc30_held']
    noise = montecarlo.noise_vector('1e-6')
    n = 50
    runs = dict(plant=batch.broadcast_plant(batch.model.TABLE_I, n),
                reference=batch.References.paper().tile(n), rate_hz=1000.0, duration=10.0,
                x0=np.tile(batch.PAPER_INITIAL_STATE, (n, 1)), voltage_limit=24.0, noise_std=noise,
                noise_seed=0, workers=2)
    assert np.mean(batch.simulate(robust, **runs).ok) >= doc['noise_1e-6_held']
    assert not np.any(batch.simulate(_shipped_params('ppc_1khz.yaml'), **runs).ok)

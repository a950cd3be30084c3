"""vsj-demo end to end on a short paper scenario: bag, metrics.json (contract keys), figures,
and the run printed beside the paper's Section IV claims."""
import json
import re

import pytest

from claims import paper_10khz_ratio
from cliutil import assert_written
from vsj_bringup import demo
from vsj_bringup.analyze import CONTRACT_KEYS


def test_scenario_paper_is_the_paper_gains_at_10khz_with_the_24v_supply():
    sc = demo.load_scenario('config/scenario_paper.yaml')
    assert (sc['rate_hz'], sc['voltage_limit'], sc['duration']) == (10000.0, 24.0, 10.0)
    assert sc['ppc_params'].endswith('config/ppc_paper.yaml') and sc['paper_claims'] is True
    assert sc['reference'] == {'profile': 'paper'}


def test_demo_runs_the_paper_scenario_into_a_directory(tmp_path, capfd):
    out = tmp_path / 'paper'
    args = ['--config', 'config/scenario_paper.yaml', '--out', str(out), '--duration', '0.5']
    assert demo.main(args) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert list(metrics)[:len(CONTRACT_KEYS)] == list(CONTRACT_KEYS)
    assert metrics['steps'] == 5001 and metrics['control_rate_hz'] == pytest.approx(10000.0)
    assert metrics['duration_s'] == pytest.approx(0.5, abs=1e-3)
    assert isinstance(metrics['steps'], int) and isinstance(metrics['funnel_violations'], int)
    # The first 0.5 s of Section IV at 10 kHz / 24 V (docs/findings.md#what-holds: 0.653 and
    # 0.0594 over the whole run; both maxima fall in the first 0.5 s).
    assert metrics['funnel_violations'] == 0
    assert metrics['max_ratio_e_q'] == paper_10khz_ratio('q')
    assert metrics['max_ratio_e_theta_k'] == paper_10khz_ratio('theta_k')
    # The controller's output funnels are Table II's (the neutral start changes theta only).
    assert metrics['max_ratio_e_q_table_ii'] == pytest.approx(metrics['max_ratio_e_q'],
                                                              rel=1e-9)
    # The link motor meets the 24 V supply only at 0.5-0.7 ms (3 clipped steps); after
    # 0.1 s it stays below 5 V (docs/findings.md#what-holds: 4.99 V).
    assert metrics['max_abs_u_m'] == 24.0
    assert metrics['saturation']['u_m'] == {'steps': 3, 'last_t': pytest.approx(7e-4)}
    assert metrics['saturation']['u_k'] == {'steps': 0, 'last_t': None}
    assert metrics['max_abs_u_m_after_0_1s'] < 5.0
    # Eq (9) with Table I, by hand: sigma(2.15) = 1.62e-4 2.15^2 / (0.015 - 0.006 2.15)^2.
    sigma0 = 1.62e-4 * 2.15 ** 2 / (0.015 - 0.006 * 2.15) ** 2
    assert metrics['stiffness_initial_nm_per_rad'] == pytest.approx(sigma0, rel=1e-12)
    assert sigma0 == pytest.approx(169.8, abs=0.05)
    figures = sorted(p.name for p in (out / 'figures').glob('*.png'))
    assert {'fig5_angles.png', 'fig6_output_errors.png', 'fig7_voltages.png'} <= set(figures)
    assert (out / 'bag' / 'metadata.yaml').exists()
    # The run beside the paper: measured | paper | holds, also in metrics.json.
    claims = {r['claim']: r for r in metrics['paper_claims']}
    assert claims['e_q inside its Table II funnel (Fig. 6): max |e_q|/rho']['holds'] is True
    assert claims['every funnel of the cascade (Theorem 1): violating steps']['holds'] is True
    assert claims['control effort (Fig. 7): max |u_m| [V]']['holds'] is False
    assert claims['control effort (Fig. 7): max |u_m| after 0.1 s [V]']['holds'] is True
    assert claims['steady state: max |e_q| after 2 s [rad]']['holds'] is None   # 0.5 s run
    assert claims['stiffness at x(0), eq (9) [Nm/rad]']['holds'] is False       # 169.8 vs 200
    captured = capfd.readouterr()
    printed = captured.out
    assert 'max_ratio_e_q' in printed and 'supply 24.0 V' in printed
    # The last lines name the bag, metrics.json and every figure (the analysis' figures).
    assert_written(captured.err, [out / 'figures' / name for name in metrics['figures']],
                   [out / 'bag', out / 'metrics.json'])
    assert {'funnels.png', 'normalized_errors.png', 'stiffness.png'} <= set(metrics['figures'])
    assert 'paper (0.5 s @ 10000 Hz)' in captured.err         # the progress line
    table = printed[printed.index('claim (paper, Section IV)'):]
    assert 'measured' in table.splitlines()[0] and 'holds' in table.splitlines()[0]
    cells = {c[0]: c[1:] for c in (re.split(r'\s{2,}', ln.strip())
                                   for ln in table.splitlines()[1:12])}
    assert cells['e_q inside its Table II funnel (Fig. 6): max |e_q|/rho'] == [
        '0.653', '< 1', 'holds']
    measured, paper, holds = cells['control effort (Fig. 7): max |u_m| [V]']
    assert (measured, paper) == ('24', 'well beneath 24')
    assert holds.startswith('does not hold (at the supply limit: demand clipped on 3 steps')
    assert 'wall time in all' in printed
    # A second run into the same directory is refused unless --overwrite.
    assert demo.main(args) == 2
    assert demo.main(args + ['--overwrite']) == 0

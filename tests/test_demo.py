"""vsj-demo end to end on a short paper scenario: bag, metrics.json (contract keys), figures."""
import json

import pytest

from vsj_bringup import demo

CONTRACT_KEYS = (
    'duration_s', 'control_rate_hz', 'steps', 'wall_time_s', 'real_time_factor',
    'funnel_violations', 'max_abs_e_q', 'max_abs_e_theta_k', 'max_abs_e_q_after_2s',
    'max_abs_e_theta_k_after_2s', 'max_ratio_e_q', 'max_ratio_e_theta_k', 'max_abs_u_m',
    'max_abs_u_k', 'max_abs_u_m_after_0_1s', 'max_abs_u_k_after_0_1s',
    'stiffness_min_nm_per_rad', 'stiffness_max_nm_per_rad')


def test_demo_runs_the_paper_scenario_into_a_directory(tmp_path, capfd):
    out = tmp_path / 'paper'
    args = ['--config', 'config/scenario_paper.yaml', '--out', str(out), '--duration', '0.5']
    assert demo.main(args) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert set(CONTRACT_KEYS) <= set(metrics)
    assert metrics['steps'] == 5001 and metrics['control_rate_hz'] == pytest.approx(10000.0)
    assert metrics['duration_s'] == pytest.approx(0.5, abs=1e-3)
    assert metrics['funnel_violations'] == 0 and metrics['max_ratio_e_q'] < 1.0
    assert isinstance(metrics['steps'], int) and isinstance(metrics['funnel_violations'], int)
    figures = sorted(p.name for p in (out / 'figures').glob('*.png'))
    assert {'fig5_angles.png', 'fig6_output_errors.png', 'fig7_voltages.png'} <= set(figures)
    assert (out / 'bag' / 'metadata.yaml').exists()
    printed = capfd.readouterr().out
    assert 'max_ratio_e_q' in printed and 'wrote' in printed
    # A second run into the same directory is refused unless --overwrite.
    assert demo.main(args) == 2
    assert demo.main(args + ['--overwrite']) == 0

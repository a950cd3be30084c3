"""vsj-demo on the two-joint arm (config/scenario_arm.yaml, `make demo-arm`): the bag with the
per-joint topics, metrics.json per joint (every funnel of both joints held) and the one-joint
figures of each joint (*_joint<i>.png)."""
import json

import pytest

from vsj_bringup import demo
from vsj_bringup.analyze import CONTRACT_KEYS, ppc_per_joint
from vsj_bringup.bag_arrays import joint_count
from vsj_bringup.record import contract_topics
from vsj_msgs_py import contract

FIGURES = ('fig5_angles', 'fig6_output_errors', 'fig7_voltages', 'funnels',
           'normalized_errors', 'stiffness')
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def test_contract_topics_of_n_joints_and_back():
    assert contract_topics(1) == {t: t for t in contract.TOPIC_TYPES}
    two = contract_topics(2)
    for base in contract.PER_JOINT_TOPICS:
        assert base not in two
        assert two[f'{base}_1'] == two[f'{base}_2'] == base
    assert two[contract.TOPIC_JOINT_STATES] == contract.TOPIC_JOINT_STATES
    assert joint_count(contract_topics(1)) == 1 and joint_count(two) == 2
    assert joint_count(['/vsj/ppc/signals_3', '/vsj/stiffness_x']) == 3


def test_scenario_arm_is_the_arm_configs_at_1khz_24v():
    sc = demo.load_scenario('config/scenario_arm.yaml')
    assert (sc['rate_hz'], sc['voltage_limit'], sc['duration']) == (1000.0, 24.0, 10.0)
    assert sc['sim_params'].endswith('config/arm_2dof.yaml')
    assert sc['ppc_params'].endswith('config/ppc_arm_2dof.yaml')
    assert sc['reference'] == {'profile': 'arm'} and sc['paper_claims'] is False
    assert len(ppc_per_joint(sc['ppc_params'])) == 2


@pytest.mark.slow
def test_demo_arm_10s_writes_bag_metrics_per_joint_and_figures_per_joint(tmp_path, capfd):
    out = tmp_path / 'arm'
    assert demo.main(['--config', 'config/scenario_arm.yaml', '--out', str(out),
                      '--no-progress']) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    # The bag: every /vsj topic of the one-joint demo, the per-joint ones per joint.
    assert (out / 'bag' / 'metadata.yaml').exists()
    counts = metrics['messages']
    for topic in ('/vsj/joint_states', '/vsj/voltage_command', '/vsj/stiffness_1',
                  '/vsj/stiffness_2', '/vsj/ppc/signals_1', '/vsj/ppc/signals_2'):
        assert counts[topic] >= 10001, topic
    assert set(contract_topics(2)) <= set(counts)
    # Metrics: the contract keys over the joints first, then each joint's.
    assert list(metrics)[:len(CONTRACT_KEYS)] == list(CONTRACT_KEYS)
    assert metrics['joint_count'] == 2 and [j['joint'] for j in metrics['joints']] == [1, 2]
    assert metrics['steps'] == 10001 and metrics['funnel_violations'] == 0
    for jm in metrics['joints']:
        # Every funnel of the joint held, from the metrics: no violating step, |e/rho| < 1.
        assert jm['steps'] == 10001 and jm['activations'] == 1
        assert jm['funnel_violations'] == 0 and jm['first_violation'] is None
        assert jm['violations_per_loop'] == dict.fromkeys(contract.PPC_LOOPS, 0)
        assert set(jm['max_ratio_per_loop']) == set(contract.PPC_LOOPS)
        assert all(0.0 < r < 1.0 for r in jm['max_ratio_per_loop'].values()), jm['joint']
        assert jm['signals_matched_to_states'] == 10001
        assert jm['max_abs_u_m'] <= 24.0 and jm['max_abs_u_k'] <= 24.0
    assert metrics['max_ratio_e_q'] == max(j['max_ratio_e_q'] for j in metrics['joints'])
    # The figures: the one-joint set, once per joint.
    want = {f'{name}_joint{i}.png' for name in FIGURES for i in (1, 2)}
    assert set(metrics['figures']) == want
    for name in want:
        assert (out / 'figures' / name).read_bytes()[:8] == PNG_MAGIC, name
    printed = capfd.readouterr().out
    assert 'per joint (2 joints):' in printed and 'funnels held' in printed

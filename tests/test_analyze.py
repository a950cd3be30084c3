"""`vsj-analyze`: metrics against the loop's own arrays, figures, CSV, label sets, bag kinds."""
import dataclasses
import json
import math
import pathlib
import subprocess
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from claims import PAPER_1KHZ_BREAK_S, within
from cliutil import assert_written
from rosutil import ros_executor, spin_until
from vsj_bringup.bag_figures import build_figures
from vsj_bringup.analyze import (CONTRACT_KEYS, analyze, compute_metrics, format_paper_claims,
                                 load_bag, main, paper_claims, write_csv)
from vsj_bringup.harness import closed_loop, paper_trajectory_msg
from vsj_bringup.procs import bin_path, stop
from vsj_bringup.record import BagRecorder, rosbags_qos
from vsj_msgs_py import bag, contract, qos
from vsj_msgs_py.views import joint_state_msg, signals_msg
from vsj_ppc_ros.law import PPCParams, band
from vsj_ppc_ros.profiles import paper_reference

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
ROOT = pathlib.Path(__file__).resolve().parents[1]


def table2_rho(t, rho_0=0.1, rho_inf=0.01, l=4.0):
    return (rho_0 - rho_inf) * np.exp(-l * t) + rho_inf


@pytest.fixture(scope='module')
def loop_bag(tmp_path_factory):
    """2.2 s of the paper scenario at 1 kHz / 24 V, recorded in-process: the paper's gains
    break the v_theta funnel at ~0.48 s there (docs/findings.md#sampling-rate), so violations
    are included."""
    out = tmp_path_factory.mktemp('loop') / 'bag'
    with closed_loop(sim={'rate_hz': 1000.0}, ppc={}, reference_duration=2.5) as loop:
        rec = loop.add_node(BagRecorder(out, context=loop.context))
        assert loop.spin_until(lambda: loop.sim._pub_state.get_subscription_count() == 3
                               and loop.ppc._pub_sigs[0].get_subscription_count() == 2, 10.0)
        wall = loop.run(seconds=2.2).wall_time_s
        loop.executor.remove_node(loop.ppc)        # lockstep halts: nothing new to record
        rec.drain(loop.executor)
        run = loop.result(wall)
        loop.executor.add_node(loop.ppc)           # destroyed with the harness
        rec.close()
    return out, run


def test_metrics_match_the_loops_own_arrays(loop_bag):
    path, run = loop_bag
    data = load_bag(path)
    m = compute_metrics(data)
    s = run.signals
    n = len(s['t'])
    assert list(m)[:len(CONTRACT_KEYS)] == list(CONTRACT_KEYS)
    assert m['steps'] == n == len(run.u) >= 2200 and m['time_base'] == 'signals'
    assert m['control_rate_hz'] == pytest.approx(1000.0, rel=1e-9)
    assert m['duration_s'] == pytest.approx(n * 1e-3, rel=1e-9)
    # Every row is matched to the state it answered: stamp = t0 + t with t0 = 0 here.
    np.testing.assert_array_equal(data['state_t'][data['signal_state']], run.t[:n])
    # Output errors and ratios, independently: states minus the paper's reference, Table II rho.
    t = run.t[:n]
    q_d, tk_d = paper_reference(t)
    e_q, e_tk = run.x[:n, 0] - q_d, run.x[:n, 4] - tk_d
    assert m['max_abs_e_q'] == pytest.approx(np.max(np.abs(e_q)), abs=1e-9)
    assert m['max_abs_e_theta_k'] == pytest.approx(np.max(np.abs(e_tk)), abs=1e-9)
    late = t >= 2.0
    assert m['max_abs_e_q_after_2s'] == pytest.approx(np.max(np.abs(e_q[late])), abs=1e-9)
    assert m['max_abs_e_theta_k_after_2s'] == pytest.approx(np.max(np.abs(e_tk[late])),
                                                            abs=1e-9)
    assert m['max_ratio_e_q'] == pytest.approx(np.max(np.abs(e_q) / table2_rho(t)), rel=1e-6)
    assert m['max_ratio_e_theta_k'] == pytest.approx(np.max(np.abs(e_tk) / table2_rho(t)),
                                                     rel=1e-6)
    # Voltages from the commands the simulator got (one per step, in order).
    assert m['max_abs_u_m'] == np.max(np.abs(run.u[:, 0]))
    assert m['max_abs_u_k'] == np.max(np.abs(run.u[:, 1]))
    assert m['max_abs_u_m_after_0_1s'] == np.max(np.abs(run.u[t >= 0.1, 0]))
    assert m['max_abs_u_k_after_0_1s'] == np.max(np.abs(run.u[t >= 0.1, 1]))
    # Violations: the controller node's own counters.
    assert m['funnel_violations'] == sum(run.ppc_stats['violations'].values()) > 0
    assert m['violations_per_loop'] == run.ppc_stats['violations']
    assert m['first_violation']['loop'] == 'v_theta'
    assert within(m['first_violation']['t'], PAPER_1KHZ_BREAK_S)
    # Extra keys. Output ratios over Table II's rho(t), computed here from the states.
    assert m['max_ratio_e_q_table_ii'] == pytest.approx(np.max(np.abs(e_q) / table2_rho(t)),
                                                        rel=1e-6)
    assert m['max_ratio_e_theta_k_table_ii'] == pytest.approx(
        np.max(np.abs(e_tk) / table2_rho(t)), rel=1e-6)
    # Saturation: the steps where the law's demand exceeded the 24 V it could apply.
    s_um = run.signals['u_m_demand']
    clipped = np.abs(s_um) > 24.0
    assert np.all(np.abs(run.u[clipped, 0]) == 24.0) and clipped.sum() > 0
    assert m['saturation']['u_m'] == {'steps': int(clipped.sum()),
                                      'last_t': pytest.approx(t[clipped][-1])}
    # Desired stiffness: eq (9) on the paper's theta_kd at the rows' t.
    desired = contract.stiffness(tk_d)
    assert m['desired_stiffness_min_nm_per_rad'] == pytest.approx(np.min(desired), rel=1e-9)
    assert m['desired_stiffness_max_nm_per_rad'] == pytest.approx(np.max(desired), rel=1e-9)
    assert m['stiffness_initial_nm_per_rad'] == pytest.approx(contract.stiffness(2.15),
                                                              rel=1e-12)
    # Stiffness over the controlled states, eq (9) on theta_k (Table I as the simulator).
    sigma = contract.stiffness(run.x[:n, 4])
    assert m['stiffness_min_nm_per_rad'] == pytest.approx(np.min(sigma), rel=1e-12)
    assert m['stiffness_max_nm_per_rad'] == pytest.approx(np.max(sigma), rel=1e-12)
    # Wall time from the receive times: within the harness's own measurement of the run.
    assert 0.5 * run.wall_time_s < m['wall_time_s'] <= run.wall_time_s + 0.05
    assert m['real_time_factor'] == pytest.approx(m['duration_s'] / m['wall_time_s'])
    given = compute_metrics(data, wall_time_s=4.0)
    assert given['wall_time_s'] == 4.0
    assert given['real_time_factor'] == pytest.approx(m['duration_s'] / 4.0)
    assert m['activations'] == 1 and m['notes'] == []


def test_paper_claims_table_against_known_metrics(loop_bag, tmp_path, capsys):
    """paper_claims on hand-made metrics (criteria of Section IV), then the CLI on the 1 kHz
    bag, where the paper's gains break the funnels."""
    good = {'max_ratio_e_q_table_ii': 0.654, 'max_ratio_e_theta_k_table_ii': 0.0594,
            'funnel_violations': 0, 'first_violation': None, 'max_abs_e_q_after_2s': 0.0048,
            'max_abs_e_theta_k_after_2s': 0.0002, 'max_abs_u_m': 24.0, 'max_abs_u_k': 1.3,
            'max_abs_u_m_after_0_1s': 4.99, 'max_abs_u_k_after_0_1s': 1.3,
            'saturation': {'u_m': {'steps': 3, 'last_t': 7e-4}, 'u_k': {'steps': 0,
                                                                        'last_t': None}},
            'desired_stiffness_min_nm_per_rad': 169.8, 'desired_stiffness_max_nm_per_rad': 583.1,
            'stiffness_initial_nm_per_rad': 169.8}
    rows = paper_claims(good)
    holds = [r['holds'] for r in rows]
    #         e_q   e_thk  all6  ss_q  ss_thk u_m    u_k   u_m.1 u_k.1 sigma_d sigma(0)
    assert holds == [True, True, True, True, True, False, True, True, True, True, False]
    assert 'demand clipped on 3 steps' in rows[5]['note']
    bad = {**good, 'max_ratio_e_q_table_ii': 1.2, 'funnel_violations': 5,
           'first_violation': {'loop': 'v_theta', 't': 0.482}, 'max_abs_e_q_after_2s': 0.011,
           'max_abs_u_m': 23.9, 'desired_stiffness_max_nm_per_rad': 595.3,
           'stiffness_initial_nm_per_rad': 199.0, 'max_abs_e_theta_k_after_2s': None}
    holds = [r['holds'] for r in paper_claims(bad)]
    assert holds == [False, True, False, False, None, True, True, True, True, False, True]
    assert paper_claims(bad)[2]['note'] == 'first: v_theta at 0.482 s'
    text = format_paper_claims(rows)
    assert text.splitlines()[0].split() == ['claim', '(paper,', 'Section', 'IV)', 'measured',
                                            'paper', 'holds']
    assert len(text.splitlines()) == 1 + len(rows)
    # The CLI on the 1 kHz / 24 V bag: funnels broken, reported as such.
    path, _ = loop_bag
    assert main([str(path), '--out', str(tmp_path / 'a'), '--paper-claims']) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if 'every funnel of the cascade' in ln)
    assert 'does not hold (first: v_theta at 0.4' in line


def _strict_json(path):
    def refuse(token):
        raise ValueError(f'non-JSON number {token}')
    return json.loads(path.read_text(), parse_constant=refuse)


def test_cli_writes_metrics_json_and_the_figures(loop_bag, tmp_path, capsys):
    path, _ = loop_bag
    out = tmp_path / 'analysis'
    assert main([str(path), '--out', str(out)]) == 0
    printed = capsys.readouterr()
    assert 'max_ratio_e_q' in printed.out
    metrics = _strict_json(out / 'metrics.json')
    assert set(CONTRACT_KEYS) <= set(metrics)
    assert isinstance(metrics['steps'], int) and isinstance(metrics['funnel_violations'], int)
    names = ['fig5_angles.png', 'stiffness.png', 'fig6_output_errors.png', 'fig7_voltages.png',
             'funnels.png', 'normalized_errors.png']
    assert metrics['figures'] == names
    for name in names:
        png = (out / 'figures' / name).read_bytes()
        assert png.startswith(PNG_MAGIC) and len(png) > 10_000, name
    assert_written(printed.err, [out / 'figures' / name for name in names],
                   [out / 'metrics.json'])
    assert not (out / 'states.csv').exists()          # only with --csv


# --- synthetic bags: known values, other label sets, storages ----------------------------------
RATE = 1000.0
N_STATES = 1000
STAMP0 = 5.0                    # [s] first state stamp
RECV0, RECV_STEP = 100.0, 0.002     # [s] receive times: half real time
ACTIVATIONS = ((200, 600), (600, 999))   # state index ranges answered, t restarts at each
# An "other" label set: the contract's output-loop labels in reverse order, no violation
# flags, plus one the analyser does not know.
OTHER_LABELS = ('future_label', 'u_k', 'u_m', 'ratio_theta_k', 'rho_theta_k', 'e_theta_k',
                'ratio_q', 'rho_q', 'e_q', 't')


def _ns(seconds):
    return int(round(seconds * 1e9))


def _theta_k(k):
    return 2.0 + 0.1 * np.sin(k / 100.0)


def write_synthetic_bag(path, signals=True, storage=StoragePlugin.MCAP, stiffness_from=None):
    """States at 1 kHz (stamp STAMP0 + k ms); when asked, signals of two activations and
    /vsj/stiffness = 1000 + k Nm/rad from state `stiffness_from` on (a late subscription)."""
    with Writer(path, version=bag.BAG_VERSION, storage_plugin=storage) as writer:
        ts = bag.typestore()
        js = writer.add_connection(contract.TOPIC_JOINT_STATES,
                                   contract.TOPIC_TYPES[contract.TOPIC_JOINT_STATES],
                                   typestore=ts, offered_qos_profiles=[rosbags_qos(qos.STATE_QOS)])
        sg = writer.add_connection(contract.TOPIC_PPC_SIGNALS,
                                   contract.TOPIC_TYPES[contract.TOPIC_PPC_SIGNALS],
                                   typestore=ts)
        st = writer.add_connection(contract.TOPIC_STIFFNESS,
                                   contract.TOPIC_TYPES[contract.TOPIC_STIFFNESS], typestore=ts)
        answered = {}
        for a, b in ACTIVATIONS:
            answered.update({k: (k - a) / RATE for k in range(a, b)})
        for k in range(N_STATES):
            x = (1.0 + 1e-3 * k, 0.0, 1.02, 0.0, _theta_k(k), 0.0)
            recv = RECV0 + k * RECV_STEP
            writer.write(js, _ns(recv), serialize_message(
                joint_state_msg(x, (0.0, 0.0, 0.0), _ns(STAMP0 + k / RATE))))
            if stiffness_from is not None and k >= stiffness_from:
                writer.write(st, _ns(recv + 1e-5), serialize_message(Float64(data=1000.0 + k)))
            if signals and k in answered:
                t = answered[k]
                e_q = 0.01 * np.sin(10.0 * t)
                values = {'t': t, 'e_q': e_q, 'rho_q': 0.1, 'ratio_q': e_q / 0.1,
                          'e_theta_k': -0.002, 'rho_theta_k': 0.1, 'ratio_theta_k': -0.02,
                          'u_m': 30.0 * np.exp(-10.0 * t), 'u_k': -1.0, 'future_label': 7.0}
                msg = signals_msg([values[lab] for lab in OTHER_LABELS], labels=OTHER_LABELS)
                writer.write(sg, _ns(recv + 0.0005), serialize_message(msg))
    return path


def _bands(fig):
    """Per axes of fig: [(y min, y max) of each shaded band (PolyCollection)]."""
    from matplotlib.collections import PolyCollection
    out = []
    for ax in fig.axes:
        polys = [c for c in ax.collections if isinstance(c, PolyCollection)]
        out.append([(min(p.vertices[:, 1].min() for p in c.get_paths()),
                     max(p.vertices[:, 1].max() for p in c.get_paths())) for c in polys])
    return out


def test_every_funnel_is_shaded_with_its_own_band(loop_bag):
    """The six loops of the paper's cascade each get a shaded funnel: e_i/rho_i inside
    law.band(M_i, branch) (theta: M = 0, (0, 1); the others (-1, 1)), e_i inside
    (lo rho_i, hi rho_i) with rho_i from the signals; the outputs in Fig. 6 too."""
    path, run = loop_bag
    data = load_bag(path)
    figs = build_figures(data)
    assert list(figs) == ['fig5_angles', 'stiffness', 'fig6_output_errors', 'fig7_voltages',
                          'funnels', 'normalized_errors']
    s = run.signals
    ppc = PPCParams.paper()
    normalized, funnels = _bands(figs['normalized_errors']), _bands(figs['funnels'])
    assert len(normalized) == len(funnels) == len(contract.PPC_LOOPS) == 6
    for loop, norm, fun in zip(contract.PPC_LOOPS, normalized, funnels):
        assert len(norm) == 1 and len(fun) == 1, loop            # one shaded band each
        lo, hi = band(ppc.loops[loop].M, 1.0 if s[f'e_{loop}'][0] >= 0 else -1.0)
        assert norm[0] == pytest.approx((float(lo), float(hi))), loop
        rho = s[f'rho_{loop}']
        assert fun[0] == pytest.approx((float(lo) * rho.max() if lo < 0 else 0.0,
                                        float(hi) * rho.max()), rel=1e-9), loop
    assert normalized[2][0] == (0.0, 1.0)                         # theta, M = 0
    fig6 = _bands(figs['fig6_output_errors'])
    assert [len(b) for b in fig6] == [1, 1]
    assert fig6[0][0] == pytest.approx((-0.1, 0.1))               # Table II rho_q(0)
    assert [ax.get_ylabel() for ax in figs['fig7_voltages'].axes] == ['$u_m$ [V]', '$u_k$ [V]']
    assert figs['fig5_angles'].axes[-1].get_xlabel() == 'time since activation [s]'


def test_funnel_band_follows_m_and_the_branch_of_each_activation(tmp_path):
    """Synthetic bag, two activations: e_q(t0) = 0 (branch +1) and e_theta_k = -0.002
    (branch -1); with M = 0.5 the bands are (-0.5, 1) and (-1, 0.5)."""
    data = load_bag(write_synthetic_bag(tmp_path / 'bag'))
    paper = PPCParams.paper()
    ppc = dataclasses.replace(paper, loops={
        k: dataclasses.replace(lp, M=0.5) if k in ('q', 'theta_k') else lp
        for k, lp in paper.loops.items()})
    figs = build_figures(data, ppc)
    assert _bands(figs['normalized_errors']) == [[(-0.5, 1.0)], [(-1.0, 0.5)]]
    assert _bands(figs['funnels']) == [[pytest.approx((-0.05, 0.1))],
                                       [pytest.approx((-0.1, 0.05))]]


def test_other_label_set_and_two_activations(tmp_path):
    data = load_bag(write_synthetic_bag(tmp_path / 'bag'))
    m = compute_metrics(data)
    rows = sum(b - a for a, b in ACTIVATIONS)
    t = np.concatenate([np.arange(b - a) / RATE for a, b in ACTIVATIONS])
    assert data['signal_labels'] == OTHER_LABELS
    # Rows matched to their states in both activations (t0 = 5.2 s, then 5.6 s).
    k = np.concatenate([np.arange(a, b) for a, b in ACTIVATIONS])
    np.testing.assert_allclose(data['state_t'][data['signal_state']], STAMP0 + k / RATE,
                               atol=1e-9)
    assert m['steps'] == rows and m['activations'] == 2
    assert m['control_rate_hz'] == pytest.approx(RATE)
    assert m['duration_s'] == pytest.approx(rows / RATE)
    # The signals' receive span (rows at k = 200 .. 998) at half real time.
    assert m['wall_time_s'] == pytest.approx((998 - 200) * RECV_STEP, abs=1e-6)
    assert m['real_time_factor'] == pytest.approx(m['duration_s'] / m['wall_time_s'])
    assert m['max_abs_e_q'] == pytest.approx(np.max(np.abs(0.01 * np.sin(10.0 * t))))
    assert m['max_ratio_e_q'] == pytest.approx(np.max(np.abs(0.1 * np.sin(10.0 * t))))
    assert m['max_abs_e_theta_k'] == pytest.approx(0.002)
    assert m['max_abs_u_m'] == pytest.approx(30.0)
    assert m['max_abs_u_m_after_0_1s'] == pytest.approx(30.0 * math.exp(-1.0))
    assert m['max_abs_u_k_after_0_1s'] == 1.0
    # Nothing after 2 s, no flags and not all six ratios: null, with notes.
    assert m['max_abs_e_q_after_2s'] is None and m['max_abs_e_theta_k_after_2s'] is None
    assert m['funnel_violations'] is None
    sigma = contract.stiffness(_theta_k(k))
    assert m['stiffness_min_nm_per_rad'] == pytest.approx(np.min(sigma))
    assert m['stiffness_max_nm_per_rad'] == pytest.approx(np.max(sigma))
    assert any('violations not counted' in n for n in m['notes'])
    assert any('eq (9)' in n for n in m['notes'])       # no /vsj/stiffness in this bag


def test_stiffness_pairs_with_its_states_when_subscribed_late(tmp_path):
    data = load_bag(write_synthetic_bag(tmp_path / 'bag', stiffness_from=150))
    assert np.all(np.isnan(data['stiffness'][:150]))
    np.testing.assert_array_equal(data['stiffness'][150:], 1000.0 + np.arange(150, N_STATES))
    m = compute_metrics(data)           # over the answered states 200 .. 998
    assert (m['stiffness_min_nm_per_rad'], m['stiffness_max_nm_per_rad']) == (1200.0, 1998.0)
    assert not any('eq (9)' in n for n in m['notes'])


def test_csv_export_columns(tmp_path):
    data = load_bag(write_synthetic_bag(tmp_path / 'bag'))
    paths = write_csv(data, tmp_path / 'csv')
    tables = {p.rsplit('/', 1)[-1]: np.genfromtxt(p, delimiter=',', names=True) for p in paths}
    states, signals = tables['states.csv'], tables['signals.csv']
    assert states.dtype.names == ('stamp_s', 'receive_s', *contract.STATE_LABELS, 'tau_E_nm',
                                  'tau_m_nm', 'tau_k_nm', 'stiffness_nm_per_rad')
    assert len(states) == N_STATES
    np.testing.assert_allclose(states['q'], 1.0 + 1e-3 * np.arange(N_STATES))
    assert signals.dtype.names == ('receive_s', 'state_stamp_s', *OTHER_LABELS)
    assert len(signals) == sum(b - a for a, b in ACTIVATIONS)
    t0 = np.repeat([STAMP0 + a / RATE for a, _ in ACTIVATIONS], [b - a for a, b in ACTIVATIONS])
    np.testing.assert_allclose(signals['state_stamp_s'] - signals['t'], t0, atol=1e-9, rtol=0)
    assert open(paths[2]).readline().strip() == 'receive_s,u_m_v,u_k_v'


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_bag_with_only_joint_states(tmp_path, storage):
    path = write_synthetic_bag(tmp_path / 'bag', signals=False, storage=storage)
    metrics = analyze(path, tmp_path / 'out', csv=True)
    assert metrics['time_base'] == 'states'
    assert metrics['steps'] == N_STATES - 1
    assert metrics['duration_s'] == pytest.approx((N_STATES - 1) / RATE)
    assert metrics['control_rate_hz'] == pytest.approx(RATE)
    assert metrics['wall_time_s'] == pytest.approx((N_STATES - 1) * RECV_STEP, abs=1e-6)
    for key in CONTRACT_KEYS:
        if key.startswith(('max_', 'funnel')):
            assert metrics[key] is None, key
    assert metrics['stiffness_max_nm_per_rad'] == pytest.approx(contract.stiffness(2.1))
    assert any('no /vsj/ppc/signals' in n for n in metrics['notes'])
    assert metrics['figures'] == ['fig5_angles.png', 'stiffness.png']
    for name in metrics['figures']:
        assert (tmp_path / 'out' / 'figures' / name).read_bytes().startswith(PNG_MAGIC)
    _strict_json(tmp_path / 'out' / 'metrics.json')


def test_unreadable_input_is_a_clear_error(tmp_path, capsys):
    assert main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    killed = tmp_path / 'killed'
    killed.mkdir()
    (killed / 'killed.mcap').write_bytes(b'\x89MCAP0\r\n')
    assert main([str(killed), '--out', str(tmp_path / 'o')]) == 2
    assert f'vsj-record --recover {killed}' in capsys.readouterr().err


def test_bag_recorded_while_the_nodes_ran_as_separate_processes(tmp_path):
    """vsj-sim, vsj-ppc and vsj-record as three processes, lockstep 1 kHz, reference from here."""
    out = tmp_path / 'bag'
    cmds = ([bin_path('vsj-record'), '-o', str(out)],
            [bin_path('vsj-sim'), '--ros-args', '-p', 'mode:=lockstep', '-p', 'rate_hz:=1000'],
            [bin_path('vsj-ppc'), '--ros-args', '--params-file',
             str(ROOT / 'config/ppc_paper.yaml'), '-p', 'use_sim_time:=true'])
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in cmds]
    try:
        with ros_executor() as (executor, context):
            last_t = []
            node = Node('test_reference', context=context)
            node.create_subscription(
                Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                lambda m: last_t.append(m.data[contract.PPC_SIGNAL_INDEX['t']]),
                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            pub = node.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                        qos.REFERENCE_QOS)
            executor.add_node(node)
            reference = paper_trajectory_msg(2.0)
            # Published until the controller runs: a publication can reach the recorder
            # before the controller has discovered this publisher.
            next_send = [0.0]

            # The loop starts with the reference: only once the recorder is in the graph on
            # the loop's topics too (a loaded host discovers it late: it missed 0.23 s).
            watched = (contract.TOPIC_PPC_SIGNALS, contract.TOPIC_JOINT_STATES,
                       contract.TOPIC_VOLTAGE_COMMAND)

            def running():
                if not last_t and time.monotonic() >= next_send[0]:
                    if (pub.get_subscription_count() >= 2         # controller + recorder
                            and all(node.count_subscribers(t) >= 2 for t in watched)):
                        pub.publish(reference)
                        next_send[0] = time.monotonic() + 1.0
                return bool(last_t) and last_t[-1] >= 1.0
            assert spin_until(executor, running, 120.0)
    finally:
        stop(procs[1:])                 # the loop first, then the recorder drains and closes
        stop(procs[:1])
    assert procs[0].returncode == 0
    data = load_bag(out)
    m = compute_metrics(data)
    assert m['steps'] >= 1000 and m['time_base'] == 'signals'
    assert m['control_rate_hz'] == pytest.approx(1000.0)
    assert m['wall_time_s'] > 0.0 and m['real_time_factor'] > 0.0
    assert not any('eq (9)' in n for n in m['notes'])     # /vsj/stiffness paired
    # Each row found the state it answered: q - q_d there is the controller's e_q.
    idx = data['signal_state']
    assert (idx >= 0).sum() >= m['steps'] - 1
    cols = {lab: data['signals'][:, j] for j, lab in enumerate(data['signal_labels'])}
    ok = idx >= 0
    np.testing.assert_allclose(data['x'][idx[ok], 0] - cols['q_d'][ok], cols['e_q'][ok],
                               atol=1e-12)
    np.testing.assert_allclose(data['x'][idx[ok], 4] - cols['theta_k_d'][ok],
                               cols['e_theta_k'][ok], atol=1e-12)

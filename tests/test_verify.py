"""`vsj-verify` and the CSV / bag references it reads (vsj_studies.verify,
vsj_ppc_ros.reference.load_csv / write_csv, vsj_msgs_py.bag.read_reference).

The Monte Carlos here are small (a few to 20 plants, 0.5-2.5 s): they check the verdicts of
claims the project states elsewhere with margin to spare -- `config/ppc_1khz_exact.yaml`
holds every funnel on +-20 % plants with 1e-9 rad of measurement noise (99.9-100 % of 1000
plants over 10 s, docs/studies.md "Shipped sets under perturbation"), with output ratios
near 0.26 -- not the digits of one run.
"""
import json
import math
import os

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer

from vsj_msgs_py import bag, contract
from vsj_msgs_py.spec import load_params_file, write_params_file
from vsj_msgs_py.views import trajectory_msg
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import (TrajectoryError, load_csv, pchip_slopes, sample_points,
                                   write_csv)
from vsj_sim_ros import model
from vsj_studies import verify

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXACT = os.path.join(ROOT, 'config', 'ppc_1khz_exact.yaml')
DT = 1e-3                     # [s] spacing of the written references


def _write(path, profile, duration_s):
    t = np.arange(int(round(duration_s / DT)) + 1) * DT
    pos, vel = sample_points(profile, t)
    write_csv(path, t, pos, vel)
    return t, pos, vel


# --- CSV files --------------------------------------------------------------------------------
def test_csv_round_trip_gives_the_points_back(tmp_path):
    t = np.cumsum(np.r_[0.0, np.random.default_rng(1).uniform(0.001, 0.05, 200)])
    pos, vel = sample_points(paper_reference, t)
    write_csv(tmp_path / 'ref.csv', t, pos, vel)
    traj = load_csv(tmp_path / 'ref.csv')
    # 17 significant digits print every double exactly: the same numbers back.
    assert math.isnan(traj.start_s)
    assert np.array_equal(traj.times, t)
    assert np.array_equal(traj.positions, pos) and np.array_equal(traj.velocities, vel)
    # Without velocities: the PCHIP slopes, as for a message without them; columns may come
    # in any order, with spaces, comments and blank lines.
    (tmp_path / 'hand.csv').write_text('# link and stiffness motor, rad\n'
                                       'theta_kd, t ,q_d\n\n2.2,0,1.0\n2.25,0.5,1.1\n'
                                       '# a comment\n2.25,1.5,1.0\n')
    traj = load_csv(tmp_path / 'hand.csv')
    pts = np.array([[1.0, 2.2], [1.1, 2.25], [1.0, 2.25]])
    assert traj.times.tolist() == [0.0, 0.5, 1.5] and np.array_equal(traj.positions, pts)
    np.testing.assert_array_equal(traj.velocities, pchip_slopes(traj.times, pts))


@pytest.mark.parametrize('text, reason, where', [
    ('t,q_d,stiffness\n0,1,2\n', 'csv_header', ["bad.csv:1", "unknown column 'stiffness'"]),
    ('t,q_d\n0,1\n', 'csv_header', ['bad.csv:1', "no column 'theta_kd'"]),
    ('t,q_d,theta_kd,dq_d\n0,1,2,0\n', 'csv_header', ['dq_d without dtheta_kd']),
    ('t,q_d,theta_kd,q_d\n0,1,2,1\n', 'csv_header', ["column 'q_d' twice"]),
    ('# only a comment\n\nt,q_d,theta_kd\n0,1,2.2\n0.1,abc,2.2\n', 'csv_cell',
     ['bad.csv:5', 'column 2 (q_d)', "'abc'"]),
    ('t,q_d,theta_kd\n0,1,2.2\n0.1,1,nan\n', 'csv_cell', ['bad.csv:3', 'column 3 (theta_kd)']),
    ('t,q_d,theta_kd\n0,1,2.2\n0.1,1\n', 'csv_row', ['bad.csv:3', '2 cells']),
    ('t,q_d,theta_kd\n0,1,2.2\n0.2,1,2.2\n0.2,1,2.2\n', 'non_increasing_time',
     ['bad.csv:4', 'column 1 (t)', 'on line 3']),
    ('t,q_d,theta_kd\n', 'empty', ['no points']),
    ('', 'empty', ['no header']),
])
def test_bad_csv_files_are_refused_naming_file_line_and_column(tmp_path, text, reason, where):
    path = tmp_path / 'bad.csv'
    path.write_text(text)
    with pytest.raises(TrajectoryError) as err:
        load_csv(path)
    assert err.value.reason == reason
    for fragment in where:
        assert fragment in str(err.value)


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(TrajectoryError, match='unreadable') as err:
        load_csv(tmp_path / 'nope.csv')
    assert 'nope.csv' in str(err.value)


# --- bags -------------------------------------------------------------------------------------
def _bag(path, messages):
    with Writer(path, version=bag.BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(contract.TOPIC_REFERENCE,
                                     contract.TOPIC_TYPES[contract.TOPIC_REFERENCE],
                                     typestore=bag.typestore())
        for k, msg in enumerate(messages):
            writer.write(conn, 1_000_000_000 * (k + 1), serialize_message(msg))
    return path


def test_bag_reference_first_or_last_as_the_controller_reads_it(tmp_path):
    t = np.arange(101) * 0.01
    pos, vel = sample_points(paper_reference, t)
    first = trajectory_msg(t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])
    # The second in stiffness [Nm/rad] on the vsj_stiffness joint, without velocities.
    sigma = contract.stiffness(pos[:, 1])
    second = trajectory_msg(t, pos[:, 0] + 0.1, sigma, stiffness_joint=contract.JOINT_STIFFNESS)
    path = _bag(tmp_path / 'rec', [first, second])
    traj, src = verify.load_reference(path, 'first')
    assert (src['index'], src['messages']) == (0, 2)
    np.testing.assert_allclose(traj.times, t, atol=1e-9)         # Duration: integer ns
    assert np.array_equal(traj.positions, pos) and np.array_equal(traj.velocities, vel)
    # The last, from the bag's storage file; stiffness through the exact inverse of eq (9).
    mcap = next(path.glob('*.mcap'))
    traj, src = verify.load_reference(mcap, 'last')
    assert src['index'] == 1 and math.isnan(traj.start_s)
    np.testing.assert_allclose(traj.positions[:, 1], pos[:, 1], rtol=1e-12)
    np.testing.assert_array_equal(traj.positions[:, 0], pos[:, 0] + 0.1)
    empty = _bag(tmp_path / 'empty', [])
    with pytest.raises(bag.BagError, match='no trajectory_msgs/msg/JointTrajectory'):
        verify.load_reference(empty)


# --- a trajectory as the batch's reference ----------------------------------------------------
def test_a_trajectory_in_the_batch_is_the_profile_it_samples_on_both_engines():
    """The Hermite interpolant of the paper reference sampled every 1 ms is within 1e-9 rad
    of it (tests/test_reference.py), so each output ratio moves by at most
    1e-9 rad / rho_inf (0.01 rad) = 1e-7: compared to 1e-6. Kernel in two shards (threads)
    against the numpy engine, and against the profile itself."""
    from vsj_ppc_ros.law import PPCParams
    from vsj_ppc_ros.reference import sampled
    from vsj_studies import batch
    ppc = PPCParams.from_yaml(EXACT)
    traj = sampled(paper_reference, 1.0, DT)
    plants, _ = batch.perturbed_plants(4, 0.2, 0)
    x0 = batch.scenario_states(traj)
    assert x0.shape == (1, 6) and x0[0, 4] == paper_reference(0.0)[1]
    kw = dict(rate_hz=1000.0, duration=1.0, x0=x0[0], voltage_limit=24.0)
    runs = [batch.simulate(ppc, plants, traj, engine='kernel', workers=2, **kw),
            batch.simulate(ppc, plants, traj, engine='numpy', **kw),
            batch.simulate(ppc, plants, paper_reference, engine='kernel', **kw)]
    for res in runs:
        assert np.all(res.ok)
        for loop in ('q', 'theta_k'):
            np.testing.assert_allclose(res.max_ratio[loop], runs[0].max_ratio[loop], atol=1e-6)


# --- vsj-verify -------------------------------------------------------------------------------
def test_paper_reference_passes_and_the_library_call_agrees_with_the_cli(tmp_path, capsys):
    csv_path = tmp_path / 'paper.csv'
    _write(csv_path, paper_reference, 2.5)
    out = tmp_path / 'report.json'
    args = ['--config', EXACT, '--reference', str(csv_path), '--rate', '1000',
            '--plants', '20', '--noise', '1e-9', '--no-progress', '--json', str(out)]
    assert verify.main(args) == 0
    text = capsys.readouterr().out
    assert 'envelope' in text and 'inside' in text and 'result: PASS (exit 0)' in text
    doc = json.loads(out.read_text())
    assert doc['ok'] and doc['inside_envelope'] and doc['violations'] == []
    assert doc['runs'] == 20 and doc['hold_probability'] >= 0.95
    # The tuner's output margin (0.8) with room: this set's ratios are ~0.26 at +-20 %.
    assert doc['worst_held_ratio']['q'] < 0.8 and doc['worst_held_ratio']['theta_k'] < 0.8
    assert doc['max_abs_u_V']['u_m'] <= contract.VOLTAGE_LIMIT
    # x(0): the paper's structure at the reference's first point.
    q0, tk0 = paper_reference(0.0)
    # At rest holding the first point: (6) gives sigma(theta_k) (theta - q) = m g l_c sin q.
    p = model.TABLE_I
    sigma = model.stiffness(tk0, p.K_E, p.Delta, p.n)
    np.testing.assert_allclose(doc['x0'], [q0, 0.0, q0 + p.g_l * math.sin(q0) / sigma, 0.0,
                                           tk0, 0.0], atol=1e-12)
    traj, source = verify.load_reference(csv_path)
    report = verify.verify(EXACT, traj, rate_hz=1000.0, plants=20, noise_rad=1e-9,
                           source=source)
    assert report.ok and report.exit_code == 0 and report.text() == text.rstrip('\n')
    mine = report.as_dict()
    for key in ('held', 'runs', 'hold_probability', 'worst_held_ratio', 'max_abs_u_V',
                'first_violations', 'x0', 'envelope'):
        assert mine[key] == doc[key], key
    assert mine['summary']['worst_ratio_e_q'] == doc['summary']['worst_ratio_e_q']


def test_a_reference_outside_the_envelope_names_the_bound_and_fails(tmp_path, capsys):
    # q_d = 0.85 + 0.3 (1 - cos 2t): speed 0.6 sin 2t, above dq_max = 0.5 rad/s from
    # t = asin(5/6)/2 = 0.4926 s; acceleration <= 1.2 < 1.5 rad/s^2, range 0.85-1.45 rad.
    def fast(t):
        t = np.asarray(t, dtype=float)
        return 0.85 + 0.3 * (1.0 - np.cos(2.0 * t)), np.full_like(t, 2.2)

    csv_path = tmp_path / 'fast.csv'
    _write(csv_path, fast, 1.0)
    fig = tmp_path / 'fast.png'
    args = ['--config', EXACT, '--reference', str(csv_path), '--plants', '4', '--duration',
            '0.5', '--noise', '1e-9', '--no-progress', '--figure', str(fig)]
    assert verify.main(args) == 1
    text = capsys.readouterr().out
    assert 'OUTSIDE, 1 bound(s) violated' in text and 'result: FAIL (exit 1)' in text
    lines = [ln for ln in text.splitlines() if 'reference outside the envelope' in ln]
    assert len(lines) == 1 and 'reference_envelope.dq_max = 0.5' in lines[0]
    report = verify.verify(EXACT, load_csv(csv_path), plants=4, duration_s=0.5,
                           noise_rad=1e-9)
    (v,) = report.violations
    t_cross = math.asin(0.5 / 0.6) / 2.0
    # Judged at the points and the cubics' extremes: the first point past the crossing.
    assert v.bound == 'dq_max' and t_cross <= v.t <= t_cross + DT
    assert 0.5 < v.value <= 0.5 + 1.2 * math.cos(2.0 * t_cross) * DT
    assert fig.read_bytes().startswith(b'\x89PNG')
    # A config that states a wider bound takes it (the others as the config states them).
    values = load_params_file(EXACT, 'vsj_ppc')
    values['reference_envelope.dq_max'] = 0.7
    wider = tmp_path / 'wider.yaml'
    write_params_file(wider, 'vsj_ppc', values)
    report = verify.verify(wider, load_csv(csv_path), plants=2, duration_s=0.2,
                           noise_rad=1e-9)
    assert report.inside and 'dq_max' in report.envelope_from_config
    assert report.envelope.dq_max == 0.7 and report.envelope.ddq_max == Envelope().ddq_max


def test_margins_bisect_to_the_documented_resolution():
    """The search alone, on a made-up hold probability with known edges."""
    edges = {'delay_s': 2.3e-3, 'noise_rad': 3e-6, 'spread': 0.33}
    cond = verify.Condition(duration_s=1.0)

    def hold(c):
        return float(all(getattr(c, k) <= edge for k, edge in edges.items()))

    m = verify.margin('delay', hold, cond, 0.95)
    # 0 and 1, 2 ms hold, 4 ms breaks: [2, 4] ms bisected 4 times.
    assert m['holds_up_to'] <= 2.3e-3 < m['breaks_at']
    assert m['resolution'] == pytest.approx(2e-3 / 16) == m['breaks_at'] - m['holds_up_to']
    m = verify.margin('noise', hold, cond, 0.95)
    assert m['holds_up_to'] <= 3e-6 < m['breaks_at']
    assert m['resolution'] == pytest.approx(10 ** (1 / 16))
    m = verify.margin('spread', hold, cond, 0.95)
    assert m['holds_up_to'] <= 0.33 < m['breaks_at']
    assert m['resolution'] == pytest.approx(0.2 / 16)
    assert verify.margin('spread', lambda c: 0.0, cond, 0.95)['holds_up_to'] is None
    capped = verify.margin('delay', lambda c: 1.0, cond, 0.95)
    assert capped['breaks_at'] is None and capped['holds_up_to'] == pytest.approx(16e-3)


def test_margin_run_writes_its_figure_and_json(tmp_path, capsys):
    csv_path = tmp_path / 'paper.csv'
    _write(csv_path, paper_reference, 1.0)
    fig, out = tmp_path / 'm.png', tmp_path / 'm.json'
    rc = verify.main(['--config', EXACT, '--reference', str(csv_path), '--plants', '3',
                      '--sensor', 'enc14', '--margin', '--no-progress', '--figure', str(fig),
                      '--json', str(out)])
    assert rc in (0, 1)
    doc = json.loads(out.read_text())
    assert doc['condition']['sensor'] == 'enc14' and doc['condition']['noise_rad'] == 0.0
    assert set(doc['margins']) == {'delay', 'noise', 'spread'}
    for m in doc['margins'].values():
        assert m['tried'] and (m['holds_up_to'] is None or m['breaks_at'] is None
                               or m['holds_up_to'] < m['breaks_at'])
    assert 'margins (each alone' in capsys.readouterr().out
    assert fig.read_bytes().startswith(b'\x89PNG')


def test_usage_and_file_errors_exit_2(tmp_path, capsys):
    base = ['--config', EXACT, '--no-progress', '--reference']
    assert verify.main(base + [str(tmp_path / 'missing.csv')]) == 2
    assert 'missing.csv' in capsys.readouterr().err
    (tmp_path / 'bad.csv').write_text('t,q_d,theta_kd\n0,1,x\n')
    assert verify.main(base + [str(tmp_path / 'bad.csv')]) == 2
    assert 'bad.csv:2: column 3 (theta_kd)' in capsys.readouterr().err
    assert verify.main(base + [str(tmp_path / 'nobag')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    (tmp_path / 'ok.csv').write_text('t,q_d,theta_kd\n0,1,2.2\n')
    assert verify.main(base + [str(tmp_path / 'ok.csv'), '--spread', '1.5']) == 2
    assert 'spread' in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        verify.main(['--reference', str(tmp_path / 'ok.csv')])          # no --config
    assert err.value.code == 2

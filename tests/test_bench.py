"""vsj-bench --quick runs on the real nodes and reports every figure of the performance issue
(the numbers themselves are benchmarks, measured in the README, not asserted here)."""
import json
import math
import subprocess

import numpy as np
import pytest

from cliutil import assert_written
from vsj_bringup.procs import bin_path


def test_bench_quick_reports_every_section(tmp_path):
    out = tmp_path / 'bench.json'
    proc = subprocess.run([bin_path('vsj-bench'), '--quick', '--executor', 'events',
                           '--realtime-seconds', '3', '--out', str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(out.read_text())
    assert {'cpus', 'python', 'rclpy', 'rmw'} <= set(res['machine'])
    (pp,) = res['pingpong']
    assert pp['round_trips_per_s'] > 0 and pp['latency_p99_us'] > 0
    assert sorted(r['processes'] for r in res['sim_only']) == [1, 2]
    lock = {r['processes']: r for r in res['lockstep']}
    assert sorted(lock) == [1, 2]
    for r in lock.values():
        assert r['steps_per_s'] > 0 and r['ratio_to_pingpong'] > 0
        assert r['real_time_factor_at_1khz'] == r['steps_per_s'] / 1000.0
    assert [r['layout'] for r in res['realtime']] == ['two-process', 'composed']
    for rt in res['realtime']:
        assert rt['activated'] and rt['ppc_config'] == 'ppc_1khz.yaml'
        for key in ('achieved_rate_hz', 'commands_in_time_fraction', 'funnel_violations',
                    'states_before_first_command', 'on_time_fraction', 'violations_per_minute',
                    'time_to_first_violation_s', 'outputs_held', 'long_reference'):
            assert key in rt, key
        for part in ('jitter', 'latency', 'period'):
            assert {'p50_us', 'p99_us', 'max_us'} <= set(rt[part])
        assert {'p50', 'p99', 'max'} <= set(rt['latency_us']) <= set(rt['arrival_delay_us']) | {
            'p50', 'p99', 'max'}
        # Reported, not judged: how many commands arrive, and in time, is the host's real-time
        # floor (a CI clone on this VM got 28 in 3 s in a bad hour), a benchmark figure.
        assert sum(rt['arrival_delay_hist']['counts']) > 0
        assert 0.0 <= rt['commands_in_time_fraction'] <= 1.0
        assert rt['ppc']['references'] == '2'                           # the long one, half way
        # The host's floor in the same window: the probe ran through it, every tick of the
        # window recorded (their count is the window's length x rate, to the tick at either
        # end), and the loop's periods counted the same way beside it.
        probe, loop = rt['host_probe'], rt['loop_late']
        assert probe['window_s'] >= 3.0 and probe['rate_hz'] == rt['rate_hz']
        assert abs(probe['periods'] - probe['window_s'] * probe['rate_hz']) <= 1
        assert {'p50', 'p99', 'p99.9', 'max'} == set(probe['lateness_ms'])
        for fig in (probe, loop):
            assert 0.0 <= fig['very_late_fraction'] <= fig['late_fraction'] <= 1.0
            assert fig['stalls'] >= 0 and fig['longest_stall_ms'] >= 0.0
        assert set(rt['ratio_to_probe']) == {'late_fraction', 'answer_delay_p99', 'stalls',
                                             'longest_stall'}
        assert all(v is None or v >= 0.0 for v in rt['ratio_to_probe'].values())
        assert rt['late_target_met'] in (True, False)
        # The window's seconds by CPU steal: one /proc/stat interval per second of the
        # window and a shorter last one, each in one class.
        by_steal = rt['late_by_steal']
        assert [c['steal'] for c in by_steal] == ['< 1 %', '1-5 %', '>= 5 %']
        assert abs(sum(c['seconds'] for c in by_steal) - math.ceil(probe['window_s'])) <= 1
        assert all(c[k] is None or 0.0 <= c[k] <= 1.0 for c in by_steal
                   for k in ('loop_late_fraction', 'probe_late_fraction'))
        assert 0.0 <= rt['outputs_within_spec_fraction'] <= 1.0
        assert rt['output_excursions'] >= 0 and rt['longest_output_excursion_s'] >= 0.0
    assert 'beside the host probe (loop | probe | ratio)' in proc.stderr
    assert 'ping-pong' in proc.stderr and 'real time' in proc.stderr
    # Beside the JSON its figure (the distributions the JSON holds), named at the end.
    assert_written(proc.stderr, [tmp_path / 'bench.png'], [out])
    assert 'vsj-bench lockstep events 2 proc' in proc.stderr      # the progress line


def test_within_spec_counts_steps_and_excursions_through_a_re_arm():
    """Hand-made signals: 1 kHz, q's funnel rho = 0.09 exp(-4 t) + 0.01 [rad] from t = 0;
    e_q 0.005 rad (inside) but 0.02 rad at steps 300-309 of the first run (rho(0.3) = 0.037:
    inside) and at steps 1000-1049 (rho ~ 0.0117: outside); a re-arm at step 1200 restarts
    tau, the run time goes on (rho ~ 0.0107 there): e_q 0.02 at its steps 0-19 is outside."""
    from vsj_bringup.rt_run import within_spec
    from vsj_msgs_py.contract import PPC_SIGNAL_LABELS

    labels = list(PPC_SIGNAL_LABELS)
    n = 2000
    sig = np.zeros((n, len(labels)))
    tau = np.arange(n) * 1e-3
    tau[1200:] = np.arange(n - 1200) * 1e-3              # the re-arm: tau restarts
    sig[:, labels.index('t')] = tau
    e_q = np.full(n, 0.005)
    e_q[300:310] = e_q[1000:1050] = e_q[1200:1220] = 0.02
    sig[:, labels.index('e_q')] = e_q
    spec = {'q': (0.1, 0.01, 4.0), 'theta_k': (0.1, 0.01, 4.0)}
    out = within_spec(sig, labels, 1e-3, spec)
    assert out['output_excursions'] == 2
    assert out['longest_output_excursion_s'] == pytest.approx(0.050)
    assert out['outputs_outside_spec_s'] == pytest.approx(0.070)
    assert out['outputs_within_spec_fraction'] == pytest.approx(1 - 70 / n)


def test_time_outside_spec_is_split_by_the_command_hold_before_it():
    """Hand-made, 1 kHz, every state answered 0.5 ms after k T except steps 100-119 (never
    answered: one command held 99.5 -> 120.5 ms, 21 ms) and 500-504 (held 6 ms). Outside
    the spec: steps 110-114 (during the long hold), 130-139 (9.5 ms after it), 900-909 (only
    the 6-ms hold in the 0.5 s before) and 2000-2029 (no hold). Beyond 10 ms: 15 of 55."""
    from vsj_bringup.rt_run import command_holds, outside_after_long_holds

    n = 3000
    seq = np.full(n, 0.0005)
    seq[100:120] = seq[500:505] = np.inf
    start, length = command_holds(seq, 1e-3)
    assert len(length) == n - 25 - 1
    assert sorted(length)[-2:] == pytest.approx([0.006, 0.021])
    assert start[np.argmax(length)] == pytest.approx(0.0995)
    assert np.median(length) == pytest.approx(1e-3)
    outside = np.zeros(n, dtype=bool)
    outside[110:115] = outside[130:140] = outside[900:910] = outside[2000:2030] = True
    assert outside_after_long_holds(outside, seq, 1e-3, 0.010) == pytest.approx(15 / 55)
    assert outside_after_long_holds(outside, seq, 1e-3, 0.005) == pytest.approx(25 / 55)
    assert math.isnan(outside_after_long_holds(np.zeros(n, dtype=bool), seq, 1e-3, 0.010))


@pytest.mark.parametrize('observer', ['subscriber', 'record'])
def test_an_observer_beside_the_real_time_loop_takes_its_states(observer):
    """rt_run's observer runs in its own process through the run and is stopped cleanly
    with the nodes: the plain subscriber counts the states it took, the recorder's bag holds
    the joint states. The simulator publishes at 1 kHz from its start (held until the first
    command), so at least the 3 s after activation arrive, less the VM's stalls (half)."""
    from vsj_bringup import rt_run

    res = rt_run.run(3.0, layout='two-process', observer=observer, host_probe=False)
    res.pop('arrays')
    assert res['activated'], res['stderr_tail']
    obs = res['observer']
    assert obs['kind'] == observer and obs['returncode'] == 0, res['stderr_tail']
    taken = (obs['states'] if observer == 'subscriber'
             else obs['bag_messages']['/vsj/joint_states'])
    assert taken >= 1500, obs


def test_bench_refuses_an_unknown_observer():
    proc = subprocess.run([bin_path('vsj-bench'), '--realtime-only', '--observers', 'none,rviz'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert '--observers none,rviz: each one of none, subscriber, record, live' in proc.stderr


def test_answer_delays_recover_steps_and_delays_across_a_re_arm():
    """Hand-made streams at 1 kHz from an activation at t0 = 100 s. The first run, steps
    0-9: each step's command arrives 0.3 ms after its own state, with distinct voltages,
    except step 4 (its row lost: not answered) and steps 6-8, held at the rails (one
    voltage pair three times). Then the controller re-arms after skipping states 10-14:
    0 V rows that belong to no step, and a second run whose tau restarts at grid step 15:
    its first command arrives 0.2 ms after state 16 (1.2 ms after its own), the rest
    0.25 ms after their own. Two more re-arms: a one-step run at grid step 21 answered
    0.3 ms after state 23 (2.3 ms late, so alone it could be placed as late as step 23),
    then steps 22-29 answered 0.25 ms after their own state, which places both. A last row
    2 s later repeats a rail pair: past the window."""
    from vsj_bringup.rt_run import answer_delays, summary, within_spec
    from vsj_msgs_py.contract import PPC_SIGNAL_LABELS

    labels = list(PPC_SIGNAL_LABELS)
    dt, t0 = 1e-3, 100.0
    grid = list(range(10)) + list(range(15, 20)) + [21] + list(range(22, 30))
    tau = ([k * dt for k in range(10)] + [k * dt for k in range(5)] + [0.0]
           + [k * dt for k in range(8)])
    volts = ([(0.1 * (k + 1), 1.0) for k in range(10)] + [(-0.1 * k - 1, 2.0) for k in range(5)]
             + [(3.0, 3.0)] + [(0.2 * k + 5, 4.0) for k in range(8)])
    volts[6] = volts[7] = volts[8] = (24.0, 0.0)
    sig = np.zeros((len(grid), len(labels)))
    sig[:, labels.index('t')] = tau
    sig[:, labels.index('u_m')], sig[:, labels.index('u_k')] = np.array(volts).T
    rows = []                                   # (latest state stamp, delay, latency, u_m, u_k)
    for i, k in enumerate(grid):
        if k == 4:
            continue
        if k == 15:
            rows += [(t0 + 11 * dt, 1e-4, 0.0, 0.0, 0.0), (t0 + 13 * dt, 1e-4, 0.0, 0.0, 0.0)]
            rows.append((t0 + 16 * dt, 0.2e-3, 0.0, *volts[i]))
            continue
        if k == 21:
            rows.append((t0 + 23 * dt, 0.3e-3, 0.0, *volts[i]))
            continue
        rows.append((t0 + k * dt, 0.3e-3 if k < 10 else 0.25e-3, 0.0, *volts[i]))
    rows.append((t0 + 2.0, 1e-4, 0.0, 24.0, 0.0))
    k, d = answer_delays(sig, labels, np.array(rows), t0, dt)
    assert k.tolist() == grid
    want = [0.3e-3] * 10 + [1.2e-3] + [0.25e-3] * 4 + [2.3e-3] + [0.25e-3] * 8
    want[4] = np.inf
    np.testing.assert_allclose(d, want, rtol=0, atol=1e-9)
    # The funnels are judged at those steps' times: rho_q = 0.09 exp(-400 t) + 0.01 [rad]
    # is 0.0117 at 10 ms (run_time: the second run right after the first) and 0.0102 at
    # 15 ms (its grid step), so e_q = 0.011 at its first step is outside only on the grid.
    e_q = np.full(len(grid), 0.001)
    e_q[10] = 0.011
    sig[:, labels.index('e_q')] = e_q
    spec = {'q': (0.1, 0.01, 400.0), 'theta_k': (0.1, 0.01, 400.0)}
    assert within_spec(sig, labels, dt, spec)['outputs_within_spec_fraction'] == 1.0
    assert within_spec(sig, labels, dt, spec, k=k)['output_excursions'] == 1
    # The first violation is timed on the same grid: 15 ms, where run_time would say 10 ms.
    sig[10, labels.index('violated_v_theta')] = 1.0
    first = summary(sig, labels, np.array(rows), t0, dt, spec=spec)['first_violation_s']
    assert first['v_theta'] == pytest.approx(15 * dt) and first['q'] is None

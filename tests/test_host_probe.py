"""The host probe (`vsj_bringup.host_probe`): its figures on made-up lateness with
hand-derived counts, fractions and percentiles, the window of a run, /proc/stat shares, the
loop's side of the comparison (`rt_run.period_delays`, `rt_run.beside_probe`), and one real
second of the probe (its figures are the host's: only their shape is asserted)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from vsj_bringup import host_probe, rt_run
from vsj_bringup.procs import bin_path

MS = 1e-3      # [s]


@pytest.mark.parametrize('late, lengths', [
    ([False, True, True, False, True, False, False, True, True, True], [2, 1, 3]),
    ([True, False, True], [1, 1]),                 # runs touching both ends
    ([True] * 4, [4]),
    ([False] * 3, []),
    ([], []),
])
def test_stall_lengths_are_the_runs_of_late_ticks(late, lengths):
    assert host_probe.stall_lengths(late).tolist() == lengths


def test_late_figures_count_strictly_later_than_the_thresholds_and_inf_as_late():
    # [ms]: late (> 1 ms) are 1.5, 3.0, 1.01 and inf (exactly 1.0 is not); > 2.5 ms: 3.0
    # and inf; stalls: indices 1-2 and 5-6.
    lateness = np.array([0.1, 1.5, 3.0, 0.2, 1.0, 1.01, np.inf, 0.5]) * MS
    fig = host_probe.late_figures(lateness, 1 * MS)
    assert fig == {'periods': 8, 'late_fraction': 4 / 8, 'very_late_fraction': 2 / 8,
                   'stalls': 2, 'longest_stall_ms': pytest.approx(2.0, rel=1e-12)}
    # The longest stall is its periods x T: at 500 Hz the same two ticks are 4 ms.
    assert host_probe.late_figures(lateness, 2 * MS)['longest_stall_ms'] == pytest.approx(4.0)


def test_late_figures_of_nothing_late_and_of_no_periods():
    fig = host_probe.late_figures(np.full(10, 0.3 * MS), 1 * MS)
    assert (fig['late_fraction'], fig['stalls'], fig['longest_stall_ms']) == (0.0, 0, 0.0)
    empty = host_probe.late_figures([], 1 * MS)
    assert empty['periods'] == 0 and empty['stalls'] == 0
    assert math.isnan(empty['late_fraction']) and math.isnan(empty['very_late_fraction'])


def test_percentiles_of_the_finite_lateness():
    # 0, 1, ..., 1000 us: the q-th percentile (linear interpolation) is 10 q us exactly;
    # the inf (a period never answered) is left out of the percentiles.
    lateness = np.append(np.arange(1001) * 1e-6, np.inf)
    p = host_probe.lateness_percentiles_ms(lateness)
    assert p == pytest.approx({'p50': 0.5, 'p99': 0.99, 'p99.9': 0.999, 'max': 1.0},
                              rel=1e-12)
    assert all(math.isnan(v) for v in host_probe.lateness_percentiles_ms([np.inf]).values())
    fig = host_probe.summary(lateness, 1 * MS)
    assert fig['lateness_ms'] == p and fig['periods'] == 1002 and fig['stalls'] == 1


def test_ratio_is_none_without_a_probe_figure_to_compare_with():
    assert host_probe.ratio(3.0, 2.0) == 1.5
    assert host_probe.ratio(0.0, 2.0) == 0.0
    for a, b in ((1.0, 0.0), (0.0, 0), (None, 1.0), (1.0, None), (float('nan'), 1.0)):
        assert host_probe.ratio(a, b) is None


def test_the_window_keeps_the_ticks_between_begin_and_end():
    t0_ns, period_ns = 1_000_000_000, 1_000_000          # ticks at 1 s + k ms
    assert host_probe.window_ticks(t0_ns, period_ns, 100) == (0, 100)
    # 1.0105 s .. 1.0500 s: the first tick at or after begin is k = 11, the last k = 50.
    assert host_probe.window_ticks(t0_ns, period_ns, 100, 1.0105, 1.0500) == (11, 51)
    assert host_probe.window_ticks(t0_ns, period_ns, 100, 0.5, 1.0) == (0, 1)
    assert host_probe.window_ticks(t0_ns, period_ns, 100, 2.0, None) == (100, 100)
    assert host_probe.window_ticks(t0_ns, period_ns, 100, None, 0.5) == (0, 0)


def test_cpu_shares_from_two_proc_stat_snapshots():
    before = host_probe.cpu_times('cpu  100 0 50 800 10 0 0 40 0 0\ncpu0 1 2 3 4 5 6 7 8 0 0\n')
    after = host_probe.cpu_times('cpu  200 0 100 1500 20 0 0 80 0 0\n')
    assert before == (100, 0, 50, 800, 10, 0, 0, 40)
    # Deltas: user 100, system 50, idle 700, iowait 10, steal 40 of 900 ticks.
    assert host_probe.cpu_shares(before, after) == pytest.approx({'steal_fraction': 40 / 900},
                                                                 rel=1e-12)
    assert host_probe.cpu_times('cpu0 1 2 3 4\n') is None
    assert host_probe.cpu_shares(None, after) is None
    assert host_probe.cpu_shares(after, after) is None          # no time passed


def test_the_loops_periods_are_counted_as_the_probes_ticks():
    # Steps 0, 1, 3 answered 0.5, 1.2, 0.4 ms after their sample; state 2 skipped: late.
    k, d = np.array([0, 1, 3]), np.array([0.5, 1.2, 0.4]) * MS
    seq = rt_run.period_delays(k, d)
    assert seq.tolist() == [0.5 * MS, 1.2 * MS, np.inf, 0.4 * MS]
    assert rt_run.period_delays(np.zeros(0, int), np.zeros(0)).tolist() == []
    loop = host_probe.late_figures(seq, 1 * MS)          # 2 of 4 late, one 2-ms stall
    probe = {**host_probe.summary(np.array([0.1, 1.5, 0.1, 0.1, 0.1]) * MS, 1 * MS)}
    res = {'loop_late': loop, 'answer_delay_us': {'p99': 1188.0}}
    out = rt_run.beside_probe(res, probe)
    # Probe: 1 of 5 late, one 1-ms stall; lateness p99 = 0.1 + 0.96 (1.5 - 0.1) ms.
    assert out['host_probe'] is probe
    assert out['ratio_to_probe'] == pytest.approx(
        {'late_fraction': (2 / 4) / (1 / 5), 'answer_delay_p99': 1.188 / 1.444,
         'stalls': 1.0, 'longest_stall': 2.0}, rel=1e-9)
    assert out['late_target_met'] is False                      # 2.5 x the probe's > 1.5 x
    calm = rt_run.beside_probe({'loop_late': host_probe.late_figures(np.full(4, 0.5 * MS),
                                                                     1 * MS)}, probe)
    assert calm['late_target_met'] is True and calm['ratio_to_probe']['late_fraction'] == 0.0
    assert calm['ratio_to_probe']['answer_delay_p99'] is None        # no answer delays
    assert rt_run.beside_probe({}, probe)['late_target_met'] is None


def test_late_by_steal_groups_the_seconds_by_what_the_hypervisor_took():
    # Steal 0, 0.5, 2 and 30 %: two seconds under 1 %, one in 1-5 %, one at or above 5 %.
    # The loop's fraction of a class is weighted by its periods (1000 and 500 in the first).
    classes = host_probe.late_by_steal([0.0, 0.005, 0.02, 0.30], [0.02, 0.08, 0.1, 0.6],
                                       [0.0, 0.01, np.nan, 0.2], [1000, 500, 1000, 1000])
    assert [c['steal'] for c in classes] == ['< 1 %', '1-5 %', '>= 5 %']
    assert [c['seconds'] for c in classes] == [2, 1, 1]
    assert classes[0]['loop_late_fraction'] == pytest.approx((20 + 40) / 1500, rel=1e-12)
    assert classes[0]['probe_late_fraction'] == pytest.approx(5 / 1500, rel=1e-12)
    assert classes[1]['probe_late_fraction'] is None             # no probe tick in it
    assert classes[2] == {'steal': '>= 5 %', 'seconds': 1, 'loop_late_fraction': 0.6,
                          'probe_late_fraction': 0.2}
    empty = host_probe.late_by_steal([0.0], [0.1], [0.1], [1000], edges=(0.5,))
    assert empty[1] == {'steal': '>= 50 %', 'seconds': 0, 'loop_late_fraction': None,
                        'probe_late_fraction': None}


def test_the_window_intervals_and_the_loop_beside_them():
    """A probe's record and /proc/stat samples made by hand (no child process): samples at
    10, 11, 12 and 12.5 s (time.monotonic; the system clock 1000 s ahead), 0, 10 and 4 %
    stolen; probe ticks at 10.0005 s + k ms, late 2 ms at k 0-9, 1000-1099, 2000-2049.
    The loop's periods k at 1010.0002 s + k ms on the system clock: 0.5 ms answers, except
    1000-1299 (2 ms) and 2100 (skipped)."""
    hp = host_probe.HostProbe()
    cpu = [(0, 0, 0, 0, 0, 0, 0, 0), (500, 0, 0, 500, 0, 0, 0, 0),
           (900, 0, 0, 1000, 0, 0, 0, 100), (1180, 0, 0, 1200, 0, 0, 0, 120)]
    hp._samples = [(m, m + 1000.0, c) for m, c in zip((10.0, 11.0, 12.0, 12.5), cpu)]
    late = np.zeros(2600, np.int64)
    late[np.r_[0:10, 1000:1100, 2000:2050]] = 2_000_000
    hp.record = {'t0_ns': 10_000_500_000, 'period_ns': 1_000_000, 'lateness_ns': late}
    iv = hp.intervals()
    np.testing.assert_allclose(iv['steal_fraction'], [0.0, 0.1, 0.04], rtol=1e-12)
    np.testing.assert_allclose(iv['probe_late_fraction'], [0.01, 0.1, 0.1], rtol=1e-12)
    assert iv['wall_s'].tolist() == [1010.0, 1011.0, 1012.0, 1012.5]
    k = np.delete(np.arange(2500), 2100)
    d = np.where((k >= 1000) & (k < 1300), 2.0, 0.5) * MS
    classes = rt_run.loop_by_steal((k, d), 1010.0002, 1 * MS, iv)
    assert [c['seconds'] for c in classes] == [1, 1, 1]
    assert [c['loop_late_fraction'] for c in classes] == pytest.approx([0.0, 1 / 500, 0.3],
                                                                       rel=1e-12)
    assert [c['probe_late_fraction'] for c in classes] == pytest.approx([0.01, 0.1, 0.1],
                                                                        rel=1e-12)
    hp._samples = hp._samples[:1]
    assert hp.intervals() is None                   # one sample: no interval


def test_the_loop_per_interval_counts_only_the_periods_inside_the_samples():
    """Periods at 9.9985 s + k ms (k 0..7) against intervals [10, 10.003), [10.003, 10.004),
    [10.004, 10.0042): k 0-1 before the first sample, 2-4 in the first (one late 2 ms, one
    never answered), 5 in the second, none in the third, 6-7 after the last."""
    seq = np.array([5.0, 5.0, 0.5, 2.0, np.inf, 0.9, 5.0, 5.0]) * MS
    n, late = rt_run.loop_late_per_interval(seq, 9.9985, 1 * MS, [10.0, 10.003, 10.004,
                                                                   10.0042])
    assert n.tolist() == [3, 1, 0]
    assert late[:2].tolist() == pytest.approx([2 / 3, 0.0], rel=1e-12)
    assert np.isnan(late[2])


def test_the_probe_module_loads_no_ros():
    code = ('import sys, vsj_bringup.host_probe; '
            'sys.exit(sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "vsj_sim_ros", "vsj_ppc_ros") or m.endswith("_msgs")) or 0)')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


def _assert_shape(s, ticks, rate_hz=1000.0):
    assert s['periods'] == ticks and s['seconds'] == pytest.approx(ticks / rate_hz)
    assert s['rate_hz'] == rate_hz
    for key in ('late_fraction', 'very_late_fraction'):
        assert 0.0 <= s[key] <= 1.0, key
    assert s['very_late_fraction'] <= s['late_fraction']
    p = s['lateness_ms']
    assert all(math.isfinite(v) for v in p.values())
    # A sleep on CLOCK_MONOTONIC never returns before its deadline: no tick is early.
    assert 0.0 <= p['p50'] <= p['p99'] <= p['p99.9'] <= p['max']
    assert 0 <= s['stalls'] <= ticks and 0.0 <= s['longest_stall_ms'] <= ticks / rate_hz * 1e3
    if s['cpu'] is not None:
        assert 0.0 <= s['cpu']['steal_fraction'] <= 1.0


def test_one_real_second_of_the_probe():
    # Every tick is recorded (a late one is not skipped): exactly rate x seconds of them.
    s = host_probe.probe(1.0)
    _assert_shape(s, 1000)
    assert s['rt_priority'] == 0 and s['rt_priority_applied'] is False
    assert len(s['loadavg_1min']) == 2


def test_a_real_window_is_sampled_every_second():
    hp = host_probe.HostProbe(seconds=2.5).start()
    hp.begin()
    try:
        hp.wait(timeout_s=60.0)
    finally:
        hp.end()
        hp.stop()
    iv = hp.intervals()
    # 2.5 s of ticks after begin: a sample every second and the end's, 3 intervals (one
    # more or less if the sampler's thread wakes late or the child exits late).
    window = iv['monotonic_s'][-1] - iv['monotonic_s'][0]
    assert window >= 2.4
    assert len(iv['steal_fraction']) == len(iv['probe_late_fraction'])
    assert abs(len(iv['steal_fraction']) - math.ceil(window)) <= 1
    assert np.all(np.diff(iv['monotonic_s']) > 0) and np.all(np.diff(iv['wall_s']) > 0)
    assert np.all((iv['steal_fraction'] >= 0.0) & (iv['steal_fraction'] <= 1.0))
    assert np.all((iv['probe_late_fraction'] >= 0.0) & (iv['probe_late_fraction'] <= 1.0))


def test_the_console_script(tmp_path):
    out = tmp_path / 'probe.json'
    proc = subprocess.run([bin_path('vsj-host-probe'), '--seconds', '0.25', '--rate-hz', '400',
                           '--out', str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    _assert_shape(json.loads(out.read_text()), 100, 400.0)
    assert proc.stderr.startswith('host probe 400 Hz')
    assert '(normal scheduler): 100 ticks' in proc.stderr


def test_a_probe_that_cannot_start_says_why():
    with pytest.raises(RuntimeError, match=r'(?s)did not start \(exit code 1\).*ZeroDivisionError'):
        host_probe.HostProbe(rate_hz=0.0).start()

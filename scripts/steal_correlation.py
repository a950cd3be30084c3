"""How closely a real-time run's lateness follows the CPU steal (docs/performance.md, "A fourth
hour").

    .venv/bin/python scripts/steal_correlation.py RUN.npz [RUN.npz ...] [--windows 1,10]

RUN.npz: the arrays `vsj-bench --save-dir` writes for a real-time run with the host probe
(`answer_delay`, `t0_s`, `rate_hz` and the probe's per-second `cpu_*` series). Per run and
window length (seconds, whole /proc/stat intervals in which the loop ran at least half its
periods), the Pearson correlation of the loop's late share with the steal, of the probe's
with the steal and of the two with each other, and the range of the windows' steal. Late: as
`rt_run.late_figures` counts it (> 1 ms after k T, or never answered).
"""
import argparse

import numpy as np

from vsj_bringup.rt_run import loop_late_per_interval


def windows(npz, seconds):
    """(loop late, probe late, steal) per window of `seconds` intervals of one run's arrays."""
    a = np.load(npz)
    n, late = loop_late_per_interval(a['answer_delay'], float(a['t0_s']),
                                     1.0 / float(a['rate_hz']), a['cpu_wall_s'])
    steal, probe = a['cpu_steal_fraction'], a['cpu_probe_late_fraction']
    full = (n >= 0.5 * float(a['rate_hz'])) & np.isfinite(probe)
    k = (int(full.sum()) // seconds) * seconds
    n, late, steal, probe = (v[full][:k].reshape(-1, seconds) for v in (n, late, steal, probe))
    return ((late * n).sum(1) / n.sum(1), probe.mean(1), steal.mean(1))


def corr(x, y):
    """Pearson's r; NaN when either is constant."""
    return float(np.corrcoef(x, y)[0, 1]) if np.std(x) > 0 and np.std(y) > 0 else float('nan')


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('runs', nargs='+', help='.npz of real-time runs (vsj-bench --save-dir)')
    ap.add_argument('--windows', default='1,10', help='window lengths [s], comma-separated')
    a = ap.parse_args(args)
    for path in a.runs:
        for w in (int(v) for v in a.windows.split(',')):
            loop, probe, steal = windows(path, w)
            print(f'{path}: {len(loop)} windows of {w} s, steal {100 * steal.min():.1f}-'
                  f'{100 * steal.max():.1f} %; r(loop late, steal) {corr(loop, steal):.2f}, '
                  f'r(probe late, steal) {corr(probe, steal):.2f}, r(loop, probe) '
                  f'{corr(loop, probe):.2f}')


if __name__ == '__main__':
    main()

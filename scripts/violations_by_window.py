"""What a saved real-time run's controller did, window by window: violations per loop, the
range of the measured outputs and of e_q, the largest link- and stiffness-motor demands
(docs/performance.md, "The trap of a re-armed output funnel").

    .venv/bin/python scripts/violations_by_window.py RUN.npz [--edges 0,100,200,300,400,500,601]

RUN.npz: a run saved by `vsj-bench --save-dir` (its /vsj/ppc/signals rows and the
simulator's command timing). The controller's steps are placed on the grid since the first
activation by `rt_run.answer_delays` (through re-arms); `--edges` [s] on that grid.
"""
import argparse

import numpy as np

from vsj_bringup import rt_run
from vsj_msgs_py.contract import PPC_LOOPS


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('run')
    ap.add_argument('--edges', default='0,100,200,300,400,500,601')
    a = ap.parse_args(args)
    z = np.load(a.run)
    labels = [str(v) for v in z['labels']]
    sig = z['signals']
    dt = 1.0 / float(z['rate_hz'])
    k, _ = rt_run.answer_delays(sig, labels, z['timing'], float(z['t0_s']), dt)
    t = k * dt

    def col(name):
        return sig[:, labels.index(name)]

    q = col('e_q') + col('q_d')
    theta_k = col('e_theta_k') + col('theta_k_d')
    edges = [float(v) for v in a.edges.split(',')]
    print(f'# {a.run}: {len(sig)} controller steps, {np.sum(np.diff(col("t")) <= 0)} re-arms')
    print('window [s] | steps | violations ' + ' '.join(f'{lp:>7s}' for lp in PPC_LOOPS)
          + ' | e_q [rad] | theta_k [rad] | max |u_m|, |u_k| demand [V]')
    for lo, hi in zip(edges[:-1], edges[1:]):
        w = (t >= lo) & (t < hi)
        if not w.any():
            continue
        counts = ' '.join(f'{int(np.sum(col(f"violated_{lp}")[w] > 0.5)):7d}'
                          for lp in PPC_LOOPS)
        print(f'{lo:5.0f}-{hi:<5.0f} | {int(w.sum()):6d} | {" " * 11}{counts} | '
              f'{col("e_q")[w].min():+.3f}..{col("e_q")[w].max():+.3f} | '
              f'{theta_k[w].min():.3f}..{theta_k[w].max():.3f} | '
              f'{np.abs(col("u_m_demand")[w]).max():.0f}, '
              f'{np.abs(col("u_k_demand")[w]).max():.0f}  (q {q[w].min():.3f}..'
              f'{q[w].max():.3f})')


if __name__ == '__main__':
    main()

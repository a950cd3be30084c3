"""Replay a recorded real-time run offline: does the law + model reproduce it, and is the
pattern of late commands what breaks the funnels?

    .venv/bin/python scripts/replay_realtime_bag.py BAG CONFIG [--periods 560]

BAG: a vsj-record bag of a real-time run (simulator with hold_until_command, controller with
CONFIG). From the bag: which controller answer each simulated period applied (the state's
effort field is k * u applied over the period that ended there; the answer to state k is in
/vsj/ppc/signals), i.e. the lag of each period's command (0 = in time). Then, from the
state where the brake released: (1) the model with the recorded voltages must reproduce the
recorded states (catch-up gaps integrated); (2) law + model with the recorded lag pattern,
with every command in time, and with the lags of a window only, run to the first violation.
"""
import argparse

import numpy as np

from vsj_bringup import analyze
from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies.closed_loop import ClosedLoop

RATE_HZ = 1000.0      # [Hz] of the recorded run


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('--periods', type=int, default=560)
    a = ap.parse_args()
    d = analyze.load_bag(a.bag)
    params = PPCParams.from_yaml(a.config)
    labels = list(d['signal_labels'])
    u_m = d['signals'][:, labels.index('u_m')]
    answered = d['signal_state']
    x, stamps, effort = d['x'], d['state_t'], d['effort']
    k0 = int(answered[0])                                       # activation state
    answers = {int(k): u_m[i] for i, k in enumerate(answered) if k >= 0}
    moved = np.flatnonzero(np.any(x != x[k0], axis=1))
    start = int(moved[moved > k0][0]) - 1                       # brake released after this
    n = min(a.periods, len(x) - start - 2)
    k_theta, k_k = model.TABLE_I.k_theta, model.TABLE_I.k_k
    lags = np.full(n, -1)
    for j in range(n):
        applied = effort[start + j + 1, 1] / k_theta
        lags[j] = next((lag for lag in range(20) if (start + j - lag) in answers and
                        abs(answers[start + j - lag] - applied) < 1e-9), -1)
    gaps = np.round(np.diff(stamps[start:start + n + 1]) * RATE_HZ).astype(int)   # [periods]
    print(f'{n} periods from the release: in time {np.sum(lags == 0)}, late by 1: '
          f'{np.sum(lags == 1)}, by 2+: {np.sum(lags >= 2)}, unmatched {np.sum(lags < 0)}, '
          f'catch-up gaps {np.sum(gaps > 1)}')
    replay = ClosedLoop(PPC(params), paper_reference, RATE_HZ)     # its model side only
    xx, worst = tuple(x[start]), 0.0
    for j in range(n):
        k = start + j
        xx = replay.advance(xx, (effort[k + 1, 1] / k_theta, effort[k + 1, 2] / k_k), gaps[j])
        worst = max(worst, float(np.max(np.abs(np.array(xx) - x[k + 1]))))
    print(f'model with the recorded voltages vs recorded states: max error {worst:.3g}')

    def emulate(pattern, steps):
        loop = ClosedLoop(PPC(params), paper_reference, RATE_HZ)
        ctl = loop.law
        loop.activate(x[k0])
        out = {}
        for k in range(k0, start):                              # held states (brake)
            out[k] = loop.command(x[k], stamps[k] - stamps[k0])
        xx = tuple(x[start])
        for j in range(n):
            k = start + j
            out[k] = loop.command(xx, stamps[k] - stamps[k0])
            if sum(ctl.violations.values()):
                ev = ctl.violation_events[0]
                return f'violation: {ev.loop} at tau = {ev.tau:.3f} s'
            u = out.get(k - pattern[j], out[k]) if pattern[j] >= 0 else (0.0, 0.0)
            xx = loop.advance(xx, u, steps[j])
        return f'held for {n} periods'

    ones = np.ones(n, dtype=int)
    print('law + model, recorded lags and gaps:', emulate(lags, gaps))
    print('law + model, recorded gaps, every command in time:', emulate(np.zeros(n, int), gaps))
    for lo, hi in ((0, 200), (200, n), (400, n)):
        window = np.zeros(n, dtype=int)
        window[lo:hi] = lags[lo:hi]
        print(f'law + model, recorded lags of periods [{lo}, {hi}) only '
              f'({int(np.sum(window > 0))} late):', emulate(window, ones))


if __name__ == '__main__':
    main()

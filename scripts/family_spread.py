"""The paper's gains on the reference family under seeded measurement noise: how many of the
48 members hold, per seed, at 10 kHz and 2 kHz (docs/studies.md#the-papers-gains-on-the-reference-family).

    .venv/bin/python scripts/family_spread.py [--seeds 10] [--noise 1e-9] [--rates 10000,2000]

Family 'standard' (`batch.reference_family`), x(0) by `scenario_states`, ±24 V, 10 s,
neutral activation, the compiled engine; noise: Gaussian `--noise` [rad] on the angles and
10x that [rad/s] on the velocities, seed k for the k-th trial (one stream per run).
"""
import argparse
import sys

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.montecarlo import noise_vector


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seeds', type=int, default=10)
    ap.add_argument('--noise', type=float, default=1e-9)
    ap.add_argument('--rates', default='10000,2000')
    ap.add_argument('--config', default='config/ppc_paper.yaml')
    a = ap.parse_args(args)
    ppc = PPCParams.from_yaml(a.config)
    fam = batch.reference_family('standard')
    x0 = batch.scenario_states(fam)
    with batch.using_engine('kernel'):
        for rate in (float(r) for r in a.rates.split(',')):
            counts, broken = [], {}
            for seed in range(a.seeds):
                res = batch.simulate(ppc, batch.model.TABLE_I, fam, rate_hz=rate, duration=10.0,
                                     x0=x0, voltage_limit=24.0, noise_std=noise_vector(a.noise),
                                     noise_seed=seed, early_stop=True, workers=2)
                counts.append(int(np.sum(res.ok)))
                for i in np.flatnonzero(~res.ok):
                    broken[int(i)] = broken.get(int(i), 0) + 1
            print(f'{a.config} at {rate:g} Hz, +-24 V, noise {a.noise:g} rad, {a.seeds} seeds: '
                  f'{min(counts)}-{max(counts)} of {fam.n} hold (median {np.median(counts):g}); '
                  f'members broken in some seed: {len(broken)}, in every seed: '
                  f'{sum(1 for c in broken.values() if c == a.seeds)}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

#!/usr/bin/env python3
"""How far the shipped configs' documented figures move under last-bit perturbations.

A closed loop at the edge of its funnels is chaotic: a Monte Carlo share, a count of family
members or a break time moves with the last bits of libm and of numpy's SIMD kernels, which
differ between CPUs. This script measures that spread the way the tests bound it: every figure
once as documented (no perturbation) and again under seeded measurement noise of
`--noise` rad on the angles (10x in rad/s on the velocities) with each of `--seeds`, far
below any sensor but far above the last bit. The tests assert each claim with a tolerance
that covers the spread printed here (tests/test_studies.py); docs/studies.md keeps the
table.

    .venv/bin/python scripts/claim_spreads.py                       # every shipped config
    .venv/bin/python scripts/claim_spreads.py --configs ppc_1khz.yaml --seeds 1,2,3,4,5
    .venv/bin/python scripts/claim_spreads.py --json runs/claim_spreads.json
"""
import argparse
import json
import os
import sys

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.montecarlo import noise_vector
from vsj_studies.noise_study import sensor_fields

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = {'ppc_1khz_exact.yaml': 1000.0, 'ppc_1khz_robust.yaml': 1000.0,
           'ppc_1khz.yaml': 1000.0, 'ppc_1khz_encoder.yaml': 1000.0, 'ppc_500hz.yaml': 500.0}
PAPER_RATES = (250.0, 500.0, 1000.0)       # [Hz] the paper's gains, where they break


def _noise(std_rad):
    return noise_vector(str(std_rad))


def _with(fields, extra_std, seed):
    """BatchSpec fields plus `extra_std` rad of noise (seed) on top of the sensor's own."""
    f = dict(fields)
    if extra_std:
        base = f.get('noise_std')
        add = _noise(extra_std)
        f['noise_std'] = add if base is None else np.sqrt(np.asarray(base) ** 2 + add ** 2)
    f['noise_seed'] = seed
    return f


def figures(ppc, rate, extra_std, seed, workers, sensor_settings, noise_levels):
    """{figure: value} of one config under one perturbation (extra_std 0: as documented)."""
    out = {}
    paper = batch.simulate(ppc, batch.model.TABLE_I, 'paper', rate_hz=rate, duration=10.0,
                           voltage_limit=24.0, **_with({}, extra_std, seed))
    out['paper held'] = bool(paper.ok[0])
    out['paper ratio_q'] = float(paper.max_ratio['q'][0])
    out['paper ratio_theta_k'] = float(paper.max_ratio['theta_k'][0])
    for spread in (0.2, 0.3):
        plants, _ = batch.perturbed_plants(1000, spread, 0)
        res = batch.simulate(ppc, plants, 'paper', rate_hz=rate, duration=10.0,
                             voltage_limit=24.0, workers=workers,
                             **_with({}, extra_std, seed))
        out[f'mc{int(spread * 100)} held'] = float(np.mean(res.ok))
    fam = batch.reference_family('standard')
    res = batch.simulate(ppc, batch.model.TABLE_I, fam, rate_hz=rate, duration=10.0,
                         x0=batch.scenario_states(fam), voltage_limit=24.0, workers=workers,
                         **_with({}, extra_std, seed))
    out['family held <=0.8'] = int(np.sum(res.meets(0.8)))
    for std in noise_levels:
        res = batch.simulate(ppc, batch.model.TABLE_I, 'paper', rate_hz=rate, duration=10.0,
                             voltage_limit=24.0, n=200, workers=workers,
                             **_with({'noise_std': _noise(std)}, extra_std, seed))
        out[f'noise {std:g} held'] = float(np.mean(res.ok))
    for sensor in sensor_settings:
        plants, _ = batch.perturbed_plants(1000, 0.2, 0)
        res = batch.simulate(ppc, plants, 'paper', rate_hz=rate, duration=10.0,
                             voltage_limit=24.0, workers=workers,
                             **_with(sensor_fields(sensor), extra_std, seed))
        out[f'mc20 {sensor} held'] = float(np.mean(res.ok))
    return out


def paper_breaks(extra_std, seed):
    """{rate: (first loop, tau [s])} of the paper's gains, neutral, +-24 V."""
    got = {}
    for rate in PAPER_RATES:
        res = batch.simulate(PPCParams.paper(), batch.model.TABLE_I, 'paper', rate_hz=rate,
                             duration=1.0, voltage_limit=24.0, **_with({}, extra_std, seed))
        got[rate] = res.first(0)
    return got


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--configs', default=','.join(SHIPPED))
    ap.add_argument('--seeds', default='1,2,3')
    ap.add_argument('--noise', type=float, default=1e-9, help='[rad] perturbation std')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(',') if s]
    cases = [('as documented', 0.0, 0)] + [(f'{a.noise:g} rad, seed {s}', a.noise, s)
                                             for s in seeds]
    doc = {'noise_rad': a.noise, 'seeds': seeds, 'machine': batch.machine_info(),
           'configs': {}, 'paper_gains': {}}
    for label, std, seed in cases:
        br = paper_breaks(std, seed)
        doc['paper_gains'][label] = {str(r): list(v) for r, v in br.items()}
        print(f'paper gains, {label}: ' + ', '.join(
            f'{r:g} Hz {v[0]} {v[1] * 1e3:.1f} ms' for r, v in br.items()), flush=True)
    for name in a.configs.split(','):
        ppc = PPCParams.from_yaml(os.path.join(ROOT, 'config', name))
        rate = SHIPPED[name]
        sensors = ['enc14 diff'] if 'encoder' in name else []
        noise_levels = {'ppc_1khz_exact.yaml': [1e-6], 'ppc_1khz_robust.yaml': [3e-6, 1e-5],
                        'ppc_500hz.yaml': [3e-6]}.get(name, [])
        rows = {}
        for label, std, seed in cases:
            rows[label] = figures(ppc, rate, std, seed, a.workers, sensors, noise_levels)
            print(f'{name}, {label}: {rows[label]}', flush=True)
        doc['configs'][name] = rows
        keys = list(rows['as documented'])
        print(f'\n{name}: figure | as documented | min .. max over the perturbations')
        for k in keys:
            vals = [rows[c[0]][k] for c in cases[1:]]
            print(f'  {k:28s} {rows["as documented"][k]!s:>10} | {min(vals)} .. {max(vals)}')
        print(flush=True)
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, 'w') as f:
            json.dump(batch.json_safe(doc), f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())

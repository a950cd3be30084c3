"""What the joint can do: the hold rate of a gain set as one bound of its reference envelope
or one condition grows, the others at the base (docs/studies.md#what-the-joint-can-do).

    .venv/bin/python scripts/envelope_datasheet.py [--n 200] [--out runs/datasheet.json]
        [--sets config/ppc_paper.yaml@10000 config/ppc_1khz.yaml@1000 ...]

Base: references of `random_refs.random_references` (verification seed) over the default
envelope but starting at the paper's pose (q, theta_k) = (1, 2.15) rad, nominal plant, no
command delay, exact sensing with 1e-9 rad of seeded noise (10x in rad/s), 10 s, +-24 V.
Rows:
  * start pose: a constant setpoint held from rest at the gravity equilibrium of q0
    (theta_k0 = 2.15) -- where the activation itself breaks a funnel;
  * start anywhere: the base references with the module's mixed starts;
  * each derivative bound scaled by 0.25, 0.5, 1 (the envelope's value) with the others at
    0.25 of theirs, and q_range as [1 - w, 1 + w];
  * constant command delay, measurement noise, plant spread, 14-bit encoders with
    differenced velocities.
Each cell: N runs, the share that held every funnel with its 95 % Wilson interval, and the
loop that broke first most often.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.envelope_mc import summarize
from vsj_studies.montecarlo import noise_vector
from vsj_studies.noise_study import sensor_fields
from vsj_studies.plants import perturbed_plants
from vsj_studies.random_refs import VERIFICATION_SEED, random_references

BASE_NOISE = 1e-9          # [rad]
DERIVATIVES = ('dq_max', 'ddq_max', 'dtheta_k_max', 'ddtheta_k_max')


def cell(ppc, rate, refs, plant=None, x0=None, **fields):
    plant = batch.model.TABLE_I if plant is None else plant
    x0 = refs.initial_states(plant) if x0 is None else x0
    fields.setdefault('noise_std', noise_vector(BASE_NOISE))
    res = batch.simulate(ppc, plant, refs, rate_hz=rate, duration=refs.duration, x0=x0,
                         noise_seed=VERIFICATION_SEED, late_seed=VERIFICATION_SEED,
                         early_stop=True, workers=2, n=refs.n, **fields)
    sm = summarize(res)
    loops = sm['first_broken']
    return {**sm, 'share': sm['fraction_held'],
            'mostly': max(loops, key=loops.get) if loops else '-'}


def rows_for(ppc, rate, n):
    env = Envelope()
    out = []
    # start pose: setpoints
    q0 = np.linspace(env.q_range[0], env.q_range[1], 12)
    base = random_references(len(q0), VERIFICATION_SEED, start_mode='paper')
    start = np.column_stack([q0, np.full_like(q0, 2.15)])
    from dataclasses import replace
    setp = replace(base, start=start, scale=np.zeros_like(base.scale), duration=3.0)
    res = batch.simulate(ppc, batch.model.TABLE_I, setp, rate_hz=rate, duration=3.0,
                         x0=setp.initial_states(), noise_std=noise_vector(BASE_NOISE),
                         noise_seed=VERIFICATION_SEED, early_stop=True, n=setp.n)
    held_q0 = [float(q) for q, ok in zip(q0, res.ok) if ok]
    out.append(('start pose (setpoint from rest, 3 s)', 'q0 held',
                {'q0_held': held_q0, 'q0_grid': [float(q) for q in q0]}))
    refs = random_references(n, VERIFICATION_SEED, start_mode='paper')
    out.append(('base', 'envelope', cell(ppc, rate, refs)))
    out.append(('start anywhere', 'mixed starts',
                cell(ppc, rate, random_references(n, VERIFICATION_SEED))))
    small = {b: 0.25 for b in DERIVATIVES}
    for b in DERIVATIVES:
        for f in (0.25, 0.5, 1.0):
            e = env.scaled(**{**small, b: f})
            out.append((b, f'{f:g} x {getattr(env, b):g}',
                        cell(ppc, rate, random_references(n, VERIFICATION_SEED, e,
                                                          start_mode='paper'))))
    for w in (0.1, 0.2, 0.3, 0.5):
        e = env.scaled(q_range=(1.0 - w, min(1.0 + w, 1.55)))
        out.append(('q_range', f'[{1 - w:g}, {min(1 + w, 1.55):g}]',
                    cell(ppc, rate, random_references(n, VERIFICATION_SEED, e,
                                                      start_mode='paper'))))
    for d in (0.5e-3, 1.0e-3, 1.5e-3, 2.0e-3, 2.5e-3):
        out.append(('delay', f'{d * 1e3:g} ms', cell(ppc, rate, refs, command_delay=d)))
    for s in (1e-6, 1e-5, 1e-4):
        out.append(('noise', f'{s:g} rad', cell(ppc, rate, refs, noise_std=noise_vector(s))))
    for sp in (0.1, 0.2, 0.3):
        plants, _ = perturbed_plants(n, sp, VERIFICATION_SEED)
        out.append(('plant spread', f'+-{sp:g}', cell(ppc, rate, refs, plant=plants)))
    out.append(('sensing', 'enc14 diff', cell(ppc, rate, refs, **sensor_fields('enc14 diff'))))
    return out


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=200)
    ap.add_argument('--sets', nargs='+', default=['config/ppc_paper.yaml@10000',
                                                 'config/ppc_1khz.yaml@1000',
                                                 'config/ppc_1khz_encoder.yaml@1000'])
    ap.add_argument('--out', default=None)
    a = ap.parse_args(args)
    doc = {'n': a.n, 'sets': {}}
    with batch.using_engine('kernel'):
        for item in a.sets:
            path, rate = item.split('@')
            t0 = time.perf_counter()
            rows = rows_for(PPCParams.from_yaml(path), float(rate), a.n)
            doc['sets'][item] = rows
            print(f'\n## {item} ({time.perf_counter() - t0:.0f} s)')
            for what, value, r in rows:
                if 'share' in r:
                    lo, hi = r['wilson_95']
                    print(f'| {what} | {value} | {100 * r["share"]:.1f} % ({100 * lo:.0f}-'
                          f'{100 * hi:.0f}) | {r["mostly"]} |', flush=True)
                else:
                    print(f'| {what} | {value} | {r} |', flush=True)
    if a.out:
        os.makedirs(os.path.dirname(a.out) or '.', exist_ok=True)
        with open(a.out, 'w', encoding='utf-8') as fh:
            json.dump(batch.json_safe({**doc, 'machine': batch.machine_info(),
                                       'command': ' '.join(['scripts/envelope_datasheet.py']
                                                           + (sys.argv[1:] if args is None
                                                              else args))}), fh, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())

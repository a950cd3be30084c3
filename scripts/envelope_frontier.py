"""Where a set reaches 95 % of the joint Monte Carlo: its hold rate as the q_d range, the
constant-delay range and the encoder resolution shrink, and, with 14-bit encoders, as the
four derivative bounds shrink together (docs/studies.md, "The frontier").

    .venv/bin/python scripts/envelope_frontier.py [--config config/ppc_1khz_envelope.yaml]
        [--n 2000] [--out runs/frontier.json] [--grids bits,derivatives,paper]

Each cell is `envelope_mc.run` (the joint Monte Carlo of vsj-envelope-mc: references of the
verification seed over the envelope, +-20 % plants, half constant delays U[0, max], half the
recorded delay model, half exact sensing + 1e-6 rad, half b-bit encoders with differenced
velocities; 1 kHz, +-24 V, 10 s) with the config's envelope but q_range replaced, the
constant delays' maximum and the encoders' bits varied ('bits'); or, with 14-bit encoders,
|dq_d|, |ddq_d|, |dtheta_kd|, |ddtheta_kd| all scaled by one factor ('derivatives'). The recorded delay model is the same
in every cell (its stalls cannot be narrowed by a config). Printed per cell: the share held
per corner and over all runs, and the loops that broke first. Then the paper's reference on
the nominal plant from its x(0) in the recorded-delay corner as the encoder resolution grows
(`scripts/stall_mechanism.py`'s rows: 80 runs x 3 seeds).
"""
import argparse
import dataclasses
import json
import math
from collections import Counter

import numpy as np

from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch, envelope_mc

from stall_mechanism import row

Q_RANGES = ((0.4, 1.5), (0.6, 1.4), (0.7, 1.3), (0.8, 1.2))     # [rad]
DELAY_MAX_MS = (2.5, 1.5, 1.0)                                   # [ms]
BITS = (14, 16, 18, 20)
DERIVATIVE_SCALES = (1.0, 0.5, 0.35, 0.25)
DERIVATIVES = ('dq_max', 'ddq_max', 'dtheta_k_max', 'ddtheta_k_max')
PAPER_BITS = (14, 16, 18, 20, 24)


def cell(ppc, n, env, delay_max_ms, bits):
    out = envelope_mc.run(ppc, n, envelope=env, delay_max_s=delay_max_ms * 1e-3,
                          encoder_bits=bits, workers=2)
    parts = {envelope_mc.corner_label(d, s, bits): float(np.mean(r.ok))
             for (d, s), (r, _, _) in out.items()}
    first = Counter(loop for r, _, _ in out.values() for loop in
                    (r.first(i)[0] for i in range(r.n)) if loop is not None)
    held = float(np.mean(np.concatenate([r.ok for r, _, _ in out.values()])))
    return {'q_range': list(env.q_range), 'delay_max_ms': delay_max_ms, 'bits': bits,
            'corners': parts, 'all': held, 'first_broken': dict(first)}


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--n', type=int, default=2000)
    ap.add_argument('--out', default=None, help='write the cells as JSON here')
    ap.add_argument('--grids', default='bits,derivatives,paper')
    a = ap.parse_args(args)
    grids = a.grids.split(',')
    ppc = PPCParams.from_yaml(a.config)
    base = Envelope.from_params(load_params_file(a.config, 'vsj_ppc'))
    cells, paper = [], []
    print(f'# {a.config}: joint Monte Carlo, {a.n} runs per cell')

    def show(c, label):
        cells.append(c)
        parts = ' '.join(f'{k} {100 * v:5.1f}' for k, v in c['corners'].items())
        print(f'{label}: {parts}  all {100 * c["all"]:5.1f} %  {c["first_broken"]}',
              flush=True)

    with batch.using_engine('kernel'):
        for q_range in Q_RANGES if 'bits' in grids else ():
            env = dataclasses.replace(base, q_range=q_range)
            for delay_max_ms in DELAY_MAX_MS:
                for bits in BITS:
                    show(cell(ppc, a.n, env, delay_max_ms, bits),
                         f'q {q_range} delay <= {delay_max_ms:g} ms {bits:2d} bits')
        for q_range in (Q_RANGES[0], Q_RANGES[-1]) if 'derivatives' in grids else ():
            for scale in DERIVATIVE_SCALES:
                env = dataclasses.replace(base, q_range=q_range, **{
                    b: scale * getattr(base, b) for b in DERIVATIVES})
                for delay_max_ms in DELAY_MAX_MS[1:]:
                    c = cell(ppc, a.n, env, delay_max_ms, 14)
                    c['derivative_scale'] = scale
                    show(c, f'q {q_range} derivatives x {scale:g} delay <= {delay_max_ms:g} '
                            f'ms 14 bits')
        if 'paper' not in grids:
            return _write(a, cells, paper)
        print('# the paper reference, nominal plant, recorded delays, 80 runs x 3 seeds')
        model = envelope_mc.shipped_delay_model()
        for bits in PAPER_BITS:
            enc = dict(encoder_resolution=[2 * math.pi / 2 ** bits] * 3,
                       velocity_source='difference')
            held, firsts, _, chatter = row(ppc, 80, 3, enc, model)
            paper.append({'bits': bits, 'held': float(np.mean(held)),
                          'first_broken': dict(firsts),
                          'u_m_at_limit': float(np.mean(chatter['rail'])),
                          'mean_abs_du_m': float(np.mean(chatter['du']))})
            print(f'{bits:2d} bits: held {100 * np.mean(held):5.1f} % ({dict(firsts)}); u_m at '
                  f'24 V {100 * np.mean(chatter["rail"]):4.1f} %, mean |du_m| '
                  f'{np.mean(chatter["du"]):5.2f} V', flush=True)
    _write(a, cells, paper)


def _write(a, cells, paper):
    if a.out:
        with open(a.out, 'w') as f:
            json.dump({'config': a.config, 'n': a.n, 'cells': cells, 'paper': paper}, f,
                      indent=1)


if __name__ == '__main__':
    main()

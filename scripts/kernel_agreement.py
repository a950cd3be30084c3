"""The kernel engine against the numpy engine on >= 10,000 runs covering every option of the
batch (vsj_studies.agreement): prints one row per group and the totals, writes JSON.

    .venv/bin/python scripts/kernel_agreement.py [--duration 2] [--scale 1] [--out FILE]

Per group: runs, held (numpy), sensitive runs (a 2-ulp nudge of x(0) moves their states by
more than 1e-9), chaotic breaks (the nudge changes the verdict), the largest state
difference up to the first violation of the runs not sensitive, runs beyond their bound,
and runs whose verdict differs.
"""
import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies import batch
from vsj_studies.agreement import AGREEMENT_TRACE, NUDGES, compare, nudged
from vsj_studies.delays import DelayModel
from vsj_studies.plants import perturbed_plants
from vsj_studies.scenarios import cross, reference_family

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')


def cfg(name, **changes):
    return dataclasses.replace(PPCParams.from_yaml(os.path.join(CONFIG, name)), **changes)


def groups(scale, steps):
    """(name, ppc, plant, reference, spec) of every group."""
    def plants(n, spread=0.2, seed=0):
        return perturbed_plants(max(1, int(n * scale)), spread, seed)[0]

    n = lambda k: max(1, int(k * scale))                                  # noqa: E731
    rng = np.random.default_rng(1)
    seq = np.where(rng.random((n(500), steps)) < 0.03, 1.6e-3, 2.5e-4)    # [s]
    seq[::7, steps // 2] = np.inf
    dm = DelayModel([seq[0], seq[1], seq[2]], 1000.0, block_s=0.2)
    refs = reference_family('standard')
    r, p, x0 = cross(refs, plants(21, 0.1, 2), n(21))
    enc14 = 2 * np.pi / 2 ** 14                                           # [rad]
    noise = np.array([1e-6, 1e-5] * 3)                                    # [rad, rad/s]

    def sampled(t):
        q, tk = paper_reference(t)
        return q + 0.05 * np.sin(3.0 * t), tk

    exact, robust, encoder, rt = (cfg('ppc_1khz_exact.yaml'), cfg('ppc_1khz_robust.yaml'),
                                  cfg('ppc_1khz_encoder.yaml'), cfg('ppc_1khz.yaml'))
    nv = len(r.q_off) if np.ndim(r.q_off) else 1
    return [
        ('paper scenario, plants +-20 %', exact, plants(2500), 'paper', {}),
        ('family standard x 21 plants, per-run limits, early stop', exact, p, r,
         dict(x0=x0, voltage_limit=np.linspace(20.0, 24.0, nv), early_stop=True)),
        ('paper gains widen, continue', PPCParams.paper(funnel_init='widen'),
         plants(300, seed=3), 'paper', {}),
        ('paper gains widen, zero_output', PPCParams.paper(funnel_init='widen',
                                                           on_violation='zero_output'),
         plants(300, seed=4), 'paper', {}),
        ('paper gains widen, rearm', PPCParams.paper(funnel_init='widen',
                                                     on_violation='rearm'),
         plants(300, seed=5), 'paper', {}),
        ('paper gains neutral, rearm, ratio stop 0.95',
         PPCParams.paper(on_violation='rearm'), plants(400, seed=6), 'paper',
         dict(stop_output_ratio=0.95)),
        ('robust, noise per run', robust, plants(1000, 0.1, 7), 'paper',
         dict(noise_std=np.outer(np.linspace(0.2, 2.0, n(1000)), noise), noise_seed=3)),
        ('encoder (low-pass 50 Hz, integral), 14-bit encoders, differenced', encoder,
         plants(1000, 0.1, 8), 'paper',
         dict(encoder_resolution=(enc14,) * 3, velocity_source='difference')),
        ('robust, differentiator 150 Hz, 16-bit encoders', dataclasses.replace(
            robust, velocity_filter='differentiator', velocity_filter_hz=150.0),
         plants(500, 0.1, 9), 'paper', dict(encoder_resolution=(enc14 / 4,) * 3,
                                           velocity_source='difference')),
        ('delay-tolerant, constant delays 0-1 ms', rt, plants(500, 0.1, 10), 'paper',
         dict(command_delay=np.linspace(0.0, 1e-3, n(500)))),
        ('delay-tolerant, late commands', rt, plants(500, 0.1, 11), 'paper',
         dict(late_commands=(0.01, 0.002, 5.0, 0.5), late_seed=4)),
        ('delay-tolerant, per-period sequences, hold until command', rt,
         plants(500, 0.1, 12), 'paper', dict(command_delay=seq, hold_until_command=True)),
        ('delay-tolerant, DelayModel', rt, plants(500, 0.1, 13), 'paper',
         dict(command_delay=dm, late_seed=2)),
        ('sampled reference', exact, plants(500, 0.1, 14), sampled, {}),
        ('envelopes and traces recorded (one-by-one path)', exact, plants(200, 0.1, 15),
         'paper', dict(envelope=('e_q_true', 'u_m'))),
    ]


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=2.0, help='[s] per run')
    ap.add_argument('--scale', type=float, default=1.0, help='runs per group x this')
    ap.add_argument('--out', default=None)
    a = ap.parse_args(args)
    steps = int(round(a.duration * 1000.0))
    rows = []
    print(f'{"group":<66} {"runs":>5} {"held":>5} {"sens":>5} {"chaos":>5} '
          f'{"max diff":>9} {"beyond":>6} {"verdict":>7}')
    for name, ppc, plant, ref, spec in groups(a.scale, steps):
        spec = dict(spec, duration=a.duration, voltage_limit=spec.get('voltage_limit', 24.0),
                    trace=AGREEMENT_TRACE)
        t = time.perf_counter()
        x = batch.simulate(ppc, plant, ref, engine='numpy', **spec)
        y = batch.simulate(ppc, plant, ref, engine='kernel', **spec)
        x0 = spec.get('x0', model.PAPER_INITIAL_STATE)
        z = [batch.simulate(ppc, plant, ref, engine='kernel',
                            **dict(spec, x0=nudged(x0, x.n, j)))
             for j in range(len(NUDGES))]
        c = compare(x, y, z)
        c.update(group=name, numpy_s=x.wall_time_s, kernel_s=y.wall_time_s,
                 wall_s=time.perf_counter() - t)
        rows.append(c)
        print(f'{name:<66} {c["n"]:>5} {c["held"]:>5} {len(c["sensitive"]):>5} '
              f'{len(c["chaotic_break"]):>5} {c["max_state_diff"]:>9.1e} '
              f'{len(c["state_differs"]):>6} {len(c["verdict_differs"]):>7}', flush=True)
        del x, y, z
    total = {k: sum(len(r[k]) if isinstance(r[k], list) else r[k] for r in rows)
             for k in ('n', 'held', 'sensitive', 'chaotic_break', 'state_differs',
                       'verdict_differs')}
    total['max_state_diff'] = max(r['max_state_diff'] for r in rows)
    print(f'{"total":<66} {total["n"]:>5} {total["held"]:>5} {total["sensitive"]:>5} '
          f'{total["chaotic_break"]:>5} {total["max_state_diff"]:>9.1e} '
          f'{total["state_differs"]:>6} {total["verdict_differs"]:>7}')
    if a.out:
        with open(a.out, 'w', encoding='utf-8') as fh:
            json.dump({'duration_s': a.duration, 'groups': rows, 'total': total}, fh,
                      indent=1)
    return 0 if total['state_differs'] == 0 and total['verdict_differs'] == 0 else 1


if __name__ == '__main__':
    sys.exit(main())

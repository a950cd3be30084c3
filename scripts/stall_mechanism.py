"""Why the recorded-delay x 14-bit-encoder corner of the joint Monte Carlo breaks v_k on the
paper's reference (docs/studies.md, "Stalls and the link encoder").

    .venv/bin/python scripts/stall_mechanism.py [--config config/ppc_1khz_envelope.yaml]
        [--runs 80] [--seeds 3]

The paper's reference on the nominal plant from the paper's x(0), 1 kHz, +-24 V, 10 s, the
compiled engine; each row `--runs` runs for each of `--seeds` seeds (noise and delay
streams), one sensing x command-delay condition per row:

  * sensing: exact + 1e-6 rad (10x in rad/s), or 14-bit encoders with differenced velocities
    on all three angles or on one of them (q, theta, theta_k);
  * delay: none; the shipped DelayModel (`envelope_mc.shipped_delay_model`: recorded
    composed real-time runs, with the commands that never arrived, `inf`, in runs of 1-10
    periods: host stalls in which the plant keeps its last voltage); that model with its
    finite delays clipped at 2.5 ms; that model with every lost command answered instead,
    one period late (no stall longer than the recorded finite delays).

Printed per row: share held (min-max over the seeds), the loops that broke first, the
share of the v_k breaks with the link motor at its voltage limit (|u_m| = 24 V) in the
10 ms before, and the control for that share: the link motor's chatter over all runs
(share of periods at the limit, mean |u_m[k] - u_m[k-1]| [V]) and the longest run of
periods on one rail in the 50 periods before each v_k break (median) against the same
for every 50-period window of the runs that held (median, 99th percentile).
"""
import argparse
import math
from collections import Counter

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.delays import DelayModel
from vsj_studies.envelope_mc import shipped_delay_model
from vsj_studies.montecarlo import noise_vector

VLIM = 24.0         # [V]
WINDOW = 10         # [periods] before a v_k break in which u_m is looked at
RUN_WINDOW = 50     # [periods] in which the longest run on one rail is looked at


def longest_rail_run(u):
    """Longest run of consecutive periods of u [V] on the same voltage limit."""
    side = np.where(u >= VLIM * (1 - 1e-9), 1, np.where(u <= -VLIM * (1 - 1e-9), -1, 0))
    best = cur = 0
    for k in range(len(side)):
        cur = cur + 1 if side[k] != 0 and k > 0 and side[k] == side[k - 1] else int(side[k] != 0)
        best = max(best, cur)
    return best


def variant(model, clip_s=None, lost_s=None):
    """`model` with finite delays clipped at clip_s [s] and lost commands answered after
    lost_s [s] (None: unchanged)."""
    seqs = []
    for s in model.sequences:
        s = s.copy()
        fin = np.isfinite(s)
        if clip_s is not None:
            s[fin] = np.minimum(s[fin], clip_s)
        if lost_s is not None:
            s[~fin] = lost_s
        seqs.append(s)
    return DelayModel(seqs, model.rate_hz, model.block / model.rate_hz)


def row(ppc, runs, seeds, sensing, delay):
    held, firsts, sat = [], Counter(), [0, 0]
    chatter = dict(rail=[], du=[], before=[], windows=[])
    for seed in range(seeds):
        res = batch.simulate(ppc, batch.model.TABLE_I, batch.References.paper(),
                             rate_hz=1000.0, duration=10.0, voltage_limit=VLIM, n=runs,
                             noise_seed=seed, late_seed=seed, workers=2, early_stop=True,
                             trace=('u_m',), command_delay=delay, **sensing)
        held.append(float(np.mean(res.ok)))
        for i in range(res.n):
            loop, tau = res.first(i)
            trace = res.trace['u_m'][:, i]
            trace = trace[np.isfinite(trace)]
            chatter['rail'].append(np.mean(np.abs(trace) >= VLIM * (1 - 1e-9)))
            chatter['du'].append(np.mean(np.abs(np.diff(trace))))
            if loop is not None:
                firsts[loop] += 1
            if loop == 'v_k':
                k = int(round(tau * res.rate_hz))
                u_m = res.trace['u_m'][max(0, k - WINDOW):k + 1, i]
                sat[0] += bool(np.any(np.abs(u_m) >= VLIM * (1 - 1e-9)))
                sat[1] += 1
                chatter['before'].append(longest_rail_run(trace[max(0, k - RUN_WINDOW):k]))
            if loop is None:
                chatter['windows'] += [longest_rail_run(trace[j:j + RUN_WINDOW])
                                       for j in range(0, len(trace) - RUN_WINDOW, RUN_WINDOW)]
    return held, firsts, sat, chatter


def fmt_chatter(c):
    """'rail %, mean |du| V; rail run before v_k breaks | in held windows (p50, p99)'."""
    before = f'{np.median(c["before"]):.0f}' if c['before'] else '-'
    windows = (f'{np.median(c["windows"]):.0f}, {np.percentile(c["windows"], 99):.0f}'
               if c['windows'] else '-')
    return (f'{100 * np.mean(c["rail"]):4.1f} % {np.mean(c["du"]):5.2f} V  '
            f'{before:>3s} | {windows}')


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--runs', type=int, default=80)
    ap.add_argument('--seeds', type=int, default=3)
    a = ap.parse_args(args)
    ppc = PPCParams.from_yaml(a.config)
    res = 2.0 * math.pi / 2 ** 14            # [rad] per count
    enc = {name: dict(encoder_resolution=r, velocity_source='difference') for name, r in (
        ('enc14', [res] * 3), ('enc14 q', [res, 0, 0]), ('enc14 theta', [0, res, 0]),
        ('enc14 theta_k', [0, 0, res]))}
    exact = {'exact': dict(noise_std=noise_vector(1e-6))}
    model = shipped_delay_model()
    rows = [('exact', 'none', None), ('enc14', 'none', None),
            ('exact', 'recorded', model), ('enc14', 'recorded', model),
            ('enc14 q', 'recorded', model), ('enc14 theta', 'recorded', model),
            ('enc14 theta_k', 'recorded', model),
            ('enc14', 'recorded, finite delays clipped at 2.5 ms', variant(model, clip_s=2.5e-3)),
            ('enc14', 'recorded, lost answered 1 period late', variant(model, lost_s=1e-3))]
    print(f'# {a.config}: paper reference, nominal plant, 1 kHz, +-{VLIM:g} V, 10 s; '
          f'{a.runs} runs x {a.seeds} seeds per row')
    print(f'{"sensing":14s} {"command delay":44s} {"held (min-max)":16s} '
          f'{"first broken":34s} {"v_k breaks at |u_m| = 24 V":27s} u_m at 24 V, mean |du_m|; '
          f'longest rail run: before v_k breaks | held windows (p50, p99) [periods]')
    with batch.using_engine('kernel'):
        for s_name, d_name, delay in rows:
            held, firsts, sat, chatter = row(ppc, a.runs, a.seeds, {**enc, **exact}[s_name],
                                             delay)
            share = f'{100 * np.mean(held):.1f} % ({100 * min(held):.0f}-{100 * max(held):.0f})'
            print(f'{s_name:14s} {d_name:44s} {share:16s} {str(dict(firsts)):34s} '
                  f'{f"{sat[0]}/{sat[1]}":27s} {fmt_chatter(chatter)}', flush=True)


if __name__ == '__main__':
    main()

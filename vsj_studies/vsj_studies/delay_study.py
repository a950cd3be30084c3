"""`vsj-delay-study`: recorded real-time runs against their emulation in the batch.

    vsj-delay-study --recordings runs/rt_cal/two-process_*.npz \
        --config config/ppc_1khz.yaml [--draws 20] [--out runs/delay_study]

Each recording is a real-time run at 1 kHz measured by vsj-bench / vsj_bringup.rt_run
(`--save-dir`): the controller's signals at every step and the delay with which each
step's command reached the simulator (`answer_delay`). For each recording, side by side:
  observed   its first violation (loop, tau) and violation steps per minute, from the
             signals the controller published;
  replayed   the batch (the same law and model code) on the paper scenario with the run's
             own delay sequence (BatchSpec.command_delay = the (1, steps) sequence);
  model      `--draws` runs whose delays are drawn from the DelayModel of the OTHER
             recordings of the same layout (file name LAYOUT_i.npz; leave one out, all of
             them when there is one): the share that holds every funnel and the output
             funnels, the median time to the first violation.
It also prints the model's statistics (distribution, late bursts, lost commands) over all
recordings. What the emulation leaves out: plant = the nominal Table I model (so is the
simulator's), no sensor noise (none was simulated), the watchdog (never tripped when
commands flow), and the catch-up of a late simulator tick, which the recorded delays
include only as the command's lateness.
"""
import argparse
import glob
import json
import os
import sys

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS
from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS as OUTPUTS
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_studies import batch
from vsj_studies.delays import DelayModel
from vsj_studies.report import add_engine_argument, json_safe



def _layout(path):
    """The layout a recording belongs to: its file name up to the last '_' (vsj-bench
    --save-dir names them LAYOUT_i.npz)."""
    return os.path.basename(path).rsplit('_', 1)[0]


def run_time(tau):
    """Time since the first activation [s] of controller steps whose tau (time since their
    activation) restarts at each re-arm: each segment is placed after the previous one's
    last step (the 0 V periods between them are not counted, a few ms at most)."""
    tau = np.asarray(tau, dtype=float)
    resets = np.flatnonzero(np.diff(tau) <= 0) + 1      # tau rises within a segment
    step = tau[1] - tau[0] if len(tau) > 1 else 0.0
    # Segment s (from resets[s - 1]) is shifted by the sum of the jumps before it.
    offset = np.concatenate([[0.0], np.cumsum(tau[resets - 1] + step - tau[resets])])
    segment = np.searchsorted(resets, np.arange(len(tau)), side='right')
    return tau + offset[segment], len(resets)


def observed(path):
    """First violation (loop, tau [s]) per loop and violation steps per minute of a
    recording, from its signals."""
    with np.load(path) as z:
        sig, labels = z['signals'], [str(x) for x in z['labels']]
        rate = float(z['rate_hz'])
    t, rearms = run_time(sig[:, labels.index('t')])
    first = {}
    for loop in PPC_LOOPS:
        hit = np.flatnonzero(sig[:, labels.index(f'violated_{loop}')] > 0.5)
        first[loop] = float(t[hit[0]]) if len(hit) else None
    steps = {loop: int(np.sum(sig[:, labels.index(f'violated_{loop}')] > 0.5))
             for loop in PPC_LOOPS}
    minutes = len(sig) / rate / 60.0
    return {'steps': int(len(sig)), 'rearms': rearms, 'first': first,
            'per_minute': sum(steps.values()) / minutes,
            'outputs_first': _earliest(first, OUTPUTS), 'any_first': _earliest(first)}


def _earliest(first, loops=PPC_LOOPS):
    times = [(v, k) for k, v in first.items() if k in loops and v is not None]
    return min(times) if times else None


def _batch_first(res, i, loops=PPC_LOOPS):
    times = [(float(res.first_violation[k][i]), k) for k in loops
             if not np.isnan(res.first_violation[k][i])]
    return min(times) if times else None


def emulate(params, delays, duration, workers=1):
    """The batch on the paper scenario with per-run delay sequences or a DelayModel."""
    n = 1 if np.ndim(delays) == 2 and len(delays) == 1 else None
    return batch.simulate(params, model.TABLE_I, 'paper', rate_hz=1000.0, duration=duration,
                          command_delay=delays, n=n, workers=workers)


def study(paths, params, draws=20, workers=1, seed=0):
    rows = []
    models = {}
    for i, path in enumerate(paths):
        with np.load(path) as z:
            seq = z['answer_delay']
            rate = float(z['rate_hz'])
        obs = observed(path)
        duration = min(len(seq), obs['steps']) / rate
        rep = emulate(params, seq[None, :int(round(duration * rate))], duration, workers)
        same = [p for p in paths if _layout(p) == _layout(path)]
        others = [p for p in same if p != path] or same
        key = tuple(others)
        if key not in models:
            models[key] = DelayModel.from_recordings(others)
        n = max(1, draws)
        drawn = batch.simulate(params, model.TABLE_I, 'paper', rate_hz=rate,
                               duration=duration, command_delay=models[key], n=n,
                               late_seed=seed, workers=workers)
        firsts = [_batch_first(drawn, j) for j in range(n)]
        out_firsts = [_batch_first(drawn, j, OUTPUTS) for j in range(n)]
        taus = [f[0] for f in firsts if f is not None]
        rows.append({
            'recording': os.path.basename(path), 'duration_s': duration,
            'observed_first': obs['any_first'], 'observed_outputs_first': obs['outputs_first'],
            'observed_per_minute': obs['per_minute'],
            'replayed_first': _batch_first(rep, 0),
            'replayed_outputs_first': _batch_first(rep, 0, OUTPUTS),
            'replayed_per_minute': float(rep.violations_total[0]) / (duration / 60.0),
            'model_hold_all_share': float(np.mean([f is None for f in firsts])),
            'model_hold_outputs_share': float(np.mean([f is None for f in out_firsts])),
            'model_median_first_s': float(np.median(taus)) if taus else None,
            'model_per_minute_median': float(np.median(drawn.violations_total)) /
            (duration / 60.0),
        })
    stats = DelayModel.from_recordings(paths).stats()
    return {'recordings': list(map(os.path.basename, paths)), 'model': stats, 'rows': rows}


def _fmt_first(f):
    return 'held' if f is None else f'{f[1]} @ {f[0]:.3f} s'


def table(res):
    st = res['model']
    lines = [f"delay model over {len(res['recordings'])} recordings, {st['periods']} periods: "
             f"p50/p90/p99/p99.9/max {st['p50_us']:.0f}/{st['p90_us']:.0f}/{st['p99_us']:.0f}/"
             f"{st['p99.9_us']:.0f}/{st['max_us']:.0f} us, lost {100 * st['lost_fraction']:.2f}"
             f" %, a period or more late {100 * st['late_fraction']:.2f} % in "
             f"{st['late_bursts']} bursts (longest {st['longest_late_burst_periods']} periods)",
             '| recording | observed first | replayed first | model: hold all / outputs, '
             'median first | violation steps/min obs / replay / model |',
             '|---|---|---|---|---|']
    for r in res['rows']:
        med = r['model_median_first_s']
        lines.append(
            f"| {r['recording']} | {_fmt_first(r['observed_first'])} | "
            f"{_fmt_first(r['replayed_first'])} | {100 * r['model_hold_all_share']:.0f} % / "
            f"{100 * r['model_hold_outputs_share']:.0f} %, "
            f"{'-' if med is None else f'{med:.3f} s'} | {r['observed_per_minute']:.0f} / "
            f"{r['replayed_per_minute']:.0f} / {r['model_per_minute_median']:.0f} |")
    return '\n'.join(lines)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--recordings', nargs='+', required=True, help='.npz files (globs ok)')
    ap.add_argument('--config', required=True, help='the controller params file of the runs')
    ap.add_argument('--draws', type=int, default=20, help='model runs per recording')
    ap.add_argument('--workers', type=int, default=1)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', default=None, help='directory for delay_study.json')
    add_engine_argument(ap)
    a = ap.parse_args(args)
    paths = sorted({p for g in a.recordings for p in (glob.glob(g) or [g])})
    with batch.using_engine(a.engine):
        res = study(paths, PPCParams.from_yaml(a.config), a.draws, a.workers, a.seed)
    res['config'] = a.config
    print(table(res))
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        path = os.path.join(a.out, 'delay_study.json')
        with open(path, 'w', encoding='utf-8') as fh:
            json.dump(json_safe(res), fh, indent=2)
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

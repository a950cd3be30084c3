"""The recorded stalls of real-time runs replayed under each violation policy: how long the
outputs stay out of their specified funnels (docs/performance.md, "Re-arm storms replayed").

    .venv/bin/python scripts/storm_replay.py RUN.npz [RUN.npz ...]
        [--config config/ppc_1khz_envelope.yaml] [--seconds 600] [--margins 0.05,0.3]
        [--seeds 3] [--noise 1e-9]

RUN.npz: ten-minute runs saved by `vsj-bench --save-dir` (their per-step `answer_delay`).
Each is replayed whole in the batch closed loop (law + model, the compiled engine) with its
own delay sequence, the reference the controller held, the nominal plant, the simulator's
hold until the first command, from the paper's x(0) (`scripts/replay_realtime_run.py` (2)),
once per variant: `on_violation` continue, rearm and recover, and recover with every loop's
`widen_margin` set to each of `--margins` (a re-armed loop starts at |e/rho| = 1 - margin).
Each variant runs once per noise seed (`--seeds`, Gaussian noise of std `--noise` rad on the
measured positions). Per variant, the mean and range over the seeds: share of steps with
both output errors within the specified funnels rho(t) of the config (`rt_run.inside_spec`
and `spec_figures` on the law's errors), the excursions (count, longest), and the share of
the steps outside that are in excursions with a command hold > 10 ms (the longest stall the
real-time issue asks to ride through: the time between two command arrivals) in the 0.5 s
before their start;
the recorded run's own figures (its controller's signals, its holds > 10 ms) above.
"""
import argparse
import dataclasses

import numpy as np

from vsj_bringup import rt_run
from vsj_msgs_py import contract
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_studies import batch

LABELS = list(contract.PPC_SIGNAL_LABELS)
HOLD_BOUND_S = 0.010     # [s] the stall the real-time issue asks to ride through


def variants(base, margins):
    """(name, PPCParams) of every variant of the module docstring."""
    out = [(policy, dataclasses.replace(base, on_violation=policy))
           for policy in ('continue', 'rearm', 'recover')]
    for m in margins:
        loops = {name: dataclasses.replace(lp, widen_margin=m)
                 for name, lp in base.loops.items()}
        out.append((f'recover, widen_margin {m:g}',
                    dataclasses.replace(base, on_violation='recover', loops=loops)))
    return out


def replay(z, params, spec, seconds, seeds, noise):
    """Within-spec figures of one variant on the run `z`'s delays against the output funnels
    `spec`: one run per noise seed (Gaussian noise of std `noise` [rad] on the measured
    positions), each as rt_run.within_spec's dict."""
    dt = 1.0 / float(z['rate_hz'])
    seq = z['answer_delay']
    steps = min(len(seq), int(round(seconds / dt)))
    reference = rt_run.node_reference_sampler(float(z['reference_until_s']))

    res = batch.simulate(params, model.TABLE_I, reference, rate_hz=1.0 / dt,
                         duration=steps * dt, command_delay=np.tile(seq[:steps], (seeds, 1)),
                         n=seeds, hold_until_command=True, voltage_limit=24.0,
                         noise_std=(noise, 0.0, noise, 0.0, noise, 0.0), noise_seed=1,
                         trace=('e_q', 'e_theta_k'))
    out = []
    for i in range(seeds):
        rows = np.zeros((steps, len(LABELS)))
        rows[:, LABELS.index('e_q')] = res.trace['e_q'][:steps, i]
        rows[:, LABELS.index('e_theta_k')] = res.trace['e_theta_k'][:steps, i]
        inside = rt_run.inside_spec(rows, LABELS, dt, spec, k=np.arange(steps))
        m = rt_run.spec_figures(inside, dt)
        m['after_long_hold'] = rt_run.outside_after_long_holds(~inside, seq[:steps], dt,
                                                               HOLD_BOUND_S)
        out.append(m)
    return out


def spread(values, fmt):
    """'mean (min-max)' of per-seed values, each formatted with `fmt`."""
    values = np.asarray(values, dtype=float)
    return f'{fmt.format(values.mean())} ({fmt.format(values.min())}-{fmt.format(values.max())})'


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('runs', nargs='+')
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--seconds', type=float, default=600.0)
    ap.add_argument('--margins', default='0.05,0.3')
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--noise', type=float, default=1e-9, help='[rad]')
    a = ap.parse_args(args)
    base = PPCParams.from_yaml(a.config)
    margins = [float(m) for m in a.margins.split(',') if m]
    spec_of = rt_run.output_spec_of(a.config)
    print(f'# {a.config}: recorded answer delays replayed, nominal plant, 1 kHz, +-24 V, '
          f'{a.seeds} noise seeds (std {a.noise:g} rad on q, theta, theta_k): mean (min-max)')
    print(f'{"run":28s} {"variant":28s} {"within spec [%]":>24s} {"excursions":>16s} '
          f'{"longest [s]":>20s} {"outside after hold > 10 ms [%]":>32s}')
    with batch.using_engine('kernel'):
        for path in a.runs:
            z = dict(np.load(path))
            sig, labels = z['signals'], [str(v) for v in z['labels']]
            own = rt_run.summary(sig, labels, z['timing'], float(z['t0_s']),
                                 1.0 / float(z['rate_hz']), spec=spec_of)
            _, length = rt_run.command_holds(z['answer_delay'], 1.0 / float(z['rate_hz']))
            print(f'{path[-28:]:28s} {"recorded run (its signals)":28s} '
                  f'{100 * own["outputs_within_spec_fraction"]:24.3f} '
                  f'{own["output_excursions"]:16d} {own["longest_output_excursion_s"]:20.3f}'
                  f'   holds > 10 ms: {int((length > HOLD_BOUND_S).sum())}, longest '
                  f'{1e3 * length.max():.1f} ms')
            for name, params in variants(base, margins):
                ms = replay(z, params, spec_of, a.seconds, a.seeds, a.noise)
                share = spread([100 * m['outputs_within_spec_fraction'] for m in ms], '{:.3f}')
                print(f'{"":28s} {name:28s} {share:>24s} '
                      f'{spread([m["output_excursions"] for m in ms], "{:.0f}"):>16s} '
                      f'{spread([m["longest_output_excursion_s"] for m in ms], "{:.3f}"):>20s} '
                      f'{spread([100 * m["after_long_hold"] for m in ms], "{:.1f}"):>32s}',
                      flush=True)


if __name__ == '__main__':
    main()

"""A saved real-time run's answer delays replayed through the controller's own supervisor and
law (`vsj_bringup.supervised.SupervisedLoop`), not the batch's law alone: the law runs only
at the states the run answered, each command acts from its recorded arrival, and the
supervisor's re-entry is in the loop (docs/performance.md, "The trap of a re-armed output
funnel").

    .venv/bin/python scripts/node_replay.py RUN.npz [RUN.npz ...] [--entries staged,off]
        [--config config/ppc_1khz_envelope.yaml] [--seconds 600] [--seeds 2] [--noise 1e-9]

RUN.npz: a run saved by `vsj-bench --save-dir` (its per-step `answer_delay` since the first
activation, inf where the state was not answered). From the paper's x(0), held until the
first command, the reference the controller held (`rt_run.node_reference`), the nominal
plant, 1e-9 rad of seeded noise (10x in rad/s); per entry mode (activation_entry; `off`:
the law's re-arm alone) and seed: the share of steps with both true output errors within
the Table II funnels (eq 2 from the activation), the excursions (count, longest), the
supervisor's re-entries and stages, the law's re-arms, and the final |e_q|.
"""
import argparse

import numpy as np

from vsj_bringup import rt_run
from vsj_bringup.supervised import SupervisedLoop, inside_funnels
from vsj_sim_ros import model


def replay(config, z, entry, seed, noise, seconds):
    dt = 1.0 / float(z['rate_hz'])
    delays = z['answer_delay']
    steps = min(len(delays), int(round(seconds / dt)))
    traj = rt_run.node_reference(float(z['reference_until_s']))
    lp = SupervisedLoop(config, model.PAPER_INITIAL_STATE, traj, rate_hz=1.0 / dt,
                        noise=noise, seed=seed, delays=delays[:steps], activation_entry=entry)
    e = np.empty((steps, 2))
    t = np.arange(1, steps + 1) * dt          # [s] the state after step k is at (k + 1) dt
    for k in range(steps):
        lp.step()
        r = traj.sample(t[k])
        e[k] = (lp.x[0] - r[0], lp.x[4] - r[1])
    inside = inside_funnels(config, e, t)
    return rt_run.spec_figures(inside, dt), lp, float(abs(e[-1, 0]))


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('runs', nargs='+')
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--entries', default='staged,off')
    ap.add_argument('--seconds', type=float, default=600.0)
    ap.add_argument('--seeds', type=int, default=2)
    ap.add_argument('--noise', type=float, default=1e-9)
    a = ap.parse_args(args)
    print('run | entry seed | within spec, excursions (longest) | re-entries stages re-arms '
          '| final |e_q|')
    for path in a.runs:
        z = np.load(path)
        for entry in a.entries.split(','):
            for seed in range(a.seeds):
                m, lp, final = replay(a.config, z, entry, seed, a.noise, a.seconds)
                print(f'{path} | {entry} {seed} | '
                      f'{100 * m["outputs_within_spec_fraction"]:.3f} %, '
                      f'{m["output_excursions"]} ({m["longest_output_excursion_s"]:.2f} s) | '
                      f'{lp.sup.stats["reentries"]} {lp.sup.stats["entry_stages"]} '
                      f'{int(lp.sup.ctl.rearms)} | {final:.4f} rad', flush=True)


if __name__ == '__main__':
    main()

"""Replay a recorded real-time run offline, in two ways, and compare with its states.

    .venv/bin/python scripts/replay_realtime_run.py RUN.npz CONFIG [--seconds 10]

RUN.npz: a run recorded with states (`vsj_bringup.rt_run.run(..., want_states=True)` and
`save_arrays`), simulator with `hold_until_command` and `command_timing: arrival`, the
controller with CONFIG.
  (1) plant: the simulator's own period integrator (vsj_sim_ros.timing.PeriodIntegrator)
      fed with every recorded command at its recorded arrival instant, from the state where
      the brake released: reproduces the simulator's arithmetic;
  (2) closed loop: the batch (law + model, vsj_studies) from the activation state with the
      run's per-step answer delays (BatchSpec.command_delay, hold_until_command) and the
      reference as the controller held it (its first one: compared up to the replay's first
      violation or the second reference): the emulation the delay studies use.
Prints the largest state error of each over the run's published states.
"""
import argparse

import numpy as np

from vsj_bringup import rt_run
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_sim_ros.timing import PeriodIntegrator
from vsj_studies import batch

STATES = ('q', 'dq', 'theta', 'dtheta', 'theta_k', 'dtheta_k')


def plant_replay(z, dt):
    """(1): max |x - recorded| over the published states after the release."""
    stamps, x = z['state_stamp'], z['x']
    order = np.argsort(stamps, kind='stable')
    stamps, x = stamps[order], x[order]
    keep = np.r_[True, np.diff(stamps) > 0]
    stamps, x = stamps[keep], x[keep]
    t0 = stamps[0]
    k_of = np.round((stamps - t0) / dt).astype(np.int64)
    moved = np.flatnonzero(np.any(x != x[0], axis=1))
    if not len(moved):
        return float('nan'), 0
    j0 = int(moved[0]) - 1                         # last published state before the release
    timing = z['timing']
    dt_ns = round(dt * 1e9)
    # On the step grid, as the simulator takes them: k_latest dt + delay [ns].
    arrival_ns = (np.round((timing[:, 0] - t0) / dt).astype(np.int64) * dt_ns
                  + np.round(timing[:, 1] * 1e9).astype(np.int64))
    integ = PeriodIntegrator('arrival', dt_ns)
    xx = tuple(x[j0])
    ci = 0
    worst, n = 0.0, 0
    target = {int(k): i for i, k in enumerate(k_of)}
    for k in range(int(k_of[j0]), int(k_of[-1])):
        end_ns = (k + 1) * dt_ns
        while ci < len(arrival_ns) and arrival_ns[ci] < end_ns:
            integ.command(arrival_ns[ci], (timing[ci, 3], timing[ci, 4]))
            ci += 1
        xx, _ = integ.period(xx, k * dt_ns, model.TABLE_I)
        i = target.get(k + 1)
        if i is not None:
            worst = max(worst, float(np.max(np.abs(np.array(xx) - x[i]))))
            n += 1
    return worst, n


def loop_replay(z, params, dt, seconds):
    """(2): the batch with the run's answer delays; max |x - recorded| over its states."""
    seq = z['answer_delay']
    steps = min(len(seq), int(round(seconds / dt)))
    reference = rt_run.node_reference_sampler(float(z['reference_until_s']))

    res = batch.simulate(params, model.TABLE_I, reference, rate_hz=1.0 / dt,
                         duration=steps * dt, command_delay=seq[None, :steps], n=1,
                         hold_until_command=True, trace=STATES)
    sim = np.column_stack([res.trace[s][:, 0] for s in STATES])
    stamps, x = z['state_stamp'], z['x']
    k = np.round((stamps - float(z['t0_s'])) / dt).astype(np.int64)
    ok = (k >= 0) & (k < steps)
    err = np.max(np.abs(sim[k[ok]] - x[ok]), axis=1)
    loop, tau = res.first(0)
    before = k[ok] * dt < (tau if loop is not None else np.inf)
    return (float(err.max()), float(err[before].max()) if before.any() else float('nan'),
            int(ok.sum()), int(before.sum()), (loop, tau))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('run')
    ap.add_argument('config')
    ap.add_argument('--seconds', type=float, default=10.0)
    a = ap.parse_args()
    z = dict(np.load(a.run))
    dt = 1.0 / float(z['rate_hz'])
    worst, n = plant_replay(z, dt)
    print(f'(1) simulator integrator with the recorded commands: max state error '
          f'{worst:.3g} over {n} published states')
    worst, before, n, n_before, first = loop_replay(z, PPCParams.from_yaml(a.config), dt,
                                                    a.seconds)
    sig, labels = z['signals'], [str(v) for v in z['labels']]
    t = sig[:, labels.index('t')]
    obs = [(float(t[np.argmax(sig[:, labels.index(f'violated_{lp}')] > 0.5)]), lp)
           for lp in ('q', 'v_q', 'theta', 'v_theta', 'theta_k', 'v_k')
           if np.any(sig[:, labels.index(f'violated_{lp}')] > 0.5)]
    print(f'(2) batch law + model with the recorded answer delays: max state error '
          f'{before:.3g} over the {n_before} states before its first violation, {worst:.3g} '
          f'over all {n}; first violation replayed {first}, observed '
          f'{min(obs)[::-1] if obs else None}')


if __name__ == '__main__':
    main()

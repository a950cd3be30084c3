"""Entering the paper's pose from a joint at rest elsewhere by a blend of the output
references (docs/studies.md, "Entering the reference from elsewhere").

    .venv/bin/python scripts/blend_entry.py [--config config/ppc_1khz_envelope.yaml]
        [--q0 0.0,0.2,0.4,0.7,1.3,1.6] [--rates 0.5,0.2,0.1] [--runs 20] [--seeds 3]

The joint at rest at the gravity equilibrium of the nominal plant at (q0, 2.15 rad); the
reference holds (1, 2.15) rad, entered from q0 by the controller's blend
(`reference.blend_duration` at `--rates` [rad/s], quintic smoothstep, as
`supervisor.Supervisor.switch_reference` blends a new reference) or taken at once (rate 0).
1 kHz, +-24 V, 10 s, 1e-6 rad of seeded noise (10x in rad/s), the compiled engine. Printed
per (q0, rate): blend time, share held every funnel (min-max over the seeds), the loops that
broke first and when (median).
"""
import argparse
from collections import Counter

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_ppc_ros.reference import Blended, Trajectory, blend_duration
from vsj_studies import batch
from vsj_studies.montecarlo import noise_vector
from vsj_studies.scenarios import TrajectoryReference

POSE = (1.0, 2.15)      # [rad] the paper's x(0) outputs
DT = 0.01               # [s] spacing of the reference points


def entry_reference(q0, rate, duration):
    """The reference from q0 into POSE at `rate` [rad/s] (0: a step), and its blend time
    [s]: the controller's own `Blended` of the setpoint POSE, sampled every DT."""
    t = np.arange(0.0, duration + DT / 2, DT)
    setpoint = Trajectory(0.0, [0.0], [POSE])
    if rate <= 0:
        return TrajectoryReference(setpoint), 0.0
    offset = (q0 - POSE[0], 0.0)
    blend = blend_duration(offset, (rate, rate))
    entry = Blended(setpoint, 0.0, offset, blend)
    pos = np.array([entry.sample(float(ti)) for ti in t])
    return TrajectoryReference(Trajectory(0.0, t, pos)), blend


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--q0', default='0.0,0.2,0.4,0.7,1.3,1.6')
    ap.add_argument('--rates', default='0,0.5,0.2,0.1')
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--seeds', type=int, default=3)
    a = ap.parse_args(args)
    ppc = PPCParams.from_yaml(a.config)
    plant = batch.model.TABLE_I
    print(f'# {a.config}: at rest at q0, entering ({POSE[0]:g}, {POSE[1]:g}) rad; 1 kHz, '
          f'+-24 V, 10 s, 1e-6 rad; {a.runs} runs x {a.seeds} seeds')
    with batch.using_engine('kernel'):
        for q0 in (float(v) for v in a.q0.split(',')):
            x0, _ = batch.model.gravity_equilibrium(np.array([q0]), np.array([POSE[1]]), plant)
            for rate in (float(v) for v in a.rates.split(',')):
                ref, blend = entry_reference(q0, rate, 10.0)
                held, firsts, times = [], Counter(), []
                for seed in range(a.seeds):
                    res = batch.simulate(ppc, plant, ref, rate_hz=1000.0, duration=10.0,
                                         x0=np.repeat(x0, a.runs, axis=0), n=a.runs,
                                         voltage_limit=24.0, noise_std=noise_vector(1e-6),
                                         noise_seed=seed, workers=2, early_stop=True)
                    held.append(float(np.mean(res.ok)))
                    for i in range(res.n):
                        loop, tau = res.first(i)
                        if loop is not None:
                            firsts[loop] += 1
                            times.append(tau)
                when = f'{np.median(times):.2f} s' if times else '-'
                print(f'q0 {q0:4.2f} rad  rate {rate:4.2f} rad/s  blend {blend:5.2f} s  held '
                      f'{100 * np.mean(held):5.1f} % ({100 * min(held):.0f}-{100 * max(held):.0f})'
                      f'  first broken {dict(firsts)} at {when} (median)', flush=True)


if __name__ == '__main__':
    main()

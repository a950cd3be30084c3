"""Ride through one host stall: do the output funnels keep their Table II bounds when the
controller's commands stop for D ms? (docs/studies.md, "Riding through one stall")

    .venv/bin/python scripts/stall_ride_through.py [--configs config/ppc_1khz_envelope.yaml
        config/ppc_1khz.yaml] [--runs 100] [--stalls 0,1,2,5,10,20]

Each run: 1 kHz, +-24 V, 10 s, no early stop, the compiled engine, the config's own
`on_violation`. Every command arrives 0.5 ms after its state (the recorded p50 of
docs/studies.md, "The reference envelope and the joint Monte Carlo") except during one stall
of D ms at a time drawn uniformly in [1, 9] s per run: the D commands computed from the
states of those periods never arrive (`inf`, the delay model's lost commands), so the plant
keeps the last voltage it received for D + 0.5 ms, and the first state after the stall is
answered as usual. The law sees every state at its own stamp, so after a stall it acts on
the elapsed time (funnels, filter, integral), not on one period.

Conditions: the paper's reference on the nominal plant from the paper's x(0), and references
of the verification seed over the default envelope on +-20 % plants from rest
(`envelope_mc.draws`); sensing exact + 1e-6 rad (10x in rad/s) or 14-bit encoders with
differenced velocities. Printed per config x condition x sensing x D: the share of runs in
which both output errors on the TRUE state stayed within the specified Table II funnels
rho(t) for the whole run (and, for D > 0, among the runs that did so without a stall), the
share without any violation, and the worst |e_q| / rho_q over the runs after 1 s.
"""
import argparse

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.envelope_mc import corner_fields, draws, shipped_delay_model
from vsj_studies.random_refs import VERIFICATION_SEED

from recovery_study import spec_funnel

RATE = 1000.0       # [Hz]
DURATION = 10.0     # [s]
BASE_DELAY = 0.5e-3  # [s]
STALL_WINDOW = (1.0, 9.0)   # [s] the stall starts in this window


def stall_delays(n, stall_ms, seed):
    """(n, steps) command delays [s]: BASE_DELAY, and inf for stall_ms periods from a
    uniformly drawn step per run; and the start steps."""
    steps = int(round(DURATION * RATE))
    d = np.full((n, steps), BASE_DELAY)
    rng = np.random.default_rng([int(seed), 23, int(stall_ms)])
    start = rng.integers(int(STALL_WINDOW[0] * RATE), int(STALL_WINDOW[1] * RATE), n)
    periods = int(round(stall_ms * 1e-3 * RATE))
    for i, k in enumerate(start):
        d[i, k:k + periods] = np.inf
    return d, start


def measure(ppc, plant, reference, x0, n, fields, delays):
    extra = {} if x0 is None else {'x0': x0}
    res = batch.simulate(ppc, plant, reference, rate_hz=RATE, duration=DURATION, n=n,
                         voltage_limit=24.0, noise_seed=VERIFICATION_SEED,
                         late_seed=VERIFICATION_SEED, workers=2, early_stop=False,
                         trace=('e_q_true', 'e_theta_k_true'), command_delay=delays,
                         **fields, **extra)
    t = np.arange(res.trace['e_q_true'].shape[0]) / RATE
    rq, rk = spec_funnel(ppc, 'q', t)[:, None], spec_funnel(ppc, 'theta_k', t)[:, None]
    eq, ek = np.abs(res.trace['e_q_true']), np.abs(res.trace['e_theta_k_true'])
    inside = np.all((eq <= rq) & (ek <= rk), axis=0)
    worst = float(np.max((eq / rq)[t >= 1.0]))
    return inside, np.asarray(res.ok, dtype=bool), worst


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--configs', nargs='+',
                    default=['config/ppc_1khz_envelope.yaml', 'config/ppc_1khz.yaml'])
    ap.add_argument('--runs', type=int, default=100)
    ap.add_argument('--stalls', default='0,1,2,5,10,20', help='stall lengths [ms]')
    a = ap.parse_args(args)
    stalls = [int(s) for s in a.stalls.split(',')]
    refs, plants, x0 = draws(a.runs, VERIFICATION_SEED, None, 0.2, DURATION)
    conditions = (('paper ref., nominal', batch.model.TABLE_I, batch.References.paper(), None),
                  ('envelope refs, +-20 %', plants, refs, x0))
    model = shipped_delay_model()
    print(f'# one stall of D ms per run in [1, 9] s, commands otherwise {1e3 * BASE_DELAY:g} ms '
          f'late; {a.runs} runs per row; 1 kHz, +-24 V, {DURATION:g} s')
    print(f'{"config":30s} {"condition":22s} {"sensing":7s} {"D":>5s} {"outputs in spec":>16s} '
          f'{"of those w/o stall":>19s} {"no violation":>13s} {"worst e_q/rho_q":>16s}')
    with batch.using_engine('kernel'):
        for config in a.configs:
            ppc = PPCParams.from_yaml(config)
            for name, plant, reference, start in conditions:
                for sensing in ('exact', 'enc14'):
                    fields, _ = corner_fields('model', sensing, a.runs, VERIFICATION_SEED,
                                              2.5e-3, model, 1e-6, 14)
                    fields.pop('command_delay')
                    base = None
                    for d in stalls:
                        delays, _ = stall_delays(a.runs, d, VERIFICATION_SEED)
                        inside, ok, worst = measure(ppc, plant, reference, start, a.runs,
                                                    fields, delays)
                        if base is None:
                            base = inside
                        kept = (f'{100 * np.mean(inside[base]):.1f} %' if d and base.any()
                                else '-')
                        print(f'{config:30s} {name:22s} {sensing:7s} {d:3d}ms '
                              f'{100 * np.mean(inside):15.1f}% {kept:>19s} '
                              f'{100 * np.mean(ok):12.1f}% {worst:16.2f}', flush=True)


if __name__ == '__main__':
    main()

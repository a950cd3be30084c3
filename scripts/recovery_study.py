"""What the violation policies make of the runs that break: time within the specified output
funnels (docs/studies.md, "Recovering from a broken funnel").

    .venv/bin/python scripts/recovery_study.py [--config config/ppc_1khz_envelope.yaml]
        [--runs 200] [--policies continue,rearm,recover]

Two conditions of the joint Monte Carlo's recorded-delay x 14-bit-encoder corner (the one
that breaks most, `scripts/stall_mechanism.py`): the paper's reference on the nominal
plant from the paper's x(0), and references of the verification seed over the config's
envelope on +-20 % plants from rest (`envelope_mc.run`'s draws). 1 kHz, +-24 V, 10 s, no
early stop, the compiled engine. Per policy (`on_violation`): share of runs with no
violation, share with an output (q or theta_k) violated, the share of time both output
errors on the TRUE state are within the specified Table II funnels rho(t) from t = 0 (all
runs, and its minimum over the runs), and max |e_q| on the true state after 1 s.
"""
import argparse
import dataclasses

import numpy as np

from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.equations import performance
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.envelope_mc import corner_fields, draws, shipped_delay_model
from vsj_studies.random_refs import VERIFICATION_SEED

RATE = 1000.0       # [Hz]
DURATION = 10.0     # [s]


def spec_funnel(ppc, loop, t):
    """rho(t) of eq (2) with the configured constants of an output loop [rad]."""
    lp = ppc.loops[loop]
    return performance(t, lp.rho_0, lp.rho_inf, lp.l)


def measure(ppc, plant, reference, x0, n, fields):
    if x0 is not None:
        fields = dict(fields, x0=x0)
    res = batch.simulate(ppc, plant, reference, rate_hz=RATE, duration=DURATION, n=n,
                         voltage_limit=24.0, noise_seed=VERIFICATION_SEED,
                         late_seed=VERIFICATION_SEED, workers=2, early_stop=False,
                         trace=('e_q_true', 'e_theta_k_true'), **fields)
    t = np.arange(res.trace['e_q_true'].shape[0]) / RATE
    eq, ek = np.abs(res.trace['e_q_true']), np.abs(res.trace['e_theta_k_true'])
    inside = (eq <= spec_funnel(ppc, 'q', t)[:, None]) & (ek <= spec_funnel(ppc, 'theta_k',
                                                                            t)[:, None])
    out_broken = (res.violations['q'] > 0) | (res.violations['theta_k'] > 0)
    return {'held': float(np.mean(res.ok)), 'output_violated': float(np.mean(out_broken)),
            'within_spec': float(inside.mean()), 'within_spec_min': float(inside.mean(0).min()),
            'max_e_q_after_1s': float(eq[t >= 1.0].max())}


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--runs', type=int, default=200)
    ap.add_argument('--policies', default='continue,rearm,recover')
    a = ap.parse_args(args)
    base = PPCParams.from_yaml(a.config)
    model = shipped_delay_model()
    fields, _ = corner_fields('model', 'enc14', a.runs, VERIFICATION_SEED, 2.5e-3, model,
                              1e-6, 14)
    envelope = Envelope.from_params(load_params_file(a.config, 'vsj_ppc'))
    refs, plants, x0 = draws(a.runs, VERIFICATION_SEED, envelope, 0.2, DURATION)
    conditions = (('paper reference, nominal plant', batch.model.TABLE_I,
                   batch.References.paper(), None),
                  ('envelope references, +-20 % plants', plants, refs, x0))
    print(f'# {a.config}: recorded delays x 14-bit encoders, {a.runs} runs per row, 1 kHz, '
          f'+-24 V, {DURATION:g} s, no early stop')
    print(f'{"condition":36s} {"on_violation":12s} {"held":>6s} {"output broken":>13s} '
          f'{"within spec":>12s} {"worst run":>9s} {"max |e_q| > 1 s":>15s}')
    with batch.using_engine('kernel'):
        for name, plant, reference, x0 in conditions:
            for policy in a.policies.split(','):
                ppc = dataclasses.replace(base, on_violation=policy)
                m = measure(ppc, plant, reference, x0, a.runs, fields)
                print(f'{name:36s} {policy:12s} {100 * m["held"]:5.1f}% '
                      f'{100 * m["output_violated"]:12.1f}% {100 * m["within_spec"]:11.3f}% '
                      f'{100 * m["within_spec_min"]:8.2f}% {m["max_e_q_after_1s"]:12.4f} rad',
                      flush=True)


if __name__ == '__main__':
    main()

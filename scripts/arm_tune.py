"""Per-joint gains for the two-joint arm under decentralized PPC (issue 24): a differential
evolution over both joints' loops at once, on the arm in the batch.

    .venv/bin/python scripts/arm_tune.py [--start config/ppc_1khz_envelope.yaml]
        [--out runs/arm_tune.yaml] [--popsize 32] [--maxiter 30] [--seed 1]
        [--payloads 0,0.1,0.2] [--duration 10]

Each joint's law is searched in `tune_space.Space` (the quantities and boxes of vsj-tune;
the integral extension's k_I and the sensing policies of --start carried, not searched), both
joints from --start's gains (a one-joint params file, or an arm config with joints: 2 and
joint_<i>.*). --delays-ms runs every payload under each constant command delay, and
--encoder-bits b once more with b-bit encoders and differenced velocities. A candidate is scored as vsj-tune scores one (`tune.run_scores`
per joint row, the arm's the worse of its two joints, `tune.candidate_score` over the
scenarios): the arm's default reference (`scenarios.PAPER_ARM_REFERENCE`) from rest at the
gravity equilibrium of q = (1.0, 0.5) rad for each payload of --payloads [kg], the nominal
links and motors, 1 kHz, +-24 V, exact sensing, early stop at the first violation, the numpy
engine. Writes OUT, a vsj-ppc params file with joints: 2 (joint_<i>.<loop>.<field>, the policies
shared, docs/ppc.md "N joints"), and prints the best score per generation; a score <= 1
meets every funnel on every scenario with the margins of vsj-tune.
"""
import argparse
import dataclasses

import numpy as np
from scipy.optimize import differential_evolution

from vsj_msgs_py.spec import load_params_file, write_params_file
from vsj_ppc_ros import schema
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import arm
from vsj_studies import batch
from vsj_studies.controllers import stack_ppc, subset_ppc, values
from vsj_studies.tune import candidate_score, run_scores
from vsj_studies.tune_space import SENSING_POLICIES, Space

RATE = 1000.0       # [Hz]
VLIM = 24.0         # [V]


def joint_rows(p1, p2, per_candidate):
    """PPCParams of the joint rows of P candidates x `per_candidate` arms from each joint's
    PPCParams with (P,) fields: arm b = c per_candidate + s, row 2 b + j (batch layout)."""
    count = max(np.size(v) for p in (p1, p2) for v in values(p))
    return stack_ppc([subset_ppc(p, c) for c in range(count) for _ in range(per_candidate)
                      for p in (p1, p2)])


def scenarios(payloads, candidates):
    """Plant, x(0) of `candidates` x len(payloads) arms (payload fastest)."""
    plant = arm.ArmParams(payload_mass=np.tile(np.asarray(payloads, float), candidates))
    x0 = arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q, arm.ARM_INITIAL_THETA_K, plant)[0]
    return plant, x0


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--start', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--out', default='runs/arm_tune.yaml')
    ap.add_argument('--popsize', type=int, default=32)
    ap.add_argument('--maxiter', type=int, default=30)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--scale', type=float, default=0.3, help='initial box half-width x2')
    ap.add_argument('--payloads', default='0,0.1,0.2', help='[kg], comma list')
    ap.add_argument('--duration', type=float, default=10.0, help='[s]')
    ap.add_argument('--delays-ms', default='0',
                    help='constant command delays [ms], comma list: every payload is run '
                         'with each')
    ap.add_argument('--encoder-bits', type=int, default=0,
                    help='also run every payload with b-bit encoders and differenced '
                         'velocities, no delay (0: not)')
    a = ap.parse_args(args)
    mapping = load_params_file(a.start, 'vsj_ppc')
    starts = PPCParams.joints_from_mapping(mapping, int(mapping.get('joints', 1)))
    starts = [dataclasses.replace(p, on_violation='continue') for p in starts * 2][:2]
    start = starts[0]
    policies = {k: getattr(start, k) for k in SENSING_POLICIES}
    gains = ('rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa')
    space = Space(base={k: [getattr(lp, f) for f in gains] for k, lp in start.loops.items()},
                  rate_hz=RATE, policies=policies)
    d = space.n
    z_start = np.concatenate([space.encode({k: [getattr(lp, f) for f in gains]
                                            for k, lp in p.loops.items()}) for p in starts])
    delays = [float(v) * 1e-3 for v in a.delays_ms.split(',')]
    payloads = [float(v) for v in a.payloads.split(',')]
    s = len(payloads)
    best = {'f': np.inf, 'z': None}

    def params(z):
        return [dataclasses.replace(space.params(z[j * d:(j + 1) * d], VLIM),
                                    on_violation='continue') for j in range(2)]

    def objective(zs):
        zs = np.atleast_2d(zs)
        if zs.shape[0] != 2 * d:
            zs = zs.T
        p_count = zs.shape[1]
        p1, p2 = params(zs)
        conditions = [dict(command_delay=np.tile(np.repeat(delays, s), p_count))]
        if a.encoder_bits:
            conditions.append(dict(encoder_resolution=[2 * np.pi / 2 ** a.encoder_bits] * 3,
                                   velocity_source='difference'))
        scores = []
        for c in conditions:
            m = s * len(delays) if 'command_delay' in c else s
            plant, x0 = scenarios(payloads * (m // s), p_count)
            res = batch.simulate(joint_rows(p1, p2, m), plant, rate_hz=RATE,
                                 duration=a.duration, x0=x0, voltage_limit=VLIM,
                                 early_stop=True, n=p_count * m, engine='numpy', **c)
            scores.append(run_scores(res, a.duration).reshape(-1, 2).max(axis=1)
                          .reshape(p_count, m))
        f = candidate_score(np.concatenate(scores, axis=1))
        i = int(np.argmin(f))
        if f[i] < best['f']:
            best['f'], best['z'] = float(f[i]), zs[:, i].copy()
        return f

    def callback(intermediate_result):
        print(f'generation best {best["f"]:.4f}', flush=True)

    rng = np.random.default_rng(a.seed)
    init = np.clip(z_start[None, :] + (rng.random((a.popsize, 2 * d)) - 0.5) * a.scale,
                   0.0, 1.0)
    init[0] = z_start
    print(f'start score {objective(init[:1].T)[0]:.4f}', flush=True)
    differential_evolution(objective, [(0.0, 1.0)] * (2 * d), maxiter=a.maxiter, tol=0.0,
                           atol=0.0, mutation=(0.5, 1.0), recombination=0.7, polish=False,
                           updating='deferred', vectorized=True, rng=a.seed, init=init,
                           callback=callback)
    joints = [dataclasses.replace(p, on_violation=mapping.get('on_violation', 'continue'))
              for p in params(best['z'])]
    values = {'joints': 2}
    for i, p in enumerate(joints, start=1):
        flat = p.to_flat_dict()
        values.update({f'{schema.joint_prefix(i, 2)}{k}': v for k, v in flat.items()
                       if k.split('.')[0] in p.loops})
    values.update({k: v for k, v in joints[0].to_flat_dict().items()
                   if k.split('.')[0] not in joints[0].loops})
    write_params_file(a.out, 'vsj_ppc', values,
                      f'two-joint arm: scripts/arm_tune.py from {a.start}, best score '
                      f'{best["f"]:.4f}')
    print(f'written: {a.out}')
    print(f'best score {best["f"]:.4f}')


if __name__ == '__main__':
    main()

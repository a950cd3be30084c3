"""The arm's Monte Carlo over references it was not tuned on (issue 24): per joint a random
reference over the config's envelope, links, payload and motors drawn as in
scripts/arm_coupling.py (docs/studies.md, "Per-joint gains for the arm").

    .venv/bin/python scripts/arm_envelope_mc.py [--config config/ppc_arm_2dof.yaml]
        [--runs 1000] [--noise 1e-9] [--seeds 2] [--chunk 250] [--start mixed|paper]
        [--references envelope,default] [--q-range J:LO,HI ...] [--rates J:F ...]

Arm b: joint 1 follows member b of `random_references(runs, seed=VERIFICATION_SEED)` over
joint 1's `joint_1.reference_envelope.*` of the config, joint 2 member b of the same
generator on the next seed over joint 2's (two independent draws); each link's m,
l, lc, I within +-20 %, payload U[0, 0.2] kg, each joint's motors within +-20 %
(`arm_coupling.draw_arms`); the arm starts at rest at the gravity equilibrium of its own
links and motors at its references' first points. 1 kHz, +-24 V, 10 s, exact sensing with
seeded noise (--noise [rad], 10x in rad/s; --seeds noise streams, the same arms), the numpy
engine. Printed per noise seed: the share of arms that held all eight funnels (95 % Wilson
interval), the joint and loop that broke first; then the same arms on the default arm
reference from the default pose, the control of what the references add. The generator's
"paper pose" of joint j is joint j's pose of the arm reference, (1.0, 2.15) and (0.5, 2.15)
rad (arm.ARM_INITIAL_Q); --start paper puts every reference's first point there.
"""
import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arm_coupling import DURATION, RATE, VLIM, draw_arms, simulate_arms, stacked  # noqa: E402

from vsj_msgs_py.spec import load_params_file  # noqa: E402
from vsj_ppc_ros.envelope import Envelope  # noqa: E402
from vsj_ppc_ros.law import PPCParams  # noqa: E402
from vsj_ppc_ros.schema import joint_prefix  # noqa: E402
from vsj_sim_ros import arm  # noqa: E402
from vsj_studies.envelope_mc import wilson  # noqa: E402
from vsj_studies.plants import subset_plant  # noqa: E402
from vsj_studies.random_refs import VERIFICATION_SEED, random_references  # noqa: E402
from vsj_studies.scenarios import ArmReference  # noqa: E402

def report(label, held, broken):
    k, n = int(np.sum(held)), len(held)
    lo, hi = wilson(k, n)
    firsts = Counter((j, lp) for j, lp, _ in broken)
    first = '' if not firsts else '; first broken ' + ', '.join(
        f'joint {j} {lp} x{c}' for (j, lp), c in firsts.most_common())
    print(f'{label:34s} {k:5d} of {n:5d} = {100 * k / n:5.1f} % ({100 * lo:.1f}-{100 * hi:.1f})'
          f'{first}', flush=True)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_arm_2dof.yaml',
                    help='vsj-ppc params file with joints: 2')
    ap.add_argument('--runs', type=int, default=1000)
    ap.add_argument('--noise', type=float, default=1e-9, help='[rad]')
    ap.add_argument('--seeds', type=int, default=2, help='noise streams over the same arms')
    ap.add_argument('--chunk', type=int, default=250, help='arms per batch')
    ap.add_argument('--start', choices=('mixed', 'paper'), default='mixed')
    ap.add_argument('--references', default='envelope,default',
                    help='comma list of envelope (the random references), default (the arm '
                         'reference)')
    ap.add_argument('--q-range', action='append', default=[], metavar='J:LO,HI',
                    help="replace joint J's reference_envelope.q_range [rad], e.g. 2:0.0,1.0")
    ap.add_argument('--rates', action='append', default=[], metavar='J:F',
                    help="scale joint J's four derivative bounds by F, e.g. 2:0.5")
    a = ap.parse_args(args)
    values = load_params_file(a.config, 'vsj_ppc')
    joints = PPCParams.joints_from_mapping(values, 2)
    envs = [Envelope.from_params(values, joint_prefix(j, 2)) for j in (1, 2)]
    for item in a.q_range:
        j, rng = item.split(':')
        envs[int(j) - 1] = envs[int(j) - 1].scaled(
            q_range=tuple(float(v) for v in rng.split(',')))
    for item in a.rates:
        j, f = item.split(':')
        envs[int(j) - 1] = envs[int(j) - 1].scaled(
            **{b: float(f) for b in ('dq_max', 'ddq_max', 'dtheta_k_max', 'ddtheta_k_max')})
    plants, motors = draw_arms(a.runs, motors=True)
    every = stacked(plants, motors)
    # Each joint's "paper pose" of the generator is its own pose of the arm reference.
    refs = [random_references(a.runs, seed=VERIFICATION_SEED + j, envelope=envs[j],
                              duration=DURATION, start_mode=a.start,
                              paper_start=(arm.ARM_INITIAL_Q[j], arm.ARM_INITIAL_THETA_K))
            for j in range(2)]
    print(f'# {a.config}; {a.runs} arms, {RATE:g} Hz, +-{VLIM:g} V, {DURATION:g} s, noise '
          f'{a.noise:g} rad; q_d ranges {envs[0].q_range} / {envs[1].q_range} rad, |dq_d| '
          f'{envs[0].dq_max:g} / {envs[1].dq_max:g} rad/s; starts {a.start}')
    kinds = [k.strip() for k in a.references.split(',')]
    for seed in range(a.seeds):
        for label, use_refs in (('envelope references', True), ('default arm reference', False)):
            if ('envelope' if use_refs else 'default') not in kinds:
                continue
            held, broken = [], []
            for lo in range(0, a.runs, a.chunk):
                idx = np.arange(lo, min(a.runs, lo + a.chunk))
                plant = subset_plant(every, np.stack([2 * idx, 2 * idx + 1], -1).ravel())
                if use_refs:
                    jr = [r.subset(idx) for r in refs]
                    reference = ArmReference(jr)
                    q0 = np.stack([r.start[:, 0] for r in jr], axis=-1)       # (B, 2)
                    tk0 = np.stack([r.start[:, 1] for r in jr], axis=-1)
                else:
                    reference = None
                    q0 = np.broadcast_to(arm.ARM_INITIAL_Q, (len(idx), 2))
                    tk0 = arm.ARM_INITIAL_THETA_K
                x0 = arm.arm_gravity_equilibrium(q0, tk0, plant)[0]
                h, br = simulate_arms(joints, plant, len(idx), x0, a.noise, 100 + seed, reference)
                held.append(h)
                broken += br
            report(f'{label}, noise seed {seed}', np.concatenate(held), broken)


if __name__ == '__main__':
    main()

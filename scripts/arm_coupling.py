"""Where the decentralized design stops holding the arm: the coupling study and the link
Monte Carlo of issue 24 (docs/studies.md, "The arm: coupling and Monte Carlo").

    .venv/bin/python scripts/arm_coupling.py [--config config/ppc_arm_2dof.yaml]
        [--runs 200] [--seeds 4] [--noise 1e-9] [--motors | --no-motors]

Each joint's law the gains of the arm config (`joint_<i>.*` of vsj-ppc with joints: 2), 1 kHz, +-24 V, 10 s, the
arm's default reference (`scenarios.PAPER_ARM_REFERENCE`), every arm from rest at the
gravity equilibrium of q = (1.0, 0.5) rad, theta_k = 2.15 rad of its own links (so the
start is not what is varied), exact sensing with seeded noise (--noise [rad], 10x in rad/s,
--seeds arms per cell), the numpy engine (the kernel does not run the arm). Printed:

  * payload sweep: the share of arms held, and the joint and loop that broke first (the
    earliest time), as the tip payload grows;
  * link-2 inertia sweep: the same as I_2 (about its centre of mass) is scaled;
  * the Monte Carlo: --runs arms, each link's m, l, lc, I drawn uniformly within +-20 %
    (lc kept below l), payload U[0, 0.2] kg; with --motors (the default) each arm's motors
    too, per joint, by the one-joint Monte Carlo's draw (`plants.perturbed_plants`: every
    Table I entry but Delta and n within +-20 %, the stops kept; one draw per joint per
    arm, seeded apart from the links' so --no-motors gives the same links with Table I
    motors).
"""
import argparse
from collections import Counter

import numpy as np

from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import arm
from vsj_studies import batch
from vsj_studies.envelope_mc import wilson
from vsj_studies.montecarlo import noise_vector
from vsj_studies.plants import perturbed_plants

RATE = 1000.0       # [Hz]
VLIM = 24.0         # [V]
DURATION = 10.0     # [s]
PAYLOADS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)      # [kg]
I2_SCALES = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
SPREAD = 0.2
PAYLOAD_MAX = 0.2    # [kg] of the Monte Carlo
MOTOR_SEEDS = (241, 242)     # perturbed_plants seeds of joint 1's and joint 2's motors


def stacked(plants, motors=None):
    """One ArmParams with (B,) link fields from B ArmParams; motors: per joint a VSAParams
    of (B,) fields (None: Table I's)."""
    fields = ('m', 'l', 'lc', 'I', 'C')
    return arm.ArmParams(**{f: tuple(np.array([getattr(p, f)[j] for p in plants])
                                     for j in range(2)) for f in fields},
                         payload_mass=np.array([p.payload_mass for p in plants]),
                         motors=motors)


def draw_arms(runs, motors=True, base=arm.ARM_DEFAULT):
    """The Monte Carlo's arms (module docstring): a list of `runs` ArmParams (links and
    payload drawn) and, with `motors`, per joint a VSAParams of (runs,) fields (else None)."""
    rng = np.random.default_rng(24)
    plants = []
    for _ in range(runs):
        draw = {f: tuple(v * (1.0 + SPREAD * rng.uniform(-1.0, 1.0)) for v in getattr(base, f))
                for f in ('m', 'l', 'I')}
        draw['lc'] = tuple(min(v * (1.0 + SPREAD * rng.uniform(-1.0, 1.0)), 0.95 * l)
                           for v, l in zip(base.lc, draw['l']))
        plants.append(base.replace(payload_mass=rng.uniform(0.0, PAYLOAD_MAX), **draw))
    return plants, (tuple(perturbed_plants(runs, SPREAD, seed)[0] for seed in MOTOR_SEEDS)
                    if motors else None)


def simulate_arms(joints, plant, arms, x0, noise, seed, reference=None, rate=RATE,
                  **fields):
    """`arms` arms of the stacked `plant` from x0 under the joints' gains, on `reference`
    (default the arm reference), DURATION at `rate`, +-VLIM, stopped at the first violation;
    fields: further BatchSpec fields (command_delay, encoder_resolution, ...). Returns
    (held (arms,) bool, [(joint, loop, t [s]) of the first break of each broken arm])."""
    res = batch.simulate(batch.arm_ppc(joints, arms=arms), plant, reference,
                         rate_hz=rate, duration=DURATION, x0=x0,
                         voltage_limit=VLIM, early_stop=True, n=arms,
                         noise_std=noise_vector(noise) if noise else None,
                         noise_seed=seed, engine='numpy', **fields)
    summaries = [res.arm_summary(b) for b in range(res.arms)]
    broken = [(s['first_broken_joint'], s['first_broken_loop'], s['first_broken_t_s'])
              for s in summaries if not s['held']]
    return np.asarray(res.arm_ok, dtype=bool), broken


def run(joints, plants, noise, seed, motors=None, rate=RATE, **fields):
    """Every arm from rest at the gravity equilibrium of its own links and motors; fields:
    further BatchSpec fields (command_delay, encoder_resolution, ...)."""
    plant = stacked(plants, motors)
    x0 = arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q, arm.ARM_INITIAL_THETA_K, plant)[0]
    held, broken = simulate_arms(joints, plant, len(plants), x0, noise, seed, rate=rate,
                                 **fields)
    return held, Counter((j, lp) for j, lp, _ in broken), [t for _, _, t in broken]


def line(label, ok, firsts, times):
    lo, hi = wilson(int(np.sum(ok)), len(ok))
    first = '' if not firsts else (
        f'; first broken {", ".join(f"joint {j} {l} x{c}" for (j, l), c in firsts.items())}'
        f', earliest {min(times):.3f} s')
    print(f'{label:28s} held {100 * np.mean(ok):5.1f} % ({100 * lo:.0f}-{100 * hi:.0f}){first}',
          flush=True)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_arm_2dof.yaml',
                    help='vsj-ppc params file with joints: 2')
    ap.add_argument('--runs', type=int, default=200)
    ap.add_argument('--seeds', type=int, default=4)
    ap.add_argument('--noise', type=float, default=1e-9, help='[rad]')
    ap.add_argument('--motors', action=argparse.BooleanOptionalAction, default=True,
                    help="Monte Carlo: draw each arm's motors too (--no-motors: links only)")
    a = ap.parse_args(args)
    joints = PPCParams.joints_from_mapping(load_params_file(a.config, 'vsj_ppc'), 2)
    base = arm.ARM_DEFAULT
    print(f'# {a.config}; {RATE:g} Hz, +-{VLIM:g} V, {DURATION:g} s, '
          f'noise {a.noise:g} rad, {a.seeds} arms per sweep cell')
    for p in PAYLOADS:
        line(f'payload {p:g} kg', *run(joints, [base.replace(payload_mass=p)] * a.seeds,
                                        a.noise, 1))
    for s in I2_SCALES:
        plant = base.replace(I=(base.I[0], base.I[1] * s))
        line(f'I_2 x {s:g} ({base.I[1] * s:.4g} kg m^2)',
             *run(joints, [plant] * a.seeds, a.noise, 2))
    plants, motors = draw_arms(a.runs, a.motors)
    line(f'Monte Carlo, {a.runs} arms' + (', motors' if a.motors else ''),
         *run(joints, plants, a.noise, 3, motors))


if __name__ == '__main__':
    main()

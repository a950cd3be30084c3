"""The two-joint arm under decentralized PPC (issue 24): does each joint hold its funnels?

    .venv/bin/python scripts/arm_check.py --config config/ppc_1khz_envelope.yaml
        [--config2 C2] [--rate 1000] [--payload 0.0] [--runs N --noise 1e-9] [--duration 10]

ROS-free, the batch's numpy engine (`batch.simulate` with an arm.ArmParams plant): joint 1
follows the paper's reference, joint 2 the paper's q_d - 0.5 rad with its theta_k_d
(`scenarios.PAPER_ARM_REFERENCE`), from rest at q = (1.0, 0.5) rad, theta_k = 2.15 rad
(arm.ARM_INITIAL_STATE); config/arm_2dof.yaml's links (arm.py's defaults) with `--payload`
[kg] at the tip; each joint's law the gains of --config (--config2 for joint 2), +-24 V, the
configs' violation policy, no early stop. Prints per joint: held, or the first broken loop
and its time; the worst |e|/rho of q and theta_k; max |u_m|, |u_k| applied. With --runs N:
N arms under seeded Gaussian sensor noise (--noise [rad] on the angles, 10x that [rad/s] on
the velocities, one stream per joint row), per joint the share held and the spread.
"""
import argparse
import collections
import sys

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.montecarlo import noise_vector


def joint_line(res, rows):
    """One joint's verdict over the runs `rows` (joint rows of the batch)."""
    held = res.ok[rows]
    firsts = [res.first(int(i)) for i in rows]
    broken = [(loop, t) for loop, t in firsts if loop is not None]
    q, tk = res.max_ratio['q'][rows], res.max_ratio['theta_k'][rows]
    u = res.max_abs_u[rows]
    if len(rows) == 1:
        verdict = ('held' if held[0] else 'diverged' if not broken else
                   f'broken: {broken[0][0]} at {broken[0][1]:.4f} s')
        return (f'{verdict}; worst |e|/rho q {q[0]:.4f}, theta_k {tk[0]:.4f}; '
                f'max |u_m| {u[0, 0]:.2f} V, |u_k| {u[0, 1]:.2f} V')
    loops = collections.Counter(loop for loop, _ in broken)
    first = (f'; first broken {dict(loops)}, earliest {min(t for _, t in broken):.4f} s, '
             f'latest {max(t for _, t in broken):.4f} s' if broken else '')
    return (f'held in {int(held.sum())} of {len(rows)}{first}; worst |e|/rho q '
            f'{np.median(q):.3f} median / {q.max():.3f} max, theta_k {np.median(tk):.3f} / '
            f'{tk.max():.3f}; max |u_m| {u[:, 0].max():.2f} V, |u_k| {u[:, 1].max():.2f} V')


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True, help='PPC gains of joint 1 (and 2)')
    ap.add_argument('--config2', help='PPC gains of joint 2 (default: --config)')
    ap.add_argument('--rate', type=float, default=1000.0, help='[Hz]')
    ap.add_argument('--payload', type=float, default=0.0, help='[kg] at the tip')
    ap.add_argument('--runs', type=int, default=1, help='arms, each with its own noise')
    ap.add_argument('--noise', type=float, default=0.0,
                    help='sensor noise std [rad] (10x on velocities [rad/s])')
    ap.add_argument('--duration', type=float, default=10.0, help='[s]')
    ap.add_argument('--voltage-limit', type=float, default=24.0, help='[V], law and motors')
    a = ap.parse_args(args)
    joints = [PPCParams.from_yaml(a.config), PPCParams.from_yaml(a.config2 or a.config)]
    try:
        ppc = batch.arm_ppc(joints, arms=a.runs)
    except ValueError as exc:        # the policies (on_violation, velocity_filter, ...)
        print(f'arm_check: {exc}', file=sys.stderr)
        return 2
    res = batch.simulate(ppc, batch.ArmParams(payload_mass=a.payload), rate_hz=a.rate,
                         duration=a.duration, voltage_limit=a.voltage_limit,
                         noise_std=noise_vector(a.noise) if a.noise else None, n=a.runs)
    arms = [res.arm_summary(b) for b in range(res.arms)]
    print(f'arm, joint 1 {a.config}, joint 2 {a.config2 or a.config}; {a.rate:g} Hz, '
          f'+-{a.voltage_limit:g} V, payload {a.payload:g} kg, {a.duration:g} s'
          + (f', {a.runs} runs, noise {a.noise:g} rad' if a.runs > 1 or a.noise else ''))
    if a.runs == 1:
        s = arms[0]
        print('arm: ' + ('held' if s['held'] else
                         f'broken, first joint {s["first_broken_joint"]} '
                         f'{s["first_broken_loop"]} at {s["first_broken_t_s"]:.4f} s'))
    else:
        who = collections.Counter(s['first_broken_joint'] for s in arms if not s['held'])
        print(f'arms held: {int(res.arm_ok.sum())} of {res.arms}; first broken joint: '
              f'{dict(who)}')
    for j in range(2):
        print(f'joint {j + 1}: ' + joint_line(res, np.arange(j, res.n, 2)))
    return 0


if __name__ == '__main__':
    sys.exit(main())

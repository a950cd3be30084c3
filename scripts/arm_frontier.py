"""The arm's rate, delay and sensing frontier under decentralized PPC (issue 24; docs/studies.md,
"Per-joint gains for the arm").

    .venv/bin/python scripts/arm_frontier.py [--config config/ppc_arm_2dof.yaml] [--arms 8]

The gains of the arm config (joint_<i>.*), the default arm reference, 10 s, +-24 V, arms
from rest at the gravity equilibrium of their own links, payloads spread evenly over
[0, 0.2] kg, the numpy engine. One condition varied per row from the base (1 kHz, no command
delay, exact sensing with 1e-9 rad of seeded noise): the control rate (the same gains at
500 Hz and 2 kHz), a constant command delay (both joints' commands arrive together), the
measurement noise, and 14-bit encoders with differenced velocities. Printed per row: arms
held (of --arms), and the joint and loop that broke first.
"""
import argparse
import math

import numpy as np

from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import arm

from arm_coupling import DURATION, VLIM, line, run

RATES = (500.0, 2000.0)                       # [Hz]
DELAYS_MS = (0.5, 1.0, 1.5, 2.0, 2.5)         # [ms]
NOISES = (1e-7, 1e-6, 1e-5, 1e-4)             # [rad]


def cell(joints, plants, rate=1000.0, noise=1e-9, **fields):
    return run(joints, plants, noise, 5, rate=rate, **fields)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_arm_2dof.yaml')
    ap.add_argument('--arms', type=int, default=8)
    a = ap.parse_args(args)
    joints = PPCParams.joints_from_mapping(load_params_file(a.config, 'vsj_ppc'), 2)
    plants = [arm.ARM_DEFAULT.replace(payload_mass=p) for p in np.linspace(0.0, 0.2, a.arms)]
    print(f'# {a.config}; {a.arms} arms, payload 0-0.2 kg, +-{VLIM:g} V, {DURATION:g} s')
    line('base: 1 kHz, no delay, 1e-9 rad', *cell(joints, plants))
    for rate in RATES:
        line(f'rate {rate:g} Hz', *cell(joints, plants, rate=rate))
    for d in DELAYS_MS:
        line(f'constant delay {d:g} ms', *cell(joints, plants, command_delay=d * 1e-3))
    for n in NOISES:
        line(f'noise {n:g} rad', *cell(joints, plants, noise=n))
    res14 = 2.0 * math.pi / 2 ** 14
    line('14-bit encoders, differenced', *cell(joints, plants, noise=0.0,
                                               encoder_resolution=[res14] * 3,
                                               velocity_source='difference'))


if __name__ == '__main__':
    main()

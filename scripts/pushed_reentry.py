"""A link pushed out of its funnel: the law's re-arm, and the supervisor's re-entry from the
measured outputs (docs/performance.md, "The trap of a re-armed output funnel").

    .venv/bin/python scripts/pushed_reentry.py [--config config/ppc_1khz_envelope.yaml]
        [--entries staged,blend,off] [--torques=-10,-20,20,-40] [--widths 0.1,0.3]
        [--delays 0,1,2] [--seeds 2] [--noise 1e-9] [--seconds 12]

The joint rests on the setpoint (q_d, theta_kd) = (1, 2.15) rad; from 2 s a link torque
pulse (`--torques` [Nm] over `--widths` [s]) pushes it. The controller's supervisor and law
(`vsj_bringup.supervised.SupervisedLoop`, activation_entry as given: `off` is the law's own
re-arm alone, on_violation recover of the file) on the simulator's model, 1 kHz, +-24 V, the
command `--delays` periods after its state. Per run: the largest |e_q| [rad], the last time
[s] an output (true state) was outside the Table II funnels rho(t) from the activation (the
run's length: not back), the share of steps inside, the supervisor's re-entries and
stiffness stages, the law's re-arms; then per entry and pulse, the runs back inside both
funnels for the last 2 s.
"""
import argparse
import math

import numpy as np

from vsj_bringup.supervised import SupervisedLoop, inside_funnels
from vsj_ppc_ros.reference import Trajectory
from vsj_sim_ros import model

SETPOINT = (1.0, 2.15)       # [rad]
PULSE_AT = 2.0               # [s]
BACK_S = 2.0                 # [s] inside for this long at the end: back


def pushed(config, entry, torque, width, delay, seed, noise, seconds):
    """One run: (max |e_q| [rad], last time outside the funnels [s], share inside, loop)."""
    x0 = model.gravity_equilibrium(*SETPOINT)[0].tolist()
    lp = SupervisedLoop(config, x0, Trajectory(math.nan, [0.0], [SETPOINT]), delay=delay,
                        noise=noise, seed=seed, activation_entry=entry,
                        torque=lambda t: torque if PULSE_AT <= t < PULSE_AT + width else 0.0)
    steps = int(round(seconds / lp.dt))
    e = np.empty((steps, 2))
    for k in range(steps):
        lp.step()
        e[k] = (lp.x[0] - SETPOINT[0], lp.x[4] - SETPOINT[1])
    t = np.arange(1, steps + 1) * lp.dt
    inside = inside_funnels(config, e, t)
    out = np.flatnonzero(~inside)
    last = float(t[out[-1]]) if len(out) else 0.0
    return float(np.max(np.abs(e[:, 0]))), last, float(inside.mean()), lp


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--entries', default='staged,blend,off')
    ap.add_argument('--torques', default='-10,-20,20,-40')
    ap.add_argument('--widths', default='0.1,0.3')
    ap.add_argument('--delays', default='0,1,2')
    ap.add_argument('--seeds', type=int, default=2)
    ap.add_argument('--noise', type=float, default=1e-9)
    ap.add_argument('--seconds', type=float, default=12.0)
    a = ap.parse_args(args)
    print(f'# {a.config}; setpoint {SETPOINT} rad, a link torque pulse from {PULSE_AT:g} s, '
          f'{a.seconds:g} s, noise {a.noise:g} rad')
    print('entry   torque width delay seed | max|e_q| last-outside inside | re-entries '
          'stages re-arms')
    summary = {}
    for entry in a.entries.split(','):
        for torque in (float(v) for v in a.torques.split(',')):
            for width in (float(v) for v in a.widths.split(',')):
                for delay in (int(v) for v in a.delays.split(',')):
                    for seed in range(a.seeds):
                        worst, last, share, lp = pushed(a.config, entry, torque, width, delay,
                                                        seed, a.noise, a.seconds)
                        print(f'{entry:7s} {torque:+6.0f} {width:5.2f} {delay:5d} {seed:4d} | '
                              f'{worst:8.3f} {last:12.2f} {100 * share:5.1f} % | '
                              f'{lp.sup.stats["reentries"]:10d} '
                              f'{lp.sup.stats["entry_stages"]:6d} {int(lp.sup.ctl.rearms):7d}',
                              flush=True)
                        summary.setdefault((entry, torque, width), []).append(last)
    print(f'# back: inside both funnels for the last {BACK_S:g} s (last-outside, min-max)')
    for (entry, torque, width), lasts in summary.items():
        lasts = np.array(lasts)
        back = lasts <= a.seconds - BACK_S
        when = (f' at {lasts[back].min():.2f}-{lasts[back].max():.2f} s' if back.any()
                else '')
        print(f'{entry:7s} {torque:+6.0f} Nm {width:4.2f} s: back in {int(back.sum())} of '
              f'{len(lasts)}{when}')


if __name__ == '__main__':
    main()

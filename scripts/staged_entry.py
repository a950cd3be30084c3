"""Entering a fallen joint stiffness first (activation_entry: staged), on the controller's own
supervisor and law and the simulator's model, without ROS (docs/performance.md, "Starting a
fallen joint").

    .venv/bin/python scripts/staged_entry.py [--config config/ppc_1khz_envelope.yaml]
        [--fallen 0.5,1,2,3,5] [--delays 0,1] [--seeds 3] [--after 12] [--entry staged]
        [--reference-start S]

The paper's x(0) released at 0 V for `--fallen` seconds (the link falls and swings, the
reaction torque of eq (10) puts theta_k on its stop); then `vsj_ppc_ros.supervisor.Supervisor`
with the config's law and `entry_options` (the envelope's theta_k range and theta_kd bounds, as
the node builds it) answers each state, 1 kHz, +-24 V, the paper's reference started on
receipt, 1e-9 rad of seeded noise (10x in rad/s) on the measured state, the command applied
`--delays` periods after its state (0: lockstep; 1: a command that arrives within the next
period, as in real time). Printed per run: the stage's duration, the stiffness chain's
violations in it, then over `--after` seconds of the law: its violations and the share of
steps with both output errors inside the specified Table II funnels. `--reference-start S`:
the reference is not started on receipt but S s before the first state (stamped), so the
law enters it S + the stage's duration into it (a running reference: no restart).
"""
import argparse

import numpy as np

from vsj_bringup.rt_run import output_spec_of, within_spec
from vsj_bringup.supervised import SupervisedLoop
from vsj_msgs_py.contract import PPC_SIGNAL_LABELS
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import sampled
from vsj_ppc_ros.supervisor import ENTRY, LAW
from vsj_sim_ros import model

RATE = 1000.0                 # [Hz]


def fallen_state(seconds):
    x = model.PAPER_INITIAL_STATE
    for _ in range(int(round(seconds * RATE))):
        x = model.rk4_step_scalar(x, 0.0, 0.0, 1.0 / RATE)
    return x


def run(config, x0, delay, seed, after_s, entry='staged', reference_start=None):
    start = float('nan') if reference_start is None else -float(reference_start)
    lp = SupervisedLoop(config, x0, sampled(paper_reference, 60.0, 0.01, start_s=start),
                        rate_hz=RATE, delay=delay, noise=1e-9, seed=seed,
                        activation_entry=entry)
    sup = lp.sup
    rows, stage_steps = [], 0
    while lp.k <= (after_s + 30.0) * RATE:
        step = lp.step()
        if step.action == ENTRY:
            stage_steps += 1
        elif step.action == LAW:
            rows.append(sup.signal_values())
            if len(rows) >= after_s * RATE:
                break
    rows = np.array(rows)
    spec = within_spec(rows, list(PPC_SIGNAL_LABELS), 1.0 / RATE, output_spec_of(config)) \
        if len(rows) else {}
    return (stage_steps / RATE, sup.stats['entry_stage_violations'] if sup.stage is None
            else sup.stage.violations, sup.total_violations, spec)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', default='config/ppc_1khz_envelope.yaml')
    ap.add_argument('--fallen', default='0.5,1,2,3,5')
    ap.add_argument('--delays', default='0,1')
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--after', type=float, default=12.0)
    ap.add_argument('--entry', default='staged', choices=('staged', 'blend', 'off'))
    ap.add_argument('--reference-start', type=float, default=None, metavar='S')
    a = ap.parse_args(args)
    ref = ('started on receipt' if a.reference_start is None
           else f'started {a.reference_start:g} s before the first state')
    print(f'# {a.config}, activation_entry {a.entry}: released at 0 V for T s, then the '
          f'controller; 1 kHz, +-24 V, 1e-9 rad noise, {a.after:g} s of the law; the '
          f'reference {ref}')
    for fallen in (float(v) for v in a.fallen.split(',')):
        x0 = fallen_state(fallen)
        for delay in (int(v) for v in a.delays.split(',')):
            for seed in range(a.seeds):
                stage_s, stage_v, law_v, spec = run(a.config, x0, delay, seed, a.after, a.entry,
                                                    a.reference_start)
                print(f'T {fallen:3.1f} s (q {x0[0]:+.3f} rad, {x0[1]:+.2f} rad/s, theta_k '
                      f'{x0[4]:.3f} rad)  delay {delay}  seed {seed}: stage {stage_s:.3f} s, '
                      f'{stage_v} violations; law: {law_v} violations, within spec '
                      f'{100 * spec.get("outputs_within_spec_fraction", 0):.2f} %', flush=True)


if __name__ == '__main__':
    main()

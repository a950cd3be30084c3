#!/usr/bin/env python3
"""Accuracy of the model's fixed-step RK4 against scipy's solve_ivp (tight tolerances).

The plant (eqs 6-10, Table I) is driven by a voltage computed at the sample times
t_k = k dt and held constant over [t_k, t_k+1) (zero-order hold), as a controller node
drives the simulator:

    u_m = 3 sin(2 t_k) + 1,
    u_k = U_K0 + 0.5 cos(3 t_k) - KP_K (theta_k(t_k) - 2.15)        [V].

The proportional term on theta_k is needed: under the gravity load the stiffness motor is
open-loop unstable (at fixed link torque tau_E, tau_R of eq 10 falls as theta_k grows,
~2 Nm/rad at theta_k = 2.15), so the open-loop u_k = 0.5 cos 3t sends theta_k onto the
lower hard stop after ~1.06 s and the comparison would be against the (unclamped) physics
beyond the stop. With the term theta_k stays within ~0.05 rad of 2.15 (checked).

The reference integrates `model.dynamics` with solve_ivp (DOP853, rtol 1e-11, atol 1e-12)
interval by interval; each integrator evaluates the input law on its own sampled state and
holds it, so both solve the very same sampled-data system and only the RK4 truncation
error (propagated through the closed theta_k loop) is measured. Inside the hard stops
`rk4_step` integrates eqs (6)-(10) unmodified.

    .venv/bin/python scripts/rk4_vs_solve_ivp.py            # table for the README
    .venv/bin/python scripts/rk4_vs_solve_ivp.py --duration 1 --dts 1e-3 5e-4

The functions here are also used by tests/test_model.py (one implementation).
"""
import argparse
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from vsj_msgs_py.contract import STATE_LABELS
from vsj_sim_ros import model

X0 = model.PAPER_INITIAL_STATE
DURATION = 2.0                             # [s]
REF_METHOD = 'DOP853'
REF_RTOL = 1e-11
REF_ATOL = 1e-12


U_K0 = 0.5       # [V] bias of u_k (about the tau_R the load needs at theta_k = 2.15)
KP_K = 20.0      # [V/rad] proportional term on theta_k (see the module docstring)
THETA_K0 = 2.15  # [rad]


def input_law(t, x):
    """The voltage (u_m, u_k) [V] computed at sample time t [s] from the sampled state x."""
    return np.array([3.0 * math.sin(2.0 * t) + 1.0,
                     U_K0 + 0.5 * math.cos(3.0 * t) - KP_K * (x[4] - THETA_K0)])


def _steps(dt, duration):
    return int(round(duration / dt))


def reference_trajectory(dt, duration=DURATION, x0=X0, params=model.TABLE_I,
                         u_fn=input_law, method=REF_METHOD, rtol=REF_RTOL, atol=REF_ATOL):
    """solve_ivp on model.dynamics, one call per sample interval (ZOH): states (K+1, 6)."""
    steps = _steps(dt, duration)
    xs = np.empty((steps + 1, model.STATE_DIM))
    xs[0] = x0
    for k in range(steps):
        u = u_fn(k * dt, xs[k])
        sol = solve_ivp(model.dynamics, (k * dt, (k + 1) * dt), xs[k], method=method,
                        rtol=rtol, atol=atol, args=(u, params))
        if not sol.success:
            raise RuntimeError(f'solve_ivp failed on interval {k}: {sol.message}')
        xs[k + 1] = sol.y[:, -1]
    return xs


def rk4_trajectory(dt, substeps=1, duration=DURATION, x0=X0, params=model.TABLE_I,
                   u_fn=input_law):
    """model.rk4_step, the input law evaluated on its own samples and held: (K+1, 6)."""
    steps = _steps(dt, duration)
    xs = np.empty((steps + 1, model.STATE_DIM))
    xs[0] = x0
    for k in range(steps):
        xs[k + 1] = model.rk4_step(xs[k], u_fn(k * dt, xs[k]), dt, params, substeps)
    return xs


def compare(dt, substeps=1, duration=DURATION, x0=X0, params=model.TABLE_I,
            u_fn=input_law, reference=None):
    """Max abs error of RK4 per state component against the solve_ivp reference.

    Returns a dict: dt, substeps, err (6,), rk4_time [s], ref_time [s] (None when a
    precomputed `reference` (K+1, 6) is passed), theta_k_range (min, max) of the run.
    """
    ref_time = None
    if reference is None:
        t0 = time.perf_counter()
        reference = reference_trajectory(dt, duration, x0, params, u_fn)
        ref_time = time.perf_counter() - t0
    t0 = time.perf_counter()
    xs = rk4_trajectory(dt, substeps, duration, x0, params, u_fn)
    rk4_time = time.perf_counter() - t0
    if xs.shape != reference.shape:
        raise ValueError(f'reference shape {reference.shape} != run shape {xs.shape}')
    return {
        'dt': dt,
        'substeps': substeps,
        'err': np.max(np.abs(xs - reference), axis=0),
        'rk4_time': rk4_time,
        'ref_time': ref_time,
        'theta_k_range': (float(xs[:, 4].min()), float(xs[:, 4].max())),
        'rk4': xs,
        'reference': reference,
    }


def format_table(rows):
    head = (f"{'dt [s]':>8} {'sub':>3} {'h [s]':>9} "
            + ' '.join(f'{label:>10}' for label in STATE_LABELS)
            + f" {'ratio':>6} {'rk4 [s]':>8} {'ref [s]':>8}")
    lines = [head, '-' * len(head)]
    prev = {}
    for r in rows:
        worst = float(np.max(r['err']))
        key = r['dt']
        ratio = f"{prev[key] / worst:6.1f}" if key in prev and worst > 0 else ' ' * 6
        prev[key] = worst
        ref = f"{r['ref_time']:8.2f}" if r['ref_time'] is not None else ' ' * 8
        lines.append(f"{r['dt']:8.1e} {r['substeps']:3d} {r['dt'] / r['substeps']:9.2e} "
                     + ' '.join(f'{e:10.2e}' for e in r['err'])
                     + f" {ratio} {r['rk4_time']:8.2f} {ref}")
    return '\n'.join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=DURATION, help='[s] (default 2)')
    ap.add_argument('--dts', type=float, nargs='+', default=[1e-3, 5e-4],
                    help='sample periods [s] (default 1e-3 5e-4)')
    ap.add_argument('--substeps', type=int, nargs='+', default=[1, 2, 4],
                    help='RK4 substeps per sample (default 1 2 4)')
    args = ap.parse_args(argv)
    rows = []
    for dt in args.dts:
        ref = None
        for sub in args.substeps:
            r = compare(dt, sub, args.duration, reference=ref)
            ref = r['reference'] if ref is None else ref
            rows.append(r)
    lo = min(r['theta_k_range'][0] for r in rows)
    hi = max(r['theta_k_range'][1] for r in rows)
    print(f'RK4 (model.rk4_step) vs solve_ivp {REF_METHOD} rtol={REF_RTOL:g} atol={REF_ATOL:g}, '
          f'ZOH input u_m = 3 sin 2t + 1, u_k = {U_K0:g} + 0.5 cos 3t - {KP_K:g} (theta_k - '
          f'{THETA_K0:g}) [V], {args.duration:g} s from x0 = {list(X0)}')
    print('max |x_rk4 - x_ref| over the run per component [rad, rad/s]; ratio = previous '
          'row / this row (worst component), 16 for 4th order')
    print(format_table(rows))
    print(f'theta_k stayed in [{lo:.4f}, {hi:.4f}] rad (hard stops '
          f'[{model.TABLE_I.theta_k_min}, {model.TABLE_I.theta_k_max}] not reached)')
    return 0


if __name__ == '__main__':
    sys.exit(main())

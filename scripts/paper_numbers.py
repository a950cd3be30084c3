"""The numbers of docs/findings.md that no other tool prints, from the project's own code.

    .venv/bin/python scripts/paper_numbers.py break-1khz   # spread of the 1 kHz v_theta break
    .venv/bin/python scripts/paper_numbers.py rate-2khz    # 2 kHz: time at the rail, no-limit break
    .venv/bin/python scripts/paper_numbers.py steady       # item 5: means and ranges after 2 s
    .venv/bin/python scripts/paper_numbers.py static       # equilibria, holding voltages, ZOH poles

Every run is the scalar law (`vsj_ppc_ros.law.PPC`) around the scalar model
(`vsj_sim_ros.model.rk4_step_scalar`) in the lockstep protocol (`vsj_studies.closed_loop`),
the paper's gains (`config/ppc_paper.yaml`), its x(0) and reference, `funnel_init: neutral`.
Measurement noise comes from `vsj_sim_ros.sensors.SensorModel`, seeded.
"""
import argparse
import math
import sys

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX, stiffness
from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.schema import PAPER_LOOPS
from vsj_sim_ros import model
from vsj_sim_ros.sensors import SensorModel
from vsj_studies.closed_loop import ClosedLoop

CONFIG = 'config/ppc_paper.yaml'
X0 = model.PAPER_INITIAL_STATE
LABELS = ('t', 'e_q', 'rho_q', 'e_theta', 'theta_r', 'u_m', 'u_k') + tuple(
    f'violated_{k}' for k in PPC_LOOPS)
COL = [PPC_SIGNAL_INDEX[c] for c in LABELS]


def run(rate_hz, duration, voltage_limit=24.0, x0=X0, noise_std=None, seed=0,
        stop_at_violation=False):
    """One closed loop; returns {label: array over the steps} (up to the first violation
    with stop_at_violation)."""
    plant = model.TABLE_I.replace(voltage_limit=voltage_limit)
    ctl = PPC(PPCParams.from_mapping({'voltage_limit': voltage_limit},
                                     base=PPCParams.from_yaml(CONFIG)))
    loop = ClosedLoop(ctl, paper_reference, rate_hz, plant)
    sensor = (SensorModel(noise_std=noise_std, dt=1.0 / rate_hz,
                          rng=np.random.default_rng(seed)) if noise_std is not None else None)
    x = tuple(float(v) for v in x0)
    y = x if sensor is None else tuple(sensor.measure(x).tolist())
    loop.activate(y)
    steps = int(round(duration * rate_hz))
    rec = np.empty((steps, len(COL)))
    n = steps
    for k in range(steps):
        _, x = loop.step(x, k, measured=y)
        y = x if sensor is None else tuple(sensor.measure(x).tolist())
        rec[k] = ctl.signals[COL]
        if stop_at_violation and sum(ctl.violations.values()):
            n = k + 1
            break
    return dict(zip(LABELS, rec[:n].T))


def first_violation(r):
    """(loop, tau [s]) of the first violating step, or (None, nan)."""
    hits = [(r['t'][np.argmax(r[f'violated_{k}'] > 0)], k) for k in PPC_LOOPS
            if np.any(r[f'violated_{k}'] > 0)]
    return (min(hits)[1], float(min(hits)[0])) if hits else (None, math.nan)


def break_1khz(a):
    times = []
    for d in (0.0, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6):
        x0 = list(X0)
        x0[2] += d
        loop, tau = first_violation(run(1000.0, 1.0, x0=x0, stop_at_violation=True))
        times.append(tau)
        print(f'theta(0) {d:+.0e} rad: first violation {loop} at tau = {tau:.3f} s')
    noise = (a.noise, 0.0, a.noise, 0.0, a.noise, 0.0)
    for seed in range(a.seeds):
        loop, tau = first_violation(run(1000.0, 1.0, noise_std=noise, seed=seed,
                                        stop_at_violation=True))
        times.append(tau)
        print(f'position noise {a.noise:g} rad, seed {seed}: first violation {loop} at '
              f'tau = {tau:.3f} s')
    print(f'spread over {len(times)} runs: {min(times):.3f} .. {max(times):.3f} s')


def rate_2khz(a):
    r = run(2000.0, 10.0, 24.0)
    after = r['t'] >= 0.1
    rail = np.abs(r['u_m']) >= 24.0
    print(f'2 kHz, 24 V, 10 s: first violation {first_violation(r)}; u_m at the 24 V rail '
          f'{100 * np.mean(rail):.1f} % of the steps ({100 * np.mean(rail[after]):.1f} % after '
          f'0.1 s, {100 * np.mean(rail[r["t"] >= 2.0]):.1f} % after 2 s)')
    r = run(2000.0, 10.0, 1000.0, stop_at_violation=True)
    print(f'2 kHz, 1000 V (no limit): first violation {first_violation(r)}, max |u_m| '
          f'{np.max(np.abs(r["u_m"])):.1f} V')


def steady(a):
    r = run(a.rate, 10.0, 24.0)
    rho_th_inf = PAPER_LOOPS['theta'][1]
    for t0 in (2.0, 5.0):
        late = r['t'] >= t0
        for name, v in (('e_theta [rad]', r['e_theta']), ('theta_r [rad]', r['theta_r']),
                        ('e_q/rho_q', r['e_q'] / r['rho_q'])):
            v = v[late]
            print(f't >= {t0:g} s, {a.rate:g} Hz: {name:14s} mean {np.mean(v):+.4f}, '
                  f'min {np.min(v):+.4f}, max {np.max(v):+.4f}')
    print(f'rho_theta,inf / 2 = {rho_th_inf / 2:.4f} rad')


def static(a):
    p = model.TABLE_I
    q, tk = X0[0], X0[4]
    tau_g = p.g_l * math.sin(q)
    print(f'sigma(theta_k(0) = {tk}) = {stiffness(tk):.3f} Nm/rad')
    print(f'gravity torque at q = 1: g_l sin q = {tau_g:.4f} Nm; theta - q for equilibrium: '
          f'{tau_g / stiffness(tk):.5f} rad at sigma(2.15), {tau_g / 200.0:.5f} rad at '
          f'200 Nm/rad; x(0) has {X0[2] - X0[0]:.4f} rad')
    x_eq, u_eq = model.gravity_equilibrium(q, tk)
    print(f'equilibrium at q = 1, theta_k = 2.15: theta = {x_eq[2]:.5f} rad, holding '
          f'u_m = {u_eq[0]:.3f} V, u_k = {u_eq[1]:.3f} V')
    tau_E, tau_R = model.torques(np.array(X0))
    print(f'at x(0) itself: tau_E/k_theta = {tau_E / p.k_theta:.3f} V, '
          f'tau_R/k_k = {tau_R / p.k_k:.3f} V')
    rho0, rho_inf, _, _, a_vth, kappa = PAPER_LOOPS['v_theta']
    gain = kappa * (1.0 + (2.0 * a_vth / rho_inf) ** 2)
    print(f'v_theta loop small-signal gain kappa (1 + (2a/rho_inf)^2) = {gain:.1f} V/(rad/s)')
    for rate in (1000.0, 2000.0, 5000.0, 10000.0):
        alpha = math.exp(-p.B_theta / (p.J_theta * rate))
        pole = alpha - p.k_theta * gain / p.B_theta * (1.0 - alpha)
        print(f'ZOH motor-velocity pole at {rate:g} Hz: {pole:+.3f}')
    rho_th0, _, _, _, a_th, kappa_th = PAPER_LOOPS['theta']
    e_th = X0[2]                                 # e_theta(0) = theta(0) - theta_r(0), theta_r = 0
    for what, rho_th in (('rho_theta(0) = 2 (printed; widen)', rho_th0),
                         ('rho_theta(0) = 2 e_theta(0) (neutral)', 2.0 * e_th)):
        xn = e_th / rho_th
        vt = a_th / (xn * (1.0 - xn)) / rho_th   # (1/rho) dT/dx of T = a ln(x/(1-x)), M = 0
        g_th = kappa_th * (vt * vt + 1.0)
        print(f'theta loop at t0, {what}: varthetaT = {vt:.2f}, gain kappa (varthetaT^2 + 1) '
              f'= {g_th:.0f} (rad/s)/rad, i.e. {g_th * 3e-3:.2f} rad/s per 3 mrad of e_theta')
    print(f'24 V drives the unloaded motor at <= k_theta 24 / B_theta = '
          f'{p.k_theta * 24.0 / p.B_theta:.2f} rad/s')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = ap.add_subparsers(dest='what', required=True)
    b = sub.add_parser('break-1khz')
    b.add_argument('--seeds', type=int, default=50)
    b.add_argument('--noise', type=float, default=1e-9, help='position noise std [rad]')
    sub.add_parser('rate-2khz')
    s = sub.add_parser('steady')
    s.add_argument('--rate', type=float, default=10000.0)
    sub.add_parser('static')
    a = ap.parse_args(argv)
    {'break-1khz': break_1khz, 'rate-2khz': rate_2khz, 'steady': steady,
     'static': static}[a.what](a)
    return 0


if __name__ == '__main__':
    sys.exit(main())

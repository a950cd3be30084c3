"""`vsj-sim-demo`: the simulator alone, in lockstep, driven by a constant voltage.

Simulator node and a `LockstepDriver` run in one process and one executor. By default the
voltage is the one that holds the paper's x(0) link and stiffness angles against gravity
(`model.gravity_equilibrium`); x(0) itself is not an equilibrium (theta - q = 0.0248 rad vs
0.0292 rad), so the joint moves and settles. Prints what it did; `--out DIR` writes
DIR/states.csv.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from vsj_msgs_py import contract
from vsj_msgs_py.env import use_localhost_discovery
from vsj_sim_ros import model
from vsj_sim_ros.driver import LockstepDriver, constant_policy
from vsj_sim_ros.sim_node import PAPER_INITIAL_STATE, VsjSimNode


def run(duration_s=2.0, rate_hz=1000.0, u=None, context=None):
    """Run the lockstep demo; returns (driver, sim, wall_time_s, u)."""
    x0 = PAPER_INITIAL_STATE
    if u is None:
        _, u_eq = model.gravity_equilibrium(x0[0], x0[4])
        u = tuple(float(v) for v in u_eq)
    steps = int(round(duration_s * rate_hz))
    sim = VsjSimNode(context=context, parameter_overrides=[
        Parameter('mode', value='lockstep'), Parameter('rate_hz', value=float(rate_hz))])
    driver = LockstepDriver(steps, constant_policy(*u), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(driver)
    t0 = time.perf_counter()
    try:
        executor.spin_until_future_complete(driver.done, timeout_sec=60.0 + 10 * duration_s)
    finally:
        executor.shutdown()
        sim.destroy_node()          # recorded arrays stay readable
        driver.destroy_node()
    wall = time.perf_counter() - t0
    return driver, sim, wall, u


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=2.0, help='simulated time [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='step rate [Hz]')
    parser.add_argument('--u-m', type=float, help='link motor voltage [V]')
    parser.add_argument('--u-k', type=float, help='stiffness motor voltage [V]')
    parser.add_argument('--out', help='output directory (states.csv)')
    opts = parser.parse_args(args)
    u = None if opts.u_m is None and opts.u_k is None else (opts.u_m or 0.0, opts.u_k or 0.0)
    use_localhost_discovery()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        driver, sim, wall, u = run(opts.duration, opts.rate, u, context)
        if not driver.done.done():
            print('vsj-sim-demo: the lockstep loop did not finish', file=sys.stderr)
            return 1
        sigma = contract.stiffness(driver.x[:, 4])
        summary = {
            'mode': 'lockstep', 'rate_hz': opts.rate, 'steps': driver.steps,
            'sim_time_s': float(driver.t[-1]), 'wall_time_s': wall,
            'steps_per_s': driver.steps_per_second(), 'u_V': list(u),
            'x0': driver.x[0].tolist(), 'x_final': driver.x[-1].tolist(),
            'q_range_rad': [float(driver.x[:, 0].min()), float(driver.x[:, 0].max())],
            'stiffness_range_nm_per_rad': [float(sigma.min()), float(sigma.max())],
        }
        print(f'vsj-sim-demo: {driver.steps} lockstep steps ({summary["sim_time_s"]:.3f} s '
              f'simulated) in {wall:.2f} s wall, {summary["steps_per_s"]:.0f} steps/s, '
              f'constant u = [{u[0]:.4f}, {u[1]:.4f}] V')
        for label, x in (('x(0)', driver.x[0]), ('x(T)', driver.x[-1])):
            print(f'  {label} = ' + ', '.join(
                f'{n}={v:+.5f}' for n, v in zip(contract.STATE_LABELS, x)))
        print(f'  stiffness {sigma.min():.1f} .. {sigma.max():.1f} Nm/rad')
        if opts.out:
            os.makedirs(opts.out, exist_ok=True)
            u_col = np.vstack([driver.u, [np.nan, np.nan]])
            np.savetxt(os.path.join(opts.out, 'states.csv'),
                       np.column_stack([driver.t, driver.x, u_col]), delimiter=',',
                       header='t,' + ','.join(contract.STATE_LABELS) + ',u_m,u_k',
                       comments='')
            with open(os.path.join(opts.out, 'summary.json'), 'w') as f:
                json.dump(summary, f, indent=2)
            print(f'  wrote {opts.out}/states.csv and summary.json')
        return 0
    finally:
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    sys.exit(main())

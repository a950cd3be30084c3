#!/usr/bin/env python3
"""Simulator-only lockstep throughput: `vsj-sim` driven by `LockstepDriver`, constant voltage.

Measures steps/s (i.e. state -> command -> state round trips per second) with
  * one process: simulator and driver nodes in one SingleThreadedExecutor;
  * two processes: `vsj-sim --ros-args -p mode:=lockstep` as a subprocess, driver here.
Prints a table and one JSON line. Usage: .venv/bin/python scripts/bench_sim_lockstep.py
[--steps 20000] [--rate 1000]. Uses localhost discovery and ROS_DOMAIN_ID (default 42).
"""
import argparse
import json
import os
import platform
import subprocess
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '42')

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from vsj_sim_ros.driver import LockstepDriver, constant_policy  # noqa: E402
from vsj_sim_ros.sim_node import VsjSimNode  # noqa: E402

U_HOLD = (3.503, 0.788)    # gravity-holding voltages at q = 1, theta_k = 2.15 [V]


def one_process(steps, rate):
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        sim = VsjSimNode(context=context, parameter_overrides=[
            Parameter('mode', value='lockstep'), Parameter('rate_hz', value=float(rate))])
        driver = LockstepDriver(steps, constant_policy(*U_HOLD), context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(sim)
        ex.add_node(driver)
        ex.spin_until_future_complete(driver.done, timeout_sec=300)
        ex.shutdown()
        return driver.steps_per_second()
    finally:
        rclpy.try_shutdown(context=context)


def two_processes(steps, rate):
    exe = os.path.join(os.path.dirname(sys.executable), 'vsj-sim')
    proc = subprocess.Popen([exe, '--ros-args', '-p', 'mode:=lockstep', '-p',
                             f'rate_hz:={float(rate)}'], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        driver = LockstepDriver(steps, constant_policy(*U_HOLD), context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(driver)
        ex.spin_until_future_complete(driver.done, timeout_sec=300)
        ex.shutdown()
        return driver.steps_per_second()
    finally:
        rclpy.try_shutdown(context=context)
        proc.terminate()
        proc.wait(timeout=10)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=20000)
    parser.add_argument('--rate', type=float, default=1000.0)
    opts = parser.parse_args()
    result = {'steps': opts.steps, 'rate_hz': opts.rate,
              'one_process_steps_per_s': one_process(opts.steps, opts.rate),
              'two_processes_steps_per_s': two_processes(opts.steps, opts.rate),
              'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(),
                          'platform': platform.platform()}}
    for key in ('one_process', 'two_processes'):
        sps = result[f'{key}_steps_per_s']
        print(f'{key:>14}: {sps:8.0f} steps/s  (real-time factor at {opts.rate:g} Hz: '
              f'{sps / opts.rate:.2f})')
    print(json.dumps(result))


if __name__ == '__main__':
    main()

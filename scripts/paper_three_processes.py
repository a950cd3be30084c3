#!/usr/bin/env python3
"""Issue 3 acceptance run: the paper scenario with every node in its own process.

Starts `vsj-sim` (lockstep, 10 kHz), `vsj-ppc --params-file config/ppc_paper.yaml` and
`vsj-reference` (the paper's q_d, theta_kd as one JointTrajectory) as separate processes,
listens to /vsj/ppc/signals from this process for --duration simulated seconds and prints
the worst |e|/rho of both outputs (also over Table II's rho(t)), the errors after 2 s, the
voltages and the violation count, as a table and one JSON line. Exit code 0 when both output
funnels and every inner one held.

Both nodes run with their default supply, 24 V (the simulator's default and
config/ppc_paper.yaml), and the default activation (funnel_init neutral): the paper's gains
hold every funnel there for 10 s at 10 kHz (docs/findings.md#what-holds). --voltage-limit V overrides both.
"""
import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '43')

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from vsj_bringup.procs import stop  # noqa: E402
from vsj_msgs_py import contract  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=10.0, help='simulated time [s]')
    parser.add_argument('--rate', type=float, default=10000.0, help='lockstep rate [Hz]')
    parser.add_argument('--voltage-limit', type=float, default=None,
                        help='[V] simulator and controller (default: theirs, 24 V)')
    opts = parser.parse_args()
    bindir = os.path.dirname(sys.executable)
    lim = [] if opts.voltage_limit is None else ['-p', f'voltage_limit:={opts.voltage_limit}']
    cmds = [[f'{bindir}/vsj-sim', '--ros-args', '-p', 'mode:=lockstep', '-p',
             f'rate_hz:={opts.rate}', *lim],
            [f'{bindir}/vsj-ppc', '--ros-args', '--params-file',
             f'{ROOT}/config/ppc_paper.yaml', *lim],
            [f'{bindir}/vsj-reference', '--ros-args', '-p', f'duration:={opts.duration + 1}']]
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in cmds]
    rows = []
    context = rclpy.Context()
    rclpy.init(context=context)
    t_wall = time.perf_counter()
    try:
        node = Node('paper_monitor', context=context)
        node.create_subscription(Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                                 lambda m: rows.append(m.data.tolist()),
                                 QoSProfile(depth=100000,
                                            reliability=ReliabilityPolicy.RELIABLE))
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        i_t = contract.PPC_SIGNAL_INDEX['t']
        deadline = time.monotonic() + 60 + 40 * opts.duration * opts.rate / 10000
        while not (rows and rows[-1][i_t] >= opts.duration) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
        stop(procs)
    wall = time.perf_counter() - t_wall
    s = np.array(rows)
    col = {lab: s[:, i] for i, lab in enumerate(contract.PPC_SIGNAL_LABELS)}
    t = col['t']
    after2, after01 = t >= 2.0, t >= 0.1
    rho_table_ii = 0.09 * np.exp(-4.0 * t) + 0.01          # Table II rows q, theta_k [rad]
    u = np.column_stack([col['u_m'], col['u_k']])
    clipped = np.abs(col['u_m_demand']) > np.abs(col['u_m'])
    result = {
        'duration_s': float(t[-1]), 'steps': len(t), 'wall_time_s': wall,
        'rate_hz': opts.rate,
        'voltage_limit_V': (contract.VOLTAGE_LIMIT if opts.voltage_limit is None
                            else opts.voltage_limit),
        'max_ratio_e_q': float(np.abs(col['ratio_q']).max()),
        'max_ratio_e_theta_k': float(np.abs(col['ratio_theta_k']).max()),
        'max_ratio_e_q_table_ii': float(np.max(np.abs(col['e_q']) / rho_table_ii)),
        'max_ratio_e_theta_k_table_ii': float(np.max(np.abs(col['e_theta_k']) / rho_table_ii)),
        'max_abs_e_q_after_2s': float(np.abs(col['e_q'][after2]).max()),
        'max_abs_e_theta_k_after_2s': float(np.abs(col['e_theta_k'][after2]).max()),
        'max_abs_u_m': float(np.abs(u[:, 0]).max()), 'max_abs_u_k': float(np.abs(u[:, 1]).max()),
        'u_m_clipped_steps': int(clipped.sum()),
        'max_abs_u_after_0_1s': float(np.abs(u[after01]).max()),
        'funnel_violations': int(col['violations_total'][-1]),
        'steps_missing': int(round(t[-1] * opts.rate)) + 1 - len(t),
    }
    for k, v in result.items():
        print(f'{k:>28}: {v}')
    print(json.dumps(result))
    held = (result['max_ratio_e_q'] < 1 and result['max_ratio_e_theta_k'] < 1
            and result['funnel_violations'] == 0)
    return 0 if held else 1


if __name__ == '__main__':
    sys.exit(main())

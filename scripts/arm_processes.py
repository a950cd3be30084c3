#!/usr/bin/env python3
"""The two-joint arm with every node in its own process (issue 24's done-when).

    .venv/bin/python scripts/arm_processes.py [--duration 10] [--rate 1000]

Starts `vsj-sim --ros-args --params-file config/arm_2dof.yaml -p mode:=lockstep`,
`vsj-ppc --ros-args --params-file config/ppc_arm_2dof.yaml -p use_sim_time:=true` and
`vsj-reference --ros-args -p profile:=arm` (started once this process hears the controller's
signals, so that it sees every step) as separate processes (localhost discovery, its own
ROS_DOMAIN_ID), listens to each joint's /vsj/ppc/signals_<i> from this process for
--duration simulated seconds, and prints per joint the worst |e|/rho of every loop, the
output errors against Table II's rho(t) (q, theta_k), the voltages and the violation count,
and one JSON line. Exit code 0 when every funnel of both joints held.
"""
import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '44')

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from vsj_bringup.procs import stop  # noqa: E402
from vsj_msgs_py import contract  # noqa: E402
from vsj_ppc_ros.equations import performance  # noqa: E402
from vsj_ppc_ros.law import PAPER_LOOPS  # noqa: E402
from vsj_ppc_ros.schema import GAIN_FIELDS  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
JOINTS = 2


def table_ii_rho(loop, t):
    """rho(t) of eq (2) with Table II's constants of an output loop [rad]."""
    g = dict(zip(GAIN_FIELDS, PAPER_LOOPS[loop]))
    return performance(t, g['rho_0'], g['rho_inf'], g['l'])


def judge(rows):
    s = np.array(rows)
    col = {lab: s[:, i] for i, lab in enumerate(contract.PPC_SIGNAL_LABELS)}
    t = col['t']
    out = {f'max_ratio_{loop}': float(np.abs(col[f'ratio_{loop}']).max())
           for loop in contract.PPC_LOOPS}
    out.update({
        'max_e_q_over_table_ii': float(np.max(np.abs(col['e_q']) / table_ii_rho('q', t))),
        'max_e_theta_k_over_table_ii': float(np.max(np.abs(col['e_theta_k'])
                                                    / table_ii_rho('theta_k', t))),
        'max_abs_u_m': float(np.abs(col['u_m']).max()),
        'max_abs_u_k': float(np.abs(col['u_k']).max()),
        'violations': int(col['violations_total'][-1]), 'duration_s': float(t[-1]),
        'steps': len(t)})
    out['held'] = bool(out['violations'] == 0 and all(
        out[f'max_ratio_{loop}'] < 1.0 for loop in contract.PPC_LOOPS)
        and out['max_e_q_over_table_ii'] < 1.0 and out['max_e_theta_k_over_table_ii'] < 1.0)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=10.0, help='simulated time [s]')
    ap.add_argument('--rate', type=float, default=1000.0, help='lockstep rate [Hz]')
    a = ap.parse_args()
    bindir = os.path.dirname(sys.executable)
    cmds = [[f'{bindir}/vsj-sim', '--ros-args', '--params-file', f'{ROOT}/config/arm_2dof.yaml',
             '-p', 'mode:=lockstep', '-p', f'rate_hz:={a.rate}'],
            [f'{bindir}/vsj-ppc', '--ros-args', '--params-file',
             f'{ROOT}/config/ppc_arm_2dof.yaml', '-p', 'use_sim_time:=true'],
            [f'{bindir}/vsj-reference', '--ros-args', '-p', 'profile:=arm', '-p',
             f'duration:={a.duration + 1}']]
    # Simulator and controller first; the reference (which starts the loop: the controller
    # activates on it) only once this monitor hears both signal topics, so that no step is
    # missed.
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in cmds[:2]]
    rows = {i: [] for i in range(1, JOINTS + 1)}
    context = rclpy.Context()
    rclpy.init(context=context)
    t_wall = time.perf_counter()
    i_t = contract.PPC_SIGNAL_INDEX['t']
    try:
        node = Node('arm_monitor', context=context)
        for i in rows:
            node.create_subscription(
                Float64MultiArray, contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, JOINTS),
                lambda m, i=i: rows[i].append(m.data.tolist()),
                QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE))
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        topics = [contract.joint_topic(contract.TOPIC_PPC_SIGNALS, i, JOINTS) for i in rows]
        ready = time.monotonic() + 60.0
        while (any(node.count_publishers(t) == 0 for t in topics)
               and time.monotonic() < ready):
            ex.spin_once(timeout_sec=0.1)
        procs.append(subprocess.Popen(cmds[2], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60 + 40 * a.duration * a.rate / 10000

        def done():
            return all(r and r[-1][i_t] >= a.duration for r in rows.values())

        while not done() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
        stop(procs)
    wall = time.perf_counter() - t_wall
    if not all(rows.values()):
        print('no signals from the controller', file=sys.stderr)
        return 1
    result = {'rate_hz': a.rate, 'wall_time_s': wall,
              'joints': [judge(rows[i]) for i in sorted(rows)]}
    for i, j in enumerate(result['joints'], start=1):
        print(f'joint {i}: ' + ', '.join(f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}'
                                         for k, v in j.items()))
    print(json.dumps(result))
    return 0 if all(j['held'] for j in result['joints']) else 1


if __name__ == '__main__':
    sys.exit(main())

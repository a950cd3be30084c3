"""Every node process exits cleanly on SIGINT or SIGTERM at any moment, while messages flow.

vsj-sim (lockstep, 10 kHz), vsj-ppc (use_sim_time) and vsj-reference run as three processes;
once the controller's signals flow, each process gets the signal twice (0-20 ms apart) at a
seeded random moment, in three orders (the controller first, or the simulator first: its peer vanishes while it
waits). Each must exit with code 0 and print no traceback: a signal that lands while the
executor is inside a callback must stop the loop, not raise through the C++ executor.
"""
import random
import signal
import subprocess
import time

import pytest

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from rosutil import ros_executor, spin_until
from vsj_bringup.procs import bin_path
from vsj_msgs_py import contract

TRIALS = 3
ORDERS = (('ppc', 'sim', 'reference'), ('sim', 'ppc', 'reference'),
          ('reference', 'ppc', 'sim'))


def _start():
    cmds = {
        'sim': [bin_path('vsj-sim'), '--ros-args', '-p', 'mode:=lockstep',
                '-p', 'rate_hz:=10000.0'],
        'ppc': [bin_path('vsj-ppc'), '--ros-args', '-p', 'use_sim_time:=true'],
        'reference': [bin_path('vsj-reference'), '--ros-args', '-p', 'duration:=60.0'],
    }
    return {name: subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True) for name, cmd in cmds.items()}


def _finish(proc, timeout_s=20.0):
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return None, out, err
    return proc.returncode, out, err


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_every_node_exits_cleanly_on_a_signal_while_messages_flow(sig):
    rng = random.Random(sig)
    for trial in range(TRIALS):
        procs = _start()
        try:
            rows = []
            with ros_executor() as (executor, context):
                node = Node('signal_monitor', context=context)
                node.create_subscription(
                    Float64MultiArray, contract.TOPIC_PPC_SIGNALS,
                    lambda m: rows.append(1),
                    QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
                executor.add_node(node)
                assert spin_until(executor, lambda: len(rows) > 200, 60.0), (
                    f'trial {trial}: no controller signals within 60 s')
            order = ORDERS[trial % len(ORDERS)]
            for name in order:
                time.sleep(rng.uniform(0.0, 0.3))      # the moment: anywhere in the loop
                procs[name].send_signal(sig)
                time.sleep(rng.uniform(0.0, 0.02))     # and again, as an impatient user
                if procs[name].poll() is None:
                    procs[name].send_signal(sig)
            results = {name: _finish(p) for name, p in procs.items()}
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.kill()
                    p.wait()
        for name, (rc, _, err) in results.items():
            assert rc == 0 and 'Traceback' not in err, (
                f'trial {trial} (order {order}): {name} exited {rc}\n{err[-3000:]}')

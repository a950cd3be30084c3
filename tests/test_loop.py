"""`vsj-loop`: simulator and controller composed in one process, driven from this one.

The composed process gets the simulator's --ros-args and the controller's params file; the
reference comes from this process over /vsj/reference and the run is watched on the wire,
as a user with their own reference node would.
"""
import subprocess
import sys
import time

import numpy as np
import rclpy

from faultutil import CONFIG, IDX, Monitor, ReferencePublisher, max_abs_ratio
from vsj_bringup.harness import paper_trajectory_msg
from vsj_bringup.procs import stop
from vsj_msgs_py.env import close_executor, make_executor


def test_composed_lockstep_paper_run_at_10khz_24v_keeps_the_funnels(tmp_path):
    log = open(tmp_path / 'loop.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'vsj_bringup.loop', '--ppc-params', f'{CONFIG}/ppc_paper.yaml',
         '--ros-args', '--params-file', f'{CONFIG}/compact_vsa.yaml', '-p', 'mode:=lockstep',
         '-p', 'rate_hz:=10000.0'], stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor('events', context)
    monitor = Monitor(context)
    reference = ReferencePublisher(context, paper_trajectory_msg(5.0))
    executor.add_node(monitor)
    executor.add_node(reference)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and (
                not monitor.signals or monitor.signals[-1][IDX['t']] < 1.0):
            reference.poll()
            executor.spin_once(timeout_sec=0.05)
            assert proc.poll() is None, (tmp_path / 'loop.log').read_text()
    finally:
        stop([proc])
        close_executor(executor, context)
    rows = np.array(monitor.signals)
    assert rows[-1, IDX['t']] >= 1.0, (tmp_path / 'loop.log').read_text()
    assert rows[-1, IDX['violations_total']] == 0
    ratios = max_abs_ratio(rows)
    assert ratios['q'] < 1.0 and ratios['theta_k'] < 1.0, ratios
    assert np.max(np.abs(rows[:, IDX['u_m']])) <= 24.0
    text = (tmp_path / 'loop.log').read_text()
    assert 'neutral: rho_0 2 -> 2.0496' in text and 'mode=lockstep rate=10000 Hz' in text


def test_realtime_direct_handover_applies_only_the_in_process_controllers_commands():
    """vsj-loop's hand-over (loop.connect) in real time at 1 kHz, nodes in this process: every
    command the simulator applies is one its controller sent by the call (the counts are
    equal), a command another node publishes on /vsj/voltage_command is not applied, and the
    commands still reach observers on the topic. (What the hand-over does to the loop's
    timing is measured by vsj-bench --layouts composed,composed-topics, not here:
    docs/performance.md.)"""
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from faultutil import loop
    from vsj_bringup.loop import connect
    from vsj_msgs_py import contract, qos
    from vsj_msgs_py.spec import load_params_file

    params = {k: v for k, v in load_params_file(f'{CONFIG}/ppc_1khz_envelope.yaml',
                                                'vsj_ppc').items() if k != 'use_sim_time'}
    with loop(sim={'mode': 'realtime', 'rate_hz': 1000.0, 'voltage_limit': 24.0,
                   'hold_until_command': True}, ppc=params, reference_s=10.0) as lp:
        connect(lp.sim, lp.ppc)
        intruder = Node('intruder', context=lp.context)
        pub = qos.contract_publisher(intruder, Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND)
        lp.add(intruder)
        assert lp.spin_until(lambda: len(lp.monitor.signals) >= 500, 60.0), 'no control'
        for _ in range(20):                     # 24 V on the link motor, from elsewhere
            pub.publish(Float64MultiArray(data=[24.0, 0.0]))
            lp.spin_until(lambda: False, 0.005)
        assert lp.spin_until(lambda: len(lp.monitor.signals) >= 2000, 30.0)
        sim_stats, ppc_stats = lp.sim.stats, lp.ppc.stats
        rows = lp.monitor.signal_array()
        seen = list(lp.monitor.commands)
    assert sim_stats['commands_accepted'] == ppc_stats['commands'] >= 2000
    assert sim_stats.get('state_sink_errors', 0) == 0
    assert any(c[1:] == (24.0, 0.0) for c in seen)            # the intruder was on the wire
    assert len(seen) >= 0.9 * ppc_stats['commands']           # observers still see them
    # Finite and within the supply. (Not "t > 1 s": on a loaded host a stall longer than
    # state_timeout re-arms the law, which restarts its t; that is the recover policy's job.)
    assert np.all(np.isfinite(rows))
    assert np.max(np.abs(rows[:, [IDX['u_m'], IDX['u_k']]])) <= 24.0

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

"""Real sensors through the ROS nodes: vsj-sim and vsj-ppc as separate processes in lockstep
at 1 kHz with the 24 V supply, 14-bit encoders on q, theta, theta_k (2 pi / 2^14 rad) and
velocities by backward difference (`velocity_source:=difference`), the controller with
config/ppc_1khz_encoder.yaml (the integral extension and a 50 Hz velocity low-pass): the paper
scenario holds every funnel, as the batch simulator (the same law, model and sensor code)
says; the same gains with the paper's law (k_I = 0) break in the batch simulator.
"""
import dataclasses
import math
import os
import subprocess

import numpy as np
import pytest

from faultutil import CONFIG, IDX, Monitor, ReferencePublisher, spin_serving
from vsj_bringup.harness import paper_trajectory_msg
from vsj_bringup.procs import bin_path, stop
from vsj_msgs_py.contract import PPC_LOOPS
from vsj_msgs_py.env import close_executor, make_executor
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch

rclpy = pytest.importorskip('rclpy')

ENCODER = os.path.join(CONFIG, 'ppc_1khz_encoder.yaml')
RATE = 1000.0                                   # [Hz]
BITS = 14
RESOLUTION = 2.0 * math.pi / 2 ** BITS          # [rad]
SECONDS = 10.0                                  # [s] of simulated time


def _start(tmp_path, name, args):
    log = open(tmp_path / f'{name}.log', 'w')
    return subprocess.Popen([bin_path(args[0])] + args[1:], stdout=log,
                            stderr=subprocess.STDOUT)


def test_encoder_config_holds_the_paper_scenario_across_processes_in_lockstep(tmp_path):
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor('events', context)
    monitor = Monitor(context)
    reference = ReferencePublisher(context, paper_trajectory_msg(SECONDS + 1.0))
    for node in (monitor, reference):
        executor.add_node(node)
    res = f'[{RESOLUTION!r}, {RESOLUTION!r}, {RESOLUTION!r}]'
    procs = [_start(tmp_path, 'sim', [
        'vsj-sim', '--ros-args', '--params-file', f'{CONFIG}/compact_vsa.yaml',
        '-p', 'mode:=lockstep', '-p', f'rate_hz:={RATE}', '-p', 'voltage_limit:=24.0',
        '-p', f'encoder_resolution:={res}', '-p', 'velocity_source:=difference'])]
    try:
        assert spin_serving(executor, reference, lambda: monitor.states, 60.0), \
            'simulator not discovered'
        procs.append(_start(tmp_path, 'ppc', [
            'vsj-ppc', '--ros-args', '--params-file', ENCODER, '-p', 'use_sim_time:=true']))
        assert spin_serving(executor, reference, lambda: monitor.signals and
                            monitor.signals[-1][IDX['t']] >= SECONDS - 1e-9, 300.0), \
            'the loop did not run 10 s'
        rows = monitor.signal_array()
        x = np.array([s[1] for s in monitor.states])
    finally:
        stop(procs)
        close_executor(executor, context)
    rows = rows[rows[:, IDX['t']] <= SECONDS + 1e-9]
    assert len(rows) == int(SECONDS * RATE) + 1
    # What the controller saw are encoder readings: whole counts of the resolution.
    counts = x[:, [0, 2, 4]] / RESOLUTION
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6
    worst = {lp: float(np.max(np.abs(rows[:, IDX[f'ratio_{lp}']]))) for lp in PPC_LOOPS}
    assert rows[-1, IDX['violations_total']] == 0, worst
    assert all(v < 1.0 for v in worst.values()), worst
    assert worst['q'] <= 0.8 and worst['theta_k'] <= 0.8
    # The batch simulator with the same sensors gives the same run, to an encoder count: the
    # node follows the reference interpolated from a sampled trajectory, and a last-bit
    # difference flips a count somewhere (one count is RESOLUTION / rho_inf = 0.038 of e/rho).
    ppc = PPCParams.from_yaml(ENCODER)
    sensors = {'encoder_resolution': [RESOLUTION] * 3, 'velocity_source': 'difference'}
    ref = batch.simulate(ppc, batch.model.TABLE_I, 'paper', rate_hz=RATE, duration=SECONDS,
                         voltage_limit=24.0, **sensors)
    assert ref.ok[0]
    count = RESOLUTION / 0.01
    assert ref.max_ratio['q'][0] == pytest.approx(worst['q'], abs=count)
    assert ref.max_ratio['theta_k'][0] == pytest.approx(worst['theta_k'], abs=count)
    # The same gains under the paper's law (no integral action) lose the funnels.
    paper = batch.simulate(dataclasses.replace(ppc, theta_r_integral=0.0), batch.model.TABLE_I,
                           'paper', rate_hz=RATE, duration=SECONDS, voltage_limit=24.0,
                           early_stop=True, **sensors)
    assert not paper.ok[0]
    print(f'\n14-bit encoders, differenced velocities, lockstep across processes: worst '
          f'|e|/rho {worst}; paper law, same gains: {paper.first(0)}')

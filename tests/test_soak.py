"""Soak: simulated minutes in lockstep on a periodic reference (10 by default; `make test` runs 2).

Simulator, controller and a counting monitor in one process on the EventsExecutor (the
fastest loop here). Checked: no funnel violation and nothing non-finite over the whole run;
memory bounded (RSS from /proc/self/status and the gc object count after a warm-up and at
the end; tracemalloc's retained Python allocations over the last 30 simulated seconds --
tracing every allocation slows the loop ~4x, so not over the whole run); no growing queues (the loop never
stalls, so the simulator never republishes; the monitor, on bounded keep-last queues, has
received every step at the end; the law's event log is bounded).

Configuration: 1 kHz, 24 V, the tuned gains (config/ppc_1khz_exact.yaml) or, without that file,
tests/data/ppc_soak_1khz.yaml (see `soak_config`).
VSJ_SOAK_SECONDS sets the simulated length (default 600; `make test` 40, `make soak` 600).
"""
import gc
import os
import time
import tracemalloc

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from sensor_msgs.msg import JointState
from rclpy.qos import QoSProfile, ReliabilityPolicy

from faultutil import IDX, TUNED_1KHZ, ReferencePublisher, holding_config, overrides
from vsj_msgs_py import contract
from vsj_msgs_py.env import close_executor, make_executor
from vsj_msgs_py.params import load_params_file
from vsj_msgs_py.views import stamp_ns, trajectory_msg
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_ppc_ros.reference import sampled
from vsj_sim_ros.sim_node import VsjSimNode

SOAK_S = float(os.environ.get('VSJ_SOAK_SECONDS', '600'))
WARMUP_S = min(60.0, SOAK_S / 10.0)
CHUNK_S = 60.0
TRACE_S = min(30.0, SOAK_S / 10.0)
_Q = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)


def soak_reference(t):
    """q_d: the paper's 1 + 0.1745 sin t (period 2 pi s); theta_kd: 2.15 + 0.1 sin(2 pi t /
    20) rad (period 20 s, stiffness 170 -> 110..290 Nm/rad)."""
    t = np.asarray(t, dtype=float)
    return 1.0 + 0.1745 * np.sin(t), 2.15 + 0.1 * np.sin(2.0 * np.pi * t / 20.0)


# [rad] Its theta_kd reaches 2.05 rad, below the shipped envelope (reference_envelope.
# theta_k_range); the soak widens the envelope's lower end to this, for its own reference.
SOAK_THETA_K_MIN = 2.0


SOAK_GAINS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data',
                          'ppc_soak_1khz.yaml')


def soak_config():
    """The tuned 1 kHz gains (config/ppc_1khz_exact.yaml) with 24 V; without them the soak's own
    1 kHz / 24 V gains (tests/data/ppc_soak_1khz.yaml: hold this reference, nominal plant,
    nothing more). The paper's gains are verified on the paper's scenario at 2 and 10 kHz with
    24 V (docs/findings.md#sampling-rate), not on this reference, and at 2 kHz they broke on
    other references (docs/findings.md#gains-and-references); at 10 kHz the soak would take
    10x the steps."""
    if os.path.exists(TUNED_1KHZ):
        return holding_config()
    params = {k: v for k, v in load_params_file(SOAK_GAINS, 'vsj_ppc').items()}
    params['voltage_limit'] = 24.0
    return 1000.0, 24.0, params, '1 kHz soak gains (tests/data/ppc_soak_1khz.yaml), 24 V'


class Counter(Node):
    """Counts and maxima only (bounded memory, whatever the length of the run)."""

    def __init__(self, context):
        super().__init__('soak_counter', context=context)
        self.rows = self.states = self.nonfinite = 0
        self.violations_total = 0.0
        self.max_ratio = {lp: 0.0 for lp in contract.PPC_LOOPS}
        self.last_t = None
        self._ratio_idx = [(lp, IDX[f'ratio_{lp}']) for lp in contract.PPC_LOOPS]
        self._iv = IDX['violations_total']
        self.last_stamp = None
        self.create_subscription(Float64MultiArray, contract.TOPIC_PPC_SIGNALS, self._on_sig, _Q)
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self._on_state, _Q)

    def _on_sig(self, msg):
        d = msg.data
        self.rows += 1
        if not np.all(np.isfinite(d)):
            self.nonfinite += 1
        m = self.max_ratio
        for lp, i in self._ratio_idx:
            r = abs(d[i])
            if r > m[lp]:
                m[lp] = r
        self.violations_total = d[self._iv]
        self.last_t = d[0]

    def _on_state(self, msg):
        stamp = stamp_ns(msg)
        if stamp != self.last_stamp:
            self.states += 1
            self.last_stamp = stamp


def _rss_kb():
    with open('/proc/self/status', encoding='ascii') as fh:
        for line in fh:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return 0


@pytest.mark.slow
def test_soak_lockstep_no_violation_bounded_memory_no_growing_queues():
    rate, vlim, ppc_params, label = soak_config()
    env = Envelope.from_params(ppc_params)
    ppc_params.update(env.scaled(theta_k_range=(SOAK_THETA_K_MIN, env.theta_k_range[1]))
                      .params())
    traj = sampled(soak_reference, SOAK_S + 30.0, 0.01)       # velocities: C1 Hermite, 10 ms
    ref = trajectory_msg(traj.times, traj.positions[:, 0], traj.positions[:, 1],
                         traj.velocities[:, 0], traj.velocities[:, 1])
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor('events', context)
    try:
        sim = VsjSimNode(context=context, parameter_overrides=overrides(
            {'mode': 'lockstep', 'rate_hz': rate, 'voltage_limit': vlim}))
        ppc = VsjPpcNode(context=context, parameter_overrides=overrides(
            {**ppc_params, 'use_sim_time': True}))
        counter = Counter(context)
        publisher = ReferencePublisher(context, ref)
        for node in (sim, ppc, counter, publisher):
            executor.add_node(node)
        del traj, ref

        def run_to(sim_s, timeout_s):
            target = int(round(sim_s * rate))
            deadline = time.monotonic() + timeout_s
            while sim.step_index < target:
                publisher.poll()
                if time.monotonic() > deadline:
                    raise TimeoutError(f'soak at step {sim.step_index} of {target}')
                executor.spin_once(timeout_sec=0.01)

        t_start = time.monotonic()
        run_to(WARMUP_S, 120.0 + WARMUP_S * rate / 300.0)
        gc.collect()
        rss0, objects0 = _rss_kb(), len(gc.get_objects())
        republished0 = sim.stats['republished']          # while waiting for activation
        chunks = []

        def chunk(to_s):
            t0 = time.monotonic()
            run_to(to_s, 120.0 + CHUNK_S * rate / 100.0)
            chunks.append((to_s, time.monotonic() - t0, _rss_kb()))
        sim_s, trace_from = WARMUP_S, SOAK_S - TRACE_S
        while sim_s < trace_from - 1e-9:
            sim_s = min(sim_s + CHUNK_S, trace_from)
            chunk(sim_s)
        # tracemalloc slows every allocation ~4x: trace the last TRACE_S only.
        tracemalloc.start()
        traced0, _ = tracemalloc.get_traced_memory()
        chunk(SOAK_S)
        # Drain: every state and signals row arrives (nothing left queued).
        steps = sim.step_index
        deadline = time.monotonic() + 10.0
        while counter.rows < steps - 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        traced1, traced_peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        gc.collect()
        rss1, objects1 = _rss_kb(), len(gc.get_objects())
        wall = time.monotonic() - t_start
        stats, sim_stats = ppc.stats, sim.stats
        events = len(ppc.controller.violation_events)
    finally:
        close_executor(executor, context)
    per_chunk = ', '.join(f'{s:.0f}s:{w:.0f}s/{r / 1024:.0f}MB' for s, w, r in chunks)
    print(f'\nsoak {SOAK_S:g} s simulated ({label}, {steps} steps) in {wall:.0f} s wall '
          f'({steps / wall:.0f} steps/s); RSS {rss0 / 1024:.1f} -> {rss1 / 1024:.1f} MB, '
          f'traced {traced0 / 1e6:.2f} -> {traced1 / 1e6:.2f} MB (peak '
          f'{traced_peak / 1e6:.2f}), gc objects {objects0} -> {objects1}; max |e/rho| '
          f'{ {k: round(v, 3) for k, v in counter.max_ratio.items()} }; chunks {per_chunk}')
    assert steps == int(round(SOAK_S * rate))
    # No violation, nothing non-finite, every step answered and seen.
    assert counter.violations_total == 0 and sum(stats['violations'].values()) == 0
    assert counter.nonfinite == 0
    assert counter.max_ratio['q'] < 1.0 and counter.max_ratio['theta_k'] < 1.0
    assert stats['activations'] == 1 and stats['stale_states'] == 0
    assert stats['rejected_references'] == {} and stats['references_outside_envelope'] == 0
    assert stats['commands'] == steps and counter.rows >= steps - 1
    # No growing queues: the loop never stalled, nothing is left behind.
    assert sim_stats['republished'] == republished0 and stats['repeated_stamps'] == 0
    assert counter.states >= steps - 1 and events == 0
    # Memory bounded: after warm-up RSS and the number of Python objects do not grow with
    # the run; Python allocations retained over the traced window stay below 1 MB (a
    # per-step leak of 40 bytes would exceed it at 1 kHz; what is retained here, ~0.23 MB,
    # is rclpy's per-type caches, the same after 10k and after 100k traced steps).
    assert traced1 - traced0 < 1_000_000, (traced0, traced1)
    assert rss1 - rss0 < 20 * 1024, (rss0, rss1)
    assert objects1 - objects0 < 5000, (objects0, objects1)

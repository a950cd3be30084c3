"""`vsj-bench`: performance of the ROS loop on the real nodes, with a plain rclpy baseline.

Measured in one run (JSON to stdout or --out, and a human table on stderr):
  * ping-pong baseline: JointState out, Float64MultiArray back, two processes, reliable
    depth 1 (the contract's QoS), for each executor: round trips/s, latency p50/p99;
  * simulator-only lockstep (vsj-sim driven by a constant-voltage LockstepDriver), one
    and two processes;
  * lockstep closed loop (vsj-sim + vsj-ppc on the paper reference at 1 kHz sim time):
    one process (one executor) and two processes (simulator in its own process):
    steps/s, real-time factor at 1 kHz, ratio to the ping-pong baseline;
  * real time at 1 kHz (vsj_bringup.rt_run), for each of --layouts (two processes, and
    composed in vsj-loop), --runs times for --realtime-seconds: periods on time (the
    command arrived within the period of its state), state-to-command latency p50/p99/max,
    arrival-delay distribution, violations per minute and the time to the first, the
    controller's loop-thread CPU on the long reference sent half way; beside each run
    the host's floor in the same window (`rt_run`'s `host_probe`: a plain sleeping probe
    at the loop's rate and scheduling class) and the loop's late fraction, answer-delay
    p99 and stalls as ratios to the probe's (`--no-host-probe`: without it); with
    `--observers none,record` (any of rt_run.OBSERVERS) each run is repeated once per
    observer beside the loop, interleaved, so that what watching costs is an A/B pair
    measured in the same hour; `--samplings grid,wake` likewise for the simulator's
    sampling (vsj_sim_ros.timing);
  * machine info.
`--quick` shortens every part so the whole run takes under a minute. One progress line on
stderr names the running part (`--no-progress` hides it). With --out FILE.json, beside it
FILE.png (`plot`): the real-time period, jitter and state-to-command latency (p50, p99, max)
against the 1 ms period, the ping-pong latencies, and the lockstep throughputs against real
time at 1 kHz; the last lines (stderr) name both.
"""
import argparse
import itertools
import json
import os
import subprocess
import sys
import time

import numpy as np

from vsj_bringup import rt_run
from vsj_sim_ros.timing import SAMPLINGS
from vsj_bringup.procs import bin_path, stop
from vsj_studies import report
from vsj_studies.report import new_figure, print_written, progress_bar, save_figure

CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), 'config')


def _ppc_config():
    """The 1 kHz tuned gains when shipped, else the paper's."""
    tuned = os.path.join(CONFIG_DIR, 'ppc_1khz.yaml')
    return tuned if os.path.exists(tuned) else os.path.join(CONFIG_DIR, 'ppc_paper.yaml')


# --- ping-pong baseline ------------------------------------------------------------------------
def _pong(executor_kind):
    """Subprocess side: answer each JointState with a Float64MultiArray."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsj_msgs_py import qos
    from vsj_msgs_py.env import make_executor, use_localhost_discovery

    use_localhost_discovery()
    rclpy.init()
    node = Node('bench_pong')
    reply = Float64MultiArray(data=[0.0, 0.0])
    pub = node.create_publisher(Float64MultiArray, '/bench/pong', qos.COMMAND_QOS)
    node.create_subscription(JointState, '/bench/ping', lambda m: pub.publish(reply),
                             qos.STATE_QOS)
    ex = make_executor(executor_kind)
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def pingpong(executor_kind, n):
    """Round trips/s and latency of the plain rclpy baseline, two processes."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from vsj_msgs_py import qos
    from vsj_msgs_py.env import make_executor
    from vsj_msgs_py.views import joint_state_msg

    proc = subprocess.Popen([sys.executable, '-m', 'vsj_bringup.bench', '--pong',
                             '--executor', executor_kind])
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('bench_ping', context=context)
    ex = make_executor(executor_kind, context)
    try:
        got = [0]
        msg = joint_state_msg((1.0, 0.0, 1.0, 0.0, 2.0, 0.0), (0.0, 0.0, 0.0), 0)
        pub = node.create_publisher(JointState, '/bench/ping', qos.STATE_QOS)
        node.create_subscription(Float64MultiArray, '/bench/pong',
                                 lambda m: got.__setitem__(0, got[0] + 1), qos.COMMAND_QOS)
        ex.add_node(node)
        deadline = time.monotonic() + 30.0
        while (pub.get_subscription_count() == 0 or got[0] == 0) and \
                time.monotonic() < deadline:
            pub.publish(msg)                       # until the pong answers
            ex.spin_once(timeout_sec=0.05)
        lat = np.empty(n)
        for i in range(n):
            want = got[0] + 1
            t0 = time.perf_counter()
            pub.publish(msg)
            while got[0] < want:
                ex.spin_once(timeout_sec=1.0)
            lat[i] = time.perf_counter() - t0
        return {'executor': executor_kind, 'round_trips': n,
                'round_trips_per_s': float(n / lat.sum()),
                'latency_p50_us': float(np.percentile(lat, 50) * 1e6),
                'latency_p99_us': float(np.percentile(lat, 99) * 1e6)}
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop([proc])


# --- lockstep ------------------------------------------------------------------------------------
def _lockstep_nodes(context, steps, with_sim=True):
    from rclpy.parameter import Parameter

    from vsj_bringup.harness import ReferencePublisher, paper_trajectory_msg
    from vsj_ppc_ros.law import PPCParams
    from vsj_ppc_ros.ppc_node import VsjPpcNode
    from vsj_sim_ros.sim_node import VsjSimNode

    ppc_values = PPCParams.from_yaml(_ppc_config()).to_flat_dict()
    ppc = VsjPpcNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in ppc_values.items()])
    nodes = [ppc, ReferencePublisher(context, paper_trajectory_msg(steps / 1000.0 + 1.0))]
    if with_sim:
        nodes.append(VsjSimNode(context=context, parameter_overrides=[
            Parameter('mode', value='lockstep'), Parameter('rate_hz', value=1000.0)]))
    return nodes


def _throughput(executor_kind, steps, processes, sim_params, make_nodes, measure):
    """Lockstep throughput of the nodes `make_nodes(context)` on one executor [steps/s].

    With processes == 2, vsj-sim runs in its own process with `sim_params` (ROS `-p`
    assignments). `measure(ex, nodes)` spins until the run is over and returns steps/s.
    """
    import rclpy

    from vsj_msgs_py.env import make_executor

    procs = []
    if processes == 2:
        params = [arg for p in sim_params for arg in ('-p', p)]
        procs.append(subprocess.Popen([bin_path('vsj-sim'), '--executor', executor_kind,
                                       '--ros-args', *params],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    context = rclpy.Context()
    rclpy.init(context=context)
    ex = make_executor(executor_kind, context)
    nodes = make_nodes(context)
    try:
        for node in nodes:
            ex.add_node(node)
        sps = measure(ex, nodes)
        return {'executor': executor_kind, 'processes': processes, 'steps': steps,
                'steps_per_s': float(sps), 'real_time_factor_at_1khz': float(sps / 1000.0)}
    finally:
        ex.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop(procs)


def lockstep(executor_kind, steps, processes):
    """Closed-loop lockstep throughput [steps/s] at 1 kHz sim time, 1 or 2 processes."""

    def measure(ex, nodes):
        ppc, ref = nodes[0], nodes[1]
        deadline = time.monotonic() + 60.0
        while ppc.stats['states'] < 100 and time.monotonic() < deadline:
            ref.try_send()
            ex.spin_once(timeout_sec=0.05)
        k0, t0 = ppc.stats['states'], time.perf_counter()
        while ppc.stats['states'] < k0 + steps and time.monotonic() < deadline + 600:
            ex.spin_once(timeout_sec=1.0)
        return (ppc.stats['states'] - k0) / (time.perf_counter() - t0)

    return _throughput(executor_kind, steps, processes, ('mode:=lockstep', 'rate_hz:=1000.0'),
                       lambda context: _lockstep_nodes(context, steps, with_sim=processes == 1),
                       measure)


def sim_only(executor_kind, steps, processes):
    """Simulator-only lockstep throughput: vsj-sim driven by a LockstepDriver (constant
    voltage), in one process or with the simulator in its own process [steps/s]."""
    from rclpy.parameter import Parameter

    from vsj_sim_ros.driver import LockstepDriver, constant_policy
    from vsj_sim_ros.sim_node import VsjSimNode

    def make_nodes(context):
        nodes = [LockstepDriver(steps, constant_policy(3.503, 0.788), context=context)]
        if processes == 1:
            nodes.append(VsjSimNode(context=context, parameter_overrides=[
                Parameter('mode', value='lockstep')]))
        return nodes

    def measure(ex, nodes):
        deadline = time.monotonic() + 60.0 + steps / 100.0
        while not nodes[0].done.done() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        return nodes[0].steps_per_second()

    return _throughput(executor_kind, steps, processes, ('mode:=lockstep',), make_nodes,
                       measure)


# --- real time -----------------------------------------------------------------------------------
def realtime(executor_kind, seconds, rt_priority=0, layout='two-process', save=None,
             command_timing='arrival', ppc_params=None, host_probe=True, observer='none',
             sampling='grid'):
    """1 kHz real time (vsj_bringup.rt_run): the simulator and the controller as two
    processes or composed (vsj-loop), the paper reference from this process and, half way,
    the same reference again as 10,001 points at 1 kHz (the cost of a long reference);
    `host_probe`: the host's floor beside it, `observer`: a watcher of the states beside
    it, `sampling`: the simulator's (rt_run.run's)."""
    res = rt_run.run(seconds, layout=layout, ppc_params=ppc_params or _ppc_config(),
                     command_timing=command_timing, long_reference_at=seconds / 2.0,
                     executor=executor_kind, rt_priority=rt_priority, host_probe=host_probe,
                     observer=observer, sampling=sampling)
    if save:
        rt_run.save_arrays(res, save)
        res['saved'] = save
    res.pop('arrays')
    timing = res.pop('sim_timing')
    res.update({k: timing.get(k) for k in ('achieved_rate_hz', 'jitter', 'states',
                                           'states_before_first_command',
                                           'commands_in_time_fraction')})
    res['period'] = timing.get('period')
    res['latency'] = timing.get('latency')            # state-to-command, as the simulator sees
    res['funnel_violations'] = int(float(res['ppc'].get('violations_total') or 0))
    return res


def machine_info():
    """report.machine_info, with the rclpy version and the rmw implementation."""
    import importlib.metadata as md
    return {**report.machine_info(), 'rclpy': md.version('ros-jazzy-rclpy'),
            'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)')}


def run(quick=False, executors=('events', 'single'), realtime_seconds=None, rt_priority=0,
        layouts=('two-process', 'composed'), runs=1, realtime_only=False, save_dir=None,
        command_timing='arrival', ppc_params=None, progress=False, host_probe=True,
        observers=('none',), samplings=('grid',)):
    """Every part of the module docstring; returns the JSON dict. `progress`: one line on
    stderr naming the running part; `host_probe`: the host's floor beside each real-time
    run; `observers`, `samplings`: each real-time run once per observer and simulator
    sampling, in this order."""
    n_ping = 2000 if quick else 20000
    n_lock = 3000 if quick else 30000
    rt_s = realtime_seconds or (5.0 if quick else 60.0)
    out = {'machine': machine_info(), 'quick': quick, 'pingpong': [], 'sim_only': [],
           'lockstep': [], 'realtime': []}
    if save_dir:
        os.makedirs(save_dir, exist_ok=True)
    parts = ((0 if realtime_only else 5 * len(executors))
             + len(layouts) * runs * len(observers) * len(samplings))
    bar = progress_bar(parts, 'vsj-bench', 'part', progress)
    try:
        for kind in () if realtime_only else executors:
            bar.set_description(f'vsj-bench ping-pong {kind}')
            out['pingpong'].append(pingpong(kind, n_ping))
            bar.update(1)
            base = out['pingpong'][-1]['round_trips_per_s']
            for processes in (1, 2):
                for key, fn in (('sim_only', sim_only), ('lockstep', lockstep)):
                    bar.set_description(f'vsj-bench {key} {kind} {processes} proc')
                    res = fn(kind, n_lock, processes)
                    res['ratio_to_pingpong'] = res['steps_per_s'] / base
                    out[key].append(res)
                    bar.update(1)
        for layout in layouts:
            for i in range(runs):
                for obs, sampling in itertools.product(observers, samplings):
                    bar.set_description(f'vsj-bench real time {layout} {i + 1}/{runs}, '
                                        f'{rt_s:g} s{_beside(obs, sampling)}')
                    name = '_'.join([layout] + [v for v in (obs, sampling)
                                                if v not in ('none', 'grid')])
                    save = os.path.join(save_dir, f'{name}_{i}.npz') if save_dir else None
                    out['realtime'].append(realtime(executors[0], rt_s, rt_priority, layout,
                                                    save, command_timing, ppc_params,
                                                    host_probe, obs, sampling))
                    bar.write(_realtime_line(out['realtime'][-1]), file=sys.stderr)
                    bar.update(1)
    finally:
        bar.close()
    return out


def _beside(observer, sampling):
    """What a real-time run had beside the default (no observer, grid sampling), as text."""
    return (('' if observer == 'none' else f', {observer} beside')
            + ('' if sampling == 'grid' else f', sampling {sampling}'))


def _realtime_line(r):
    lat, d = r.get('latency_us') or {}, r.get('arrival_delay_us') or {}
    first = r.get('time_to_first_violation_s')
    beside = _beside((r.get('observer') or {}).get('kind', 'none'), r.get('sampling', 'grid'))
    return (f"real time  {r['layout']:>11} {r['rate_hz']:g} Hz {r['seconds']:g} s "
            f"({r['ppc_config']}, {r['command_timing']}{beside}): periods on time "
            f"{100 * (r.get('on_time_fraction') or 0):.2f} %, latency p50/p99/max "
            f"{lat.get('p50', float('nan')):.0f}/{lat.get('p99', float('nan')):.0f}/"
            f"{lat.get('max', float('nan')):.0f} us, arrival delay p50/p99/max "
            f"{d.get('p50', float('nan')):.0f}/{d.get('p99', float('nan')):.0f}/"
            f"{d.get('max', float('nan')):.0f} us, violations/min "
            f"{r.get('violations_per_minute', float('nan')):.0f}, first violation "
            f"{'none' if first is None else f'{first:.3f} s'}, outputs within spec "
            f"{100 * r.get('outputs_within_spec_fraction', float('nan')):.3f} % "
            f"({r.get('output_excursions', 0)} excursions, longest "
            f"{r.get('longest_output_excursion_s', float('nan')):.3f} s), reference loop CPU "
            f"max {_us(r['ppc'].get('reference_loop_cpu_max_us'))}{_probe_part(r)}")


def _us(value):
    """A duration [us] as printed: '131 us', or 'n/a' when the node did not report it (the
    value may come as the text of a /diagnostics key)."""
    try:
        return f'{float(value):.0f} us'
    except (TypeError, ValueError):
        return 'n/a'


def _probe_part(r):
    """The host probe's part of a real-time line: the loop's figures beside the probe's
    and their ratios ('' without a probe)."""
    probe = r.get('host_probe')
    if not probe:
        return ''
    if 'error' in probe:
        return f"; host probe failed: {probe['error'][:200]}"
    loop, q, nan = r.get('loop_late') or {}, r['ratio_to_probe'], float('nan')
    x = {k: 'n/a' if v is None else f'x{v:.2f}' for k, v in q.items()}
    met = {True: 'met', False: 'missed', None: 'n/a'}[r.get('late_target_met')]
    return (f"; beside the host probe (loop | probe | ratio): late > 1 ms "
            f"{100 * loop.get('late_fraction', nan):.3f} | {100 * probe['late_fraction']:.3f} % "
            f"| {x['late_fraction']} (target x{rt_run.LATE_RATIO_TARGET:g}: {met}), "
            f"answer delay / lateness p99 "
            f"{(r.get('answer_delay_us') or {}).get('p99', nan) / 1e3:.3f} | "
            f"{probe['lateness_ms']['p99']:.3f} ms | {x['answer_delay_p99']}, stalls "
            f"{loop.get('stalls', 'n/a')} | {probe['stalls']} | {x['stalls']}, longest "
            f"stall {loop.get('longest_stall_ms', nan):g} | {probe['longest_stall_ms']:g} ms | "
            f"{x['longest_stall']}, probe > 2.5 ms {100 * probe['very_late_fraction']:.3f} %"
            f"{_steal_part(r.get('late_by_steal'))}")


def _steal_part(classes):
    """The loop's and the probe's late fractions by the CPU steal of their seconds
    (`rt_run.loop_by_steal`), as printed ('' without them)."""
    if not classes:
        return ''

    def pc(v):
        return 'n/a' if v is None else f'{100 * v:.1f}'
    return ('; late > 1 ms by CPU steal (loop | probe, seconds): ' + ', '.join(
        f"{c['steal']}: {pc(c['loop_late_fraction'])} | {pc(c['probe_late_fraction'])} % "
        f"({c['seconds']} s)" for c in classes))


def figure_path(out):
    """Where the figure of a run writing its JSON to `out` goes: beside it, FILE.png."""
    return os.path.splitext(os.fspath(out))[0] + '.png'


def plot(res, path):
    """The distributions the JSON holds, as PNG at `path` (returns it): left, per real-time
    run its tick period, period jitter and state-to-command latency as p50 / p99 / max [us]
    against the 1 ms period; middle, the ping-pong round-trip latency p50 / p99 per executor
    [us]; right, the lockstep throughputs [steps/s] against real time at 1 kHz."""
    fig, axes = new_figure(1, 3, (14.0, 4.2))
    ax = axes[0, 0]
    names = ('period', 'jitter', 'latency')
    for j, r in enumerate(res['realtime']):
        for i, name in enumerate(names):
            stats = r.get(name) or {}
            ys = [stats.get(k) for k in ('p50_us', 'p99_us', 'max_us')]
            for y, marker, label in zip(ys, ('o', 's', '^'), ('p50', 'p99', 'max')):
                if y is not None:
                    ax.plot(i + 0.15 * j, y, marker, color=f'C{("p50", "p99", "max").index(label)}',
                            label=label if (i, j) == (0, 0) else None)
    ax.axhline(1000.0, color='k', ls='--', lw=0.8, label='period 1 ms')
    ax.set_xticks(range(len(names)), ['tick period', 'period jitter', 'state-to-command\nlatency'])
    ax.set_yscale('log')
    ax.set_ylabel('[us]')
    rt = res['realtime'][0] if res['realtime'] else {}
    ax.set_title(f'real time at 1 kHz, {rt.get("seconds", 0):g} s, '
                 f'{100 * rt.get("commands_in_time_fraction", 0):.1f} % of commands in time',
                 fontsize=9)
    ax = axes[0, 1]
    for i, p in enumerate(res['pingpong']):
        ax.bar(i - 0.2, p['latency_p50_us'], 0.4, color='C0', label='p50' if i == 0 else None)
        ax.bar(i + 0.2, p['latency_p99_us'], 0.4, color='C1', label='p99' if i == 0 else None)
    ax.set_xticks(range(len(res['pingpong'])), [p['executor'] for p in res['pingpong']])
    ax.set_ylabel('round-trip latency [us]')
    ax.set_title('ping-pong baseline (two processes)', fontsize=9)
    ax = axes[0, 2]
    bars = [(f"{key.replace('_', ' ')}\n{r['executor']}, {r['processes']} proc", r['steps_per_s'])
            for key in ('sim_only', 'lockstep') for r in res[key]]
    ax.bar(range(len(bars)), [v for _, v in bars], color='C2')
    ax.axhline(1000.0, color='k', ls='--', lw=0.8, label='real time at 1 kHz')
    ax.set_xticks(range(len(bars)), [n for n, _ in bars], fontsize=7, rotation=30)
    ax.set_ylabel('lockstep throughput [steps/s]')
    ax.set_title('lockstep (1 kHz sim time)', fontsize=9)
    for ax in axes[0]:
        ax.grid(True, alpha=0.3, axis='y')
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=110)


def table(res):
    lines = [f"machine: {res['machine']['cpus']} cores, Python {res['machine']['python']}, "
             f"rclpy {res['machine']['rclpy']}"]
    for p in res['pingpong']:
        lines.append(f"ping-pong  {p['executor']:>6}: {p['round_trips_per_s']:8.0f} round "
                     f"trips/s  p50 {p['latency_p50_us']:.0f} us  p99 "
                     f"{p['latency_p99_us']:.0f} us")
    for key, label in (('sim_only', 'sim only'), ('lockstep', 'lockstep')):
        for r in res[key]:
            lines.append(f"{label:<10} {r['executor']:>6}, {r['processes']} proc: "
                         f"{r['steps_per_s']:8.0f} steps/s  RTF@1kHz "
                         f"{r['real_time_factor_at_1khz']:.2f}  x{r['ratio_to_pingpong']:.2f} "
                         "ping-pong")
    lines += [_realtime_line(r) for r in res['realtime']]
    return '\n'.join(lines)


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='whole run under a minute')
    parser.add_argument('--out', help='write the JSON here (default: stdout)')
    parser.add_argument('--executor', choices=('events', 'single', 'both'), default='both')
    parser.add_argument('--realtime-seconds', type=float, help='default 60 (5 with --quick)')
    parser.add_argument('--rt-priority', type=int, default=0,
                        help='real-time part: SCHED_FIFO priority of simulator and controller')
    parser.add_argument('--layouts', default='two-process,composed',
                        help='real-time layouts, comma list of two-process, composed, '
                             'composed-topics')
    parser.add_argument('--runs', type=int, default=1, help='real-time runs per layout')
    parser.add_argument('--realtime-only', action='store_true',
                        help='only the real-time part')
    parser.add_argument('--save-dir', help='write each real-time run\'s arrays (.npz: '
                        'per-command timing, signals, answer delays) here')
    parser.add_argument('--command-timing', default='arrival',
                        choices=('arrival', 'next_period', 'retroactive'))
    parser.add_argument('--ppc-params', help='controller params file (default '
                        'config/ppc_1khz.yaml)')
    parser.add_argument('--observers', default='none',
                        help='real-time part: comma list of ' + ', '.join(rt_run.OBSERVERS) +
                             ': each run once per observer of the states beside the loop '
                             '(default none)')
    parser.add_argument('--samplings', default='grid',
                        help='real-time part: comma list of the simulator\'s sampling, grid '
                             'and/or wake: each run once per sampling (default grid)')
    parser.add_argument('--no-host-probe', dest='host_probe', action='store_false',
                        help='real-time part: without the host probe beside each run')
    parser.add_argument('--pong', action='store_true', help=argparse.SUPPRESS)
    report.add_progress_argument(parser)
    opts = parser.parse_args(args)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if opts.pong:
        _pong(opts.executor)
        return 0
    executors = ('events', 'single') if opts.executor == 'both' else (opts.executor,)
    layouts = tuple(x for x in opts.layouts.split(',') if x)
    bad = [x for x in layouts if x not in rt_run.LAYOUTS]
    if bad:
        parser.error(f'--layouts {opts.layouts}: each one of {", ".join(rt_run.LAYOUTS)}')
    observers = tuple(x for x in opts.observers.split(',') if x)
    if not observers or any(x not in rt_run.OBSERVERS for x in observers):
        parser.error(f'--observers {opts.observers}: each one of {", ".join(rt_run.OBSERVERS)}')
    samplings = tuple(x for x in opts.samplings.split(',') if x)
    if not samplings or any(x not in SAMPLINGS for x in samplings):
        parser.error(f'--samplings {opts.samplings}: each one of {", ".join(SAMPLINGS)}')
    res = run(opts.quick, executors, opts.realtime_seconds, opts.rt_priority, layouts,
              opts.runs, opts.realtime_only, opts.save_dir, opts.command_timing,
              opts.ppc_params, opts.progress, opts.host_probe, observers, samplings)
    print(table(res), file=sys.stderr)
    text = json.dumps(res, indent=2)
    if not opts.out:
        print(text, flush=True)
        print_written()
        return 0
    with open(opts.out, 'w', encoding='utf-8') as fh:
        fh.write(text)
    print_written([plot(res, figure_path(opts.out))], [opts.out])
    return 0


if __name__ == '__main__':
    sys.exit(main())

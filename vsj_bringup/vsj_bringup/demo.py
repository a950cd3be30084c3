"""`vsj-demo`: a scenario end to end in one process.

    vsj-demo --config config/scenario_paper.yaml --out runs/paper [--duration S] [--rate HZ]
             [--realtime] [--voltage-limit V] [--executor events|single] [--overwrite]
             [--no-progress]

Simulator, controller, reference and recorder run as nodes in one executor: lockstep by
default (as fast as the machine allows, bit-reproducible), `--realtime` for wall-clock
pacing. The run is recorded to DIR/bag (MCAP), analysed into DIR/metrics.json and
DIR/figures/*.png, and the metrics are printed as a table. A scenario on the paper's
reference (`reference: profile: paper`, or `paper_claims: true`) also prints the run beside the
paper's Section IV claims (analyze.paper_claims: measured, paper, holds or not) and stores those
rows in metrics.json under `paper_claims`. One progress line on stderr follows the steps and
the analysis (`--no-progress` hides it); the last lines (stderr) name the bag and
metrics.json (`data: ...`) and every figure (`figures: ...`; the figures of
`vsj_bringup.bag_figures`, funnels with M from the scenario's ppc_params). An existing DIR/bag
is refused unless --overwrite (then DIR/bag, DIR/metrics.json and DIR/figures are replaced).
A scenario whose sim_params have `joints: N` (config/scenario_arm.yaml, the two-joint arm)
records the per-joint topics of N joints and is analysed per joint (vsj_bringup.analyze:
metrics.json with each joint's metrics under `joints`, figures *_joint<i>.png).
"""
import argparse
import json
import os
import shutil
import sys
import time

import yaml

from vsj_bringup.analyze import (analyze, format_metrics, format_paper_claims, paper_claims,
                                 ppc_per_joint, written)
from vsj_msgs_py.env import EXECUTORS, make_executor, use_localhost_discovery
from vsj_msgs_py.params import load_params_file
from vsj_studies.report import add_progress_argument, print_written, progress_bar


def load_scenario(path):
    """Scenario dict with absolute parameter-file paths."""
    with open(path, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh) or {}
    sc = dict(doc.get('scenario') or {})
    base = os.path.dirname(os.path.abspath(path))
    for key in ('sim_params', 'ppc_params'):
        if sc.get(key):
            sc[key] = os.path.join(base, sc[key])
    sc.setdefault('name', os.path.splitext(os.path.basename(path))[0])
    sc.setdefault('duration', 10.0)
    sc.setdefault('rate_hz', 1000.0)
    sc.setdefault('reference', {'profile': 'paper'})
    sc.setdefault('paper_claims', (sc['reference'] or {}).get('profile', 'paper') == 'paper')
    return sc


def _overrides(values):
    """Parameter overrides (an int for a double parameter is accepted by the nodes)."""
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def run_scenario(sc, out_dir, realtime=False, executor_kind='events', progress=True):
    """Run scenario `sc` (see load_scenario); returns the metrics dict."""
    import rclpy

    from vsj_bringup.record import BagRecorder
    from vsj_ppc_ros.ppc_node import VsjPpcNode
    from vsj_ppc_ros.reference_node import VsjReferenceNode
    from vsj_sim_ros.sim_node import VsjSimNode

    rate, duration = float(sc['rate_hz']), float(sc['duration'])
    steps = int(round(duration * rate))
    sim_values = load_params_file(sc['sim_params'], 'vsj_sim') if sc.get('sim_params') else {}
    ppc_values = load_params_file(sc['ppc_params'], 'vsj_ppc') if sc.get('ppc_params') else {}
    sim_values.update(mode='realtime' if realtime else 'lockstep', rate_hz=rate)
    if realtime:
        sim_values['hold_until_command'] = True      # scenario time 0 = activation, as in lockstep
    if 'voltage_limit' in sc:
        sim_values['voltage_limit'] = ppc_values['voltage_limit'] = float(sc['voltage_limit'])
    ppc_values['use_sim_time'] = not realtime
    ref_values = {'duration': duration + 1.0, **(sc.get('reference') or {})}
    joints = int(sim_values.get('joints', 1))

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor(executor_kind, context)
    nodes = []
    try:
        recorder = BagRecorder(os.path.join(out_dir, 'bag'), context=context, joints=joints,
                               parameter_overrides=_overrides({'use_sim_time': not realtime}))
        nodes.append(recorder)
        sim = VsjSimNode(context=context, parameter_overrides=_overrides(sim_values))
        nodes += [sim, VsjPpcNode(context=context, parameter_overrides=_overrides(ppc_values)),
                  VsjReferenceNode(context=context, parameter_overrides=_overrides(ref_values))]
        for node in nodes:
            executor.add_node(node)
        bar = progress_bar(steps, f'{sc["name"]} ({duration:g} s @ {rate:g} Hz)', 'step',
                           progress)
        t0 = time.perf_counter()
        deadline = time.monotonic() + 120.0 + (duration * 3 if realtime else steps / 200.0)
        shown = 0
        while sim.step_index < steps:
            if time.monotonic() > deadline:
                raise RuntimeError(f'scenario stalled at step {sim.step_index} of {steps}')
            executor.spin_once(timeout_sec=0.1)
            if sim.step_index - shown >= 1000:
                bar.update(sim.step_index - shown)
                shown = sim.step_index
        wall = time.perf_counter() - t0
        bar.update(steps - shown)
        bar.close()
        # Stop the loop at the requested step (a lockstep loop would run on while the
        # recorder drains), then let the recorder take what is still in flight.
        executor.remove_node(sim)
        nodes.remove(sim)
        sim.destroy_node()
        recorder.drain(executor)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()          # the recorder closes its bag here
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    ppc = ppc_per_joint(sc['ppc_params']) if sc.get('ppc_params') else None
    return analyze(os.path.join(out_dir, 'bag'), out_dir, wall_time_s=wall, ppc=ppc,
                   progress=progress)


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', required=True, help='scenario YAML')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--duration', type=float, help='simulated time [s]')
    parser.add_argument('--rate', type=float, help='control / simulation rate [Hz]')
    parser.add_argument('--voltage-limit', type=float, help='[V] simulator and controller')
    parser.add_argument('--realtime', action='store_true', help='wall-clock pacing')
    parser.add_argument('--executor', choices=EXECUTORS, default='events')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace DIR/bag, DIR/metrics.json and DIR/figures')
    add_progress_argument(parser)
    opts = parser.parse_args(args)
    sc = load_scenario(opts.config)
    for key, value in (('duration', opts.duration), ('rate_hz', opts.rate),
                       ('voltage_limit', opts.voltage_limit)):
        if value is not None:
            sc[key] = value
    bag_dir = os.path.join(opts.out, 'bag')
    if os.path.exists(bag_dir):
        if not opts.overwrite:
            print(f'vsj-demo: {bag_dir} exists; pass --overwrite to replace the run',
                  file=sys.stderr)
            return 2
        shutil.rmtree(bag_dir)
        shutil.rmtree(os.path.join(opts.out, 'figures'), ignore_errors=True)
        if os.path.exists(os.path.join(opts.out, 'metrics.json')):
            os.unlink(os.path.join(opts.out, 'metrics.json'))
    os.makedirs(opts.out, exist_ok=True)
    use_localhost_discovery()
    mode = 'real time' if opts.realtime else 'lockstep'
    print(f'vsj-demo: scenario {sc["name"]}: {sc["duration"]:g} s at {sc["rate_hz"]:g} Hz '
          f'({mode}), voltage limit {sc.get("voltage_limit", "from the parameter files")} V')
    t_start = time.perf_counter()
    metrics = run_scenario(sc, opts.out, opts.realtime, opts.executor, opts.progress)
    if sc['paper_claims']:
        rows = paper_claims(metrics)
        metrics['paper_claims'] = rows
        with open(os.path.join(opts.out, 'metrics.json'), 'w', encoding='utf-8') as fh:
            json.dump(metrics, fh, indent=2)
            fh.write('\n')
    print(format_metrics(metrics))
    if sc['paper_claims']:
        print(f'vsj-demo: the run beside the paper (Section IV, Figs. 5-7; '
              f'{sc["rate_hz"]:g} Hz, supply {sc.get("voltage_limit", "from the parameter files")}'
              ' V):')
        print(format_paper_claims(rows))
    print(f'vsj-demo: {time.perf_counter() - t_start:.1f} s wall time in all (loop, recording, '
          'analysis, figures)', flush=True)
    figures, data = written(metrics, opts.out)
    print_written(figures, [bag_dir, *data])
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""`vsj-noise-study`: do the funnels hold with real sensors and real command timing?

    vsj-noise-study --configs config/ppc_1khz.yaml,config/ppc_1khz_robust.yaml --rate 1000 \
        [--filters config,none,lowpass,differentiator] [--filter-hz 100] [--laws config,paper] \
        [--delays 0,0.1e-3,...] [--duration 10] [--out DIR] \
        [--workers N | --backend dask --scheduler ADDRESS]

For each configuration, each law (`config`: as the file says; `paper`: the same file with the
integral extension off, theta_r_integral = 0, so an extended configuration is shown beside the
paper's law on the same runs), each velocity filter of the controller (vsj_ppc_ros.filters;
`config`: the file's own filter and cut-off) and
each sensor setting of SENSORS (vsj_sim_ros.sensors: ideal; Gaussian noise 1e-6, 1e-5,
1e-4 rad on the angles, 10x that in rad/s on the velocities; encoders of 14, 16 and 18 bits
on all three angles with velocities by backward difference), the batch simulator (the
node's law, model and sensor code) runs the paper scenario and the 48-member reference
family 'standard' on the nominal plant at --rate with the +-24 V supply, and reports the
share of runs that hold every funnel. With --delays, it also runs the paper scenario with
each constant command delay (hardware timing, BatchSpec.command_delay) and reports the
largest delay that holds. Written: DIR/noise_study.json, DIR/noise_study.md (the tables),
DIR/noise_study.png.
"""
import argparse
import math
import os
import sys
from dataclasses import replace

import numpy as np

from vsj_msgs_py.contract import VOLTAGE_LIMIT
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.report import (add_run_arguments, command_line, new_figure, print_written,
                                save_figure, write_json)

# name -> (noise std on the angles [rad] or 0, encoder bits or None, velocity source)
SENSORS = {
    'ideal': (0.0, None, 'model'),
    'noise 1e-6': (1e-6, None, 'model'),
    'noise 1e-5': (1e-5, None, 'model'),
    'noise 1e-4': (1e-4, None, 'model'),
    'enc18 diff': (0.0, 18, 'difference'),
    'enc16 diff': (0.0, 16, 'difference'),
    'enc14 diff': (0.0, 14, 'difference'),
}
VELOCITY_NOISE_RATIO = 10.0      # [rad/s per rad] velocity noise relative to the angles'


def sensor_fields(name):
    """BatchSpec fields of a sensor setting of SENSORS."""
    std, bits, source = SENSORS[name]
    fields = {'velocity_source': source}
    if std:
        r = VELOCITY_NOISE_RATIO
        fields['noise_std'] = np.array([std, r * std, std, r * std, std, r * std])
    if bits:
        fields['encoder_resolution'] = [2.0 * math.pi / 2 ** bits] * 3
    return fields


def scenario_set():
    """The paper scenario (run 0) and the reference family 'standard', with their x(0)."""
    fam = batch.reference_family('standard')
    refs = batch.References.concat([batch.References.paper(), fam])
    return refs, batch.scenario_states(refs)


LAWS = ('config', 'paper')


def with_filter(ppc, kind, cutoff_hz):
    """ppc with velocity filter `kind` at cutoff_hz [Hz]; 'config' keeps the file's."""
    if kind == 'config':
        return ppc
    return replace(ppc, velocity_filter=kind, velocity_filter_hz=cutoff_hz)


def filter_label(ppc, kind):
    if kind != 'config':
        return kind
    return (ppc.velocity_filter if ppc.velocity_filter == 'none'
            else f'{ppc.velocity_filter} {ppc.velocity_filter_hz:g} Hz')


def laws_of(path, base, laws):
    """(label, PPCParams) per law: the file's; 'paper' only where the file extends the law."""
    out = []
    for law in laws:
        if law not in LAWS:
            raise ValueError(f'law {law!r}: one of {LAWS}')
        if law == 'config':
            out.append((os.path.basename(path), base))
        elif np.any(np.asarray(base.theta_r_integral) > 0.0):
            out.append((f'{os.path.basename(path)}, paper law (k_I = 0)',
                        replace(base, theta_r_integral=0.0)))
    return out


def study(configs, rate_hz=1000.0, filters=('config',), filter_hz=100.0,
          sensors=tuple(SENSORS), duration=10.0, voltage_limit=VOLTAGE_LIMIT, delays=(), workers=1,
          progress=False, laws=('config',)):
    """Rows {config, filter, sensor, paper_held, family_held, family_n} and delay rows."""
    refs, x0 = scenario_set()
    rows, delay_rows = [], []
    for path in configs:
        for label, base in laws_of(path, PPCParams.from_yaml(path), laws):
            _study_one(label, base, filters, filter_hz, sensors, refs, x0, rate_hz, duration,
                       voltage_limit, delays, workers, progress, rows, delay_rows)
    return rows, delay_rows


def _study_one(label, base, filters, filter_hz, sensors, refs, x0, rate_hz, duration,
               voltage_limit, delays, workers, progress, rows, delay_rows):
    """The rows of one law (label, PPCParams), appended to rows and delay_rows."""
    for kind in filters:
        ppc = with_filter(base, kind, filter_hz)
        for name in sensors:
            res = batch.simulate(ppc, batch.model.TABLE_I, refs, rate_hz=rate_hz,
                                 duration=duration, x0=x0, voltage_limit=voltage_limit,
                                 early_stop=True, workers=workers, progress=progress,
                                 desc=f'{label} {kind} {name}', **sensor_fields(name))
            ok = np.asarray(res.ok)
            rows.append({'config': label, 'filter': filter_label(ppc, kind), 'sensor': name,
                         'paper_held': bool(ok[0]), 'family_held': int(ok[1:].sum()),
                         'family_n': int(len(ok) - 1),
                         'paper_first_violation': list(res.first(0))})
    if delays:
        d = np.asarray(delays, dtype=float)
        res = batch.simulate(base, batch.model.TABLE_I, 'paper', rate_hz=rate_hz,
                             duration=duration, voltage_limit=voltage_limit, n=len(d),
                             command_delay=d, early_stop=True, workers=workers,
                             progress=progress, desc=f'{label} delays')
        held = [float(v) for v, ok in zip(d, res.ok) if ok]
        margin = 0.0
        for v, ok in zip(d, res.ok):         # the largest delay below the first failure
            if not ok:
                break
            margin = float(v)
        delay_rows.append({'config': label, 'delays_s': d.tolist(),
                           'held': [bool(v) for v in res.ok], 'margin_s': margin,
                           'held_s': held,
                           'first_violation': [list(res.first(i)) for i in range(len(d))]})


def _groups(rows):
    """(config, filter) pairs in the order of the rows."""
    return list(dict.fromkeys((r['config'], r['filter']) for r in rows))


def markdown(rows, delay_rows, sensors):
    configs = _groups(rows)
    head = '| config | velocity filter | ' + ' | '.join(sensors) + ' |'
    lines = [head, '|' + ' --- |' * (2 + len(sensors))]
    for cfg, kind in configs:
        cells = []
        for name in sensors:
            r = next(r for r in rows if (r['config'], r['filter'], r['sensor']) ==
                     (cfg, kind, name))
            cells.append(f"{'held' if r['paper_held'] else 'broken'}, "
                         f"{r['family_held']}/{r['family_n']}")
        lines.append(f'| {cfg} | {kind} | ' + ' | '.join(cells) + ' |')
    if delay_rows:
        lines += ['', '| config | largest constant command delay held (paper scenario) |',
                  '| --- | --- |']
        lines += [f"| {r['config']} | {r['margin_s'] * 1e3:.3g} ms |" for r in delay_rows]
    return '\n'.join(lines) + '\n'


def figure(rows, sensors, path):
    """Share of the reference family held per sensor setting, one bar per (configuration,
    filter). Written as PNG to `path`; returns the path."""
    groups = _groups(rows)
    fig, axes = new_figure(1, 1, (10.0, 4.0))
    ax = axes[0, 0]
    width = 0.8 / max(1, len(groups))
    for j, (cfg, kind) in enumerate(groups):
        share = [next(r['family_held'] / r['family_n'] for r in rows
                      if (r['config'], r['filter'], r['sensor']) == (cfg, kind, s))
                 for s in sensors]
        ax.bar(np.arange(len(sensors)) + j * width, share, width, label=f'{cfg} ({kind})')
    ax.set_xticks(np.arange(len(sensors)) + 0.4 - width / 2, sensors, rotation=20, fontsize=8)
    ax.set_ylabel(f'share of the {rows[0]["family_n"]} references held [-]')
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=110)


def main(args=None):
    ap = argparse.ArgumentParser(prog='vsj-noise-study', description=__doc__.split('\n')[0])
    ap.add_argument('--configs', required=True, help='comma-separated PPC params files')
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--filters', default='config', help='comma list of config (the file\'s), '
                    'none, lowpass, differentiator')
    ap.add_argument('--filter-hz', type=float, default=100.0,
                    help='cut-off of the lowpass / differentiator rows [Hz]')
    ap.add_argument('--laws', default='config', help='comma list of config (as the file '
                    'says), paper (the file with the integral extension off, where it has one)')
    ap.add_argument('--sensors', default=','.join(SENSORS))
    ap.add_argument('--delays', default='', help='comma-separated constant delays [s]')
    add_run_arguments(ap)
    a = ap.parse_args(args)
    sensors = [s.strip() for s in a.sensors.split(',') if s.strip()]
    unknown = [s for s in sensors if s not in SENSORS]
    if unknown:
        print(f'vsj-noise-study: unknown sensors {unknown}; known: {list(SENSORS)}',
              file=sys.stderr)
        return 2
    laws = [v.strip() for v in a.laws.split(',') if v.strip()]
    if any(v not in LAWS for v in laws):
        print(f'vsj-noise-study: --laws {a.laws!r}: known {list(LAWS)}', file=sys.stderr)
        return 2
    delays = [float(v) for v in a.delays.split(',') if v.strip()]
    with batch.running_on(a.backend, a.scheduler, a.engine):
        rows, delay_rows = study(a.configs.split(','), a.rate, a.filters.split(','),
                                 a.filter_hz, sensors, a.duration, a.voltage_limit, delays,
                                 a.workers, a.progress, laws)
    text = markdown(rows, delay_rows, sensors)
    print(text)
    if not a.out:
        print_written()
        return 0
    data = [write_json(a.out, 'noise_study.json', {'args': vars(a), 'rows': rows,
                                                   'delays': delay_rows},
                       command_line('vsj-noise-study', args)),
            os.path.join(a.out, 'noise_study.md')]
    with open(data[1], 'w', encoding='utf-8') as fh:
        fh.write(text)
    print_written([figure(rows, sensors, os.path.join(a.out, 'noise_study.png'))], data)
    return 0


if __name__ == '__main__':
    sys.exit(main())

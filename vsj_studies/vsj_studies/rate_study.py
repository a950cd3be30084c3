"""`vsj-rate-study`: does a PPC configuration hold its funnels at each control rate?

    vsj-rate-study --config config/ppc_paper.yaml --rates 250,500,1000,2000,5000,10000 \
        [--voltage-limit 24] [--out DIR] [--duration 10] [--reference paper]

For every rate: the batch simulator (vsj_studies.batch: the node's law and model code) runs
the configuration's closed loop with zero-order hold at that rate, the voltage limit on both
the law and the plant (`--voltage-limit none` = 1000 V, the largest the simulator accepts,
i.e. in effect unlimited), activation with widened funnels as in the node. Printed and
written (DIR/rate_study.json, DIR/rate_study.png) per rate: funnels held, or the first
violating loop and its time; max |e|/rho of both outputs; max |u| after 0.1 s (applied and
the law's unsaturated demand). With a reference family (--reference small|standard) each rate
runs every member and reports the worst.
"""
import argparse
import json
import math
import os
import sys

import numpy as np

from vsj_studies import batch
from vsj_msgs_py.contract import PPC_LOOPS
from vsj_ppc_ros.law import PPCParams

UNLIMITED_V = 1000.0


def parse_limit(text):
    if text is None or str(text).lower() in ('none', 'inf', 'unlimited', 'off'):
        return UNLIMITED_V
    return float(text)


def _nanmax(v):
    """max ignoring nan (runs that stopped before the window); nan if none reached it."""
    v = np.asarray(v, dtype=float)
    return float('nan') if np.all(np.isnan(v)) else float(np.nanmax(v))


def study(ppc, rates, voltage_limit=24.0, duration=10.0, reference='paper', workers=1,
          plant=batch.model.TABLE_I, progress=False):
    """Runs the study; returns a list of per-rate dicts (worst member of the reference set)."""
    if reference == 'paper':
        refs = batch.References.paper()
        x0 = batch.X0_PAPER
    else:
        refs = batch.reference_family(reference)
        x0 = batch.scenario_states(refs)
    rows = []
    for rate in rates:
        res = batch.simulate(ppc, plant, refs, rate_hz=rate, duration=duration, x0=x0,
                             voltage_limit=voltage_limit, workers=workers, progress=progress,
                             desc=f'{rate:g} Hz')
        worst = int(np.argmax(res.worst_output_ratio + 10.0 * ~res.ok))
        firsts = [res.first(i) for i in range(res.n)]
        failing = [(t, loop, i) for i, (loop, t) in enumerate(firsts) if loop is not None]
        row = {
            'rate_hz': float(rate),
            'voltage_limit': float(voltage_limit),
            'members': int(res.n),
            'held': bool(np.all(res.ok)),
            'members_held': int(np.sum(res.ok)),
            'first_violation_loop': None, 'first_violation_tau_s': None,
            'first_violation_member': None,
            'max_ratio_e_q': float(np.max(res.max_ratio['q'])),
            'max_ratio_e_theta_k': float(np.max(res.max_ratio['theta_k'])),
            'max_ratio': {k: float(np.max(res.max_ratio[k])) for k in PPC_LOOPS},
            'max_abs_u_m_after_0_1s': _nanmax(res.max_abs_u_after[:, 0]),
            'max_abs_u_k_after_0_1s': _nanmax(res.max_abs_u_after[:, 1]),
            'max_abs_u_m_demand_after_0_1s': _nanmax(res.max_abs_u_demand_after[:, 0]),
            'max_abs_u_k_demand_after_0_1s': _nanmax(res.max_abs_u_demand_after[:, 1]),
            'max_abs_u_m_demand': float(np.max(res.max_abs_u_demand[:, 0])),
            'violations': {k: int(np.sum(res.violations[k])) for k in PPC_LOOPS},
            'worst_member': worst,
            'wall_time_s': res.wall_time_s,
        }
        if failing:
            t, loop, i = min(failing)
            row.update(first_violation_loop=loop, first_violation_tau_s=float(t),
                       first_violation_member=int(i))
        if reference != 'paper':
            row['reference_members'] = [refs.describe(i) for i in range(refs.n)]
            row['member_first_violation'] = [
                None if loop is None else [loop, float(t)] for loop, t in firsts]
        rows.append(row)
    return rows


def format_table(rows):
    head = (f'{"rate [Hz]":>9} {"limit [V]":>9} {"funnels":>24} {"max|e_q|/rho":>12} '
            f'{"max|e_thk|/rho":>14} {"|u_m|>0.1s":>10} {"|u_k|>0.1s":>10} '
            f'{"demand u_m>0.1s":>15}')
    lines = [head]
    for r in rows:
        if r['held']:
            what = 'held' if r['members'] == 1 else f'held ({r["members"]} refs)'
        else:
            what = f'{r["first_violation_loop"]} @ {r["first_violation_tau_s"] * 1e3:.1f} ms'
            if r['members'] > 1:
                what += f' ({r["members_held"]}/{r["members"]})'
        lines.append(f'{r["rate_hz"]:>9g} {r["voltage_limit"]:>9g} {what:>24} '
                     f'{r["max_ratio_e_q"]:>12.4g} {r["max_ratio_e_theta_k"]:>14.4g} '
                     f'{r["max_abs_u_m_after_0_1s"]:>10.3g} {r["max_abs_u_k_after_0_1s"]:>10.3g} '
                     f'{r["max_abs_u_m_demand_after_0_1s"]:>15.4g}')
    return '\n'.join(lines)


def plot(rows, path, title):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rates = np.array([r['rate_hz'] for r in rows])
    held = np.array([r['held'] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    for key, label, mk in (('max_ratio_e_q', 'max |e_q|/rho_q', 'o'),
                           ('max_ratio_e_theta_k', 'max |e_thk|/rho_thk', 's')):
        v = np.array([r[key] for r in rows])
        ax.plot(rates, v, mk + '-', label=label)
        ax.plot(rates[~held], v[~held], 'x', color='red', ms=10)
    ax.axhline(1.0, color='k', ls='--', lw=0.8)
    ax.axhline(0.8, color='gray', ls=':', lw=0.8)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('control rate [Hz]')
    ax.set_ylabel('max |e|/rho over the run')
    ax.legend(fontsize=8)
    ax.set_title('output funnels (red x: some funnel violated)', fontsize=9)
    ax = axes[1]
    t = np.array([r['first_violation_tau_s'] if r['first_violation_tau_s'] is not None
                  else np.nan for r in rows], dtype=float)
    dur = rows[0].get('duration_s', 10.0)
    ax.semilogx(rates, np.where(np.isnan(t), dur, t), 'o-')
    for r, tt in zip(rows, t):
        txt = 'held' if math.isnan(tt) else r['first_violation_loop']
        ax.annotate(txt, (r['rate_hz'], dur if math.isnan(tt) else tt), fontsize=7,
                    textcoords='offset points', xytext=(3, 3))
    ax.set_yscale('log')
    ax.set_xlabel('control rate [Hz]')
    ax.set_ylabel('first violation tau [s] (top = none)')
    ax.set_title('first violated loop', fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True, help='PPC params YAML (vsj_ppc: ros__parameters)')
    ap.add_argument('--rates', default='250,500,1000,2000,5000,10000')
    ap.add_argument('--voltage-limit', default='24', help='[V], or none (= 1000 V)')
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--reference', default='paper', choices=('paper', 'small', 'standard'))
    ap.add_argument('--workers', type=int, default=1)
    ap.add_argument('--out', default=None, help='directory for rate_study.json/.png')
    ap.add_argument('--progress', action='store_true')
    a = ap.parse_args(args)
    ppc = PPCParams.from_yaml(a.config)
    rates = [float(v) for v in a.rates.split(',') if v]
    limit = parse_limit(a.voltage_limit)
    rows = study(ppc, rates, limit, a.duration, a.reference, a.workers, progress=a.progress)
    for r in rows:
        r['duration_s'] = a.duration
    title = (f'{os.path.basename(a.config)}, {a.reference} reference, +-{limit:g} V, '
             f'{a.duration:g} s')
    print(f'# {title}')
    print(format_table(rows))
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        with open(os.path.join(a.out, 'rate_study.json'), 'w', encoding='utf-8') as fh:
            json.dump(batch.json_safe({'config': a.config, 'reference': a.reference, 'voltage_limit': limit,
                       'duration_s': a.duration, 'machine': batch.machine_info(),
                       'command': 'vsj-rate-study ' + ' '.join(
                           sys.argv[1:] if args is None else args),
                       'rows': rows}), fh, indent=2)
        plot(rows, os.path.join(a.out, 'rate_study.png'), title)
        print(f'wrote {a.out}/rate_study.json, rate_study.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())

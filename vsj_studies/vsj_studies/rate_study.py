"""`vsj-rate-study`: does a PPC configuration hold its funnels at each control rate?

    vsj-rate-study --config config/ppc_paper.yaml --rates 250,500,1000,2000,5000,10000 \
        [--voltage-limit 24] [--funnel-init neutral,widen,strict] [--out DIR] \
        [--duration 10] [--reference paper]

For every rate and every activation mode: the batch simulator (vsj_studies.batch: the
node's law and model code) runs the configuration's closed loop with zero-order hold at that
rate, the voltage limit on both the law and the plant (`--voltage-limit none` = 1000 V, the
largest the simulator accepts, i.e. in effect unlimited), activated at t = 0 as the node
activates (law.PPC.activate) with the configuration's `funnel_init`, or with each mode of
`--funnel-init` (a comma list of neutral, widen, strict; one row per rate and mode). A strict
activation that the law refuses (law.FunnelInitError) is a row "refused (<loop>)" with no
run. Printed and written (DIR/rate_study.json, DIR/rate_study.png) per row: funnels held, or
the first violating loop and its time; max |e|/rho of both outputs; max |u| after 0.1 s
(applied and the law's unsaturated demand); in the JSON also max |e| of both outputs after
2 s [rad] and the number of members that hold every funnel with max |e|/rho <= 0.8 for both
outputs. With a reference family (--reference small|standard) each rate runs every member
and reports the worst.

    vsj-rate-study --config config/ppc_paper.yaml --rates 10000 --funnel-init neutral \
        --smallest-supply 1,24,0.25 [--out DIR]

prints instead, per rate and mode, the smallest supply [V] in [LO, HI] at which every funnel
holds on the paper's scenario (`smallest_supply`, to TOL V; DIR/smallest_supply.json,
DIR/smallest_supply.png: every supply tried per rate).
"""
import argparse
import math
import os
import sys
from dataclasses import replace

import numpy as np

from vsj_studies import batch
from vsj_studies.report import (add_run_arguments, command_line, new_figure, print_written,
                                progress_bar, save_figure, write_json)
from vsj_msgs_py.contract import PPC_LOOPS, VOLTAGE_LIMIT
from vsj_ppc_ros.law import FUNNEL_INIT_MODES, FunnelInitError, PPCParams

UNLIMITED_V = 1000.0


def parse_limit(text):
    if text is None or str(text).lower() in ('none', 'inf', 'unlimited', 'off'):
        return UNLIMITED_V
    return float(text)


def _nanmax(v):
    """max ignoring nan (runs that stopped before the window); nan if none reached it."""
    v = np.asarray(v, dtype=float)
    return float('nan') if np.all(np.isnan(v)) else float(np.nanmax(v))


def parse_modes(text):
    """'neutral,widen' -> ('neutral', 'widen'); None -> None (the configuration's mode)."""
    if text is None:
        return None
    modes = tuple(m.strip() for m in str(text).split(',') if m.strip())
    bad = [m for m in modes if m not in FUNNEL_INIT_MODES]
    if bad or not modes:
        raise ValueError(f'--funnel-init {text!r}: a comma list of {FUNNEL_INIT_MODES}')
    return modes


def _refused_row(rate, voltage_limit, mode, members, error):
    """The row of an activation the law refused (FunnelInitError): nothing was run."""
    nan = float('nan')
    return {'rate_hz': float(rate), 'voltage_limit': float(voltage_limit), 'funnel_init': mode,
            'members': int(members), 'held': False, 'members_held': 0, 'members_meet_0_8': 0,
            'refused': list(error.loops), 'refused_message': str(error),
            'first_violation_loop': None, 'first_violation_tau_s': None,
            'first_violation_member': None, 'max_ratio_e_q': nan, 'max_ratio_e_theta_k': nan,
            'max_ratio': {k: nan for k in PPC_LOOPS}, 'max_abs_u_m_after_0_1s': nan,
            'max_abs_u_k_after_0_1s': nan, 'max_abs_u_m_demand_after_0_1s': nan,
            'max_abs_u_k_demand_after_0_1s': nan, 'max_abs_u_m_demand': nan,
            'max_abs_e_q_after_2s': nan, 'max_abs_e_theta_k_after_2s': nan,
            'violations': {k: 0 for k in PPC_LOOPS}, 'worst_member': None, 'wall_time_s': 0.0}


def study(ppc, rates, voltage_limit=VOLTAGE_LIMIT, duration=10.0, reference='paper', workers=1,
          plant=batch.model.TABLE_I, progress=False, funnel_init=None):
    """Runs the study; returns a list of dicts, one per (rate, mode), rate-major.

    funnel_init: None (the mode of `ppc`) or a sequence of modes of law.FUNNEL_INIT_MODES;
    each row holds the worst member of the reference set and its mode ('funnel_init'), or
    'refused': [loops] when the law refuses the activation (strict)."""
    if reference == 'paper':
        refs = batch.References.paper()
        x0 = batch.PAPER_INITIAL_STATE
    else:
        refs = batch.reference_family(reference)
        x0 = batch.scenario_states(refs)
    modes = (ppc.funnel_init,) if funnel_init is None else tuple(funnel_init)
    rows = []
    for rate in rates:
        for mode in modes:
            rows.append(_study_one(replace(ppc, funnel_init=mode), rate, voltage_limit,
                                   duration, reference, refs, x0, workers, plant, progress))
    return rows


def _study_one(ppc, rate, voltage_limit, duration, reference, refs, x0, workers, plant,
               progress):
    """One row of `study`: the configuration `ppc` (its own funnel_init) at `rate` [Hz]."""
    try:
        res = batch.simulate(ppc, plant, refs, rate_hz=rate, duration=duration, x0=x0,
                             voltage_limit=voltage_limit, workers=workers,
                             progress=progress, desc=f'{rate:g} Hz {ppc.funnel_init}')
    except FunnelInitError as exc:
        return _refused_row(rate, voltage_limit, ppc.funnel_init, refs.n, exc)
    worst = int(np.argmax(res.worst_output_ratio + 10.0 * ~res.ok))
    firsts = [res.first(i) for i in range(res.n)]
    failing = [(t, loop, i) for i, (loop, t) in enumerate(firsts) if loop is not None]
    row = {
        'rate_hz': float(rate),
        'voltage_limit': float(voltage_limit),
        'funnel_init': ppc.funnel_init,
        'members': int(res.n),
        'held': bool(np.all(res.ok)),
        'members_held': int(np.sum(res.ok)),
        'members_meet_0_8': int(np.sum(res.meets(0.8))),
        'refused': None,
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
        'max_abs_e_q_after_2s': _nanmax(res.max_abs_e_after[:, 0]),
        'max_abs_e_theta_k_after_2s': _nanmax(res.max_abs_e_after[:, 1]),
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
    return row


def outcome(row):
    """'held', '<loop> @ <tau> ms' (first violation) or 'refused (<loops>)' of a row."""
    if row.get('refused'):
        return f'refused ({",".join(row["refused"])})'
    if row['held']:
        return 'held' if row['members'] == 1 else f'held ({row["members"]} refs)'
    what = f'{row["first_violation_loop"]} @ {row["first_violation_tau_s"] * 1e3:.1f} ms'
    if row['members'] > 1:
        what += f' ({row["members_held"]}/{row["members"]})'
    return what


def format_table(rows):
    head = (f'{"rate [Hz]":>9} {"limit [V]":>9} {"funnel_init":>11} {"funnels":>24} '
            f'{"max|e_q|/rho":>12} {"max|e_thk|/rho":>14} {"|u_m|>0.1s":>10} '
            f'{"|u_k|>0.1s":>10} {"demand u_m>0.1s":>15}')
    lines = [head]
    for r in rows:
        lines.append(f'{r["rate_hz"]:>9g} {r["voltage_limit"]:>9g} {r["funnel_init"]:>11} '
                     f'{outcome(r):>24} '
                     f'{r["max_ratio_e_q"]:>12.4g} {r["max_ratio_e_theta_k"]:>14.4g} '
                     f'{r["max_abs_u_m_after_0_1s"]:>10.3g} {r["max_abs_u_k_after_0_1s"]:>10.3g} '
                     f'{r["max_abs_u_m_demand_after_0_1s"]:>15.4g}')
    return '\n'.join(lines)


def plot(rows, path, title):
    """Left: max |e|/rho of both outputs per rate, one line per mode (red x: some funnel
    violated; refused activations are not drawn). Right: first violation time per rate.
    Written as PNG to `path`; returns the path."""
    modes = list(dict.fromkeys(r['funnel_init'] for r in rows))
    dur = rows[0].get('duration_s', 10.0)
    fig, axes = new_figure(1, 2, (11.0, 4.0))
    axes = axes[0]
    for j, mode in enumerate(modes):
        sel = [r for r in rows if r['funnel_init'] == mode and not r.get('refused')]
        if not sel:
            continue
        rates = np.array([r['rate_hz'] for r in sel])
        held = np.array([r['held'] for r in sel])
        ax = axes[0]
        for key, label, mk in (('max_ratio_e_q', 'max |e_q|/rho_q', 'o'),
                               ('max_ratio_e_theta_k', 'max |e_thk|/rho_thk', 's')):
            v = np.array([r[key] for r in sel])
            ax.plot(rates, v, mk + '-', color=f'C{2 * j + (mk == "s")}',
                    label=f'{label}, {mode}')
            ax.plot(rates[~held], v[~held], 'x', color='red', ms=10)
        t = np.array([r['first_violation_tau_s'] if r['first_violation_tau_s'] is not None
                      else np.nan for r in sel], dtype=float)
        ax = axes[1]
        ax.semilogx(rates, np.where(np.isnan(t), dur, t), 'o-', color=f'C{2 * j}', label=mode)
        for r, tt in zip(sel, t):
            txt = 'held' if math.isnan(tt) else r['first_violation_loop']
            ax.annotate(txt, (r['rate_hz'], dur if math.isnan(tt) else tt), fontsize=7,
                        textcoords='offset points', xytext=(3, 3))
    ax = axes[0]
    ax.axhline(1.0, color='k', ls='--', lw=0.8)
    ax.axhline(0.8, color='gray', ls=':', lw=0.8)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('control rate [Hz]')
    ax.set_ylabel('max |e|/rho over the run')
    ax.legend(fontsize=7)
    ax.set_title('output funnels (red x: some funnel violated)', fontsize=9)
    ax = axes[1]
    ax.set_yscale('log')
    ax.set_xlabel('control rate [Hz]')
    ax.set_ylabel('first violation tau [s] (top = none)')
    ax.legend(fontsize=7)
    ax.set_title('first violated loop', fontsize=9)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, dpi=110)


def smallest_supply(ppc, rate, lo=1.0, hi=VOLTAGE_LIMIT, tol=1.0, points=8, duration=10.0,
                    plant=batch.model.TABLE_I, workers=1):
    """Smallest supply [V] at which every funnel holds on the paper's scenario at `rate` [Hz].

    Grid bisection: each round runs `points` supplies evenly spaced in [lo, hi] as one batch
    (the voltage limit on law and plant, as `study`), keeps the interval between the largest
    failing supply below the smallest supply from which every grid supply upwards holds,
    and stops when it is shorter than `tol` [V]. Returns {'held_V': smallest holding supply
    found (None if `hi` fails), 'failed_V': largest failing supply below it (None if `lo`
    holds), 'monotone': False if some grid supply held below a failing one, 'grid': [[V,
    held, first loop or None, tau or None], ...] over all rounds}. Raises FunnelInitError
    if the activation is refused.
    """
    grid, monotone = [], True
    held_v = failed_v = None
    while True:
        v = np.linspace(lo, hi, points)
        res = batch.simulate(ppc, plant, 'paper', rate_hz=rate, duration=duration,
                             x0=batch.PAPER_INITIAL_STATE, voltage_limit=v, workers=workers)
        ok = np.asarray(res.ok, dtype=bool)
        for i in range(points):
            loop, tau = res.first(i)
            grid.append([float(v[i]), bool(ok[i]), loop,
                         None if loop is None else float(tau)])
        # smallest index from which every supply upwards holds
        up = np.flatnonzero(~ok)
        j = 0 if len(up) == 0 else int(up[-1]) + 1
        if j < points and np.any(ok[:j]):
            monotone = False
        if j == points:                       # hi fails
            failed_v = float(v[-1])
            break
        held_v = float(v[j])
        if j == 0:                            # lo holds
            break
        failed_v = float(v[j - 1])
        if held_v - failed_v <= tol:
            break
        lo, hi = failed_v, held_v
    return {'held_V': held_v, 'failed_V': failed_v, 'monotone': monotone, 'grid': grid}


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True, help='PPC params YAML (vsj_ppc: ros__parameters)')
    ap.add_argument('--rates', default='250,500,1000,2000,5000,10000')
    add_run_arguments(ap, voltage_limit='24', voltage_type=str,
                      voltage_help='[V], or none (= 1000 V)')
    ap.add_argument('--reference', default='paper', choices=('paper', 'small', 'standard'))
    ap.add_argument('--funnel-init', default=None, metavar='MODES',
                    help=f'comma list of {",".join(FUNNEL_INIT_MODES)}: one row per rate and '
                    'mode (default: the config\'s funnel_init)')
    ap.add_argument('--smallest-supply', default=None, metavar='LO,HI,TOL',
                    help='instead of the table: per rate and mode the smallest supply in '
                    '[LO, HI] V at which every funnel holds (paper reference, to TOL V)')
    a = ap.parse_args(args)
    with batch.running_on(a.backend, a.scheduler, a.engine):
        return _main(ap, a, args)


def _main(ap, a, args):
    ppc = PPCParams.from_yaml(a.config)
    rates = [float(v) for v in a.rates.split(',') if v]
    limit = parse_limit(a.voltage_limit)
    try:
        modes = parse_modes(a.funnel_init)
    except ValueError as exc:
        ap.error(str(exc))
    if a.smallest_supply:
        return _main_supply(a, ppc, rates, modes, args)
    rows = study(ppc, rates, limit, a.duration, a.reference, a.workers, progress=a.progress,
                 funnel_init=modes)
    for r in rows:
        r['duration_s'] = a.duration
    title = (f'{os.path.basename(a.config)}, {a.reference} reference, +-{limit:g} V, '
             f'{a.duration:g} s')
    print(f'# {title}')
    print(format_table(rows))
    if not a.out:
        print_written()
        return 0
    data = write_json(a.out, 'rate_study.json', {
        'config': a.config, 'reference': a.reference, 'voltage_limit': limit,
        'funnel_init': list(modes or (ppc.funnel_init,)), 'duration_s': a.duration,
        'rows': rows}, command_line('vsj-rate-study', args))
    print_written([plot(rows, os.path.join(a.out, 'rate_study.png'), title)], [data])
    return 0


def plot_supply(out, path, title):
    """Every supply tried per rate and mode (o: every funnel held, x: some funnel broken)
    and the smallest holding supply found (line). Written as PNG to `path`; returns it."""
    fig, axes = new_figure(1, 1, (8.0, 4.0))
    ax = axes[0, 0]
    modes = list(dict.fromkeys(r['funnel_init'] for r in out))
    for j, mode in enumerate(modes):
        sel = [r for r in out if r['funnel_init'] == mode]
        for r in sel:
            grid = np.array([(v, ok) for v, ok, *_ in r['grid']], dtype=float).reshape(-1, 2)
            held = grid[:, 1] > 0
            ax.plot(np.full(held.sum(), r['rate_hz']), grid[held, 0], 'o', ms=4, mfc='none',
                    color=f'C{j}')
            ax.plot(np.full((~held).sum(), r['rate_hz']), grid[~held, 0], 'x', ms=4,
                    color=f'C{j}')
        found = [(r['rate_hz'], r['held_V']) for r in sel if r['held_V'] is not None]
        if found:
            ax.plot(*zip(*found), '*-', ms=10, color=f'C{j}',
                    label=f'smallest supply held, {mode}')
    ax.set_xscale('log')
    ax.set_xlabel('control rate [Hz]')
    ax.set_ylabel('supply [V]')
    ax.set_title(f'{title}\n(o: every funnel held, x: some funnel broken)', fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return save_figure(fig, path, dpi=110)


def _main_supply(a, ppc, rates, modes, args):
    lo, hi, tol = (float(v) for v in a.smallest_supply.split(','))
    out = []
    title = (f'{os.path.basename(a.config)}, paper reference, {a.duration:g} s: smallest supply '
             f'in [{lo:g}, {hi:g}] V holding every funnel (to {tol:g} V)')
    print(f'# {title}')
    print(f'{"rate [Hz]":>9} {"funnel_init":>11} {"held at [V]":>11} {"fails at [V]":>12} '
          f'{"monotone":>8}')
    modes = modes or (ppc.funnel_init,)
    bar = progress_bar(len(rates) * len(modes), 'smallest supply', 'search', a.progress)
    for rate in rates:
        for mode in modes:
            bar.set_description(f'smallest supply {rate:g} Hz {mode}')
            try:
                r = smallest_supply(replace(ppc, funnel_init=mode), rate, lo, hi, tol,
                                    duration=a.duration, workers=a.workers)
            except FunnelInitError as exc:
                r = {'held_V': None, 'failed_V': None, 'monotone': None, 'grid': [],
                     'refused': list(exc.loops)}
            bar.update(1)
            r.update(rate_hz=rate, funnel_init=mode)
            out.append(r)
            fmt = (lambda v: '-' if v is None else f'{v:.3f}')
            what = fmt(r['held_V']) if not r.get('refused') else (
                f'refused ({",".join(r["refused"])})')
            bar.write(f'{rate:>9g} {mode:>11} {what:>11} {fmt(r["failed_V"]):>12} '
                      f'{str(r["monotone"]):>8}', file=sys.stdout)
    bar.close()
    if not a.out:
        print_written()
        return 0
    data = write_json(a.out, 'smallest_supply.json',
                      {'config': a.config, 'duration_s': a.duration, 'supply': out},
                      command_line('vsj-rate-study', args))
    print_written([plot_supply(out, os.path.join(a.out, 'smallest_supply.png'), title)], [data])
    return 0


if __name__ == '__main__':
    sys.exit(main())

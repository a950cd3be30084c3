"""`vsj-analyze BAG --out DIR [--csv]`: metrics.json and figures from a bag of the contract topics.

    vsj-analyze runs/paper/bag --out runs/paper [--csv] [--wall-time S] [--ppc-params FILE]

Works on any rosbag2 bag (MCAP or sqlite3, from vsj-record, vsj-demo or `ros2 bag record`)
holding the contract topics, whether the nodes ran in one process or several. Writes
DIR/metrics.json (the keys of docs/contract.md, SI units, plus extra keys), DIR/figures/*.png and with
--csv DIR/states.csv, DIR/signals.csv, DIR/commands.csv. A bag without signals (simulator
only) gives null for the metrics that need them, with a note, and only the figures that can
be drawn. The funnels of the figures take M of each loop from --ppc-params (the controller's
params file; default Table II). The last lines name what was written (`data: ...`,
`figures: ...`, on stderr).

A bag of n > 1 joints (the arm, `joints: n`): the one-joint analysis of each joint, metrics.json
with the contract keys over the joints and each joint's metrics under `joints`, figures and
CSVs named *_joint<i>; --ppc-params then takes the arm's file (joint_<i>.* gains).

`--paper-claims` (and `vsj-demo` on the paper's reference) also prints the run beside the
claims of the paper's Section IV for Fig. 5-7: one column measured, one the paper's, one
whether it holds.

Functions for other tools, all importable from this module: `load_bag(path)`,
`compute_metrics(data, wall_time_s=None)`, `make_figures(data, out_dir, ppc=None)`,
`write_csv(data, out_dir)`, `analyze(bag, out_dir, ...)`, `format_table(metrics)`,
`paper_claims(metrics)`, `format_paper_claims(rows)`.

See Also
--------
vsj_bringup.bag_arrays : reading a bag into arrays (`load_bag`, `AnalyzeError`).
vsj_bringup.bag_metrics : metrics.json content (`compute_metrics`, `CONTRACT_KEYS`).
vsj_bringup.claims : the paper's Section IV claims (`paper_claims`).
vsj_bringup.bag_figures : the figures (`make_figures`).
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vsj_bringup.bag_arrays import AnalyzeError, activation_segments, load_bag, signal_columns
from vsj_bringup.bag_figures import make_figures
from vsj_bringup.bag_metrics import (CONTRACT_KEYS, combine_joints, compute_metrics,
                                     format_joints_table, format_table)
from vsj_bringup.claims import format_paper_claims, paper_claims
from vsj_msgs_py import contract
from vsj_msgs_py.params import load_params_file
from vsj_ppc_ros.law import PPCParams
from vsj_studies.report import add_progress_argument, print_written, progress_bar

__all__ = ['AnalyzeError', 'CONTRACT_KEYS', 'activation_segments', 'analyze',
           'compute_metrics', 'format_metrics', 'format_paper_claims', 'format_table',
           'load_bag', 'main', 'make_figures', 'paper_claims', 'ppc_per_joint',
           'signal_columns', 'write_csv', 'written']


def write_csv(data, out_dir, suffix=''):
    """states.csv, signals.csv, commands.csv (SI units, header row) into out_dir; paths.
    `suffix` is appended to each file stem (states_joint2.csv)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    order = np.argsort(data['state_t'], kind='stable')
    idx = data['signal_state']
    stamp = np.where(idx >= 0, data['state_t'][np.maximum(idx, 0)], np.nan) \
        if len(data['state_t']) else np.full(len(idx), np.nan)
    tables = {
        'states.csv': (['stamp_s', 'receive_s', *contract.STATE_LABELS, 'tau_E_nm', 'tau_m_nm',
                        'tau_k_nm', 'stiffness_nm_per_rad'],
                       np.column_stack([data['state_t'][order], data['state_recv'][order],
                                        data['x'][order], data['effort'][order],
                                        data['stiffness'][order]])),
        'signals.csv': (['receive_s', 'state_stamp_s', *data['signal_labels']],
                        np.column_stack([data['signal_recv'], stamp, data['signals']])),
        'commands.csv': (['receive_s', 'u_m_v', 'u_k_v'],
                         np.column_stack([data['command_recv'], data['command']])),
    }
    paths = []
    for name, (header, values) in tables.items():
        path = out_dir / name.replace('.csv', f'{suffix}.csv')
        np.savetxt(path, values.reshape(-1, len(header)), delimiter=',', fmt='%.17g',
                   header=','.join(header), comments='')
        paths.append(str(path))
    return paths


def analyze(bag_path, out_dir, csv=False, wall_time_s=None, ppc=None, progress=False):
    """load_bag -> DIR/metrics.json, DIR/figures/*.png (and CSVs); returns the metrics.

    Parameters
    ----------
    bag_path : str or Path
        The bag (directory, or a single .mcap / .db3 file).
    out_dir : str or Path
        Output directory (created).
    csv : bool
        Also write states.csv, signals.csv, commands.csv.
    wall_time_s : float, optional
        [s] wall time of the run, when measured outside the bag.
    ppc : PPCParams or list of PPCParams, optional
        The controller's parameters: M of each loop for the funnels (default Table II); for
        a bag of n joints one per joint (`ppc_per_joint`), or one for all.
    progress : bool
        One progress line on stderr (reading, metrics, figures, CSV).

    Returns
    -------
    dict
        The metrics (metrics.json); `figures` and `csv` are file names. A bag of n > 1
        joints (the arm): the one-joint analysis of each joint's arrays (`load_bag(bag,
        joint=i)`), metrics combined by `combine_joints` (each joint's under `joints`),
        figures and CSVs with `_joint<i>` in their names.
    """
    out_dir = Path(out_dir)
    bar = progress_bar(4 if csv else 3, 'analysis: reading the bag', 'part', progress)
    try:
        datas = [load_bag(bag_path)]
        n = datas[0]['joints']
        datas += [load_bag(bag_path, joint=i) for i in range(2, n + 1)]
        ppcs = list(ppc) if isinstance(ppc, (list, tuple)) else [ppc] * n
        if len(ppcs) != n:
            raise AnalyzeError(f'{len(ppcs)} parameter sets for a bag of {n} joints')
        suffixes = [''] if n == 1 else [f'_joint{i}' for i in range(1, n + 1)]
        bar.update(1)
        bar.set_description('analysis: metrics')
        per_joint = [compute_metrics(data, wall_time_s) for data in datas]
        metrics = per_joint[0] if n == 1 else combine_joints(per_joint)
        out_dir.mkdir(parents=True, exist_ok=True)
        bar.update(1)
        bar.set_description('analysis: figures')
        metrics['figures'] = [Path(p).name for data, jp, sfx in zip(datas, ppcs, suffixes)
                              for p in make_figures(data, out_dir / 'figures', jp, sfx)]
        bar.update(1)
        if csv:
            bar.set_description('analysis: CSV')
            metrics['csv'] = [Path(p).name for data, sfx in zip(datas, suffixes)
                              for p in write_csv(data, out_dir, sfx)]
            bar.update(1)
    finally:
        bar.close()
    with open(out_dir / 'metrics.json', 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
        fh.write('\n')
    return metrics


def ppc_per_joint(path):
    """The controller's parameters of a vsj_ppc params file: one PPCParams, or for a file
    with `joints: n` (n > 1) the list of each joint's (PPCParams.joints_from_mapping)."""
    values = load_params_file(path, 'vsj_ppc')
    joints = PPCParams.joints_from_mapping(values, int(values.get('joints', 1)))
    return joints[0] if len(joints) == 1 else joints


def format_metrics(metrics):
    """`format_table`, and for n joints `format_joints_table` after it."""
    if 'joints' not in metrics:
        return format_table(metrics)
    return (format_table(metrics) + f'\n  per joint ({metrics["joint_count"]} joints):\n'
            + format_joints_table(metrics))


def written(metrics, out_dir):
    """(figure paths, data paths) an `analyze` into out_dir wrote, for `print_written`."""
    out_dir = Path(out_dir)
    return ([str(out_dir / 'figures' / name) for name in metrics['figures']],
            [str(out_dir / 'metrics.json')] + [str(out_dir / name)
                                               for name in metrics.get('csv', ())])


def main(args=None):
    """Entry point; `args` are the command-line arguments without the program name."""
    parser = argparse.ArgumentParser(prog='vsj-analyze', description='Metrics and figures '
                                     'from a bag of the VSJ contract topics.')
    parser.add_argument('bag', help='bag directory (or a single .mcap / .db3 file)')
    parser.add_argument('--out', required=True, help='output directory (created if needed)')
    parser.add_argument('--csv', action='store_true',
                        help='also export the time series as CSV')
    parser.add_argument('--wall-time', type=float, metavar='S',
                        help='wall time of the run [s], if measured outside the bag')
    parser.add_argument('--paper-claims', action='store_true',
                        help="also print the run beside the paper's Section IV claims")
    parser.add_argument('--ppc-params', metavar='FILE',
                        help="the controller's params file: M of each loop for the funnels "
                        '(default Table II)')
    add_progress_argument(parser)
    opts = parser.parse_args(args)
    ppc = ppc_per_joint(opts.ppc_params) if opts.ppc_params else None
    try:
        metrics = analyze(opts.bag, opts.out, csv=opts.csv, wall_time_s=opts.wall_time,
                          ppc=ppc, progress=opts.progress)
    except AnalyzeError as exc:
        print(f'vsj-analyze: {exc}', file=sys.stderr)
        return 2
    print(format_metrics(metrics))
    if opts.paper_claims:
        print(format_paper_claims(paper_claims(metrics)))
    for note in metrics['notes']:
        print(f'  note: {note}')
    sys.stdout.flush()
    print_written(*written(metrics, opts.out))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""`vsj-analyze BAG --out DIR [--csv]`: metrics.json and figures from a bag of the contract topics.

    vsj-analyze runs/paper/bag --out runs/paper [--csv] [--wall-time S]

Works on any rosbag2 bag (MCAP or sqlite3, from vsj-record, vsj-demo or `ros2 bag record`)
holding the contract topics, whether the nodes ran in one process or several. Writes
DIR/metrics.json (the CONTRACT.md keys, SI units, plus extra keys), DIR/figures/*.png and with
--csv DIR/states.csv, DIR/signals.csv, DIR/commands.csv. A bag without signals (simulator
only) gives null for the metrics that need them, with a note, and only the figures that can
be drawn.

`--paper-claims` (and `vsj-demo` on the paper's reference) also prints the run beside the
claims of the paper's Section IV for Fig. 5-7: one column measured, one the paper's, one
whether it holds.

Functions for other tools, all importable from this module: `load_bag(path)`,
`compute_metrics(data, wall_time_s=None)`, `make_figures(data, out_dir)`,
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
from vsj_bringup.bag_metrics import CONTRACT_KEYS, compute_metrics, format_table
from vsj_bringup.claims import format_paper_claims, paper_claims
from vsj_msgs_py import contract

__all__ = ['AnalyzeError', 'CONTRACT_KEYS', 'activation_segments', 'analyze',
           'compute_metrics', 'format_paper_claims', 'format_table', 'load_bag', 'main',
           'make_figures', 'paper_claims', 'signal_columns', 'write_csv']


def write_csv(data, out_dir):
    """states.csv, signals.csv, commands.csv (SI units, header row) into out_dir; paths."""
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
        path = out_dir / name
        np.savetxt(path, values.reshape(-1, len(header)), delimiter=',', fmt='%.17g',
                   header=','.join(header), comments='')
        paths.append(str(path))
    return paths


def analyze(bag_path, out_dir, csv=False, wall_time_s=None):
    """load_bag -> DIR/metrics.json, DIR/figures/*.png (and CSVs); returns the metrics."""
    out_dir = Path(out_dir)
    data = load_bag(bag_path)
    metrics = compute_metrics(data, wall_time_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics['figures'] = [Path(p).name for p in make_figures(data, out_dir / 'figures')]
    if csv:
        metrics['csv'] = [Path(p).name for p in write_csv(data, out_dir)]
    with open(out_dir / 'metrics.json', 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
        fh.write('\n')
    return metrics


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
    opts = parser.parse_args(args)
    try:
        metrics = analyze(opts.bag, opts.out, csv=opts.csv, wall_time_s=opts.wall_time)
    except AnalyzeError as exc:
        print(f'vsj-analyze: {exc}', file=sys.stderr)
        return 2
    print(f'vsj-analyze: {opts.out}/metrics.json, {len(metrics["figures"])} figures in '
          f'{opts.out}/figures/')
    print(format_table(metrics))
    if opts.paper_claims:
        print(format_paper_claims(paper_claims(metrics)))
    for note in metrics['notes']:
        print(f'  note: {note}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""`vsj-batch-bench`: wall time of the batch simulator (N closed loops x duration at a rate).

    vsj-batch-bench --n 100,1000,10000 --config config/ppc_1khz.yaml --workers 1,2
"""
import argparse
import json
import sys

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies.batch import simulate
from vsj_studies.plants import perturbed_plants
from vsj_studies.report import machine_info


def benchmark(n_list=(100, 1000, 10000), rate_hz=1000.0, duration=10.0, config=None,
              spread=0.2, workers=(1,), seed=0, out=None):
    """Wall time of N closed loops x duration [s] at rate_hz [Hz] (Monte Carlo plants of
    +-spread, the controller of `config` or the paper's). Prints a table; returns the rows."""
    ppc = PPCParams.from_yaml(config) if config else PPCParams.paper()
    rows = []
    print(f'# {duration:g} s at {rate_hz:g} Hz, controller {config or "paper"}, plants +-{spread}'
          f'; {machine_info()}')
    print(f'{"N":>7} {"workers":>7} {"wall [s]":>9} {"us/step":>9} {"ns/loop-step":>13} '
          f'{"held":>6}')
    for n in n_list:
        plants, _ = perturbed_plants(n, spread, seed)
        for w in workers:
            res = simulate(ppc, plants, 'paper', rate_hz=rate_hz, duration=duration, workers=w)
            steps = res.steps
            row = {'n': n, 'workers': w, 'wall_s': res.wall_time_s,
                   'us_per_step': res.wall_time_s / steps * 1e6,
                   'ns_per_loop_step': res.wall_time_s / steps / n * 1e9,
                   'held_fraction': float(np.mean(res.ok))}
            rows.append(row)
            print(f'{n:>7} {w:>7} {row["wall_s"]:>9.2f} {row["us_per_step"]:>9.0f} '
                  f'{row["ns_per_loop_step"]:>13.0f} {row["held_fraction"]:>6.2f}', flush=True)
    if out:
        with open(out, 'w', encoding='utf-8') as fh:
            json.dump({'machine': machine_info(), 'rate_hz': rate_hz, 'duration_s': duration,
                       'config': config, 'rows': rows}, fh, indent=2)
    return rows


def main(args=None):
    ap = argparse.ArgumentParser(description='Batch closed-loop simulator benchmark.')
    ap.add_argument('--bench', action='store_true', help='print the speed table')
    ap.add_argument('--n', default='100,1000,10000')
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--config', default=None)
    ap.add_argument('--workers', default='1')
    ap.add_argument('--out', default=None)
    a = ap.parse_args(args)
    benchmark([int(v) for v in a.n.split(',')], a.rate, a.duration, a.config,
              workers=[int(v) for v in a.workers.split(',')], out=a.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())

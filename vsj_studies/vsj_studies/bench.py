"""`vsj-batch-bench`: wall time of the batch simulator (N closed loops x duration at a rate),
per engine, in one run.

    vsj-batch-bench --bench --n 10,100,1000,10000 --config config/ppc_1khz_exact.yaml \\
        --workers 1,2 --engines numpy,kernel

Per N, workers and engine: the wall time of `batch.simulate` (the batch only: the kernel's
compile or cache load is reported once, apart), ns per loop-step, the share of runs held,
and the numpy / kernel ratio of the same N and workers. Where the time goes: for each
engine and worker count, wall = steps (a + b N) fitted over N >= 100 (a: the fixed cost of
a step [us], b: the cost of one loop-step [ns]); for the kernel also the time inside the
compiled loop and the time preparing its inputs (summed over threads).
"""
import argparse
import json
import sys

import numpy as np

from vsj_ppc_ros.law import PPCParams
from vsj_studies.batch import ENGINES, simulate
from vsj_studies.plants import perturbed_plants
from vsj_studies.report import machine_info


def _fit(rows):
    """(a [us per step], b [ns per loop-step]) of wall = steps (a + b N), least squares."""
    pts = [(r['n'], r['wall_s'] / r['steps']) for r in rows if r['n'] >= 100]
    if len(pts) < 2:
        return None
    n, per_step = np.array(pts, dtype=float).T
    b, a = np.polyfit(n, per_step, 1)
    return {'fixed_us_per_step': a * 1e6, 'ns_per_loop_step': b * 1e9}


def benchmark(n_list=(100, 1000, 10000), rate_hz=1000.0, duration=10.0, config=None,
              spread=0.2, workers=(1,), seed=0, out=None, engines=('numpy',)):
    """Wall time of N closed loops x duration [s] at rate_hz [Hz] (Monte Carlo plants of
    +-spread, the controller of `config` or the paper's) on each engine. Prints a table;
    returns the rows."""
    ppc = PPCParams.from_yaml(config) if config else PPCParams.paper()
    for e in engines:
        if e not in ENGINES:
            raise ValueError(f'engine {e!r}: one of {", ".join(ENGINES)}')
    compile_s = None
    if 'kernel' in engines:
        from vsj_studies import kernel
        compile_s = kernel.compile_seconds()
    rows = []
    print(f'# {duration:g} s at {rate_hz:g} Hz, controller {config or "paper"}, plants +-{spread}'
          f'; {machine_info()}')
    if compile_s is not None:
        print(f'# kernel compile / cache load: {compile_s:.2f} s (once per process, not in '
              f'the walls below)')
    print(f'{"N":>7} {"workers":>7} {"engine":>7} {"wall [s]":>9} {"us/step":>9} '
          f'{"ns/loop-step":>13} {"held":>6} {"numpy/kernel":>13}')
    for n in n_list:
        plants, _ = perturbed_plants(n, spread, seed)
        for w in workers:
            walls = {}
            for engine in engines:
                if engine == 'kernel':
                    kernel.take_timing()
                res = simulate(ppc, plants, 'paper', rate_hz=rate_hz, duration=duration,
                               workers=w, engine=engine)
                steps = res.steps
                row = {'n': n, 'workers': w, 'engine': engine, 'steps': steps,
                       'wall_s': res.wall_time_s,
                       'us_per_step': res.wall_time_s / steps * 1e6,
                       'ns_per_loop_step': res.wall_time_s / steps / n * 1e9,
                       'held_fraction': float(np.mean(res.ok))}
                if engine == 'kernel':
                    row.update(kernel.take_timing())
                walls[engine] = res.wall_time_s
                ratio = (f'{walls["numpy"] / walls["kernel"]:>13.1f}'
                         if engine == 'kernel' and 'numpy' in walls else '')
                if ratio:
                    row['numpy_over_kernel'] = walls['numpy'] / walls['kernel']
                rows.append(row)
                print(f'{n:>7} {w:>7} {engine:>7} {row["wall_s"]:>9.3f} '
                      f'{row["us_per_step"]:>9.1f} {row["ns_per_loop_step"]:>13.1f} '
                      f'{row["held_fraction"]:>6.2f} {ratio}', flush=True)
    fits = {}
    print('# where the time goes: wall = steps (a + b N), fitted over N >= 100')
    for engine in engines:
        for w in workers:
            fit = _fit([r for r in rows if r['engine'] == engine and r['workers'] == w])
            if fit is None:
                continue
            fits[f'{engine}/{w}'] = fit
            line = (f'#   {engine:>6}, {w} worker(s): a = {fit["fixed_us_per_step"]:.2f} us '
                    f'per step, b = {fit["ns_per_loop_step"]:.1f} ns per loop-step')
            if engine == 'kernel':
                big = max((r for r in rows if r['engine'] == engine and r['workers'] == w),
                          key=lambda r: r['n'])
                line += (f'; at N = {big["n"]}: {big["compiled_s"]:.2f} s in the compiled '
                         f'loop, {big["prepare_s"]:.2f} s preparing inputs (thread sums)')
            print(line)
    if out:
        with open(out, 'w', encoding='utf-8') as fh:
            json.dump({'machine': machine_info(), 'rate_hz': rate_hz, 'duration_s': duration,
                       'config': config, 'kernel_compile_s': compile_s, 'fits': fits,
                       'rows': rows}, fh, indent=2)
    return rows


def main(args=None):
    ap = argparse.ArgumentParser(description='Batch closed-loop simulator benchmark.')
    ap.add_argument('--bench', action='store_true', help='print the speed table')
    ap.add_argument('--n', default='100,1000,10000')
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--config', default=None)
    ap.add_argument('--workers', default='1')
    ap.add_argument('--engines', default='numpy',
                    help='comma-separated: numpy (the reference) and/or kernel')
    ap.add_argument('--out', default=None)
    a = ap.parse_args(args)
    benchmark([int(v) for v in a.n.split(',')], a.rate, a.duration, a.config,
              workers=[int(v) for v in a.workers.split(',')], out=a.out,
              engines=tuple(a.engines.split(',')))
    return 0


if __name__ == '__main__':
    sys.exit(main())

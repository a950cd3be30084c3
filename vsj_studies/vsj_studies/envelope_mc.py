"""`vsj-envelope-mc`: the joint Monte Carlo of a config over its reference envelope.

    vsj-envelope-mc --config config/ppc_1khz.yaml [--n 10000] [--seed 1001] [--spread 0.2]
        [--delay-max-ms 2.5] [--delay-model shipped|FILE.npz ...] [--noise 1e-6]
        [--encoder-bits 14] [--rate 1000] [--envelope dq_max=0.6 ...] [--out DIR]

Run i draws its reference (member i of `random_refs.random_references` over the config's
envelope, `--seed`: the verification seed by default), its plant (every Table I parameter
but Delta, n scaled by U(1 - spread, 1 + spread), `plants.perturbed_plants` of --seed) and
its corner: i mod 4 of

    delay    constant: a constant command delay U[0, delay_max] (seeded, per run)
             model:    a sequence drawn from the recorded real-time delays (delays.DelayModel
                       block bootstrap; 'shipped': vsj_studies/data/answer_delays_1khz.npz)
  x sensing  exact:    the state with Gaussian noise --noise [rad] on the angles, 10x that
                       [rad/s] on the velocities (noise_study.sensor_fields convention)
             enc14:    --encoder-bits encoders on q, theta, theta_k, velocities by backward
                       difference (as the simulator's velocity_source: difference)

(hardware command timing, `BatchSpec.command_delay`: a command acts from its arrival). Every
run starts at rest at its reference's start outputs (the gravity equilibrium of its own
plant, `EnvelopeReferences.initial_states`),
1 kHz, +-24 V, 10 s. A run holds when no funnel of any loop is violated for the whole run
(a run stops at its first violation: its worst ratios are up to there).

The paper check: the paper's reference (Section IV) on the nominal plant from the paper's
x(0), --paper-runs runs per corner (delays and noise drawn as above), must hold in every
run of every corner.

Reported per corner and overall: runs, share held with its 95 % Wilson interval, the loops
that broke first, the worst output |e|/rho (median, p99) and with --out a JSON and a figure
(hold share per corner, and against the constant delay). ROS-free.
"""
import argparse
import dataclasses
import math
import os
import sys

import numpy as np

from vsj_msgs_py.contract import VOLTAGE_LIMIT
from vsj_ppc_ros.envelope import BOUNDS, Envelope
from vsj_ppc_ros.law import PPCParams
from vsj_studies import batch
from vsj_studies.delays import DelayModel
from vsj_studies.montecarlo import noise_vector
from vsj_studies.plants import perturbed_plants, subset_plant
from vsj_studies.random_refs import VERIFICATION_SEED, random_references
from vsj_studies.report import (add_run_arguments, command_line, new_figure, print_written,
                                 save_figure, write_json)

DELAYS = ('constant', 'model')
SENSING = ('exact', 'enc14')
CORNERS = tuple((d, s) for d in DELAYS for s in SENSING)
SHIPPED_DELAYS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data',
                              'answer_delays_1khz.npz')


def shipped_delay_model(block_s=2.0):
    """The DelayModel of the real-time runs recorded for this package
    (vsj_studies/data/answer_delays_1khz.npz; its `provenance` says how they were made)."""
    with np.load(SHIPPED_DELAYS) as z:
        seqs = [z[k].astype(float) * 1e-6 for k in sorted(z.files) if k.startswith('run')]
        rate = float(z['rate_hz'])
    return DelayModel(seqs, rate, block_s)


def delay_model(sources):
    """'shipped' or recordings (.npz of vsj_bringup.rt_run.save_arrays) -> DelayModel."""
    if list(sources) == ['shipped']:
        return shipped_delay_model()
    return DelayModel.from_recordings(sources)


def wilson(k, n, z=1.96):
    """95 % Wilson score interval of a share k/n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def corner_fields(delay, sensing, m, seed, delay_max_s, model, noise_std, encoder_bits):
    """BatchSpec fields of m runs of a corner, and their constant delays [s] (or None)."""
    rng = np.random.default_rng([int(seed), 7, DELAYS.index(delay), SENSING.index(sensing)])
    fields = {}
    const = None
    if delay == 'constant':
        const = rng.uniform(0.0, delay_max_s, m)
        fields['command_delay'] = const
    else:
        fields['command_delay'] = model
    if sensing == 'exact':
        if noise_std > 0.0:
            fields['noise_std'] = noise_vector(noise_std)
    else:
        fields['encoder_resolution'] = [2.0 * math.pi / 2 ** encoder_bits] * 3
        fields['velocity_source'] = 'difference'
    return fields, const


def run(ppc, n, seed=VERIFICATION_SEED, envelope=None, spread=0.2, delay_max_s=2.5e-3,
        model=None, noise_std=1e-6, encoder_bits=14, rate_hz=1000.0, duration=10.0,
        voltage_limit=VOLTAGE_LIMIT, workers=1, corners=CORNERS, refs=None, progress=False):
    """The joint Monte Carlo (module docstring). Returns {corner: (BatchResult, run ids,
    constant delays or None)}; refs: EnvelopeReferences to use instead of drawing them."""
    model = shipped_delay_model() if model is None else model
    refs, plants, x0 = draws(n, seed, envelope, spread, duration, refs)
    out = {}
    for c, (delay, sensing) in enumerate(CORNERS):
        if (delay, sensing) not in corners:
            continue
        ids = np.arange(c, n, len(CORNERS))
        if len(ids) == 0:
            continue
        fields, const = corner_fields(delay, sensing, len(ids), seed, delay_max_s, model,
                                      noise_std, encoder_bits)
        res = batch.simulate(ppc, subset_plant(plants, ids), refs.subset(ids), rate_hz=rate_hz,
                             duration=duration, x0=x0[ids], voltage_limit=voltage_limit,
                             noise_seed=int(seed), late_seed=int(seed), workers=workers,
                             early_stop=True, progress=progress, desc=f'{delay}/{sensing}',
                             **fields)
        out[(delay, sensing)] = (res, ids, const)
    return out


def draws(n, seed=VERIFICATION_SEED, envelope=None, spread=0.2, duration=10.0, refs=None):
    """The joint Monte Carlo's n references (member i of `random_references` over
    `envelope`, default Envelope(); or `refs`), plants (+-spread, `perturbed_plants` of seed)
    and x(0) (each joint at rest on its own plant at its reference's start)."""
    env = Envelope() if envelope is None else envelope
    refs = random_references(n, seed, env, duration) if refs is None else refs
    plants, _ = perturbed_plants(n, spread, seed)
    return refs, plants, refs.initial_states(plants)


def paper_check(ppc, runs=25, seed=VERIFICATION_SEED, delay_max_s=2.5e-3, model=None,
                noise_std=1e-6, encoder_bits=14, rate_hz=1000.0, duration=10.0,
                voltage_limit=VOLTAGE_LIMIT, workers=1):
    """The paper's reference on the nominal plant from the paper's x(0), `runs` per corner.
    Returns {corner: BatchResult}."""
    model = shipped_delay_model() if model is None else model
    out = {}
    for delay, sensing in CORNERS:
        fields, _ = corner_fields(delay, sensing, runs, seed + 1, delay_max_s, model,
                                  noise_std, encoder_bits)
        out[(delay, sensing)] = batch.simulate(
            ppc, batch.model.TABLE_I, batch.References.paper(), rate_hz=rate_hz,
            duration=duration,
            voltage_limit=voltage_limit, noise_seed=int(seed) + 1, late_seed=int(seed) + 1,
            workers=workers, n=runs, early_stop=True, **fields)
    return out


def summarize(res):
    """Share held (with its interval), first-broken loops, worst output ratios of a result."""
    return _summary([res])


def merged_summary(results):
    """summarize over every corner of `run`'s results together."""
    return _summary([r for r, _, _ in results.values()])


def _summary(parts):
    held = np.concatenate([r.ok for r in parts])
    k, m = int(np.sum(held)), len(held)
    loops = {}
    for r in parts:
        for i in np.flatnonzero(~r.ok):
            loop = r.first(int(i))[0] or 'diverged'
            loops[loop] = loops.get(loop, 0) + 1
    worst = np.concatenate([r.worst_output_ratio for r in parts])
    return {'runs': m, 'held': k, 'fraction_held': k / m if m else math.nan,
            'wilson_95': wilson(k, m), 'first_broken': loops,
            'worst_output_ratio_p50': float(np.median(worst)),
            'worst_output_ratio_p99': float(np.percentile(worst, 99)),
            'worst_output_ratio_max': float(np.max(worst))}


def plot(results, path, title, delay_max_s):
    """Left: share held per corner with its interval; right: share held against the constant
    delay (bins of 0.25 ms), per sensing."""
    fig, axes = new_figure(1, 2, (11.0, 3.8))
    ax = axes[0, 0]
    names, vals, lo, hi = [], [], [], []
    for (d, s), (res, _, _) in results.items():
        sm = summarize(res)
        names.append(f'{d}\n{s}')
        vals.append(100 * sm['fraction_held'])
        lo.append(100 * (sm['fraction_held'] - sm['wilson_95'][0]))
        hi.append(100 * (sm['wilson_95'][1] - sm['fraction_held']))
    ax.bar(names, vals, yerr=[lo, hi], color='C0', capsize=3)
    ax.axhline(95.0, color='k', ls='--', lw=0.8, label='95 %')
    ax.set_ylim(0, 100)
    ax.set_ylabel('runs holding every funnel [%]')
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    edges = np.arange(0.0, delay_max_s + 1e-12, 0.25e-3)
    for (d, s), (res, _, const) in results.items():
        if const is None:
            continue
        k = np.clip(np.digitize(const, edges) - 1, 0, len(edges) - 2)
        share = [np.mean(res.ok[k == j]) * 100 if np.any(k == j) else np.nan
                 for j in range(len(edges) - 1)]
        ax.plot(1e3 * (edges[:-1] + edges[1:]) / 2, share, 'o-', label=s)
    ax.axhline(95.0, color='k', ls='--', lw=0.8)
    ax.set_xlabel('constant command delay [ms]')
    ax.set_ylabel('held [%]')
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, dpi=110)


def _envelope_args(items, base):
    kw = {}
    for item in items:
        name, _, value = item.partition('=')
        if name not in BOUNDS:
            raise SystemExit(f'--envelope {item!r}: bound one of {", ".join(BOUNDS)}')
        kw[name] = tuple(float(v) for v in value.split(',')) if name.endswith('range') \
            else float(value)
    return dataclasses.replace(base, **kw)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--n', type=int, default=10000)
    ap.add_argument('--seed', type=int, default=VERIFICATION_SEED)
    ap.add_argument('--spread', type=float, default=0.2)
    ap.add_argument('--delay-max-ms', type=float, default=2.5)
    ap.add_argument('--delay-model', nargs='+', default=['shipped'])
    ap.add_argument('--noise', type=float, default=1e-6, help='[rad] on angles (exact)')
    ap.add_argument('--encoder-bits', type=int, default=14)
    ap.add_argument('--envelope', nargs='*', default=[],
                    help='bound=value (ranges: min,max) replacing the config envelope')
    ap.add_argument('--paper-runs', type=int, default=25)
    add_run_arguments(ap)
    a = ap.parse_args(args)
    with batch.running_on(a.backend, a.scheduler, a.engine):
        return _main(a, args)


def _main(a, args):
    from vsj_msgs_py.spec import load_params_file
    ppc = PPCParams.from_yaml(a.config)
    env = _envelope_args(a.envelope, Envelope.from_params(load_params_file(a.config,
                                                                            'vsj_ppc')))
    model = delay_model(a.delay_model)
    common = dict(delay_max_s=a.delay_max_ms * 1e-3, model=model, noise_std=a.noise,
                  encoder_bits=a.encoder_bits, rate_hz=a.rate, duration=a.duration,
                  voltage_limit=a.voltage_limit, workers=a.workers)
    print(f'# {a.config}: {a.n} runs, seed {a.seed}, plants +-{a.spread}, delays U[0, '
          f'{a.delay_max_ms:g} ms] / {a.delay_model}, noise {a.noise:g} rad / enc'
          f'{a.encoder_bits}, {a.rate:g} Hz, +-{a.voltage_limit:g} V, {a.duration:g} s')
    print(f'# envelope {env.params()}')
    results = run(ppc, a.n, a.seed, env, a.spread, progress=a.progress, **common)
    report = {'config': a.config, 'n': a.n, 'seed': a.seed, 'spread': a.spread,
              'envelope': env.params(), 'delay_max_ms': a.delay_max_ms,
              'delay_model': a.delay_model, 'noise': a.noise, 'encoder_bits': a.encoder_bits,
              'rate_hz': a.rate, 'duration_s': a.duration, 'corners': {}}
    print(f'{"corner":>18} {"runs":>6} {"held":>7} {"95 % interval":>15} '
          f'{"worst out p50/p99":>18}  first broken')
    for (d, s), (res, _, _) in results.items():
        sm = summarize(res)
        report['corners'][f'{d}/{s}'] = sm
        _row(corner_label(d, s, a.encoder_bits), sm)
    total = merged_summary(results)
    report['all'] = total
    _row('all', total)
    paper = paper_check(ppc, a.paper_runs, a.seed, **common) if a.paper_runs else {}
    report['paper'] = {f'{d}/{s}': summarize(r) for (d, s), r in paper.items()}
    for (d, s), sm in zip(paper, report['paper'].values()):
        _row(f'paper {corner_label(d, s, a.encoder_bits)}', sm)
    ok = total['fraction_held'] >= 0.95 and all(
        sm['fraction_held'] == 1.0 for sm in report['paper'].values())
    print(f'# joint Monte Carlo {"meets" if ok else "misses"} >= 95 % held and 100 % of the '
          'paper reference per corner')
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        fig = plot(results, os.path.join(a.out, 'envelope_mc.png'),
                   f'{os.path.basename(a.config)}: {a.n} runs over its envelope',
                   a.delay_max_ms * 1e-3)
        data = write_json(a.out, 'envelope_mc.json', report,
                          command_line('vsj-envelope-mc', args))
        print_written([fig], [data])
    return 0 if ok else 1


def corner_label(delay, sensing, encoder_bits):
    """A corner as printed: the encoder sensing named by its resolution (the report's keys
    keep the corner names of CORNERS)."""
    return f'{delay}/{f"enc{encoder_bits}" if sensing == "enc14" else sensing}'


def _row(name, sm):
    lo, hi = sm['wilson_95']
    print(f'{name:>18} {sm["runs"]:>6} {100 * sm["fraction_held"]:>6.1f}% '
          f'{100 * lo:>6.1f}-{100 * hi:>5.1f}% {sm["worst_output_ratio_p50"]:>8.3f}/'
          f'{sm["worst_output_ratio_p99"]:<8.3f}  {sm["first_broken"]}', flush=True)


if __name__ == '__main__':
    sys.exit(main())

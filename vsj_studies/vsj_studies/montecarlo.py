"""`vsj-montecarlo`: robustness of a PPC configuration to plant uncertainty and sensor noise.

    vsj-montecarlo --config config/ppc_1khz.yaml --rate 1000 --n 1000 --spread 0.3 --seed 0 \
        [--noise 1e-4 1e-3] [--reference paper] [--out DIR]

Every Table I parameter except the geometry Delta and n (M, J_theta, J_k, B_theta, B_k, m,
l_c, K_E, K_R, k_theta, k_k) is scaled by an independent U(1 - spread, 1 + spread) factor
per run (numpy default_rng(seed)); the controller is unchanged. The closed loops run in the
batch simulator (the node's law and model code) at --rate with the +-24 V limit (or
--voltage-limit), for --duration s, from the scenario's x(0) (the paper's for the paper
reference).

Reported per noise level (0 first, then each --noise): the fraction of runs that meet the
output spec with no violation in any loop (`held`: every funnel held; `meet_0.8`: and max
|e|/rho <= 0.8 for both outputs), the worst normalized errors, and with --out a figure per
level (DIR/montecarlo.png, DIR/montecarlo_noise<j>.png; the numbers in DIR/montecarlo.json):
histogram of each run's worst output |e|/rho with the 0.8 and 1.0 lines and the share that
held, and the envelope (min/max over all runs) of e_q(t) against +-rho_q(t). --noise STD
adds Gaussian noise (seeded by --seed) to what the controller sees: STD [rad] on q, theta,
theta_k and --velocity-noise-ratio x STD [rad/s] on the velocities, or 6 comma-separated
stds. With noise, e/rho is the controller's view (measured state); the envelope shows the
true e_q.
"""
import argparse
import json
import os
import sys

import numpy as np

from vsj_studies import batch
from vsj_studies.noise_study import SENSORS, sensor_fields
from vsj_studies.report import (add_run_arguments, command_line, new_figure, print_written,
                                 save_figure, write_json)
from vsj_msgs_py.contract import PPC_LOOPS, VOLTAGE_LIMIT
from vsj_ppc_ros.law import PPCParams, performance


def noise_vector(text, velocity_ratio=10.0):
    parts = [float(v) for v in str(text).split(',')]
    if len(parts) == 6:
        return np.array(parts)
    if len(parts) != 1:
        raise ValueError(f'--noise {text!r}: one std or 6 comma-separated stds')
    s = parts[0]
    return np.array([s, velocity_ratio * s, s, velocity_ratio * s, s, velocity_ratio * s])


def run(ppc, rate_hz, n, spread, seed, noise=None, reference='paper', duration=10.0,
        voltage_limit=VOLTAGE_LIMIT, workers=1, progress=False, sensor=None):
    """n plants +-spread (seed) on `reference`; sensor: a setting of
    vsj_studies.noise_study.SENSORS (encoders, velocities by difference) seen by the law
    besides `noise` (None: ideal). Returns (BatchResult, plant factors)."""
    sensing = sensor_fields(sensor) if sensor else {}
    if noise is not None:
        sensing['noise_std'] = noise
    plants, factors = batch.perturbed_plants(n, spread, seed)
    if reference == 'paper':
        refs, x0 = batch.References.paper(), batch.PAPER_INITIAL_STATE
    else:
        fam = batch.reference_family(reference)
        idx = np.arange(n) % fam.n
        refs = fam.subset(idx)
        x0 = batch.scenario_states(fam)[idx]
    res = batch.simulate(ppc, plants, refs, rate_hz=rate_hz, duration=duration, x0=x0,
                         voltage_limit=voltage_limit, noise_seed=seed,
                         envelope=('e_q_true', 'e_theta_k_true'), workers=workers,
                         progress=progress, desc=f'MC {n} @ {rate_hz:g} Hz', **sensing)
    return res, factors


def _nanmax(v):
    v = np.asarray(v, dtype=float)
    return None if np.all(np.isnan(v)) else float(np.nanmax(v))


def summarize(res, factors, noise):
    worst_out = res.worst_output_ratio
    held = res.ok
    meet = res.meets(0.8)
    i_worst = int(np.argmax(worst_out + 10.0 * ~held))
    first = [res.first(i) for i in range(res.n)]
    loops_failed = {}
    for loop, _ in first:
        if loop is not None:
            loops_failed[loop] = loops_failed.get(loop, 0) + 1
    worst_factors = {k: float(v[i_worst]) for k, v in factors.items()}
    return {
        'noise_std': None if noise is None else [float(v) for v in noise],
        'runs': int(res.n),
        'fraction_held': float(np.mean(held)),
        'fraction_meet_0_8': float(np.mean(meet)),
        'fraction_outputs_in_funnel': float(np.mean(
            (res.max_ratio['q'] < 1.0) & (res.max_ratio['theta_k'] < 1.0))),
        'worst_ratio_e_q': float(np.max(res.max_ratio['q'])),
        'worst_ratio_e_theta_k': float(np.max(res.max_ratio['theta_k'])),
        'worst_ratio_e_q_true': float(np.max(res.max_true_ratio[:, 0])),
        'worst_ratio_e_theta_k_true': float(np.max(res.max_true_ratio[:, 1])),
        'worst_ratio': {k: float(np.max(res.max_ratio[k])) for k in PPC_LOOPS},
        'median_worst_output_ratio': float(np.median(worst_out)),
        'p99_worst_output_ratio': float(np.percentile(worst_out, 99)),
        'first_violated_loop_counts': loops_failed,
        'max_abs_u_m_after_0_1s': _nanmax(res.max_abs_u_after[:, 0]),
        'max_abs_u_k_after_0_1s': _nanmax(res.max_abs_u_after[:, 1]),
        'worst_run': i_worst, 'worst_run_factors': worst_factors,
        'wall_time_s': res.wall_time_s,
    }


def plot(res, path, title, ppc):
    """Left: `plot_worst_ratios`; right: `plot_error_envelope`. Written as PNG to `path`;
    returns the path."""
    fig, axes = new_figure(1, 2, (11.0, 4.0))
    plot_worst_ratios(axes[0, 0], res)
    plot_error_envelope(axes[0, 1], res, ppc)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, dpi=110)


def plot_worst_ratios(ax, res):
    """On `ax`: histogram of each run's worst output max |e|/rho (clipped at 2) with the 0.8
    margin and the funnel edge 1.0, and the share of runs that hold every funnel."""
    worst = res.worst_output_ratio
    held, meet = np.mean(res.ok) * 100.0, np.mean(res.meets(0.8)) * 100.0
    ax.hist(np.minimum(worst, 2.0), bins=40, color='C0')
    ax.axvline(0.8, color='gray', ls=':', label='margin 0.8')
    ax.axvline(1.0, color='k', ls='--', label='funnel edge 1.0')
    ax.text(0.98, 0.95, f'every funnel held: {held:.1f} % of {res.n} runs\n'
            f'outputs <= 0.8: {meet:.1f} %', transform=ax.transAxes, ha='right', va='top',
            fontsize=8, bbox={'facecolor': 'white', 'alpha': 0.8, 'lw': 0})
    ax.set_xlabel('worst output max |e|/rho per run [-] (clipped at 2)')
    ax.set_ylabel('runs')
    ax.legend(fontsize=8, loc='center right')
    ax.set_title('worst output |e|/rho per run', fontsize=9)


def plot_error_envelope(ax, res, ppc):
    """On `ax`: the envelope (min/max over the runs) of the true e_q(t) [rad] (a batch with
    envelope 'e_q_true') against +-rho_q(t) of the configuration."""
    t = res.envelope_t
    lo, hi = res.envelope['e_q_true']
    lp = ppc.loops['q']
    rho = performance(t, lp.rho_0, lp.rho_inf, lp.l)
    ax.fill_between(t, lo, hi, color='C0', alpha=0.5, label='e_q envelope (all runs)')
    ax.plot(t, rho, 'k--', lw=0.8, label='+-rho_q (configuration)')
    ax.plot(t, -rho, 'k--', lw=0.8)
    ax.set_ylim(-0.03, 0.03)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('e_q [rad]')
    ax.legend(fontsize=8, loc='upper right')
    ax.set_title('link error envelope (rho_0 may be widened at activation)', fontsize=9)


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True)
    ap.add_argument('--rate', type=float, required=True)
    ap.add_argument('--n', type=int, default=1000)
    ap.add_argument('--spread', type=float, default=0.3)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--noise', nargs='*', default=[], help='std levels (see module doc)')
    ap.add_argument('--velocity-noise-ratio', type=float, default=10.0)
    ap.add_argument('--sensor', default=None, choices=list(SENSORS),
                    help='a sensor setting of vsj-noise-study (e.g. "enc14 diff": 14-bit '
                    'encoders, velocities by difference) in every run, besides --noise')
    ap.add_argument('--reference', default='paper', choices=('paper', 'small', 'standard'),
                    help='paper, or a family (run i gets member i mod size)')
    add_run_arguments(ap)
    a = ap.parse_args(args)
    with batch.running_on(a.backend, a.scheduler, a.engine):
        return _main(a, args)


def _main(a, args):
    ppc = PPCParams.from_yaml(a.config)
    levels = [None] + [noise_vector(s, a.velocity_noise_ratio) for s in a.noise]
    report = {'config': a.config, 'rate_hz': a.rate, 'n': a.n, 'spread': a.spread,
              'seed': a.seed, 'reference': a.reference, 'sensor': a.sensor or 'ideal',
              'duration_s': a.duration,
              'voltage_limit': a.voltage_limit, 'levels': []}
    print(f'# {a.config} at {a.rate:g} Hz, {a.n} plants +-{a.spread}, seed {a.seed}, '
          f'{a.reference} reference, +-{a.voltage_limit:g} V, {a.duration:g} s, sensors '
          f'{a.sensor or "ideal"}')
    print(f'{"noise std":>28} {"held":>7} {"<=0.8":>7} {"worst e_q/rho":>13} '
          f'{"worst e_thk/rho":>15} {"first violated loops":>28} {"wall [s]":>8}')
    if a.out:
        os.makedirs(a.out, exist_ok=True)
    figures = []
    for j, noise in enumerate(levels):
        res, factors = run(ppc, a.rate, a.n, a.spread, a.seed, noise, a.reference, a.duration,
                           a.voltage_limit, a.workers, a.progress, a.sensor)
        s = summarize(res, factors, noise)
        report['levels'].append(s)
        label = 'none' if noise is None else ','.join(f'{v:g}' for v in noise[:2])
        print(f'{label:>28} {s["fraction_held"] * 100:>6.1f}% {s["fraction_meet_0_8"] * 100:>6.1f}% '
              f'{s["worst_ratio_e_q"]:>13.4g} {s["worst_ratio_e_theta_k"]:>15.4g} '
              f'{json.dumps(s["first_violated_loop_counts"]):>28} {s["wall_time_s"]:>8.1f}',
              flush=True)
        if a.out:
            name = 'montecarlo.png' if noise is None else f'montecarlo_noise{j}.png'
            figures.append(plot(res, os.path.join(a.out, name),
                                f'{os.path.basename(a.config)} @ {a.rate:g} Hz, {a.n} plants '
                                f'+-{a.spread}, noise {label}', ppc))
            s['figure'] = name
    if not a.out:
        print_written()
        return 0
    data = write_json(a.out, 'montecarlo.json', report, command_line('vsj-montecarlo', args))
    print_written(figures, [data])
    return 0


if __name__ == '__main__':
    sys.exit(main())

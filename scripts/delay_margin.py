"""The constant-command-delay row of the datasheet for gain sets and scaled variants of them
(docs/studies.md, "Toward 2.5 ms of delay margin").

    .venv/bin/python scripts/delay_margin.py CONFIG [CONFIG ...]
        [--scale theta_k.kappa=0.5 --scale v_k.kappa=0.5,v_k.rho_inf=1.5 ...]
        [--delays 0,1,2,2.5,3] [--n 200] [--write DIR]

Per config, and per `--scale` variant of each (the named loop fields multiplied by the
factors; a rho_0 below a scaled rho_inf is raised to 1.2 rho_inf): the share of N runs that
held every funnel for 10 s at each constant command delay [ms] with its 95 % interval and
the loop that broke first most often. The runs are the datasheet's base cell
(scripts/envelope_datasheet.py: references of the verification seed over the default
envelope from the paper's pose, nominal plant, exact sensing + 1e-9 rad seeded noise, 1 kHz,
+-24 V). `--write DIR`: each variant as a params file (the config's node parameters kept),
for vsj-envelope-mc, scripts/node_replay.py or the nodes.
"""
import argparse
import dataclasses
import os

from envelope_datasheet import cell
from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros import schema
from vsj_ppc_ros.law import PPCParams
from vsj_studies.random_refs import VERIFICATION_SEED, random_references


def scaled(params, factors):
    """params with each 'loop.field' of `factors` multiplied by its factor."""
    loops = dict(params.loops)
    for key, f in factors.items():
        name, field = key.split('.')
        lp = loops[name]
        new = {field: getattr(lp, field) * f}
        if field == 'rho_inf' and lp.rho_0 < 1.2 * new[field]:
            new['rho_0'] = 1.2 * new[field]
        loops[name] = dataclasses.replace(lp, **new)
    return dataclasses.replace(params, loops=loops)


def parse_scale(text):
    """'theta_k.kappa=0.5,v_k.kappa=0.7' -> {'theta_k.kappa': 0.5, 'v_k.kappa': 0.7}."""
    out = {}
    for item in text.split(','):
        key, value = item.split('=')
        out[key.strip()] = float(value)
    return out


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('configs', nargs='+')
    ap.add_argument('--scale', action='append', default=[],
                    help="loop.field=factor[,loop.field=factor...]; repeat for more variants")
    ap.add_argument('--delays', default='0,1,2,2.5,3', help='constant command delays [ms]')
    ap.add_argument('--n', type=int, default=200)
    ap.add_argument('--write', help='write each variant as a params file into this directory')
    a = ap.parse_args(args)
    refs = random_references(a.n, VERIFICATION_SEED, start_mode='paper')
    delays = [float(d) * 1e-3 for d in a.delays.split(',')]
    print('set | ' + ' | '.join(f'{d * 1e3:g} ms' for d in delays))
    for config in a.configs:
        base = PPCParams.from_yaml(config)
        node_values = {k: v for k, v in load_params_file(config, 'vsj_ppc').items()
                       if k in schema.NODE_KEYS}
        for text in [''] + a.scale:
            factors = parse_scale(text) if text else {}
            params = scaled(base, factors)
            name = os.path.basename(config) + (f' {text}' if text else '')
            if a.write and text:
                os.makedirs(a.write, exist_ok=True)
                stem = os.path.splitext(os.path.basename(config))[0]
                path = os.path.join(a.write, f'{stem}_{text.replace(",", "_")}.yaml')
                params.to_yaml(path, header=f'# {config} with {text} (scripts/delay_margin.py)',
                               node_values=node_values)
                name += f' -> {path}'
            cells = [cell(params, 1000, refs, command_delay=d) for d in delays]
            print(name + ' | ' + ' | '.join(
                f'{100 * c["share"]:.1f} % ({100 * c["wilson_95"][0]:.0f}-'
                f'{100 * c["wilson_95"][1]:.0f}) {c["mostly"]}' for c in cells), flush=True)


if __name__ == '__main__':
    main()

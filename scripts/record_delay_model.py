"""Record the real-time answer delays the studies draw from (vsj_studies/data/
answer_delays_1khz.npz, `envelope_mc.shipped_delay_model`).

    .venv/bin/python scripts/record_delay_model.py [--runs 3] [--seconds 30]
        [--layouts two-process,composed] [--rt-priority 0] [--out FILE]
    .venv/bin/python scripts/record_delay_model.py --pack DIR/*.npz [--out FILE]

Runs `vsj-bench --realtime-only` (1 kHz, `command_timing: arrival`, config/ppc_1khz.yaml,
each run saved by vsj_bringup.rt_run.save_arrays), or packs runs saved before, into one
compressed file: per run its answer delay per period since activation as float32 [us]
(inf: no command answered that state), the rate, and a provenance text (command, machine,
load average before and after, per-run percentiles).
"""
import argparse
import datetime
import glob
import os
import subprocess
import sys
import tempfile

import numpy as np

from vsj_studies.report import machine_info

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, 'vsj_studies', 'vsj_studies', 'data', 'answer_delays_1khz.npz')


def _load():
    with open('/proc/loadavg', encoding='utf-8') as fh:
        return ' '.join(fh.read().split()[:3])


def pack(paths, out, note):
    runs, rates, lines = {}, set(), []
    for k, path in enumerate(sorted(paths)):
        with np.load(path) as z:
            d = np.asarray(z['answer_delay'], dtype=float)
            rates.add(float(z['rate_hz']))
        runs[f'run{k}'] = (d * 1e6).astype(np.float32)
        fin = d[np.isfinite(d)]
        lines.append(f'{os.path.basename(path)}: {len(d)} periods, p50/p99/max '
                     f'{np.percentile(fin, 50) * 1e6:.0f}/{np.percentile(fin, 99) * 1e6:.0f}/'
                     f'{fin.max() * 1e6:.0f} us, > 1 ms {np.mean(d > 1e-3) * 100:.1f} %, '
                     f'unanswered {np.mean(~np.isfinite(d)) * 100:.2f} %')
    if len(rates) != 1:
        raise SystemExit(f'recordings at rates {sorted(rates)}')
    text = '\n'.join([note, f'machine: {machine_info()}'] + lines)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    np.savez_compressed(out, rate_hz=rates.pop(), provenance=np.array(text), **runs)
    print(text)
    print(f'data: {out}')


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=30.0)
    ap.add_argument('--layouts', default='two-process,composed')
    ap.add_argument('--rt-priority', type=int, default=0)
    ap.add_argument('--pack', nargs='+', default=None, help='.npz runs saved before')
    ap.add_argument('--note', default='')
    ap.add_argument('--out', default=DEFAULT_OUT)
    a = ap.parse_args(args)
    when = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    if a.pack:
        return pack([p for pat in a.pack for p in glob.glob(pat)], a.out,
                    f'packed {when} from {a.pack}; {a.note}')
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [os.path.join(os.path.dirname(sys.executable), 'vsj-bench'), '--realtime-only',
               '--layouts', a.layouts, '--runs', str(a.runs), '--realtime-seconds',
               str(a.seconds), '--save-dir', tmp, '--ppc-params',
               os.path.join(ROOT, 'config', 'ppc_1khz.yaml'), '--no-progress']
        if a.rt_priority:
            cmd += ['--rt-priority', str(a.rt_priority)]
        before = _load()
        subprocess.run(cmd, check=True)
        shown = ' '.join(['vsj-bench'] + [os.path.relpath(c, ROOT) if c.startswith(ROOT)
                                          else ('DIR' if c == tmp else c) for c in cmd[1:]])
        note = (f'recorded {when}: {shown}; load average before {before}, after '
                f'{_load()}; {a.note}')
        return pack(glob.glob(os.path.join(tmp, '*.npz')), a.out, note)


if __name__ == '__main__':
    sys.exit(main())

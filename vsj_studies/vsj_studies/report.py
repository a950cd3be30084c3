"""What the long commands write and show: strict JSON (`json_safe`), the machine a number
was measured on (`machine_info`), the options the study commands share, the progress bar
(`progress_bar`), figures (`new_figure`, `save_figure`: matplotlib's Agg `Figure`, no pyplot
state) and the closing lines that name what was written (`print_written`).

Every long command (`vsj-rate-study`, `vsj-tune`, `vsj-montecarlo`, `vsj-noise-study`,
`vsj-bench`, `vsj-demo`, `vsj-analyze`) shows one updating progress line on stderr
(`--no-progress` hides it) and ends with, on stderr::

    data: PATH[, PATH...]
    figures: PATH[, PATH...]
"""
import argparse
import json
import math
import os
import platform
import sys

import numpy as np

from vsj_msgs_py.contract import VOLTAGE_LIMIT


def json_safe(obj):
    """obj with every non-finite float replaced by None and numpy values made plain (strict
    JSON), recursively through dicts, lists and tuples (tuples become lists)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    return obj


def write_json(out_dir, name, doc, command):
    """out_dir/name: doc (json_safe) with the machine and the command line that made it;
    creates out_dir. Returns the path."""
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, name)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(json_safe({**doc, 'machine': machine_info(), 'command': command}), fh,
                  indent=2)
    return path


def command_line(prog, args=None):
    """`prog` and its arguments as run (sys.argv when args is None)."""
    return prog + ' ' + ' '.join(sys.argv[1:] if args is None else args)


def machine_info():
    """{'cpu': model name, 'cpus': logical CPUs, 'python', 'platform', 'numpy': versions}."""
    cpu = platform.processor() or ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cpu': cpu, 'cpus': os.cpu_count(), 'python': platform.python_version(),
            'platform': platform.platform(), 'numpy': np.__version__}


def add_run_arguments(parser, duration=10.0, voltage_limit=VOLTAGE_LIMIT, voltage_type=float,
                      voltage_help='[V]'):
    """The options every study command shares: simulated time, supply, where the runs go
    (local processes or a Dask cluster) and on which engine (use
    `batch.running_on(args.backend, args.scheduler, args.engine)` around the study), output
    directory, progress bar."""
    parser.add_argument('--duration', type=float, default=duration, help='[s] simulated')
    parser.add_argument('--voltage-limit', type=voltage_type, default=voltage_limit,
                        help=voltage_help)
    add_backend_arguments(parser)
    parser.add_argument('--out', default=None, help='directory for the JSON and figures')
    add_progress_argument(parser)


def add_progress_argument(parser):
    """--progress / --no-progress (default: shown) into `args.progress`."""
    parser.add_argument('--progress', action=argparse.BooleanOptionalAction, default=True,
                        help='one updating progress line on stderr (default: shown)')


def progress_bar(total, desc=None, unit='it', enabled=True, **kwargs):
    """A tqdm bar of `total` `unit`s on stderr: one line, updated in place and removed when
    closed, shown whether or not stderr is a terminal; a disabled bar when not `enabled`.

    Parameters
    ----------
    total : int
        Units to reach.
    desc : str, optional
        Label in front of the bar.
    unit : str
        Name of one unit ('step', 'gen', 'part').
    enabled : bool
        False: a bar whose methods do nothing.
    **kwargs
        Further tqdm options.

    Returns
    -------
    tqdm.tqdm
    """
    from tqdm import tqdm
    options = {'file': sys.stderr, 'leave': False, 'mininterval': 0.5, 'dynamic_ncols': True,
               'disable': not enabled, **kwargs}
    return tqdm(total=total, desc=desc, unit=unit, **options)


def new_figure(rows=1, cols=1, size_in=(8.0, 3.0), sharex=False):
    """An Agg `Figure` (no pyplot state) of rows x cols axes, constrained layout.

    Parameters
    ----------
    rows, cols : int
        Grid of axes.
    size_in : (float, float)
        Figure width, height [in].
    sharex : bool
        One x axis for every panel.

    Returns
    -------
    (matplotlib.figure.Figure, numpy.ndarray of Axes of shape (rows, cols))
    """
    from matplotlib.figure import Figure
    fig = Figure(figsize=size_in, layout='constrained')
    return fig, fig.subplots(rows, cols, sharex=sharex, squeeze=False)


def save_figure(fig, path, dpi=120):
    """Write `fig` as PNG to `path` (its directory created); returns str(path)."""
    directory = os.path.dirname(os.fspath(path))
    if directory:
        os.makedirs(directory, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return os.fspath(path)


def print_written(figures=(), data=(), file=None, none='no --out given'):
    """The closing lines of a long command on stderr: `data: ...` (when any) and
    `figures: ...` (`figures: none (<none>)` when there are none, e.g. without --out)."""
    file = sys.stderr if file is None else file
    if data:
        print('data: ' + ', '.join(os.fspath(p) for p in data), file=file, flush=True)
    shown = ', '.join(os.fspath(p) for p in figures) if figures else f'none ({none})'
    print(f'figures: {shown}', file=file, flush=True)


def add_engine_argument(parser):
    """--engine kernel|numpy: the batch's compiled engine (default) or the numpy reference."""
    parser.add_argument('--engine', choices=('kernel', 'numpy'), default='kernel',
                        help='batch engine: the compiled closed loop (default) or the numpy '
                             'reference implementation')


def add_backend_arguments(parser):
    """--workers (local processes, threads with the kernel), --backend local|dask,
    --scheduler ADDRESS and --engine."""
    parser.add_argument('--workers', type=int, default=1,
                        help='local processes (numpy engine) or threads (kernel)')
    parser.add_argument('--backend', choices=('local', 'dask'), default='local',
                        help='local processes, or a Dask distributed cluster')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='Dask scheduler, e.g. tcp://host:8786 (with --backend dask)')
    add_engine_argument(parser)

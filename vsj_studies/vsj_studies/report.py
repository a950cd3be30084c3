"""What the studies write: strict JSON (`json_safe`), the machine a number was measured on
(`machine_info`), and the options the study commands share."""
import math
import os
import platform

import numpy as np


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


def add_run_arguments(parser, duration=10.0, voltage_limit=24.0, voltage_type=float,
                      voltage_help='[V]'):
    """The options every study command shares: simulated time, supply, where the runs go
    (local processes or a Dask cluster: use `batch.running_on(args.backend,
    args.scheduler)` around the study), output directory, progress bar."""
    parser.add_argument('--duration', type=float, default=duration, help='[s] simulated')
    parser.add_argument('--voltage-limit', type=voltage_type, default=voltage_limit,
                        help=voltage_help)
    add_backend_arguments(parser)
    parser.add_argument('--out', default=None, help='directory for the JSON and figures')
    parser.add_argument('--progress', action='store_true')


def add_backend_arguments(parser):
    """--workers (local processes), --backend local|dask and --scheduler ADDRESS."""
    parser.add_argument('--workers', type=int, default=1, help='local processes')
    parser.add_argument('--backend', choices=('local', 'dask'), default='local',
                        help='local processes, or a Dask distributed cluster')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='Dask scheduler, e.g. tcp://host:8786 (with --backend dask)')

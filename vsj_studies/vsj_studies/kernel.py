"""The compiled engine of the batch: `batch.simulate(..., engine='kernel')`.

One shard of a batch (the runs `ids`) is run by `kernel_core.run_runs`, one run after the
other, every run over all its steps in compiled code; the result is the `BatchResult` the
numpy engine (`loop.BatchLoop`, the reference implementation) gives for the same runs, to
rounding of the transcendental functions. Everything the numpy engine simulates is covered:
plants, law parameters and x(0) per run, the paper's reference, `scenarios.References`
families and any other reference (sampled at the step stamps here), voltage limits, the
activation rules and re-arms, violation policies, early stops, the velocity filters, the
integral extension (both theta_r_integral_init rules), sensors (noise from the same per-run
streams, `streams`; encoders; differenced velocities), late commands, command delays
(constants, sequences, `delays.DelayModel`), envelopes and traces.

The runs are independent in the kernel (no compaction: a stopped run just ends), and a
shard runs in one thread with the GIL released, so `batch.simulate` runs the shards of a
local batch in threads of one process (no process start-up, no pickling). The random
numbers of a run are drawn here from its own streams, in chunks of runs, so memory stays
bounded whatever N is.

numba compiles `kernel_core` on first use and caches the machine code on disk beside the
module (`cache=True`); `compile_seconds()` reports what loading or compiling took in this
process.
"""
import functools
import importlib.util
import math
import threading
import time

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_OUTPUT_LOOPS
from vsj_ppc_ros.filters import VELOCITY_FILTERS
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.schema import (FUNNEL_INIT_MODES, LOOP_FIELDS, ON_VIOLATION_MODES,
                                THETA_R_INTEGRAL_INITS)
from vsj_sim_ros import model
from vsj_sim_ros.sensors import VELOCITY_SOURCES
from vsj_studies import streams
from vsj_studies.loop import (batch_result, delay_line, empty_results, signal_getter,
                              trace_positions)
from vsj_studies.report import progress_bar
from vsj_studies.runs import per_run
from vsj_studies.scenarios import References

CHUNK_VALUES = 1 << 22      # random values drawn per chunk of runs (32 MB of float64)
# Runs without sensors, filters, late commands, delays or records go to kernel_lanes (the
# runs side by side, vectorized); [False] sends every run to kernel_core.run_runs.
LANES_ENABLED = [True]

_COMPILE = {'seconds': None}
# Seconds spent in this process since the last `take_timing()`: preparing the inputs and
# drawing the random numbers (Python, numpy), and inside the compiled loop.
_TIMING = {'prepare_s': 0.0, 'compiled_s': 0.0}
_TIMING_LOCK = threading.Lock()


def take_timing():
    """{'prepare_s', 'compiled_s'} summed over the shards run since the last call (every
    thread of this process), then reset."""
    with _TIMING_LOCK:
        out = dict(_TIMING)
        for key in _TIMING:
            _TIMING[key] = 0.0
    return out


def _account(key, seconds):
    with _TIMING_LOCK:
        _TIMING[key] += seconds


def available():
    """'' when numba imports, else the reason the kernel cannot run."""
    if importlib.util.find_spec('numba') is None:
        return 'numba is not installed (requirements.txt pins it)'
    return ''


def unsupported(ppc):
    """'' when the kernel runs these law parameters, else why not. Output loops with M < 1
    under funnel_init 'neutral' keep their configured funnels (funnel_init_outputs
    'configured'); the kernel's activation re-centres every loop, so it leaves them to the
    numpy engine."""
    if ppc.funnel_init != 'neutral' or ppc.funnel_init_outputs != 'configured':
        return ''
    if any(np.any(np.asarray(ppc.loops[k].M) < 1.0) for k in PPC_OUTPUT_LOOPS):
        return ("output loops with M < 1 under funnel_init 'neutral' and funnel_init_outputs "
                "'configured' are not in the kernel")
    return ''


def _core():
    from vsj_studies import kernel_core
    return kernel_core


def compile_seconds():
    """Seconds this process spent compiling or loading the kernel from its disk cache (the
    first call; later calls return the same figure)."""
    if _COMPILE['seconds'] is None:
        t = time.perf_counter()
        core = _core()
        from vsj_studies.batch import BatchSpec
        from vsj_ppc_ros.law import PPCParams
        spec = BatchSpec(duration=0.002)
        x0 = np.asarray(model.PAPER_INITIAL_STATE, dtype=float)[None]
        _run_chunk(core, spec, PPCParams.paper(), model.TABLE_I, paper_reference, x0, None,
                   np.arange(1), {}, None)                              # kernel_lanes
        _run_chunk(core, spec, PPCParams.paper(), model.TABLE_I, paper_reference, x0,
                   np.zeros((1, 6)) + 1e-9, np.arange(1), {}, None)    # kernel_core
        _COMPILE['seconds'] = time.perf_counter() - t
        take_timing()
    return _COMPILE['seconds']


@functools.lru_cache(maxsize=8)
def _stamps(steps, rate_hz):
    """t_k [s] of the steps (model.step_stamp_s), read-only."""
    t = np.array([model.step_stamp_s(k, rate_hz) for k in range(steps)])
    t.flags.writeable = False
    return t


def _rows(value, m, width=None):
    """value (float, (m,), (width,) or (m, width)) as a C-contiguous (m,) / (m, width)."""
    a = np.asarray(value, dtype=float)
    shape = (m,) if width is None else (m, width)
    return np.array(np.broadcast_to(a, shape), dtype=float)      # a writable copy


def _law_inputs(ppc, m):
    """(lps (m, 6, 7), violation margins, voltage limits, k_I, integral limits) of m runs."""
    lps = np.empty((m, 6, len(LOOP_FIELDS)))
    for k, name in enumerate(PPC_LOOPS):
        lp = ppc.loops[name]
        for j, f in enumerate(LOOP_FIELDS):
            lps[:, k, j] = per_run(getattr(lp, f), m)
    return (lps, _rows(ppc.violation_margin, m), _rows(ppc.voltage_limit, m),
            _rows(ppc.theta_r_integral, m), _rows(ppc.theta_r_integral_limit, m))


def _plant_inputs(core, plant, m):
    cols = []
    for f in core.PLANT_FIELDS:
        if f == 'g_l':      # m g l_c, as VSAParams computes it
            cols.append(per_run(plant.m, m) * per_run(plant.g, m) * per_run(plant.l_c, m))
        else:
            cols.append(per_run(getattr(plant, f), m))
    return np.ascontiguousarray(np.stack(cols, axis=1))


def _reference_inputs(core, reference, m, stamps):
    """(kind, refs (m, 13), tables) of a reference for m runs (kernel_core module docstring)."""
    empty = np.zeros((1, 1, 2))
    if reference is paper_reference:
        return 0, np.zeros((m, len(core.REF_FIELDS))), empty
    if isinstance(reference, References):
        return 1, np.ascontiguousarray(np.stack(
            [per_run(getattr(reference, f), m) for f in core.REF_FIELDS], axis=1)), empty
    if hasattr(reference, 'table'):         # sampled at every stamp at once (m, steps, 2)
        return 2, np.zeros((m, len(core.REF_FIELDS))), np.ascontiguousarray(
            reference.table(stamps), dtype=float)
    values = [reference(float(t)) for t in stamps]
    w = m if any(np.size(v[0]) > 1 or np.size(v[1]) > 1 for v in values[:1]) else 1
    q = np.array([np.broadcast_to(np.asarray(v[0], dtype=float), (w,)) for v in values])
    tk = np.array([np.broadcast_to(np.asarray(v[1], dtype=float), (w,)) for v in values])
    table = np.ascontiguousarray(np.stack((q.T, tk.T), axis=2))   # (m or 1, steps, 2)
    return 2, np.zeros((m, len(core.REF_FIELDS))), table


def _options(core, spec, ppc, noise, m):
    o = np.zeros(len(core.OPT), dtype=np.int64)
    f = np.zeros(len(core.FOPT))
    res = spec.encoder_resolution
    quantized = res is not None and bool(np.any(res))
    sensor = not (noise is None and not quantized and spec.velocity_source == 'model')
    if spec.velocity_source not in VELOCITY_SOURCES:
        raise ValueError(f'velocity_source = {spec.velocity_source!r}: one of '
                         f'{" | ".join(VELOCITY_SOURCES)}')
    set_ = dict(funnel_init=FUNNEL_INIT_MODES.index(ppc.funnel_init),
                on_violation=ON_VIOLATION_MODES.index(ppc.on_violation),
                integral=int(np.any(np.asarray(ppc.theta_r_integral) > 0.0)),
                integral_init=THETA_R_INTEGRAL_INITS.index(ppc.theta_r_integral_init),
                filter=VELOCITY_FILTERS.index(ppc.velocity_filter),
                sensor=int(sensor), noisy=int(noise is not None), quantized=int(quantized),
                velocity_source=VELOCITY_SOURCES.index(spec.velocity_source),
                late=int(spec.late_commands is not None),
                hold=int(bool(spec.hold_until_command)), early_stop=int(spec.early_stop),
                k_conv=math.ceil(spec.t_converged * spec.rate_hz - 1e-9),
                k_volt=math.ceil(spec.t_voltage * spec.rate_hz - 1e-9),
                substeps=spec.substeps, steps=spec.steps, trace_every=spec.trace_every)
    for name, v in set_.items():
        o[core.OPT[name]] = v
    f[core.FOPT['dt']] = 1.0 / spec.rate_hz
    f[core.FOPT['stop_ratio']] = (np.nan if spec.stop_output_ratio is None
                                  else float(spec.stop_output_ratio))
    f[core.FOPT['filter_hz']] = float(ppc.velocity_filter_hz)
    late = spec.late_commands
    if late is not None:
        for name in ('p', 'p_burst', 'burst_steps', 'p_in_burst'):
            f[core.FOPT[name]] = getattr(late, name)
    return o, f, quantized


def _signal_ids(core, names):
    for name in names:
        signal_getter(name)                 # the numpy engine's check and message
    return np.array([core.SIGNALS.index(n) for n in names], dtype=np.int64)


def _run_chunk(core, spec, ppc, plant, reference, x0, noise, runs, rec, shard_pos):
    """Run the runs `runs` (batch indices; ppc, plant, reference, x0, noise of these runs)
    into a kernel output matrix; `rec`: envelope/trace buffers of the shard (or {})."""
    t_prep = time.perf_counter()
    m = len(runs)
    steps = spec.steps
    stamps = _stamps(steps, spec.rate_hz)
    opt, fopt, quantized = _options(core, spec, ppc, noise, m)
    lps, mvs, lims, kis, ilims = _law_inputs(ppc, m)
    plants = _plant_inputs(core, plant, m)
    kind, refs, tables = _reference_inputs(core, reference, m, stamps)
    opt[core.OPT['reference']] = kind
    z3 = np.zeros((1, 1, 1))
    if noise is not None:
        noise_std = _rows(noise, m, 6)
        normals = np.empty((m, steps, 6))
        for j, i in enumerate(runs.tolist()):
            streams.run_generator(spec.noise_seed, i, streams.NOISE).standard_normal(
                out=normals[j])
    else:
        noise_std, normals = np.zeros((1, 6)), z3
    res = _rows(spec.encoder_resolution if quantized else 0.0, m, 3)
    if spec.late_commands is not None:
        late = np.empty((m, steps, 2))
        for j, i in enumerate(runs.tolist()):
            streams.run_generator(spec.late_seed, i, streams.LATE).random(out=late[j])
    else:
        late = z3
    line = delay_line(spec, runs)
    if line is not None:
        arrivals = np.ascontiguousarray(line.arrival)
        opt[core.OPT['delay']] = 1
        opt[core.OPT['window']] = line.window
    else:
        arrivals = np.zeros((1, 1))
    stop_mask = np.array([k in spec.stop_loops for k in PPC_LOOPS])
    env_ids = rec.get('env_ids', np.zeros(0, dtype=np.int64))
    env = rec.get('env', np.zeros((0, 2, 1)))
    tr_ids = rec.get('tr_ids', np.zeros(0, dtype=np.int64))
    tr = rec.get('tr', np.zeros((0, 1, 1)))
    tr_cols = (rec['tr_col'][shard_pos] if 'tr_col' in rec
               else np.full(m, -1, dtype=np.int64))
    out = np.zeros((m, core.N_OUT))
    for col in (core.OUT_EA, core.OUT_UA):          # nan: the run stopped before the window
        out[:, col:col + 2] = np.nan
    plain = not any(opt[core.OPT[f]] for f in ('sensor', 'filter', 'late', 'delay'))
    x0 = np.ascontiguousarray(x0, dtype=float)
    t_run = time.perf_counter()
    _account('prepare_s', t_run - t_prep)
    if plain and not rec and LANES_ENABLED[0]:
        from vsj_studies import kernel_lanes
        kernel_lanes.run_lanes(opt, fopt, stamps, x0, lps, mvs, lims, kis, ilims, plants, refs,
                               tables, stop_mask, out)
    else:
        core.run_runs(opt, fopt, stamps, x0, lps, mvs, lims, kis, ilims, plants, refs, tables,
                      noise_std, normals, res, late, arrivals, stop_mask, env_ids, env, tr_ids,
                      np.ascontiguousarray(tr_cols), tr, out)
    _account('compiled_s', time.perf_counter() - t_run)
    return out


def run_shard(spec, ppc, plant, reference, x0, noise, ids, progress=False, desc=None):
    """The BatchResult of the runs `ids` of a batch (the arguments of loop.BatchLoop)."""
    from vsj_studies.controllers import subset_ppc
    from vsj_studies.plants import subset_plant
    from vsj_studies.scenarios import subset_reference
    core = _core()
    compile_seconds()
    ids = np.asarray(ids, dtype=int)
    m = len(ids)
    steps = spec.steps
    x0 = np.broadcast_to(np.asarray(x0, dtype=float), (m, 6))
    rec = {}
    if spec.envelope:
        rec['env_ids'] = _signal_ids(core, spec.envelope)
        rec['env'] = np.full((len(spec.envelope), 2, steps), np.nan)
    tr_pos = None
    if spec.trace:
        tr_pos = trace_positions(spec, ids)
        rec['tr_ids'] = _signal_ids(core, spec.trace)
        n_tr = (steps + spec.trace_every - 1) // spec.trace_every
        rec['tr'] = np.full((len(spec.trace), n_tr, len(tr_pos)), np.nan)
        col = np.full(m, -1, dtype=np.int64)
        col[tr_pos] = np.arange(len(tr_pos))
        rec['tr_col'] = col
    # Values per run and step held for a chunk: noise, late-command draws, arrival times, a
    # sampled reference (none: the whole shard is one chunk).
    width = (6 * (noise is not None) + 2 * (spec.late_commands is not None)
             + (spec.command_delay is not None)
             + 2 * (reference is not paper_reference and not isinstance(reference, References)))
    chunk = m if width == 0 else max(1, min(m, CHUNK_VALUES // max(1, steps * width)))
    splittable = subset_reference(reference, [0]) is not None
    if not splittable:
        chunk = m
    outs = []
    bar = progress_bar(m, desc or f'{m} loops @ {spec.rate_hz:g} Hz (kernel)', 'run',
                       enabled=bool(progress))
    for lo in range(0, m, chunk):
        pos = np.arange(lo, min(m, lo + chunk))
        whole = len(pos) == m
        outs.append(_run_chunk(
            core, spec, ppc if whole else subset_ppc(ppc, pos),
            plant if whole else subset_plant(plant, pos),
            reference if whole else subset_reference(reference, pos), x0[pos],
            None if noise is None else np.asarray(noise)[pos], ids[pos], rec, pos))
        bar.update(len(pos))
    bar.close()
    k = np.concatenate(outs) if len(outs) > 1 else outs[0]
    if np.any(k[:, core.OUT_STATUS] != 0.0):
        # An activation was refused: the law raises the same error the numpy engine gives.
        from vsj_studies.loop import BatchLoop
        bad = np.flatnonzero(k[:, core.OUT_STATUS] != 0.0)
        BatchLoop(spec, subset_ppc(ppc, bad), subset_plant(plant, bad),
                  subset_reference(reference, bad) if splittable else reference, x0[bad],
                  None if noise is None else np.asarray(noise)[bad], ids[bad]).run()
        raise RuntimeError('kernel: an activation was refused that the law accepts')
    out = empty_results(m)
    out['viol'][:] = k[:, 0:6].T.astype(np.int64)
    out['first'][:] = k[:, 6:12].T
    out['ratio'][:] = k[:, 12:18].T
    out['e_after'][:] = k[:, core.OUT_EA:core.OUT_EA + 2]
    out['u'][:] = k[:, core.OUT_U:core.OUT_U + 2]
    out['u_after'][:] = k[:, core.OUT_UA:core.OUT_UA + 2]
    out['stop'][:] = k[:, core.OUT_STOP]
    out['div'][:] = k[:, core.OUT_DIV] != 0.0
    out['x'][:] = k[:, core.OUT_X:core.OUT_X + 6]
    out['true'][:] = k[:, core.OUT_TRUE:core.OUT_TRUE + 2]
    env = {}
    for j, name in enumerate(spec.envelope):
        env[name] = (rec['env'][j, 0], rec['env'][j, 1])
    trace = {name: rec['tr'][j] for j, name in enumerate(spec.trace)}
    return batch_result(spec, ppc, plant, ids, out, noise is not None, env, trace, tr_pos)


"""N closed loops at once: the PPC law and the CompAct-VSA model, vectorized, no ROS.

    from vsj_studies import batch
    spec = batch.BatchSpec(rate_hz=1000.0, duration=10.0, voltage_limit=24.0)
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', spec, workers=2)
    res = batch.simulate(PPCParams.paper(), rate_hz=1000.0, duration=10.0)   # keyword form
    res.ok, res.first_violation['v_theta'], res.max_ratio['q'], res.max_abs_e_after

This is the same code as the nodes: `vsj_ppc_ros.law.PPC(params, n=N)` (the vectorized path
of the law) and `vsj_sim_ros.model.rk4_step` (the vectorized path of the model), stepped by
`closed_loop.ClosedLoop` in the lockstep protocol of docs/contract.md (`loop.BatchLoop`). Nothing
here restates an equation.

Each of the N runs may have its own controller (LoopParams fields and voltage_limit as (N,)
arrays), its own plant (VSAParams fields as (N,) arrays), its own reference (a
`scenarios.References` family, or any callable t -> (q_d, theta_k_d) returning floats or
(N,) arrays) and its own x(0) (`BatchSpec.x0`). What is simulated is a `spec.BatchSpec`;
per run the result (`results.BatchResult`) holds violations per loop and the time of the
first, max |e_i|/rho_i per loop, max |e| of both outputs after `t_converged`, the voltages
(demand and applied) over the run and after `t_voltage`, and optionally envelopes (min/max
over runs at every step) and decimated traces.

The runs are split into `shards` (default: `workers`) contiguous parts, run by `workers`
processes (joblib, loky backend). Every run draws its sensor noise and late commands from
its own random streams (`streams`), so the results of a run are the same bits for any
number of workers and any split, and a shard's draws cost what its own runs need.

A batch of B two-joint arms: plant an arm.ArmParams (per-arm values, links' and motors',
floats or (B,)); the law and the per-run records work on its 2 B joint rows, row 2 b + j
joint j + 1 of arm b
(docs/studies.md "The arm in the batch"; `_arm_inputs`).

This module is also the batch API in one namespace: besides `simulate`, the names the
studies use are imported here from the modules that own them.
"""
import contextlib
import contextvars
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
from joblib import Parallel, delayed

from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import model
from vsj_sim_ros.arm import ARM_INITIAL_STATE, ArmParams
from vsj_sim_ros.model import PAPER_INITIAL_STATE
from vsj_studies import controllers
from vsj_studies.controllers import (arm_ppc, stack_ppc, subset_ppc, tile_ppc,
                                     with_voltage_limit)
from vsj_studies.loop import BatchLoop, signal_getter
from vsj_studies.plants import (broadcast_plant, feasible_theta_k_range, joints_of,
                                perturbed_plants, subset_plant)
from vsj_studies.report import json_safe, machine_info
from vsj_studies.results import BatchResult, merge
from vsj_studies.scenarios import (PAPER_ARM_REFERENCE, ArmReference, References,
                                   TrajectoryReference, as_callable_reference, cross,
                                   initial_states, is_paper_member, reference_family,
                                   scenario_states, subset_reference)
from vsj_studies.spec import BatchSpec, LateCommands

__all__ = ['simulate', 'using_engine', 'ENGINES', 'KernelFallbackWarning', 'BatchSpec', 'LateCommands', 'BatchResult', 'References',
           'TrajectoryReference', 'reference_family', 'scenario_states', 'initial_states',
           'is_paper_member', 'cross', 'perturbed_plants', 'subset_plant', 'broadcast_plant',
           'feasible_theta_k_range', 'subset_ppc', 'stack_ppc', 'tile_ppc',
           'with_voltage_limit', 'json_safe', 'machine_info', 'model',
           'PAPER_INITIAL_STATE', 'ArmParams', 'ArmReference', 'PAPER_ARM_REFERENCE',
           'ARM_INITIAL_STATE', 'arm_ppc']


def simulate(ppc=None, plant=model.TABLE_I, reference=None, spec=None, *, workers=1,
             shards=None, progress=False, desc=None, backend=None, scheduler=None,
             engine=None, **fields):
    """Run N closed loops (see the module docstring).

    Parameters
    ----------
    ppc : PPCParams, optional
        The law's parameters, fields float or (N,); default the paper's. For B arms: fields
        float or (2 B,) in joint-row order (`controllers.arm_ppc` builds them per joint).
    plant : VSAParams or ArmParams
        Plant parameters, fields float or (N,). An arm.ArmParams of two joints: N = B arms
        (per-arm values, links' and motors', float or (B,)), simulated as 2 B joint rows
        (row 2 b + j joint j + 1 of arm b; every array of the result, trace_runs and the
        envelopes are over these rows, `BatchResult.arm_summary` per arm); reference 'paper' / None is then
        `scenarios.PAPER_ARM_REFERENCE`, else an `ArmReference` or a callable of (2 B,)
        arrays in row order; x0 (12,) or (B, 12) (the spec's default:
        arm.ARM_INITIAL_STATE); noise_std (6,) or (2 B, 6); command_delay per arm; spec.n
        the number of arms. The numpy engine only (engine 'kernel' warns and runs it).
    reference : 'paper', None, References, Trajectory or callable
        'paper' / None: profiles.paper_reference; a References family; a
        vsj_ppc_ros.reference.Trajectory (every run follows it from its start at t = 0:
        `scenarios.TrajectoryReference`); or a callable t -> (q_d, theta_k_d) [rad] of
        floats or (N,) arrays (give it a `subset(idx)` method to allow early-stop
        compaction and shards).
    spec : BatchSpec, optional
        What is simulated (default BatchSpec()).
    workers : int
        Processes (joblib, loky backend) with backend 'local'.
    shards : int, optional
        Parts the runs are split into (default: workers; with 'dask' at least 2 per worker
        of the cluster).
    backend : 'local', 'dask' or None
        None: as the enclosing `running_on` says (default 'local'). 'dask': the shards run on a Dask distributed cluster (joblib's dask backend), the
        scheduler at `scheduler` (e.g. 'tcp://10.0.0.5:8786', or a LocalCluster's
        `scheduler_address`); None: the current dask Client. Results are the same bits as
        'local' (one random stream per run).
    progress : bool
        A progress bar (of the first shard), labelled `desc`.
    desc : str, optional
    engine : 'numpy', 'kernel' or None
        'numpy': `loop.BatchLoop`, the reference implementation; 'kernel': the compiled
        closed loop (`kernel`), the same results to rounding, its local shards in threads of
        this process. None: as the enclosing `using_engine` says (default 'numpy'). Without
        numba, 'kernel' warns (KernelFallbackWarning) and runs the numpy engine.
    **fields
        BatchSpec fields replacing those of `spec` (the keyword form).

    Returns
    -------
    BatchResult
        Over the N runs, in run order.
    """
    spec = BatchSpec() if spec is None else spec
    if fields:
        spec = replace(spec, **fields)
    ppc = PPCParams.paper() if ppc is None else ppc
    ppc, plant = with_voltage_limit(ppc, plant, spec.voltage_limit)
    for name in spec.envelope + spec.trace:
        signal_getter(name)                     # unknown names fail here, not in a worker
    noisy = spec.noise_std is not None and np.any(spec.noise_std)
    joints = joints_of(plant)                   # rows per system: 1, or an arm's 2
    if isinstance(plant, ArmParams):
        n, x0, reference = _arm_inputs(ppc, plant, reference, spec, noisy)
    else:
        reference = as_callable_reference(reference)
        sizes = ([np.size(v) for v in controllers.values(ppc)]
                 + [np.size(getattr(plant, f)) for f in model.PARAM_SPECS]
                 + [np.shape(np.atleast_2d(spec.x0))[0], getattr(reference, 'n', 1)]
                 + ([np.atleast_2d(spec.noise_std).shape[0]] if noisy else []))
        n = max(sizes) if spec.n is None else int(spec.n)
        x0 = np.broadcast_to(np.asarray(spec.x0, dtype=float), (n, 6))
    noise = np.broadcast_to(np.asarray(spec.noise_std, dtype=float), (n, 6)) if noisy else None
    engine = _engine(engine, ppc, plant)
    t_wall = time.perf_counter()
    if backend is None:
        backend, scheduler = _WHERE.get()
    if backend not in ('local', 'dask'):
        raise ValueError(f'backend {backend!r}: local or dask')
    client, own = _dask_client(scheduler) if backend == 'dask' else (None, False)
    if client is not None and shards is None:
        shards = 2 * max(1, len(client.scheduler_info().get('workers', {})))
    # Shards of whole systems (an arm's rows stay together).
    count = max(1, min(int(shards or workers), n // joints))
    if count > 1 and subset_reference(reference, list(range(joints))) is None:
        count = 1                               # a callable of (N,) arrays cannot be split
    rows = np.arange(n).reshape(-1, joints)
    parts = [rows[ids].reshape(-1) for ids in np.array_split(np.arange(n // joints), count)]
    jobs = [delayed(_run_shard)(spec, *_inputs(ids, n, ppc, plant, reference, x0, noise),
                                ids, progress and i == 0, desc, engine)
            for i, ids in enumerate(parts)]
    if client is not None:
        from joblib import parallel_config
        try:
            with parallel_config(backend='dask'):
                results = Parallel(n_jobs=-1)(jobs)
        finally:
            if own:
                client.close()
    elif workers > 1 and count > 1 and engine == 'kernel':
        # The kernel releases the GIL: the shards run in threads of this process.
        with ThreadPoolExecutor(min(int(workers), count)) as pool:
            results = list(pool.map(lambda job: job[0](*job[1], **job[2]), jobs))
    elif workers > 1 and count > 1:
        results = Parallel(n_jobs=min(int(workers), count), backend='loky')(jobs)
    else:
        results = [fn(*args, **kw) for fn, args, kw in jobs]
    result = results[0] if count == 1 else merge(results, np.concatenate(parts))
    result.wall_time_s = time.perf_counter() - t_wall
    return result


_WHERE = contextvars.ContextVar('vsj_studies_backend', default=('local', None))
_ENGINE = contextvars.ContextVar('vsj_studies_engine', default='numpy')
ENGINES = ('numpy', 'kernel')


class KernelFallbackWarning(RuntimeWarning):
    """engine='kernel' was asked for and the numpy engine ran instead (the reason says why)."""


@contextlib.contextmanager
def using_engine(engine):
    """Every `simulate` inside (with engine=None) runs on `engine` ('numpy' or 'kernel')."""
    if engine not in ENGINES:
        raise ValueError(f'engine {engine!r}: one of {", ".join(ENGINES)}')
    token = _ENGINE.set(engine)
    try:
        yield
    finally:
        _ENGINE.reset(token)


def _engine(engine, ppc=None, plant=None):
    """The engine a simulate runs on: as asked, the enclosing `using_engine`, or numpy
    (loudly) when the kernel cannot run here, these parameters or this plant (an arm)."""
    engine = _ENGINE.get() if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f'engine {engine!r}: one of {", ".join(ENGINES)}')
    if engine == 'kernel' and plant is not None and joints_of(plant) > 1:
        warnings.warn('engine kernel: the compiled engine has no arm (ArmParams); running the '
                      'numpy engine instead', KernelFallbackWarning, stacklevel=3)
        return 'numpy'
    if engine == 'kernel':
        from vsj_studies import kernel
        reason = kernel.available() or (kernel.unsupported(ppc) if ppc is not None else '')
        if reason:
            warnings.warn(f'engine kernel: {reason}; running the numpy engine instead',
                          KernelFallbackWarning, stacklevel=3)
            return 'numpy'
    return engine


@contextlib.contextmanager
def running_on(backend='local', scheduler=None, engine=None):
    """Every `simulate` inside runs its shards on `backend` ('local' processes, or 'dask' at
    the scheduler address `scheduler`), as joblib's parallel_config does for Parallel, and
    on `engine` (None: as enclosing, see `using_engine`)."""
    if backend not in ('local', 'dask'):
        raise ValueError(f'backend {backend!r}: local or dask')
    token = _WHERE.set((backend, scheduler))
    try:
        with (using_engine(engine) if engine is not None else contextlib.nullcontext()):
            yield
    finally:
        _WHERE.reset(token)


def _dask_client(scheduler):
    """(Client, created here) of the scheduler at `scheduler`; None: the current Client."""
    try:
        from dask.distributed import Client, default_client
    except ImportError as exc:                      # an optional dependency
        raise RuntimeError(f'backend dask needs dask[distributed] ({exc})') from None
    if scheduler:
        return Client(scheduler), True
    return default_client(), False


def _arm_inputs(ppc, plant, reference, spec, noisy):
    """(joint rows 2 B, x0 (2 B, 6), reference) of a batch of B arms (ArmParams plant).

    B: the largest among the ppc fields (float or (2 B,)), the plant's per-arm values, x0
    ((12,) or (B, 12)), an ArmReference's arms, a callable's (2 B,) values, noise_std rows
    ((6,) or (2 B, 6)); spec.n if given.
    """
    k = plant.n_joints
    if k != 2:
        raise ValueError(f'a batch of arms needs an ArmParams of 2 joints, not {k} (for one '
                         'joint simulate its model.VSAParams, ArmParams.single)')
    if isinstance(reference, References) or not (reference is None or callable(reference)
                                                 or reference == 'paper'):
        raise ValueError(f'reference {reference!r} for the arm: None / paper (the default '
                         'arm reference), an ArmReference, or a callable of (2 B,) arrays')
    reference = PAPER_ARM_REFERENCE if reference in (None, 'paper') else reference
    x0 = np.asarray(ARM_INITIAL_STATE if spec.x0 is PAPER_INITIAL_STATE else spec.x0,
                    dtype=float)
    if x0.shape[-1:] != (6 * k,) or x0.ndim > 2:
        raise ValueError(f'x0 of shape {x0.shape} for the arm: ({6 * k},) or (B, {6 * k})')
    noise_rows = np.atleast_2d(spec.noise_std).shape if noisy else (k, 6)
    if noise_rows[1] != 6:
        raise ValueError(f'noise_std of shape {np.shape(spec.noise_std)} for the arm: 6 stds '
                         'per joint row, (6,) or (2 B, 6)')
    if isinstance(reference, ArmReference):
        ref_arms = 1 if reference.common else reference.arms
    else:
        ref_arms = max(1, np.size(reference(0.0)[0]) // k)
    per_link = [v for f in ('m', 'l', 'lc', 'I', 'C') for v in getattr(plant, f)]
    sizes = ([max(1, np.size(v) // k) for v in controllers.values(ppc)]
             + [np.size(v) for v in per_link + [plant.gravity, plant.payload_mass]]
             + [np.size(getattr(m, f)) for m in plant.motors for f in model.PARAM_SPECS]
             + [np.atleast_2d(x0).shape[0], ref_arms, max(1, noise_rows[0] // k)])
    arms = max(sizes) if spec.n is None else int(spec.n)
    if isinstance(reference, ArmReference):
        reference = reference.for_arms(arms)
    return k * arms, np.broadcast_to(x0, (arms, 6 * k)).reshape(k * arms, 6), reference


def _inputs(ids, n, ppc, plant, reference, x0, noise):
    """(ppc, plant, reference, x0, noise) of the runs ids (all of them: as given)."""
    if len(ids) == n:
        return ppc, plant, reference, x0, noise
    return (subset_ppc(ppc, ids), subset_plant(plant, ids), subset_reference(reference, ids),
            x0[ids], None if noise is None else noise[ids])


def _run_shard(spec, ppc, plant, reference, x0, noise, ids, progress, desc, engine='numpy'):
    if engine == 'kernel':
        from vsj_studies import kernel
        return kernel.run_shard(spec, ppc, plant, reference, x0, noise, ids, progress, desc)
    return BatchLoop(spec, ppc, plant, reference, x0, noise, ids, desc).run(progress)

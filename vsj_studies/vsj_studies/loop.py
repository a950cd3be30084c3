"""The closed loops of a set of runs, stepped together: `BatchLoop` (one shard of a batch).

Every step is `closed_loop.ClosedLoop.command` (the vectorized law on the measured state)
and `ClosedLoop.advance` (the vectorized model), so these are the equations and the
lockstep protocol of the nodes. Around them: the law's view of the state with sensor noise,
late commands, the per-run maxima and first violations read from the law's `snapshot`,
early stops, and compaction: when enough runs have stopped, the law is rebuilt for the
survivors, `PPC(params[alive], n).activate(x(0)[alive], r(0)[alive], 0)`, which reproduces
them exactly (they never violated, so they were never latched or re-armed) when the law has
no state beyond its activation (no velocity filter, no integral extension; otherwise the
batch does not compact).

A batch of arms (plant an arm.ArmParams) is a batch of joint rows (row N b + j is joint
j + 1 of arm b), each a row of the law and of every per-run record, the rows of an arm
stepped together by the plant (`plants.plant_step`). An arm stops as a whole: when one of
its rows stops (a violation, the output bound, divergence), all its rows stop at that step,
so compaction keeps whole arms (it stays on). Its command delays are per arm (`delay_line`).

A stopped run counts nothing after its stop (no maxima, first violations, envelope or trace
values), so the results do not depend on when compaction happens, nor on which other runs
share the shard.
"""
import math
import operator

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX, STATE_LABELS
from vsj_ppc_ros.law import PPC
from vsj_sim_ros import model
from vsj_sim_ros.sensors import SensorModel
from vsj_studies import streams
from vsj_studies.closed_loop import ClosedLoop
from vsj_studies.controllers import applied_limit, subset_ppc
from vsj_studies.delays import DelayLine, DelayModel, constant_delays
from vsj_studies.plants import arms_of_rows, joints_of, plant_step, subset_plant
from vsj_studies.report import progress_bar
from vsj_studies.results import BatchResult
from vsj_studies.scenarios import subset_reference

RATIO_LABELS = tuple(f'ratio_{k}' for k in PPC_LOOPS)
VIOLATED_LABELS = tuple(f'violated_{k}' for k in PPC_LOOPS)
_Q, _THK = PPC_LOOPS.index('q'), PPC_LOOPS.index('theta_k')
COMPACT_FRACTION = 10      # compact when 1/COMPACT_FRACTION of the running runs stopped ...
COMPACT_RUNS = 64          # ... or this many


def signal_getter(name):
    """A function (snapshot, X, R) -> (m,) values of the signal `name` at a step.

    name: a contract signal label (read from the law's `snapshot` of the step), a state label
    (the true state X), or e_q_true / e_theta_k_true (true state minus reference R [rad]).
    The law's e_* see the measured state.
    """
    if name in STATE_LABELS:
        j = STATE_LABELS.index(name)
        return lambda snap, X, R: X[:, j]
    if name == 'e_q_true':
        return lambda snap, X, R: X[:, 0] - R[:, 0]
    if name == 'e_theta_k_true':
        return lambda snap, X, R: X[:, 4] - R[:, 1]
    if name in PPC_SIGNAL_INDEX:
        get = operator.attrgetter(name)
        return lambda snap, X, R: get(snap)
    raise ValueError(f'unknown signal {name!r}: a PPC signal label, a state label, '
                     f'e_q_true or e_theta_k_true')


def _step_isolating(X, U, dt, plant, substeps):
    """The plant step system by system (row by row; an arm's rows together) after a
    non-finite result: (new X with bad rows frozen, bad)."""
    out = X.copy()
    bad = np.zeros(len(X), dtype=bool)
    k = joints_of(plant)
    for i in range(0, len(X), k):
        rows = slice(i, i + k)
        try:
            out[rows] = plant_step(X[rows], U[rows], dt, subset_plant(plant, range(i, i + k)),
                                   substeps)
        except model.NonFiniteStateError:
            bad[rows] = True
    return out, bad


def whole_systems(mask, joints):
    """mask (rows) widened to every row of each arm with a row set (joints > 1; as is for 1)."""
    if joints == 1:
        return mask
    return np.repeat(mask.reshape(-1, joints).any(axis=1), joints)


def delay_line(spec, runs, joints=1):
    """The DelayLine of the runs `runs` (indices in the batch) of a batch with spec's
    command_delay (None: every command acts from its sample).

    joints > 1 (the rows of arms, `runs` whole arms): the delays are per arm, both joints'
    commands arrive together (an arm's step integrates its joints over the same pieces of
    the period): command_delay a float, (B,), (B, steps) or a DelayModel drawn on arm b's
    stream, each arm's sequence on all its rows."""
    delay = spec.command_delay
    if delay is None:
        return None
    steps = spec.steps
    rows = len(runs)
    runs = arms_of_rows(runs, joints)                # the systems (arms), as is for joints 1
    m = len(runs)
    if isinstance(delay, DelayModel):
        if abs(delay.rate_hz - spec.rate_hz) > 1e-9 * delay.rate_hz:
            raise ValueError(f'command_delay: a DelayModel of {delay.rate_hz:g} Hz for a '
                             f'batch at {spec.rate_hz:g} Hz')
        d = np.array([delay.draw(streams.run_generator(spec.late_seed, i, streams.DELAY),
                                 steps) for i in np.asarray(runs).tolist()]).reshape(m, steps)
    elif np.ndim(delay) == 2:
        d = np.asarray(delay, dtype=float)
        if d.shape[1] < steps:
            raise ValueError(f'command_delay: sequences of {d.shape[1]} periods for a '
                             f'batch of {steps}')
        d = d[runs, :steps]
    else:
        d = np.asarray(delay, dtype=float)
        d = constant_delays(np.full(m, float(d)) if d.ndim == 0 else d[runs], m, steps)
    if np.any(d < 0.0) or np.any(np.isnan(d)):
        raise ValueError('command_delay: delays must be >= 0 s (inf: lost)')
    if joints > 1:
        d = np.repeat(d, joints, axis=0)
    return DelayLine(d, 1.0 / spec.rate_hz, np.zeros((rows, 2)), spec.hold_until_command)


def empty_results(m):
    """The per-run result arrays of m runs before any is written (see `batch_result`)."""
    return dict(viol=np.zeros((6, m), dtype=np.int64), first=np.full((6, m), np.nan),
                ratio=np.zeros((6, m)), e_after=np.full((m, 2), np.nan),
                u=np.zeros((m, 2)), u_after=np.full((m, 2), np.nan),
                stop=np.full(m, np.nan), div=np.zeros(m, dtype=bool),
                x=np.full((m, 6), np.nan), true=np.zeros((m, 2)))


def batch_result(spec, ppc, plant, runs, out, noisy, env, trace, trace_pos):
    """The BatchResult of the runs `runs` from their result arrays `out` (`empty_results`
    layout), the envelope {name: (min, max)} and the trace {name: (S, len(trace_pos))}."""
    m = len(runs)
    lim = applied_limit(ppc, plant, m)
    steps = spec.steps
    stamps = np.array([model.step_stamp_s(i, spec.rate_hz) for i in range(steps)])
    return BatchResult(
        rate_hz=spec.rate_hz, duration=spec.duration, steps=steps, n=m,
        violations={name: out['viol'][j] for j, name in enumerate(PPC_LOOPS)},
        first_violation={name: out['first'][j] for j, name in enumerate(PPC_LOOPS)},
        max_ratio={name: out['ratio'][j] for j, name in enumerate(PPC_LOOPS)},
        max_abs_e_after=out['e_after'], max_abs_u_demand=out['u'],
        max_abs_u_demand_after=out['u_after'],
        max_abs_u=np.minimum(out['u'], lim), max_abs_u_after=np.minimum(out['u_after'], lim),
        stopped_at=out['stop'], diverged=out['div'], x_final=out['x'],
        max_true_ratio=(out['true'] if noisy
                        else np.column_stack((out['ratio'][_Q], out['ratio'][_THK]))),
        t_converged=spec.t_converged, t_voltage=spec.t_voltage,
        envelope_t=stamps if spec.envelope else None, envelope=env,
        trace_t=stamps[::spec.trace_every] if spec.trace else None,
        trace=trace if spec.trace else {},
        trace_runs=np.asarray(runs)[trace_pos] if spec.trace else None,
        joints=joints_of(plant))


def trace_positions(spec, runs):
    """Positions in `runs` of the traced runs (spec.trace_runs; default all)."""
    runs = np.asarray(runs)
    return (np.arange(len(runs)) if spec.trace_runs is None else
            np.flatnonzero(np.isin(runs, np.asarray(spec.trace_runs))))


class BatchLoop:
    """Some runs of a batch, stepped together; `run()` returns their BatchResult.

    Parameters
    ----------
    spec : BatchSpec
    ppc : PPCParams
        Of these runs, fields float or (m,).
    plant : VSAParams or ArmParams
        Of these runs, fields float or (m,); an ArmParams of m / N arms (the rows are its
        joints, `runs` whole arms).
    reference : callable
        t -> (q_d, theta_k_d) [rad] of these runs, floats or (m,) arrays.
    x0 : (m, 6) array
        Initial states [rad, rad/s].
    noise_std : (m, 6) array or None
        Sensor noise std [rad, rad/s].
    runs : (m,) array of int
        Indices of these runs in the batch (their random streams, `trace_runs`).
    desc : str, optional
        Label of the progress bar.
    """

    def __init__(self, spec, ppc, plant, reference, x0, noise_std, runs, desc=None):
        self.spec, self.ppc, self.plant, self.reference = spec, ppc, plant, reference
        self.runs = np.asarray(runs, dtype=int)
        self.joints = joints_of(plant)              # rows per system (N of an arm)
        self.desc = desc
        m = self.m = len(self.runs)
        self.steps = spec.steps
        self.x0 = x0
        self.noise = noise_std
        self.k_conv = math.ceil(spec.t_converged * spec.rate_hz - 1e-9)
        self.k_volt = math.ceil(spec.t_voltage * spec.rate_hz - 1e-9)
        # Results over these runs (index = position in `runs`), written when a run stops.
        self.out = empty_results(m)
        # Running values over the active rows (positions `act`).
        self.act = np.arange(m)
        self.run_max = dict(ratio=np.zeros((6, m)), e_after=np.zeros((m, 2)),
                            u=np.zeros((2, m)), u_after=np.zeros((2, m)),
                            true=np.zeros((m, 2)))
        self.dead = np.zeros(m, dtype=bool)          # stopped, awaiting compaction
        self._ratios = np.empty((6, m))              # per-step scratch
        self._dem = np.empty((2, m))
        self.env = {s: (np.full(self.steps, np.nan), np.full(self.steps, np.nan))
                    for s in spec.envelope}
        self.env_get = [signal_getter(s) for s in spec.envelope]
        self.tr_get = [signal_getter(s) for s in spec.trace]
        if spec.trace:
            self.tr_pos = trace_positions(spec, self.runs)
            n_tr = (self.steps + spec.trace_every - 1) // spec.trace_every
            self.tr = {s: np.full((n_tr, len(self.tr_pos)), np.nan) for s in spec.trace}
            self.tr_col = np.full(m, -1)
            self.tr_col[self.tr_pos] = np.arange(len(self.tr_pos))
        self.stop_loops = ([PPC_LOOPS.index(k) for k in spec.stop_loops] if spec.early_stop
                           else [])
        self.noise_draws = (None if noise_std is None else streams.RunDraws(
            spec.noise_seed, self.runs, streams.NOISE, 6, 'standard_normal', self.steps + 1))
        late = spec.late_commands
        self.late_draws = (None if late is None else streams.RunDraws(
            spec.late_seed, self.runs, streams.LATE, 2, 'random', self.steps))
        self.burst = np.zeros(m, dtype=bool)
        self.u_prev = None
        res = spec.encoder_resolution
        quantized = res is not None and np.any(res)
        self.sensor = (None if noise_std is None and not quantized
                       and spec.velocity_source == 'model' else SensorModel(
                           (0.0, 0.0, 0.0) if res is None else res,
                           (0.0,) * 6 if noise_std is None else np.max(noise_std, axis=0),
                           spec.velocity_source, 1.0 / spec.rate_hz))
        self.delay_line = delay_line(spec, self.runs, self.joints)
        # Compaction re-activates the survivors, which reproduces them only while the law has
        # no state beyond its activation (a velocity filter has, and so has the integral
        # extension: theta_i and the time of its last update).
        self.can_compact = (subset_reference(reference, np.arange(m)) is not None
                            and ppc.velocity_filter == 'none'
                            and not np.any(np.asarray(ppc.theta_r_integral) > 0.0))

    # -- the law for the active rows ---------------------------------------------------------
    def _loop(self, rows):
        """ClosedLoop of the rows `rows` (positions in `runs`): law, reference and plant."""
        if len(rows) == self.m:
            ppc, reference, plant = self.ppc, self.reference, self.plant
        else:
            ppc = subset_ppc(self.ppc, rows)
            reference = subset_reference(self.reference, rows)
            plant = subset_plant(self.plant, rows)
        return ClosedLoop(PPC(ppc, n=len(rows), vectorized=True), reference,
                          self.spec.rate_hz, plant, self.spec.substeps)

    def _measured(self, X):
        if self.sensor is None:
            return X
        if self.noise is not None:
            self.sensor.noise_std = self.noise[self.act]
        return self.sensor.measure(X, None if self.noise is None else self.noise_draws.next())

    # -- the run ---------------------------------------------------------------------------
    def run(self, progress=False):
        """Step every run to the end or its stop; returns the BatchResult over the runs."""
        spec = self.spec
        loop = self._loop(self.act)
        X = np.array(self.x0, dtype=float)
        X_meas = self._measured(X)                # the law sees this state at k = 0 too
        loop.activate(X_meas, loop.stamp(0))
        self.x_act, self.r_act = X_meas.copy(), loop.r.copy()   # for exact re-activation
        self.last_total = 0.0
        bar = None
        if progress:
            bar = progress_bar(self.steps, self.desc or f'{self.m} loops @ {spec.rate_hz:g} Hz',
                               'step')
        for k in range(self.steps):
            t = loop.stamp(k)
            if k:
                X_meas = self._measured(X)
            U = loop.command(X_meas, t)
            snap = loop.law.snapshot
            newly = self._observe(k, snap, X, loop.r)
            if newly is not None:
                newly = whole_systems(newly, self.joints) & ~self.dead
                if newly.any():
                    rows = np.flatnonzero(newly)
                    self._freeze(loop, rows, k, X)
                    self.out['stop'][self.act[rows]] = t
                    self.dead |= newly
            if spec.late_commands is not None:
                U = self._late(U)
            try:
                if self.delay_line is None:
                    X = loop.advance(X, U)
                else:
                    X = self.delay_line.period(
                        k, X, np.array(U, dtype=float),
                        lambda x, u, h: plant_step(x, u, h, loop.plant, spec.substeps))
            except model.NonFiniteStateError:
                X, bad = _step_isolating(X, U, loop.dt, loop.plant, spec.substeps)
                rows = np.flatnonzero(bad & ~self.dead)
                if len(rows):
                    self._freeze(loop, rows, k, X)
                    self.out['stop'][self.act[rows]] = t
                    self.out['div'][self.act[rows]] = True
                    self.dead |= bad
            if self.dead.all():
                break
            n_dead = int(self.dead.sum())
            if self.can_compact and n_dead and (n_dead >= COMPACT_RUNS or n_dead >= max(
                    1, len(self.act) // COMPACT_FRACTION)):
                loop, X = self._compact(loop, X)
            if bar is not None and k % 200 == 199:
                bar.update(200)
        if bar is not None:
            bar.close()
        alive = np.flatnonzero(~self.dead)
        if len(alive):
            self._freeze(loop, alive, self.steps - 1, X)
        return self._result()

    def _observe(self, k, snap, X, R):
        """Maxima, envelope, trace and first violations of step k; returns the rows to stop
        (bool over the active rows) or None."""
        spec, rm = self.spec, self.run_max
        a = len(self.act)
        if self._ratios.shape[1] != a:
            self._ratios = np.empty((6, a))
            self._dem = np.empty((2, a))
        ratios, dem = self._ratios, self._dem
        np.stack([getattr(snap, label) for label in RATIO_LABELS], out=ratios)
        np.abs(ratios, out=ratios)
        np.maximum(rm['ratio'], ratios, out=rm['ratio'])
        np.abs(snap.u_m_demand, out=dem[0])
        np.abs(snap.u_k_demand, out=dem[1])
        np.maximum(rm['u'], dem, out=rm['u'])
        if k >= self.k_volt:
            np.maximum(rm['u_after'], dem, out=rm['u_after'])
        true = rm['true']
        if self.noise is not None:
            np.maximum(true[:, 0], np.abs(X[:, 0] - R[:, 0]) / snap.rho_q, out=true[:, 0])
            np.maximum(true[:, 1], np.abs(X[:, 4] - R[:, 1]) / snap.rho_theta_k,
                       out=true[:, 1])
        if k >= self.k_conv:
            e = rm['e_after']
            np.maximum(e[:, 0], np.abs(snap.e_q), out=e[:, 0])
            np.maximum(e[:, 1], np.abs(snap.e_theta_k), out=e[:, 1])
        # A stopped row awaiting compaction keeps running; its maxima were written when it
        # stopped, and from here on it counts in nothing.
        live = ~self.dead if self.dead.any() else None
        for s, get in zip(spec.envelope, self.env_get):
            v = np.broadcast_to(get(snap, X, R), (a,))
            if live is not None:
                v = v[live]
            self.env[s][0][k] = v.min()
            self.env[s][1][k] = v.max()
        if spec.trace and k % spec.trace_every == 0:
            cols = self.tr_col[self.act]
            sel = cols >= 0 if live is None else (cols >= 0) & live
            for s, get in zip(spec.trace, self.tr_get):
                v = np.broadcast_to(get(snap, X, R), (a,))
                self.tr[s][k // spec.trace_every, cols[sel]] = v[sel]
        newly = None
        total = float(snap.violations_total.sum())
        if total != self.last_total:
            self.last_total = total
            for j, label in enumerate(VIOLATED_LABELS):
                hit = getattr(snap, label) > 0.0
                if live is not None:
                    hit &= live
                if hit.any():
                    pos = self.act[hit]
                    fresh = np.isnan(self.out['first'][j, pos])
                    # The run's time of the step (not tau: a re-arm restarts tau).
                    self.out['first'][j, pos[fresh]] = model.step_stamp_s(k, spec.rate_hz)
                    if j in self.stop_loops:
                        newly = hit if newly is None else (newly | hit)
        bound = spec.stop_output_ratio
        if bound is not None:
            over = (ratios[_Q] > bound) | (ratios[_THK] > bound)
            if over.any():
                newly = over if newly is None else (newly | over)
        return newly

    def _late(self, U):
        """U with the late rows' commands replaced by the previous step's (LateCommands)."""
        late = self.spec.late_commands
        draw = self.late_draws.next()
        self.burst = np.where(self.burst, draw[:, 0] >= 1.0 / late.burst_steps,
                              draw[:, 0] < late.p_burst)
        if self.u_prev is not None:
            is_late = draw[:, 1] < np.where(self.burst, late.p_in_burst, late.p)
            U = np.where(is_late[:, None], self.u_prev, U)
        self.u_prev = np.array(U, dtype=float)
        return U

    def _freeze(self, loop, rows, k, X):
        """Write the results of the active rows `rows` as of step k."""
        out, rm = self.out, self.run_max
        pos = self.act[rows]
        out['ratio'][:, pos] = rm['ratio'][:, rows]
        out['u'][pos] = rm['u'][:, rows].T
        out['true'][pos] = rm['true'][rows]
        if k >= self.k_volt:
            out['u_after'][pos] = rm['u_after'][:, rows].T
        if k >= self.k_conv:
            out['e_after'][pos] = rm['e_after'][rows]
        for j, name in enumerate(PPC_LOOPS):
            out['viol'][j, pos] = loop.law.violations[name][rows]
        out['x'][pos] = X[rows]

    def _compact(self, loop, X):
        """Drop the stopped rows: a new law for the survivors, activated as the first was."""
        keep = np.flatnonzero(~self.dead)
        old_viol = {name: loop.law.violations[name][keep] for name in PPC_LOOPS}
        self.act = self.act[keep]
        for name, v in self.run_max.items():
            self.run_max[name] = v[:, keep] if name in ('ratio', 'u', 'u_after') else v[keep]
        for draws in (self.noise_draws, self.late_draws):
            if draws is not None:
                draws.keep(keep)
        self.burst = self.burst[keep]
        self.u_prev = None if self.u_prev is None else self.u_prev[keep]
        if self.delay_line is not None:
            self.delay_line.keep(keep)
        if self.sensor is not None:
            self.sensor.keep(keep)
        self.x_act, self.r_act = self.x_act[keep], self.r_act[keep]
        loop = self._loop(self.act)
        loop.activate(self.x_act, loop.stamp(0), r=self.r_act)
        for name in PPC_LOOPS:
            loop.law.violations[name][:] = old_viol[name]
        self.last_total = float(sum(v.sum() for v in loop.law.violations.values()))
        self.dead = np.zeros(len(self.act), dtype=bool)
        return loop, X[keep]

    def _result(self):
        return batch_result(self.spec, self.ppc, self.plant, self.runs, self.out,
                            self.noise is not None, self.env, self.tr if self.spec.trace else {},
                            self.tr_pos if self.spec.trace else None)

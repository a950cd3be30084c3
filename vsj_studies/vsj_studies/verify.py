"""`vsj-verify`: a preflight check of a reference against a configuration, before the joint
gets it.

    vsj-verify --config config/ppc_1khz_robust.yaml --reference REF.csv [--rate 1000] \
        [--delay-ms D] [--sensor exact|enc14] [--noise RAD] [--plants 200 --spread 0.2] \
        [--seed 0] [--threshold 0.95] [--duration S] [--margin] [--figure PNG] [--json OUT]

REF is a CSV file (`vsj_ppc_ros.reference.load_csv`: header t,q_d,theta_kd[,dq_d,dtheta_kd]
in s, rad, rad/s) or a bag that recorded /vsj/reference (its directory or its .mcap / .db3
file; `vsj_msgs_py.bag.read_reference`: the last message, `--bag-message first` for the
first; read by the controller's own reader, a stiffness joint converted with the config's
`stiffness_map.*`). What it reports (`VerifyReport.text()`):

* envelope: whether the reference -- the C1 Hermite interpolant the controller follows --
  is inside the config's envelope (`vsj_ppc_ros.envelope.Envelope.from_params` of its
  `reference_envelope.*`, defaults where absent), and each violated bound with its value
  and time;
* hold probability: the share of `--plants` Monte Carlo plants (every Table I parameter
  but Delta and n scaled by U(1 - spread, 1 + spread), `plants.perturbed_plants(seed)`, as
  vsj-montecarlo) that hold every funnel for `--duration` (default: to the reference's last
  point; 10 s for a single point) at `--rate` with the +-24 V supply, from x(0) at the
  reference's start (at rest at the gravity equilibrium of each run's own plant at the
  first point, `TrajectoryReference.initial_states`, as vsj-envelope-mc), on the compiled
  batch engine. Sensors: 'exact' = the
  state with Gaussian noise `--noise` (default 1e-6 rad on q, theta, theta_k and 10 times
  that in rad/s on the velocities, `montecarlo.noise_vector`); 'enc14' = 14-bit encoders
  on q, theta, theta_k (2 pi / 2^14 rad) with velocities by backward difference
  (`noise_study.SENSORS['enc14 diff']`), plus `--noise` if given. `--delay-ms`: a
  constant command delay (hardware timing, `BatchSpec.command_delay`). Also the worst
  |e|/rho of both outputs (all runs, and the runs that held), the largest |u| of both
  motors, and the first violation (loop, time) of each run that broke;
* margins (`--margin`, it costs 20-30 more Monte Carlos): the largest constant command
  delay, noise std and plant spread at which the hold probability stays >= `--threshold`,
  each varied alone from the other conditions as given (`MARGINS`: a bracket by doubling,
  or by tens for the noise, then `MARGIN_STEPS` bisections; resolution: the width of the
  final bracket, printed). This assumes the hold probability falls as each grows, which
  a chaotic edge need not do: the values tried are all reported.

Exit code 0 when the reference is inside the envelope and the hold probability is at least
`--threshold` (default 0.95), 1 otherwise, 2 for a usage or file error. `--figure PNG`:
the reference against its envelope, the worst output ratio per run and, with --margin, the
hold probability against each margin's quantity; `--json OUT`: every number (strict JSON,
with the machine). Reading a bag imports the ROS message packages (vsj_msgs_py's reader);
a CSV file does not.
"""
import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS, VOLTAGE_LIMIT
from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros import schema
from vsj_ppc_ros.envelope import BOUNDS, ENVELOPE_SPECS, PREFIX, Envelope
from vsj_ppc_ros.law import PPCParams
from vsj_ppc_ros.reference import Trajectory, load_csv, outputs_from_joints
from vsj_studies import batch
from vsj_studies.scenarios import start_states
from vsj_studies.montecarlo import noise_vector, plot_worst_ratios, summarize
from vsj_studies.noise_study import sensor_fields
from vsj_studies.report import (add_backend_arguments, add_progress_argument, command_line,
                                json_safe, new_figure, print_written, save_figure, write_json)

SENSORS = {                     # --sensor -> (noise_study.SENSORS setting or None, noise [rad])
    'exact': (None, 1e-6),
    'enc14': ('enc14 diff', 0.0),
}
SETPOINT_DURATION_S = 10.0      # [s] simulated for a single-point reference
MARGIN_STEPS = 4                # bisections after the bracket
# quantity -> (Condition field, unit shown, first value tried above 0, growth factor while
# it holds, largest value tried, geometric bisection)
MARGINS = {
    'delay': ('delay_s', 'ms', None, 2.0, 16, False),     # None: one period; cap 16 periods
    'noise': ('noise_rad', 'rad', 1e-9, 10.0, 1e-2, True),
    'spread': ('spread', '', 0.05, 2.0, 0.8, False),
}
ENVELOPE_KEYS = tuple(spec.name for spec in ENVELOPE_SPECS)
STIFFNESS_MAP_KEYS = tuple(f'stiffness_map.{k}' for k in ('K_E', 'Delta', 'n'))


@dataclass(frozen=True)
class Condition:
    """What one Monte Carlo of `verify` simulates (module docstring)."""

    rate_hz: float = 1000.0
    delay_s: float = 0.0                    # [s] constant command delay
    sensor: str = 'exact'                   # 'exact' or 'enc14'
    noise_rad: float = None                 # [rad] std on the angles; None: the sensor's
    plants: int = 200
    spread: float = 0.2                     # [-] U(1 - spread, 1 + spread) per parameter
    seed: int = 0                           # plants and noise streams
    duration_s: float = None                # [s]; None: to the reference's last point
    voltage_limit: float = VOLTAGE_LIMIT    # [V]

    def __post_init__(self):
        if self.sensor not in SENSORS:
            raise ValueError(f'sensor {self.sensor!r}: one of {", ".join(SENSORS)}')
        if self.noise_rad is None:
            object.__setattr__(self, 'noise_rad', SENSORS[self.sensor][1])
        for name, ok, need in (('rate_hz', lambda v: 0.0 < v < math.inf, '> 0'),
                               ('delay_s', lambda v: 0.0 <= v < math.inf, '>= 0'),
                               ('noise_rad', lambda v: 0.0 <= v < math.inf, '>= 0'),
                               ('spread', lambda v: 0.0 <= v < 1.0, 'in [0, 1)')):
            v = float(getattr(self, name))
            if not ok(v):
                raise ValueError(f'{name} = {v!r} refused: need {need}')
            object.__setattr__(self, name, v)
        if self.duration_s is not None and not 0.0 < float(self.duration_s) < math.inf:
            raise ValueError(f'duration_s = {self.duration_s!r} refused: need > 0')
        if int(self.plants) < 1:
            raise ValueError(f'plants = {self.plants!r}: need >= 1')
        object.__setattr__(self, 'plants', int(self.plants))

    def sensing(self):
        """BatchSpec fields of the sensor setting and the noise."""
        setting = SENSORS[self.sensor][0]
        fields = sensor_fields(setting) if setting else {}
        if self.noise_rad > 0.0:
            fields['noise_std'] = noise_vector(repr(self.noise_rad))
        return fields

    def label(self):
        noise = f'noise {self.noise_rad:g} rad' if self.noise_rad else 'no noise'
        sensor = ('exact state' if self.sensor == 'exact'
                  else '14-bit encoders, differenced velocities')
        return (f'{self.plants} plants +-{self.spread * 100:g} % (seed {self.seed}), '
                f'{self.rate_hz:g} Hz, +-{self.voltage_limit:g} V, {self.duration_s:g} s, '
                f'{sensor}, {noise}, command delay {self.delay_s * 1e3:g} ms')


@dataclass
class VerifyReport:
    """What `verify` found (module docstring); `ok`, `exit_code`, `text()`, `as_dict()`."""

    config: str
    reference: dict                 # source, points, times, first point, stamp
    envelope: Envelope
    envelope_from_config: tuple     # bounds the config sets (the others: defaults)
    violations: list                # envelope.Violation, by time
    condition: Condition
    x0: tuple                       # [rad, rad/s]
    threshold: float
    held: int
    runs: int
    summary: dict                   # montecarlo.summarize of the Monte Carlo
    worst_held: dict                # worst output |e|/rho of the runs that held
    max_abs_u: dict                 # [V] applied, over the run and after `after_s` [s]
    first_violations: list          # [run, loop, t [s]] of every run that broke, by time
    engine: str = 'kernel'
    margins: dict = None
    figure: str = None
    result: object = field(default=None, repr=False, compare=False)   # the BatchResult

    @property
    def inside(self):
        return not self.violations

    @property
    def hold_probability(self):
        return self.held / self.runs

    @property
    def ok(self):
        """Inside the envelope and hold probability >= threshold."""
        return self.inside and self.hold_probability >= self.threshold

    @property
    def exit_code(self):
        return 0 if self.ok else 1

    def text(self):
        """The report as printed by vsj-verify."""
        ref = self.reference
        lines = [f'config: {self.config}',
                 f'reference: {ref["source"]}: {ref["points"]} points, t = '
                 f'{ref["t_first_s"]:g} .. {ref["t_last_s"]:g} s, first point q_d = '
                 f'{ref["first"][0]:.6g} rad, theta_kd = {ref["first"][1]:.6g} rad']
        given = ', '.join(self.envelope_from_config) or 'none'
        lines.append(f'envelope (reference_envelope.* of the config: {given}; the others '
                     'default): ' + ('inside' if self.inside else
                                     f'OUTSIDE, {len(self.violations)} bound(s) violated'))
        lines += [f'  {v.text()}' for v in self.violations]
        lines.append(f'Monte Carlo: {self.condition.label()}, {self.engine} engine, x(0) = '
                     f'({", ".join(f"{v:.6g}" for v in self.x0)})')
        verdict = 'holds' if self.hold_probability >= self.threshold else 'BELOW'
        lines.append(f'  every funnel held: {self.hold_probability * 100:.1f} % '
                     f'({self.held} of {self.runs}); threshold {self.threshold * 100:g} %: '
                     f'{verdict}')
        s = self.summary
        held = ('; runs that held: ' + ', '.join(
            f'{k} {v:.4g}' for k, v in self.worst_held.items()) if self.held else '')
        lines.append(f'  worst |e|/rho (controller\'s view): q {s["worst_ratio_e_q"]:.4g}, '
                     f'theta_k {s["worst_ratio_e_theta_k"]:.4g}{held}')
        u = self.max_abs_u
        lines.append(f'  largest |u| applied: u_m {u["u_m"]:.4g} V, u_k {u["u_k"]:.4g} V '
                     f'(after {u["after_s"]:g} s: u_m {_g(u["u_m_after"])} V, u_k '
                     f'{_g(u["u_k_after"])} V)')
        if self.first_violations:
            counts = ', '.join(f'{k} {v}' for k, v in
                               sorted(s['first_violated_loop_counts'].items()))
            first = ', '.join(f'run {i}: {loop} at {t:.3f} s'
                              for i, loop, t in self.first_violations[:5])
            more = (f' (+{len(self.first_violations) - 5} more)'
                    if len(self.first_violations) > 5 else '')
            lines.append(f'  first violations ({counts}): {first}{more}')
        if self.margins:
            lines.append(f'margins (each alone, the rest as above; hold >= '
                         f'{self.threshold * 100:g} %):')
            lines += [f'  {name}: {_margin_text(m)}' for name, m in self.margins.items()]
        lines.append(f'result: {"PASS" if self.ok else "FAIL"} (exit {self.exit_code})')
        return '\n'.join(lines)

    def as_dict(self):
        """Every number of the report as plain data (json_safe)."""
        return json_safe({
            'ok': self.ok, 'exit_code': self.exit_code, 'config': self.config,
            'reference': self.reference, 'inside_envelope': self.inside,
            'envelope': self.envelope.params(),
            'envelope_from_config': list(self.envelope_from_config),
            'violations': [dict(dataclasses.asdict(v), text=v.text()) for v in self.violations],
            'condition': dataclasses.asdict(self.condition), 'engine': self.engine,
            'x0': list(self.x0), 'threshold': self.threshold,
            'hold_probability': self.hold_probability, 'held': self.held, 'runs': self.runs,
            'summary': self.summary, 'worst_held_ratio': self.worst_held,
            'max_abs_u_V': self.max_abs_u,
            'first_violations': [{'run': i, 'loop': loop, 't_s': t}
                                 for i, loop, t in self.first_violations],
            'margins': self.margins, 'figure': self.figure})


def _g(v):
    return 'n/a' if v is None or (isinstance(v, float) and math.isnan(v)) else f'{v:.4g}'


def _margin_text(m, short=False):
    scale, unit = (1e3, 'ms') if m['unit'] == 'ms' else (1.0, m['unit'])
    unit = f' {unit}' if unit else ''
    up, down = m['holds_up_to'], m['breaks_at']
    if up is None:
        return f'breaks already at 0 (hold {m["tried"][0][1] * 100:.1f} %)'
    if down is None:
        return f'holds at every value tried, up to {up * scale:.4g}{unit}'
    res = (f'factor {m["resolution"]:.3g}' if m['geometric'] and up > 0
           else f'{m["resolution"] * scale:.3g}{unit}')
    if short:
        return f'holds to {up * scale:.4g}{unit}, breaks at {down * scale:.4g}{unit}'
    return (f'holds up to {up * scale:.4g}{unit}, breaks at {down * scale:.4g}{unit} '
            f'(resolution {res}; {len(m["tried"])} values tried)')


def load_config(config):
    """(PPCParams, Envelope, bounds the config sets, stiffness map (K_E, Delta, n), label).

    Parameters
    ----------
    config : str, os.PathLike, Mapping or PPCParams
        A `vsj_ppc` params file (read as ROS reads it, `load_params_file`); its values
        ({dotted name: value}, as `load_params_file` returns them); or PPCParams (the
        default envelope and stiffness map).

    Returns
    -------
    tuple
        PPCParams (the law's parameters; the node's and the envelope's keys are not the
        law's), Envelope, names of the bounds the config sets, (K_E, Delta, n) of
        `stiffness_map.*`, a label (the path).

    Raises
    ------
    ValueError
        An unknown key or a refused value, naming it.
    """
    if isinstance(config, PPCParams):
        values, ppc, label = {}, config, 'PPCParams'
    else:
        if isinstance(config, Mapping):
            values, label = dict(config), 'params'
        else:
            values, label = load_params_file(config, 'vsj_ppc'), os.fspath(config)
        ppc = PPCParams.from_mapping(values, ignore=schema.NODE_KEYS + ENVELOPE_KEYS)
    envelope = Envelope.from_params(values)
    given = tuple(n for n in BOUNDS if PREFIX + n in values)
    stiffness_map = tuple(float(values.get(k, schema.SPECS[k].default))
                          for k in STIFFNESS_MAP_KEYS)
    return ppc, envelope, given, stiffness_map, label


def load_reference(path, which='last', stiffness_map=None):
    """(Trajectory starting on receipt, source dict) of a CSV file or a bag.

    Parameters
    ----------
    path : str or os.PathLike
        Ends in .csv: `reference.load_csv`; otherwise a bag (`vsj_msgs_py.bag`).
    which : 'last' or 'first'
        The bag's message on /vsj/reference.
    stiffness_map : (K_E, Delta, n), optional
        For a bag's stiffness joint [Nm/rad] (`reference.outputs_from_joints`).

    Raises
    ------
    ValueError
        TrajectoryError (file, line, column) or vsj_msgs_py.bag.BagError.
    """
    path = os.fspath(path)
    if path.lower().endswith('.csv'):
        return load_csv(path), {'source': f'CSV {path}', 'kind': 'csv', 'path': path}
    from vsj_msgs_py import bag          # the message packages, only for a bag
    got = bag.read_reference(path, which)
    pos, vel = outputs_from_joints(got['joint_names'], got['positions'], got['velocities'],
                                   stiffness_map)
    source = (f'bag {got["path"]}, /vsj/reference message {got["index"] + 1} of '
              f'{got["messages"]} ({which}), joints {",".join(got["joint_names"])}')
    return (Trajectory(math.nan, got['times'], pos, vel),
            {'source': source, 'kind': 'bag', 'path': got['path'], 'which': which,
             'index': got['index'], 'messages': got['messages'],
             'stamp_ns': got['stamp_ns'], 'joint_names': got['joint_names']})


def monte_carlo(ppc, reference, x0, cond, *, early_stop=False, workers=1, engine='kernel',
                progress=False, desc=None):
    """(BatchResult, plant factors) of one condition (module docstring)."""
    plants, factors = batch.perturbed_plants(cond.plants, cond.spread, cond.seed)
    x0 = start_states(reference, plants) if x0 is None else x0
    res = batch.simulate(ppc, plants, reference, rate_hz=cond.rate_hz,
                         duration=cond.duration_s, x0=x0, voltage_limit=cond.voltage_limit,
                         noise_seed=cond.seed,
                         command_delay=cond.delay_s if cond.delay_s > 0.0 else None,
                         early_stop=early_stop, workers=workers, engine=engine,
                         progress=progress, desc=desc or 'verify', **cond.sensing())
    return res, factors


def margin(name, hold_probability, cond, threshold, steps=MARGIN_STEPS):
    """The largest value of MARGINS[name] at which hold_probability(condition) >= threshold.

    From 0: then the first value (delay: one period), multiplied by the growth factor while
    it holds up to the cap, then `steps` bisections (geometric for the noise) of the bracket.
    Returns {'holds_up_to', 'breaks_at' (None: held up to the cap), 'resolution' (bracket
    width, or its ratio when geometric), 'unit', 'geometric', 'tried': [[value, hold]]}, the
    values in SI units (delay in s).
    """
    fname, unit, first, grow, cap, geometric = MARGINS[name]
    if name == 'delay':
        first, cap = 1.0 / cond.rate_hz, cap / cond.rate_hz
    tried = []

    def holds(value):
        p = hold_probability(dataclasses.replace(cond, **{fname: float(value)}))
        tried.append([float(value), float(p)])
        return p >= threshold

    out = {'unit': unit, 'geometric': geometric, 'tried': tried, 'holds_up_to': None,
           'breaks_at': 0.0, 'resolution': None}
    if not holds(0.0):
        return out
    lo, hi = 0.0, first
    while holds(hi):
        lo = hi
        if hi >= cap:
            out.update(holds_up_to=lo, breaks_at=None)
            return out
        hi = min(hi * grow, cap)
    for _ in range(steps if lo > 0.0 or not geometric else 0):
        mid = math.sqrt(lo * hi) if geometric else 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    out.update(holds_up_to=lo, breaks_at=hi,
               resolution=(hi / lo if geometric and lo > 0.0 else hi - lo))
    return out


def verify(config, trajectory, *, rate_hz=1000.0, delay_s=0.0, sensor='exact',
           noise_rad=None, plants=200, spread=0.2, seed=0, threshold=0.95, duration_s=None,
           voltage_limit=VOLTAGE_LIMIT, margins=False, figure=None, workers=1,
           engine='kernel', progress=False, source=None):
    """The preflight check of `trajectory` against `config` (module docstring).

    Parameters
    ----------
    config : str, os.PathLike, Mapping or PPCParams
        As `load_config`.
    trajectory : vsj_ppc_ros.reference.Trajectory
        The reference (its start_s is not used: it starts at the controller's activation).
    rate_hz, delay_s, sensor, noise_rad, plants, spread, seed, duration_s, voltage_limit
        The Monte Carlo's `Condition` (noise_rad None: the sensor's default, 1e-6 rad for
        'exact', 0 for 'enc14'; duration_s None: to the last point).
    threshold : float
        Smallest hold probability that passes.
    margins : bool
        Also search the delay, noise and spread margins (`margin`).
    figure : str or os.PathLike, optional
        Write the figure there (PNG; `plot`).
    workers : int
        Threads of the kernel (processes of the numpy engine).
    engine : 'kernel' or 'numpy'
    progress : bool
        A progress line per Monte Carlo on stderr.
    source : dict, optional
        Where the reference came from (`load_reference`), for the report.

    Returns
    -------
    VerifyReport
    """
    ppc, envelope, given, _, label = load_config(config)
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f'threshold = {threshold!r}: need 0 < threshold <= 1')
    t = trajectory.times
    if duration_s is None:
        duration_s = float(t[-1]) if t[-1] > 0.0 else SETPOINT_DURATION_S
    cond = Condition(rate_hz=rate_hz, delay_s=delay_s, sensor=sensor, noise_rad=noise_rad,
                     plants=plants, spread=spread, seed=seed, duration_s=duration_s,
                     voltage_limit=voltage_limit)
    reference = batch.TrajectoryReference(trajectory)
    x0 = reference.initial_states()[0]          # the nominal plant's, for the report
    violations = envelope.check_trajectory(trajectory)
    res, factors = monte_carlo(ppc, reference, None, cond, workers=workers, engine=engine,
                               progress=progress, desc='verify')
    summary = summarize(res, factors, cond.sensing().get('noise_std'))
    ok = np.asarray(res.ok, dtype=bool)
    broke = []
    for i in np.flatnonzero(~ok):
        loop, tau = res.first(int(i))
        broke.append([int(i), loop or 'diverged', None if loop is None else float(tau)])
    broke.sort(key=lambda r: (math.inf if r[2] is None else r[2], r[0]))
    worst_held = ({k: float(np.max(res.max_ratio[k][ok])) for k in PPC_OUTPUT_LOOPS}
                  if ok.any() else {})
    u_after = [float(np.nanmax(res.max_abs_u_after[:, j]))
               if np.any(np.isfinite(res.max_abs_u_after[:, j])) else None for j in (0, 1)]
    max_u = {'u_m': float(np.max(res.max_abs_u[:, 0])),
             'u_k': float(np.max(res.max_abs_u[:, 1])), 'after_s': float(res.t_voltage),
             'u_m_after': u_after[0], 'u_k_after': u_after[1]}
    first = trajectory.positions[0]
    ref_info = {'source': 'trajectory', **(source or {}), 'points': int(len(t)),
                't_first_s': float(t[0]), 't_last_s': float(t[-1]),
                'first': [float(first[0]), float(first[1])]}
    report = VerifyReport(label, ref_info, envelope, given, violations, cond,
                          tuple(float(v) for v in x0), float(threshold), int(ok.sum()),
                          int(res.n), summary, worst_held, max_u, broke, engine, result=res)
    if margins:
        seen = {cond: report.hold_probability}

        def hold_probability(c):
            if c not in seen:
                r, _ = monte_carlo(ppc, reference, None, c, early_stop=True, workers=workers,
                                   engine=engine, progress=progress, desc='verify margin')
                seen[c] = float(np.mean(r.ok))
            return seen[c]

        report.margins = {name: margin(name, hold_probability, cond, threshold)
                          for name in MARGINS}
    if figure is not None:
        report.figure = plot(report, trajectory, figure)
    return report


def plot(report, trajectory, path):
    """The reference against its envelope (q_d, theta_kd with their ranges; red: where and
    which bound is violated), the worst output |e|/rho per run (`montecarlo.
    plot_worst_ratios`) and, with margins, the hold probability against each quantity with
    the threshold. Written as PNG to `path`; returns the path."""
    rows = 2 if report.margins else 1
    fig, axes = new_figure(rows, 3, (14.0, 3.6 * rows))
    t0, t1 = float(trajectory.times[0]), float(trajectory.times[-1])
    t = np.linspace(min(0.0, t0), max(t1, t0 + 1e-3), 2001)
    y = batch.TrajectoryReference(trajectory).trajectory.sample_array(t)
    env = report.envelope
    for col, (name, rng, unit_rate) in enumerate((('q_d', 'q_range', ('dq_max', 'ddq_max')),
                                                 ('theta_kd', 'theta_k_range',
                                                  ('dtheta_k_max', 'ddtheta_k_max')))):
        ax = axes[0, col]
        ax.plot(t, y[:, col], 'C0', lw=1.0, label=f'{name} (Hermite, as followed)')
        for v in getattr(env, rng):
            ax.axhline(v, color='k', ls='--', lw=0.8)
        ax.plot([], [], 'k--', lw=0.8, label=f'{PREFIX}{rng}')
        for v in report.violations:
            if v.bound == rng:
                ax.plot(v.t, v.value, 'rx', ms=8, label=f'{v.bound} violated')
            elif v.bound in unit_rate:
                ax.axvline(v.t, color='r', ls=':', lw=1.0,
                           label=f'{v.bound} violated ({v.value:.3g} {v.unit})')
        if report.condition.duration_s < t[-1]:
            ax.axvspan(report.condition.duration_s, t[-1], color='0.85', lw=0,
                       label='not simulated')
        ax.set_xlabel('time since start [s]')
        ax.set_ylabel(f'{name} [rad]')
        ax.legend(fontsize=7, loc='best')
        ax.set_title(f'{name}: ' + ('inside' if not any(
            v.bound in (rng,) + unit_rate for v in report.violations) else 'outside')
            + ' the envelope', fontsize=9)
    plot_worst_ratios(axes[0, 2], report.result)
    if report.margins:
        for col, (name, m) in enumerate(report.margins.items()):
            ax = axes[1, col]
            tried = np.array(sorted(m['tried']), dtype=float).reshape(-1, 2)
            x = tried[:, 0] * (1e3 if m['unit'] == 'ms' else 1.0)
            ax.plot(x, tried[:, 1] * 100.0, 'o-', color='C0', ms=4)
            ax.axhline(report.threshold * 100.0, color='r', ls='--', lw=0.8,
                       label=f'threshold {report.threshold * 100:g} %')
            if m['geometric'] and np.any(x > 0):
                ax.set_xscale('symlog', linthresh=float(np.min(x[x > 0])))
                ax.set_xlim(0.0, float(np.max(x)) * 2.0)
            unit = f' [{m["unit"]}]' if m['unit'] else ' [-]'
            ax.set_xlabel(f'{name}{unit}')
            ax.set_ylabel('every funnel held [% of runs]')
            ax.set_ylim(-5, 105)
            ax.legend(fontsize=7)
            ax.set_title(f'{name}: {_margin_text(m, short=True)}', fontsize=9)
    fig.suptitle(f'vsj-verify: {os.path.basename(report.config)}, '
                 f'{report.reference["source"]}: {"PASS" if report.ok else "FAIL"}',
                 fontsize=10)
    return save_figure(fig, path, dpi=110)


def main(args=None):
    ap = argparse.ArgumentParser(prog='vsj-verify', description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True, help='vsj_ppc params YAML')
    ap.add_argument('--reference', required=True, metavar='FILE',
                    help='CSV (t,q_d,theta_kd[,dq_d,dtheta_kd]) or a bag with /vsj/reference')
    ap.add_argument('--bag-message', choices=('last', 'first'), default='last',
                    help='which /vsj/reference message of a bag (default: last)')
    ap.add_argument('--rate', type=float, default=1000.0, help='[Hz] control rate')
    ap.add_argument('--delay-ms', type=float, default=0.0, help='[ms] constant command delay')
    ap.add_argument('--sensor', choices=tuple(SENSORS), default='exact')
    ap.add_argument('--noise', type=float, default=None, metavar='RAD',
                    help='[rad] noise std on the angles, 10x in rad/s on the velocities '
                    '(default: 1e-6 with --sensor exact, none with enc14)')
    ap.add_argument('--plants', type=int, default=200)
    ap.add_argument('--spread', type=float, default=0.2)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--threshold', type=float, default=0.95,
                    help='smallest share of runs that must hold every funnel')
    ap.add_argument('--duration', type=float, default=None,
                    help='[s] simulated (default: to the reference\'s last point)')
    ap.add_argument('--voltage-limit', type=float, default=VOLTAGE_LIMIT, help='[V]')
    ap.add_argument('--margin', action='store_true',
                    help='also the delay, noise and spread margins (20-30 Monte Carlos more)')
    ap.add_argument('--figure', default=None, metavar='PNG')
    ap.add_argument('--json', default=None, metavar='OUT')
    add_backend_arguments(ap)
    add_progress_argument(ap)
    a = ap.parse_args(args)
    try:
        _, _, _, stiffness_map, _ = load_config(a.config)
        trajectory, source = load_reference(a.reference, a.bag_message, stiffness_map)
    except (OSError, ValueError) as exc:
        print(f'vsj-verify: {exc}', file=sys.stderr)
        return 2
    try:
        with batch.running_on(a.backend, a.scheduler, a.engine):
            report = verify(a.config, trajectory, rate_hz=a.rate, delay_s=a.delay_ms * 1e-3,
                            sensor=a.sensor, noise_rad=a.noise, plants=a.plants,
                            spread=a.spread, seed=a.seed, threshold=a.threshold,
                            duration_s=a.duration, voltage_limit=a.voltage_limit,
                            margins=a.margin, figure=a.figure, workers=a.workers,
                            engine=a.engine, progress=a.progress, source=source)
    except ValueError as exc:                # a condition out of range
        print(f'vsj-verify: {exc}', file=sys.stderr)
        return 2
    print(report.text(), flush=True)
    data = []
    if a.json:
        data.append(write_json(os.path.dirname(a.json) or os.curdir, os.path.basename(a.json),
                               report.as_dict(), command_line('vsj-verify', args)))
    print_written([report.figure] if report.figure else [], data, none='no --figure given')
    return report.exit_code


if __name__ == '__main__':
    sys.exit(main())

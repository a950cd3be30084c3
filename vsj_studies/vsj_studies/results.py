"""The result of a batch: per-run maxima, first violations, stops, optional records."""
import math
from dataclasses import dataclass, field

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS
from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS as OUTPUT_LOOPS



@dataclass
class BatchResult:
    """Per-run results of `simulate` (arrays over the N runs; loops in PPC_LOOPS order).

    violations[loop]: steps with e/rho outside the band (1) (up to the stop); first_violation
    [loop]: time of the first since the run's start [s] (through re-arms; nan: none);
    max_ratio[loop]: max |e/rho| (unclamped); max_abs_e_after (N, 2): max |e_q|, |e_theta_k| [rad] for t >= t_converged (nan when the
    run stopped before); max_abs_u_demand (N, 2): max |unsaturated law output| [V]; _after:
    for t >= t_voltage; max_abs_u / max_abs_u_after: applied (saturated) voltages; stopped_at:
    time of an early stop [s] (nan: ran to the end); diverged: the plant state became
    non-finite (frozen there).

    A batch of arms (`joints` = N > 1): every array is over the N B joint rows (row N b + j
    is joint j + 1 of arm b; the rows of an arm stop together); per arm: `arms`, `arm_ok`,
    `arm_first`, `arm_summary`.
    """

    rate_hz: float
    duration: float
    steps: int
    n: int
    violations: dict
    first_violation: dict
    max_ratio: dict
    max_abs_e_after: np.ndarray
    max_abs_u_demand: np.ndarray
    max_abs_u_demand_after: np.ndarray
    max_abs_u: np.ndarray
    max_abs_u_after: np.ndarray
    stopped_at: np.ndarray
    diverged: np.ndarray
    x_final: np.ndarray
    max_true_ratio: np.ndarray       # (N, 2) max |x - r|/rho of q, theta_k on the TRUE state
    t_converged: float
    t_voltage: float
    wall_time_s: float = float('nan')
    envelope_t: np.ndarray = None
    envelope: dict = field(default_factory=dict)     # name -> (min (S,), max (S,))
    trace_t: np.ndarray = None
    trace: dict = field(default_factory=dict)        # name -> (S, len(trace_runs))
    trace_runs: np.ndarray = None
    joints: int = 1                  # joint rows per system (N of an arm; 1: one joint)

    @property
    def violations_total(self):
        return sum(self.violations[k] for k in PPC_LOOPS)

    @property
    def ok(self):
        """No violation in any loop and the plant stayed finite."""
        return (self.violations_total == 0) & ~self.diverged

    @property
    def worst_output_ratio(self):
        return np.maximum(self.max_ratio['q'], self.max_ratio['theta_k'])

    @property
    def worst_intermediate_ratio(self):
        return np.max([self.max_ratio[k] for k in PPC_LOOPS if k not in OUTPUT_LOOPS], axis=0)

    def meets(self, output_ratio=1.0):
        """No violation, finite, ran to the end, both outputs max |e|/rho <= output_ratio."""
        return self.ok & np.isnan(self.stopped_at) & (self.worst_output_ratio <= output_ratio)

    def first(self, i):
        """(loop, tau) of run i's first violation, or (None, nan)."""
        times = {k: self.first_violation[k][i] for k in PPC_LOOPS
                 if not math.isnan(self.first_violation[k][i])}
        if not times:
            return None, float('nan')
        k = min(times, key=lambda name: (times[name], PPC_LOOPS.index(name)))
        return k, float(times[k])

    def summary(self, i=0):
        loop, tau = self.first(i)
        return {
            'held': bool(self.ok[i]),
            'first_violation_loop': loop,
            'first_violation_tau_s': None if loop is None else tau,
            'violations': {k: int(self.violations[k][i]) for k in PPC_LOOPS},
            'max_ratio': {k: float(self.max_ratio[k][i]) for k in PPC_LOOPS},
            'max_ratio_e_q': float(self.max_ratio['q'][i]),
            'max_ratio_e_theta_k': float(self.max_ratio['theta_k'][i]),
            f'max_abs_e_q_after_{self.t_converged:g}s': _f(self.max_abs_e_after[i, 0]),
            f'max_abs_e_theta_k_after_{self.t_converged:g}s': _f(self.max_abs_e_after[i, 1]),
            'max_abs_u_m': float(self.max_abs_u[i, 0]),
            'max_abs_u_k': float(self.max_abs_u[i, 1]),
            'max_abs_u_m_demand': float(self.max_abs_u_demand[i, 0]),
            'max_abs_u_k_demand': float(self.max_abs_u_demand[i, 1]),
            f'max_abs_u_m_after_{self.t_voltage:g}s': _f(self.max_abs_u_after[i, 0]),
            f'max_abs_u_k_after_{self.t_voltage:g}s': _f(self.max_abs_u_after[i, 1]),
            f'max_abs_u_m_demand_after_{self.t_voltage:g}s': _f(self.max_abs_u_demand_after[i, 0]),
            f'max_abs_u_k_demand_after_{self.t_voltage:g}s': _f(self.max_abs_u_demand_after[i, 1]),
            'stopped_at_s': _f(self.stopped_at[i]),
            'diverged': bool(self.diverged[i]),
        }


    @property
    def arms(self):
        """Systems of the batch: B arms of `joints` rows (n for one-joint runs)."""
        return self.n // self.joints

    @property
    def arm_ok(self):
        """(arms,) bool: every joint of the arm held (`ok`); `ok` for one-joint runs."""
        return self.ok.reshape(-1, self.joints).all(axis=1)

    def arm_first(self, b):
        """(joint (1-based), loop, time [s]) of arm b's first violation over its joints (the
        lower joint on a tie), or (None, None, nan)."""
        best = (None, None, float('nan'))
        for j in range(self.joints):
            loop, t = self.first(self.joints * b + j)
            if loop is not None and (best[0] is None or t < best[2]):
                best = (j + 1, loop, t)
        return best

    def arm_summary(self, b=0):
        """Arm b: held (every joint), first broken (joint, loop, time), stop, divergence and
        each joint's `summary`."""
        joint, loop, t = self.arm_first(b)
        rows = range(self.joints * b, self.joints * (b + 1))
        return {'held': bool(self.arm_ok[b]), 'first_broken_joint': joint,
                'first_broken_loop': loop, 'first_broken_t_s': None if joint is None else t,
                'stopped_at_s': _f(self.stopped_at[rows[0]]),
                'diverged': bool(self.diverged[rows].any()),
                'joints': [self.summary(i) for i in rows]}


def _f(v):
    v = float(v)
    return None if math.isnan(v) else v


def merge(parts, order):
    """One BatchResult from those of disjoint run subsets; `order`: the run ids of the parts,
    concatenated (the merged result is in run order)."""
    inv = np.argsort(order)
    first = parts[0]

    def cat(get):
        return np.concatenate([get(p) for p in parts])[inv]

    env = {}
    for name in first.envelope:          # nan where a part had no running run
        env[name] = (np.fmin.reduce([p.envelope[name][0] for p in parts]),
                     np.fmax.reduce([p.envelope[name][1] for p in parts]))
    trace = {}
    runs = None
    if first.trace_runs is not None:
        runs = np.concatenate([p.trace_runs for p in parts])
        tinv = np.argsort(runs)
        runs = runs[tinv]
        for name in first.trace:
            trace[name] = np.concatenate([p.trace[name] for p in parts], axis=1)[:, tinv]
    return BatchResult(
        rate_hz=first.rate_hz, duration=first.duration, steps=first.steps,
        n=sum(p.n for p in parts),
        violations={k: cat(lambda p: p.violations[k]) for k in PPC_LOOPS},
        first_violation={k: cat(lambda p: p.first_violation[k]) for k in PPC_LOOPS},
        max_ratio={k: cat(lambda p: p.max_ratio[k]) for k in PPC_LOOPS},
        max_abs_e_after=cat(lambda p: p.max_abs_e_after),
        max_abs_u_demand=cat(lambda p: p.max_abs_u_demand),
        max_abs_u_demand_after=cat(lambda p: p.max_abs_u_demand_after),
        max_abs_u=cat(lambda p: p.max_abs_u), max_abs_u_after=cat(lambda p: p.max_abs_u_after),
        stopped_at=cat(lambda p: p.stopped_at), diverged=cat(lambda p: p.diverged),
        x_final=cat(lambda p: p.x_final), max_true_ratio=cat(lambda p: p.max_true_ratio),
        t_converged=first.t_converged,
        t_voltage=first.t_voltage, envelope_t=first.envelope_t, envelope=env,
        trace_t=first.trace_t, trace=trace, trace_runs=runs, joints=first.joints)

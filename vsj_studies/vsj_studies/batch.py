"""N closed loops at once: the PPC law and the CompAct-VSA model, vectorized, no ROS.

    from vsj_bringup import batch
    res = batch.simulate(PPCParams.paper(), rate_hz=1000.0, duration=10.0)
    res.ok, res.first_violation['v_theta'], res.max_ratio['q'], res.max_abs_e_after

This is the same code as the nodes: `vsj_ppc_ros.law.PPC(params, n=N)` (the vectorized path
of the law) and `vsj_sim_ros.model.rk4_step` (the vectorized path of the model). Nothing
here restates an equation. The loop is the lockstep protocol of CONTRACT.md:

    activate at t = 0 from the state x(0) and the reference r(0)   (law.activate, widen)
    for k = 0 .. K-1:   t_k = round(k 1e9 / rate) 1e-9            (the simulator's stamps)
        u_k = PPC.update(x_k (+ noise), r(t_k), t_k)              (saturated by the law)
        x_{k+1} = rk4_step(x_k, u_k, 1/rate, plant, substeps)     (zero-order hold, saturated)

Each of the N runs may have its own controller (LoopParams fields as (N,) arrays), its own
plant (VSAParams fields as (N,) arrays), its own reference (a `References` family, or any
callable t -> (q_d, theta_kd) returning floats or (N,) arrays) and its own x(0).

Per run the result holds: violations per loop (count of steps) and the time of the first,
max |e_i|/rho_i per loop, max |e| of both outputs after `t_converged`, the voltages
(demand and applied) over the run and after `t_voltage`, and optionally envelopes (min/max
over runs at every step) and decimated traces.

Early stop (`early_stop=True`, optionally `stop_output_ratio`): a run stops at its first
funnel violation (or when an output ratio exceeds the bound); its results are frozen at
that step and the batch is compacted so the dead runs cost nothing. Compaction rebuilds the
law with `PPC(params[alive], n).activate(x_act[alive], r(0)[alive], 0)`, which reproduces
the surviving runs exactly (they never violated, so they were never latched or re-armed).

Sensor noise (`noise_std`, 6 values or (N, 6)): the law sees x + std * w, w ~ N(0, 1) drawn
as one (N_total, 6) block per step from `numpy.random.default_rng(noise_seed)`, so a run's
noise does not depend on early stops or on the number of worker processes.

`workers > 1` splits the runs over forked processes (this machine has 2 cores).
"""
import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX, STATE_LABELS
from vsj_ppc_ros import law
from vsj_ppc_ros.law import PPC, LoopParams, PPCParams
from vsj_ppc_ros.profiles import (PAPER_Q_AMPLITUDE, PAPER_Q_OFFSET, PAPER_SIGMA,
                                  PAPER_THETA_K_BASE, PAPER_THETA_K_SLOPE,
                                  PAPER_THETA_K_STEP, paper_reference)
from vsj_sim_ros import model

X0_PAPER = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)     # Section IV
OUTPUT_LOOPS = ('q', 'theta_k')
_Q, _THK = PPC_LOOPS.index('q'), PPC_LOOPS.index('theta_k')
_STAMP_NS = 1_000_000_000


def stamp_s(k, rate_hz):
    """Time of step k [s] exactly as the lockstep simulator stamps it (integer ns)."""
    return round(k * 1e9 / rate_hz) * 1e-9


# --- references -------------------------------------------------------------------------------
def _paper_steps(t):
    """The paper's stiffness step pattern sum_i (-1)^i S(t - sigma_i) in [-1, 0] (float t)."""
    s = 0.0
    sign = -1.0
    half = 0.5 * PAPER_THETA_K_SLOPE
    for sigma in PAPER_SIGMA:
        s += sign * 0.5 * (1.0 + math.tanh(half * (t - sigma)))
        sign = -sign
    return s


_P0 = _paper_steps(0.0)


@dataclass(frozen=True)
class References:
    """A family of references, one per run (fields float or (N,)):

        q_d(t)      = q_base(t) + q_amp sin(q_freq t + q_phase)                  [rad]
        q_base(t)   = q_start + (q_off - q_start) S(t / q_ramp)   (q_off if q_ramp = 0)
        theta_kd(t) = g(t) + (tk_start - g(0)) (1 - S(t / tk_ramp))            [rad]
        g(t)        = tk_off + tk_amp sin(tk_freq t + tk_phase) + tk_step P(t)

    S(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] (1 after): a C2 move from the start pose to the
    member's own trajectory in q_ramp / tk_ramp seconds (no move if the ramp time is 0). P(t) = sum_{i=1..7} (-1)^i / (1 + exp(-20 (t - sigma_i))) is
    the paper's smoothed step pattern (values in [-1, 0], sigma_i of Section IV). The
    paper's reference is q_off = 1, q_amp = 0.1745, q_freq = 1, tk_off = 2.3, tk_step = 0.15
    (the rest 0): `References.paper()`; it equals profiles.paper_reference to rounding.
    """

    q_off: object = PAPER_Q_OFFSET
    q_amp: object = PAPER_Q_AMPLITUDE
    q_freq: object = 1.0
    q_phase: object = 0.0
    tk_off: object = PAPER_THETA_K_BASE
    tk_amp: object = 0.0
    tk_freq: object = 0.0
    tk_phase: object = 0.0
    tk_step: object = PAPER_THETA_K_STEP
    q_start: object = None          # default: q_off (no move)
    q_ramp: object = 0.0            # [s]
    tk_start: object = 0.0          # [rad], used only where tk_ramp > 0
    tk_ramp: object = 0.0           # [s]

    FIELDS = ('q_off', 'q_amp', 'q_freq', 'q_phase', 'tk_off', 'tk_amp', 'tk_freq',
              'tk_phase', 'tk_step', 'q_start', 'q_ramp', 'tk_start', 'tk_ramp')

    def __post_init__(self):
        if self.q_start is None:
            object.__setattr__(self, 'q_start', self.q_off)

    @classmethod
    def paper(cls):
        return cls()

    @property
    def n(self):
        return max([np.size(getattr(self, f)) for f in self.FIELDS])

    def subset(self, idx):
        return References(**{f: _take(getattr(self, f), idx) for f in self.FIELDS})

    def __call__(self, t):
        q = self.q_off + self.q_amp * np.sin(self.q_freq * t + self.q_phase)
        if np.any(self.q_ramp):
            s = np.clip(t / np.maximum(self.q_ramp, 1e-9), 0.0, 1.0)
            q = q + (self.q_start - self.q_off) * (1.0 - s * s * s * (10.0 - s * (15.0 - 6.0 * s)))
        tk = self.tk_off + self.tk_step * _paper_steps(t)
        if np.any(self.tk_amp):
            tk = tk + self.tk_amp * np.sin(self.tk_freq * t + self.tk_phase)
        if np.any(self.tk_ramp):
            s = np.clip(t / np.maximum(self.tk_ramp, 1e-9), 0.0, 1.0)
            g0 = self.tk_off + self.tk_step * _P0 + self.tk_amp * np.sin(self.tk_phase)
            w = np.where(np.asarray(self.tk_ramp) > 0.0,
                         1.0 - s * s * s * (10.0 - s * (15.0 - 6.0 * s)), 0.0)
            tk = tk + (self.tk_start - g0) * w
        return q, tk

    def sample(self, t):
        """(q_d, theta_kd) at times t (M,) -> two (M, N) arrays (plots, feasibility checks)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        cols = [self(float(tt)) for tt in t]
        q = np.array([np.broadcast_to(c[0], (self.n,)) for c in cols])
        tk = np.array([np.broadcast_to(c[1], (self.n,)) for c in cols])
        return q, tk

    def describe(self, i):
        return {f: float(np.broadcast_to(getattr(self, f), (self.n,))[i]) for f in self.FIELDS}

    @classmethod
    def concat(cls, refs):
        n = [r.n for r in refs]
        return cls(**{f: np.concatenate([np.broadcast_to(np.asarray(getattr(r, f), float), (k,))
                                         for r, k in zip(refs, n)]) for f in cls.FIELDS})

    def tile(self, reps):
        """Each member repeated `reps` times consecutively (member i -> runs i*reps..)."""
        return References(**{f: np.repeat(np.broadcast_to(np.asarray(getattr(self, f), float),
                                                           (self.n,)), reps)
                             for f in self.FIELDS})

    def repeat(self, reps):
        """The whole family repeated `reps` times (member i -> runs i, i + n, ...)."""
        return References(**{f: np.tile(np.broadcast_to(np.asarray(getattr(self, f), float),
                                                         (self.n,)), reps)
                             for f in self.FIELDS})


# Members of the link grid on which the paper's gains, at 10 kHz without voltage limit
# (quasi-continuous time), break a funnel: outside the working range of the design as
# printed (measured with this code, docs/studies.md), so left out of the family.
_PAPER_10KHZ_FAILS = {(1.2, 0.1745, 0.5), (1.2, 0.3, 0.5), (1.2, 0.3, 1.0), (1.2, 0.3, 2.0)}
RAMP_S = 2.0      # [s] move from the start pose q = 1 to a member's offset


def reference_family(kind='standard'):
    """The family of references for tuning and verification (NOTES item 6).

    Every member starts where the paper's scenario starts (q_d(0) = 1 rad, theta_kd(0) =
    the paper's 2.15042 rad; x(0) = the paper's, `scenario_states`), so the activation
    transient is the paper's, and moves smoothly (`References.q_ramp`, `tk_ramp` = 2 s) to
    its own operating range:

    'standard' (48 members), the paper's reference first:
      * link: q_d = q_off + A sin(w t) with q_off in {0.6, 0.8, 1.0, 1.2} rad (gravity
        torque 56..93 % of m g l_c), A in {0.1, 0.1745, 0.3} rad, w in {0.5, 1, 2} rad/s
        (peak speed up to 0.6 rad/s, 3.4 x the paper's), and q_off = 0.4 with A = 0.1;
        theta_kd the paper's step pattern (2.15..2.3 rad, 170..595 Nm/rad);
      * stiffness, with the paper's q_d: sweeps theta_kd = 2.15 + 0.15 sin(w t), w in {0.5,
        1, 2} rad/s, and 1.95 + 0.35 sin(w t), w in {0.5, 1} (1.6..2.3 rad, 14..595
        Nm/rad); the paper's step pattern on bases 2.15, 2.0, 1.85 rad; constant 1.7, 1.8,
        1.9, 2.0, 2.35 rad (19..1104 Nm/rad).
      These are the members on which the paper's gains hold every funnel at 10 kHz without
      a voltage limit (the working range of the printed design). Left out by that rule (a
      funnel breaks even at 10 kHz): q_off = 1.2 with (A, w) = (0.1745, 0.5), (0.3, 0.5),
      (0.3, 1), (0.3, 2); q_off 0.4 with A >= 0.1745; q_off 1.4; constant stiffness at
      1.4-1.6 rad; the step pattern on base 1.7; the sweeps 1.8 + 0.5 sin(w t) and
      1.95 + 0.35 sin(2 t). (Below theta_k ~ 1.4 rad the joint cannot even hold q = 1.65
      at rest within half the supply: `feasible_theta_k_range`; 2.4 rad is the hard stop.)
    'small' (11 members): the paper's and 10 of the hardest members of 'standard' (the
      extremes of offset, speed and stiffness): the training set of vsj-tune.
    'paper': the paper's reference alone.
    """
    R = References
    tk0 = float(paper_reference(0.0)[1])

    def stiff(**kw):
        return R(tk_start=tk0, tk_ramp=RAMP_S, **{'tk_step': 0.0, **kw})

    def link(q_off, amp, w):
        if q_off == 1.0:
            return R(q_amp=amp, q_freq=w)
        return R(q_off=q_off, q_amp=amp, q_freq=w, q_start=1.0, q_ramp=RAMP_S)

    if kind == 'paper':
        return R.paper()
    if kind == 'small':
        return R.concat([
            R.paper(),
            link(0.4, 0.1, 2.0), link(0.6, 0.3, 2.0), link(0.6, 0.3, 0.5),
            link(1.2, 0.1745, 2.0),
            link(1.2, 0.1745, 1.0), link(1.0, 0.3, 2.0),
            stiff(tk_off=1.8),
            stiff(tk_off=1.95, tk_amp=0.35, tk_freq=1.0),
            stiff(tk_off=2.0, tk_step=0.15),
            stiff(tk_off=2.35),
        ])
    if kind != 'standard':
        raise ValueError(f'unknown reference family {kind!r}: paper, small or standard')
    members = [R.paper()] + [link(0.4, 0.1, w) for w in (0.5, 1.0, 2.0)]
    for q_off in (0.6, 0.8, 1.0, 1.2):
        for amp in (0.1, 0.1745, 0.3):
            for w in (0.5, 1.0, 2.0):
                if (q_off, amp, w) in _PAPER_10KHZ_FAILS or (q_off, amp, w) == (1.0, 0.1745,
                                                                                1.0):
                    continue
                members.append(link(q_off, amp, w))
    for w in (0.5, 1.0, 2.0):
        members.append(stiff(tk_off=2.15, tk_amp=0.15, tk_freq=w))
        if w != 2.0:
            members.append(stiff(tk_off=1.95, tk_amp=0.35, tk_freq=w))
    members += [stiff(tk_off=b, tk_step=0.15) for b in (2.15, 2.0, 1.85)]
    members += [stiff(tk_off=c) for c in (1.7, 1.8, 1.9, 2.0, 2.35)]
    return R.concat(members)


def feasible_theta_k_range(q_max=1.65, voltage_fraction=0.5, params=model.TABLE_I):
    """theta_k range in which the joint can hold every link angle up to q_max at rest.

    At rest (gravity_equilibrium) the stiffness motor must supply tau_R = K_R theta_k phi^2 /
    (Delta - n theta_k)^3 with phi = g_l sin q / sigma(theta_k), which grows like
    theta_k^-3 at low stiffness: at q = 1 it is 1.1 kNm at theta_k = 0.3 rad. Returns the
    smallest theta_k (on a 1 mrad grid) whose holding voltage at q_max is below
    voltage_fraction * voltage_limit, and theta_k_max minus 0.05 rad (the hard stop).
    """
    tk = np.arange(params.theta_k_min, params.theta_k_max, 1e-3)
    _, u = model.gravity_equilibrium(np.full_like(tk, min(q_max, math.pi / 2)), tk, params)
    ok = np.abs(u[:, 1]) <= voltage_fraction * params.voltage_limit
    return float(tk[np.argmax(ok)]), params.theta_k_max - 0.05


def _take(v, idx):
    return v[idx] if np.ndim(v) else v


def _as_callable_reference(reference):
    if reference is None or (isinstance(reference, str) and reference == 'paper'):
        return paper_reference
    return reference


# --- parameters per run -------------------------------------------------------------------------
def _n_of_params(ppc, plant):
    sizes = [np.size(getattr(lp, f)) for lp in ppc.loops.values() for f in law.LOOP_FIELDS]
    sizes += [np.size(ppc.voltage_limit)]
    sizes += [np.size(getattr(plant, f)) for f in model.PARAM_SPECS]
    return max(sizes)


def subset_ppc(ppc, idx):
    """PPCParams of the runs idx (array fields sliced, floats kept)."""
    loops = {name: LoopParams(**{f: _take(getattr(lp, f), idx) for f in law.LOOP_FIELDS})
             for name, lp in ppc.loops.items()}
    return replace(ppc, loops=loops, voltage_limit=_take(ppc.voltage_limit, idx))


def subset_plant(plant, idx):
    return model.VSAParams(**{f: _take(getattr(plant, f), idx) for f in model.PARAM_SPECS})


def stack_ppc(params_list):
    """One PPCParams with (N,) array fields from N PPCParams (same policies)."""
    first = params_list[0]
    loops = {name: LoopParams(**{f: np.array([float(p.loops[name].__dict__[f])
                                              for p in params_list])
                                 for f in law.LOOP_FIELDS}) for name in law.LOOPS}
    return replace(first, loops=loops,
                   voltage_limit=np.array([float(p.voltage_limit) for p in params_list]))


def with_voltage_limit(ppc, plant, voltage_limit):
    """Both the law's saturation and the plant's supply at voltage_limit [V]."""
    if voltage_limit is None:
        return ppc, plant
    return (replace(ppc, voltage_limit=voltage_limit),
            model.VSAParams(**{**plant.as_dict(), 'voltage_limit': voltage_limit}))


def perturbed_plants(n, spread, seed=0, base=model.TABLE_I, exclude=('Delta', 'n'),
                     names=None):
    """n plants with every Table I parameter (except `exclude`) scaled by U(1-spread, 1+spread).

    Table I parameters: M, J_theta, J_k, B_theta, B_k, m, l_c, K_E, K_R, Delta, n, k_theta,
    k_k (C = 0 and g are not Table I entries and stay). Seeded (numpy default_rng(seed)), one
    column per parameter in that order. Returns (VSAParams with (n,) fields, {name: factors}).
    """
    names = names or ('M', 'J_theta', 'J_k', 'B_theta', 'B_k', 'm', 'l_c', 'K_E', 'K_R',
                      'Delta', 'n', 'k_theta', 'k_k')
    rng = np.random.default_rng(seed)
    draws = rng.uniform(1.0 - spread, 1.0 + spread, size=(n, len(names)))
    values = base.as_dict()
    factors = {}
    for j, name in enumerate(names):
        if name in exclude:
            continue
        factors[name] = draws[:, j]
        values[name] = base.as_dict()[name] * draws[:, j]
    return model.VSAParams(**values), factors


def initial_states(reference, plant=model.TABLE_I, kind='paper'):
    """x(0) per run: 'paper' = Section IV's x(0); 'equilibrium' = at rest at the gravity
    equilibrium of the nominal plant at (q_d(0), theta_kd(0)) (what a joint holding its
    first reference point looks like; the controller is not told the plant)."""
    if kind == 'paper':
        return np.asarray(X0_PAPER, dtype=float)
    q0, tk0 = _as_callable_reference(reference)(0.0)
    nominal = model.VSAParams(**{f: float(np.mean(getattr(plant, f)))
                                 for f in model.PARAM_SPECS})
    x, _ = model.gravity_equilibrium(np.asarray(q0, float), np.asarray(tk0, float), nominal)
    return x


def is_paper_member(refs):
    """(N,) bool: members of a References family that are the paper's reference."""
    paper = References.paper()
    same = np.ones(refs.n, dtype=bool)
    for f in References.FIELDS:
        if f in ('q_ramp', 'tk_start', 'tk_ramp'):
            continue                 # checked below
        same &= np.broadcast_to(np.asarray(getattr(refs, f), float), (refs.n,)) == float(
            getattr(paper, f))
    same &= np.broadcast_to(np.asarray(refs.tk_ramp, float), (refs.n,)) == 0.0
    return same


def scenario_states(refs, plant=model.TABLE_I, kind='paper-like'):
    """x(0) per member of a References family.

    'paper-like' (default): the paper's x(0) for the paper's reference; for the others the
    paper's link deflection at q_d(0), theta_k(0) = theta_kd(0), at rest:
    (q_d(0), 0, q_d(0) + 0.0248, 0, theta_kd(0), 0). With the family's members all starting
    at q_d(0) = 1 (q_start = 1, a smooth move to their offset), the activation transient of
    the link chain is the paper's for every member. 'equilibrium': at rest at the gravity
    equilibrium of the nominal plant at (q_d(0), theta_kd(0)).
    """
    q0, tk0 = refs(0.0)
    q0 = np.broadcast_to(np.asarray(q0, float), (refs.n,))
    tk0 = np.broadcast_to(np.asarray(tk0, float), (refs.n,))
    if kind == 'equilibrium':
        x = np.atleast_2d(initial_states(refs, plant, 'equilibrium'))
        x = np.broadcast_to(x, (refs.n, 6)).copy()
    else:
        dz = np.zeros(refs.n)
        x = np.stack([q0, dz, q0 + (X0_PAPER[2] - X0_PAPER[0]), dz, tk0, dz], axis=1)
    x[is_paper_member(refs)] = X0_PAPER
    return x


def cross(refs, plants, n_plants):
    """All (reference, plant) pairs, reference-major: run i*n_plants + j = member i, plant j.

    Returns (References (R*P,), VSAParams (R*P,), x0 (R*P, 6)); x0 from `scenario_states`
    with the nominal plant (the same start whatever the perturbed plant is).
    """
    r = refs.tile(n_plants)
    idx = np.tile(np.arange(n_plants), refs.n)
    p = subset_plant(broadcast_plant(plants, n_plants), idx)
    x0 = np.repeat(scenario_states(refs), n_plants, axis=0)
    return r, p, x0


def broadcast_plant(plant, n):
    return model.VSAParams(**{f: np.broadcast_to(np.asarray(getattr(plant, f), float),
                                                 (n,)).copy() for f in model.PARAM_SPECS})


def tile_ppc(ppc, reps):
    """Each candidate of ppc (fields float or (P,)) repeated `reps` times consecutively."""
    def rep(v):
        return np.repeat(np.asarray(v, float).reshape(-1), reps) if np.ndim(v) else v
    loops = {name: LoopParams(**{f: rep(getattr(lp, f)) for f in law.LOOP_FIELDS})
             for name, lp in ppc.loops.items()}
    return replace(ppc, loops=loops, voltage_limit=rep(ppc.voltage_limit))


# --- the result -----------------------------------------------------------------------------------
@dataclass
class BatchResult:
    """Per-run results of `simulate` (arrays over the N runs; loops in PPC_LOOPS order).

    violations[loop]: steps with e/rho outside the band (1) (up to the stop); first_violation
    [loop]: tau of the first [s] (nan: none); max_ratio[loop]: max |e/rho| (unclamped);
    max_abs_e_after (N, 2): max |e_q|, |e_theta_k| [rad] for t >= t_converged (nan when the
    run stopped before); max_abs_u_demand (N, 2): max |unsaturated law output| [V]; _after:
    for t >= t_voltage; max_abs_u / max_abs_u_after: applied (saturated) voltages; stopped_at:
    time of an early stop [s] (nan: ran to the end); diverged: the plant state became
    non-finite (frozen there).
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


def _f(v):
    v = float(v)
    return None if math.isnan(v) else v


def _merge(parts, order):
    """Concatenate BatchResults of disjoint run subsets; `order` maps back to run ids."""
    inv = np.argsort(order)
    first = parts[0]

    def cat(get):
        return np.concatenate([get(p) for p in parts])[inv]

    env = {}
    for name in first.envelope:
        env[name] = (np.min([p.envelope[name][0] for p in parts], axis=0),
                     np.max([p.envelope[name][1] for p in parts], axis=0))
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
        trace_t=first.trace_t, trace=trace, trace_runs=runs)


# --- the loop ---------------------------------------------------------------------------------------
def _signal_getter(name):
    """A function (last, X, R) -> (n,) array for a signal label, a state label, q_d/theta_kd,
    e_q_true / e_theta_k_true. X is the true state (the law's e_* see the measured one)."""
    if name in STATE_LABELS:
        j = STATE_LABELS.index(name)
        return lambda last, X, R: X[:, j]
    if name == 'e_q_true':
        return lambda last, X, R: X[:, 0] - R[:, 0]
    if name == 'e_theta_k_true':
        return lambda last, X, R: X[:, 4] - R[:, 1]
    if name == 'q_d':
        return lambda last, X, R: R[:, 0]
    if name == 'theta_kd':
        return lambda last, X, R: R[:, 1]
    if name not in PPC_SIGNAL_INDEX:
        raise ValueError(f'unknown signal {name!r}: a PPC signal label, a state label, q_d or '
                         f'theta_kd')
    i = PPC_SIGNAL_INDEX[name]
    if 1 <= i <= 24:
        return lambda last, X, R, j=i - 1: last[1][j]
    fixed = {'v_q': lambda last, X, R: last[2][0], 'theta_r': lambda last, X, R: last[2][1],
             'v_theta': lambda last, X, R: last[2][2],
             'v_theta_k': lambda last, X, R: last[2][4],
             'u_m': lambda last, X, R: last[3], 'u_k': lambda last, X, R: last[4],
             'u_m_demand': lambda last, X, R: last[2][3],
             'u_k_demand': lambda last, X, R: last[2][5],
             't': lambda last, X, R: last[0]}
    if name in fixed:
        return fixed[name]
    raise ValueError(f'signal {name!r} is not recordable here')


def _last_values(ctl):
    """The values of the law's last update, without packing the (N, L) signals array.

    law.PPC keeps them as `_last` = (tau, [e, rho, ratio, eps] * 6, six loop outputs, u_m,
    u_k, six violated flags, running violation total) and packs them only when `signals` is
    read; packing every step would cost more than the cascade itself at large N.
    """
    return ctl._last


def simulate(ppc=None, plant=model.TABLE_I, reference=None, *, rate_hz=1000.0, duration=10.0,
             x0=X0_PAPER, voltage_limit=None, substeps=1, noise_std=None, noise_seed=0,
             late_commands=None, late_seed=0, early_stop=False, stop_output_ratio=None, stop_loops=None, t_converged=2.0,
             t_voltage=0.1,
             envelope=(), trace=(), trace_runs=None, trace_every=1, n=None, workers=1,
             progress=False, desc=None):
    """Run N closed loops (see the module docstring); returns a BatchResult.

    ppc: PPCParams (fields float or (N,)); default the paper's. plant: VSAParams (fields
    float or (N,)). reference: 'paper' / None, a References family, or a callable t ->
    (q_d, theta_kd) (floats or (N,) arrays; give it a `subset(idx)` method to allow early
    stop compaction and workers). x0: (6,) or (N, 6). voltage_limit: if given, both the law
    and the plant saturate there [V]. noise_std: 6 stds [rad, rad/s] or (N, 6).
    late_commands: (p, p_burst, burst_steps, p_in_burst) emulates a real-time loop whose
    answer sometimes misses the next tick: at each step a run's command is late with
    probability p, or p_in_burst while the run is in a burst (bursts start with probability
    p_burst per step and last burst_steps on average, geometric); a late command means the
    plant keeps the previous step's voltages for that step (seeded by `late_seed`, drawn per
    step for all N runs, so independent of early stops and workers). None: always in time.
    early_stop: stop a run at its first violation (of a loop in `stop_loops`, default any).
    envelope: signal names whose min/max over the runs is kept at every step (e.g. 'e_q');
    trace: signal names recorded every `trace_every` steps for `trace_runs` (default all).
    """
    ppc = PPCParams.paper() if ppc is None else ppc
    ppc, plant = with_voltage_limit(ppc, plant, voltage_limit)
    reference = _as_callable_reference(reference)
    sizes = [_n_of_params(ppc, plant), np.shape(np.atleast_2d(x0))[0],
             getattr(reference, 'n', 1)]
    if noise_std is not None:
        sizes.append(np.atleast_2d(noise_std).shape[0])
    n_total = max(sizes) if n is None else int(n)
    x0 = np.broadcast_to(np.asarray(x0, dtype=float), (n_total, 6)).copy()
    noise = None
    if noise_std is not None and np.any(noise_std):
        noise = np.broadcast_to(np.asarray(noise_std, dtype=float), (n_total, 6)).copy()
    job = dict(ppc=ppc, plant=plant, reference=reference, rate_hz=float(rate_hz),
               duration=float(duration), x0=x0, substeps=int(substeps), noise=noise,
               noise_seed=noise_seed, early_stop=early_stop,
               late=None if late_commands is None else tuple(float(v) for v in late_commands),
               late_seed=late_seed,
               stop_output_ratio=stop_output_ratio,
               stop_loops=tuple(PPC_LOOPS.index(k) for k in (stop_loops or PPC_LOOPS)),
               t_converged=float(t_converged),
               t_voltage=float(t_voltage), envelope=tuple(envelope), trace=tuple(trace),
               trace_runs=None if trace_runs is None else np.asarray(trace_runs, dtype=int),
               trace_every=int(trace_every), n_total=n_total, progress=progress, desc=desc)
    t_wall = time.perf_counter()
    workers = max(1, min(int(workers), n_total))
    if workers > 1 and n_total >= 2 * workers and (
            hasattr(reference, 'subset') or reference is paper_reference):
        chunks = np.array_split(np.arange(n_total), workers)
        global _JOB
        _JOB = job
        ctx = multiprocessing.get_context('fork')
        with ctx.Pool(workers) as pool:
            parts = pool.map(_run_chunk, [(c, i == 0) for i, c in enumerate(chunks)])
        _JOB = None
        result = _merge(parts, np.concatenate(chunks))
    else:
        result = _run(job, np.arange(n_total), progress)
    result.wall_time_s = time.perf_counter() - t_wall
    return result


_JOB = None


def _run_chunk(arg):
    ids, show = arg
    return _run(_JOB, ids, _JOB['progress'] and show)


def _subset_reference(reference, idx, n_total):
    if hasattr(reference, 'subset'):
        if getattr(reference, 'n', n_total) == 1:
            return reference
        return reference.subset(idx)
    return reference


def _run(job, ids, progress):
    """The loop for the runs `ids` (original indices); returns a BatchResult over them."""
    ppc_all, plant_all = job['ppc'], job['plant']
    n_total = job['n_total']
    rate = job['rate_hz']
    dt = 1.0 / rate
    steps = int(round(job['duration'] * rate))
    substeps = job['substeps']
    m = len(ids)
    full = m == n_total
    ppc = ppc_all if full else subset_ppc(ppc_all, ids)
    plant = plant_all if full else subset_plant(plant_all, ids)
    reference = job['reference'] if full else _subset_reference(job['reference'], ids, n_total)
    X = job['x0'][ids].copy()
    noise = job['noise']
    rng = np.random.default_rng(job['noise_seed']) if noise is not None else None
    noise_m = None if noise is None else noise[ids]
    late_cfg = job['late']
    if late_cfg is not None:
        p_late, p_burst, burst_steps, p_in_burst = late_cfg
        rng_late = np.random.default_rng(job['late_seed'])
        burst = np.zeros(m, dtype=bool)
        U_prev = None

    # Results over the runs of this chunk (index = position in `ids`).
    out_viol = np.zeros((6, m), dtype=np.int64)
    out_first = np.full((6, m), np.nan)
    out_ratio = np.zeros((6, m))
    out_e_after = np.full((m, 2), np.nan)
    out_u = np.zeros((m, 2))
    out_u_after = np.full((m, 2), np.nan)
    out_stop = np.full(m, np.nan)
    out_div = np.zeros(m, dtype=bool)
    out_x = np.full((m, 6), np.nan)

    # Working arrays over the active rows.
    act = np.arange(m)                       # active rows -> position in ids
    maxr = np.zeros((6, m))
    e_after = np.zeros((m, 2))
    u_dem = np.zeros((2, m))                 # max |demand| of u_m, u_k
    u_dem_after = np.zeros((2, m))
    ratios = np.empty((6, m))                # per-step scratch
    dem = np.empty((2, m))
    true_r = np.zeros((m, 2))
    out_true = np.zeros((m, 2))
    dead = np.zeros(m, dtype=bool)           # died, awaiting compaction
    k_conv = math.ceil(job['t_converged'] * rate - 1e-9)
    k_volt = math.ceil(job['t_voltage'] * rate - 1e-9)
    env_names = job['envelope']
    env_get = [_signal_getter(s) for s in env_names]
    env = {s: (np.full(steps, np.nan), np.full(steps, np.nan)) for s in env_names}
    tr_names = job['trace']
    tr_get = [_signal_getter(s) for s in tr_names]
    every = job['trace_every']
    tr_runs_global = job['trace_runs']
    if tr_names:
        if tr_runs_global is None:
            tr_pos = np.arange(m)
        else:
            tr_pos = np.flatnonzero(np.isin(ids, tr_runs_global))
        n_tr = (steps + every - 1) // every
        tr = {s: np.full((n_tr, len(tr_pos)), np.nan) for s in tr_names}
        tr_col = np.full(m, -1)
        tr_col[tr_pos] = np.arange(len(tr_pos))
    stop_ratio = job['stop_output_ratio']
    early = job['early_stop'] or stop_ratio is not None
    stop_idx = job['stop_loops'] if job['early_stop'] else ()
    q_d, tk_d = reference(stamp_s(0, rate))
    # Compaction needs each run's reference: a family with subset(), or one common to all.
    can_compact = (hasattr(reference, 'subset')
                   or (np.size(q_d) == 1 and np.size(tk_d) == 1))

    def make_law(rows):
        p = ppc if len(rows) == m and np.array_equal(rows, np.arange(m)) else subset_ppc(ppc, rows)
        return PPC(p, n=len(rows), vectorized=True)

    ctl = make_law(act)
    R = np.empty((m, 2))
    R[:, 0] = q_d
    R[:, 1] = tk_d
    X_meas = X if noise is None else X + noise_m * rng.standard_normal((n_total, 6))[ids]
    noise_first = X_meas                     # the law sees this state at k = 0 too
    ctl.activate(X_meas, R, stamp_s(0, rate))
    x_act, r_act = X_meas.copy(), R.copy()    # for compaction (exact re-activation)
    cur_plant, cur_ref = plant, reference
    R_cur = R
    last_total = 0.0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, desc=job['desc'] or f'{m} loops @ {rate:g} Hz', unit='step',
                   mininterval=0.5, leave=False)

    def freeze(rows_local, k_step):
        """Write the results of active rows `rows_local` (indices into act) at step k."""
        pos = act[rows_local]
        out_ratio[:, pos] = maxr[:, rows_local]
        out_u[pos] = u_dem[:, rows_local].T
        out_true[pos] = true_r[rows_local]
        if k_step >= k_volt:
            out_u_after[pos] = u_dem_after[:, rows_local].T
        if k_step >= k_conv:
            out_e_after[pos] = e_after[rows_local]
        for k in range(6):
            out_viol[k, pos] = ctl.violations[PPC_LOOPS[k]][rows_local]
        out_x[pos] = X[rows_local]

    k = 0
    for k in range(steps):
        t = stamp_s(k, rate)
        if k:
            q_d, tk_d = cur_ref(t)
            R_cur[:, 0] = q_d
            R_cur[:, 1] = tk_d
            if noise is not None:
                X_meas = X + noise_m[act] * rng.standard_normal((n_total, 6))[ids[act]]
            else:
                X_meas = X
        else:
            X_meas = noise_first
        U = ctl.update(X_meas, R_cur, t)
        last = _last_values(ctl)
        quantities, sig = last[1], last[2]
        if ratios.shape[1] != len(act):
            ratios = np.empty((6, len(act)))
            dem = np.empty((2, len(act)))
        np.stack(quantities[2::4], out=ratios)
        np.abs(ratios, out=ratios)
        np.maximum(maxr, ratios, out=maxr)
        np.abs(sig[3], out=dem[0])
        np.abs(sig[5], out=dem[1])
        np.maximum(u_dem, dem, out=u_dem)
        if k >= k_volt:
            np.maximum(u_dem_after, dem, out=u_dem_after)
        if noise is not None:
            np.maximum(true_r[:, 0], np.abs(X[:, 0] - R_cur[:, 0]) / quantities[4 * _Q + 1],
                       out=true_r[:, 0])
            np.maximum(true_r[:, 1], np.abs(X[:, 4] - R_cur[:, 1]) / quantities[4 * _THK + 1],
                       out=true_r[:, 1])
        if k >= k_conv:
            np.maximum(e_after[:, 0], np.abs(quantities[4 * _Q]), out=e_after[:, 0])
            np.maximum(e_after[:, 1], np.abs(quantities[4 * _THK]), out=e_after[:, 1])
        for s, get in zip(env_names, env_get):
            v = get(last, X, R_cur)
            env[s][0][k] = v.min()
            env[s][1][k] = v.max()
        if tr_names and k % every == 0:
            cols = tr_col[act]
            sel = cols >= 0
            for s, get in zip(tr_names, tr_get):
                v = np.broadcast_to(get(last, X, R_cur), (len(act),))
                tr[s][k // every, cols[sel]] = v[sel]
        total = last[6]
        s_tot = float(total.sum())
        newly = None
        if s_tot != last_total:
            last_total = s_tot
            flags = last[5]
            for j in range(6):
                hit = flags[j] > 0.0
                if hit.any():
                    pos = act[hit]
                    fresh = np.isnan(out_first[j, pos])
                    out_first[j, pos[fresh]] = last[0][hit][fresh]
                    if early and j in stop_idx:
                        newly = hit if newly is None else (newly | hit)
        if stop_ratio is not None:
            over = (ratios[_Q] > stop_ratio) | (ratios[_THK] > stop_ratio)
            if over.any():
                newly = over if newly is None else (newly | over)
        if newly is not None:
            newly &= ~dead
            if newly.any():
                rows = np.flatnonzero(newly)
                freeze(rows, k)
                out_stop[act[rows]] = t
                dead |= newly
        if late_cfg is not None:
            draw = rng_late.random((n_total, 2))[ids[act]]
            burst = np.where(burst, draw[:, 0] >= 1.0 / burst_steps, draw[:, 0] < p_burst)
            if U_prev is not None:
                late = draw[:, 1] < np.where(burst, p_in_burst, p_late)
                U = np.where(late[:, None], U_prev, U)
            U_prev = np.array(U, dtype=float)
        try:
            X = model.rk4_step(X, U, dt, cur_plant, substeps)
        except model.NonFiniteStateError:
            X, bad = _step_isolating(X, U, dt, cur_plant, substeps)
            rows = np.flatnonzero(bad & ~dead)
            if len(rows):
                freeze(rows, k)
                out_stop[act[rows]] = t
                out_div[act[rows]] = True
                dead |= bad
        if dead.all():
            break
        if can_compact and dead.any() and (dead.sum() >= max(1, len(act) // 10)
                                           or dead.sum() >= 64):
            keep = np.flatnonzero(~dead)
            old_viol = {name: ctl.violations[name][keep] for name in PPC_LOOPS}
            act = act[keep]
            X = X[keep]
            if late_cfg is not None:
                burst = burst[keep]
                U_prev = None if U_prev is None else U_prev[keep]
            maxr = maxr[:, keep]
            u_dem, u_dem_after, e_after = u_dem[:, keep], u_dem_after[:, keep], e_after[keep]
            true_r = true_r[keep]
            x_act, r_act = x_act[keep], r_act[keep]
            cur_plant = subset_plant(plant, act)
            cur_ref = _subset_reference(reference, act, m)
            ctl = make_law(act)
            ctl.activate(x_act, r_act, stamp_s(0, rate))
            for name in PPC_LOOPS:
                ctl.violations[name][:] = old_viol[name]
            last_total = float(sum(v.sum() for v in ctl.violations.values()))
            R_cur = np.empty((len(act), 2))
            dead = np.zeros(len(act), dtype=bool)
        if bar is not None and k % 200 == 199:
            bar.update(200)
    if bar is not None:
        bar.close()
    alive = np.flatnonzero(~dead)
    if len(alive):
        freeze(alive, steps - 1)
    res = BatchResult(
        rate_hz=rate, duration=job['duration'], steps=steps, n=m,
        violations={name: out_viol[j] for j, name in enumerate(PPC_LOOPS)},
        first_violation={name: out_first[j] for j, name in enumerate(PPC_LOOPS)},
        max_ratio={name: out_ratio[j] for j, name in enumerate(PPC_LOOPS)},
        max_abs_e_after=out_e_after, max_abs_u_demand=out_u,
        max_abs_u_demand_after=out_u_after,
        max_abs_u=np.minimum(out_u, _limits(ppc, plant, m)),
        max_abs_u_after=np.minimum(out_u_after, _limits(ppc, plant, m)),
        stopped_at=out_stop, diverged=out_div, x_final=out_x,
        max_true_ratio=(out_true if noise is not None
                        else np.column_stack((out_ratio[_Q], out_ratio[_THK]))),
        t_converged=job['t_converged'], t_voltage=job['t_voltage'],
        envelope_t=np.array([stamp_s(i, rate) for i in range(steps)]) if env_names else None,
        envelope=env,
        trace_t=(np.array([stamp_s(i, rate) for i in range(0, steps, every)])
                 if tr_names else None),
        trace=tr if tr_names else {},
        trace_runs=ids[tr_pos] if tr_names else None)
    return res


def _limits(ppc, plant, m):
    lim = np.minimum(np.broadcast_to(np.asarray(ppc.voltage_limit, float), (m,)),
                     np.broadcast_to(np.asarray(plant.voltage_limit, float), (m,)))
    return lim[:, None]


def _step_isolating(X, U, dt, plant, substeps):
    """rk4_step row by row after a non-finite result: (new X with bad rows frozen, bad)."""
    out = X.copy()
    bad = np.zeros(len(X), dtype=bool)
    for i in range(len(X)):
        try:
            out[i] = model.rk4_step(X[i:i + 1], U[i:i + 1], dt, subset_plant(plant, [i]),
                                    substeps)[0]
        except model.NonFiniteStateError:
            bad[i] = True
    return out, bad


# --- helpers for the CLIs ------------------------------------------------------------------------
def load_ppc(path):
    return PPCParams.from_yaml(path)


def write_ppc_yaml(params, path, header=''):
    """A ROS params file in the format of config/ppc_paper.yaml (floats, vsj_ppc section)."""
    flat = params.to_flat_dict()
    lines = [f'# {line}' if line else '#' for line in header.strip('\n').split('\n')] \
        if header else []
    lines += ['vsj_ppc:', '  ros__parameters:']
    for loop in PPC_LOOPS:
        lines.append(f'    {loop}:')
        for f in law.LOOP_FIELDS:
            lines.append(f'      {f}: {_yaml_float(flat[f"{loop}.{f}"])}')
    lines.append(f'    funnel_init: {flat["funnel_init"]}')
    lines.append(f'    on_violation: {flat["on_violation"]}')
    lines.append(f'    voltage_limit: {_yaml_float(flat["voltage_limit"])}')
    lines.append('    state_timeout: 0.1')
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write('\n'.join(lines) + '\n')


def _yaml_float(v):
    text = repr(float(v))
    return text if ('.' in text or 'e' in text or 'inf' in text or 'nan' in text) else text + '.0'


def json_safe(obj):
    """obj with every non-finite float replaced by None (strict JSON)."""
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
    import platform
    cpu = platform.processor() or ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'numpy': np.__version__}


# --- benchmark --------------------------------------------------------------------------------------
def benchmark(n_list=(100, 1000, 10000), rate_hz=1000.0, duration=10.0, config=None,
              spread=0.2, workers=(1,), seed=0, out=None):
    """Wall time of N closed loops x duration at rate_hz (Monte Carlo plants of +-spread, the
    controller of `config` or the paper's). Prints a table; returns the rows."""
    ppc = load_ppc(config) if config else PPCParams.paper()
    rows = []
    print(f'# {duration:g} s at {rate_hz:g} Hz, controller {config or "paper"}, plants +-{spread}'
          f'; {machine_info()}')
    print(f'{"N":>7} {"workers":>7} {"wall [s]":>9} {"us/step":>9} {"ns/loop-step":>13} '
          f'{"held":>6}')
    for n in n_list:
        plants, _ = perturbed_plants(n, spread, seed)
        for w in workers:
            res = simulate(ppc, plants, 'paper', rate_hz=rate_hz, duration=duration, workers=w)
            steps = res.steps
            row = {'n': n, 'workers': w, 'wall_s': res.wall_time_s,
                   'us_per_step': res.wall_time_s / steps * 1e6,
                   'ns_per_loop_step': res.wall_time_s / steps / n * 1e9,
                   'held_fraction': float(np.mean(res.ok))}
            rows.append(row)
            print(f'{n:>7} {w:>7} {row["wall_s"]:>9.2f} {row["us_per_step"]:>9.0f} '
                  f'{row["ns_per_loop_step"]:>13.0f} {row["held_fraction"]:>6.2f}', flush=True)
    if out:
        with open(out, 'w', encoding='utf-8') as fh:
            json.dump({'machine': machine_info(), 'rate_hz': rate_hz, 'duration_s': duration,
                       'config': config, 'rows': rows}, fh, indent=2)
    return rows


def main(args=None):
    ap = argparse.ArgumentParser(description='Batch closed-loop simulator benchmark.')
    ap.add_argument('--bench', action='store_true', help='print the speed table')
    ap.add_argument('--n', default='100,1000,10000')
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--config', default=None)
    ap.add_argument('--workers', default='1')
    ap.add_argument('--out', default=None)
    a = ap.parse_args(args)
    benchmark([int(v) for v in a.n.split(',')], a.rate, a.duration, a.config,
              workers=[int(v) for v in a.workers.split(',')], out=a.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())

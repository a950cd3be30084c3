"""Scenarios of the studies: the family of references, and x(0) per run.

A `References` family holds one reference per run (fields float or (N,)); calling it at a
time t [s] gives (q_d, theta_k_d) [rad] for every run. `reference_family` is the set used
for tuning and verification; `scenario_states` gives each member's x(0); `cross` pairs
members with plants. `TrajectoryReference` is a trajectory as the controller follows it
(vsj_ppc_ros.reference.Trajectory: a CSV file, a recorded message) as the reference of
every run. `ArmReference` is the reference of a batch of arms, one per joint
(`PAPER_ARM_REFERENCE` the default).
"""
from dataclasses import dataclass

import numpy as np

from vsj_ppc_ros.profiles import (PAPER_Q_AMPLITUDE, PAPER_Q_OFFSET,
                                  PAPER_THETA_K_BASE, PAPER_THETA_K_STEP,
                                  paper_joint2_reference, paper_reference, paper_steps,
                                  smoothstep5)
from vsj_ppc_ros.reference import Trajectory
from vsj_sim_ros import model
from vsj_sim_ros.model import PAPER_INITIAL_STATE
from vsj_studies.plants import arms_of_rows, broadcast_plant, nominal, subset_plant
from vsj_studies.runs import per_run, take

_P0 = paper_steps(0.0)


@dataclass(frozen=True)
class References:
    """A family of references, one per run (fields float or (N,)):

        q_d(t)       = q_off + q_amp sin(q_freq t + q_phase)
                       + (q_start - q_off) (1 - S(t / q_ramp))                  [rad]
        theta_k_d(t) = g(t) + (tk_start - g(0)) (1 - S(t / tk_ramp))            [rad]
        g(t)         = tk_off + tk_amp sin(tk_freq t + tk_phase) + tk_step P(t)

    S = profiles.smoothstep5 (10 s^3 - 15 s^4 + 6 s^5 on [0, 1], 1 after): a C2 move from the
    start pose to the member's own trajectory in q_ramp / tk_ramp seconds (no move if the
    ramp time is 0). P = profiles.paper_steps, the paper's smoothed step pattern (values in
    [-1, 0], sigma_i of Section IV). The paper's reference is q_off = 1, q_amp = 0.1745,
    q_freq = 1, tk_off = 2.3, tk_step = 0.15 (the rest 0): `References.paper()`; it equals
    profiles.paper_reference to rounding.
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
        return References(**{f: take(getattr(self, f), idx) for f in self.FIELDS})

    def __call__(self, t):
        """(q_d, theta_k_d) [rad] at time t [s] (a float): floats or (N,) arrays."""
        q = self.q_off + self.q_amp * np.sin(self.q_freq * t + self.q_phase)
        if np.any(self.q_ramp):
            s = t / np.maximum(self.q_ramp, 1e-9)
            q = q + (self.q_start - self.q_off) * (1.0 - smoothstep5(s))
        tk = self.tk_off + self.tk_step * paper_steps(t)
        if np.any(self.tk_amp):
            tk = tk + self.tk_amp * np.sin(self.tk_freq * t + self.tk_phase)
        if np.any(self.tk_ramp):
            s = t / np.maximum(self.tk_ramp, 1e-9)
            g0 = self.tk_off + self.tk_step * _P0 + self.tk_amp * np.sin(self.tk_phase)
            w = np.where(np.asarray(self.tk_ramp) > 0.0, 1.0 - smoothstep5(s), 0.0)
            tk = tk + (self.tk_start - g0) * w
        return q, tk

    def sample(self, t):
        """(q_d, theta_k_d) at times t (M,) -> two (M, N) arrays (plots, feasibility checks)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        cols = [self(float(tt)) for tt in t]
        q = np.array([per_run(c[0], self.n) for c in cols])
        tk = np.array([per_run(c[1], self.n) for c in cols])
        return q, tk

    def describe(self, i):
        return {f: float(per_run(getattr(self, f), self.n)[i]) for f in self.FIELDS}

    @classmethod
    def concat(cls, refs):
        n = [r.n for r in refs]
        return cls(**{f: np.concatenate([per_run(getattr(r, f), k)
                                         for r, k in zip(refs, n)]) for f in cls.FIELDS})

    def tile(self, reps):
        """Each member repeated `reps` times consecutively (member i -> runs i*reps..)."""
        return References(**{f: np.repeat(per_run(getattr(self, f), self.n), reps)
                             for f in self.FIELDS})

    def repeat(self, reps):
        """The whole family repeated `reps` times (member i -> runs i, i + n, ...)."""
        return References(**{f: np.tile(per_run(getattr(self, f), self.n), reps)
                             for f in self.FIELDS})


# Members of the link grid on which the paper's gains, at 10 kHz without voltage limit
# (quasi-continuous time), break a funnel: outside the working range of the design as
# printed (measured with this code, docs/studies.md), so left out of the family.
_PAPER_10KHZ_FAILS = {(1.2, 0.1745, 0.5), (1.2, 0.3, 0.5), (1.2, 0.3, 1.0), (1.2, 0.3, 2.0)}
RAMP_S = 2.0      # [s] move from the start pose q = 1 to a member's offset


def reference_family(kind='standard'):
    """The family of references for tuning and verification (docs/findings.md#gains-and-references).

    Every member starts where the paper's scenario starts (q_d(0) = 1 rad, theta_k_d(0) =
    the paper's 2.15042 rad; x(0) = the paper's, `scenario_states`), so the activation
    transient is the paper's, and moves smoothly (`References.q_ramp`, `tk_ramp` = 2 s) to
    its own operating range:

    'standard' (48 members), the paper's reference first:
      * link: q_d = q_off + A sin(w t) with q_off in {0.6, 0.8, 1.0, 1.2} rad (gravity
        torque 56..93 % of m g l_c), A in {0.1, 0.1745, 0.3} rad, w in {0.5, 1, 2} rad/s
        (peak speed up to 0.6 rad/s, 3.4 x the paper's), and q_off = 0.4 with A = 0.1;
        theta_k_d the paper's step pattern (2.15..2.3 rad, 170..595 Nm/rad);
      * stiffness, with the paper's q_d: sweeps theta_k_d = 2.15 + 0.15 sin(w t), w in {0.5,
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


def initial_states(reference, plant=model.TABLE_I, kind='paper'):
    """x(0) per run: 'paper' = Section IV's x(0); 'equilibrium' = at rest at the gravity
    equilibrium of the nominal plant at (q_d(0), theta_k_d(0)) (what a joint holding its
    first reference point looks like; the controller is not told the plant)."""
    if kind == 'paper':
        return np.asarray(PAPER_INITIAL_STATE, dtype=float)
    q0, tk0 = as_callable_reference(reference)(0.0)
    x, _ = model.gravity_equilibrium(np.asarray(q0, float), np.asarray(tk0, float),
                                     nominal(plant))
    return x


def is_paper_member(refs):
    """(N,) bool: members of a References family that are the paper's reference."""
    paper = References.paper()
    same = np.ones(refs.n, dtype=bool)
    for f in References.FIELDS:
        if f in ('q_ramp', 'tk_start', 'tk_ramp'):
            continue                 # checked below
        same &= per_run(getattr(refs, f), refs.n) == float(getattr(paper, f))
    same &= per_run(refs.tk_ramp, refs.n) == 0.0
    return same


def scenario_states(refs, plant=model.TABLE_I, kind='paper-like'):
    """x(0) per member of a References family, or of another batch reference with `n`
    members (a `TrajectoryReference` or a Trajectory: one).

    'paper-like' (default): the paper's x(0) for the paper's reference (a member of a
    References family); for the others the paper's link deflection at q_d(0),
    theta_k(0) = theta_k_d(0), at rest: (q_d(0), 0, q_d(0) + 0.0248, 0, theta_k_d(0), 0).
    With the family's members all starting at q_d(0) = 1 (q_start = 1, a smooth move to
    their offset), the activation transient of the link chain is the paper's for every
    member. 'equilibrium': at rest at the gravity equilibrium of the nominal plant at
    (q_d(0), theta_k_d(0)). Returns (n, 6) [rad, rad/s].
    """
    reference = as_callable_reference(refs)
    n = getattr(reference, 'n', 1)
    q0, tk0 = reference(0.0)
    q0 = per_run(q0, n)
    tk0 = per_run(tk0, n)
    if kind == 'equilibrium':
        x = np.atleast_2d(initial_states(reference, plant, 'equilibrium'))
        x = np.broadcast_to(x, (n, 6)).copy()
    else:
        dz = np.zeros(n)
        deflection = PAPER_INITIAL_STATE[2] - PAPER_INITIAL_STATE[0]      # [rad]
        x = np.stack([q0, dz, q0 + deflection, dz, tk0, dz], axis=1)
    if isinstance(reference, References):
        x[is_paper_member(reference)] = PAPER_INITIAL_STATE
    return x


def cross(refs, plants, n_plants):
    """All (reference, plant) pairs, reference-major: run i*n_plants + j = member i, plant j.

    Returns (References (R*P,), VSAParams (R*P,), x0 (R*P, 6)); x0 from `scenario_states`
    with the nominal plant (the same start whatever the perturbed plant is); for a set of
    `random_refs` references, at rest on each run's own plant (`start_states`).
    """
    r = refs.tile(n_plants)
    idx = np.tile(np.arange(n_plants), refs.n)
    p = subset_plant(broadcast_plant(plants, n_plants), idx)
    return r, p, start_states(r, p)


def start_states(refs, plants):
    """x(0) of runs (refs, plants) paired one to one: a random_refs set or a trajectory at
    rest on each run's plant (their `initial_states`), a family by `scenario_states`."""
    if hasattr(refs, 'initial_states'):
        return refs.initial_states(plants)
    return scenario_states(refs)


class TrajectoryReference:
    """A Trajectory (vsj_ppc_ros.reference) as the reference of every run of a batch.

    Batch time t [s] is time since the trajectory's start, as for a reference stamped 0 that
    the controller takes at its activation: (q_d, theta_k_d) = trajectory.sample(t) [rad],
    the C1 Hermite interpolant the node follows (the first point held before its time, the
    last after it). One member (`n` = 1) common to every run: `subset` returns itself, so
    a batch splits it into shards.
    """

    n = 1

    def __init__(self, trajectory):
        # A copy started at 0 (a Trajectory read from a file or a message starts on receipt,
        # start_s NaN), with its own sampling cursor.
        self.trajectory = Trajectory(0.0, trajectory.times, trajectory.positions,
                                     trajectory.velocities)

    def __call__(self, t):
        """(q_d, theta_k_d) [rad] at batch time t [s] (a float): two floats."""
        return self.trajectory.sample(float(t))

    def subset(self, idx):
        return self

    def initial_states(self, plant=model.TABLE_I):
        """x(0) (N, 6) of a joint at rest holding the first point: the gravity equilibrium
        (model.gravity_equilibrium) of `plant` (fields float or (N,)) there."""
        q0, tk0 = self(0.0)
        n = max([np.size(getattr(plant, f)) for f in model.PARAM_SPECS])
        x, _ = model.gravity_equilibrium(np.full(n, q0), np.full(n, tk0), plant)
        return x


class ArmReference:
    """The reference of a batch of arms: one callable t -> (q_d, theta_k_d) [rad] per joint.

    Each joint's callable returns floats (common to every arm) or (B,) arrays (one per arm,
    e.g. a `References` family, which `subset` splits); the call returns (N B,) arrays in
    joint-row order, row N b + j joint j + 1 of arm b (the rows of `batch.simulate` with an
    arm.ArmParams plant). `arms` = B (default: the joints' own size; a reference common to
    every arm is widened to a batch's B by `for_arms`, as `batch.simulate` does).
    """

    def __init__(self, joints, arms=None):
        self.joints = tuple(joints)
        own = max(np.size(v) for f in self.joints for v in f(0.0))
        self.arms = own if arms is None else int(arms)
        if own not in (1, self.arms):
            raise ValueError(f'ArmReference: joint references of {own} arms for {self.arms}')
        self.common = own == 1

    @property
    def n(self):
        """Joint rows, N B."""
        return len(self.joints) * self.arms

    def __call__(self, t):
        k = len(self.joints)
        q, tk = np.empty(self.n), np.empty(self.n)
        for j, f in enumerate(self.joints):
            q[j::k], tk[j::k] = f(t)
        return q, tk

    def for_arms(self, arms):
        """The same reference for a batch of `arms` arms (one common to every arm only)."""
        return self if arms == self.arms else ArmReference(self.joints, arms)

    def subset(self, idx):
        """The reference of the joint rows idx (whole arms), None if a joint's cannot be split."""
        arms = arms_of_rows(idx, len(self.joints))
        joints = [f if self.common else subset_reference(f, arms) for f in self.joints]
        return None if any(f is None for f in joints) else ArmReference(joints, len(arms))


# The default reference of a batch of arms: joint 1 the paper's (profiles.paper_reference),
# joint 2 `paper_joint2_reference` (both of vsj_ppc_ros.profiles, ARM_PROFILES); both start at arm.ARM_INITIAL_STATE's q = (1.0, 0.5).
PAPER_ARM_REFERENCE = ArmReference((paper_reference, paper_joint2_reference))


def as_callable_reference(reference):
    """'paper' or None -> profiles.paper_reference; a Trajectory -> TrajectoryReference;
    anything else as given."""
    if reference is None or (isinstance(reference, str) and reference == 'paper'):
        return paper_reference
    if isinstance(reference, Trajectory):
        return TrajectoryReference(reference)
    return reference


def subset_reference(reference, idx):
    """The reference of the runs idx, or None when it cannot be split.

    A family with `subset` gives its members idx (itself when it has one member); a callable
    whose value at t = 0 is a pair of floats is common to every run and is kept; any other
    callable (one returning (N,) arrays without `subset`) cannot be split.
    """
    if hasattr(reference, 'subset'):
        return reference if getattr(reference, 'n', None) == 1 else reference.subset(idx)
    q_d, theta_k_d = reference(0.0)
    return reference if np.size(q_d) == 1 and np.size(theta_k_d) == 1 else None

"""The reference envelope: the class of references a gain set is for. ROS-free, model-free.

A config states the references it was verified for as bounds on the desired outputs and
their first two derivatives (`ENVELOPE_SPECS`, parameters `reference_envelope.*`; with N
joints each joint's own, `joint_<i>.reference_envelope.*`, the policy shared):

    q_d       in q_range              [rad]      |dq_d/dt|       <= dq_max        [rad/s]
    |d2q_d/dt2| <= ddq_max             [rad/s^2]
    theta_kd  in theta_k_range        [rad]      |dtheta_kd/dt|  <= dtheta_k_max  [rad/s]
    |d2theta_kd/dt2| <= ddtheta_k_max  [rad/s^2]

Start condition: a reference is for the envelope from where the joint's outputs are; one
that starts elsewhere is entered by the controller's blend (`reference_blend_rate`, which
the node's cross-check keeps within dq_max, dtheta_k_max).

`check_points` judges what the controller will follow: the C1 cubic Hermite interpolant of
a trajectory's points (`reference.Trajectory`), exactly -- positions and velocities at the
points and at their extremes between points, accelerations at both ends of every segment
(a cubic's second derivative is linear, so its extremes are there). Before the first point
and after the last the trajectory is held (a setpoint), which is not judged here.

The defaults are the envelope `config/ppc_1khz.yaml` states (every shipped config states
them); the paper's reference (Section IV) sampled at 1 ms is inside it (tests/test_envelope.py).
"""
from dataclasses import dataclass, replace

import numpy as np

from vsj_msgs_py.contract import THETA_K_MAX, THETA_K_MIN
from vsj_msgs_py.spec import ParamSpec

PREFIX = 'reference_envelope.'
ENVELOPE_POLICIES = ('refuse', 'warn', 'off')
# A bound counts as exceeded beyond this fraction of it (of the width for a range): the
# rounding of the extremes' arithmetic, so that a reference on a bound is inside.
REL_TOL = 1e-9

# bound -> (default, unit, what it bounds)
_BOUNDS = {
    'q_range': ([0.4, 1.5], 'rad', 'q_d must lie in [min, max]'),
    'dq_max': (0.5, 'rad/s', 'bound of |dq_d/dt|'),
    'ddq_max': (1.5, 'rad/s^2', 'bound of |d2q_d/dt2|'),
    'theta_k_range': ([2.1, 2.3], 'rad', 'theta_kd must lie in [min, max]'),
    'dtheta_k_max': (0.8, 'rad/s', 'bound of |dtheta_kd/dt|'),
    'ddtheta_k_max': (6.0, 'rad/s^2', 'bound of |d2theta_kd/dt2|'),
}
BOUNDS = tuple(_BOUNDS)


def _spec(name):
    default, unit, doc = _BOUNDS[name]
    if isinstance(default, list):
        lo, hi = (THETA_K_MIN, THETA_K_MAX) if name == 'theta_k_range' else (-10.0, 10.0)
        return ParamSpec(PREFIX + name, default, f'reference envelope: {doc}', unit, lo=lo,
                         hi=hi, length=2)
    return ParamSpec(PREFIX + name, float(default), f'reference envelope: {doc}', unit,
                     lo=0.0, lo_open=True)


BOUND_SPECS = tuple(_spec(name) for name in BOUNDS)
POLICY_SPEC = ParamSpec('reference_envelope_policy', 'refuse', 'a reference outside the '
                        'envelope: refuse it (one line naming the bound, the value and the '
                        'time), take it with a warning, or do not check',
                        choices=ENVELOPE_POLICIES)
ENVELOPE_SPECS = BOUND_SPECS + (POLICY_SPEC,)


@dataclass(frozen=True)
class Violation:
    """Where `bound` is exceeded first among the judged instants (the points, and the
    interpolant's extremes between them): the value there, its limit, time [s] from start."""

    bound: str
    value: float
    limit: object
    t: float
    unit: str

    def text(self, joint=''):
        """One line naming the bound, the value and the time; `joint`: the prefix of the
        joint whose envelope it is among N (`joint_<i>.`), for the bound's parameter name."""
        what = {'q_range': 'q_d', 'theta_k_range': 'theta_kd', 'dq_max': '|dq_d/dt|',
                'ddq_max': '|d2q_d/dt2|', 'dtheta_k_max': '|dtheta_kd/dt|',
                'ddtheta_k_max': '|d2theta_kd/dt2|'}[self.bound]
        if isinstance(self.limit, (list, tuple)):
            lim = (f'outside {joint}{PREFIX}{self.bound} = [{self.limit[0]:g}, '
                   f'{self.limit[1]:g}]')
        else:
            lim = f'> {joint}{PREFIX}{self.bound} = {self.limit:g}'
        return (f'reference outside the envelope: {what} = {self.value:.6g} {self.unit} at '
                f't = {self.t:.4f} s {lim} {self.unit}')


@dataclass(frozen=True)
class Envelope:
    """Bounds of the references a config is for (module docstring); defaults: _BOUNDS."""

    q_range: tuple = tuple(_BOUNDS['q_range'][0])                  # [rad]
    dq_max: float = _BOUNDS['dq_max'][0]                           # [rad/s]
    ddq_max: float = _BOUNDS['ddq_max'][0]                         # [rad/s^2]
    theta_k_range: tuple = tuple(_BOUNDS['theta_k_range'][0])      # [rad]
    dtheta_k_max: float = _BOUNDS['dtheta_k_max'][0]               # [rad/s]
    ddtheta_k_max: float = _BOUNDS['ddtheta_k_max'][0]             # [rad/s^2]

    def __post_init__(self):
        for name in BOUNDS:
            value = getattr(self, name)
            ranged = name.endswith('range')
            try:        # judged as given (a bool or text is refused, not converted)
                bad = _spec(name).check(list(value) if ranged else value)
            except TypeError:               # a number where a range belongs
                bad = f'parameter {PREFIX}{name} = {value!r} refused: allowed ' \
                      f'{_spec(name).allowed()}'
            if bad:
                raise ValueError(bad)
            value = tuple(float(v) for v in value) if ranged else float(value)
            object.__setattr__(self, name, value)
            if ranged and not value[0] < value[1]:
                raise ValueError(f'parameter {PREFIX}{name} = {list(value)!r} refused: need '
                                 'min < max')

    @classmethod
    def from_params(cls, values, joint=''):
        """From {name: value} with the `reference_envelope.*` names (missing: default);
        `joint`: the prefix of one joint's envelope among N (`joint_<i>.`, schema.joint_prefix),
        which a refusal's parameter name then carries."""
        try:
            return cls(**{n: values.get(joint + PREFIX + n, getattr(cls, n)) for n in BOUNDS})
        except ValueError as exc:
            if not joint:
                raise
            raise ValueError(str(exc).replace(f'parameter {PREFIX}',
                                              f'parameter {joint}{PREFIX}')) from None

    def params(self, joint=''):
        """{`reference_envelope.<bound>`: value} (lists for the ranges), for a params file;
        `joint` as for from_params."""
        return {joint + PREFIX + n: (list(v) if isinstance(v, tuple) else v)
                for n, v in ((n, getattr(self, n)) for n in BOUNDS)}

    def scaled(self, **factors):
        """A copy with bounds multiplied (`dq_max=1.5`) or replaced (`q_range=(0.4, 1.6)`)."""
        return replace(self, **{name: f if name.endswith('range')
                                else getattr(self, name) * float(f)
                                for name, f in factors.items()})

    def check_points(self, times, positions, velocities):
        """Violations of the Hermite interpolant of points (K,), (K, 2), (K, 2) [s, rad,
        rad/s]: a list of `Violation`, the first in time of each bound, sorted by time."""
        return check_points(self, times, positions, velocities)

    def check_trajectory(self, traj):
        """Violations of a `reference.Trajectory` (its points and slopes)."""
        return check_points(self, traj.times, traj.positions, traj.velocities)


def _segment_extremes(t, p, m):
    """Per segment of the cubic Hermite interpolant of (t, p, m) (K,): accelerations at its
    two ends (K-1,) x 2, the velocity at its interior extreme (or NaN), and the positions
    at its interior extremes (two candidates, NaN where none) with their times."""
    h = np.diff(t)
    delta = np.diff(p) / h
    m0, m1 = m[:-1], m[1:]
    a0 = (6.0 * delta - 4.0 * m0 - 2.0 * m1) / h              # p'' at the segment's start
    a1 = (-6.0 * delta + 2.0 * m0 + 4.0 * m1) / h             # ... and end
    with np.errstate(divide='ignore', invalid='ignore'):
        # v(tau) = m0 + a0 tau + c tau^2, c = (a1 - a0) / (2 h): extreme where p'' = 0.
        c = (a1 - a0) / (2.0 * h)
        tau_v = np.where(a0 * a1 < 0.0, a0 / (a0 - a1) * h, np.nan)
        v_ext = m0 + a0 * tau_v + c * tau_v * tau_v
        # Positions' interior extremes: roots of v(tau) = 0 in (0, h), in the form without
        # cancellation (w = -(a0 + sign(a0) sqrt(disc))/2, roots m0/w and w/c), which also
        # gives the root of the linear case c = 0.
        disc = a0 * a0 - 4.0 * c * m0
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        w = -0.5 * (a0 + np.copysign(root, a0))
        r1 = m0 / w
        r2 = w / c
    taus = []
    for r in (r1, r2):
        taus.append(np.where((r > 0.0) & (r < h), r, np.nan))
    pos = [p[:-1] + m0 * r + 0.5 * a0 * r * r + (a1 - a0) * r ** 3 / (6.0 * h) for r in taus]
    return a0, a1, v_ext, tau_v, pos, taus


def check_points(env, times, positions, velocities):
    """Envelope.check_points (module docstring)."""
    t = np.asarray(times, dtype=float).reshape(-1)
    pos = np.asarray(positions, dtype=float).reshape(len(t), 2)
    vel = np.asarray(velocities, dtype=float).reshape(len(t), 2)
    found = []
    for col, (rng, vmax, amax) in enumerate((('q_range', 'dq_max', 'ddq_max'),
                                             ('theta_k_range', 'dtheta_k_max',
                                              'ddtheta_k_max'))):
        p, m = pos[:, col], vel[:, col]
        lo, hi = getattr(env, rng)
        # (times, values) of the candidates per bound
        cand_p = [(t, p)]
        cand_v, cand_a = [], []     # a single point is a setpoint: its velocity is not used
        if len(t) > 1:
            a0, a1, v_ext, tau_v, pos_ext, taus = _segment_extremes(t, p, m)
            cand_a = [(t[:-1], np.abs(a0)), (t[1:], np.abs(a1))]
            cand_v = [(t, np.abs(m)), (t[:-1] + tau_v, np.abs(v_ext))]
            cand_p += [(t[:-1] + tau, pe) for tau, pe in zip(taus, pos_ext)]
        slack = REL_TOL * (hi - lo)
        v = _first(cand_p, lambda x: (x < lo - slack) | (x > hi + slack))
        if v is not None:
            found.append(Violation(rng, v[1], (lo, hi), v[0], 'rad'))
        for name, cands, unit in ((vmax, cand_v, 'rad/s'), (amax, cand_a, 'rad/s^2')):
            lim = getattr(env, name)
            v = _first(cands, lambda x, lim=lim: x > lim * (1.0 + REL_TOL))
            if v is not None:
                found.append(Violation(name, v[1], lim, v[0], unit))
    return sorted(found, key=lambda v: v.t)


def _first(cands, bad):
    """(time, value) of the earliest candidate for which bad(value), or None."""
    best = None
    for tt, vv in cands:
        with np.errstate(invalid='ignore'):
            mask = bad(vv) & np.isfinite(vv)
        if np.any(mask):
            k = int(np.argmax(mask))
            if best is None or tt[k] < best[0]:
                best = (float(tt[k]), float(vv[k]))
    return best

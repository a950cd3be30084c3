"""Prescribed performance control law of Psomopoulou, Doulgeri, Rovithakis, Tsagarakis.

ROS-free and model-free: the law sees only the state x = (q, dq, theta, dtheta, theta_k,
dtheta_k) [rad, rad/s], the reference (q_d, theta_kd) [rad] and the time [s]. It imports
nothing from the plant model.

Equations (numbers of ../../../shared/paper/psomopoulou-ppc-vsj.md):

    rho_i(t)  = (rho_i0 - rho_i,inf) exp(-l_i t) + rho_i,inf                       (2)
    x_i       = e_i / rho_i,   eps_i = T_i(x_i)                                   (3), (13)
    T_i(x)    = a_i ln((M_i + x)/(1 - x))  on (-M_i, 1)   if e_i(t0) >= 0          (5)
              = a_i ln((1 + x)/(M_i - x))  on (-1, M_i)   if e_i(t0) <  0
    varthetaT_i = (1/rho_i) dT_i/dx > 0                                            (14)
    s_i       = -kappa_i (varthetaT_i + 1/varthetaT_i) eps_i                    (15)-(20)

Both branches of (5) are T(x) = a ln((x - lo)/(hi - x)) on the band (lo, hi) = (-M, 1) or
(-1, M); hence dT/dx = a (hi - lo) / ((x - lo)(hi - x)) and
T^-1(eps) = lo + (hi - lo) / (1 + exp(-eps/a)).

Cascade (Fig. 4), loop k regulating state component k, in the order of PPC_LOOPS:

    e_q      = q        - q_d       -> v_q       (18)
    e_vq     = dq       - v_q       -> theta_r   (17)
    e_theta  = theta    - theta_r   -> v_theta   (16)
    e_vtheta = dtheta   - v_theta   -> u_m       (15)
    e_thetak = theta_k  - theta_kd  -> v_thetak  (20)
    e_vk     = dtheta_k - v_thetak  -> u_k       (19)

(the paper's definition list writes e_vk = theta_k - v_thetak; eq (32) shows it is the
velocity dtheta_k). Voltages are saturated at +-voltage_limit [V].

Activation at t0 (`PPC.activate`): the sign of each e_i(t0) selects T_i (branch +1 for
e_i(t0) >= 0, band (lo, hi) = (-M_i, 1); branch -1, band (-1, M_i)). Loop by loop in cascade
order (the output of loop i feeds the error of loop i + 1) rho_i(t0) is chosen by
`funnel_init`:

    'neutral' (default): start each loop at the neutral point of its band, where T_i = 0.
        T(x) = a ln((x - lo)/(hi - x)) = 0  at  x_n = (lo + hi)/2 = branch (1 - M_i)/2,
        so rho_i(t0) = e_i(t0) / x_n = 2 |e_i(t0)| / (1 - M_i), which gives eps_i(t0) = 0
        and a zero control signal of that loop at t0. It is taken where it is attainable:
        M_i < 1, e_i(t0) != 0 and rho_i(t0) > rho_i,inf (a performance function (2) must
        decrease towards rho_i,inf). e_i(t0)/rho_i(t0) = x_n lies strictly inside the band.
        Where it is not attainable (M_i = 1: only e_i = 0 is neutral, whatever rho;
        2 |e_i(t0)| / (1 - M_i) <= rho_i,inf; e_i(t0) = 0 with 0 < M_i < 1) the loop is
        started as by 'widen'. At the paper's x(0) the theta loop (M = 0, e = 1.0248 rad)
        gets rho_theta(t0) = 2.0496 instead of 2, so v_theta(t0) = 0, e_vtheta(t0) = 0 and
        no loop is widened (NOTES item 7).
    'widen': keep the configured rho_i0 where e_i(t0) lies strictly inside its funnel (1);
        otherwise raise it to rho_i0 = |e_i(t0)| / (1 - widen_margin_i), so that
        e_i(t0)/rho_i0 = +-(1 - widen_margin_i).
    'strict': keep the configured rho_i0 and refuse the activation (FunnelInitError naming
        the loop and the numbers) if some e_i(t0) is outside.

rho_i(t0) applies to this activation only. M_i = 0 with e_i(t0) = 0 has no finite T_i
(Section II) and is always refused.

widen_margin_i = 0.1 (default, per loop): a widened loop starts at x0 = +-0.9, which keeps
the initial transformed error and gain moderate for a symmetric band (M = 1:
eps0 = a ln 19 = 2.94 a, dT/dx = 10.5 a, versus 5.3 a and 100 a at x0 = 0.99), yet widens
the funnel by only 11 % over the smallest funnel that contains e_i(t0). For M < 1 the band
is one-sided and x0 = 0.9 lies further from its neutral point (1 - M)/2 (M = 0:
eps0 = a ln 9 = 2.20 a, dT/dx = 11.1 a), which is why 'neutral' is preferred where it is
attainable.

Re-arming (on_violation='rearm', and the node's re-arm after stale or discontinuous states)
uses the same rule: 'neutral' re-arms neutral, 'widen' and 'strict' re-arm widened.

Runtime violations (e_i/rho_i outside the open band of (1)): T_i is evaluated on x_i
clamped into [lo + m W, hi - m W], W = hi - lo = 1 + M, m = violation_margin (default
1e-3). The clamp is applied at every step, so eps and varthetaT are bounded whatever the
state: |eps_i| <= a_i ln((1 - m)/m) (6.91 a_i for m = 1e-3) and
varthetaT_i <= a_i / (rho_i W m (1 - m)) (1001 a_i / (rho_i W)); for the paper's v_theta
loop (a = 12, W = 2, rho >= 7) that is |eps| <= 82.9, varthetaT <= 858. Inside the band
but within m W of its edge the clamp saturates eps without a violation flag (that sliver
is 0.1 % of the band). A step whose unclamped ratio is outside the band is flagged
(`violated_<loop>` = 1), counted and logged, and `on_violation` applies:

    'continue'     keep controlling with the clamped value;
    'zero_output'  output 0 V from that step on, latched until the next `activate`
                   (signals and violation counts keep being computed);
    'rearm'        re-activate from the current state at that step (t0 = t, funnels
                   chosen as at activation; 'strict' re-arms widened) and output what the
                   re-armed law gives; the signals of that step are the re-armed ones
                   with the violated flags of the violation. If re-activation is
                   impossible (M_i = 0 with e_i = 0 exactly) that step falls back to
                   'continue'.

Violation counts (`violations`, `violations_total`) and the event log run over the life of
the PPC object: neither activation nor re-arming resets them.

The equations are written once on components and evaluated with scalar (`math`) or array
(`numpy`) operations, as in vsj_sim_ros.model: `PPC(params)` runs a float fast path for
one joint, `PPC(params, n=N)` the vectorized path for N joints; both run the same code.
"""
import math
from collections import deque, namedtuple
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_LABELS, STATE_DIM
from vsj_msgs_py.spec import load_params_file, write_params_file
from vsj_ppc_ros import schema
from vsj_ppc_ros.schema import LOOP_FIELDS, PAPER_LOOPS, VIOLATION_MARGIN, WIDEN_MARGIN

LOOPS = PPC_LOOPS
EVENT_LOG_SIZE = 1000       # violation events kept (oldest dropped)
# Index of the reference component that is the setpoint of loop k; the other loops track
# the output of loop k - 1.
_REFERENCE_OF_LOOP = {0: 0, 4: 1}
_CHAINS = ((0, 1, 2, 3), (4, 5))   # link chain -> u_m, stiffness chain -> u_k


class FunnelInitError(ValueError):
    """Activation refused; the message names the loop(s) and the numbers, `.loops` lists them."""

    def __init__(self, message, loops=()):
        super().__init__(message)
        self.loops = tuple(loops)


class ViolationEvent(NamedTuple):
    """One funnel violation: loop name, tau = t - t0 [s], unclamped e/rho, system index."""

    loop: str
    tau: float
    ratio: float
    system: int


# --- parameters (their names, defaults and ranges: vsj_ppc_ros.schema) ---------------------
def _fmt(value):
    arr = np.asarray(value, dtype=float)
    return f'{float(arr):.6g}' if arr.ndim == 0 else f'{arr.min():.6g}..{arr.max():.6g}'


def _number(key, value):
    """A parameter value as float, or float array for per-system values; rejects bools/text."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise ValueError(f'parameter {key} = {value!r} must be a number')
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr


def _check(spec, value):
    """Raise ValueError naming the parameter, its value and its allowed range (schema)."""
    arr = np.asarray(_number(spec.name, value))
    if not np.all(spec.in_range(arr)):
        raise ValueError(f'parameter {spec.name} = {value!r} is out of range: allowed '
                         f'{spec.allowed()}')


@dataclass(frozen=True)
class LoopParams:
    """Performance function (2), transformation (5), gain and activation margin of one loop.

    rho_0, rho_inf: rho(0), rho(inf) [unit of e: rad or rad/s]; l [1/s]; M [-]: overshoot
    bound (1); a [-]: scale of T (5); kappa: gain of (15)-(20); widen_margin [-]: a funnel
    widened at activation starts at |e/rho| = 1 - widen_margin (module docstring). Floats,
    or (N,) arrays for N different systems. Ranges: `schema.loop_spec`.
    """

    rho_0: float
    rho_inf: float
    l: float
    M: float
    a: float
    kappa: float
    widen_margin: float = WIDEN_MARGIN

    def validate(self, loop='q'):
        """Raise ValueError naming `loop.field`, its value and the allowed range."""
        for name in LOOP_FIELDS:
            _check(schema.loop_spec(loop, name), getattr(self, name))
        if not np.all(np.asarray(self.rho_0) > np.asarray(self.rho_inf)):
            raise ValueError(f'parameter {loop}.rho_0 = {self.rho_0!r} is out of range: allowed '
                             f'{loop}.rho_0 > {loop}.rho_inf = {_fmt(self.rho_inf)} (eq 2)')
        return self


@dataclass(frozen=True)
class PPCParams:
    """All parameters of the law: one LoopParams per loop of LOOPS and the policies.

    funnel_init: 'neutral' | 'widen' | 'strict'; on_violation: 'continue' | 'zero_output' |
    'rearm'; voltage_limit [V]; violation_margin [-] (see the module docstring). Names,
    defaults and ranges: vsj_ppc_ros.schema.
    """

    loops: Mapping
    funnel_init: str = 'neutral'
    on_violation: str = 'continue'
    voltage_limit: float = 24.0
    violation_margin: float = VIOLATION_MARGIN

    def __post_init__(self):
        missing = [k for k in LOOPS if k not in self.loops]
        unknown = [k for k in self.loops if k not in LOOPS]
        if missing or unknown:
            raise ValueError(f'loops must be exactly {LOOPS}: missing {missing}, '
                             f'unknown {unknown}')
        object.__setattr__(self, 'loops', {k: self.loops[k] for k in LOOPS})
        self.validate()

    def validate(self):
        """Raise ValueError naming the offending parameter, its value and the allowed range."""
        for name, lp in self.loops.items():
            if not isinstance(lp, LoopParams):
                raise ValueError(f'loop {name} must be a LoopParams, got {lp!r}')
            lp.validate(name)
        for name in ('funnel_init', 'on_violation'):
            spec = schema.SPECS[name]
            if getattr(self, name) not in spec.choices:
                raise ValueError(f'parameter {name} = {getattr(self, name)!r} is not allowed: '
                                 f'{spec.allowed()}')
        for name in ('voltage_limit', 'violation_margin'):
            _check(schema.SPECS[name], getattr(self, name))
        return self

    @classmethod
    def paper(cls, **policies):
        """Table II and the gains of Section IV; keyword arguments set the policies."""
        loops = {k: LoopParams(*v) for k, v in PAPER_LOOPS.items()}
        return cls(loops, **policies)

    def to_flat_dict(self):
        """{'q.rho_0': ..., ..., 'funnel_init': ..., ...}: the names of the ROS parameters,
        in schema order (floats, or lists for per-system values)."""
        def plain(v):
            return v if isinstance(v, str) else (
                float(v) if np.ndim(v) == 0 else np.asarray(v, dtype=float).tolist())
        flat = {f'{name}.{f}': plain(getattr(lp, f))
                for name, lp in self.loops.items() for f in LOOP_FIELDS}
        flat.update({name: plain(getattr(self, name)) for name in
                     ('funnel_init', 'on_violation', 'voltage_limit', 'violation_margin')})
        return flat

    @classmethod
    def from_mapping(cls, mapping, base=None, ignore=schema.NODE_KEYS):
        """Parameters from the dict under `ros__parameters`.

        Loops as nested dicts ({'q': {'rho_0': 0.1, ...}}) or flat keys ('q.rho_0'), mixed
        freely; keys not given keep the value of `base` (default: the paper's). Keys in
        `ignore` (default: the node's own parameters, schema.NODE_KEYS) are skipped; any
        other unknown key raises.
        """
        flat = (cls.paper() if base is None else base).to_flat_dict()
        given = {}
        for key, value in mapping.items():
            if isinstance(value, Mapping):
                given.update({f'{key}.{f}': v for f, v in value.items()})
            else:
                given[key] = value
        for key, value in given.items():
            if key in flat:
                flat[key] = value
            elif key not in ignore:
                raise ValueError(f'unknown parameter {key!r}; known: {sorted(flat)}')
        loops = {name: LoopParams(**{f: _number(f'{name}.{f}', flat[f'{name}.{f}'])
                                     for f in LOOP_FIELDS}) for name in LOOPS}
        return cls(loops, funnel_init=flat['funnel_init'], on_violation=flat['on_violation'],
                   **{f: _number(f, flat[f]) for f in ('voltage_limit', 'violation_margin')})

    @classmethod
    def from_yaml(cls, path, node_name='vsj_ppc'):
        """Parameters from a ROS 2 params file, read as ROS reads it
        (vsj_msgs_py.spec.load_params_file: `/**` first, the node's section overrides)."""
        return cls.from_mapping(load_params_file(path, node_name))

    def to_yaml(self, path, header='', node_values=None, node_name='vsj_ppc'):
        """Write a `vsj_ppc` params file: every law parameter of `to_flat_dict`, then
        `node_values` ({name: value} of schema.NODE_SPECS, optional). `from_yaml` of the
        file gives these parameters back exactly."""
        values = dict(self.to_flat_dict())
        for key, value in (node_values or {}).items():
            if key not in schema.NODE_KEYS:
                raise ValueError(f'{key!r} is not a node parameter of {node_name}')
            values[key] = value
        write_params_file(path, node_name, values, header)


# --- the equations, written once -------------------------------------------------------------
class _ScalarOps:
    exp = staticmethod(math.exp)
    log = staticmethod(math.log)

    @staticmethod
    def clip(v, lo, hi):
        return lo if v < lo else (hi if v > hi else v)

    @staticmethod
    def outside(v, lo, hi):
        return v <= lo or v >= hi


class _ArrayOps:
    exp = staticmethod(np.exp)
    log = staticmethod(np.log)

    @staticmethod
    def clip(v, lo, hi):
        return np.minimum(np.maximum(v, lo), hi)

    @staticmethod
    def outside(v, lo, hi):
        return (v <= lo) | (v >= hi)


def _rho(tau, d, rho_inf, l, ops):
    """Performance function (2) with d = rho_0 - rho_inf, at tau = t - t0 >= 0 [s]."""
    return d * ops.exp(-l * tau) + rho_inf


def _transform(x, a, lo, hi, ops):
    """T(x) = a ln((x - lo)/(hi - x)), eq (5) for both signs of e(t0)."""
    return a * ops.log((x - lo) / (hi - x))


def _transform_dx(x, aw, lo, hi):
    """dT/dx = a (hi - lo) / ((x - lo)(hi - x)), with aw = a (hi - lo)."""
    return aw / ((x - lo) * (hi - x))


def _loop(e, tau, c, ops):
    """One loop: (2), (13), (14) and its control signal (15)-(20).

    c = (d, rho_inf, l, a, kappa, lo, hi, lo_guard, hi_guard, aw) of this activation.
    Returns (signal, rho, ratio, eps, violated): ratio = e/rho unclamped, eps evaluated on
    the ratio clamped into [lo_guard, hi_guard] (finite for any finite e).
    """
    d, rho_inf, l, a, kappa, lo, hi, lo_guard, hi_guard, aw = c
    rho = _rho(tau, d, rho_inf, l, ops)
    ratio = e / rho
    x = ops.clip(ratio, lo_guard, hi_guard)
    eps = _transform(x, a, lo, hi, ops)                          # (13)
    vt = _transform_dx(x, aw, lo, hi) / rho                      # (14)
    signal = -kappa * (vt + 1.0 / vt) * eps                      # (15)-(20)
    return signal, rho, ratio, eps, ops.outside(ratio, lo, hi)


def _cascade(x, r, tau, consts, ops, init=None):
    """The six loops in cascade order (Fig. 4) for state x (6 components), reference r (2).

    Loop k regulates x[k]; its setpoint is r[_REFERENCE_OF_LOOP[k]] or the signal of loop
    k - 1. `init(k, e_k)`, if given, returns the constants of loop k from its error (used
    at activation); otherwise consts[k] is used. Returns ([e, rho, ratio, eps] * 6 as one
    list, the 6 loop signals (v_q, theta_r, v_theta, u_m, v_thetak, u_k), 6 violated flags).
    """
    quantities = []
    signals = []
    violated = []
    signal = None
    for k in range(6):
        ref = _REFERENCE_OF_LOOP.get(k)
        e = x[k] - (signal if ref is None else r[ref])
        c = consts[k] if init is None else init(k, e)
        signal, rho, ratio, eps, bad = _loop(e, tau, c, ops)
        quantities += (e, rho, ratio, eps)
        signals.append(signal)
        violated.append(bad)
    return quantities, signals, violated


Snapshot = namedtuple('Snapshot', PPC_SIGNAL_LABELS)
Snapshot.__doc__ = """One step of the law, field by field in the order of
vsj_msgs_py.contract.PPC_SIGNAL_LABELS (the /vsj/ppc/signals layout): t [s], per loop
e_i, rho_i, ratio_i = e_i/rho_i, eps_i, the intermediate signals v_q, theta_r, v_theta,
v_theta_k, the applied u_m, u_k [V], the demands, the violated flags, the running count
and the reference (q_d, theta_k_d) [rad]."""


def _pack(tau, quantities, signals, u_m, u_k, violated, total, q_d, theta_kd):
    """Values in the order of PPC_SIGNAL_LABELS (contract labels, then the extension)."""
    return ([tau] + quantities
            + [signals[0], signals[1], signals[2], signals[4], u_m, u_k, signals[3], signals[5]]
            + violated + [total, q_d, theta_kd])


# --- public helpers on the formulas (floats or arrays) ------------------------------------------
def band(M, branch):
    """Band (lo, hi) of x = e/rho in (1), (4): (-M, 1) if branch > 0 (e(t0) >= 0), else (-1, M)."""
    M = np.asarray(M, dtype=float)
    pos = np.asarray(branch) > 0
    return np.where(pos, -M, -1.0), np.where(pos, 1.0, M)


def transform(x, a, M, branch):
    """T(x) of eq (5); branch = +1 for e(t0) >= 0, -1 for e(t0) < 0."""
    lo, hi = band(M, branch)
    return _transform(np.asarray(x, dtype=float), a, lo, hi, _ArrayOps)


def transform_dx(x, a, M, branch):
    """dT/dx of eq (5) (varthetaT of (14) is this divided by rho)."""
    lo, hi = band(M, branch)
    return _transform_dx(np.asarray(x, dtype=float), a * (hi - lo), lo, hi)


def transform_inv(eps, a, M, branch):
    """T^-1(eps) = lo + (hi - lo) / (1 + exp(-eps/a)), eq (21); overflow-free logistic."""
    lo, hi = band(M, branch)
    z = np.asarray(eps, dtype=float) / a
    ez = np.exp(-np.abs(z))
    sigmoid = np.where(z >= 0.0, 1.0 / (1.0 + ez), ez / (1.0 + ez))
    return lo + (hi - lo) * sigmoid


def performance(tau, rho_0, rho_inf, l):
    """rho(tau) of eq (2) [unit of e]."""
    return _rho(np.asarray(tau, dtype=float), rho_0 - rho_inf, rho_inf, l, _ArrayOps)


def performance_rate(tau, rho_0, rho_inf, l):
    """d rho / d tau = -l (rho_0 - rho_inf) exp(-l tau) [unit of e / s] (used in eq 44)."""
    return -l * (rho_0 - rho_inf) * np.exp(-l * np.asarray(tau, dtype=float))


# --- activation report --------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopInit:
    """Initial funnel of one loop (floats for one joint, (N,) arrays for N systems)."""

    e0: object          # e_i(t0) [rad or rad/s]
    branch: object      # +1: e_i(t0) >= 0, band (-M, 1); -1: e_i(t0) < 0, band (-1, M)
    rho_0: object       # configured rho_i(0)
    rho_0_used: object  # rho_i(0) of this activation (> rho_0 where widened)
    ratio0: object      # e_i(t0) / rho_0 with the configured rho_0
    widened: object     # bool: rho_0 raised to |e_i(t0)| / (1 - widen_margin)
    how: object = 'configured'   # 'neutral' | 'widened' | 'configured' (str or (N,) array)
    M: object = None             # overshoot bound of the loop, for the report's reasons
    rho_inf: object = None

    @property
    def neutral(self):
        """bool (or (N,) bool): rho_i(t0) placed e_i(t0) at the band's neutral point."""
        how = np.asarray(self.how)
        return bool(how == 'neutral') if how.ndim == 0 else how == 'neutral'


def _reason(li, mode):
    """Why loop `li` (one system) started where it did: the rule of the module docstring."""
    if li.how == 'neutral':
        return (f'neutral: rho_0 {li.rho_0:.6g} -> {li.rho_0_used:.6g} = 2|e|/(1 - M), '
                f'e/rho = {li.e0 / li.rho_0_used:.6g}, eps = 0')
    if li.how == 'widened':
        what = (f'widened: rho_0 {li.rho_0:.6g} -> {li.rho_0_used:.6g} = |e|/(1 - widen_margin)'
                f' (e/rho_0 = {li.ratio0:.6g} is outside the band)')
    else:
        what = f'configured rho_0 {li.rho_0:.6g}, e/rho_0 = {li.ratio0:.6g}'
    if mode != 'neutral' or li.M is None:
        return what
    if li.M == 1.0:
        why = 'neutral point is e = 0 (M = 1)' if li.e0 != 0.0 else 'at the neutral point'
    elif li.e0 == 0.0:
        why = 'e = 0 is not neutral for M < 1 and no rho moves it'
    else:
        why = (f'neutral rho = 2|e|/(1 - M) = {2 * abs(li.e0) / (1 - li.M):.6g} <= rho_inf '
               f'= {li.rho_inf:.6g}')
    return f'{what}; {why}'


@dataclass(frozen=True)
class ActivationReport:
    """What an activation did: t0 [s], per loop LoopInit, the funnel rule (`mode`) and for a
    batch re-arm the mask of the systems that took it (`applied`)."""

    t0: object
    loops: dict
    cause: str = 'activate'     # 'activate' or 'rearm'
    applied: object = True
    mode: str = 'neutral'

    @property
    def widened(self):
        """Names of the loops whose rho(0) was raised (in at least one applied system)."""
        return tuple(name for name, li in self.loops.items()
                     if np.any(np.asarray(li.widened) & np.asarray(self.applied)))

    @property
    def neutral(self):
        """Names of the loops started at their neutral point (in at least one applied system)."""
        return tuple(name for name, li in self.loops.items()
                     if np.any(np.asarray(li.neutral) & np.asarray(self.applied)))

    def __str__(self):
        lines = [f'PPC {self.cause} at t0 = {_fmt(self.t0)} s (funnel_init {self.mode})']
        for name, li in self.loops.items():
            if np.ndim(li.e0) == 0:
                what = _reason(li, self.mode)
            else:
                counts = {h: int(np.sum(np.asarray(li.how) == h))
                          for h in ('neutral', 'widened', 'configured')}
                what = ', '.join(f'{h} in {c}' for h, c in counts.items() if c) + (
                    f'; rho_0 used {_fmt(li.rho_0_used)}')
            lines.append(f'  {name}: e(t0) = {_fmt(li.e0)}, {what}')
        return '\n'.join(lines)


# --- the controller -----------------------------------------------------------------------------
class PPC:
    """The law for one joint (`PPC(params)`, float fast path) or N joints (`PPC(params, n=N)`).

    One joint: state (6,), reference (2,), update() -> (2,) [V]. N joints (n > 1, or
    vectorized=True for a batch of any size): state (N, 6), reference (N, 2) or (2,),
    update() -> (N, 2) [V], and per-system counts/t0 as (N,) arrays. LoopParams fields may
    then be (N,) arrays (N different controllers).

    Attributes: active, t0 [s] (None before activation), report (ActivationReport of the
    last activation or re-arm), violations {loop: count}, rearms, violation_events (deque
    of the last EVENT_LOG_SIZE ViolationEvent(loop, tau, ratio, system)), signals, latched.
    """

    def __init__(self, params, n=1, vectorized=None):
        params.validate()
        self.params = params
        self.n = int(n)
        if self.n < 1:
            raise ValueError(f'n = {n!r} systems: need n >= 1')
        self.vectorized = self.n > 1 if vectorized is None else bool(vectorized)
        if not self.vectorized and self.n != 1:
            raise ValueError('the scalar path controls one joint: use n=1 or vectorized=True')
        shape = (self.n,)
        # Per loop, every field as an (N,) array (the activation works on arrays).
        self._fields = []
        for name, lp in params.loops.items():
            row = {}
            for f in LOOP_FIELDS:
                arr = np.asarray(getattr(lp, f), dtype=float)
                if arr.shape not in ((), shape) and arr.size != 1:
                    raise ValueError(f'parameter {name}.{f} has shape {arr.shape}: need a '
                                     f'float or shape {shape}')
                row[f] = np.broadcast_to(arr.reshape(-1) if arr.size == 1 else arr,
                                         shape).copy()
            self._fields.append(row)
        lim = np.asarray(params.voltage_limit, dtype=float)
        if lim.size not in (1, self.n):
            raise ValueError(f'voltage_limit has shape {lim.shape}: need a float or {shape}')
        if self.vectorized:
            self._limit = np.broadcast_to(lim.reshape(-1), shape).copy()
            self.violations = {k: np.zeros(self.n, dtype=np.int64) for k in LOOPS}
            self.rearms = np.zeros(self.n, dtype=np.int64)
            self._latched = np.zeros(self.n, dtype=bool)
        else:
            self._limit = float(lim.reshape(-1)[0])
            self.violations = {k: 0 for k in LOOPS}
            self.rearms = 0
            self._latched = False
        self.violation_events = deque(maxlen=EVENT_LOG_SIZE)
        self.active = False
        self.t0 = None
        self.report = None
        self._consts = None
        self._last = None       # values of the last update, packed into `signals` on demand
        self._signals = None

    # -- activation ------------------------------------------------------------------------
    def _initial_funnels(self, X, R, t, mode):
        """Initial funnels for states X (N, 6), references R (N, 2) at time t, in cascade order.

        mode: 'neutral' | 'widen' | 'strict' (module docstring). Returns (consts per loop of
        (N,) arrays, report, zero_bad (N,) bool, failure messages). Nothing is raised here,
        so that a batch re-arm can skip the systems it cannot re-arm; a failure is the first
        loop of a chain that is refused (the loops after it in that chain are computed from a
        clamped signal, so they are not judged).
        """
        n = X.shape[0]
        m_v = self.params.violation_margin
        consts = [None] * 6
        inits = [None] * 6
        widen = mode != 'strict'

        def init(k, e0):
            p = self._fields[k]
            M = p['M']
            branch = np.where(e0 >= 0.0, 1.0, -1.0)
            lo, hi = band(M, branch)
            ratio0 = e0 / p['rho_0']
            zero_bad = (M == 0.0) & (e0 == 0.0)
            outside = ~((ratio0 > lo) & (ratio0 < hi)) & ~zero_bad
            grow = outside if widen else np.zeros(n, dtype=bool)
            rho_0 = np.where(grow, np.abs(e0) / (1.0 - p['widen_margin']), p['rho_0'])
            neutral = np.zeros(n, dtype=bool)
            if mode == 'neutral':
                with np.errstate(divide='ignore', invalid='ignore'):
                    rho_n = 2.0 * np.abs(e0) / (1.0 - M)        # e0 / x_n, x_n = branch (1-M)/2
                neutral = (M < 1.0) & (e0 != 0.0) & (rho_n > p['rho_inf'])
                rho_0 = np.where(neutral, rho_n, rho_0)
                grow = grow & ~neutral
            guard = m_v * (hi - lo)
            consts[k] = (rho_0 - p['rho_inf'], p['rho_inf'], p['l'], p['a'], p['kappa'],
                         lo, hi, lo + guard, hi - guard, p['a'] * (hi - lo))
            how = np.where(neutral, 'neutral', np.where(grow, 'widened', 'configured'))
            inits[k] = (e0, branch, p['rho_0'], rho_0, ratio0, grow, how, M, p['rho_inf'],
                        lo, hi, zero_bad, outside)
            return consts[k]

        _cascade(X.T, R.T, np.zeros(n), None, _ArrayOps, init)
        failures = []
        for chain in _CHAINS:
            for k in chain:
                e0, _, rho_0, _, ratio0, _, _, _, _, lo, hi, zero_bad, outside = inits[k]
                refused = zero_bad | outside if not widen else zero_bad
                if not refused.any():
                    continue
                idx = np.flatnonzero(refused)
                i = idx[0]
                where = f' (systems {idx[:5].tolist()})' if self.vectorized else ''
                if zero_bad[i]:
                    failures.append((LOOPS[k], f'loop {LOOPS[k]}: M = 0 and e(t0) = 0{where}: '
                                     f'T of eq (5) is infinite there (Section II requires '
                                     f'M != 0 when e(0) = 0)'))
                else:
                    failures.append((LOOPS[k], (
                        f'loop {LOOPS[k]}: e(t0) = {e0[i]:.6g} is not strictly inside its '
                        f'funnel{where}: e/rho_0 = {ratio0[i]:.6g} with rho_0 = '
                        f'{rho_0[i]:.6g}, allowed ({lo[i]:.6g}, {hi[i]:.6g}); use '
                        f"funnel_init='neutral' or 'widen', or a larger rho_0")))
                break
        report = ActivationReport(t0=t, loops={
            LOOPS[k]: LoopInit(*(self._out(v) for v in inits[k][:9])) for k in range(6)},
            mode=mode)
        zero_bad_any = np.any([inits[k][11] for k in range(6)], axis=0)
        return consts, report, zero_bad_any, failures

    def _out(self, v):
        """An (N,) array as the caller sees it: a float/bool for one joint."""
        return v if self.vectorized else v[0].item()

    def _arrays(self, state, reference):
        X = np.asarray(state, dtype=float)
        R = np.asarray(reference, dtype=float)
        n = self.n
        if self.vectorized:
            if X.shape != (n, STATE_DIM):
                raise ValueError(f'state has shape {X.shape}: need ({n}, {STATE_DIM})')
            if R.shape not in ((2,), (n, 2)):
                raise ValueError(f'reference has shape {R.shape}: need (2,) or ({n}, 2)')
        elif X.shape != (STATE_DIM,) or R.shape != (2,):
            raise ValueError(f'state {X.shape} / reference {R.shape}: need (6,) and (2,)')
        X = X.reshape(n, STATE_DIM)
        R = np.broadcast_to(R, (n, 2))
        return X, R

    @staticmethod
    def _check_finite(X, R, t):
        bad = ~(np.isfinite(X).all(axis=1) & np.isfinite(R).all(axis=1))
        if bad.any() or not math.isfinite(t):
            i = np.flatnonzero(bad)[:5]
            raise ValueError(f'non-finite input to the PPC law: t = {t!r}, systems {i.tolist()}'
                             f' state {X[i].tolist()} reference {R[i].tolist()}')

    def _install(self, consts):
        self._consts = consts if self.vectorized else [
            tuple(float(v[0]) for v in c) for c in consts]

    def activate(self, state, reference, t):
        """Activate (or re-activate) at time t [s] from the current state and reference.

        Selects T_i by the sign of e_i(t0), checks/widens the funnels in cascade order
        (see the module docstring), resets the zero_output latch and returns an
        ActivationReport (also kept as `self.report`). Raises FunnelInitError when strict
        and some e_i(t0) is outside, or when M_i = 0 with e_i(t0) = 0; the controller then
        stays as it was.
        """
        t = float(t)
        X, R = self._arrays(state, reference)
        self._check_finite(X, R, t)
        consts, report, _, failures = self._initial_funnels(X, R, t, self.params.funnel_init)
        if failures:
            raise FunnelInitError('PPC activation refused: ' + '; '.join(m for _, m in failures),
                                  [name for name, _ in failures])
        self._install(consts)
        self.t0 = np.full(self.n, t) if self.vectorized else t
        self._latched = np.zeros(self.n, dtype=bool) if self.vectorized else False
        self.active = True
        self.report = report
        self._last = None
        self._signals = None
        return report

    @property
    def _rearm_mode(self):
        """Funnel rule of a re-arm: that of activation, but a re-arm never refuses."""
        return 'widen' if self.params.funnel_init == 'strict' else self.params.funnel_init

    def deactivate(self):
        """Stop: update() refuses until the next activate()."""
        self.active = False

    # -- the step ----------------------------------------------------------------------------
    def update(self, state, reference, t):
        """Voltages (u_m, u_k) [V], saturated at +-voltage_limit, for time t [s] (tau = t - t0).

        A t before t0 is evaluated at tau = 0. Raises ValueError for a non-finite input and
        RuntimeError when not active.
        """
        if not self.active:
            raise RuntimeError('PPC.update() before activate() (or after deactivate())')
        if self.vectorized:
            return self._update_array(state, reference, float(t))
        return self._update_scalar(state, reference, t)

    def _update_scalar(self, state, reference, t):
        x = state.tolist() if isinstance(state, np.ndarray) else list(state)
        r = reference.tolist() if isinstance(reference, np.ndarray) else list(reference)
        if len(x) != STATE_DIM or len(r) != 2:
            raise ValueError(f'state of length {len(x)} / reference of length {len(r)}: '
                             f'need 6 and 2')
        if not (all(map(math.isfinite, x)) and all(map(math.isfinite, r))
                and math.isfinite(t)):
            raise ValueError(f'non-finite input to the PPC law: state {x!r}, reference {r!r}, '
                             f't = {t!r}')
        tau = t - self.t0
        if tau < 0.0:
            tau = 0.0
        quantities, signals, violated = _cascade(x, r, tau, self._consts, _ScalarOps)
        if True in violated:
            flags = np.array(violated, dtype=bool).reshape(6, 1)
            ratios = [(quantities[4 * k + 2],) for k in range(6)]
            if self._on_violation(flags, (tau,), ratios, np.array([x]), np.array([r]),
                                  float(t)):
                tau = 0.0
                quantities, signals, _ = _cascade(x, r, tau, self._consts, _ScalarOps)
        lim = self._limit
        if self._latched:
            u_m = u_k = 0.0
        else:
            u_m = _ScalarOps.clip(signals[3], -lim, lim)
            u_k = _ScalarOps.clip(signals[5], -lim, lim)
        self._last = (tau, quantities, signals, u_m, u_k, [float(v) for v in violated],
                      float(sum(self.violations.values())), r[0], r[1])
        self._signals = None
        return np.array((u_m, u_k))

    def _update_array(self, state, reference, t):
        X, R = self._arrays(state, reference)
        self._check_finite(X, R, t)
        tau = np.maximum(t - self.t0, 0.0)
        quantities, signals, violated = _cascade(X.T, R.T, tau, self._consts, _ArrayOps)
        flags = np.array(violated)                                  # (6, N)
        if flags.any():
            ratios = [quantities[4 * k + 2] for k in range(6)]
            if self._on_violation(flags, tau, ratios, X, R, t):
                tau = np.maximum(t - self.t0, 0.0)
                quantities, signals, _ = _cascade(X.T, R.T, tau, self._consts, _ArrayOps)
        lim = self._limit
        u_m = np.where(self._latched, 0.0, np.clip(signals[3], -lim, lim))
        u_k = np.where(self._latched, 0.0, np.clip(signals[5], -lim, lim))
        total = sum(self.violations.values()).astype(float)
        self._last = (tau, quantities, signals, u_m, u_k, list(flags.astype(float)), total,
                      R[:, 0], R[:, 1])
        self._signals = None
        return np.column_stack((u_m, u_k))

    def _on_violation(self, flags, tau, ratios, X, R, t):
        """The violation policy of both paths (module docstring): count, log, then latch
        ('zero_output') or re-arm ('rearm') the systems with a violated loop.

        flags (6, N) bool, tau (N,) [s], ratios: per loop the (N,) unclamped e/rho, X (N, 6),
        R (N, 2). Returns True when some system was re-armed (its cascade must be
        re-evaluated at tau = 0).
        """
        for k, name in enumerate(LOOPS):
            self.violations[name] += flags[k] if self.vectorized else int(flags[k, 0])
        ks, ids = np.nonzero(flags)
        for k, i in zip(ks[-EVENT_LOG_SIZE:].tolist(), ids[-EVENT_LOG_SIZE:].tolist()):
            self.violation_events.append(
                ViolationEvent(LOOPS[k], float(tau[i]), float(ratios[k][i]), i))
        hit = flags.any(axis=0)
        mode = self.params.on_violation
        if mode == 'zero_output':
            self._latched = self._latched | hit if self.vectorized else True
            return False
        if mode != 'rearm':
            return False
        consts, report, zero_bad, _ = self._initial_funnels(X, R, t, self._rearm_mode)
        take = hit & ~zero_bad
        if not take.any():
            return False
        if self.vectorized:
            self._consts = [tuple(np.where(take, new, old) for new, old in zip(cn, co))
                            for cn, co in zip(consts, self._consts)]
            self.t0 = np.where(take, t, self.t0)
            self.rearms += take
            self.report = ActivationReport(report.t0, report.loops, 'rearm', take, report.mode)
        else:
            self._install(consts)
            self.t0 = t
            self.rearms += 1
            self.report = ActivationReport(report.t0, report.loops, 'rearm', mode=report.mode)
        return True

    @property
    def signals(self):
        """Values of the last update in PPC_SIGNAL_LABELS order: (L,) or (N, L); None before."""
        if self._signals is None and self._last is not None:
            values = _pack(*self._last)
            self._signals = (np.column_stack(values) if self.vectorized
                             else np.array(values, dtype=float))
        return self._signals

    @property
    def snapshot(self):
        """The last update as a `Snapshot` (fields: the contract's signal labels), or None.

        Floats for one joint, (N,) arrays for N systems; nothing is copied or packed, so it
        is cheap to read every step (the batch records from it).
        """
        return None if self._last is None else Snapshot._make(_pack(*self._last))

    def signal_values(self):
        """`signals` of the last update as a list of floats (one joint: no numpy, for the
        node's per-step message), or a list of rows for N systems."""
        if not self.vectorized and self._last is not None:
            return _pack(*self._last)
        return self.signals.tolist()

    @property
    def latched(self):
        """True (per system) while on_violation='zero_output' holds the output at 0 V."""
        return self._latched

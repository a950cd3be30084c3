"""Parameters of the law: LoopParams per loop and PPCParams (policies), validated with the
specs of vsj_ppc_ros.schema (their names, defaults, units and ranges), read from and written
to ROS 2 params files as ROS reads them (vsj_msgs_py.spec).
"""
import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS as LOOPS
from vsj_msgs_py.spec import load_params_file, write_params_file
from vsj_ppc_ros import schema
from vsj_ppc_ros.schema import LOOP_FIELDS, PAPER_LOOPS, WIDEN_MARGIN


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


# The policies of the law, in schema order: those with choices are strings, the others numbers.
_POLICIES = tuple(spec.name for spec in schema.POLICY_SPECS)
_CHOICE_POLICIES = tuple(spec.name for spec in schema.POLICY_SPECS if spec.choices)
_NUMERIC_POLICIES = tuple(spec.name for spec in schema.POLICY_SPECS if not spec.choices)


_LOOP_KEY = re.compile(r'\b(' + '|'.join(LOOPS) + r')\.(' + '|'.join(LOOP_FIELDS) + r')\b')


def _flat(mapping, prefix=''):
    """A nested {'joint_1': {'q': {'rho_0': ...}}} mapping as {'joint_1.q.rho_0': ...}."""
    out = {}
    for key, value in mapping.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


def _default(name):
    """The schema's default of the policy `name`."""
    return schema.SPECS[name].default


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
            raise ValueError(f'parameters {loop}.rho_inf = {self.rho_inf!r}, {loop}.rho_0 = '
                             f'{self.rho_0!r} refused: allowed 0 < {loop}.rho_inf < '
                             f'{loop}.rho_0 (eq 2: rho decreases to rho_inf)')
        return self


@dataclass(frozen=True)
class PPCParams:
    """All parameters of the law: one LoopParams per loop of LOOPS and the policies.

    funnel_init: 'neutral' | 'widen' | 'strict'; funnel_init_outputs: 'configured' |
    'neutral' (may 'neutral' replace an output loop's rho_0); on_violation: 'continue' |
    'zero_output' |
    'rearm'; voltage_limit [V]; violation_margin [-] (see the law's module docstring);
    velocity_filter: 'none' | 'lowpass' | 'differentiator', velocity_filter_hz [Hz]
    (vsj_ppc_ros.filters); theta_r_integral k_I [1/s] (0: the paper's law; > 0: the
    integral extension of the law's module docstring, not the paper), theta_r_integral_limit
    [rad] (its anti-windup bound), theta_r_integral_init: 'zero' | 'bumpless' (theta_i at
    activation; no effect without the integral); voltage_limit and theta_r_integral may be
    (N,) arrays for N systems. Names, defaults and ranges: vsj_ppc_ros.schema.
    """

    loops: Mapping
    funnel_init: str = _default('funnel_init')
    funnel_init_outputs: str = _default('funnel_init_outputs')
    on_violation: str = _default('on_violation')
    voltage_limit: float = _default('voltage_limit')
    violation_margin: float = _default('violation_margin')
    velocity_filter: str = _default('velocity_filter')
    velocity_filter_hz: float = _default('velocity_filter_hz')
    theta_r_integral: float = _default('theta_r_integral')
    theta_r_integral_limit: float = _default('theta_r_integral_limit')
    theta_r_integral_init: str = _default('theta_r_integral_init')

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
        for name in _CHOICE_POLICIES:
            spec = schema.SPECS[name]
            if getattr(self, name) not in spec.choices:
                raise ValueError(f'parameter {name} = {getattr(self, name)!r} is not allowed: '
                                 f'{spec.allowed()}')
        for name in _NUMERIC_POLICIES:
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
        flat.update({name: plain(getattr(self, name)) for name in _POLICIES})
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
        return cls(loops, **{f: flat[f] for f in _CHOICE_POLICIES},
                   **{f: _number(f, flat[f]) for f in _NUMERIC_POLICIES})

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

    @classmethod
    def joints_from_mapping(cls, mapping, n, ignore=schema.NODE_KEYS):
        """The PPCParams of each of n joints from the dict under `ros__parameters`: joint i's
        loops from `joint_<i>.<loop>.<field>` (schema.loop_specs), the policies shared
        (unprefixed); n = 1: [from_mapping(mapping)]. Refuses (ValueError naming the
        parameter) an unprefixed loop key for n >= 2, a joint that is not 1..n, and every
        refusal of from_mapping, with the joint's prefixed names."""
        if n == 1:
            return [cls.from_mapping(mapping, ignore=ignore)]
        flat = _flat(mapping)
        loop_keys = set(schema.LAW_KEYS) - set(_POLICIES)
        prefixes = [schema.joint_prefix(i, n) for i in range(1, n + 1)]
        shared = {}
        for key, value in flat.items():
            if key in loop_keys:
                raise ValueError(f'parameter {key} refused with joints = {n}: the loop '
                                 f'parameters are per joint ({prefixes[0]}{key} ... '
                                 f'{prefixes[-1]}{key})')
            if key.startswith('joint_'):
                # a joint's loops, or a joint's own node parameter (its envelope) to skip
                if not any(key.startswith(p) and (key[len(p):] in loop_keys or
                                                  key[len(p):] in ignore) for p in prefixes):
                    raise ValueError(f'unknown parameter {key!r} with joints = {n}: known '
                                     f'joint_<i>.<loop>.<field> and '
                                     f'joint_<i>.reference_envelope.<bound> for i in 1..{n}')
            else:
                shared[key] = value
        joints = []
        for prefix in prefixes:
            own = {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}
            try:
                joints.append(cls.from_mapping({**shared, **own}, ignore=ignore))
            except ValueError as exc:
                raise ValueError(_LOOP_KEY.sub(prefix + r'\1.\2',
                                               str(exc))) from None
        return joints

    @classmethod
    def stacked(cls, params_list):
        """One PPCParams for N systems (the law's `PPC(params, n=N, vectorized=True)`) from
        N PPCParams, system i the i-th: a number that differs between them becomes an (N,)
        array, one that is the same for all stays a float; the string policies must agree
        (ValueError naming the policy)."""
        params_list = list(params_list)
        first = params_list[0]
        for name in _CHOICE_POLICIES:
            values = [getattr(p, name) for p in params_list]
            if any(v != values[0] for v in values):
                raise ValueError(f'parameter {name} differs between the systems ({values}): '
                                 'the policies are one per controller')

        def stack(get):
            vals = [float(get(p)) for p in params_list]
            return vals[0] if len(set(vals)) == 1 else np.array(vals)

        loops = {name: LoopParams(**{f: stack(lambda p, name=name, f=f:
                                              getattr(p.loops[name], f))
                                     for f in LOOP_FIELDS}) for name in LOOPS}
        return dataclasses.replace(first, loops=loops, **{
            f: stack(lambda p, f=f: getattr(p, f)) for f in _NUMERIC_POLICIES})

"""Declared, described and validated ROS parameters, shared by every node of the package set.

A node lists its parameters once as `ParamSpec`s; `ParamSet` declares each with a
ParameterDescriptor (description with unit, range, read-only where structural), validates
start-up values and every later `set_parameters` (per value, then across values), and refuses
bad values with a message that names the parameter, the value and the allowed range.
"""
import math
from dataclasses import dataclass

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default (its type is the parameter's type), unit and allowed values.

    Numeric bounds are inclusive unless `lo_open`/`hi_open`; `length` fixes an array's size;
    `choices` restricts a string. Array bounds apply to every element.
    """

    name: str
    default: object
    description: str
    unit: str = ''
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    length: int = None
    read_only: bool = False

    def allowed(self):
        """Human-readable allowed range."""
        if self.choices:
            return 'one of ' + ' | '.join(self.choices)
        left = '(' if self.lo_open or self.lo == -math.inf else '['
        right = ')' if self.hi_open or self.hi == math.inf else ']'
        unit = f' {self.unit}' if self.unit else ''
        rng = f'{left}{self.lo:g}, {self.hi:g}{right}{unit}'
        if self.length is not None:
            return f'{self.length} values, each in {rng}'
        return rng

    def check(self, value):
        """None if `value` is allowed, else the refusal message."""
        bad = f'parameter {self.name} = {value!r} refused: allowed {self.allowed()}'
        if self.choices:
            return None if value in self.choices else bad
        if isinstance(self.default, bool) or isinstance(self.default, str):
            return None
        values = list(value) if isinstance(self.default, (list, tuple)) else [value]
        if self.length is not None and len(values) != self.length:
            return bad
        for v in values:
            if not math.isfinite(v):
                return bad
            if v < self.lo or (self.lo_open and v == self.lo):
                return bad
            if v > self.hi or (self.hi_open and v == self.hi):
                return bad
        return None

    def descriptor(self):
        unit = f' [{self.unit}]' if self.unit else ''
        d = ParameterDescriptor(name=self.name, description=self.description + unit,
                                read_only=self.read_only,
                                additional_constraints='allowed ' + self.allowed())
        finite = math.isfinite(self.lo) and math.isfinite(self.hi)
        if finite and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(self.lo),
                                                         to_value=float(self.hi), step=0.0)]
        elif finite and isinstance(self.default, int) and not isinstance(self.default, bool):
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        return d


class ParamSet:
    """Declares `specs` on `node`, validates them, keeps `values` current.

    `cross_check(values) -> str | None` validates the whole set (constraints between
    parameters); `on_change(changed: dict)` runs after an accepted runtime change.
    Raises ValueError from the constructor when a start-up value is refused.
    """

    def __init__(self, node, specs, cross_check=None, on_change=None):
        self._node = node
        self.specs = {s.name: s for s in specs}
        self._cross_check = cross_check
        self._on_change = on_change
        _coerce_integer_overrides(node, self.specs)
        self.values = {}
        for spec in specs:
            try:
                param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
            except Exception as exc:   # rclpy's own type/range refusal, re-worded
                raise ValueError(f'parameter {spec.name} refused at start ({exc}); allowed '
                                 f'{spec.allowed()}') from None
            value = param.value
            self.values[spec.name] = list(value) if isinstance(value, (list, tuple)) or \
                hasattr(value, 'tolist') else value
            error = spec.check(self.values[spec.name])
            if error:
                raise ValueError(error)
        error = cross_check(dict(self.values)) if cross_check else None
        if error:
            raise ValueError(error)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def __getitem__(self, name):
        return self.values[name]

    def _validate(self, params):
        candidate = dict(self.values)
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            value = _plain(p.value)
            error = spec.check(value)
            if error:
                return SetParametersResult(successful=False, reason=error)
            candidate[p.name] = value
        error = self._cross_check(candidate) if self._cross_check else None
        if error:
            return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)

    def _apply(self, params):
        changed = {p.name: _plain(p.value) for p in params if p.name in self.specs}
        self.values.update(changed)
        if changed and self._on_change:
            self._on_change(changed)


def _plain(value):
    return list(value) if hasattr(value, 'tolist') or isinstance(value, (list, tuple)) \
        else value


def _coerce_integer_overrides(node, specs):
    """Accept `-p rate_hz:=1000` for a double parameter (ROS would refuse the INTEGER type)."""
    overrides = getattr(node, '_parameter_overrides', None)
    if not isinstance(overrides, dict):
        return
    for name, param in list(overrides.items()):
        spec = specs.get(name)
        if spec is None:
            continue
        if isinstance(spec.default, float) and param.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(param.value))
        elif (isinstance(spec.default, list) and spec.default
              and isinstance(spec.default[0], float)
              and param.type_ == Parameter.Type.INTEGER_ARRAY):
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                        [float(v) for v in param.value])


def load_params_file(path, node_name):
    """The `ros__parameters` of `node_name` in a ROS 2 params file, flattened to dotted names.

    Accepts `<node_name>:`, `/<node_name>:` and `/**:` sections (later ones override).
    """
    import yaml

    with open(path, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh) or {}
    flat = {}
    for key in ('/**', node_name, '/' + node_name):
        section = doc.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            _flatten(section['ros__parameters'], '', flat)
    return flat


def _flatten(mapping, prefix, out):
    for key, value in mapping.items():
        if isinstance(value, dict):
            _flatten(value, f'{prefix}{key}.', out)
        else:
            out[f'{prefix}{key}'] = value

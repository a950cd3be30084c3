"""Declared, described and validated ROS parameters, shared by every node of the package set.

A node lists its parameters once as `ParamSpec`s (vsj_msgs_py.spec, ROS-free, so that the
same specs validate the ROS-free code); `ParamSet` declares each with a ParameterDescriptor
(description with unit, range, read-only where structural), validates start-up values and
every later `set_parameters` (per value, then across values), and refuses bad values with a
message that names the parameter, the value and the allowed range.
"""
import math

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from vsj_msgs_py.spec import ParamSpec, load_params_file

__all__ = ['ParamSet', 'ParamSpec', 'descriptor', 'load_params_file', 'start_value']


def descriptor(spec):
    """The rcl ParameterDescriptor of a ParamSpec (description with unit, ranges)."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(name=spec.name, description=spec.description + unit,
                            read_only=spec.read_only,
                            additional_constraints='allowed ' + spec.allowed())
    finite = math.isfinite(spec.lo) and math.isfinite(spec.hi)
    if finite and isinstance(spec.default, float):
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo),
                                                     to_value=float(spec.hi), step=0.0)]
    elif finite and isinstance(spec.default, int) and not isinstance(spec.default, bool):
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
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
                param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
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


def start_value(node, name, default):
    """The start-up value of parameter `name` before it is declared: its override (from
    `parameter_overrides`, `-p` or a params file), else `default`. Not validated: for a
    structural parameter that decides which others exist (the simulator's `joints`), which
    ParamSet then declares and validates like every other."""
    overrides = getattr(node, '_parameter_overrides', None)
    param = overrides.get(name) if isinstance(overrides, dict) else None
    return default if param is None else param.value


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

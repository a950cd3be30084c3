"""Parameter specifications and ROS 2 params files, without ROS.

A `ParamSpec` is one parameter: default (its type is the parameter's type), description,
unit, allowed range or choices. The ROS nodes declare their parameters from these
(`vsj_msgs_py.params`); the ROS-free code (the law, the studies) validates with the same
specs, so a range has one home.

`load_params_file` reads a ROS 2 params file with ROS's precedence (the `/**` wildcard
first, then the node's own section, which overrides it; rclpy's
`parameter_dict_from_yaml_file(use_wildcard=True)` order) and returns dotted names;
`write_params_file` writes one back (floats stay floats, so ROS types them as double).
Writing what was read and reading it again is the identity.
"""
import math
from collections.abc import Mapping
from dataclasses import dataclass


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
        if any(isinstance(v, (bool, str, bytes)) or v is None for v in values):
            return bad
        if self.length is not None and len(values) != self.length:
            return bad
        return None if all(self.in_range(v) for v in values) else bad

    def in_range(self, v):
        """v (a float, or a numpy array elementwise) is finite and inside [lo, hi] (open
        where `lo_open`/`hi_open`)."""
        above = (v > self.lo) if self.lo_open else (v >= self.lo)
        below = (v < self.hi) if self.hi_open else (v <= self.hi)
        finite = (v == v) & (v != math.inf) & (v != -math.inf)
        return finite & above & below


# Every managed node of the package set (vsj_msgs_py.managed) declares this.
AUTOSTART_SPEC = ParamSpec('autostart', True, 'lifecycle: come up configured and active on '
                           'its own; false: wait in unconfigured for lifecycle_msgs/srv/'
                           'ChangeState (configure, activate)', read_only=True)


def load_params_file(path, node_name):
    """The `ros__parameters` of `node_name` in a ROS 2 params file, flattened to dotted names.

    Accepts `/**:`, `<node_name>:` and `/<node_name>:` sections; the node's own sections
    override the wildcard (ROS precedence). Raises ValueError when none is present.
    """
    import yaml

    with open(path, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh) or {}
    flat = {}
    found = False
    for key in ('/**', node_name, '/' + node_name):
        section = doc.get(key) if isinstance(doc, Mapping) else None
        if isinstance(section, Mapping) and isinstance(section.get('ros__parameters'), Mapping):
            _flatten(section['ros__parameters'], '', flat)
            found = True
    if not found:
        keys = list(doc) if isinstance(doc, Mapping) else type(doc).__name__
        raise ValueError(f'{path}: no "{node_name}: ros__parameters:" section (top-level keys '
                         f'{keys})')
    return flat


def _flatten(mapping, prefix, out):
    for key, value in mapping.items():
        if isinstance(value, dict):
            _flatten(value, f'{prefix}{key}.', out)
        else:
            out[f'{prefix}{key}'] = value


def _yaml_scalar(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        text = repr(value)
        if text in ('inf', '-inf', 'nan'):
            return {'inf': '.inf', '-inf': '-.inf', 'nan': '.nan'}[text]
        mantissa, e, exponent = text.partition('e')
        if '.' not in mantissa:           # YAML 1.1 (PyYAML, rcl) needs a dot in a float
            mantissa += '.0'
        return mantissa + e + exponent
    if isinstance(value, str):
        return value if value and value.replace('_', '').isalnum() else repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_scalar(v) for v in value) + ']'
    return repr(value)


def write_params_file(path, node_name, values, header='', comments=None):
    """Write `values` ({dotted name: value}) as the `ros__parameters` of `node_name`.

    Dotted names become nested sections in the order given (`q.rho_0` -> `q:` / `rho_0:`);
    `header` lines are written as comments at the top, `comments` ({name: text}) as
    end-of-line comments.
    """
    comments = comments or {}
    lines = [f'# {line}'.rstrip() for line in header.strip('\n').split('\n')] if header else []
    lines += [f'{node_name}:', '  ros__parameters:']
    opened = []
    for name, value in values.items():
        *sections, leaf = name.split('.')
        common = 0
        while common < min(len(opened), len(sections)) and opened[common] == sections[common]:
            common += 1
        opened = opened[:common]
        for section in sections[common:]:
            lines.append('    ' + '  ' * len(opened) + f'{section}:')
            opened.append(section)
        text = '    ' + '  ' * len(opened) + f'{leaf}: {_yaml_scalar(value)}'
        if name in comments:
            text += f'  # {comments[name]}'
        lines.append(text)
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write('\n'.join(lines) + '\n')

"""One parameter schema (vsj_ppc_ros.schema) and one params-file reader/writer
(vsj_msgs_py.spec): the law, the node and the studies read the same names and ranges, and a
config written and read back is the same config."""
import pathlib

import pytest
from rclpy.parameter import Parameter, parameter_dict_from_yaml_file

from vsj_msgs_py.spec import load_params_file, write_params_file
from vsj_ppc_ros import law, ppc_node, schema
from vsj_ppc_ros.envelope import ENVELOPE_SPECS, Envelope

ROOT = pathlib.Path(__file__).resolve().parents[1]
ALL_PPC_CONFIGS = sorted((ROOT / 'config').glob('ppc_*.yaml')) + sorted(
    (ROOT / 'tests' / 'data').glob('ppc_*.yaml'))


def _joints(path):
    return load_params_file(path, 'vsj_ppc').get('joints', 1)


# One-joint configs (PPCParams files); those of N >= 2 joints (joint_<i>.* per joint).
PPC_CONFIGS = [p for p in ALL_PPC_CONFIGS if _joints(p) == 1]
JOINTS_CONFIGS = [p for p in ALL_PPC_CONFIGS if _joints(p) > 1]


def test_node_declares_exactly_the_schema():
    assert ppc_node.PPC_PARAM_SPECS is schema.PPC_SPECS
    names = [s.name for s in schema.PPC_SPECS]
    assert len(names) == len(set(names))
    # Every law parameter is in the schema, with the law's default.
    flat = law.PPCParams.paper().to_flat_dict()
    assert tuple(flat) == schema.LAW_KEYS
    for name, value in flat.items():
        assert schema.SPECS[name].default == value, name
    assert schema.SPECS['voltage_limit'].hi == schema.VOLTAGE_LIMIT_MAX == 1000.0


@pytest.mark.parametrize('name, value', [('voltage_limit', 1000.5), ('v_k.widen_margin', 1.0),
                                         ('theta.M', 1.01), ('q.kappa', 0.0)])
def test_law_and_node_refuse_the_same_values_with_the_same_range(name, value):
    spec = schema.SPECS[name]
    assert spec.check(value) is not None
    with pytest.raises(ValueError, match=f'parameter {name} = ') as err:
        law.PPCParams.from_mapping({name: value})
    assert spec.allowed() in str(err.value)


@pytest.mark.parametrize('path', PPC_CONFIGS, ids=lambda p: p.name)
def test_every_ppc_config_reads_writes_and_reads_back_identically(path, tmp_path):
    params = law.PPCParams.from_yaml(path)        # a file the node accepts, node keys too
    node_values = {k: v for k, v in load_params_file(path, 'vsj_ppc').items()
                   if k in schema.NODE_KEYS}
    out = tmp_path / 'ppc.yaml'
    params.to_yaml(out, header='written by the test', node_values=node_values)
    assert law.PPCParams.from_yaml(out) == params
    assert load_params_file(out, 'vsj_ppc') == {**params.to_flat_dict(), **node_values}
    assert out.read_text().startswith('# written by the test\nvsj_ppc:\n  ros__parameters:\n')


@pytest.mark.parametrize('path', JOINTS_CONFIGS, ids=lambda p: p.name)
def test_every_n_joint_config_reads_per_joint_writes_and_reads_back_identically(path, tmp_path):
    values = load_params_file(path, 'vsj_ppc')
    n = values['joints']
    joints = law.PPCParams.joints_from_mapping(values, n)
    assert len(joints) == n and n <= schema.MAX_JOINTS
    names = {s.name for s in schema.ppc_specs(n)}
    assert set(values) <= names and not set(values) & {s.name for s in schema.LOOP_SPECS}
    flat = {}
    for i, p in enumerate(joints, start=1):
        flat.update({schema.joint_prefix(i, n) + k: v for k, v in p.to_flat_dict().items()
                     if k not in schema.SPECS or schema.SPECS[k] in schema.LOOP_SPECS})
    flat.update({k: v for k, v in joints[0].to_flat_dict().items()
                 if schema.SPECS[k] in schema.POLICY_SPECS})
    out = tmp_path / 'ppc.yaml'
    write_params_file(out, 'vsj_ppc', {**values, **flat}, 'written by the test')
    assert law.PPCParams.joints_from_mapping(load_params_file(out, 'vsj_ppc'), n) == joints
    assert load_params_file(out, 'vsj_ppc') == values


@pytest.mark.parametrize('path', sorted((ROOT / 'config').glob('ppc_*.yaml')),
                         ids=lambda p: p.name)
def test_every_shipped_ppc_config_states_its_reference_envelope(path):
    """Every bound under `reference_envelope:` (each joint's, `joint_<i>.reference_envelope:`,
    for joints >= 2), as floats (ROS double, double array); the node's schema holds them and
    its cross-check accepts the whole file."""
    values = load_params_file(path, 'vsj_ppc')
    n = values.get('joints', 1)
    env = {k: v for i in range(1, n + 1) for k, v in
           Envelope().params(schema.joint_prefix(i, n)).items()}
    declared = {s.name for s in schema.ppc_specs(n)}
    assert set(env) <= set(values) and set(env) <= declared
    for name in env:
        assert all(type(x) is float for x in (values[name] if isinstance(values[name], list)
                                              else [values[name]])), name
    specs = schema.ppc_specs(values.get('joints', 1))
    assert ppc_node._cross_check({**{s.name: s.default for s in specs}, **values}) is None
    if path.name == 'ppc_1khz.yaml':      # the defaults are this config's envelope
        assert Envelope.from_params(values) == Envelope()


def test_the_envelope_specs_are_the_nodes():
    assert all(spec in schema.NODE_SPECS for spec in ENVELOPE_SPECS)
    assert all(schema.SPECS[spec.name] is spec for spec in ENVELOPE_SPECS)


def test_reader_follows_ros_precedence_as_rclpy_does(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('vsj_ppc:\n  ros__parameters:\n    q:\n      kappa: 5.0\n'
                    '    voltage_limit: 12.0\n'
                    '/**:\n  ros__parameters:\n    voltage_limit: 30.0\n    state_timeout: 0.2\n'
                    'other:\n  ros__parameters:\n    voltage_limit: 1.0\n')
    ours = load_params_file(path, 'vsj_ppc')
    theirs = parameter_dict_from_yaml_file(str(path), use_wildcard=True,
                                           target_nodes=['vsj_ppc'])
    assert ours == {k: Parameter.from_parameter_msg(m).value for k, m in theirs.items()}
    assert ours == {'q.kappa': 5.0, 'voltage_limit': 12.0, 'state_timeout': 0.2}
    p = law.PPCParams.from_yaml(path)
    assert p.voltage_limit == 12.0 and p.loops['q'].kappa == 5.0
    assert load_params_file(path, 'vsj_sim') == {'voltage_limit': 30.0, 'state_timeout': 0.2}
    path.write_text('other:\n  ros__parameters:\n    voltage_limit: 1.0\n')
    with pytest.raises(ValueError, match='no "vsj_sim: ros__parameters:" section'):
        load_params_file(path, 'vsj_sim')


def test_writer_keeps_types_and_nesting(tmp_path):
    path = tmp_path / 'w.yaml'
    values = {'a.b.c': 1.0, 'a.b.d': 2.5e-7, 'a.e': [0.3, 2.0], 'mode': 'lockstep',
              'flag': True, 'n': 3, 'f': 1e20}
    write_params_file(path, 'node', values)
    assert load_params_file(path, 'node') == values
    back = parameter_dict_from_yaml_file(str(path), target_nodes=['node'])
    assert Parameter.from_parameter_msg(back['a.b.c']).type_ == Parameter.Type.DOUBLE
    assert Parameter.from_parameter_msg(back['n']).type_ == Parameter.Type.INTEGER

"""One home for each shared constant and decision: the other places import it (issue 20 §3).

The wire contract (vsj_msgs_py.contract) owns what the simulator and the model-free
controller both need (supply, hard stops, joint geometry, state size, signal layout); the
schema (vsj_ppc_ros.schema) owns the controller's defaults; the model owns Table I and x(0).
"""
import ast
import dataclasses
import pathlib

import pytest

from vsj_msgs_py import contract
from vsj_ppc_ros import equations, law, schema
from vsj_sim_ros import model

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE_FILES = sorted(ROOT.glob('vsj_*/vsj_*/*.py'))


def test_plant_limits_and_geometry_are_the_contracts():
    spec = model.PARAM_SPECS
    assert spec['voltage_limit'][0] is contract.VOLTAGE_LIMIT
    assert spec['voltage_limit'][4] is contract.VOLTAGE_LIMIT_MAX
    assert spec['theta_k_min'][0] is contract.THETA_K_MIN
    assert spec['theta_k_max'][0] is contract.THETA_K_MAX
    assert (spec['K_E'][0], spec['Delta'][0], spec['n'][0]) == (
        contract.K_E_DEFAULT, contract.DELTA_DEFAULT, contract.N_DEFAULT)
    assert model.STATE_DIM is contract.STATE_DIM


def test_controller_defaults_are_the_contracts_and_the_schemas():
    assert schema.SPECS['voltage_limit'].default is contract.VOLTAGE_LIMIT
    assert schema.SPECS['voltage_limit'].hi is contract.VOLTAGE_LIMIT_MAX
    assert schema.SPECS['reference_theta_k_limits'].default == [contract.THETA_K_MIN,
                                                                 contract.THETA_K_MAX]
    # PPCParams has one field per policy of the schema, with the schema's default.
    fields = {f.name: f.default for f in dataclasses.fields(law.PPCParams)}
    fields.pop('loops')
    assert tuple(fields) == tuple(s.name for s in schema.POLICY_SPECS)
    for name, default in fields.items():
        assert default == schema.SPECS[name].default, name


def test_simulator_supply_parameter_is_the_models():
    from vsj_sim_ros import sim_node
    spec = next(s for s in sim_node.SIM_PARAM_SPECS if s.name == 'voltage_limit')
    default, unit, desc, lo, hi, lo_incl = model.PARAM_SPECS['voltage_limit']
    assert (spec.default, spec.unit, spec.description, spec.lo, spec.hi, spec.lo_open) == (
        default, unit, desc, lo, hi, not lo_incl)


def test_signals_are_packed_by_the_contracts_labels():
    # Every value gets a distinct number; the packed step must put each under its label.
    quantities = [100.0 + i for i in range(4 * len(contract.PPC_LOOPS))]
    signals = [200.0 + i for i in range(6)]
    violated = [300.0 + i for i in range(6)]
    snap = equations.Snapshot._make(equations.pack_signals(
        1.0, quantities, signals, 2.0, 3.0, violated, 4.0, 5.0, 6.0))
    assert snap.t == 1.0 and (snap.u_m, snap.u_k) == (2.0, 3.0)
    assert (snap.violations_total, snap.q_d, snap.theta_k_d) == (4.0, 5.0, 6.0)
    for k, loop in enumerate(contract.PPC_LOOPS):
        for j, quantity in enumerate(contract.PPC_LOOP_QUANTITIES):
            assert getattr(snap, f'{quantity}_{loop}') == quantities[4 * k + j]
        assert getattr(snap, f'violated_{loop}') == violated[k]
    for name, value in zip(equations.CASCADE_SIGNALS, signals):
        assert getattr(snap, name) == value
    assert len(snap) == len(contract.PPC_SIGNAL_LABELS)


def _is_package_module(dotted):
    parts = dotted.split('.')
    return len(parts) == 2 and (ROOT / parts[0] / parts[0] / f'{parts[1]}.py').is_file()


def _private_imports(path):
    """(line, name) of every private name of another package module that `path` uses."""
    tree = ast.parse(path.read_text(), str(path))
    modules = set()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or '').startswith('vsj_'):
            for alias in node.names:
                if alias.name.startswith('_') and not alias.name.startswith('__'):
                    found.append((node.lineno, f'{node.module}.{alias.name}'))
                elif _is_package_module(f'{node.module}.{alias.name}'):
                    modules.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            modules.update(a.asname or a.name for a in node.names if a.name.startswith('vsj_'))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in modules and node.attr.startswith('_')
                and not node.attr.startswith('__')):
            found.append((node.lineno, f'{node.value.id}.{node.attr}'))
    return found


@pytest.mark.parametrize('path', PACKAGE_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_uses_another_modules_private_names(path):
    assert _private_imports(path) == []

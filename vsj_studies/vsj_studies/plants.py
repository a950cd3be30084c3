"""Plants per run: VSAParams whose fields are floats or (N,) arrays, and perturbed sets.

A batch of B arms (plant an arm.ArmParams of N = 2 joints, per-arm values floats or (B,)
arrays, the links' and each joint's motor fields alike) is a batch of N B joint rows, row
N b + j joint j + 1 of arm b: `joints_of`, `plant_step` (the one place where the rows of an
arm are coupled), `subset_plant` (whole arms), `with_supply` and `row_voltage_limit` take
both kinds of plant.
"""
import math

import numpy as np

from vsj_msgs_py.contract import COMMAND_DIM, STATE_DIM
from vsj_sim_ros import arm, model
from vsj_studies.runs import per_run, take

# The entries of Table I, in the order of the columns of `perturbed_plants` (C = 0 and g
# are not Table I entries).
TABLE_I_NAMES = ('M', 'J_theta', 'J_k', 'B_theta', 'B_k', 'm', 'l_c', 'K_E', 'K_R', 'Delta',
                 'n', 'k_theta', 'k_k')


def joints_of(plant):
    """Joint rows per system: 1 for a model.VSAParams, N for an arm.ArmParams of N joints."""
    return plant.n_joints if isinstance(plant, arm.ArmParams) else 1


def arms_of_rows(idx, joints):
    """The arms (indices) whose joint rows are idx; ValueError unless idx is whole arms, each
    as its rows N b, ..., N b + N - 1 in order."""
    idx = np.asarray(idx, dtype=int).reshape(-1)
    arms = idx[::joints] // joints
    if not np.array_equal(idx, (arms[:, None] * joints + np.arange(joints)).reshape(-1)):
        raise ValueError(f'joint rows {idx[:12].tolist()}: whole arms of {joints} rows needed '
                         '(an arm cannot be split)')
    return arms


def subset_plant(plant, idx):
    """The plant of the runs idx (array fields sliced, floats kept); for an ArmParams, idx
    are joint rows of whole arms (`arms_of_rows`) and the arms' values are taken."""
    if isinstance(plant, arm.ArmParams):
        arms = arms_of_rows(idx, plant.n_joints)
        return plant.replace(**{f: tuple(take(v, arms) for v in getattr(plant, f))
                                for f in ('m', 'l', 'lc', 'I', 'C')},
                             gravity=take(plant.gravity, arms),
                             payload_mass=take(plant.payload_mass, arms),
                             motors=tuple(_subset_params(m, arms) for m in plant.motors))
    return _subset_params(plant, idx)


def _subset_params(params, idx):
    """A model.VSAParams of the runs idx: array fields indexed, floats kept (the same
    object when every field is a float)."""
    if all(np.ndim(getattr(params, f)) == 0 for f in model.PARAM_SPECS):
        return params
    return model.VSAParams(**{f: take(getattr(params, f), idx) for f in model.PARAM_SPECS})


def plant_step(x, u, h, plant, substeps=1):
    """h [s] of a batch's plants with u held: the new state of the rows x.

    A model.VSAParams: `model.rk4_step(x, u, h, plant, substeps)`, x (N, 6), u (N, 2), h
    float or (N,). An arm.ArmParams of N-joint arms: the rows are joints (row N b + j is
    joint j + 1 of arm b): x (N B, 6) -> (B, 6N), u (N B, 2) -> (B, 2N),
    `arm.arm_rk4_step`, and back; h float, or per row (equal on the rows of an arm).
    Raises as those do (model.NonFiniteStateError).
    """
    if not isinstance(plant, arm.ArmParams):
        return model.rk4_step(x, u, h, plant, substeps)
    k = plant.n_joints
    x = np.asarray(x, dtype=float)
    h = h if np.ndim(h) == 0 else np.reshape(h, (-1, k))      # against (B, N) components
    return arm.arm_rk4_step(x.reshape(-1, STATE_DIM * k), np.reshape(u, (-1, COMMAND_DIM * k)),
                            h, plant, substeps).reshape(x.shape)


def with_supply(plant, voltage_limit):
    """The plant with its supply at voltage_limit [V]: every motor's of an ArmParams (a float,
    or one per joint row (N B,): row N b + j is joint j + 1 of arm b)."""
    if not isinstance(plant, arm.ArmParams):
        return plant.replace(voltage_limit=voltage_limit)
    k = plant.n_joints
    if np.ndim(voltage_limit) == 0:
        per_joint = [float(voltage_limit)] * k
    elif np.size(voltage_limit) % k:
        raise ValueError(f'voltage_limit of {np.size(voltage_limit)} values for the arm '
                         f'(ArmParams): a float, or one per joint row ({k} per arm)')
    else:
        per_joint = list(np.reshape(np.asarray(voltage_limit, dtype=float), (-1, k)).T)
    return plant.replace(motors=tuple(m.replace(voltage_limit=v)
                                      for m, v in zip(plant.motors, per_joint)))


def row_voltage_limit(plant, n):
    """(n,) supply [V] of the n rows of a batch (an arm's: its motors', row by row)."""
    if isinstance(plant, arm.ArmParams):
        k = plant.n_joints
        return np.broadcast_to(plant.joint_params.voltage_limit, (n // k, k)).reshape(-1)
    return per_run(plant.voltage_limit, n)


def broadcast_plant(plant, n):
    """VSAParams with every field an (n,) array (a copy)."""
    return model.VSAParams(**{f: per_run(getattr(plant, f), n).copy()
                              for f in model.PARAM_SPECS})


def perturbed_plants(n, spread, seed=0, base=model.TABLE_I, exclude=('Delta', 'n'),
                     names=None):
    """n plants with every Table I parameter (except `exclude`) scaled by U(1-spread, 1+spread).

    Seeded (numpy default_rng(seed)), one column per parameter in the order of
    `TABLE_I_NAMES` (or `names`). Returns (VSAParams with (n,) fields, {name: factors}).
    """
    names = names or TABLE_I_NAMES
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


def nominal(plant):
    """The mean plant of a set (floats)."""
    return model.VSAParams(**{f: float(np.mean(getattr(plant, f))) for f in model.PARAM_SPECS})


def feasible_theta_k_range(q_max=1.65, voltage_fraction=0.5, params=model.TABLE_I):
    """theta_k range [rad] in which the joint can hold every link angle up to q_max at rest.

    At rest (gravity_equilibrium) the stiffness motor must supply tau_R = K_R theta_k phi^2 /
    (Delta - n theta_k)^3 (10) with phi = g_l sin q / sigma(theta_k), which grows like
    theta_k^-3 at low stiffness: at q = 1 it is 1.1 kNm at theta_k = 0.3 rad. Returns the
    smallest theta_k (on a 1 mrad grid) whose holding voltage at q_max is below
    voltage_fraction * voltage_limit, and theta_k_max minus 0.05 rad (the hard stop).
    """
    tk = np.arange(params.theta_k_min, params.theta_k_max, 1e-3)
    _, u = model.gravity_equilibrium(np.full_like(tk, min(q_max, math.pi / 2)), tk, params)
    ok = np.abs(u[:, 1]) <= voltage_fraction * params.voltage_limit
    return float(tk[np.argmax(ok)]), params.theta_k_max - 0.05

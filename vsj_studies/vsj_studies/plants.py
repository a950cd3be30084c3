"""Plants per run: VSAParams whose fields are floats or (N,) arrays, and perturbed sets."""
import math

import numpy as np

from vsj_sim_ros import model
from vsj_studies.runs import per_run, take

# The entries of Table I, in the order of the columns of `perturbed_plants` (C = 0 and g
# are not Table I entries).
TABLE_I_NAMES = ('M', 'J_theta', 'J_k', 'B_theta', 'B_k', 'm', 'l_c', 'K_E', 'K_R', 'Delta',
                 'n', 'k_theta', 'k_k')


def subset_plant(plant, idx):
    """VSAParams of the runs idx (array fields sliced, floats kept)."""
    return model.VSAParams(**{f: take(getattr(plant, f), idx) for f in model.PARAM_SPECS})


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

"""The law's parameters per run: PPCParams whose numbers are floats or (N,) arrays.

Every helper walks the fields generically (each loop's `law.LOOP_FIELDS`, and every numeric
field of PPCParams), so a new parameter of the law needs no edit here.
"""
import dataclasses

import numpy as np

from vsj_ppc_ros.law import LOOP_FIELDS, PPCParams
from vsj_studies.plants import row_voltage_limit, with_supply
from vsj_studies.runs import per_run, take


def policy_fields(ppc):
    """Names of the numeric fields of PPCParams outside the loops (voltage_limit, ...)."""
    return [f.name for f in dataclasses.fields(ppc)
            if f.name != 'loops' and not isinstance(getattr(ppc, f.name), str)]


def map_ppc(ppc, fn):
    """PPCParams with fn(value) for every number: each loop's fields and the policies."""
    loops = {name: dataclasses.replace(lp, **{f: fn(getattr(lp, f)) for f in LOOP_FIELDS})
             for name, lp in ppc.loops.items()}
    return dataclasses.replace(ppc, loops=loops,
                               **{f: fn(getattr(ppc, f)) for f in policy_fields(ppc)})


def values(ppc):
    """Every number of ppc (floats or arrays), loops first."""
    return ([getattr(lp, f) for lp in ppc.loops.values() for f in LOOP_FIELDS]
            + [getattr(ppc, f) for f in policy_fields(ppc)])


def subset_ppc(ppc, idx):
    """PPCParams of the runs idx (array fields sliced, floats kept)."""
    return map_ppc(ppc, lambda v: take(v, idx))


def tile_ppc(ppc, reps):
    """Each candidate of ppc (fields float or (P,)) repeated `reps` times consecutively."""
    return map_ppc(ppc, lambda v: np.repeat(np.asarray(v, float).reshape(-1), reps)
                   if np.ndim(v) else v)


def stack_ppc(params_list):
    """One PPCParams for N runs from N PPCParams: `PPCParams.stacked` (a number that differs
    between the runs becomes an (N,) array, one that is the same for all stays a float; the
    string policies must agree)."""
    return PPCParams.stacked(params_list)


def arm_ppc(joint_params, arms=1):
    """One PPCParams for the joint rows of `arms` arms from each joint's PPCParams.

    joint_params: N PPCParams, joint 1 first. Row N b + j of the result is joint j + 1 of arm
    b (the rows of `batch.simulate` with an arm.ArmParams plant): a number that differs
    between the joints becomes an (N arms,) array in that order, one shared stays a float.
    The string policies (funnel_init, on_violation, velocity_filter, ...) are the one law's:
    ValueError if the joints' differ.
    """
    return stack_ppc(list(joint_params) * int(arms))


def with_voltage_limit(ppc, plant, voltage_limit):
    """Both the law's saturation and the plant's supply at voltage_limit [V] (None: as is)."""
    if voltage_limit is None:
        return ppc, plant
    return (dataclasses.replace(ppc, voltage_limit=voltage_limit),
            with_supply(plant, voltage_limit))


def applied_limit(ppc, plant, n):
    """(n, 1) voltage that reaches the motors [V]: the lower of the law's and the plant's."""
    return np.minimum(per_run(ppc.voltage_limit, n), row_voltage_limit(plant, n))[:, None]

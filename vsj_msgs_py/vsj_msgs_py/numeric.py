"""The elementary operations the package set's equations are written with, once for Python
floats (`ScalarOps`: math, no numpy overhead for one joint) and once for numpy arrays
(`ArrayOps`: N joints). The plant model and the control law subclass them with their own
few operations, so each equation is written once and runs on both. `fmt_value` prints a
parameter that is a float or a per-system array in messages. ROS-free.
"""
import math

import numpy as np


def _clip_scalar(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


def _clip_array(v, lo, hi):
    return np.minimum(np.maximum(v, lo), hi)


class ScalarOps:
    exp, log, sin, clip = map(staticmethod, (math.exp, math.log, math.sin, _clip_scalar))


class ArrayOps:
    exp, log, sin, clip = map(staticmethod, (np.exp, np.log, np.sin, _clip_array))


def fmt_value(value):
    """A float as '%.6g', an array as its range 'min..max' (each '%.6g'), for messages."""
    arr = np.asarray(value, dtype=float)
    return f'{float(arr):.6g}' if arr.ndim == 0 else f'{arr.min():.6g}..{arr.max():.6g}'

"""The elementary operations the package set's equations are written with, once for Python
floats (`ScalarOps`: math, no numpy overhead for one joint) and once for numpy arrays
(`ArrayOps`: N joints). The plant model and the control law subclass them with their own
few operations, so each equation is written once and runs on both. ROS-free.
"""
import math

import numpy as np


class ScalarOps:
    exp = staticmethod(math.exp)
    log = staticmethod(math.log)
    sin = staticmethod(math.sin)

    @staticmethod
    def clip(v, lo, hi):
        return lo if v < lo else (hi if v > hi else v)


class ArrayOps:
    exp = staticmethod(np.exp)
    log = staticmethod(np.log)
    sin = staticmethod(np.sin)

    @staticmethod
    def clip(v, lo, hi):
        return np.minimum(np.maximum(v, lo), hi)
